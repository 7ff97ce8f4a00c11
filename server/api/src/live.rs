//! The live WebSocket's loop-timing message and the limits a real-time run's loop timing is
//! judged by (docs/rig-protocol.md §4), shared by the live message and the run detail.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The limits a real-time loop's timing is read against: its period and the rig's deadline
/// monitor (`[rig.limits]`), so a page can tell a clean loop from one in trouble.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LoopLimits {
    /// The loop's step h, µs: a step that starts a whole period late is an overrun.
    pub period_us: f64,
    /// `[rig.limits] max_late_ms` in µs: a rig step that starts later trips the run.
    pub max_late_us: f64,
    /// `[rig.limits] max_overruns_in_row`: more overruns in a row trip a rig run.
    pub max_overruns_in_row: u64,
    /// Where the rig's limits came from.
    pub source: LoopLimitsSource,
}

/// Where a run's [`LoopLimits`] came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum LoopLimitsSource {
    /// This server's `[rig.limits]`.
    Rig,
    /// The rig limits' defaults (the server has no `[rig]`).
    Default,
}

/// How a loop-timing figure stands against its [`LoopLimits`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum LoopLevel {
    Ok,
    /// Past the loop's period (a lateness or jitter), or any overrun.
    Warning,
    /// At the rig's trip limit or past it.
    Alarm,
}

/// A figure of a loop's timing, by what it measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopFigure {
    /// A step start's lateness or the period's jitter, µs.
    Micros,
    /// Overruns in all.
    Overruns,
    /// The longest run of consecutive overruns.
    OverrunsInRow,
}

impl LoopFigure {
    /// The figure a stored metric is (`loop_late_*_us`, `loop_jitter_*_us`, `loop_overruns`,
    /// `loop_overruns_in_row_max`), or None for any other metric.
    pub fn of_metric(name: &str) -> Option<Self> {
        match name {
            "loop_overruns" => Some(Self::Overruns),
            "loop_overruns_in_row_max" => Some(Self::OverrunsInRow),
            n if (n.starts_with("loop_late_") || n.starts_with("loop_jitter_")) && n.ends_with("_us") => {
                Some(Self::Micros)
            }
            _ => None,
        }
    }
}

impl LoopLimits {
    /// How `value` of `figure` stands: a lateness or jitter of a period or more is a warning,
    /// of the rig's `max_late` or more an alarm; any overrun a warning, more in a row than
    /// the rig allows an alarm. A value that is not finite is judged an alarm.
    pub fn level(&self, figure: LoopFigure, value: f64) -> LoopLevel {
        if !value.is_finite() {
            return LoopLevel::Alarm;
        }
        match figure {
            LoopFigure::Micros if value >= self.max_late_us => LoopLevel::Alarm,
            LoopFigure::Micros if value >= self.period_us => LoopLevel::Warning,
            LoopFigure::OverrunsInRow if value > self.max_overruns_in_row as f64 => LoopLevel::Alarm,
            LoopFigure::Overruns | LoopFigure::OverrunsInRow if value > 0.0 => LoopLevel::Warning,
            _ => LoopLevel::Ok,
        }
    }
}

/// `{"type":"loop_timing",…}` on the live WebSocket: a real-time run's loop timing so far
/// (about once a second), with the limits it is read against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "type", rename = "loop_timing")]
pub struct LoopTimingMessage {
    pub run: i64,
    /// Run time, s.
    pub t: f64,
    pub jitter_p50_us: f64,
    pub jitter_p99_us: f64,
    pub jitter_max_us: f64,
    pub overruns: u64,
    #[serde(default)]
    pub overruns_in_row_max: u64,
    pub steps: u64,
    pub late_p50_us: f64,
    pub late_p99_us: f64,
    pub late_p999_us: f64,
    pub late_max_us: f64,
    /// What the figures are read against (absent from an agent that does not send them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<LoopLimits>,
}

impl LoopTimingMessage {
    /// Each figure with what it measures, in the order a reader takes them in.
    pub fn figures(&self) -> [(&'static str, LoopFigure, f64); 6] {
        [
            ("step start late p99", LoopFigure::Micros, self.late_p99_us),
            ("step start late max", LoopFigure::Micros, self.late_max_us),
            ("loop jitter p99", LoopFigure::Micros, self.jitter_p99_us),
            ("loop jitter max", LoopFigure::Micros, self.jitter_max_us),
            ("loop overruns", LoopFigure::Overruns, self.overruns as f64),
            ("most overruns in a row", LoopFigure::OverrunsInRow, self.overruns_in_row_max as f64),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_past_the_period_warns_and_one_at_the_rigs_limit_alarms() {
        let l = LoopLimits {
            period_us: 1000.0,
            max_late_us: 20_000.0,
            max_overruns_in_row: 50,
            source: LoopLimitsSource::Rig,
        };
        assert_eq!(l.level(LoopFigure::Micros, 40.0), LoopLevel::Ok);
        assert_eq!(l.level(LoopFigure::Micros, 2700.0), LoopLevel::Warning);
        assert_eq!(l.level(LoopFigure::Micros, 20_000.0), LoopLevel::Alarm);
        assert_eq!(l.level(LoopFigure::Micros, f64::NAN), LoopLevel::Alarm);
        assert_eq!(l.level(LoopFigure::Overruns, 0.0), LoopLevel::Ok);
        assert_eq!(l.level(LoopFigure::Overruns, 8943.0), LoopLevel::Warning);
        assert_eq!(l.level(LoopFigure::OverrunsInRow, 50.0), LoopLevel::Warning);
        assert_eq!(l.level(LoopFigure::OverrunsInRow, 51.0), LoopLevel::Alarm);
        assert_eq!(LoopFigure::of_metric("loop_late_p999_us"), Some(LoopFigure::Micros));
        assert_eq!(LoopFigure::of_metric("loop_overruns_in_row_max"), Some(LoopFigure::OverrunsInRow));
        assert_eq!(LoopFigure::of_metric("tracking_rms_deg"), None);
    }

    #[test]
    fn the_message_has_its_type_and_reads_without_limits() {
        let text = r#"{"type":"loop_timing","run":3,"t":1.0,"jitter_p50_us":1,"jitter_p99_us":2,
            "jitter_max_us":3,"overruns":0,"steps":1000,"late_p50_us":1,"late_p99_us":2,
            "late_p999_us":3,"late_max_us":4}"#;
        let m: LoopTimingMessage = serde_json::from_str(text).unwrap();
        assert_eq!((m.run, m.limits), (3, None));
        let back = serde_json::to_value(&m).unwrap();
        assert_eq!(back["type"], "loop_timing");
    }
}
