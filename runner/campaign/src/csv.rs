//! A run's samples and its nonlinear prediction as CSV (`hssv run --csv DIR`): one row per
//! recorded sample at the plan's recording rate, angles in degrees, for plotting θ against
//! its prediction without reading MCAP.

use model::{Error, Result};
use sim::engine::Sample;
use std::fmt::Write as _;
use std::path::Path;

/// The header row: time, then each signal with its prediction beside it.
pub const HEADER: &str = "t_s,theta_ref_deg,theta_deg,theta_pred_deg,q_deg_s,q_pred_deg_s,cav_deg,cav_pred_deg,\
cav_cmd_deg,fin_deg,fin_pred_deg,gust_on";

/// The CSV text of `trace` with `prediction` (matched by sample time; a missing prediction
/// leaves its cells empty), one row each 1/`rate_hz` s.
pub fn to_csv(trace: &[Sample], prediction: &[Sample], rate_hz: f64) -> String {
    let mut out = String::with_capacity(64 + trace.len() * 40);
    out.push_str(HEADER);
    out.push('\n');
    let period = if rate_hz.is_finite() && rate_hz > 0.0 { 1.0 / rate_hz } else { 0.0 };
    let mut next_t = f64::NEG_INFINITY;
    let mut j = 0;
    let d = |x: f64| x.to_degrees();
    for s in trace {
        if s.t + 1e-9 < next_t {
            continue;
        }
        next_t = if next_t.is_finite() { next_t + period } else { s.t + period };
        while prediction.get(j).is_some_and(|p| p.t < s.t - 1e-9) {
            j += 1;
        }
        let p = prediction.get(j).filter(|p| (p.t - s.t).abs() <= 1e-9);
        let pred = |f: fn(&Sample) -> f64| p.map(|p| format!("{:.6}", d(f(p)))).unwrap_or_default();
        let _ = writeln!(
            out,
            "{:.4},{:.6},{:.6},{},{:.6},{},{:.6},{},{:.6},{:.6},{},{}",
            s.t,
            d(s.theta_ref),
            d(s.obs.state.theta),
            pred(|p| p.obs.state.theta),
            d(s.obs.state.q),
            pred(|p| p.obs.state.q),
            d(s.obs.surfaces.cav),
            pred(|p| p.obs.surfaces.cav),
            d(s.cmd.cav),
            d(s.obs.surfaces.fin),
            pred(|p| p.obs.surfaces.fin),
            u8::from(s.gust.on)
        );
    }
    out
}

/// Writes `stem.csv` in `dir`; returns its path.
pub fn write(
    dir: &Path,
    stem: &str,
    trace: &[Sample],
    prediction: &[Sample],
    rate_hz: f64,
) -> Result<std::path::PathBuf> {
    let path = dir.join(format!("{stem}.csv"));
    std::fs::write(&path, to_csv(trace, prediction, rate_hz))
        .map_err(|source| Error::Io { path: path.display().to_string(), source })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, theta: f64) -> Sample {
        let mut s = Sample { t, ..Sample::default() };
        s.obs.state.theta = theta;
        s
    }

    #[test]
    fn rows_come_at_the_recording_rate_with_the_prediction_beside() {
        let trace: Vec<Sample> = (0..1000).map(|k| sample(k as f64 * 1e-3, 0.01)).collect();
        let pred: Vec<Sample> = (0..1000).map(|k| sample(k as f64 * 1e-3, 0.02)).collect();
        let text = to_csv(&trace, &pred[..500], 100.0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], HEADER);
        assert_eq!(lines.len(), 1 + 100, "1 s at 100 Hz");
        let first: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(first.len(), HEADER.split(',').count());
        assert_eq!((first[2], first[3]), ("0.572958", "1.145916"));
        // Past the end of the prediction its cells are empty, not zero.
        let last: Vec<&str> = lines[100].split(',').collect();
        assert_eq!((last[0], last[3]), ("0.9900", ""));
    }
}
