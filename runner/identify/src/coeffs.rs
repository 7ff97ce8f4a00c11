//! The force-coefficient fits of docs/model.md §3 on the static vehicle (paper §III-D, §III-E):
//! cavitator C_X(δc) = a0 + a2 δc², C_Z(δc) = a1 δc (+ a3 δc³) on A_c, and fin
//! C_L = C_Lα α, C_D = C_Dα2 α² on A_f, with α = δf on the strut. Forces are normalised
//! by ½ρV² and the area; each fit also gives the per-deflection mean ± std of Figs. 5–6.

use super::Options;
use super::data::{Point, RunData};
use super::lsq::{Fit, fit_in_time as fit};
use model::error::{Error, Result};
use serde::Serialize;

/// A fitted value and its standard error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    pub value: f64,
    pub std_err: f64,
}

impl Estimate {
    fn of(f: &Fit, i: usize) -> Self {
        Self { value: f.params[i], std_err: f.std_err[i] }
    }
}

/// Measured coefficients binned by deflection: mean ± standard deviation per bin.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Binned {
    /// Bin centres, degrees.
    pub deflection_deg: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: Vec<usize>,
}

/// The cavitator's fits.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CavitatorId {
    /// C_X at zero deflection; only with absolute forces (a no-flow zero), else `None`.
    pub a0: Option<Estimate>,
    pub a1: Estimate,
    pub a2: Estimate,
    /// The cubic term, when fitted.
    pub a3: Option<Estimate>,
    /// C_Z's constant (≈ 0 for absolute forces; the tare's offset otherwise).
    pub cz_offset: Estimate,
    /// Samples used, and the deflection range they cover, degrees.
    pub samples: usize,
    pub range_deg: (f64, f64),
    /// C_X (absolute, or up to a constant) and C_Z per deflection.
    pub cx_points: Binned,
    pub cz_points: Binned,
    pub cx_residual_std: f64,
    pub cz_residual_std: f64,
}

/// The fins' fits (both fins on A_f).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FinId {
    pub cl_alpha: Estimate,
    pub cd_alpha2: Estimate,
    pub samples: usize,
    pub range_deg: (f64, f64),
    /// C_L and C_D (up to the cavitator's constant drag) per angle of attack.
    pub cl_points: Binned,
    pub cd_points: Binned,
    /// The constants the fits carried (removed from `cd_points`).
    pub cl_offset: f64,
    pub cd_offset: f64,
    pub cl_residual_std: f64,
    pub cd_residual_std: f64,
}

/// One surface's samples: deflection from rest, and the forces, with the other surface
/// at rest and the gust off.
struct Selected<'a> {
    points: Vec<(&'a Point, &'a RunData, f64)>,
}

/// A surface is "at rest" within this of its trim deflection (recorded angles carry 1e-4°).
const REST_RAD: f64 = 0.02 * std::f64::consts::PI / 180.0;
/// A surface "moved" in the data when it went this far from rest.
const MOVED_RAD: f64 = 0.25 * std::f64::consts::PI / 180.0;

fn select<'a>(runs: &'a [RunData], cav: bool) -> Selected<'a> {
    let mut points = Vec::new();
    for r in runs {
        for p in &r.points {
            let (moving, other) = if cav {
                (p.cav - r.rest_cav, p.fin - r.rest_fin)
            } else {
                (p.fin - r.rest_fin, p.cav - r.rest_cav)
            };
            if !p.gust_on && other.abs() < REST_RAD {
                points.push((p, r, moving));
            }
        }
    }
    Selected { points }
}

impl Selected<'_> {
    fn moved(&self) -> usize {
        self.points.iter().filter(|(_, _, d)| d.abs() > MOVED_RAD).count()
    }

    fn range_deg(&self) -> (f64, f64) {
        let lo = self.points.iter().map(|(_, _, d)| *d).fold(f64::INFINITY, f64::min);
        let hi = self.points.iter().map(|(_, _, d)| *d).fold(f64::NEG_INFINITY, f64::max);
        (lo.to_degrees(), hi.to_degrees())
    }

    /// Refuses too few points and a range too narrow, naming the surface and what to record.
    fn check(&self, what: &str, scenario: &str, opts: &Options) -> Result<()> {
        let moved = self.moved();
        if moved < opts.min_points {
            return Err(Error::Config(format!(
                "{what} fit: too few points: {moved} samples with the {what} deflected and the other surface at rest, \
                 gust off (needs at least {}); record {scenario}",
                opts.min_points
            )));
        }
        let (lo, hi) = self.range_deg();
        let need = opts.min_range_deg;
        if lo > -need || hi < need {
            return Err(Error::Config(format!(
                "{what} fit: the deflection range {lo:.2}°..{hi:.2}° is too narrow to fit (needs at least \
                 ±{need}° both ways); sweep the {what} across its range"
            )));
        }
        Ok(())
    }
}

/// Mean ± std of `y` in bins of `width` (rad) of `x`; bins with fewer than 3 samples are left out.
fn bin(x: &[f64], y: &[f64], width: f64) -> Binned {
    let mut acc: std::collections::BTreeMap<i64, (f64, f64, usize)> = Default::default();
    for (xi, yi) in x.iter().zip(y) {
        let e = acc.entry((xi / width).round() as i64).or_default();
        e.0 += yi;
        e.1 += yi * yi;
        e.2 += 1;
    }
    let mut b = Binned::default();
    for (k, (s, s2, n)) in acc {
        if n < 3 {
            continue;
        }
        let mean = s / n as f64;
        b.deflection_deg.push((k as f64 * width).to_degrees());
        b.mean.push(mean);
        b.std.push(((s2 / n as f64 - mean * mean).max(0.0) * n as f64 / (n - 1) as f64).sqrt());
        b.count.push(n);
    }
    b
}

/// Whether the cavitator moved in these runs (a fit is attempted only then).
pub fn cavitator_moved(runs: &[RunData]) -> bool {
    select(runs, true).moved() > 0
}

/// Whether the fin moved in these runs.
pub fn fin_moved(runs: &[RunData]) -> bool {
    select(runs, false).moved() > 0
}

/// Fits the cavitator coefficients (docs/model.md §3 polynomial form) by least squares.
pub fn cavitator(runs: &[RunData], area: f64, opts: &Options) -> Result<CavitatorId> {
    let sel = select(runs, true);
    sel.check("cavitator", "scenarios/characterise/cavitator_sweep.rhai", opts)?;
    let absolute = runs.iter().all(|r| r.absolute);
    let d: Vec<f64> = sel.points.iter().map(|(_, _, d)| *d).collect();
    let cx: Vec<f64> = sel.points.iter().map(|(p, r, _)| -p.x / (r.qbar * area)).collect();
    let cz: Vec<f64> = sel.points.iter().map(|(p, r, _)| p.z_cav / (r.qbar * area)).collect();
    let rows_x: Vec<Vec<f64>> = d.iter().map(|d| vec![1.0, d * d]).collect();
    let fx = fit(&rows_x, &cx, "cavitator C_X")?;
    let rows_z: Vec<Vec<f64>> =
        d.iter().map(|d| if opts.cav_cubic { vec![1.0, *d, d * d * d] } else { vec![1.0, *d] }).collect();
    let fz = fit(&rows_z, &cz, "cavitator C_Z")?;
    let w = opts.bin_deg.to_radians();
    // Without absolute forces C_X is known up to a constant: show it relative to its value at 0.
    let shift = if absolute { 0.0 } else { fx.params[0] };
    let cx_rel: Vec<f64> = cx.iter().map(|c| c - shift).collect();
    let cz_rel: Vec<f64> = cz.iter().map(|c| c - fz.params[0]).collect();
    Ok(CavitatorId {
        a0: absolute.then(|| Estimate::of(&fx, 0)),
        a1: Estimate::of(&fz, 1),
        a2: Estimate::of(&fx, 1),
        a3: opts.cav_cubic.then(|| Estimate::of(&fz, 2)),
        cz_offset: Estimate::of(&fz, 0),
        samples: d.len(),
        range_deg: sel.range_deg(),
        cx_points: bin(&d, &cx_rel, w),
        cz_points: bin(&d, &cz_rel, w),
        cx_residual_std: fx.residual_std,
        cz_residual_std: fz.residual_std,
    })
}

/// Fits the fin lift slope and drag coefficient against the angle of attack α = δf.
pub fn fin(runs: &[RunData], area: f64, opts: &Options) -> Result<FinId> {
    let sel = select(runs, false);
    sel.check("fin", "scenarios/characterise/fin_sweep.rhai", opts)?;
    let a: Vec<f64> = sel.points.iter().map(|(_, _, d)| *d).collect();
    let cl: Vec<f64> = sel.points.iter().map(|(p, r, _)| -p.z_fin / (r.qbar * area)).collect();
    let cd: Vec<f64> = sel.points.iter().map(|(p, r, _)| -p.x / (r.qbar * area)).collect();
    let fl = fit(&a.iter().map(|a| vec![1.0, *a]).collect::<Vec<_>>(), &cl, "fin C_L")?;
    let fd = fit(&a.iter().map(|a| vec![1.0, a * a]).collect::<Vec<_>>(), &cd, "fin C_D")?;
    let w = opts.bin_deg.to_radians();
    let cl_rel: Vec<f64> = cl.iter().map(|c| c - fl.params[0]).collect();
    let cd_rel: Vec<f64> = cd.iter().map(|c| c - fd.params[0]).collect();
    Ok(FinId {
        cl_alpha: Estimate::of(&fl, 1),
        cd_alpha2: Estimate::of(&fd, 1),
        samples: a.len(),
        range_deg: sel.range_deg(),
        cl_points: bin(&a, &cl_rel, w),
        cd_points: bin(&a, &cd_rel, w),
        cl_offset: fl.params[0],
        cd_offset: fd.params[0],
        cl_residual_std: fl.residual_std,
        cd_residual_std: fd.residual_std,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tared run (no no-flow zero): the forces carry unknown constants.
    fn tared_run(a: [f64; 4], qbar: f64, area: f64) -> RunData {
        let points = (0..4000)
            .map(|k| {
                let t = k as f64 * 0.005;
                let d = 0.15 * (std::f64::consts::TAU * 0.5 * t).sin();
                let cx = a[0] + a[2] * d * d;
                let cz = a[1] * d + a[3] * d * d * d;
                Point {
                    t,
                    cav: d,
                    cav_cmd: d,
                    x: -qbar * area * cx + 3.1,
                    z_cav: qbar * area * cz - 0.7,
                    ..Point::default()
                }
            })
            .collect();
        RunData {
            path: "tared.mcap".into(),
            scenario: "s".into(),
            backend: "rig".into(),
            points,
            absolute: false,
            qbar,
            speed: 4.39,
            rest_cav: 0.0,
            rest_fin: 0.0,
        }
    }

    #[test]
    fn tared_forces_fit_everything_but_the_axial_constant() {
        let (qbar, area) = (9636.05, 1.2566e-3);
        let runs = [tared_run([0.95, 0.86, -0.7, -0.5], qbar, area)];
        let c = cavitator(&runs, area, &Options::default()).unwrap();
        assert!(c.a0.is_none(), "a0 needs absolute forces");
        assert!((c.a1.value - 0.86).abs() < 1e-9 && (c.a2.value + 0.7).abs() < 1e-9, "{c:?}");
        assert!((c.a3.unwrap().value + 0.5).abs() < 1e-6, "{c:?}");
        assert!((c.cz_offset.value + 0.7 / (qbar * area)).abs() < 1e-9);
        // The binned C_X is shown relative to its value at zero deflection.
        let zero = c.cx_points.deflection_deg.iter().position(|d| d.abs() < 1e-9).unwrap();
        assert!(c.cx_points.mean[zero].abs() < 1e-4, "{:?}", c.cx_points);
        let e = fin(&runs, area, &Options::default()).unwrap_err().to_string();
        assert!(e.contains("fin fit: too few points: 0 samples"), "{e}");
    }
}
