//! What the rig can be trusted with, against the real `hssv rig-emulator` process: no active
//! command once a fault is reported, a value no rig can report is a trip like any other, the
//! safe stop is resent until the rig confirms it, and the loop's transport delay is measured
//! from the physics (the forces' lag behind the reported deflections plus the link round
//! trip) before and during the run.

use crate::rig_safety::{aborts_with, field, fly};
use crate::support::rig::{PLAN, emulator, emulator_on, number_after};
use model::vehicle::{Surfaces, Vehicle};
use sim::transducer::{Gust, TransducerBackend};
use sim::verdict::Verdict;
use std::time::Duration;

/// The events of a run's recording, as text.
fn events(r: &campaign::RunResult) -> Vec<String> {
    let rec = record::read(r.artifact.clone().expect("a recording")).unwrap();
    rec.messages[record::EVENTS_TOPIC]
        .iter()
        .filter_map(|e| e.value["message"].as_str().map(String::from))
        .collect()
}

#[test]
fn rt_once_the_flight_computer_reports_a_fault_no_deflection_or_gust_on_leaves_the_runner() {
    let emu = emulator(&["--fc-status", "servo_fault", "--fc-status-after-s", "0.5"]);
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let mut b = rig::RigBackend::connect(&emu.rig(), &v, Surfaces::default()).unwrap();
    // Heartbeats only (no read): the fault arrives in a STATUS the loop has not checked yet.
    // The fault comes 0.5 s after the stream started (before connect returned): 1 s is past it.
    b.measure_round_trip(Duration::from_secs(1));
    b.set_gust(1.0, Gust { on: true, amplitude: 0.01, frequency_hz: 1.0, phase_rad: 0.0 });
    b.command(1.0, Surfaces { cav: 0.02, fin: 0.0 });
    let trip = b.tripped().expect("the reported fault tripped the backend");
    assert!(trip.to_string().contains("flight computer status 0x00000002 (SERVO_FAULT)"), "{trip}");
    let lines = emu.wait_safe();
    assert!(
        !lines.iter().any(|l| l.starts_with("gust ") && l.contains("on=1")),
        "a gust on left: {lines:#?}"
    );
    assert!(
        !lines.iter().any(|l| l.starts_with("servo ") && l.contains("neutral=0")),
        "a deflection left: {lines:#?}"
    );
}

#[test]
fn rt_a_nan_measured_position_from_the_flight_computer_is_a_trip_kept_like_any_other() {
    let r = aborts_with(
        "nan_position",
        &["--bad-position-after-s", "2.5"],
        "flight computer reports a measured cavitator position that is not a number",
    );
    assert!(!r.error.clone().unwrap_or_default().contains("diverged"), "not a model error: {r:#?}");
    assert!(r.metrics.contains_key("loop_late_max_us"), "metrics up to the trip: {:?}", r.metrics.keys());
}

#[test]
fn rt_an_implausible_measured_position_is_a_trip_naming_its_source() {
    let r = aborts_with(
        "far_position",
        &["--bad-position-after-s", "2.5", "--bad-position-rad", "1.5"],
        "flight computer reports a measured cavitator position of 85.94°",
    );
    assert!(r.abort_reason.unwrap().contains("beyond the plausible"));
}

#[test]
fn rt_a_flight_computer_status_with_undefined_bits_is_a_malformed_record_not_a_status() {
    let r = aborts_with(
        "fc_garbage",
        &["--fc-status", "0x5235a23d", "--fc-status-after-s", "2.5"],
        "link watchdog",
    );
    let ev = events(&r);
    assert!(ev.iter().any(|e| e.contains("malformed")), "{ev:#?}");
    assert!(!ev.iter().any(|e| e.contains("0x5235a23d")), "garbage reported as a status: {ev:#?}");
}

#[test]
fn rt_after_a_trip_neutral_is_resent_until_a_restarted_rig_confirms_it() {
    let first = emulator(&[]);
    let (rdt, link, http) = (first.rdt_port, first.link_port, first.http_port);
    let mut rig = first.rig();
    // Generous: the new emulator process must start (a loaded machine) before it can answer.
    rig.limits.safe_confirm_ms = 20_000;
    let lines = first.lines.clone();
    let restarter = std::thread::spawn(move || {
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while !lines.lock().unwrap().iter().any(|l| l.starts_with("gust ") && l.contains("on=1")) {
            assert!(std::time::Instant::now() < deadline, "the run never started");
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(300));
        drop(first);
        // Dead for three of the run's watchdogs (200 ms): the run has tripped before the rig returns.
        std::thread::sleep(Duration::from_millis(600));
        emulator_on(rdt, link, http, &[])
    });
    let r = fly("restart", rig, PLAN);
    let second = restarter.join().unwrap();
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let ev = events(&r);
    let confirmed = ev.iter().find(|e| e.starts_with("safe stop confirmed"));
    assert!(confirmed.is_some(), "{ev:#?}");
    eprintln!("{}", confirmed.unwrap());
    let lines = second.wait_safe();
    assert!(lines.iter().any(|l| l.starts_with("servo ") && l.contains("neutral=1")), "{lines:#?}");
    assert!(lines.iter().any(|l| l.starts_with("gust ") && l.contains("on=0")), "{lines:#?}");
}

#[test]
fn rt_an_unconfirmed_safe_stop_is_recorded_as_such() {
    let emu = emulator(&["--link-loss-after-s", "2.5"]);
    let mut rig = emu.rig();
    rig.limits.safe_confirm_ms = 300;
    let r = fly("unconfirmed", rig, PLAN);
    assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
    let ev = events(&r);
    assert!(
        ev.iter().any(|e| e.starts_with("safe stop NOT confirmed") && e.contains("within 300 ms")),
        "{ev:#?}"
    );
}

/// The probe's figures from the gate's event or refusal.
fn probe_delay_ms(text: &str) -> f64 {
    number_after(text, "loop transport delay ")
}

#[test]
fn rt_a_constant_60_ms_force_path_delay_is_refused_before_the_timeline_with_both_figures() {
    let emu = emulator(&["--force-delay-ms", "60"]);
    let r = fly("force_delay", emu.rig(), PLAN);
    assert_eq!(r.verdict, Verdict::Error, "{r:#?}");
    let e = r.error.unwrap_or_default();
    eprintln!("{e}");
    assert!(
        e.contains("delay probe measured") && e.contains("margins allow 38.8 ms beyond the analysed 100 ms"),
        "{e}"
    );
    let d = probe_delay_ms(&e);
    // The probe's resolution: it reads −15…+15 ms at the nominal delay (docs/rig-protocol.md §3).
    assert!((45.0..75.0).contains(&d), "{e}");
    // The timeline never started: its gust never came on.
    let lines = emu.lines();
    assert!(!lines.iter().any(|l| l.starts_with("gust ") && l.contains("on=1")), "{lines:#?}");
}

#[test]
fn rt_a_60_ms_delay_on_the_command_direction_alone_is_refused_before_the_timeline() {
    let emu = emulator(&["--command-delay-ms", "60"]);
    let r = fly("command_delay", emu.rig(), PLAN);
    assert_eq!(r.verdict, Verdict::Error, "{r:#?}");
    let e = r.error.unwrap_or_default();
    assert!(e.contains("link round trip is 6") && e.contains("margins allow"), "{e}");
    let lines = emu.lines();
    assert!(!lines.iter().any(|l| l.starts_with("gust ") && l.contains("on=1")), "{lines:#?}");
}

/// When a 40 ms/s ramp on the force stream from `after` s of streaming (about 1 s into the
/// run at 2.5) crossed the allowance and when the run aborted, from the emulator's log (wall
/// clock, µs, and t = 0 at the plan's start), with the abort reason. `extra` adds emulator flags.
struct Ramp {
    crossing: i64,
    tripped: i64,
    t0: i64,
    reason: String,
    stale: Option<String>,
    events: Vec<String>,
}

impl Ramp {
    fn fly(after: &str, extra: &[&str]) -> std::result::Result<Self, String> {
        let mut faults = vec!["--force-delay-ramp-ms-per-s", "40", "--faults-after-s", after, "--realtime"];
        faults.extend_from_slice(extra);
        let emu = emulator(&faults);
        let mut rig = emu.rig();
        // Below half the allowance: every hold that keeps the physics' window untrusted is a
        // stale warning. The emulator plays hardware with its own CPU (`--realtime`).
        rig.limits.stale_ms = 19;
        // Each its own recording: the tests flying ramps may run at once.
        let name = format!("force_ramp_{after}{}", extra.concat().replace('-', "_"));
        let r = fly(&name, rig, PLAN);
        // A probe flown again on a loaded machine may meet the ramp: refused, rightly, before the timeline.
        if r.verdict == Verdict::Error && r.error.as_deref().is_some_and(|e| e.contains("gate refused")) {
            return Err(r.error.unwrap_or_default());
        }
        let events = events(&r);
        let stale = events.iter().find(|e| e.starts_with("transducer: stale")).cloned();
        // Records held back again and again keep the physics' window untrusted to the end.
        if let (false, Some(stale)) = (r.verdict == Verdict::Aborted, &stale) {
            return Err(format!("not aborted ({:?}), {stale}", r.verdict));
        }
        assert_eq!(r.verdict, Verdict::Aborted, "{r:#?}");
        let reason = r.abort_reason.clone().unwrap_or_default();
        assert!(
            reason.contains("loop delay: force path delay")
                && reason.contains("margins allow 38.8 ms beyond 100 ms"),
            "{reason}"
        );
        let lines = emu.wait_safe();
        let wall = |prefix: &str, has: &str| -> Vec<i64> {
            lines
                .iter()
                .filter(|l| l.starts_with(prefix) && l.contains(has))
                .filter_map(|l| field::<i64>(l, "wall_us="))
                .collect()
        };
        let active = wall("faults active", "")[0];
        let crossing = active + ((38.8 - number_after(&reason, "link round trip ")) / 40.0 * 1e6) as i64;
        let tripped = *wall("servo ", "neutral=1").iter().find(|&&w| w > active).expect("the trip's neutral");
        // The plan's gust comes on at t = 0.5 s: the run's clock on the emulator's.
        let t0 = wall("gust ", "on=1")[0] - 500_000;
        Ok(Self { crossing, tripped, t0, reason, stale, events })
    }

    /// Seconds from the crossing to the trip's neutral command.
    fn after_s(&self) -> f64 {
        (self.tripped - self.crossing) as f64 * 1e-6
    }
}

/// A ramp of 40 ms/s on the force stream from about 1 s into the run is aborted within 1 s
/// (× the tests' slack) of crossing the allowance (docs/rig-protocol.md §3): the force records
/// arrive later and later than the transducer's own sample counter says they were sampled, which
/// the sample-clock watch reads within 50–100 ms of records, whatever the surfaces do.
#[test]
fn rt_a_ramped_force_path_delay_aborts_within_a_second_of_crossing_the_allowance() {
    let within = crate::support::budget(Duration::from_secs(1)).as_secs_f64();
    let mut refused = Vec::new();
    for attempt in 1..=3 {
        let r = match Ramp::fly("2.5", &[]) {
            Ok(r) => r,
            Err(e) => {
                refused.push(format!("run {attempt}: {e}"));
                continue;
            }
        };
        eprintln!(
            "{}\nramp 40 ms/s: aborted {:.3} s after the delay crossed the allowance",
            r.reason,
            r.after_s()
        );
        assert!(r.reason.contains("by the transducer's own sample clock"), "{}", r.reason);
        // A trip a little before the computed crossing is the round trip's change meanwhile.
        assert!(r.after_s() > -0.05 && r.after_s() < within, "{} s: {}", r.after_s(), r.reason);
        return;
    }
    panic!("the gate refused every run: {refused:?}");
}

/// The same ramp with a box that leaves its sample counter at 0 (`--frozen-ft-sequence`): the
/// physics alone watches (the run says so), and sees the delay where the cavitator's deflection
/// bends: 0.6–1.3 s after the crossing by the gust's phase (docs/rig-protocol.md §3). A run
/// later than 1 s is flown again, up to 3 times, and every run must abort within 1.5 s (× the
/// tests' slack) unless the host held a record back (a hold beyond half the allowance keeps the
/// window untrusted for 1.8 s, told by its stale warning) or the gate refused, reported as skipped.
#[test]
fn rt_with_no_sample_counter_a_ramped_delay_is_aborted_from_the_physics() {
    let within = crate::support::budget(Duration::from_secs(1)).as_secs_f64();
    let bound = crate::support::budget(Duration::from_millis(1500)).as_secs_f64();
    let (mut late, mut the_hosts) = (Vec::new(), true);
    for attempt in 1..=3 {
        let r = match Ramp::fly("2.5", &["--frozen-ft-sequence"]) {
            Ok(r) => r,
            Err(e) => {
                late.push(format!("run {attempt}: {e}"));
                continue;
            }
        };
        eprintln!(
            "{}\nphysics alone, run {attempt}: aborted {:.3} s after the crossing",
            r.reason,
            r.after_s()
        );
        assert!(r.reason.contains("behind the reported deflections"), "{}", r.reason);
        let said = r.events.iter().any(|e| e.contains("sample counter (ft_sequence) did not advance"));
        assert!(said, "the run says the physics alone watches: {:#?}", r.events);
        assert!(r.after_s() > -0.1, "{} s: {}", r.after_s(), r.reason);
        if r.after_s() < within {
            return;
        }
        match &r.stale {
            // Held: the time is the hold's (the window untrusted 1.8 s after each), not the rule's.
            Some(stale) => late.push(format!("run {attempt}: {:.3} s, {stale}", r.after_s())),
            None => {
                assert!(r.after_s() < bound, "{} s: {}", r.after_s(), r.reason);
                late.push(format!("run {attempt}: {:.3} s", r.after_s()));
                the_hosts = false;
            }
        }
    }
    if !the_hosts {
        eprintln!("the physics alone later than 1 s in every run (each within {bound} s): {late:?}");
        return;
    }
    crate::support::skipped(
        "rig_trust::rt_with_no_sample_counter_a_ramped_delay_is_aborted_from_the_physics",
        &format!("the host held a record back, or the gate refused, in every run: {late:?}"),
    );
}

/// Nominal runs of the test plan (gust on, noise on): the probe and the in-run estimate never trip.
/// `name` keeps each test's recordings apart (the two may fly at once).
fn nominal_runs(name: &str, n: usize, source: &str, life_s: &str) {
    let emu = emulator(&["--exit-after-s", life_s]);
    let mut delays = Vec::new();
    for i in 0..n {
        let r = fly(&format!("{name}_{i}"), emu.rig(), source);
        // The reason first: a CI log keeps the head of a long message.
        assert!(
            !matches!(r.verdict, Verdict::Aborted | Verdict::Error),
            "run {i} {:?}: {} {}\n{r:#?}",
            r.verdict,
            r.abort_reason.as_deref().unwrap_or(""),
            r.error.as_deref().unwrap_or("")
        );
        let ev = events(&r);
        let probe =
            ev.iter().find(|e| e.starts_with("gate: delay probe: ")).unwrap_or_else(|| panic!("{ev:#?}"));
        eprintln!("run {i}: {probe}");
        // A signal the host held back moves the probe's reading by up to the hold it states.
        let held = probe.contains("held a signal back").then(|| number_after(probe, "held a signal back "));
        delays.push((probe_delay_ms(probe), held.unwrap_or(0.0)));
    }
    eprintln!("{n} nominal runs, probe delays and holds {delays:?} ms");
    assert!(delays.iter().all(|&(d, held)| d < 15.0 + held), "{delays:?}");
}

/// The paper's Fig. 12 maneuver shortened to what CI can fly 20 times (about 6 s a run with the
/// gate): a +5° step and back, then the 1° gust at 0.5 Hz, noise on.
const SHORT_PAPER: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); pitch_to(deg(5.0)); hold(1.5);
pitch_to(deg(0.0)); gust_on(0.5, deg(1.0)); hold(2.5);"#;

#[test]
fn rt_at_the_nominal_delay_twenty_short_paper_maneuvers_in_a_row_never_trip() {
    nominal_runs("nominal_short", 20, SHORT_PAPER, "400");
}

/// The issue's figure on the whole maneuver: 20 runs of the paper's Fig. 12 (62 s each) with
/// noise and gust, about 22 minutes: too long for CI, which flies the short variant above.
#[test]
#[ignore = "about 22 minutes: run with --ignored"]
fn rt_at_the_nominal_delay_twenty_paper_maneuvers_never_trip() {
    let source = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/paper/fig12_tracking_and_gust.rhai"
    ))
    .unwrap();
    nominal_runs("nominal_paper", 20, &source.replace("backend(\"sim\")", "backend(\"rig\")"), "1500");
}

/// A client written after ATI's demo (Python, standard library only) reads the calibration page
/// `netftcalapi.xml`, finds the counts per unit of `netftapi2.xml`, and converts a streamed record with them.
#[test]
fn rt_a_client_reading_netftcalapi_gets_the_calibration_of_netftapi2() {
    let emu = emulator(&[]);
    let script = r#"
import socket, struct, sys, urllib.request, xml.etree.ElementTree as ET
host, http, rdt = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
page = lambda p: {c.tag: c.text for c in ET.fromstring(urllib.request.urlopen(f"http://{host}:{http}/{p}", timeout=5).read())}
cal, cfg = page("netftcalapi.xml?index=0"), page("netftapi2.xml")
assert float(cal["calcpf"]) == float(cfg["cfgcpf"]) and float(cal["calcpt"]) == float(cfg["cfgcpt"]), (cal, cfg)
assert cal["scalfu"] == cfg["scfgfu"] and cal["scaltu"] == cfg["scfgtu"] and cal["calsn"] == cfg["cfgcalsn"], (cal, cfg)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.settimeout(5)
s.sendto(struct.pack(">HHI", 0x1234, 2, 1), (host, rdt))
seq, ftseq, status, *counts = struct.unpack(">III6i", s.recv(36))
fz = counts[2] / float(cal["calcpf"])
assert seq == 1 and abs(fz) < 1e4, (seq, fz)
print(f"calcpf={cal['calcpf']} calcpt={cal['calcpt']} unit={cal['scalfu']} fz={fz:.3f}")
"#;
    let out = match std::process::Command::new("python3")
        .args(["-c", script, "127.0.0.1", &emu.http_port.to_string(), &emu.rdt_port.to_string()])
        .output()
    {
        Ok(o) => o,
        Err(e) => return eprintln!("skipped: no python3 ({e})"),
    };
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}{stderr}");
    eprintln!("{stdout}");
    assert!(stdout.contains("calcpf=1000000") && stdout.contains("unit=N"), "{stdout}");
}

/// A UDP port free on loopback now (bound, then released).
fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Datagrams to the runner's ports from another source (a spoofer on the host) are dropped,
/// counted per channel in the run's events and in the metric `rig_foreign_datagrams`, and
/// never reach the loop: the transducer's own records keep coming and the forces stay sane.
#[test]
fn rt_datagrams_from_a_foreign_source_are_dropped_and_counted_per_channel() {
    use sim::transducer::BackendEvent;
    let emu = emulator(&[]);
    let mut rig = emu.rig();
    let (rdt_port, link_port) = (free_udp_port(), free_udp_port());
    rig.transducer.bind = Some(format!("127.0.0.1:{rdt_port}"));
    rig.link.bind = Some(format!("127.0.0.1:{link_port}"));
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let mut b = rig::RigBackend::connect(&rig, &v, Surfaces::default()).unwrap();
    let spoofer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    // Well-formed RDT records with a huge Fz, and HSLK-sized garbage.
    let mut record = [0u8; 36];
    record[3] = 1;
    record[20..24].copy_from_slice(&i32::MAX.to_be_bytes());
    for _ in 0..40 {
        spoofer.send_to(&record, ("127.0.0.1", rdt_port)).unwrap();
    }
    for _ in 0..15 {
        spoofer.send_to(&[0x48, 0x53, 0x4c, 0x4b, 1, 0x10, 0, 0], ("127.0.0.1", link_port)).unwrap();
    }
    let (mut rdt, mut link) = (0u64, 0u64);
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while (rdt, link) != (40, 15) {
        assert!(
            std::time::Instant::now() < deadline,
            "counted {rdt} RDT and {link} link datagrams of 40 and 15"
        );
        // Heartbeats keep the rig's watchdog fed meanwhile.
        b.measure_round_trip(Duration::from_millis(20));
        b.drain_events(&mut |e| match e {
            BackendEvent::Foreign { source: sim::transducer::EventSource::Transducer, count } => rdt += count,
            BackendEvent::Foreign { source: sim::transducer::EventSource::Link, count } => link += count,
            _ => {}
        });
    }
    let r = b.read(0.0);
    assert!(r.counts.iter().all(|&c| c != i32::MAX), "a spoofed record reached the loop: {:?}", r.counts);
    assert!(b.tripped().is_none(), "the spoofed datagrams tripped it: {:?}", b.tripped());
    let metrics = b.transport().metrics();
    assert!(metrics.contains(&("rig_foreign_datagrams".to_string(), 55.0)), "{metrics:?}");
    let text = BackendEvent::Foreign { source: sim::transducer::EventSource::Link, count: 15 }.to_string();
    assert_eq!(text, "link: 15 datagrams from another address or port dropped (spoofed or stray)");
}

/// A 50 N shift of the transducer's zero in mid-run (sensor x axis, 2.5 s after the stream
/// started: about 1 s into the run) is found by the neutral hold after the run: the run fails
/// its "tare drift" check with both readings, and the drift is the run's metric. A run with no
/// shift reads its drift well within the default 5 N and passes that check.
#[test]
fn rt_a_tare_shift_in_mid_run_fails_the_run_with_both_readings() {
    let emu = emulator(&["--bias-step-after-s", "2.5", "--bias-step-n", "50"]);
    let r = fly("tare_shift", emu.rig(), PLAN);
    assert_eq!(r.verdict, Verdict::Fail, "{r:#?}");
    let check = r.checks.iter().find(|c| c.name == "tare drift").unwrap_or_else(|| panic!("{r:#?}"));
    eprintln!("{}", check.message);
    assert!(
        check.message.contains("beyond the 5 N allowed")
            && check.message.contains("before the run (")
            && check.message.contains("after it ("),
        "{check:#?}"
    );
    let drift = r.metrics["rig_tare_drift_n"];
    assert!((45.0..55.0).contains(&drift), "{drift} N");
    assert!(events(&r).iter().any(|e| e.starts_with("tare drift ") && e.contains("beyond")));

    let quiet = emulator(&[]);
    let r = fly("tare_quiet", quiet.rig(), PLAN);
    let drift = r.metrics.get("rig_tare_drift_n").copied();
    eprintln!("no shift: tare drift {drift:?} N, verdict {:?}", r.verdict);
    assert!(drift.is_some_and(|d| d < 1.0), "{drift:?}: {r:#?}");
    assert!(!r.checks.iter().any(|c| c.name == "tare drift"), "{:#?}", r.checks);
}

/// With no `max_force_n` / `max_torque_nm` set, the overload limits are the transducer's rated
/// range read from its calibration page (`netftcalapi.xml` `calmr`): i32::MAX counts at the
/// emulator's 1e6 counts/N and counts/N m; a set limit is kept.
#[test]
fn rt_unset_overload_limits_default_to_the_calibrations_rated_range() {
    let emu = emulator(&[]);
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let b = rig::RigBackend::connect(&emu.rig(), &v, Surfaces::default()).unwrap();
    let note = b.overload_note().expect("a derived limit is reported").to_string();
    eprintln!("{note}");
    assert!(
        note.starts_with("overload limits |F| 2147.5 N, |T| 2147.50 N m") && note.contains("calmr"),
        "{note}"
    );
    drop(b);
    let mut rig = emu.rig();
    rig.limits.max_force_n = Some(600.0);
    let b = rig::RigBackend::connect(&rig, &v, Surfaces::default()).unwrap();
    let note = b.overload_note().expect("the torque limit is derived").to_string();
    assert!(note.starts_with("overload limits |F| 600.0 N, |T| 2147.50 N m"), "{note}");
}

/// How long after the crossing a 40 ms/s ramp aborts, by where in the plan it crosses: the
/// ramp starts at ten times 0.1 s apart (one gust half-period), each flown with the sample clock
/// and with the physics alone (`--frozen-ft-sequence`). The physics reads the delay at the
/// deflection's newest bend, and the 0.5 Hz gust bends it once a second, so its time depends on
/// the phase; the clock's does not (docs/rig-protocol.md §3). Prints each run; every one must
/// abort on the loop delay, the clock's within 1 s and the physics' within 1.5 s (× slack).
/// About 90 s: run with --ignored. Built with `--features rig/lag-trace` and `HSSV_LAG_TRIP=off`
/// it flies each physics-only ramp to the end and prints the crossings only, for `scripts/lag-replay`.
#[test]
#[ignore = "about 90 s: run with --ignored"]
fn rt_a_ramps_abort_time_over_the_gusts_phase() {
    let within = crate::support::budget(Duration::from_secs(1)).as_secs_f64();
    let bound = crate::support::budget(Duration::from_millis(1500)).as_secs_f64();
    if std::env::var_os("HSSV_LAG_TRIP").is_some_and(|v| v == "off") {
        for k in 0..10 {
            let after = format!("{:.1}", 2.5 + 0.1 * f64::from(k));
            let mut faults =
                vec!["--force-delay-ramp-ms-per-s", "40", "--faults-after-s", &after, "--realtime"];
            faults.push("--frozen-ft-sequence");
            let emu = emulator(&faults);
            let mut rig = emu.rig();
            rig.limits.stale_ms = 19;
            let r = fly("ramp_phase", rig, PLAN);
            let reason = r.abort_reason.as_deref().unwrap_or("");
            assert!(
                !reason.contains("loop delay"),
                "HSSV_LAG_TRIP=off needs --features rig/lag-trace: {reason}"
            );
            let lines = emu.wait_safe();
            let wall = |prefix: &str, has: &str| {
                lines
                    .iter()
                    .filter(|l| l.starts_with(prefix) && l.contains(has))
                    .find_map(|l| field::<i64>(l, "wall_us="))
            };
            let (active, t0) = (wall("faults active", "").unwrap(), wall("gust ", "on=1").unwrap() - 500_000);
            // The crossing follows from the round trip the sweeps print beside it.
            eprintln!("ramp from {after} s: faults active at t = {:.3} s", (active - t0) as f64 * 1e-6);
        }
        return;
    }
    let mut times = [Vec::new(), Vec::new()];
    for k in 0..10 {
        let after = format!("{:.1}", 2.5 + 0.1 * f64::from(k));
        for (i, extra) in [&[][..], &["--frozen-ft-sequence"][..]].into_iter().enumerate() {
            let r = Ramp::fly(&after, extra).unwrap_or_else(|e| panic!("ramp from {after} s: {e}"));
            let after_s = r.after_s();
            eprintln!(
                "ramp from {after} s, {}: crosses at t = {:.3} s, aborted {after_s:.3} s later (t = {:.3} s)",
                ["sample clock", "physics alone"][i],
                (r.crossing - r.t0) as f64 * 1e-6,
                (r.tripped - r.t0) as f64 * 1e-6
            );
            assert!(after_s > -0.1 && after_s < [within, bound][i], "{after_s} s: {}", r.reason);
            times[i].push(after_s);
        }
    }
    for (i, t) in times.iter().enumerate() {
        let n = t.iter().filter(|&&t| t < 1.0).count();
        eprintln!(
            "{}: {n} of {} within 1 s of the crossing; {t:.3?}",
            ["sample clock", "physics alone"][i],
            t.len()
        );
    }
}
