//! The hard loop of design decision 2 (ARCHITECTURE.md) and docs/model.md §7: every step read → decompose →
//! integrate (inside the `Plant`), the cascade controller at its own rate, commands
//! to the surfaces, telemetry to a non-blocking sink. It never allocates per step,
//! never waits on a reader and never runs script code: it walks a plan's `Timeline`.

use crate::pacer::{LoopTiming, Pacer};
use crate::plant::{Observation, Plant};
use crate::transducer::Gust;
use model::controller::{Cascade, limit};
use model::trim::Trim;
use model::vehicle::{Surfaces, Vehicle};
use model::{Error, Result};
use plan::{Action, Timeline};

/// Loop timing: the plant step and how often a sample is published; and the stop flag.
#[derive(Clone, Debug)]
pub struct LoopConfig {
    /// Plant step h, s (default 1 ms).
    pub step_s: f64,
    /// Telemetry rate, Hz (a divisor of the loop rate).
    pub record_rate_hz: f64,
    /// Gust amplitude when the timeline switches the gust on without one, rad.
    pub gust_amplitude: f64,
    /// Raised by another thread to end the run early.
    pub stop: Option<StopFlag>,
    /// Keep wall-clock time: each step waits for its absolute deadline (rig runs, live demos).
    pub realtime: bool,
    /// The deadline monitor of a real-time run (rig runs): a step too late trips the run.
    pub deadline: Option<crate::safety::DeadlineLimits>,
    /// Test hook: the loop's own thread stalls this long once, after step k (an injected stall).
    pub inject_stall: Option<(u64, std::time::Duration)>,
}

/// A flag another thread raises to stop a run (operator abort, cancel); the loop
/// reads it once per controller period and never blocks on it.
pub type StopFlag = std::sync::Arc<std::sync::atomic::AtomicBool>;

/// One published telemetry sample: what a person plots together.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time from run start, s.
    pub t: f64,
    pub obs: Observation,
    /// Pitch reference, rad.
    pub theta_ref: f64,
    /// Outer-loop pitch-rate reference, rad/s.
    pub q_ref: f64,
    /// Surface commands after limiting, rad (absolute).
    pub cmd: Surfaces,
    /// The controller asked for more than the cavitator limit.
    pub saturated: bool,
    pub gust: Gust,
}

pub use crate::level::Level;

/// Where the loop publishes. Implementations must return at once (drop, never wait).
pub trait Telemetry {
    fn sample(&mut self, s: &Sample);
    /// A marker or state change, e.g. "gust on"; `t` in s.
    fn event(&mut self, _t: f64, _text: &str) {}
    /// An event with its severity (faults are warnings, trips errors); default: `event`.
    fn log(&mut self, t: f64, _level: Level, text: &str) {
        self.event(t, text);
    }
    /// The safety layer aborted the run at `t` for `reason`; default: an error event.
    fn abort(&mut self, t: f64, reason: &str) {
        self.log(t, Level::Error, reason);
    }
    /// Loop timing so far of a real-time run (about once a second); default: ignored.
    fn timing(&mut self, _t: f64, _timing: &LoopTiming) {}
    /// The run's start on the wall clock (t = 0), ns since the Unix epoch, once before its
    /// first sample: the start its recording holds, so a live view stamps every message with
    /// the recording's log time (start + t); default: ignored.
    fn start(&mut self, _start_unix_ns: u64) {}
    /// The run's nonlinear prediction, once before the loop starts (its sample `i` goes with
    /// the run's sample `i`), for live viewers that show both; default: ignored.
    fn prediction(&mut self, _prediction: &[Sample]) {}
}

impl Telemetry for Vec<Sample> {
    fn sample(&mut self, s: &Sample) {
        self.push(*s);
    }
}

/// The counts a finished loop reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopStats {
    pub steps: u64,
    pub controller_updates: u64,
    pub samples: u64,
    /// Stopped early by the stop flag, at this time (s).
    pub stopped_at: Option<f64>,
    /// Period jitter and overruns, for a real-time run.
    pub timing: Option<LoopTiming>,
    /// The safety monitor aborted the run at this time (s) for this reason (rig runs).
    pub tripped: Option<(f64, crate::safety::Trip)>,
    /// Transducer sample age and link round trip (rig runs).
    pub transport: Option<crate::pacer::TransportTiming>,
    /// The transducer's zero before and after the run (rig runs whose safe stop was confirmed).
    pub tare_drift: Option<crate::pacer::TareDrift>,
}

/// How many whole plant steps make `period`, or an error naming both.
pub fn whole_steps(period: f64, h: f64, what: &str) -> Result<usize> {
    let n = (period / h).round();
    if !n.is_finite() || n < 1.0 || ((period / h) - n).abs() > 1e-6 {
        return Err(Error::Config(format!(
            "{what} ({period} s) must be a whole number of loop steps of {h} s"
        )));
    }
    Ok(n as usize)
}

/// Whether every simulated quantity of `o` is a finite number (a few compares, no allocation).
#[inline]
fn observation_is_finite(o: &Observation) -> bool {
    let s = &o.state;
    [s.u, s.w, s.q, s.theta, o.surfaces.cav, o.surfaces.fin, o.forces.cav, o.forces.fin, o.gust_angle]
        .iter()
        .all(|v| v.is_finite())
}

/// The error for a state that is no longer finite at `t`, naming every state value.
fn non_finite(t: f64, o: &Observation) -> Error {
    let s = &o.state;
    let n = model::numeric::short;
    Error::NonFinite {
        t_s: t,
        state: format!(
            "u = {} m/s, w = {} m/s, q = {} rad/s, θ = {} rad, δc = {} rad, δf = {} rad, Z_c = {} N, Z_f = {} N",
            n(s.u),
            n(s.w),
            n(s.q),
            n(s.theta),
            n(o.surfaces.cav),
            n(o.surfaces.fin),
            n(o.forces.cav),
            n(o.forces.fin)
        ),
    }
}

/// Number of telemetry samples a run of `timeline` publishes, to preallocate sinks.
pub fn sample_count(timeline: &Timeline, cfg: &LoopConfig) -> Result<usize> {
    let every = whole_steps(1.0 / cfg.record_rate_hz, cfg.step_s, "the recording period")?;
    let steps = (timeline.duration_s / cfg.step_s).round() as usize;
    Ok(steps / every + 1)
}

/// Flies `plant` through `timeline` with `cascade` on the cavitator; returns when the
/// timeline ends. θ_ref is the trim pitch plus the timeline's reference; the fin follows
/// its trim plus the timeline's offset. An open-loop timeline commands the cavitator
/// itself (the cascade only sets the command rate).
pub fn fly<P: Plant, T: Telemetry>(
    plant: &mut P,
    cascade: &mut Cascade,
    vehicle: &Vehicle,
    trim: &Trim,
    timeline: &Timeline,
    cfg: &LoopConfig,
    telemetry: &mut T,
) -> Result<LoopStats> {
    let h = cfg.step_s;
    let control_every = whole_steps(cascade.sample_time_s(), h, "the controller sample time")? as u64;
    let record_every = whole_steps(1.0 / cfg.record_rate_hz, h, "the recording period")? as u64;
    let steps = (timeline.duration_s / h).round() as u64;
    cascade.reset();
    if timeline.open_loop {
        plant.hold_static();
    }

    let mut stats = LoopStats::default();
    let mut obs = plant.initial().unwrap_or(Observation {
        state: trim.state,
        surfaces: trim.surfaces,
        ..Observation::default()
    });
    let mut cursor = timeline.cursor();
    let mut gust = Gust::default();
    let mut cmd = trim.surfaces;
    let (mut q_ref, mut saturated) = (0.0, false);
    let (cav_lim, fin_lim) = (vehicle.cav_limit, vehicle.fin_limit);
    // Backend events are formatted into one buffer reserved up front: no allocation in the loop.
    let mut text = String::with_capacity(256);
    let mut pacer = cfg.realtime.then(|| Pacer::new(h));
    // Live loop timing about once a second, whatever the step.
    let timing_every = ((1.0 / h).round() as u64).max(1);

    // A command computed on a catch-up step is held, and only the newest is sent once the
    // loop is back on time: never a burst of stale commands (docs/rig-protocol.md §4).
    let mut held = false;

    for k in 0..=steps {
        let t = k as f64 * h;
        let mut behind = false;
        if let Some(p) = pacer.as_mut() {
            let s = p.wait(k);
            behind = s.behind;
            if let Some(trip) = cfg.deadline.and_then(|d| d.check(s.late_s, s.overruns_in_row)) {
                plant.safe_stop(t);
                use std::fmt::Write;
                text.clear();
                let _ = write!(text, "abort: {trip}");
                telemetry.abort(t, &text);
                stats.tripped = Some((t, trip));
                break;
            }
            if k % timing_every == timing_every - 1 {
                telemetry.timing(t, &p.timing());
            }
        }
        // Read every step, so an operator abort takes effect within one step.
        if cfg.stop.as_ref().is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed)) {
            stats.stopped_at = Some(t);
            plant.safe_stop(t);
            telemetry.log(t, Level::Warning, "stopped");
            break;
        }
        for e in cursor.advance(t) {
            match &e.action {
                Action::GustOn { .. } | Action::GustOff => {
                    gust = match cursor.state(t).gust {
                        Some(g) => Gust {
                            on: true,
                            amplitude: g.amplitude_rad.unwrap_or(cfg.gust_amplitude),
                            frequency_hz: g.freq_hz,
                            phase_rad: g.phase_rad,
                        },
                        None => Gust::default(),
                    };
                    plant.set_gust(t, gust);
                    telemetry.event(t, if gust.on { "gust on" } else { "gust off" });
                }
                Action::Segment { label } => telemetry.event(t, label),
                _ => {}
            }
        }
        let r = cursor.state(t);
        let theta_ref = trim.state.theta + r.theta_ref_rad;
        if k % control_every == 0 {
            plant.drain_events(&mut |e| {
                use std::fmt::Write;
                text.clear();
                let _ = write!(text, "{e}");
                telemetry.log(t, e.level(), &text);
            });
            let s = &obs.state;
            // Open loop (characterisation): no controller, the timeline commands the cavitator.
            let want = if timeline.open_loop {
                trim.surfaces.cav + r.cav_rad
            } else {
                q_ref = cascade.outer_kp() * (theta_ref - s.theta);
                trim.surfaces.cav + cascade.step(theta_ref, s.theta, s.q)
            };
            saturated = want.is_nan() || want.abs() > cav_lim;
            cmd = Surfaces {
                cav: limit(want, cav_lim),
                fin: limit(trim.surfaces.fin + r.fin_offset_rad, fin_lim),
            };
            held = behind;
            if !behind {
                plant.command(t, cmd);
            }
            stats.controller_updates += 1;
        } else if held && !behind {
            held = false;
            plant.command(t, cmd);
        }
        if k % record_every == 0 {
            telemetry.sample(&Sample { t, obs, theta_ref, q_ref, cmd, saturated, gust });
            stats.samples += 1;
        }
        if k == steps {
            break;
        }
        obs = plant.step(t + h);
        stats.steps += 1;
        // A diverged model ends the run as an error: no metric or check is computed on NaN.
        if !observation_is_finite(&obs) {
            plant.safe_stop(t + h);
            return Err(non_finite(t + h, &obs));
        }
        // The safety hook (rig runs): any trip ends the run with the surfaces to neutral.
        if let Some(trip) = plant.check(t + h) {
            plant.safe_stop(t + h);
            use std::fmt::Write;
            text.clear();
            let _ = write!(text, "abort: {trip}");
            telemetry.abort(t + h, &text);
            stats.tripped = Some((t + h, trip));
            break;
        }
        if let Some((at, d)) = cfg.inject_stall
            && at == k
        {
            std::thread::sleep(d);
        }
    }
    stats.timing = pacer.map(|p| p.timing());
    Ok(stats)
}
