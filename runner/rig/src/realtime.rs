//! A rig run on its own real-time thread (design decision 6 (ARCHITECTURE.md)). The caller's thread
//! (a blocking-pool thread of the server, or the CLI's) runs the gate's analysis, then
//! spawns a dedicated `std::thread` that asks for SCHED_FIFO, locked memory and a pinned
//! CPU, connects to the rig, checks the tunnel speed, tares with the surfaces neutral and
//! the gust off, checks the tared readings and flies the loop against absolute deadlines.
//! The loop publishes into a preallocated bounded channel (never waits; a full channel
//! drops and counts); the caller's thread drains it into the run's telemetry sinks, so
//! recorder I/O and live fan-out never run on the real-time thread.

use crate::gate;
use crate::loop_delay::Doublet;
use crate::rt::{enter_realtime, leave_realtime};
use crate::{RigBackend, RigConfig};
use model::controller::Cascade;
use model::error::{Result, config_err};
use model::linearize::linearize;
use model::trim::Trim;
use model::vehicle::Vehicle;
use plan::Timeline;
use sim::engine::{Level, LoopConfig, LoopStats, Sample, Telemetry, fly};
use sim::pacer::{LoopTiming, Pacer};
use sim::plant::{HybridPlant, Plant};
use sim::transducer::{TransducerBackend, Wrench};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::Duration;

/// Longest event text carried across threads without allocating, bytes (longer is cut).
const TEXT: usize = 240;

/// Probes the gate flies at most when each one it would refuse had a signal held back by the
/// host (docs/rig-protocol.md §3).
const PROBE_ATTEMPTS: u32 = 3;

/// A short text in a fixed buffer.
#[derive(Clone, Copy)]
struct Text {
    buf: [u8; TEXT],
    len: usize,
}

impl Text {
    fn new(s: &str) -> Self {
        let mut len = s.len().min(TEXT);
        while !s.is_char_boundary(len) {
            len -= 1;
        }
        let mut buf = [0u8; TEXT];
        buf[..len].copy_from_slice(&s.as_bytes()[..len]);
        Self { buf, len }
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

/// What the real-time thread sends the caller's thread.
enum Msg {
    Sample(Sample),
    Log(f64, Level, Text),
    Abort(f64, Text),
    Timing(f64, LoopTiming),
}

/// The loop's sink on the real-time thread: `try_send` only.
struct Forward {
    tx: SyncSender<Msg>,
    dropped_samples: u64,
    dropped_events: u64,
}

impl Forward {
    fn send(&mut self, m: Msg) {
        match self.tx.try_send(m) {
            Ok(()) => {}
            Err(TrySendError::Full(Msg::Sample(_))) => self.dropped_samples += 1,
            Err(_) => self.dropped_events += 1,
        }
    }
}

impl Telemetry for Forward {
    fn sample(&mut self, s: &Sample) {
        self.send(Msg::Sample(*s));
    }
    fn event(&mut self, t: f64, text: &str) {
        self.send(Msg::Log(t, Level::Info, Text::new(text)));
    }
    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.send(Msg::Log(t, level, Text::new(text)));
    }
    fn abort(&mut self, t: f64, reason: &str) {
        self.send(Msg::Abort(t, Text::new(reason)));
    }
    fn timing(&mut self, t: f64, timing: &LoopTiming) {
        self.send(Msg::Timing(t, *timing));
    }
}

/// Everything a rig run needs, borrowed from the run.
pub struct RigRun<'a> {
    pub rig: &'a RigConfig,
    pub vehicle: &'a Vehicle,
    pub controller: &'a model::controller::Controller,
    pub trim: &'a Trim,
    pub timeline: &'a Timeline,
    pub cfg: &'a LoopConfig,
    /// Samples the channel must hold (the run's sample count is enough to never drop).
    pub expected_samples: usize,
}

/// Flies one rig run: gate, real-time thread, loop; telemetry reaches `out` on this thread.
pub fn fly_rig<T: Telemetry>(run: &RigRun<'_>, cascade: &mut Cascade, out: &mut T) -> Result<LoopStats> {
    // The predicted loop first: a controller below the floors is refused before the rig is
    // even connected, so nothing moves.
    let summary = gate::check_loop(run.vehicle, run.trim, run.controller, &run.rig.gate)?;
    out.log(0.0, Level::Info, &summary);
    let budget = gate::delay_budget(run.vehicle, run.trim, run.controller, &run.rig.gate)?;
    out.log(
        0.0,
        Level::Info,
        &format!(
            "gate: the margins allow {:.1} ms of transport delay beyond the analysed {:.0} ms",
            budget * 1e3,
            run.rig.gate.loop_setup.delay_s * 1e3
        ),
    );
    let budget = std::time::Duration::from_secs_f64(budget);
    let cap = run.expected_samples.saturating_add(1024).clamp(1024, 1 << 16);
    let (tx, rx) = sync_channel::<Msg>(cap);
    std::thread::scope(|s| {
        let rt = std::thread::Builder::new()
            .name("hssv-rig-rt".into())
            .spawn_scoped(s, move || realtime_thread(run, cascade, budget, tx))
            .map_err(|e| config_err(format!("cannot start the rig's real-time thread: {e}")))?;
        drain(rx, out);
        rt.join().unwrap_or_else(|_| {
            Err(config_err("the rig's real-time thread panicked (surfaces were sent to neutral)"))
        })
    })
}

/// Forwards everything the real-time thread sends until it ends.
fn drain<T: Telemetry>(rx: Receiver<Msg>, out: &mut T) {
    for m in rx {
        match m {
            Msg::Sample(s) => out.sample(&s),
            Msg::Log(t, level, text) => out.log(t, level, text.as_str()),
            Msg::Abort(t, text) => out.abort(t, text.as_str()),
            Msg::Timing(t, timing) => out.timing(t, &timing),
        }
    }
}

fn realtime_thread(
    run: &RigRun<'_>,
    cascade: &mut Cascade,
    budget: Duration,
    tx: SyncSender<Msg>,
) -> Result<LoopStats> {
    let mut fwd = Forward { tx, dropped_samples: 0, dropped_events: 0 };
    let report = enter_realtime(&run.rig.realtime);
    fwd.log(0.0, Level::Info, &report.summary());
    for w in &report.warnings {
        fwd.log(0.0, Level::Warning, w);
    }
    let result = connect_gate_and_fly(run, cascade, budget, &mut fwd);
    leave_realtime(&report);
    if fwd.dropped_samples + fwd.dropped_events > 0 {
        let m = format!(
            "real-time thread: {} samples and {} events dropped (channel full)",
            fwd.dropped_samples, fwd.dropped_events
        );
        // The loop is over: waiting for room is allowed now.
        let _ = fwd.tx.send(Msg::Log(0.0, Level::Warning, Text::new(&m)));
    }
    result
}

fn connect_gate_and_fly(
    run: &RigRun<'_>,
    cascade: &mut Cascade,
    budget: Duration,
    fwd: &mut Forward,
) -> Result<LoopStats> {
    let (v, trim, cfg, g) = (run.vehicle, run.trim, run.cfg, &run.rig.gate);
    let h = cfg.step_s;
    let mut backend = RigBackend::connect(run.rig, v, trim.surfaces)?;
    if let Some(note) = backend.overload_note() {
        fwd.log(0.0, Level::Info, &format!("gate: {note}"));
    }
    let speed = gate::check_speed(backend.tunnel_speed(), v.config.speed, g)?;
    fwd.log(0.0, Level::Info, &speed);
    // The transport delay before anything moves: refused when it would erode the margins.
    match backend.measure_round_trip(Duration::from_millis(100)) {
        Some(rtt) if rtt > budget => {
            return Err(config_err(format!(
                "pre-run gate refused the rig run: the link round trip is {:.1} ms (the lowest over 0.1 s), \
                 beyond the {:.1} ms of transport delay the controller's margins allow",
                rtt.as_secs_f64() * 1e3,
                budget.as_secs_f64() * 1e3
            )));
        }
        Some(rtt) => fwd.log(
            0.0,
            Level::Info,
            &format!(
                "gate: link round trip {:.2} ms (limit {:.1} ms)",
                rtt.as_secs_f64() * 1e3,
                budget.as_secs_f64() * 1e3
            ),
        ),
        None => {
            return Err(config_err(
                "pre-run gate refused the rig run: the flight computer echoed no timestamp within 0.1 s, \
                 so the transport delay cannot be measured",
            ));
        }
    }
    backend.set_delay_limit(budget);
    let mount = backend.mount();
    let tare_samples = (0.2 / h).round() as usize;
    // One pacer keeps the tare, the tare check and (a fresh one, same clock) the loop.
    let mut pacer = Pacer::new(h);
    let pace = run.rig.pace_real_time;
    let mut plant =
        HybridPlant::new_paced(backend, mount, &linearize(v, trim), trim, h, tare_samples, &mut |k| {
            if pace {
                pacer.wait(k);
            }
        })?;
    let tare = plant.tare();
    let n = ((g.tare_check_s / h).round() as usize).max(1);
    let mut sum = Wrench::default();
    let b = plant.backend_mut();
    for k in 0..n {
        if pace {
            pacer.wait((tare_samples + k) as u64);
        }
        let t = k as f64 * h;
        b.command(t, trim.surfaces);
        let w = mount.to_body(&b.read(t).counts) - tare;
        sum.force += w.force;
        sum.torque += w.torque;
        if let Some(trip) = b.check(t) {
            return Err(config_err(format!(
                "pre-run gate refused the rig run: during the tare check: {trip}"
            )));
        }
    }
    let mean = Wrench { force: sum.force / n as f64, torque: sum.torque / n as f64 };
    fwd.log(0.0, Level::Info, &gate::check_tare(&mean, g)?);
    // The probe: the loop delay measured from the physics before the timeline starts.
    let doublet = Doublet::new(
        g.probe_amplitude_deg.to_radians(),
        g.probe_hold_s,
        run.rig.limits.max_rate_deg_s.to_radians(),
    );
    // A probe refused while the host held a signal back measured the host, not the loop: again.
    let mut k_next = (tare_samples + n) as u64;
    let mut attempt = 1;
    let (summary, probe) = loop {
        let k0 = k_next;
        let p = b.probe_loop_delay(doublet, budget, g.loop_setup.delay_s, h, &mut |k| {
            k_next = k0 + k + 1;
            if pace {
                pacer.wait(k0 + k);
            }
        });
        let held = matches!(&p, Ok(Some(r)) if r.held());
        match gate::check_probe(p, budget, g) {
            Err(e) if held && attempt < PROBE_ATTEMPTS => {
                fwd.log(
                    0.0,
                    Level::Warning,
                    &format!("gate: delay probe {attempt} not trusted ({e}); probing again"),
                );
                attempt += 1;
            }
            judged => break judged?,
        }
    };
    fwd.log(0.0, Level::Info, &summary);
    if !b.watch_loop_delay(budget, Duration::from_secs_f64(g.loop_setup.delay_s), h, &probe) {
        fwd.log(
            0.0,
            Level::Warning,
            "gate: the transducer's sample counter (ft_sequence) did not advance before the run: \
             the loop delay is watched from the physics alone, which sees a growing delay only \
             where the cavitator's deflection bends (docs/rig-protocol.md §3)",
        );
    }
    let rt = &run.rig.realtime;
    let loop_cfg = LoopConfig {
        deadline: Some(run.rig.deadline_limits()),
        inject_stall: rt
            .inject_stall_at_s
            .zip(rt.inject_stall_ms)
            .map(|(at, ms)| ((at / h).round() as u64, Duration::from_secs_f64(ms * 1e-3))),
        ..cfg.clone()
    };
    let flown = fly(&mut plant, cascade, v, trim, run.timeline, &loop_cfg, fwd);
    plant.safe_stop(f64::NAN);
    // However the loop ended: neutral and gust off until the rig's STATUS confirms them.
    let confirm = plant.backend_mut().confirm_safe(Duration::from_millis(run.rig.limits.safe_confirm_ms));
    let end_t = flown.as_ref().map_or(0.0, |s| s.steps as f64 * h);
    let level = if confirm.confirmed() { Level::Info } else { Level::Error };
    fwd.log(end_t, level, &confirm.to_string());
    let mut stats = flown?;
    if confirm.confirmed() {
        let drift = tare_drift(&mut plant, tare, h, g.loop_setup.delay_s, run.rig.limits.max_tare_drift_n);
        let level = if drift.beyond() { Level::Warning } else { Level::Info };
        fwd.log(end_t, level, &drift.to_string());
        stats.tare_drift = Some(drift);
    }
    let transport = plant.backend().transport();
    fwd.log(stats.steps as f64 * h, Level::Info, &transport.to_string());
    stats.transport = Some(transport);
    Ok(stats)
}

/// The transducer's zero after the run, against the tare before it: the surfaces held neutral
/// (the gust is off) for the analysed loop delay plus 0.15 s to settle, then the mean untared
/// force over the tare's own 0.2 s (docs/rig-protocol.md §7). Reads only: the backend's
/// heartbeats keep the flight computer's watchdog fed meanwhile.
fn tare_drift(
    plant: &mut HybridPlant<RigBackend>,
    tare: Wrench,
    h: f64,
    delay_s: f64,
    limit_n: f64,
) -> sim::pacer::TareDrift {
    let mount = plant.backend().mount();
    let (settle, window) = (((delay_s + 0.15) / h).ceil() as u64, (0.2 / h).round().max(1.0) as u64);
    let mut pacer = Pacer::new(h);
    let mut sum = [0.0; 3];
    let b = plant.backend_mut();
    for k in 0..settle + window {
        pacer.wait(k);
        let f = mount.to_body(&b.read(k as f64 * h).counts).force;
        if k >= settle {
            for (s, v) in sum.iter_mut().zip([f.x, f.y, f.z]) {
                *s += v;
            }
        }
    }
    let after = sum.map(|s| s / window as f64);
    sim::pacer::TareDrift::new([tare.force.x, tare.force.y, tare.force.z], after, limit_n)
}
