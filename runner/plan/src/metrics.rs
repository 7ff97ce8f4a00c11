//! The metric names an expectation may use: docs/model.md §12's stored names, with units.

/// One stored metric: its name (units in the name), unit and meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MetricInfo {
    pub name: &'static str,
    pub unit: &'static str,
    /// Computed per pitch step and stored as the worst over the steps in scope.
    pub per_step: bool,
    pub description: &'static str,
}

impl MetricInfo {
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

const fn m(name: &'static str, unit: &'static str, per_step: bool, description: &'static str) -> MetricInfo {
    MetricInfo { name, unit, per_step, description }
}

/// The stored metric names of docs/model.md §12. Expectation bounds are in these units (not radians).
pub const METRIC_NAMES: &[MetricInfo] = &[
    m("tracking_rms_deg", "deg", false, "RMS of θ_ref − θ"),
    m("overshoot_pct_max", "%", true, "largest overshoot of a pitch step"),
    m("rise_time_s_max", "s", true, "longest 10–90% rise time of a pitch step"),
    m(
        "settling_time_s_max",
        "s",
        true,
        "longest settling time into the settling band (default 2% of the step, at least 0.1°); absent when a step did not settle",
    ),
    m("steady_state_error_deg_max", "deg", true, "largest mean |error| over the last 20% of a step"),
    m(
        "unsettled_steps",
        "count",
        false,
        "pitch steps that never stayed inside the settling band before they ended",
    ),
    m("gust_pitch_rms_deg", "deg", false, "RMS of θ while the gust generator is on"),
    m("gust_pitch_p2p_deg", "deg", false, "peak-to-peak θ while the gust generator is on"),
    m("cav_deflection_max_deg", "deg", false, "largest |δc|"),
    m("saturation_fraction", "1", false, "fraction of the time the cavitator is at its limit"),
    m("cav_rate_max_deg_s", "deg/s", false, "largest |dδc/dt|"),
    m(
        "gust_response_amp_deg",
        "deg",
        false,
        "amplitude of θ at the gust frequency while the gust is on (whole cycles)",
    ),
    m("pitch_excursion_max_deg", "deg", false, "largest |θ − θ0| (the envelope's pitch_deg)"),
    m("pitch_rate_max_deg_s", "deg/s", false, "largest |q|"),
    m("fin_rate_max_deg_s", "deg/s", false, "largest |dδf/dt|"),
    m("loop_jitter_p50_us", "us", false, "median loop period jitter"),
    m("loop_jitter_p99_us", "us", false, "99th percentile of the loop period jitter"),
    m("loop_jitter_max_us", "us", false, "largest loop period jitter"),
    m("loop_overruns", "count", false, "loop steps that started a whole period or more after their deadline"),
    m("loop_overruns_in_row_max", "count", false, "longest run of consecutive overruns"),
    m("loop_late_p50_us", "us", false, "median lateness of a step's start against its absolute deadline"),
    m("loop_late_p99_us", "us", false, "99th percentile of the step-start lateness"),
    m("loop_late_p999_us", "us", false, "99.9th percentile of the step-start lateness"),
    m("loop_late_max_us", "us", false, "largest step-start lateness"),
    m("rig_sample_age_p50_ms", "ms", false, "median age of the transducer record the loop used"),
    m("rig_sample_age_p99_ms", "ms", false, "99th percentile of the transducer record age"),
    m("rig_sample_age_max_ms", "ms", false, "largest transducer record age"),
    m("rig_link_rtt_p50_ms", "ms", false, "median link round trip (STATUS echoes)"),
    m("rig_link_rtt_p99_ms", "ms", false, "99th percentile of the link round trip"),
    m("rig_link_rtt_max_ms", "ms", false, "largest link round trip"),
    m("rig_tare_drift_n", "N", false, "change of the transducer's zero from before the run to after it"),
    m(
        "rig_foreign_datagrams",
        "count",
        false,
        "datagrams from another address or port than the rig's, dropped",
    ),
    m("fit_theta_pct", "%", false, "fit of θ to the nonlinear prediction"),
    m("fit_q_pct", "%", false, "fit of q to the nonlinear prediction"),
    m(
        "predicted_inner_gain_margin_db",
        "dB",
        false,
        "gain margin of the predicted pitch-rate loop (docs/model.md §10) of the run's vehicle, controller, servo and delay; absent when the loop never crosses",
    ),
    m(
        "predicted_inner_phase_margin_deg",
        "deg",
        false,
        "phase margin of the predicted pitch-rate loop; absent when |L| never reaches 1",
    ),
    m(
        "predicted_delay_margin_ms",
        "ms",
        false,
        "extra loop delay the predicted pitch-rate loop tolerates: its phase margin over the gain crossover frequency (0 when unstable)",
    ),
    m("predicted_outer_gain_margin_db", "dB", false, "gain margin of the predicted pitch loop broken at θ"),
    m(
        "predicted_outer_phase_margin_deg",
        "deg",
        false,
        "phase margin of the predicted pitch loop broken at θ",
    ),
    m(
        "predicted_sensitivity_peak",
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
