//! H∞ synthesis of the generalised plant P = [A | B1 B2; C1 | D11 D12; C2 | D21 D22]
//! (inputs w, u; outputs z, y): the assumptions checked with a named error each, the
//! plant normalised so that D12 = [0; I] and D21 = [0 I], γ found by bisection on the
//! existence conditions of the two-Riccati solution (Glover & Doyle 1988, with D11 ≠ 0),
//! and the central controller at that γ.

use crate::error::{DesignError, Result};
use crate::lti::Lti;
use crate::riccati::ric;
use nalgebra::{Complex, DMatrix};

/// A singular value below this fraction of the largest (or of 1) counts as zero.
const RANK_TOL: f64 = 1e-10;
/// A pole with |Re λ| below this fraction of (1 + ‖A‖) counts as on the imaginary axis.
const AXIS_TOL: f64 = 1e-9;
/// X ≥ 0 and Y ≥ 0 allow eigenvalues down to −this × (1 + ‖X‖).
const PSD_TOL: f64 = 1e-9;

/// A generalised plant with its input and output partition.
#[derive(Clone, Debug)]
pub struct GeneralizedPlant {
    /// The whole system, inputs [w, u], outputs [z, y].
    pub sys: Lti,
    /// Number of control inputs u (the last inputs).
    pub controls: usize,
    /// Number of measurements y (the last outputs).
    pub measurements: usize,
}

/// How γ is searched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GammaSearch {
    /// Bisection stops when the bracket is narrower than this fraction of its upper end.
    pub tolerance: f64,
    /// Largest γ tried before the design is declared infeasible.
    pub gamma_max: f64,
    /// The controller is built at this multiple (≥ 1) of the γ found.
    pub controller_factor: f64,
}

impl Default for GammaSearch {
    fn default() -> Self {
        Self { tolerance: 1e-4, gamma_max: 1e6, controller_factor: 1.0 }
    }
}

/// The result of a synthesis.
#[derive(Clone, Debug)]
pub struct Synthesis {
    /// The smallest γ found feasible (upper end of the final bracket).
    pub gamma: f64,
    /// The largest γ found infeasible (lower end of the final bracket; 0 if none).
    pub gamma_infeasible: f64,
    /// Feasibility tests made.
    pub iterations: usize,
    /// The γ the controller was built at (`gamma` × the search's factor).
    pub controller_gamma: f64,
    /// The central controller at `controller_gamma`, y → u.
    pub controller: Lti,
}

/// The plant's blocks.
struct Blocks {
    a: DMatrix<f64>,
    b1: DMatrix<f64>,
    b2: DMatrix<f64>,
    c1: DMatrix<f64>,
    c2: DMatrix<f64>,
    d11: DMatrix<f64>,
    d12: DMatrix<f64>,
    d21: DMatrix<f64>,
    d22: DMatrix<f64>,
}

impl Blocks {
    fn of(p: &GeneralizedPlant) -> Self {
        let s = &p.sys;
        let n = s.order();
        let (m2, p2) = (p.controls, p.measurements);
        let (m1, p1) = (s.inputs() - m2, s.outputs() - p2);
        Self {
            a: s.a.clone(),
            b1: s.b.view((0, 0), (n, m1)).into_owned(),
            b2: s.b.view((0, m1), (n, m2)).into_owned(),
            c1: s.c.view((0, 0), (p1, n)).into_owned(),
            c2: s.c.view((p1, 0), (p2, n)).into_owned(),
            d11: s.d.view((0, 0), (p1, m1)).into_owned(),
            d12: s.d.view((0, m1), (p1, m2)).into_owned(),
            d21: s.d.view((p1, 0), (p2, m1)).into_owned(),
            d22: s.d.view((p1, m1), (p2, m2)).into_owned(),
        }
    }
    fn n(&self) -> usize {
        self.a.nrows()
    }
    fn m1(&self) -> usize {
        self.b1.ncols()
    }
    fn m2(&self) -> usize {
        self.b2.ncols()
    }
    fn p1(&self) -> usize {
        self.c1.nrows()
    }
    fn p2(&self) -> usize {
        self.c2.nrows()
    }
}

/// Largest and smallest singular values (0, 0 for an empty matrix).
fn sv_range(m: &DMatrix<f64>) -> (f64, f64) {
    if m.is_empty() {
        return (0.0, 0.0);
    }
    let s = m.clone().svd(false, false).singular_values;
    (s.max(), s.min())
}

/// Smallest singular value of a complex matrix (its shorter dimension's).
fn smin_c(m: &DMatrix<Complex<f64>>) -> f64 {
    m.clone().svd(false, false).singular_values.min()
}

fn cx(m: &DMatrix<f64>) -> DMatrix<Complex<f64>> {
    m.map(|v| Complex::new(v, 0.0))
}

fn norm(m: &DMatrix<f64>) -> f64 {
    if m.is_empty() { 0.0 } else { sv_range(m).0 }
}

/// [A − λI, B] has full row rank n (a PBH test); returns σ_min relative to the scale.
fn pbh_wide(a: &DMatrix<f64>, b: &DMatrix<f64>, l: Complex<f64>) -> f64 {
    let n = a.nrows();
    let mut m = DMatrix::<Complex<f64>>::zeros(n, n + b.ncols());
    m.view_mut((0, 0), (n, n)).copy_from(&(cx(a) - DMatrix::<Complex<f64>>::identity(n, n) * l));
    m.view_mut((0, n), (n, b.ncols())).copy_from(&cx(b));
    let scale = 1.0 + norm(a) + norm(b) + l.norm();
    // σ_min of a wide matrix: of its n rows.
    smin_c(&m.adjoint()) / scale
}

/// Checks every assumption of the synthesis, naming the first one violated.
pub fn check_assumptions(p: &GeneralizedPlant) -> Result<()> {
    let bl = Blocks::of(p);
    let n = bl.n();
    let fail = |assumption: &'static str, detail: String| Err(DesignError::Assumption { assumption, detail });
    if bl.m2() == 0 || bl.p2() == 0 {
        return fail(
            "a control input and a measurement",
            "the plant has no control input or no measurement".into(),
        );
    }
    let (d22, _) = sv_range(&bl.d22);
    if d22 > 0.0 {
        return fail("D22 = 0", format!("the plant from u to y must be strictly proper; ‖D22‖ = {d22:.3e}"));
    }
    let (smax, smin) = sv_range(&bl.d12);
    if bl.p1() < bl.m2() || smin <= RANK_TOL * smax.max(1.0) {
        return fail(
            "D12 has full column rank",
            format!(
                "the control input does not reach the errors z directly (σ_min(D12) = {smin:.3e}); \
                 weight the control effort with W2 (a constant is enough)"
            ),
        );
    }
    let (smax, smin) = sv_range(&bl.d21);
    if bl.m1() < bl.p2() || smin <= RANK_TOL * smax.max(1.0) {
        return fail(
            "D21 has full row rank",
            format!("the measurement is not corrupted directly by w (σ_min(D21) = {smin:.3e})"),
        );
    }
    if n == 0 {
        return Ok(());
    }
    let scale = 1.0 + norm(&bl.a);
    let poles: Vec<Complex<f64>> = bl.a.complex_eigenvalues().iter().copied().collect();
    for &l in poles.iter().filter(|l| l.re >= -AXIS_TOL * scale) {
        if pbh_wide(&bl.a, &bl.b2, l) <= RANK_TOL {
            return fail(
                "(A, B2) is stabilisable",
                format!("the mode at s = {:.6} {:+.6}j cannot be moved by the control input", l.re, l.im),
            );
        }
        if pbh_wide(&bl.a.transpose(), &bl.c2.transpose(), l) <= RANK_TOL {
            return fail(
                "(C2, A) is detectable",
                format!(
                    "the mode at s = {:.6} {:+.6}j is not seen by the measurement \
                     (a weight with a pole on or right of the imaginary axis, such as W1 with A1 = 0?)",
                    l.re, l.im
                ),
            );
        }
    }
    // P12 has no zeros on the imaginary axis: the unobservable modes of
    // (A − B2 D12⁺ C1, (I − D12 D12⁺) C1) there.
    let d12p = bl.d12.clone().pseudo_inverse(1e-14).map_err(|e| DesignError::Numeric(e.to_string()))?;
    let at = &bl.a - &bl.b2 * &d12p * &bl.c1;
    let ct = (DMatrix::identity(bl.p1(), bl.p1()) - &bl.d12 * &d12p) * &bl.c1;
    for l in at.complex_eigenvalues().iter().filter(|l| l.re.abs() <= AXIS_TOL * scale) {
        if ct.nrows() == 0 || pbh_wide(&at.transpose(), &ct.transpose(), *l) <= RANK_TOL {
            return fail(
                "P12 has no zeros on the imaginary axis",
                format!(
                    "the path from u to z has a zero at s = {:.6} {:+.6}j (a plant zero there, or a weight \
                     zero that cancels it)",
                    l.re, l.im
                ),
            );
        }
    }
    let d21p = bl.d21.clone().pseudo_inverse(1e-14).map_err(|e| DesignError::Numeric(e.to_string()))?;
    let ah = &bl.a - &bl.b1 * &d21p * &bl.c2;
    let bh = &bl.b1 * (DMatrix::identity(bl.m1(), bl.m1()) - &d21p * &bl.d21);
    for l in ah.complex_eigenvalues().iter().filter(|l| l.re.abs() <= AXIS_TOL * scale) {
        if bh.ncols() == 0 || pbh_wide(&ah, &bh, *l) <= RANK_TOL {
            return fail(
                "P21 has no zeros on the imaginary axis",
                format!(
                    "the path from w to y has a zero at s = {:.6} {:+.6}j (the plant has a pole there that \
                     the disturbance input cannot excite)",
                    l.re, l.im
                ),
            );
        }
    }
    Ok(())
}

/// An orthonormal completion: the columns of `u` (orthonormal) followed by a basis of the
/// rest of the space.
fn complete(u: &DMatrix<f64>) -> DMatrix<f64> {
    let (r, k) = u.shape();
    let mut m = DMatrix::zeros(r, k + r);
    m.view_mut((0, 0), (r, k)).copy_from(u);
    m.view_mut((0, k), (r, r)).copy_from(&DMatrix::identity(r, r));
    let q = m.qr().q();
    // The first k columns of Q span u (up to sign); the rest complete it.
    let mut out = DMatrix::zeros(r, r);
    out.view_mut((0, 0), (r, k)).copy_from(u);
    out.view_mut((0, k), (r, r - k)).copy_from(&q.view((0, k), (r, r - k)));
    out
}

/// The plant scaled so that D12 = [0; I], D21 = [0 I], with the maps back.
struct Normalized {
    bl: Blocks,
    /// u = tu ũ.
    tu: DMatrix<f64>,
    /// ỹ = ty y.
    ty: DMatrix<f64>,
}

fn invert(m: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    if m.is_empty() {
        return Ok(m.clone());
    }
    m.clone().try_inverse().ok_or_else(|| DesignError::Numeric(format!("{what} is singular")))
}

fn normalize(p: &GeneralizedPlant) -> Result<Normalized> {
    let bl = Blocks::of(p);
    let (m1, m2, p1, p2) = (bl.m1(), bl.m2(), bl.p1(), bl.p2());
    // D12 = U S V' (thin): Tu = V S⁻¹ makes D12 Tu = U; Θz = [U⊥'; U'] rotates U to [0; I].
    let svd = bl.d12.clone().svd(true, true);
    let (u, s, vt) = (svd.u.expect("asked for U"), svd.singular_values, svd.v_t.expect("asked for V'"));
    let tu = vt.transpose() * DMatrix::from_diagonal(&s.map(|x| 1.0 / x));
    let full = complete(&u);
    let mut theta_z = DMatrix::zeros(p1, p1);
    theta_z.view_mut((0, 0), (p1 - m2, p1)).copy_from(&full.view((0, m2), (p1, p1 - m2)).transpose());
    theta_z.view_mut((p1 - m2, 0), (m2, p1)).copy_from(&u.transpose());
    // D21 = U S V' (thin, V m1 × p2): Ty = S⁻¹ U' makes Ty D21 = V'; Θw' = [V⊥, V].
    let svd = bl.d21.clone().svd(true, true);
    let (u2, s2, v2t) = (svd.u.expect("asked for U"), svd.singular_values, svd.v_t.expect("asked for V'"));
    let ty = DMatrix::from_diagonal(&s2.map(|x| 1.0 / x)) * u2.transpose();
    let v2 = v2t.transpose();
    let full = complete(&v2);
    let mut theta_wt = DMatrix::zeros(m1, m1);
    theta_wt.view_mut((0, 0), (m1, m1 - p2)).copy_from(&full.view((0, p2), (m1, m1 - p2)));
    theta_wt.view_mut((0, m1 - p2), (m1, p2)).copy_from(&v2);
    let mut d12 = DMatrix::zeros(p1, m2);
    d12.view_mut((p1 - m2, 0), (m2, m2)).copy_from(&DMatrix::identity(m2, m2));
    let mut d21 = DMatrix::zeros(p2, m1);
    d21.view_mut((0, m1 - p2), (p2, p2)).copy_from(&DMatrix::identity(p2, p2));
    let out = Blocks {
        a: bl.a.clone(),
        b1: &bl.b1 * &theta_wt,
        b2: &bl.b2 * &tu,
        c1: &theta_z * &bl.c1,
        c2: &ty * &bl.c2,
        d11: &theta_z * &bl.d11 * &theta_wt,
        d12,
        d21,
        d22: DMatrix::zeros(p2, m2),
    };
    Ok(Normalized { bl: out, tu, ty })
}

/// σ̄ bound γ must exceed (condition (i)): max(σ̄[D1111 D1112], σ̄[D1111; D1121]).
fn d11_bound(nz: &Normalized) -> f64 {
    let b = &nz.bl;
    let (m1, m2, p1, p2) = (b.m1(), b.m2(), b.p1(), b.p2());
    let top = b.d11.view((0, 0), (p1 - m2, m1)).into_owned();
    let left = b.d11.view((0, 0), (p1, m1 - p2)).into_owned();
    norm(&top).max(norm(&left))
}

/// What the existence test keeps for building the controller.
struct Solution {
    x: DMatrix<f64>,
    y: DMatrix<f64>,
    f: DMatrix<f64>,
    l: DMatrix<f64>,
}

/// The existence conditions at γ; Err says which one fails.
fn solve_at(nz: &Normalized, gamma: f64) -> std::result::Result<Solution, String> {
    let b = &nz.bl;
    let (n, m1, m2, p1, p2) = (b.n(), b.m1(), b.m2(), b.p1(), b.p2());
    let g2 = gamma * gamma;
    if gamma <= d11_bound(nz) {
        return Err(format!("γ = {gamma} does not exceed the bound {} set by D11", d11_bound(nz)));
    }
    // R = D1•'D1• − diag(γ²I, 0), D1• = [D11 D12].
    let mut d1 = DMatrix::zeros(p1, m1 + m2);
    d1.view_mut((0, 0), (p1, m1)).copy_from(&b.d11);
    d1.view_mut((0, m1), (p1, m2)).copy_from(&b.d12);
    let mut r = d1.transpose() * &d1;
    for i in 0..m1 {
        r[(i, i)] -= g2;
    }
    let rinv = r.try_inverse().ok_or("R = D1•'D1• − γ²I is singular")?;
    let mut bb = DMatrix::zeros(n, m1 + m2);
    bb.view_mut((0, 0), (n, m1)).copy_from(&b.b1);
    bb.view_mut((0, m1), (n, m2)).copy_from(&b.b2);
    // H∞ = [A 0; −C1'C1 −A'] − [B; −C1'D1•] R⁻¹ [D1•'C1 B'].
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(&b.a);
    h.view_mut((n, 0), (n, n)).copy_from(&(-(b.c1.transpose() * &b.c1)));
    h.view_mut((n, n), (n, n)).copy_from(&(-b.a.transpose()));
    let mut left = DMatrix::zeros(2 * n, m1 + m2);
    left.view_mut((0, 0), (n, m1 + m2)).copy_from(&bb);
    left.view_mut((n, 0), (n, m1 + m2)).copy_from(&(-(b.c1.transpose() * &d1)));
    let mut right = DMatrix::zeros(m1 + m2, 2 * n);
    right.view_mut((0, 0), (m1 + m2, n)).copy_from(&(d1.transpose() * &b.c1));
    right.view_mut((0, n), (m1 + m2, n)).copy_from(&bb.transpose());
    h -= &left * &rinv * &right;
    let x = ric(&h).map_err(|e| format!("X∞: {e}"))?;
    min_eig_ok(&x).map_err(|v| format!("X∞ is not positive semidefinite (eigenvalue {v:.3e})"))?;

    // R̃ = D•1 D•1' − diag(γ²I, 0), D•1 = [D11; D21].
    let mut dc = DMatrix::zeros(p1 + p2, m1);
    dc.view_mut((0, 0), (p1, m1)).copy_from(&b.d11);
    dc.view_mut((p1, 0), (p2, m1)).copy_from(&b.d21);
    let mut rt = &dc * dc.transpose();
    for i in 0..p1 {
        rt[(i, i)] -= g2;
    }
    let rtinv = rt.try_inverse().ok_or("R̃ = D•1 D•1' − γ²I is singular")?;
    let mut cc = DMatrix::zeros(p1 + p2, n);
    cc.view_mut((0, 0), (p1, n)).copy_from(&b.c1);
    cc.view_mut((p1, 0), (p2, n)).copy_from(&b.c2);
    // J∞ = [A' 0; −B1B1' −A] − [C'; −B1D•1'] R̃⁻¹ [D•1B1' C].
    let mut j = DMatrix::zeros(2 * n, 2 * n);
    j.view_mut((0, 0), (n, n)).copy_from(&b.a.transpose());
    j.view_mut((n, 0), (n, n)).copy_from(&(-(&b.b1 * b.b1.transpose())));
    j.view_mut((n, n), (n, n)).copy_from(&(-&b.a));
    let mut left = DMatrix::zeros(2 * n, p1 + p2);
    left.view_mut((0, 0), (n, p1 + p2)).copy_from(&cc.transpose());
    left.view_mut((n, 0), (n, p1 + p2)).copy_from(&(-(&b.b1 * dc.transpose())));
    let mut right = DMatrix::zeros(p1 + p2, 2 * n);
    right.view_mut((0, 0), (p1 + p2, n)).copy_from(&(&dc * b.b1.transpose()));
    right.view_mut((0, n), (p1 + p2, n)).copy_from(&cc);
    j -= &left * &rtinv * &right;
    let y = ric(&j).map_err(|e| format!("Y∞: {e}"))?;
    min_eig_ok(&y).map_err(|v| format!("Y∞ is not positive semidefinite (eigenvalue {v:.3e})"))?;

    let rho = if n == 0 {
        0.0
    } else {
        (&x * &y).complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max)
    };
    if rho >= g2 {
        return Err(format!("ρ(X∞Y∞) = {rho:.6e} is not below γ² = {g2:.6e}"));
    }
    let f = -(&rinv * (d1.transpose() * &b.c1 + bb.transpose() * &x));
    let l = -((&b.b1 * dc.transpose() + &y * cc.transpose()) * &rtinv);
    Ok(Solution { x, y, f, l })
}

/// Ok when the smallest eigenvalue of a symmetric matrix is ≥ −PSD_TOL (1 + ‖M‖); else that eigenvalue.
fn min_eig_ok(m: &DMatrix<f64>) -> std::result::Result<(), f64> {
    if m.is_empty() {
        return Ok(());
    }
    let e = m.clone().symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.iter().fold(0.0f64, |a, v| a.max(v.abs())));
    if lo >= -PSD_TOL * (1.0 + hi) { Ok(()) } else { Err(lo) }
}

/// Cholesky factor L (M = L L') of a symmetric positive definite matrix.
fn chol(m: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    if m.is_empty() {
        return Ok(m.clone());
    }
    m.clone()
        .cholesky()
        .map(|c| c.l())
        .ok_or_else(|| DesignError::Numeric(format!("{what} is not positive definite")))
}

/// The central controller of the normalised plant at γ from its Riccati solutions.
fn central(nz: &Normalized, gamma: f64, s: &Solution) -> Result<Lti> {
    let b = &nz.bl;
    let (n, m1, m2, p1, p2) = (b.n(), b.m1(), b.m2(), b.p1(), b.p2());
    let g2 = gamma * gamma;
    let d = &b.d11;
    let d1111 = d.view((0, 0), (p1 - m2, m1 - p2)).into_owned();
    let d1112 = d.view((0, m1 - p2), (p1 - m2, p2)).into_owned();
    let d1121 = d.view((p1 - m2, 0), (m2, m1 - p2)).into_owned();
    let d1122 = d.view((p1 - m2, m1 - p2), (m2, p2)).into_owned();
    let eye = |k: usize| DMatrix::<f64>::identity(k, k);
    let inv_a = invert(&(eye(p1 - m2) * g2 - &d1111 * d1111.transpose()), "γ²I − D1111 D1111'")?;
    let inv_b = invert(&(eye(m1 - p2) * g2 - d1111.transpose() * &d1111), "γ²I − D1111' D1111")?;
    let dh11 = -(&d1121 * d1111.transpose() * &inv_a * &d1112) - &d1122;
    let dh12 =
        chol(&(eye(m2) - &d1121 * &inv_b * d1121.transpose()), "I − D1121 (γ²I − D1111'D1111)⁻¹ D1121'")?;
    let dh21 =
        chol(&(eye(p2) - d1112.transpose() * &inv_a * &d1112), "I − D1112' (γ²I − D1111D1111')⁻¹ D1112")?
            .transpose();
    let f12 = s.f.view((m1 - p2, 0), (p2, n)).into_owned();
    let f2 = s.f.view((m1, 0), (m2, n)).into_owned();
    let l12 = s.l.view((0, p1 - m2), (n, m2)).into_owned();
    let l2 = s.l.view((0, p1), (n, p2)).into_owned();
    let z = invert(&(eye(n) - &s.y * &s.x / g2), "I − γ⁻² Y∞ X∞")?;
    let dh12inv = invert(&dh12, "D̂12")?;
    let dh21inv = invert(&dh21, "D̂21")?;
    let bh2 = &z * (&b.b2 + &l12) * &dh12;
    let ch2 = -(&dh21 * (&b.c2 + &f12));
    let bh1 = -(&z * &l2) + &bh2 * &dh12inv * &dh11;
    let ch1 = &f2 + &dh11 * &dh21inv * &ch2;
    let mut bb = DMatrix::zeros(n, m1 + m2);
    bb.view_mut((0, 0), (n, m1)).copy_from(&b.b1);
    bb.view_mut((0, m1), (n, m2)).copy_from(&b.b2);
    let ah = &b.a + &bb * &s.f + &bh1 * &dh21inv * &ch2;
    // Back to the plant's own u and y: K = Tu K̃ Ty.
    let k = Lti { a: ah, b: &bh1 * &nz.ty, c: &nz.tu * ch1, d: &nz.tu * dh11 * &nz.ty };
    if !k.a.iter().chain(k.b.iter()).chain(k.c.iter()).chain(k.d.iter()).all(|v| v.is_finite()) {
        return Err(DesignError::Numeric(format!("the central controller at γ = {gamma} is not finite")));
    }
    Ok(k)
}

/// Whether γ is feasible for the plant (existence conditions only): the inner error says
/// which condition fails.
pub fn feasible(
    p: &GeneralizedPlant,
    gamma: f64,
) -> Result<std::result::Result<(), crate::error::InfeasibleAt>> {
    let nz = normalize(p)?;
    Ok(solve_at(&nz, gamma).map(|_| ()).map_err(|reason| crate::error::InfeasibleAt { gamma, reason }))
}

/// The central controller at a given feasible γ.
pub fn controller_at(p: &GeneralizedPlant, gamma: f64) -> Result<Lti> {
    check_assumptions(p)?;
    let nz = normalize(p)?;
    let s = solve_at(&nz, gamma).map_err(|reason| DesignError::Infeasible { gamma_max: gamma, reason })?;
    central(&nz, gamma, &s)
}

/// γ-iteration: the smallest feasible γ to `search.tolerance`, and the central controller there.
pub fn synthesize(p: &GeneralizedPlant, search: &GammaSearch) -> Result<Synthesis> {
    if !(search.tolerance > 0.0 && search.tolerance < 1.0) {
        return Err(DesignError::Numeric(format!(
            "gamma tolerance must lie in (0, 1), got {}",
            search.tolerance
        )));
    }
    check_assumptions(p)?;
    let nz = normalize(p)?;
    let mut lo = d11_bound(&nz);
    let mut iterations = 0;
    let mut hi = (2.0 * lo).max(1.0);
    let mut last_reason;
    let mut best = loop {
        iterations += 1;
        match solve_at(&nz, hi) {
            Ok(s) => break s,
            Err(reason) => {
                last_reason = reason;
                lo = hi;
                hi *= 2.0;
                if hi > search.gamma_max {
                    return Err(DesignError::Infeasible { gamma_max: search.gamma_max, reason: last_reason });
                }
            }
        }
    };
    while hi - lo > search.tolerance * hi {
        let mid = 0.5 * (lo + hi);
        iterations += 1;
        match solve_at(&nz, mid) {
            Ok(s) => {
                best = s;
                hi = mid;
            }
            Err(_) => lo = mid,
        }
    }
    let controller_gamma = hi * search.controller_factor.max(1.0);
    if controller_gamma > hi {
        best = solve_at(&nz, controller_gamma).map_err(|reason| DesignError::Infeasible {
            gamma_max: controller_gamma,
            reason: format!("at the controller's γ {controller_gamma}: {reason}"),
        })?;
    }
    let controller = central(&nz, controller_gamma, &best)?;
    Ok(Synthesis { gamma: hi, gamma_infeasible: lo, iterations, controller_gamma, controller })
}

/// The closed loop of the plant with controller `k` (u = K y): w → z.
pub fn close(p: &GeneralizedPlant, k: &Lti) -> Lti {
    let b = Blocks::of(p);
    let (n, nk) = (b.n(), k.order());
    let mut a = DMatrix::zeros(n + nk, n + nk);
    a.view_mut((0, 0), (n, n)).copy_from(&(&b.a + &b.b2 * &k.d * &b.c2));
    a.view_mut((0, n), (n, nk)).copy_from(&(&b.b2 * &k.c));
    a.view_mut((n, 0), (nk, n)).copy_from(&(&k.b * &b.c2));
    a.view_mut((n, n), (nk, nk)).copy_from(&k.a);
    let mut bm = DMatrix::zeros(n + nk, b.m1());
    bm.view_mut((0, 0), (n, b.m1())).copy_from(&(&b.b1 + &b.b2 * &k.d * &b.d21));
    bm.view_mut((n, 0), (nk, b.m1())).copy_from(&(&k.b * &b.d21));
    let mut c = DMatrix::zeros(b.p1(), n + nk);
    c.view_mut((0, 0), (b.p1(), n)).copy_from(&(&b.c1 + &b.d12 * &k.d * &b.c2));
    c.view_mut((0, n), (b.p1(), nk)).copy_from(&(&b.d12 * &k.c));
    Lti { a, b: bm, c, d: &b.d11 + &b.d12 * &k.d * &b.d21 }
}

/// ‖G‖∞ of a stable system by bisection on the Hamiltonian test, to relative `tol`.
pub fn hinf_norm(g: &Lti, tol: f64) -> f64 {
    let n = g.order();
    let dn = norm(&g.d);
    // Below the norm when the Hamiltonian has imaginary-axis eigenvalues.
    let below = |gamma: f64| -> bool {
        if gamma <= dn {
            return true;
        }
        if n == 0 {
            return false;
        }
        let m = g.inputs();
        let r = DMatrix::<f64>::identity(m, m) * (gamma * gamma) - g.d.transpose() * &g.d;
        let Some(ri) = r.try_inverse() else { return true };
        let a = &g.a + &g.b * &ri * g.d.transpose() * &g.c;
        let p = g.outputs();
        let q = g.c.transpose() * (DMatrix::identity(p, p) + &g.d * &ri * g.d.transpose()) * &g.c;
        let mut h = DMatrix::zeros(2 * n, 2 * n);
        h.view_mut((0, 0), (n, n)).copy_from(&a);
        h.view_mut((0, n), (n, n)).copy_from(&(&g.b * &ri * g.b.transpose()));
        h.view_mut((n, 0), (n, n)).copy_from(&(-q));
        h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
        let scale = 1.0 + norm(&h);
        h.complex_eigenvalues().iter().any(|l| l.re.abs() < 1e-8 * scale)
    };
    let (mut lo, mut hi) = (dn, dn.max(1e-12) * 2.0);
    while below(hi) {
        lo = hi;
        hi *= 2.0;
        if hi > 1e12 {
            return f64::INFINITY;
        }
    }
    while hi - lo > tol * hi {
        let mid = 0.5 * (lo + hi);
        if below(mid) { lo = mid } else { hi = mid }
    }
    hi
}
