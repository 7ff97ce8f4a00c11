//! The metric catalogue: docs/model.md §12's stored names, each with the words a reader sees,
//! its unit and meaning; expectations, reports and the dashboard all name a metric from here.

/// One stored metric: its name (units in the name), label, unit and meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MetricInfo {
    pub name: &'static str,
    /// The metric in words for a reader, without its unit (`largest overshoot`).
    pub label: &'static str,
    /// `deg`, `%`, `s`, `us`, `ms`, `N`, `dB`, `deg/s`, `count`, `ratio` or `1` (a fraction).
    pub unit: &'static str,
    /// Computed per pitch step and stored as the worst over the steps in scope.
    pub per_step: bool,
    pub description: &'static str,
}

impl MetricInfo {
    /// The unit as printed beside a value: `µs` for `us`, nothing for a count, a ratio or a
    /// fraction (their values say it).
    pub fn symbol(&self) -> &'static str {
        match self.unit {
            "us" => "µs",
            "count" | "ratio" | "1" => "",
            u => u,
        }
    }

    /// A count of things (printed as an integer).
    pub fn is_count(&self) -> bool {
        self.unit == "count"
    }

    /// The values the metric can take (docs/model.md §12): magnitudes, times, counts, ratios and
    /// percentages are never negative, a fit is at most 100 %, a fraction within 0 to 1, a
    /// phase margin within ±180° and a gain margin in dB of either sign (§10).
    pub fn range(&self) -> (f64, f64) {
        match self.unit {
            "%" if self.name.starts_with("fit_") => (f64::NEG_INFINITY, 100.0),
            "deg" if self.name.ends_with("phase_margin_deg") => (-180.0, 180.0),
            "1" => (0.0, 1.0),
            "%" | "deg" | "s" | "count" | "deg/s" | "us" | "ms" | "ratio" => (0.0, f64::INFINITY),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }
}

const fn m(
    name: &'static str,
    label: &'static str,
    unit: &'static str,
    per_step: bool,
    description: &'static str,
) -> MetricInfo {
    MetricInfo { name, label, unit, per_step, description }
}

/// The stored metric names of docs/model.md §12. Expectation bounds are in these units (not radians).
pub const METRIC_NAMES: &[MetricInfo] = &[
    m("tracking_rms_deg", "tracking error RMS", "deg", false, "RMS of θ_ref − θ"),
    m("overshoot_pct_max", "largest overshoot", "%", true, "largest overshoot of a pitch step"),
    m("rise_time_s_max", "longest rise time", "s", true, "longest 10–90% rise time of a pitch step"),
    m(
        "settling_time_s_max",
        "longest settling time",
        "s",
        true,
        "longest settling time into the settling band (default 2% of the step, at least 0.1°); absent when a step did not settle",
    ),
    m(
        "steady_state_error_deg_max",
        "largest steady-state error",
        "deg",
        true,
        "largest mean |error| over the last 20% of a step",
    ),
    m(
        "unsettled_steps",
        "unsettled steps",
        "count",
        false,
        "pitch steps that never stayed inside the settling band before they ended",
    ),
    m("gust_pitch_rms_deg", "pitch RMS in the gust", "deg", false, "RMS of θ while the gust generator is on"),
    m(
        "gust_pitch_p2p_deg",
        "pitch peak to peak in the gust",
        "deg",
        false,
        "peak-to-peak θ while the gust generator is on",
    ),
    m("cav_deflection_max_deg", "largest cavitator deflection", "deg", false, "largest |δc|"),
    m(
        "saturation_fraction",
        "fraction of time saturated",
        "1",
        false,
        "fraction of the time the cavitator is at its limit",
    ),
    m("cav_rate_max_deg_s", "largest cavitator rate", "deg/s", false, "largest |dδc/dt|"),
    m(
        "gust_response_amp_deg",
        "gust response amplitude",
        "deg",
        false,
        "amplitude of θ at the gust frequency while the gust is on (whole cycles)",
    ),
    m(
        "pitch_excursion_max_deg",
        "largest pitch excursion",
        "deg",
        false,
        "largest |θ − θ0| (the envelope's pitch_deg)",
    ),
    m("pitch_rate_max_deg_s", "largest pitch rate", "deg/s", false, "largest |q|"),
    m("fin_rate_max_deg_s", "largest fin rate", "deg/s", false, "largest |dδf/dt|"),
    m("loop_jitter_p50_us", "loop jitter p50", "us", false, "median loop period jitter"),
    m("loop_jitter_p99_us", "loop jitter p99", "us", false, "99th percentile of the loop period jitter"),
    m("loop_jitter_max_us", "loop jitter max", "us", false, "largest loop period jitter"),
    m(
        "loop_overruns",
        "loop overruns",
        "count",
        false,
        "loop steps that started a whole period or more after their deadline",
    ),
    m(
        "loop_overruns_in_row_max",
        "most overruns in a row",
        "count",
        false,
        "longest run of consecutive overruns",
    ),
    m(
        "loop_late_hist_le_10us",
        "steps late up to 10 µs",
        "count",
        false,
        "steps that started at most 10 µs late",
    ),
    m("loop_late_hist_le_20us", "steps late 10–20 µs", "count", false, "steps that started 10 to 20 µs late"),
    m("loop_late_hist_le_50us", "steps late 20–50 µs", "count", false, "steps that started 20 to 50 µs late"),
    m(
        "loop_late_hist_le_100us",
        "steps late 50–100 µs",
        "count",
        false,
        "steps that started 50 to 100 µs late",
    ),
    m(
        "loop_late_hist_le_200us",
        "steps late 100–200 µs",
        "count",
        false,
        "steps that started 100 to 200 µs late",
    ),
    m(
        "loop_late_hist_le_500us",
        "steps late 200–500 µs",
        "count",
        false,
        "steps that started 200 to 500 µs late",
    ),
    m(
        "loop_late_hist_le_1000us",
        "steps late 0.5–1 ms",
        "count",
        false,
        "steps that started 500 to 1000 µs late",
    ),
    m("loop_late_hist_le_2000us", "steps late 1–2 ms", "count", false, "steps that started 1 to 2 ms late"),
    m("loop_late_hist_le_5000us", "steps late 2–5 ms", "count", false, "steps that started 2 to 5 ms late"),
    m(
        "loop_late_hist_le_10000us",
        "steps late 5–10 ms",
        "count",
        false,
        "steps that started 5 to 10 ms late",
    ),
    m(
        "loop_late_hist_le_20000us",
        "steps late 10–20 ms",
        "count",
        false,
        "steps that started 10 to 20 ms late",
    ),
    m(
        "loop_late_hist_gt_20000us",
        "steps late over 20 ms",
        "count",
        false,
        "steps that started more than 20 ms late",
    ),
    m(
        "loop_late_p50_us",
        "step start late p50",
        "us",
        false,
        "median lateness of a step's start against its absolute deadline",
    ),
    m("loop_late_p99_us", "step start late p99", "us", false, "99th percentile of the step-start lateness"),
    m(
        "loop_late_p999_us",
        "step start late p99.9",
        "us",
        false,
        "99.9th percentile of the step-start lateness",
    ),
    m("loop_late_max_us", "step start late max", "us", false, "largest step-start lateness"),
    m(
        "rig_sample_age_p50_ms",
        "transducer sample age p50",
        "ms",
        false,
        "median age of the transducer record the loop used",
    ),
    m(
        "rig_sample_age_p99_ms",
        "transducer sample age p99",
        "ms",
        false,
        "99th percentile of the transducer record age",
    ),
    m("rig_sample_age_max_ms", "transducer sample age max", "ms", false, "largest transducer record age"),
    m("rig_link_rtt_p50_ms", "link round trip p50", "ms", false, "median link round trip (STATUS echoes)"),
    m("rig_link_rtt_p99_ms", "link round trip p99", "ms", false, "99th percentile of the link round trip"),
    m("rig_link_rtt_max_ms", "link round trip max", "ms", false, "largest link round trip"),
    m(
        "rig_tare_drift_n",
        "tare drift",
        "N",
        false,
        "change of the transducer's zero from before the run to after it",
    ),
    m(
        "rig_foreign_datagrams",
        "foreign datagrams dropped",
        "count",
        false,
        "datagrams from another address or port than the rig's, dropped",
    ),
    m("fit_theta_pct", "fit of θ to the prediction", "%", false, "fit of θ to the nonlinear prediction"),
    m("fit_q_pct", "fit of q to the prediction", "%", false, "fit of q to the nonlinear prediction"),
    m(
        "predicted_inner_gain_margin_db",
        "predicted inner gain margin",
        "dB",
        false,
        "gain margin of the predicted pitch-rate loop (docs/model.md §10) of the run's vehicle, controller, servo and delay; absent when the loop never crosses",
    ),
    m(
        "predicted_inner_phase_margin_deg",
        "predicted inner phase margin",
        "deg",
        false,
        "phase margin of the predicted pitch-rate loop; absent when |L| never reaches 1",
    ),
    m(
        "predicted_delay_margin_ms",
        "predicted delay margin",
        "ms",
        false,
        "extra loop delay the predicted pitch-rate loop tolerates: its phase margin over the gain crossover frequency (0 when unstable)",
    ),
    m(
        "predicted_outer_gain_margin_db",
        "predicted outer gain margin",
        "dB",
        false,
        "gain margin of the predicted pitch loop broken at θ",
    ),
    m(
        "predicted_outer_phase_margin_deg",
        "predicted outer phase margin",
        "deg",
        false,
        "phase margin of the predicted pitch loop broken at θ",
    ),
    m(
        "predicted_sensitivity_peak",
        "predicted sensitivity peak |S|",
        "ratio",
        false,
        "peak |S| of the predicted pitch-rate loop, S = 1/(1 + L)",
    ),
];

/// Whether a metric is a figure of the predicted loop (docs/model.md §10): one value per
/// run's configuration, not measured over a segment or a step.
pub fn is_predicted(name: &str) -> bool {
    name.starts_with("predicted_")
}

/// The metric with this stored name.
pub fn metric_info(name: &str) -> Option<&'static MetricInfo> {
    METRIC_NAMES.iter().find(|m| m.name == name)
}

/// All stored names, comma-separated, for error messages.
pub fn metric_name_list() -> String {
    METRIC_NAMES.iter().map(|m| m.name).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_metric_has_words_a_known_unit_and_one_entry() {
        let units = ["deg", "%", "s", "us", "ms", "N", "dB", "deg/s", "count", "ratio", "1"];
        for m in METRIC_NAMES {
            assert!(!m.label.is_empty() && !m.label.contains('_'), "{}: label {:?}", m.name, m.label);
            assert!(units.contains(&m.unit), "{}: unit {:?}", m.name, m.unit);
            assert_eq!(METRIC_NAMES.iter().filter(|x| x.name == m.name).count(), 1, "{}", m.name);
        }
        let over = metric_info("loop_overruns").unwrap();
        assert!(over.is_count() && over.symbol().is_empty());
        assert_eq!(metric_info("loop_jitter_p99_us").unwrap().symbol(), "µs");
    }
}
