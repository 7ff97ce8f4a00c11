//! The timeline of a plan: timed events in order, the pitch steps and segments they
//! imply, and a cursor that tells an executor the reference state at any time.

use crate::Loc;
use serde::{Deserialize, Serialize};

/// Two times closer than this are the same instant (the clock is kept in whole nanoseconds).
pub const TIME_EPS_S: f64 = 1e-9;

/// Everything that happens in a run, in time order, and how long it lasts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timeline {
    /// Total duration of the run, s.
    pub duration_s: f64,
    /// Events sorted by time; events at the same time apply in this order.
    pub events: Vec<Event>,
    /// Each change of the pitch reference by a jump, for per-step metrics.
    #[serde(default)]
    pub steps: Vec<Step>,
    /// Named parts of the run, each until the next segment starts or the run ends.
    #[serde(default)]
    pub segments: Vec<Segment>,
    /// Open loop: no controller in the loop; the surfaces follow the timeline's commands
    /// (`CavTo`, `FinOffset`, `SurfaceSine`) on the static vehicle (paper §III-D/E).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub open_loop: bool,
    /// The band a step must stay in to count as settled (`settling_band(…)`); absent: the
    /// default of docs/model.md §12 (2% of the step, at least 0.1°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settling: Option<SettlingBand>,
    /// The call that made the run as long as it is (the hold past the rig's duration limit,
    /// or the last one), for messages about the duration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_at: Option<crate::Loc>,
    /// What the script changed of the built-in envelope (`envelope(#{ … })`); absent: the
    /// defaults of [`crate::Envelope`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub envelope: Option<crate::EnvelopeChange>,
}

/// The settling band of the per-step metrics (docs/model.md §12): θ is settled once it stays
/// within the larger of `pct` percent of the step and `abs_rad` of the new level. Either may
/// be 0 (that part is off); not both.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettlingBand {
    /// Percent of the step size.
    #[serde(default)]
    pub pct: f64,
    /// Absolute half-width, rad.
    #[serde(default)]
    pub abs_rad: f64,
}

impl Default for SettlingBand {
    /// docs/model.md §12: 2% of the step, at least 0.1°.
    fn default() -> Self {
        Self { pct: 2.0, abs_rad: 0.1f64.to_radians() }
    }
}

impl SettlingBand {
    /// The band's half-width for a step of `span_rad`, rad.
    pub fn half_width(&self, span_rad: f64) -> f64 {
        (self.pct / 100.0 * span_rad.abs()).max(self.abs_rad)
    }

    /// As a person reads it: `±2% of the step, at least 0.1°`.
    pub fn text(&self) -> String {
        let deg = crate::bound_text(self.abs_rad.to_degrees());
        match (self.pct > 0.0, self.abs_rad > 0.0) {
            (true, true) => format!("±{}% of the step, at least ±{deg}°", crate::bound_text(self.pct)),
            (true, false) => format!("±{}% of the step", crate::bound_text(self.pct)),
            _ => format!("±{deg}°"),
        }
    }
}

/// One thing that happens at time `t_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Time from the start of the run, s.
    pub t_s: f64,
    #[serde(flatten)]
    pub action: Action,
    /// Where the script asked for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
}

/// What an event does. Angles in radians; θ_ref is relative to the trim pitch θ0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Action {
    /// θ_ref jumps to `theta_ref_rad` (a step when it differs from the reference before).
    PitchRef { theta_ref_rad: f64 },
    /// θ_ref moves linearly from `from_rad` to `to_rad` over `duration_s`.
    PitchRamp { from_rad: f64, to_rad: f64, duration_s: f64 },
    /// The gust generator starts (or changes): fin flow angle A sin(2π f (t − t_on) + φ)
    /// (docs/model.md §8). `amplitude_rad` absent means the backend's default amplitude;
    /// `phase_rad` is φ, 0 when absent.
    GustOn {
        freq_hz: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        amplitude_rad: Option<f64>,
        #[serde(default, skip_serializing_if = "is_zero")]
        phase_rad: f64,
    },
    /// The gust generator stops.
    GustOff,
    /// A constant offset added to the fin deflection command from now on, rad.
    FinOffset { offset_rad: f64 },
    /// A named segment starts here (and ends at the next segment or the end of the run).
    Segment { label: String },
    /// Open loop: the cavitator command relative to trim jumps to `rad` from now on.
    CavTo { rad: f64 },
    /// Open loop: `amplitude_rad` · sin(2π f (t − t_s)) added to a surface's command for
    /// `cycles` whole cycles (then the command is back on its level).
    SurfaceSine { surface: SurfaceName, amplitude_rad: f64, freq_hz: f64, cycles: f64 },
}

/// Which control surface an open-loop command moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceName {
    Cav,
    Fin,
}

impl SurfaceName {
    /// The name as in `cav_deg`/`fin_deg`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cav => "cav",
            Self::Fin => "fin",
        }
    }
}

/// A jump of the pitch reference, with the time it is held (for per-step metrics).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// 0-based index among the steps of the run.
    pub index: usize,
    /// Time of the jump, s.
    pub t_s: f64,
    /// End of the step: the next change of the reference or disturbance (gust on/off,
    /// fin offset), or the end of the run, s.
    pub end_s: f64,
    /// Reference before and after, rad.
    pub from_rad: f64,
    pub to_rad: f64,
    /// The segment the step starts in, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment: Option<String>,
}

/// A named time interval of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    pub label: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// The gust generator's setting while it is on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gust {
    pub freq_hz: f64,
    /// `None`: the backend's default amplitude.
    pub amplitude_rad: Option<f64>,
    /// The sine's phase φ at `since_s`, rad.
    pub phase_rad: f64,
    /// When it was switched on (the sine starts at phase φ there), s.
    pub since_s: f64,
}

/// Whether a phase is the default 0 (left out of the plan's JSON).
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The commanded state of the run at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefState {
    /// Pitch reference relative to trim, rad.
    pub theta_ref_rad: f64,
    /// The gust generator, when on.
    pub gust: Option<Gust>,
    /// Fin deflection offset, rad (with an open-loop sine on the fin added).
    pub fin_offset_rad: f64,
    /// Open loop: cavitator command relative to trim, rad (with its sine added).
    pub cav_rad: f64,
}

impl Timeline {
    /// The segment with this label.
    pub fn segment(&self, label: &str) -> Option<&Segment> {
        self.segments.iter().find(|s| s.label == label)
    }

    /// The commanded state at time `t_s` (scans from the start; use [`Cursor`] in a loop).
    pub fn state_at(&self, t_s: f64) -> RefState {
        let mut c = self.cursor();
        c.advance(t_s);
        c.state(t_s)
    }

    /// A cursor at the start of the run, for an executor walking forward in time.
    pub fn cursor(&self) -> Cursor<'_> {
        Cursor { events: &self.events, next: 0, state: RefState::default(), ramp: None, sines: [None; 2] }
    }

    /// Derives `steps` and `segments` from `events` and `duration_s`.
    pub fn derive(&mut self) {
        self.steps = derive_steps(&self.events, self.duration_s);
        self.segments = derive_segments(&self.events, self.duration_s);
        for step in &mut self.steps {
            step.segment = self
                .segments
                .iter()
                .find(|s| s.start_s <= step.t_s + TIME_EPS_S && step.t_s < s.end_s - TIME_EPS_S)
                .map(|s| s.label.clone());
        }
    }
}

/// Walks a timeline forward: `advance(t)` applies the events due by `t` and returns
/// them; `state(t)` is the commanded state at `t` (ramps interpolated).
#[derive(Clone, Debug)]
pub struct Cursor<'a> {
    events: &'a [Event],
    next: usize,
    state: RefState,
    /// Active ramp: start time, from, to, duration.
    ramp: Option<(f64, f64, f64, f64)>,
    /// Active open-loop sine on the cavitator [0] and the fin [1]: start, amplitude, Hz, end.
    sines: [Option<(f64, f64, f64, f64)>; 2],
}

impl<'a> Cursor<'a> {
    /// Applies every event with `t_s <= t` not applied yet; returns those events.
    pub fn advance(&mut self, t: f64) -> &'a [Event] {
        let start = self.next;
        while let Some(e) = self.events.get(self.next) {
            if e.t_s > t + TIME_EPS_S {
                break;
            }
            self.apply(e);
            self.next += 1;
        }
        &self.events[start..self.next]
    }

    /// The commanded state at `t` (call after `advance(t)`).
    pub fn state(&self, t: f64) -> RefState {
        let mut s = self.state;
        if let Some((t0, from, to, dur)) = self.ramp {
            let x = ((t - t0) / dur).clamp(0.0, 1.0);
            s.theta_ref_rad = from + (to - from) * x;
        }
        let wave = |w: Option<(f64, f64, f64, f64)>| match w {
            Some((t0, a, f, end)) if t >= t0 && t < end => a * (std::f64::consts::TAU * f * (t - t0)).sin(),
            _ => 0.0,
        };
        s.cav_rad += wave(self.sines[0]);
        s.fin_offset_rad += wave(self.sines[1]);
        s
    }

    /// `advance(t)` then `state(t)`.
    pub fn at(&mut self, t: f64) -> RefState {
        self.advance(t);
        self.state(t)
    }

    fn apply(&mut self, e: &Event) {
        match &e.action {
            Action::PitchRef { theta_ref_rad } => {
                self.ramp = None;
                self.state.theta_ref_rad = *theta_ref_rad;
            }
            Action::PitchRamp { from_rad, to_rad, duration_s } => {
                self.state.theta_ref_rad = *to_rad;
                if *duration_s > 0.0 {
                    self.ramp = Some((e.t_s, *from_rad, *to_rad, *duration_s));
                }
            }
            Action::GustOn { freq_hz, amplitude_rad, phase_rad } => {
                self.state.gust = Some(Gust {
                    freq_hz: *freq_hz,
                    amplitude_rad: *amplitude_rad,
                    phase_rad: *phase_rad,
                    since_s: e.t_s,
                });
            }
            Action::GustOff => self.state.gust = None,
            Action::FinOffset { offset_rad } => self.state.fin_offset_rad = *offset_rad,
            Action::CavTo { rad } => self.state.cav_rad = *rad,
            Action::SurfaceSine { surface, amplitude_rad, freq_hz, cycles } => {
                let end = e.t_s + cycles / freq_hz;
                self.sines[*surface as usize] = Some((e.t_s, *amplitude_rad, *freq_hz, end));
            }
            Action::Segment { .. } => {}
        }
    }
}

/// The jumps of the reference, taking the events of one instant together (the last
/// reference set at an instant wins). A step ends at the next change of the reference,
/// at the next disturbance (gust on or off, fin offset), or at the end of the run.
fn derive_steps(events: &[Event], duration_s: f64) -> Vec<Step> {
    let mut steps: Vec<Step> = Vec::new();
    let mut current = 0.0;
    let mut open: Option<usize> = None;
    let mut i = 0;
    while let Some(first) = events.get(i) {
        let t = first.t_s;
        // (new reference, is a jump), and whether a disturbance starts or stops now.
        let mut new_ref: Option<(f64, bool)> = None;
        let mut cut = false;
        while let Some(e) = events.get(i).filter(|e| (e.t_s - t).abs() <= TIME_EPS_S) {
            match e.action {
                Action::PitchRef { theta_ref_rad } => new_ref = Some((theta_ref_rad, true)),
                Action::PitchRamp { to_rad, .. } => new_ref = Some((to_rad, false)),
                Action::GustOn { .. }
                | Action::GustOff
                | Action::FinOffset { .. }
                | Action::CavTo { .. }
                | Action::SurfaceSine { .. } => cut = true,
                Action::Segment { .. } => {}
            }
            i += 1;
        }
        let change = new_ref.filter(|(v, _)| (v - current).abs() > 1e-12);
        if (change.is_some() || cut)
            && let Some(k) = open.take()
        {
            steps[k].end_s = t;
        }
        if let Some((value, jump)) = change {
            if jump {
                open = Some(steps.len());
                steps.push(Step {
                    index: steps.len(),
                    t_s: t,
                    end_s: duration_s,
                    from_rad: current,
                    to_rad: value,
                    segment: None,
                });
            }
            current = value;
        }
    }
    steps
}

fn derive_segments(events: &[Event], duration_s: f64) -> Vec<Segment> {
    let starts: Vec<(f64, &str)> = events
        .iter()
        .filter_map(|e| match &e.action {
            Action::Segment { label } => Some((e.t_s, label.as_str())),
            _ => None,
        })
        .collect();
    starts
        .iter()
        .enumerate()
        .map(|(i, (t, label))| Segment {
            label: label.to_string(),
            start_s: *t,
            end_s: starts.get(i + 1).map_or(duration_s, |n| n.0),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_s: f64, action: Action) -> Event {
        Event { t_s, action, at: None }
    }

    fn timeline() -> Timeline {
        let mut tl = Timeline {
            duration_s: 10.0,
            events: vec![
                ev(1.0, Action::Segment { label: "a".into() }),
                ev(1.0, Action::PitchRef { theta_ref_rad: 0.1 }),
                ev(3.0, Action::PitchRef { theta_ref_rad: 0.1 }),
                ev(4.0, Action::PitchRamp { from_rad: 0.1, to_rad: 0.3, duration_s: 2.0 }),
                ev(6.0, Action::Segment { label: "b".into() }),
                ev(6.0, Action::GustOn { freq_hz: 0.5, amplitude_rad: None, phase_rad: 0.0 }),
                ev(7.0, Action::PitchRef { theta_ref_rad: 0.0 }),
                ev(8.0, Action::GustOff),
            ],
            ..Default::default()
        };
        tl.derive();
        tl
    }

    #[test]
    fn steps_end_at_the_next_reference_change() {
        let tl = timeline();
        assert_eq!(tl.steps.len(), 2, "{:?}", tl.steps);
        let s = &tl.steps[0];
        assert_eq!((s.index, s.t_s, s.end_s, s.from_rad, s.to_rad), (0, 1.0, 4.0, 0.0, 0.1));
        assert_eq!(s.segment.as_deref(), Some("a"));
        let s = &tl.steps[1];
        // Ended by the gust going off.
        assert_eq!((s.index, s.t_s, s.end_s, s.from_rad, s.to_rad), (1, 7.0, 8.0, 0.3, 0.0));
        assert_eq!(s.segment.as_deref(), Some("b"));
    }

    #[test]
    fn segments_partition_from_their_start() {
        let tl = timeline();
        assert_eq!(tl.segments[0], Segment { label: "a".into(), start_s: 1.0, end_s: 6.0 });
        assert_eq!(tl.segments[1], Segment { label: "b".into(), start_s: 6.0, end_s: 10.0 });
    }

    #[test]
    fn the_cursor_interpolates_ramps_and_tracks_the_gust() {
        let tl = timeline();
        let mut c = tl.cursor();
        assert_eq!(c.at(0.5).theta_ref_rad, 0.0);
        assert_eq!(c.at(2.0).theta_ref_rad, 0.1);
        assert!((c.at(5.0).theta_ref_rad - 0.2).abs() < 1e-12);
        let s = c.at(6.5);
        assert!((s.theta_ref_rad - 0.3).abs() < 1e-12);
        assert_eq!(s.gust.unwrap().since_s, 6.0);
        assert_eq!(c.advance(9.0).len(), 2);
        assert_eq!(c.state(9.0), RefState::default());
        assert_eq!(tl.state_at(5.0), {
            let mut c = tl.cursor();
            c.at(5.0)
        });
    }

    #[test]
    fn open_loop_sines_run_whole_cycles_on_their_level() {
        let mut tl = Timeline {
            duration_s: 10.0,
            open_loop: true,
            events: vec![
                ev(1.0, Action::CavTo { rad: 0.1 }),
                ev(
                    2.0,
                    Action::SurfaceSine {
                        surface: SurfaceName::Cav,
                        amplitude_rad: 0.05,
                        freq_hz: 0.5,
                        cycles: 2.0,
                    },
                ),
                ev(
                    3.0,
                    Action::SurfaceSine {
                        surface: SurfaceName::Fin,
                        amplitude_rad: 0.02,
                        freq_hz: 1.0,
                        cycles: 1.0,
                    },
                ),
            ],
            ..Default::default()
        };
        tl.derive();
        let mut c = tl.cursor();
        assert_eq!(c.at(0.5).cav_rad, 0.0);
        assert_eq!(c.at(1.5).cav_rad, 0.1);
        assert!((c.at(2.5).cav_rad - 0.15).abs() < 1e-12);
        assert!((c.at(3.25).fin_offset_rad - 0.02).abs() < 1e-12);
        assert_eq!(c.at(4.5).fin_offset_rad, 0.0);
        assert!((c.at(5.5).cav_rad - 0.05).abs() < 1e-12);
        assert_eq!(c.at(6.5).cav_rad, 0.1, "after two cycles the command is back on its level");
        let j = serde_json::to_value(&tl).unwrap();
        assert_eq!(j["open_loop"], true);
        assert_eq!(j["events"][1]["surface"], "cav");
        assert_eq!(serde_json::from_value::<Timeline>(j).unwrap(), tl);
    }

    #[test]
    fn events_serialise_flat() {
        let e = ev(2.0, Action::GustOn { freq_hz: 0.5, amplitude_rad: None, phase_rad: 0.0 });
        let j = serde_json::to_value(&e).unwrap();
        assert_eq!(j, serde_json::json!({"t_s": 2.0, "kind": "gust_on", "freq_hz": 0.5}));
        assert_eq!(serde_json::from_value::<Event>(j).unwrap(), e);
    }
}
