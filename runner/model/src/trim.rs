//! Equilibrium of docs/model.md §4 (paper eqs. 17–19) in its two modes: `free` flight
//! (deflections and thrust solved) and `supported` on the tunnel strut (loads solved).

use crate::error::{Error, Result};
use crate::scalar::{Dual, Scalar};
use crate::vehicle::{Loads, State, Surfaces, Vehicle};
use serde::Serialize;

/// How the trim point is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum TrimMode {
    /// Free flight: Z = 0, M = 0 by the deflections, X = 0 by the thrust.
    Free,
    /// On the strut, tared: deflections given, constant equilibrium loads balance the rest.
    Supported,
}

impl std::str::FromStr for TrimMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "free" => Ok(Self::Free),
            "supported" => Ok(Self::Supported),
            _ => Err(Error::Config(format!("unknown trim mode '{s}' (use free or supported)"))),
        }
    }
}

/// A trim point: the state, deflections, thrust and constant equilibrium loads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trim {
    pub mode: TrimMode,
    pub state: State,
    pub surfaces: Surfaces,
    /// Thrust T along body x, N (zero when supported).
    pub thrust: f64,
    /// Equilibrium loads X_eq, Z_eq, M_eq (zero in free trim).
    pub eq: Loads,
}

impl Trim {
    /// The constant loads added to the model: thrust plus the equilibrium loads.
    pub fn extra(&self) -> Loads {
        Loads { x: self.eq.x + self.thrust, ..self.eq }
    }
}

/// Solves the trim of `vehicle` at u = V, w = q = 0, θ = θ0 in the given mode.
pub fn trim(vehicle: &Vehicle, mode: TrimMode) -> Result<Trim> {
    let state = State { u: vehicle.config.speed, w: 0.0, q: 0.0, theta: vehicle.theta0 };
    match mode {
        TrimMode::Supported => {
            let surfaces = vehicle.trim_surfaces;
            let total = vehicle.loads(&state, &surfaces, 0.0).total();
            let eq = Loads { x: -total.x, z: -total.z, m: -total.m };
            Ok(Trim { mode, state, surfaces, thrust: 0.0, eq })
        }
        TrimMode::Free => free_trim(vehicle, state),
    }
}

/// Z and M with their derivatives with respect to (δc, δf) at the trim state.
fn z_m(vehicle: &Vehicle, state: &State, d: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
    let k = <Dual<2> as Scalar>::c;
    let s = State { u: k(state.u), w: k(state.w), q: k(state.q), theta: k(state.theta) };
    let surf = Surfaces { cav: Dual::var(d[0], 0), fin: Dual::var(d[1], 1) };
    let t = vehicle.loads(&s, &surf, k(0.0)).total();
    ([t.z.v, t.m.v], [t.z.d, t.m.d])
}

fn solve2(j: [[f64; 2]; 2], r: [f64; 2]) -> Option<[f64; 2]> {
    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    if det.abs() < 1e-300 || !det.is_finite() {
        return None;
    }
    Some([(j[1][1] * r[0] - j[0][1] * r[1]) / det, (j[0][0] * r[1] - j[1][0] * r[0]) / det])
}

fn free_trim(vehicle: &Vehicle, state: State) -> Result<Trim> {
    let (r0, j0) = z_m(vehicle, &state, [0.0, 0.0]);
    let linear = solve2(j0, r0).map(|s| [-s[0], -s[1]]);
    // Newton from the small-angle estimate, kept inside the model's ±45° range.
    let range = 45f64.to_radians();
    let mut d = linear.unwrap_or([0.0, 0.0]).map(|x| x.clamp(-range, range));
    let mut solved = None;
    for _ in 0..60 {
        let (r, j) = z_m(vehicle, &state, d);
        let scale = vehicle.config.mass * vehicle.config.g.max(1.0);
        if r[0].abs() < 1e-11 * scale && r[1].abs() < 1e-11 * scale {
            solved = Some(d);
            break;
        }
        let Some(step) = solve2(j, r) else { break };
        d = [(d[0] - step[0]).clamp(-range, range), (d[1] - step[1]).clamp(-range, range)];
    }
    let fmt = |d: [f64; 2]| format!("δc0 ≈ {:.1}° and δf0 ≈ {:.1}°", d[0].to_degrees(), d[1].to_degrees());
    let limits = format!(
        "limits ±{}° (cavitator) and ±{}° (fins)",
        vehicle.config.cav_limit_deg, vehicle.config.fin_limit_deg
    );
    let weight = format!("{:.1} N weight", vehicle.config.mass * vehicle.config.g * vehicle.theta0.cos());
    let d = match solved {
        Some(d) => d,
        None => {
            let need = linear.map(fmt).unwrap_or_else(|| "deflections the surfaces cannot produce".into());
            return Err(Error::Trim(format!(
                "free trim of {} at θ0 = {}° needs {need} (small-angle estimate; the model has no exact \
                 solution within ±45°) to carry the {weight}, beyond the {limits}; use supported trim",
                vehicle.config.name, vehicle.config.theta0_deg
            )));
        }
    };
    if d[0].abs() > vehicle.cav_limit || d[1].abs() > vehicle.fin_limit {
        return Err(Error::Trim(format!(
            "free trim of {} at θ0 = {}° needs {} to carry the {weight}, beyond the {limits}; use supported trim",
            vehicle.config.name,
            vehicle.config.theta0_deg,
            fmt(d)
        )));
    }
    let surfaces = Surfaces { cav: d[0], fin: d[1] };
    let x = vehicle.loads(&state, &surfaces, 0.0).total().x;
    Ok(Trim { mode: TrimMode::Free, state, surfaces, thrust: -x, eq: Loads::default() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::VehicleConfig;

    #[test]
    fn supported_trim_is_an_equilibrium() {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        c.theta0_deg = 7.0;
        c.trim_cav_deg = 2.0;
        c.trim_fin_deg = -1.5;
        let v = c.build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        let xd = v.derivative(&t.state, &t.surfaces, 0.0, &t.extra());
        assert!(xd.to_array().iter().all(|x| x.abs() < 1e-12), "{xd:?}");
        assert!(t.eq.z < 0.0, "the strut carries the weight: {:?}", t.eq);
    }

    #[test]
    fn free_trim_of_the_tunnel_vehicle_is_infeasible_and_says_what_it_needs() {
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        let e = trim(&v, TrimMode::Free).unwrap_err().to_string();
        assert!(e.starts_with("trim infeasible"), "{e}");
        assert!(e.contains("δc0 ≈ -48.2°") && e.contains("δf0 ≈ 29.5°"), "{e}");
        assert!(e.contains("19.6 N weight"), "{e}");
    }

    #[test]
    fn free_trim_of_a_light_vehicle_balances_with_thrust() {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        c.mass = 0.2;
        c.theta0_deg = 3.0;
        let v = c.build().unwrap();
        let t = trim(&v, TrimMode::Free).unwrap();
        let xd = v.derivative(&t.state, &t.surfaces, 0.0, &t.extra());
        assert!(xd.to_array().iter().all(|x| x.abs() < 1e-9), "{xd:?}");
        assert!(t.surfaces.cav < 0.0 && t.surfaces.fin > 0.0, "{:?}", t.surfaces);
        assert!(t.thrust > 0.0, "thrust overcomes the cavitator drag: {}", t.thrust);
    }

    #[test]
    fn unknown_mode_is_an_error() {
        assert!("floating".parse::<TrimMode>().unwrap_err().to_string().contains("unknown trim mode"));
    }
}
