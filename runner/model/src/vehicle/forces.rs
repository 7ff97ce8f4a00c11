//! The nonlinear longitudinal model of docs/model.md §3 (paper eqs. 1–15), generic over
//! [`Scalar`] so the same formulas give values and exact derivatives.

use super::Vehicle;
use crate::scalar::Scalar;

/// Longitudinal body-axis state (docs/model.md §1): u, w in m/s, q in rad/s, θ in rad.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State<S = f64> {
    pub u: S,
    pub w: S,
    pub q: S,
    pub theta: S,
}

/// Surface deflections in rad: cavitator δc and fin δf (signs per docs/model.md §1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Surfaces<S = f64> {
    pub cav: S,
    pub fin: S,
}

/// Body-axis force X, Z (N) and pitch moment M (N m) about the c.g.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Loads<S = f64> {
    pub x: S,
    pub z: S,
    pub m: S,
}

/// The loads of each part of the vehicle, before they are summed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceLoads<S = f64> {
    pub cav: Loads<S>,
    pub fin: Loads<S>,
    pub gravity: Loads<S>,
}

impl State {
    pub fn to_array(self) -> [f64; 4] {
        [self.u, self.w, self.q, self.theta]
    }
    pub fn from_array(a: [f64; 4]) -> Self {
        Self { u: a[0], w: a[1], q: a[2], theta: a[3] }
    }
}

impl<S: Scalar> Loads<S> {
    pub fn zero() -> Self {
        Self { x: S::c(0.0), z: S::c(0.0), m: S::c(0.0) }
    }
}

impl<S: Scalar> std::ops::Add for Loads<S> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self { x: self.x + o.x, z: self.z + o.z, m: self.m + o.m }
    }
}

impl<S: Scalar> SurfaceLoads<S> {
    /// Sum of all parts.
    pub fn total(&self) -> Loads<S> {
        self.cav + self.fin + self.gravity
    }
}

impl Vehicle {
    /// Cavitator loads, eqs. (5)–(9): net force normal to the disk (Logvinovich), or the
    /// rig's polynomial fits when configured. Adds no damping: Z_c depends on δc only at small angles.
    pub fn cavitator<S: Scalar>(&self, s: &State<S>, cav: S) -> Loads<S> {
        let c = &self.config;
        let uc = s.u;
        let wc = s.w - s.q * S::c(c.x_cav);
        let k = S::c(0.5 * c.rho * self.area_cav);
        let (x, z) = match c.cav_fit {
            None => {
                // F_c = k V² C_x cos α_c with α_c = δc + γ_c; V² cos α_c = V (u_c cos δc − w_c sin δc)
                // needs no arctangent, since cos γ_c = u_c/V and sin γ_c = w_c/V.
                let (sd, cd) = (cav.sin(), cav.cos());
                let v = (uc * uc + wc * wc).sqrt();
                let f = k * S::c(self.cx) * v * (uc * cd - wc * sd);
                (-(f * cd), f * sd)
            }
            Some(fit) => {
                let qbar = k * (uc * uc + wc * wc);
                let d2 = cav * cav;
                let cx = S::c(fit.a0) + S::c(fit.a2) * d2;
                let cz = S::c(fit.a1) * cav + S::c(fit.a3) * d2 * cav;
                (-(qbar * cx), qbar * cz)
            }
        };
        Loads { x, z, m: -(S::c(c.x_cav) * z) }
    }

    /// Fin loads, eqs. (10)–(15): lift perpendicular and drag along the fin velocity;
    /// `gust` is the flow angle α_gust at the fins, rad.
    pub fn fins<S: Scalar>(&self, s: &State<S>, fin: S, gust: S) -> Loads<S> {
        let c = &self.config;
        let uf = s.u;
        let wf = s.w + s.q * S::c(c.x_fin);
        let v = (uf * uf + wf * wf).sqrt();
        let alpha = fin + wf.atan2(uf) + gust;
        // L = k V² C_Lα α and D = k V² C_Dα2 α²; with sin γ = w_f/V, cos γ = u_f/V the body
        // components X_f = L sin γ − D cos γ, Z_f = −L cos γ − D sin γ lose one factor V.
        let kv = S::c(0.5 * c.rho * self.area_fin) * v;
        let lift = S::c(c.fin_cl_alpha) * alpha;
        let drag = S::c(c.fin_cd_alpha2) * alpha * alpha;
        let x = kv * (lift * wf - drag * uf);
        let z = -(kv * (lift * uf + drag * wf));
        Loads { x, z, m: S::c(c.x_fin) * z }
    }

    /// Gravity, eq. (4), in body axes.
    pub fn gravity<S: Scalar>(&self, theta: S) -> Loads<S> {
        let mg = S::c(self.config.mass * self.config.g);
        Loads { x: -(mg * theta.sin()), z: mg * theta.cos(), m: S::c(0.0) }
    }

    /// All loads at a state, deflections and gust angle.
    pub fn loads<S: Scalar>(&self, s: &State<S>, d: &Surfaces<S>, gust: S) -> SurfaceLoads<S> {
        SurfaceLoads {
            cav: self.cavitator(s, d.cav),
            fin: self.fins(s, d.fin, gust),
            gravity: self.gravity(s.theta),
        }
    }

    /// Rigid-body equations (1)–(3) and θ̇ = q: the state derivative under total loads.
    pub fn rigid_body<S: Scalar>(&self, s: &State<S>, total: &Loads<S>) -> State<S> {
        let m = S::c(self.config.mass);
        State {
            u: total.x / m - s.q * s.w,
            w: total.z / m + s.q * s.u,
            q: total.m / S::c(self.config.iyy),
            theta: s.q,
        }
    }

    /// The full nonlinear state derivative; `extra` holds thrust and equilibrium loads (docs/model.md §3 total).
    pub fn derivative<S: Scalar>(
        &self,
        s: &State<S>,
        d: &Surfaces<S>,
        gust: S,
        extra: &Loads<S>,
    ) -> State<S> {
        let total = self.loads(s, d, gust).total() + *extra;
        self.rigid_body(s, &total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vehicle() -> Vehicle {
        Vehicle::load("tunnel-scale-2015").unwrap()
    }

    fn trim_state(v: &Vehicle) -> State {
        State { u: v.config.speed, ..State::default() }
    }

    #[test]
    fn positive_cavitator_deflection_pushes_the_nose_down() {
        let v = vehicle();
        let l = v.cavitator(&trim_state(&v), 0.05);
        assert!(l.z > 0.0 && l.m < 0.0, "{l:?}");
        // Small-angle slope is ½ρV²A_c C_x (docs/model.md §5 check value 5.461167 · m).
        let slope = v.cavitator(&trim_state(&v), 1e-6).z / 1e-6;
        assert!((slope / v.config.mass - 5.461167).abs() < 1e-5, "{slope}");
    }

    #[test]
    fn positive_fin_deflection_lifts_the_tail_and_pitches_down() {
        let v = vehicle();
        let l = v.fins(&trim_state(&v), 0.05, 0.0);
        assert!(l.z < 0.0 && l.m < 0.0, "{l:?}");
        assert!(l.x < 0.0, "drag opposes the motion: {l:?}");
    }

    #[test]
    fn cavitator_lift_ignores_flow_angle_at_small_deflection() {
        // The paper's finding: Z_c depends on δc only, so plunge velocity adds no cavitator damping.
        let v = vehicle();
        let base = v.cavitator(&trim_state(&v), 0.0);
        let moving = v.cavitator(&State { w: 0.2, q: 0.5, ..trim_state(&v) }, 0.0);
        assert_eq!(base.z, 0.0);
        assert!(moving.z.abs() < 1e-15, "{moving:?}");
    }

    #[test]
    fn polynomial_fit_replaces_the_disk_model() {
        let mut c = vehicle().config;
        c.cav_fit = Some(super::super::CavitatorFit { a0: 0.9, a1: 0.8, a2: -0.5, a3: -0.1 });
        let v = c.build().unwrap();
        let s = trim_state(&v);
        let qa = 0.5 * v.config.rho * v.config.speed.powi(2) * v.area_cav;
        let d: f64 = 0.1;
        let l = v.cavitator(&s, d);
        assert!((l.x + qa * (0.9 - 0.5 * d * d)).abs() < 1e-12);
        assert!((l.z - qa * (0.8 * d - 0.1 * d.powi(3))).abs() < 1e-12);
    }

    #[test]
    fn gust_acts_like_fin_angle_of_attack() {
        let v = vehicle();
        let s = trim_state(&v);
        assert_eq!(v.fins(&s, 0.0, 0.02), v.fins(&s, 0.02, 0.0));
    }
}
