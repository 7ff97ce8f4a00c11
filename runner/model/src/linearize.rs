//! The linear model of docs/model.md §5 (paper eqs. 20–25) about a trim point, from exact
//! derivatives of the §3 formulas (forward-mode dual numbers, no finite differences).

use crate::scalar::{Dual, Scalar};
use crate::trim::Trim;
use crate::vehicle::{State, Surfaces, Vehicle};
use nalgebra::{Complex, Matrix2, Matrix4, Matrix4x2, Vector4};

/// Inputs to differentiate with respect to: u, w, q, θ, δc, δf, α_gust.
type D7 = Dual<7>;

/// ẋ = A x + B δ + b_gust α_gust, x = [u, w, q, θ] − trim, δ = [δc, δf] − trim;
/// and the hybrid test's form ẋ = A x + B_F [Z_c, Z_f] with measured z-forces.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel {
    /// Motion terms: fin damping, gravity direction, m V q, cavitator drag.
    pub a: Matrix4<f64>,
    /// Deflection Jacobian, columns δc, δf.
    pub b: Matrix4x2<f64>,
    /// Response to the gust flow angle at the fins.
    pub b_gust: Vector4<f64>,
    /// Force-input matrix of the hybrid test, columns Z_c, Z_f (N).
    pub b_force: Matrix4x2<f64>,
    /// ∂[Z_c, Z_f]/∂[δc, δf]: the z-forces the deflections produce, N/rad.
    pub force_gain: Matrix2<f64>,
}

/// One mode of the linear model: an eigenvalue with its natural frequency and damping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mode {
    pub eigenvalue: Complex<f64>,
    /// |λ|, rad/s.
    pub natural_frequency_rad_s: f64,
    /// −Re λ / |λ| (1 for a real stable pole, 0 for a pole at the origin by convention).
    pub damping: f64,
}

/// Linearises the nonlinear model of `vehicle` about `trim`.
pub fn linearize(vehicle: &Vehicle, trim: &Trim) -> LinearModel {
    let t = trim;
    let s = State {
        u: D7::var(t.state.u, 0),
        w: D7::var(t.state.w, 1),
        q: D7::var(t.state.q, 2),
        theta: D7::var(t.state.theta, 3),
    };
    let d = Surfaces { cav: D7::var(t.surfaces.cav, 4), fin: D7::var(t.surfaces.fin, 5) };
    let gust = D7::var(0.0, 6);
    let extra = t.extra();
    let extra = crate::vehicle::Loads { x: D7::c(extra.x), z: D7::c(extra.z), m: D7::c(extra.m) };
    let parts = vehicle.loads(&s, &d, gust);
    let xd = vehicle.rigid_body(&s, &(parts.total() + extra));
    let rows = [xd.u.d, xd.w.d, xd.q.d, xd.theta.d];
    let a = Matrix4::from_fn(|i, j| rows[i][j]);
    let b = Matrix4x2::from_fn(|i, j| rows[i][4 + j]);
    let b_gust = Vector4::from_fn(|i, _| rows[i][6]);
    let (m, iyy) = (vehicle.config.mass, vehicle.config.iyy);
    let (xc, xf) = (vehicle.config.x_cav, vehicle.config.x_fin);
    #[rustfmt::skip]
    let b_force = Matrix4x2::new(
        0.0, 0.0,
        1.0 / m, 1.0 / m,
        -xc / iyy, xf / iyy,
        0.0, 0.0,
    );
    let force_gain = Matrix2::new(parts.cav.z.d[4], parts.cav.z.d[5], parts.fin.z.d[4], parts.fin.z.d[5]);
    LinearModel { a, b, b_gust, b_force, force_gain }
}

impl LinearModel {
    /// Eigenvalues of A with frequency and damping, sorted by real part then imaginary part;
    /// an error when they do not converge (a bounded Schur decomposition).
    pub fn modes(&self) -> crate::Result<Vec<Mode>> {
        let a = nalgebra::DMatrix::from_column_slice(4, 4, self.a.as_slice());
        let mut ev = crate::numeric::eigenvalues(a, "the linear model's modes")?;
        ev.sort_by(|x, y| x.re.total_cmp(&y.re).then(y.im.total_cmp(&x.im)));
        Ok(ev
            .into_iter()
            .map(|l| {
                // A pole at the origin (θ is a pure integrator) has no damping to speak of.
                let wn = l.norm();
                let l = if wn < 1e-9 { Complex::new(0.0, 0.0) } else { l };
                let damping = if wn < 1e-9 { 0.0 } else { -l.re / wn };
                let wn = if wn < 1e-9 { 0.0 } else { wn };
                Mode { eigenvalue: l, natural_frequency_rad_s: wn, damping }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trim::{TrimMode, trim};
    use crate::vehicle::{Loads, VehicleConfig};

    /// Central finite differences of the nonlinear derivative, for checking the exact Jacobian.
    fn finite_difference(v: &Vehicle, t: &Trim) -> (Matrix4<f64>, Matrix4x2<f64>) {
        let f = |p: [f64; 6]| {
            let s = State::from_array([p[0], p[1], p[2], p[3]]);
            v.derivative(&s, &Surfaces { cav: p[4], fin: p[5] }, 0.0, &t.extra()).to_array()
        };
        let p0 = [t.state.u, t.state.w, t.state.q, t.state.theta, t.surfaces.cav, t.surfaces.fin];
        let mut jac = [[0.0; 6]; 4];
        for j in 0..6 {
            let h = 1e-6 * p0[j].abs().max(1e-2);
            let (mut lo, mut hi) = (p0, p0);
            lo[j] -= h;
            hi[j] += h;
            let (fl, fh) = (f(lo), f(hi));
            for i in 0..4 {
                jac[i][j] = (fh[i] - fl[i]) / (2.0 * h);
            }
        }
        (Matrix4::from_fn(|i, j| jac[i][j]), Matrix4x2::from_fn(|i, j| jac[i][4 + j]))
    }

    fn assert_close_rel(got: &[f64], want: &[f64], rel: f64, what: &str) {
        let scale = want.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= rel * scale.max(1e-12), "{what}: {g} vs {w} (scale {scale})");
        }
    }

    fn model(c: &VehicleConfig) -> (Vehicle, Trim, LinearModel) {
        let v = c.build().unwrap();
        let t = trim(&v, TrimMode::Supported).unwrap();
        let l = linearize(&v, &t);
        (v, t, l)
    }

    #[test]
    fn reproduces_the_spec_check_values() {
        let (_, _, l) = model(&VehicleConfig::preset("tunnel-scale-2015").unwrap());
        #[rustfmt::skip]
        let a = [-2.488003, 0.0, 0.0, -9.81,
                 0.0, -2.304750, 4.207233, 0.0,
                 0.0, -47.471864, -3.764519, 0.0,
                 0.0, 0.0, 1.0, 0.0];
        let b = [0.0, 0.0, 5.461167, -10.117853, -127.663642, -208.401481, 0.0, 0.0];
        for i in 0..4 {
            for j in 0..4 {
                let (g, w) = (l.a[(i, j)], a[4 * i + j]);
                assert!((g - w).abs() <= 1e-6 * w.abs().max(1e-9), "A[{i}][{j}] {g} vs {w}");
            }
            for j in 0..2 {
                let (g, w) = (l.b[(i, j)], b[2 * i + j]);
                assert!((g - w).abs() <= 1e-6 * w.abs().max(1e-9), "B[{i}][{j}] {g} vs {w}");
            }
        }
        let modes = l.modes().unwrap();
        let ev: Vec<_> = modes.iter().map(|m| (m.eigenvalue.re, m.eigenvalue.im)).collect();
        let want = [(-3.034634, 14.113556), (-3.034634, -14.113556), (-2.488003, 0.0), (0.0, 0.0)];
        for (g, w) in ev.iter().zip(want) {
            assert!((g.0 - w.0).abs() < 1e-5 && (g.1 - w.1).abs() < 1e-5, "{ev:?}");
        }
    }

    #[test]
    fn paper_form_matches_the_deflection_jacobian() {
        // B's z and M rows are B_F times the force gains: the hybrid test's form is exact at trim.
        let (_, _, l) = model(&VehicleConfig::preset("tunnel-scale-2015").unwrap());
        let via_forces = l.b_force * l.force_gain;
        assert_close_rel(via_forces.as_slice(), l.b.as_slice(), 1e-12, "B_F·G vs B");
    }

    #[test]
    fn jacobians_match_finite_differences_off_the_default_point() {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        c.speed = 6.1;
        c.fin_cl_alpha = 3.7;
        c.theta0_deg = 8.0;
        c.trim_cav_deg = 3.0;
        c.trim_fin_deg = -2.0;
        let (v, t, l) = model(&c);
        let (a_fd, b_fd) = finite_difference(&v, &t);
        assert_close_rel(l.a.as_slice(), a_fd.as_slice(), 1e-6, "A");
        assert_close_rel(l.b.as_slice(), b_fd.as_slice(), 1e-6, "B");
        // θ0 ≠ 0 puts gravity into the w row and scales the u row.
        assert!((l.a[(1, 3)] + c.g * 8f64.to_radians().sin()).abs() < 1e-9);
        assert!((l.a[(0, 3)] + c.g * 8f64.to_radians().cos()).abs() < 1e-9);
    }

    #[test]
    fn jacobians_match_finite_differences_with_cavitator_fits() {
        let mut c = VehicleConfig::preset("tunnel-scale-2015").unwrap();
        c.cav_fit = Some(crate::vehicle::CavitatorFit { a0: 0.88, a1: 0.85, a2: -0.4, a3: -0.2 });
        c.trim_cav_deg = 4.0;
        let (v, t, l) = model(&c);
        let (a_fd, b_fd) = finite_difference(&v, &t);
        assert_close_rel(l.a.as_slice(), a_fd.as_slice(), 1e-6, "A");
        assert_close_rel(l.b.as_slice(), b_fd.as_slice(), 1e-6, "B");
    }

    #[test]
    fn gust_column_equals_the_fin_column() {
        let (_, _, l) = model(&VehicleConfig::preset("tunnel-scale-2015").unwrap());
        assert_close_rel(l.b_gust.as_slice(), l.b.column(1).as_slice(), 1e-12, "gust");
        let _ = Loads::<f64>::default();
    }
}
