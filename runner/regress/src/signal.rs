//! Baseline comparison of the θ signal: a band of
//! max(abs, rel·|baseline|) around the stored trace, and a lead/lag allowance — the run
//! passes when some single time shift within ±lag keeps every compared sample inside the
//! band. The run is aligned to the baseline's sample times by linear interpolation.

use super::baseline::{TraceBaseline, TraceSettings};
use super::trace::{STORED_RESOLUTION_DEG, interpolate};

/// Most shifts tried within the allowance (the grid is the run's sample period or finer).
const MAX_SHIFTS: usize = 401;

/// The outcome of comparing one run's θ with its baseline trace.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceComparison {
    pub ok: bool,
    pub settings: TraceSettings,
    /// The shift that fits best: the run is compared at t + shift, s.
    pub best_shift_s: f64,
    /// At that shift, the largest |Δθ| beyond the band, deg (≤ 0 when inside).
    pub worst_excess_deg: f64,
    /// Where that was: baseline time, measured θ, baseline θ and the band's half-width there, deg.
    pub at_s: f64,
    pub measured_deg: f64,
    pub baseline_deg: f64,
    pub allowed_deg: f64,
    /// Baseline samples compared at the best shift.
    pub compared: usize,
    /// Baseline and run durations, s.
    pub baseline_end_s: f64,
    pub run_end_s: f64,
}

impl TraceComparison {
    /// One line for a report.
    pub fn message(&self) -> String {
        let s = &self.settings;
        if self.ok {
            return format!(
                "θ within ±max({}°, {}%) of the baseline trace at shift {:+.3} s (allowance ±{} s)",
                s.abs_deg,
                s.rel * 100.0,
                self.best_shift_s,
                s.lag_s
            );
        }
        if self.compared > 0 && self.worst_excess_deg <= 0.0 {
            return format!(
                "θ trace length changed: baseline {:.3} s, run {:.3} s (allowance ±{} s)",
                self.baseline_end_s, self.run_end_s, s.lag_s
            );
        }
        if self.compared == 0 {
            return format!(
                "θ trace: nothing to compare (baseline {:.3} s, run {:.3} s)",
                self.baseline_end_s, self.run_end_s
            );
        }
        format!(
            "θ trace left the band ±max({}°, {}%) for every shift within ±{} s; best shift {:+.3} s: at \
             t = {:.3} s θ = {:.4}° against baseline {:.4}° (allowed ±{:.4}°, {:.4}° beyond)",
            s.abs_deg,
            s.rel * 100.0,
            s.lag_s,
            self.best_shift_s,
            self.at_s,
            self.measured_deg,
            self.baseline_deg,
            self.allowed_deg,
            self.worst_excess_deg
        )
    }
}

/// The worst point at one shift: (excess, index, measured, allowed) and the count compared.
fn at_shift(
    t: &[f64],
    y: &[f64],
    base: &TraceBaseline,
    s: &TraceSettings,
    shift: f64,
) -> Option<(f64, usize, f64, f64, usize)> {
    let mut worst: Option<(f64, usize, f64, f64)> = None;
    let mut n = 0;
    for (i, b) in base.theta_deg.iter().enumerate() {
        let Some(m) = interpolate(t, y, base.t(i) + shift) else { continue };
        n += 1;
        let allowed = s.abs_deg.max(s.rel * b.abs()) + STORED_RESOLUTION_DEG;
        let excess = (m - b).abs() - allowed;
        if worst.is_none_or(|w| excess > w.0) {
            worst = Some((excess, i, m, allowed));
        }
    }
    worst.map(|(e, i, m, a)| (e, i, m, a, n))
}

/// Compares the run's θ − θ0 (deg, at times `t`) with the baseline trace.
pub fn compare_trace(
    t: &[f64],
    theta_deg: &[f64],
    base: &TraceBaseline,
    s: &TraceSettings,
) -> TraceComparison {
    let run_end_s = t.last().copied().unwrap_or(0.0);
    let baseline_end_s = base.t(base.theta_deg.len().saturating_sub(1));
    let period = if t.len() > 1 { (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64 } else { 1e-3 };
    let grid = period.max(2.0 * s.lag_s / (MAX_SHIFTS - 1) as f64).max(1e-4);
    let half = (s.lag_s / grid).floor() as i64;
    // Zero first, then outwards, so a tie keeps the smallest shift.
    let shifts = std::iter::once(0.0).chain((1..=half).flat_map(|k| [k as f64 * grid, -(k as f64) * grid]));
    let mut best: Option<(f64, f64, usize, f64, f64, usize)> = None;
    for shift in shifts {
        if let Some((e, i, m, a, n)) = at_shift(t, theta_deg, base, s, shift)
            && best.is_none_or(|b| e < b.0)
        {
            best = Some((e, shift, i, m, a, n));
        }
    }
    // A run shorter or longer than the baseline by more than the allowance has changed.
    let lengths_match = (run_end_s - baseline_end_s).abs() <= s.lag_s + 0.5 / base.rate_hz;
    match best {
        None => TraceComparison {
            ok: false,
            settings: *s,
            best_shift_s: 0.0,
            worst_excess_deg: f64::INFINITY,
            at_s: 0.0,
            measured_deg: f64::NAN,
            baseline_deg: f64::NAN,
            allowed_deg: f64::NAN,
            compared: 0,
            baseline_end_s,
            run_end_s,
        },
        Some((e, shift, i, m, a, n)) => TraceComparison {
            ok: e <= 0.0 && lengths_match,
            settings: *s,
            best_shift_s: shift,
            worst_excess_deg: e,
            at_s: base.t(i),
            measured_deg: m,
            baseline_deg: base.theta_deg[i],
            allowed_deg: a,
            compared: n,
            baseline_end_s,
            run_end_s,
        },
    }
}
