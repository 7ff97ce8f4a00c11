//! The loop report laid out for a terminal (docs/model.md §10): a small margins table.

use super::{COMPLEMENTARY_ABOVE_HZ, LoopReport, SENSITIVITY_LOW_RAD_S};
use std::fmt::Write;

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map_or_else(|| "∞".to_string(), |x| format!("{x:.prec$}"))
}

impl LoopReport {
    /// Margins of both loops and the inner loop's sensitivities.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "loop  controller {} ({})  T = {} s  delay {} s ({} samples)  servo ω = {} rad/s ζ = {}",
            self.controller,
            self.controller_hash,
            self.sample_time_s,
            self.delay_s,
            self.delay_samples,
            self.actuator.omega_rad_s,
            self.actuator.zeta
        );
        let _ = writeln!(s, "          stable  GM       GM dB   at rad/s   PM deg   at rad/s");
        let rows = [
            ("inner", self.inner.stable, &self.inner.margins),
            ("outer", self.outer.stable, &self.outer.margins),
        ];
        for (name, stable, m) in rows {
            let db = m.gain_margin.map(|g| 20.0 * g.log10());
            let _ = writeln!(
                s,
                "  {name}   {:<6}  {:<7}  {:<6}  {:<9}  {:<7}  {}",
                if stable { "yes" } else { "NO" },
                opt(m.gain_margin, 3),
                opt(db, 2),
                opt(m.gain_margin_rad_s, 3),
                opt(m.phase_margin_deg, 1),
                opt(m.phase_margin_rad_s, 3)
            );
        }
        let i = &self.inner;
        let _ = writeln!(
            s,
            "  inner |S| peak {:.3}  |S|({SENSITIVITY_LOW_RAD_S} rad/s) {:.4}  |S| = 1 at {} Hz  \
             max |T| above {COMPLEMENTARY_ABOVE_HZ} Hz {}",
            i.sensitivity_peak,
            i.sensitivity_low,
            opt(i.sensitivity_crossing_hz, 3),
            opt(i.complementary_max_above_6hz, 3)
        );
        s
    }
}
