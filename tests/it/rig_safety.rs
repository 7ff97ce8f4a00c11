//! The rig's safety layer against the real `hssv rig-emulator` process: each
//! injected fault aborts the run with the right reason, the surfaces are commanded to
//! neutral and the gust generator off (the emulator logs what it was told), and the MCAP
//! of the data up to the trip is finished and readable. A controller below the gate's
//! margin floors is refused before any command reaches the emulator. Each test has its
//! own emulator on its own ports, so they run in parallel; the plans are a few seconds.

use crate::support::rig as rig_support;

use campaign::run::Discard;
use campaign::{RunOptions, RunResult, run_point};
use rig::RigConfig;
use rig_support::{PLAN, emulator, number_after};
use sim::verdict::Verdict;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn out_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rig_safety").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub(crate) fn fly(name: &str, rig: RigConfig, source: &str) -> RunResult {
    let plan = scenario::compile_str(source, name, &Default::default()).expect("the plan compiles").plan;
    let opts = RunOptions {
        out_dir: Some(out_dir(name)),
        csv_dir: None,
        scenario: name.into(),
        rig: Some(rig),
        ..RunOptions::default()
    };
    run_point(&plan, &opts, &mut Discard)
}

/// Flies the plan against an emulator with `faults`; asserts the abort, its reason, the
/// safe stop and a readable MCAP with the trip as an error event.
pub(crate) fn aborts_with(name: &str, faults: &[&str], want: &str) -> RunResult {
    let emu = emulator(faults);
    let r = fly(name, emu.rig(), PLAN);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let reason = r.abort_reason.clone().unwrap_or_default();
    if !reason.contains(want) {
        let rec = record::read(r.artifact.clone().unwrap()).unwrap();
        let ev: Vec<String> = rec.messages[record::EVENTS_TOPIC]
            .iter()
            .map(|e| format!("{} {}", e.log_time_ns, e.value["message"]))
            .collect();
        eprintln!("DEBUG {name}: {ev:#?}");
    }
    assert!(reason.contains(want), "abort reason {reason:?} should say {want:?}");
    let lines = emu.wait_safe();
    assert!(
        lines.iter().any(|l| l.starts_with("gust ") && l.contains("on=1")),
        "the gust was on: {lines:#?}"
    );
    let path = r.artifact.clone().expect("a recording");
    let rec = record::read(&path).unwrap();
    assert!(rec.complete, "the MCAP is finished");
    let events = &rec.messages[record::EVENTS_TOPIC];
    let abort = events.iter().find(|e| e.value["message"].as_str().is_some_and(|m| m.starts_with("abort:")));
    let abort = abort.unwrap_or_else(|| panic!("no abort event: {events:#?}"));
    assert_eq!(abort.value["level"], 4, "an error-level log");
    let said = |prefix: &str| {
        events.iter().any(|e| e.value["message"].as_str().is_some_and(|m| m.starts_with(prefix)))
    };
    assert!(said("real-time thread: "), "the loop's thread says what it obtained: {events:#?}");
    assert!(said("gate: tared reading") && said("gate: tunnel speed"), "the gate's figures: {events:#?}");
    let samples = rec.messages.values().map(Vec::len).max().unwrap_or(0);
    assert!(samples > 50, "the data up to the trip was kept ({samples} messages)");
    assert!(r.metrics.contains_key("loop_jitter_p99_us"), "{:?}", r.metrics.keys());
    eprintln!("{name}: {reason}; jitter p99 {} µs", r.metrics["loop_jitter_p99_us"]);
    r
}

#[test]
fn rt_a_stalled_transducer_stream_trips_the_watchdog() {
    aborts_with("stall", &["--stall-after-s", "2.5"], "transducer watchdog");
}

/// The transducer watchdog at its default, as a rig flies: from the emulator's last record
/// the surfaces are neutral at the emulator within the watchdog and a few loop steps. This
/// 2-vCPU VM does not always hold the default limits (docs/rig-protocol.md §4): a trip of
/// its own before the stall is reported as a skip with its reason, never taken as a pass.
#[test]
fn rt_at_the_default_limits_a_stalled_stream_is_neutral_within_the_default_watchdog() {
    let emu = emulator(&["--stall-after-s", "2.5"]);
    let rig = emu.rig_at_defaults();
    let limit_ms = rig.limits.watchdog_ms;
    let r = fly("stall_default", rig, PLAN);
    let reason = r.abort_reason.clone().unwrap_or_default();
    let lines = emu.wait_safe();
    let wall = |l: &String| field::<i64>(l, "wall_us=");
    let stall = lines.iter().position(|l| l.starts_with("stall "));
    // Still flying when the stream stopped: the last command before it was not neutral.
    let flying = stall.is_some_and(|i| {
        lines[..i].iter().rev().find(|l| l.starts_with("servo ")).is_some_and(|l| l.contains("neutral=0"))
    });
    let (Some(i), true) = (stall, flying) else {
        crate::support::skipped(
            "rig_safety::rt_at_the_default_limits_a_stalled_stream_is_neutral_within_the_default_watchdog",
            &format!("this machine did not hold the default limits until the stall: {reason}"),
        );
        return;
    };
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    assert!(
        reason.starts_with("transducer watchdog: no sample for")
            && reason.contains(&format!("(limit {limit_ms} ms)")),
        "{reason}"
    );
    let neutral = lines[i..]
        .iter()
        .find(|l| l.starts_with("servo ") && l.contains("neutral=1"))
        .unwrap_or_else(|| panic!("no neutral command after the stall: {lines:#?}"));
    let after = Duration::from_micros((wall(neutral).unwrap() - wall(&lines[i]).unwrap()).max(0) as u64);
    let within = crate::support::budget(Duration::from_millis(limit_ms + 20));
    eprintln!("stall_default: neutral {after:?} after the stall; {reason}");
    // The stall's line can come later than the last record (the emulator sends the records
    // it is behind on together): the age the watchdog saw is the lower bound, the wall clock
    // of the neutral command the upper one.
    let age_ms: f64 = reason.split("for ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!(age_ms >= limit_ms as f64, "tripped before its limit: {reason}");
    assert!(
        after <= within,
        "neutral {after:?} after the stall, the watchdog {limit_ms} ms (within {within:?}): {reason}"
    );
}

/// The link watchdog at its default, as a rig flies: from the flight computer's last STATUS
/// the surfaces are commanded neutral within the watchdog and a few loop steps. A trip of this
/// VM's own before the loss is reported as a skip with its reason, as above.
#[test]
fn rt_at_the_default_limits_a_lost_link_is_commanded_neutral_within_the_default_watchdog() {
    let emu = emulator(&["--link-loss-after-s", "2.5"]);
    let rig = emu.rig_at_defaults();
    let limit_ms = rig.limits.link_watchdog_ms;
    let r = fly("link_default", rig, PLAN);
    let reason = r.abort_reason.clone().unwrap_or_default();
    let lines = emu.wait_safe();
    let wall = |l: &String| field::<i64>(l, "wall_us=");
    let lost = lines.iter().position(|l| l.starts_with("link loss "));
    let flying = lost.is_some_and(|i| {
        lines[..i].iter().rev().find(|l| l.starts_with("servo ")).is_some_and(|l| l.contains("neutral=0"))
    });
    let (Some(i), true) = (lost, flying) else {
        crate::support::skipped(
            "rig_safety::rt_at_the_default_limits_a_lost_link_is_commanded_neutral_within_the_default_watchdog",
            &format!("this machine did not hold the default limits until the link loss: {reason}"),
        );
        return;
    };
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    assert!(
        reason.starts_with("link watchdog: no valid flight-computer status for")
            && reason.contains(&format!("(limit {limit_ms} ms;")),
        "{reason}"
    );
    let neutral = lines[i..]
        .iter()
        .find(|l| l.starts_with("servo ") && l.contains("neutral=1"))
        .unwrap_or_else(|| panic!("no neutral command after the link loss: {lines:#?}"));
    let after = Duration::from_micros((wall(neutral).unwrap() - wall(&lines[i]).unwrap()).max(0) as u64);
    let within = crate::support::budget(Duration::from_millis(limit_ms + 20));
    eprintln!("link_default: neutral {after:?} after the link loss; {reason}");
    let age_ms: f64 =
        reason.split("status for ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!(age_ms >= limit_ms as f64, "tripped before its limit: {reason}");
    assert!(
        after <= within,
        "neutral {after:?} after the link loss, the watchdog {limit_ms} ms (within {within:?}): {reason}"
    );
}

#[test]
fn rt_a_packet_loss_burst_trips_the_watchdog() {
    aborts_with("burst", &["--loss-burst-after-s", "2.5", "--loss-burst-ms", "300"], "transducer watchdog");
}

#[test]
fn rt_saturated_counts_abort() {
    aborts_with("saturate", &["--saturate-after-s", "2.5"], "transducer saturated");
}

#[test]
fn rt_a_bad_transducer_status_aborts() {
    aborts_with("status", &["--bad-status-after-s", "2.5"], "transducer status 0x80000000");
}

#[test]
fn rt_losing_the_link_trips_the_link_watchdog() {
    aborts_with("link", &["--link-loss-after-s", "2.5"], "link watchdog");
}

#[test]
fn rt_corrupt_link_packets_trip_the_link_watchdog_and_are_counted() {
    let r = aborts_with("corrupt", &["--corrupt-after-s", "2.5"], "link watchdog");
    let reason = r.abort_reason.unwrap();
    let n: u64 = reason
        .split_whitespace()
        .zip(reason.split_whitespace().skip(1))
        .find_map(|(a, b)| (b == "checksum").then(|| a.parse().ok()).flatten())
        .unwrap_or(0);
    assert!(n > 0, "{reason}");
}

#[test]
fn rt_a_controller_below_the_margin_floors_is_refused_before_anything_moves() {
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    rig.gate.min_phase_margin_deg = 89.0;
    let r = fly("floors", rig, PLAN);
    assert_eq!(r.verdict, Verdict::Error, "{r:#?}");
    let e = r.error.unwrap_or_default();
    eprintln!("{e}");
    assert!(e.contains("pre-run gate refused") && e.contains("below the floor 89°"), "{e}");
    assert!(e.contains("phase margin") && e.contains("gain margin"), "the figures are given: {e}");
    // The gate refused before connecting: the emulator never received a single command.
    assert!(r.artifact.is_none());
    assert!(emu.lines().is_empty(), "{:#?}", emu.lines());
}

#[test]
fn rt_a_plan_beyond_the_rig_limits_and_a_wrong_tunnel_speed_are_refused() {
    let emu = emulator(&["--tunnel-speed-m-s", "5.5"]);
    let mut rig = emu.rig();
    rig.gate.plan.theta_ref_max_deg = 1.0;
    let r = fly("limits", rig.clone(), PLAN);
    let e = r.error.unwrap_or_default();
    assert!(e.contains("outside the rig's limits") && e.contains("beyond ±1°"), "{e}");
    assert!(emu.lines().is_empty(), "{:#?}", emu.lines());
    rig.gate.plan.theta_ref_max_deg = 15.0;
    let r = fly("speed", rig, PLAN);
    let e = r.error.unwrap_or_default();
    assert!(e.contains("tunnel runs at 5.500 m/s"), "{e}");
    // Connected, but only ever told neutral.
    let lines = emu.lines();
    assert!(lines.iter().filter(|l| l.starts_with("servo ")).all(|l| l.contains("neutral=1")), "{lines:#?}");
}

#[test]
fn rt_a_rig_limit_tighter_than_the_vehicles_bounds_the_envelope_of_a_rig_run() {
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    // Tighter than the vehicle file's 120 deg/s (a 2° step moves faster), looser than its 30°.
    rig.limits.max_pitch_rate_deg_s = Some(0.5);
    rig.limits.max_pitch_deg = Some(90.0);
    let r = fly("rig_envelope", rig, PLAN);
    assert!(r.error.is_none(), "{:?}", r.error);
    let check = |limit: &str| {
        r.checks.iter().find(|c| c.name.starts_with(&format!("envelope {limit} "))).cloned().unwrap_or_else(
            || {
                panic!("no {limit} check in {:#?}", r.checks);
            },
        )
    };
    let rate = check("pitch_rate_deg_s");
    assert_eq!((rate.verdict, rate.bound.as_str()), (Verdict::Fail, "<= 0.5 deg/s"), "{rate:?}");
    assert!(rate.message.ends_with("bound from the rig limits"), "{}", rate.message);
    let pitch = check("pitch_deg");
    assert_eq!((pitch.verdict, pitch.bound.as_str()), (Verdict::Pass, "<= 30 deg"), "{pitch:?}");
    assert!(pitch.message.ends_with("bound from the vehicle file"), "{}", pitch.message);
    assert_eq!(r.verdict, Verdict::Fail);
}

#[test]
fn rt_an_operator_stop_aborts_a_rig_run_with_the_surfaces_to_neutral() {
    let emu = emulator(&[]);
    let stop: sim::engine::StopFlag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let raise = stop.clone();
    let lines = emu.lines.clone();
    // Raise the stop once the run is under way (the step has been commanded: non-neutral).
    std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if lines.lock().unwrap().iter().any(|l| l.starts_with("servo ") && l.contains("neutral=0")) {
                std::thread::sleep(Duration::from_millis(300));
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        raise.store(true, std::sync::atomic::Ordering::Relaxed);
    });
    let plan = scenario::compile_str(PLAN, "stop", &Default::default()).unwrap().plan;
    let opts = RunOptions {
        out_dir: Some(out_dir("stop")),
        csv_dir: None,
        rig: Some(emu.rig()),
        stop: Some(stop),
        ..RunOptions::default()
    };
    let r = run_point(&plan, &opts, &mut Discard);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    assert!(r.abort_reason.as_deref().is_some_and(|s| s.starts_with("operator abort")), "{r:?}");
    emu.wait_safe();
    assert!(record::read(r.artifact.unwrap()).unwrap().complete);
}

#[test]
fn rt_a_command_beyond_the_rate_limit_is_never_sent_and_aborts() {
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    // The controller's answer to the 2° step moves the cavitator faster than 5°/s.
    rig.limits.max_rate_deg_s = 5.0;
    let r = fly("rate", rig, PLAN);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let reason = r.abort_reason.unwrap_or_default();
    assert!(reason.contains("cavitator command rate") && reason.contains("limit 5°/s"), "{reason}");
    let lines = emu.wait_safe();
    // Every command the loop sent moved less than 5°/s from the one before it (the safe
    // stop's return to neutral is the only exception, and is left out).
    let servo: Vec<(f64, f64)> = lines
        .iter()
        .filter(|l| l.starts_with("servo ") && l.contains("neutral=0"))
        .filter_map(|l| {
            let field =
                |k: &str| l.split_whitespace().find_map(|w| w.strip_prefix(k)).and_then(|v| v.parse().ok());
            Some((field("t=")?, field("cav=")?))
        })
        .collect();
    for w in servo.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t1 > t0 {
            assert!(((c1 - c0) / (t1 - t0)).abs().to_degrees() <= 5.0 + 1e-6, "{w:?} in {lines:#?}");
        }
    }
}

/// `key=value` of an emulator log line, parsed.
pub(crate) fn field<T: std::str::FromStr>(line: &str, key: &str) -> Option<T> {
    line.split_whitespace().find_map(|w| w.strip_prefix(key)).and_then(|v| v.parse().ok())
}

/// The abort time in a reason "… (at 1.250 s; …)".
fn abort_at(reason: &str) -> f64 {
    reason.split("(at ").nth(1).and_then(|r| r.split(' ').next()).and_then(|v| v.parse().ok()).unwrap_or(-1.0)
}

#[test]
fn rt_a_stall_of_the_loop_thread_past_the_lateness_limit_trips_with_the_figures() {
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    // Above this VM's own freezes (50–60 ms): only the injected stall can trip it.
    rig.limits.max_late_ms = 100.0;
    rig.realtime.inject_stall_at_s = Some(1.5);
    rig.realtime.inject_stall_ms = Some(250.0);
    let r = fly("deadline", rig, PLAN);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let reason = r.abort_reason.clone().unwrap_or_default();
    assert!(
        reason.contains("loop deadline: a step started") && reason.contains("(limit 100 ms)"),
        "{reason}"
    );
    let late_ms: f64 =
        reason.split("started ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!(late_ms >= 240.0, "the figures: {reason}");
    let at = abort_at(&reason);
    assert!((1.5..1.8).contains(&at), "tripped at the stall, not before: {reason}");
    emu.wait_safe();
}

/// The deadline monitor at its default `max_late_ms`, every other limit at its default too:
/// a stall of the loop's thread of three times the limit trips the run at the stall with the
/// figures. A trip of this VM's own before the stall (docs/rig-protocol.md §4) is reported as
/// a skip with its reason, never taken as a pass.
#[test]
fn rt_at_the_default_limits_a_loop_stall_past_max_late_ms_trips_at_the_stall() {
    let emu = emulator(&[]);
    let mut rig = emu.rig_at_defaults();
    let limit_ms = rig.limits.max_late_ms;
    rig.realtime.inject_stall_at_s = Some(1.5);
    rig.realtime.inject_stall_ms = Some(3.0 * limit_ms);
    let r = fly("deadline_default", rig, PLAN);
    let reason = r.abort_reason.clone().unwrap_or_default();
    let at = abort_at(&reason);
    if r.verdict == Verdict::Aborted && (0.0..1.5).contains(&at) {
        crate::support::skipped(
            "rig_safety::rt_at_the_default_limits_a_loop_stall_past_max_late_ms_trips_at_the_stall",
            &format!("this machine did not hold the default limits until the stall: {reason}"),
        );
        return;
    }
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    assert!(
        reason.starts_with("loop deadline: a step started")
            && reason.contains(&format!("(limit {limit_ms:.0} ms)")),
        "{reason}"
    );
    let late_ms: f64 =
        reason.split("started ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    eprintln!("deadline_default: {reason}");
    assert!(late_ms > limit_ms, "the figures: {reason}");
    assert!((1.5..1.6).contains(&at), "tripped at the stall: {reason}");
    emu.wait_safe();
}

#[test]
fn rt_a_loop_stall_within_the_limits_catches_up_without_a_burst_of_stale_commands() {
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    // 60 ms spans two controller periods (25 ms): the old loop sent three commands at once.
    rig.realtime.inject_stall_at_s = Some(2.0);
    rig.realtime.inject_stall_ms = Some(60.0);
    let r = fly("noburst", rig, PLAN);
    assert_ne!(r.verdict, Verdict::Aborted, "{r:#?}");
    assert!(r.metrics["loop_late_max_us"] >= 55_000.0, "{:?}", r.metrics);
    assert!(r.metrics["loop_overruns"] >= 30.0, "the catch-up steps are overruns: {:?}", r.metrics);
    let lines = emu.lines();
    let servo: Vec<(f64, i64)> = lines
        .iter()
        .filter(|l| l.starts_with("servo ") && l.contains("neutral=0"))
        .filter_map(|l| Some((field(l, "t=")?, field(l, "sent_us=")?)))
        .collect();
    assert!(servo.len() > 100, "{lines:#?}");
    // Around the stall the runner still sends the commands apart, never several at once (by the
    // packets' own send times: the emulator, held off by a loaded host, reads queued ones together).
    for w in servo.windows(2).filter(|w| (1.9..2.2).contains(&w[0].0) && (1.9..2.2).contains(&w[1].0)) {
        let ((t0, w0), (t1, w1)) = (w[0], w[1]);
        assert!(w1 - w0 > 5_000, "two commands {} µs apart: t={t0} and t={t1}", w1 - w0);
    }
    // The command after the stall was sent once the loop was back on time: the commands for
    // 2.025 and 2.050 s were held, and only the newest went out.
    let after: Vec<f64> = servo.iter().map(|s| s.0).filter(|t| (2.0..2.2).contains(t)).collect();
    assert!(!after.iter().any(|t| (t - 2.025).abs() < 1e-9), "a stale command was sent: {after:?}");
}

#[test]
fn rt_a_100_ms_transport_delay_is_refused_at_connect() {
    let emu = emulator(&["--delay-ms", "100"]);
    let r = fly("delay_connect", emu.rig(), PLAN);
    assert_eq!(r.verdict, Verdict::Error, "{r:#?}");
    let e = r.error.unwrap_or_default();
    assert!(e.contains("link round trip is 10") && e.contains("the controller's margins allow"), "{e}");
    // Connected, but only ever told neutral.
    let lines = emu.lines();
    assert!(lines.iter().filter(|l| l.starts_with("servo ")).all(|l| l.contains("neutral=1")), "{lines:#?}");
}

#[test]
fn rt_a_100_ms_transport_delay_arising_in_the_run_trips_it() {
    let r = aborts_with("delay_run", &["--delay-ms", "100", "--faults-after-s", "2.5"], "delay");
    let reason = r.abort_reason.unwrap();
    assert!(reason.contains("link round trip") && reason.contains("margins"), "{reason}");
    // Two watches see it, whichever first: the force records arriving 100 ms later than the
    // transducer's clock says they were sampled, or the round trip (then at least 100 ms).
    if reason.contains("by the transducer's own sample clock") {
        let grown = number_after(&reason, "the force records ");
        assert!((50.0..=110.0).contains(&grown), "{reason}");
    } else {
        assert!(reason.contains("transport delay"), "{reason}");
        assert!(r.metrics["rig_link_rtt_max_ms"] >= 100.0, "{:?}", r.metrics);
    }
    assert!(r.metrics["rig_link_rtt_p50_ms"] < 50.0, "before the delay the round trip was short");
}

#[test]
fn rt_a_loss_rate_above_the_limit_trips() {
    let r = aborts_with("lossrate", &["--loss-pct", "20", "--faults-after-s", "2.5"], "transducer loss rate");
    assert!(r.abort_reason.unwrap().contains("limit 5 %"));
}

#[test]
fn rt_corruption_starting_at_a_time_trips_the_link_watchdog() {
    aborts_with("corrupt_pct", &["--corrupt-pct", "100", "--faults-after-s", "2.5"], "link watchdog");
}

#[test]
fn rt_each_flight_computer_fault_bit_trips() {
    // One after the other: four emulators at once beside the other rig tests starve this VM.
    let cases = [
        ("servo_fault", "0x00000002"),
        ("gust_fault", "0x00000004"),
        ("controller_fault", "0x00000008"),
        ("estop", "0x00000010"),
    ];
    for (bit, word) in cases {
        let want = format!("flight computer status {word}");
        aborts_with(&format!("fc_{bit}"), &["--fc-status", bit, "--fc-status-after-s", "2.5"], &want);
    }
}

#[test]
fn rt_an_overload_trips_and_an_unset_limit_is_the_calibrations_rated_range() {
    let emu = emulator(&["--overload-after-s", "2.5", "--overload-n", "2000"]);
    let mut rig = emu.rig();
    rig.limits.max_force_n = Some(1000.0);
    let r = fly("overload", rig, PLAN);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let reason = r.abort_reason.unwrap_or_default();
    assert!(reason.contains("overload: |F| = ") && reason.contains("limit 1000 N"), "{reason}");
    // max_torque_nm is unset: the emulator calibration's rated range (i32::MAX counts at 1e6 counts/N m).
    assert!(reason.contains("N m (limit 2147.5 N m)"), "{reason}");
    // Fault times count from the stream's start, before the tare and the delay probe: 2.5 s is about 1 s of run.
    assert!(abort_at(&reason) >= 0.8, "{reason}");
    emu.wait_safe();
}

#[test]
fn rt_reordering_and_jitter_from_a_time_are_counted_from_then_on() {
    let emu = emulator(&["--reorder-pct", "10", "--jitter-ms", "0.5", "--faults-after-s", "3.0"]);
    let mut rig = emu.rig();
    // What is under test is when the faults start, not the loss-rate limit.
    rig.limits.max_loss_pct = 50.0;
    let r = fly("reorder_at", rig, PLAN);
    assert_ne!(r.verdict, Verdict::Aborted, "{r:#?}");
    let rec = record::read(r.artifact.clone().unwrap()).unwrap();
    let at: Vec<f64> = rec.messages[record::EVENTS_TOPIC]
        .iter()
        .filter(|e| e.value["message"].as_str().is_some_and(|m| m.contains("reordered")))
        .map(|e| e.log_time_ns as f64 * 1e-9)
        .collect();
    assert!(!at.is_empty(), "reordering was seen");
    // Fault times count from the stream's start (before the tare and the probe): 3 s is about 1.5 s of run.
    assert!(at.iter().all(|&t| t >= 1.2), "none before the faults started: {at:?}");
}

/// The emulator process shifts its tare on command (`--bias-step-after-s`): the force the
/// backend reads along the sensor's x axis steps by the injected newtons, not by noise.
#[test]
fn rt_a_tare_bias_step_at_the_emulator_process_shifts_the_measured_force_by_its_size() {
    use model::vehicle::{Surfaces, Vehicle};
    use sim::transducer::TransducerBackend;
    let emu = emulator(&["--bias-step-after-s", "0.3", "--bias-step-n", "5"]);
    let mut cfg = emu.rig();
    cfg.transducer.mode = rig::RdtMode::Realtime;
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let mut b = rig::RigBackend::connect(&cfg, &v, Surfaces::default()).unwrap();
    let per_n = b.mount().counts_per_force;
    let mut pacer = sim::pacer::Pacer::new(1e-3);
    let mut fx = Vec::new();
    for k in 0..600u64 {
        pacer.wait(k);
        let t = k as f64 * 1e-3;
        if k.is_multiple_of(25) {
            b.command(t, Surfaces::default());
        }
        fx.push(b.read(t).counts[0] as f64 / per_n);
    }
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (before, after) = (mean(&fx[50..150]), mean(&fx[500..600]));
    assert!((after - before - 5.0).abs() < 0.5, "Fx {before:.2} N → {after:.2} N");
}
