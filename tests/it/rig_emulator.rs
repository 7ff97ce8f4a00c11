//! `hssv rig-emulator` as a real process over loopback: the `rig` backend flies the
//! paper's maneuver against it and matches the in-process simulated backend; an independent
//! Python RDT client (standard library only) and, when installed, the off-the-shelf
//! `NetFT` package talk to it as to a Net F/T.

use campaign::run::RunSpec;
use model::controller::Controller;
use model::trim::TrimMode;
use model::vehicle::Vehicle;
use plan::{Backend, Timeline};
use rig::RigConfig;
use sim::transducer::sim::SimConfig;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The emulator process; killed and reaped when dropped.
struct Emulator {
    child: Child,
    rdt_port: u16,
    link_port: u16,
    http_port: u16,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts the emulator on free ports and reads the ports it prints first.
fn emulator(extra: &[&str]) -> Emulator {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hssv"))
        // SCHED_FIFO: the emulator plays hardware with its own CPU; a loaded machine must not
        // starve it into a safety trip (the rig run aborts after 50 ms without data).
        .args(["rig-emulator", "--rdt-port", "0", "--link-port", "0", "--exit-after-s", "120", "--realtime"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("hssv runs");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let port = |key: &str| -> u16 {
        let v = line.split_whitespace().find_map(|w| w.strip_prefix(key)).unwrap_or_else(|| panic!("{line}"));
        v.parse().unwrap()
    };
    Emulator {
        rdt_port: port("rdt_port="),
        link_port: port("link_port="),
        http_port: port("http_port="),
        child,
    }
}

/// The paper's Fig. 12 maneuver (docs/model.md §11), compiled from the scenario library: 62 s.
fn maneuver() -> Timeline {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper/fig12_tracking_and_gust.rhai");
    let options = scenario::ScenarioOptions::default();
    scenario::compile_file(std::path::Path::new(path), &options)
        .expect("the paper scenario compiles")
        .plan
        .timeline
}

fn spec(backend: Backend, rig: Option<RigConfig>) -> RunSpec {
    RunSpec {
        vehicle: Vehicle::load("tunnel-scale-2015").unwrap(),
        controller: Controller::preset("reference").unwrap(),
        sim: SimConfig::default(),
        backend,
        trim_mode: TrimMode::Supported,
        seed: 1,
        record_rate_hz: 200.0,
        timeline: maneuver(),
        stop: None,
        realtime: false,
        rig,
    }
}

/// fit% = 100 (1 − ‖y − ŷ‖ / ‖y − mean y‖).
fn fit(y: &[f64], yhat: &[f64]) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let num: f64 = y.iter().zip(yhat).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = y.iter().map(|a| (a - mean).powi(2)).sum();
    100.0 * (1.0 - (num / den).sqrt())
}

#[test]
fn rt_rig_backend_against_the_emulator_matches_the_simulated_backend() {
    let emu = emulator(&["--seed", "1"]);
    let mut rig = RigConfig::at("127.0.0.1", emu.rdt_port, emu.link_port);
    rig.transducer.http_port = emu.http_port;
    // This 2-vCPU VM sometimes freezes for 50–60 ms as a whole; over 62 s that would trip the
    // default 50 ms watchdogs (the safety layer's own tests are tests/rig_safety.rs).
    rig.limits.watchdog_ms = 200;
    rig.limits.link_watchdog_ms = 200;
    // The same for the deadline monitor: a whole-VM freeze is not the loop's fault here.
    rig.limits.max_late_ms = 200.0;
    rig.limits.max_overruns_in_row = 400;
    let started = std::time::Instant::now();
    let on_rig = spec(Backend::Rig, Some(rig)).run().expect("the rig run completes");
    assert_eq!(on_rig.stats.tripped, None, "no safety trip");
    let wall = started.elapsed().as_secs_f64();
    let in_process = spec(Backend::Sim, None).run().unwrap();
    assert_eq!(on_rig.trace.len(), in_process.trace.len());
    let theta = |o: &campaign::run::RunOutcome| o.trace.iter().map(|s| s.obs.state.theta).collect::<Vec<_>>();
    let (a, b) = (theta(&on_rig), theta(&in_process));
    let f = fit(&b, &a);
    let rms_deg =
        (a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt().to_degrees();
    let peak = a.iter().cloned().fold(f64::MIN, f64::max).to_degrees();
    eprintln!(
        "rig vs sim: fit θ {f:.1} %, RMS difference {rms_deg:.3}°, rig peak θ {peak:.2}°, wall {wall:.2} s; \
         rig fit_theta_pct vs the nonlinear prediction {:.1}",
        on_rig.metrics.values["fit_theta_pct"]
    );
    assert!(f > 90.0, "fit {f}");
    assert!(rms_deg < 0.3, "RMS difference {rms_deg}°");
    assert!(peak > 4.5 && peak < 6.5, "the step was flown: peak {peak}°");
    // Real time: 0.2 s of tare plus the 62 s maneuver.
    assert!(wall >= 62.0, "paced in real time: {wall} s");
    // The surfaces the loop saw were the emulator's measured servo positions.
    let moved = on_rig.trace.iter().map(|s| s.obs.surfaces.cav.abs()).fold(0.0, f64::max);
    assert!(moved > 1f64.to_radians(), "{moved}");
}

/// Outside CI a missing Python or NetFT skips the check with a message; in CI (where
/// `scripts/test-all` installs both) it is a failure, so the check can never vanish silently.
fn skip_or_fail(why: &str) {
    crate::support::tool_missing("rig_emulator", why);
}

fn python() -> Option<&'static str> {
    let ok = Command::new("python3").arg("--version").output().is_ok_and(|o| o.status.success());
    ok.then_some("python3")
}

fn run_client(port: u16, mode: Option<&str>) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig_rdt_client.py");
    let mut cmd = Command::new(python().unwrap());
    cmd.args([script, "127.0.0.1", &port.to_string()]);
    if let Some(m) = mode {
        cmd.arg(m);
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "client failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(stdout.trim().lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

#[test]
fn rt_an_independent_python_rdt_client_reads_the_emulator() {
    if python().is_none() {
        skip_or_fail("python3 is not installed");
        return;
    }
    let emu = emulator(&["--rate-hz", "2000", "--records-per-packet", "8"]);
    let v = run_client(emu.rdt_port, None);
    eprintln!("{v}");
    assert_eq!(v["realtime_sequences_ok"], true, "{v}");
    assert_eq!(v["realtime_datagram_sizes"], serde_json::json!([36]), "{v}");
    assert_eq!(v["stopped_after_count"], true, "{v}");
    assert_eq!(v["buffered_records_per_datagram"], serde_json::json!([8]), "{v}");
    let rate = v["buffered_rate_hz"].as_f64().unwrap();
    assert!(rate > 1500.0 && rate < 2500.0, "{v}");
    assert_eq!(v["status_words"], serde_json::json!([0]), "{v}");
    // Weight plus bias before the software bias, about zero after it.
    let (before, after) =
        (v["mean_fz_counts_before_bias"].as_f64().unwrap(), v["mean_fz_counts_after_bias"].as_f64().unwrap());
    assert!(before.abs() > 1e5, "{v}");
    assert!(after.abs() < before.abs() * 0.05, "{v}");
}

#[test]
fn rt_the_off_the_shelf_netft_package_reads_the_emulator() {
    if python().is_none() {
        skip_or_fail("python3 is not installed");
        return;
    }
    let emu = emulator(&[]);
    let v = run_client(emu.rdt_port, Some("netft"));
    if v["netft"] == "not installed" {
        skip_or_fail("the NetFT package is not installed (pip install NetFT==2.0.1)");
        return;
    }
    eprintln!("{v}");
    let one = v["one"].as_array().unwrap();
    assert_eq!(one.len(), 6);
    assert!(one[2].as_f64().unwrap().abs() > 1e5, "Fz carries the weight: {v}");
    let after = v["after_tare"].as_array().unwrap();
    assert!(after[2].as_f64().unwrap().abs() < 0.01 * one[2].as_f64().unwrap().abs(), "tared: {v}");
    assert_eq!(v["streamed"].as_array().unwrap().len(), 6);
}

/// pynetft and NetFT with no overrides at all: the box's own ports (RDT 49152, HTTP 80),
/// pynetft reading the calibration from `netftapi2.xml` itself. The emulator and the
/// clients share a private network namespace (`unshare --net`), so the fixed ports never
/// collide with anything else on the machine.
#[test]
fn pynetft_and_netft_read_the_emulator_on_the_box_ports_with_no_overrides() {
    if python().is_none() {
        skip_or_fail("python3 is not installed");
        return;
    }
    let probe = Command::new("unshare").args(["--net", "true"]).output();
    if !probe.is_ok_and(|o| o.status.success()) {
        skip_or_fail("unshare --net is not permitted here (needs root or user namespaces)");
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/netft_box_clients.py");
    let body = format!(
        "ip link set lo up || exit 3\n\
         '{exe}' rig-emulator --exit-after-s 60 >/dev/null &\n\
         emu=$!\n\
         python3 '{script}' 127.0.0.1\n\
         rc=$?\n\
         kill $emu\n\
         wait $emu 2>/dev/null\n\
         exit $rc\n",
        exe = env!("CARGO_BIN_EXE_hssv"),
    );
    let out = Command::new("timeout").args(["90", "unshare", "--net", "sh", "-c", &body]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "clients failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(stdout.trim().lines().last().unwrap_or("")).unwrap();
    eprintln!("{v}");
    let page = &v["page"];
    assert_eq!(page["cfgcpf"], "1000000", "{v}");
    assert_eq!((page["scfgfu"].as_str(), page["scfgtu"].as_str()), (Some("N"), Some("Nm")), "{v}");
    assert_eq!(page["cfgcalsn"], "FT-EMU-0001", "{v}");
    assert_eq!(page["cfgcalsel"], "0", "{v}");
    assert_eq!(page["comrdtrate"], "1000", "{v}");
    if v["pynetft"] == "not installed" {
        skip_or_fail("pynetft is not installed (pip install pynetft==2.1.3)");
    } else {
        let p = &v["pynetft"];
        assert_eq!(p["first"], true, "{v}");
        assert_eq!(p["fault"], "none", "{v}");
        assert_eq!(p["state"], "streaming", "{v}");
        assert_eq!(p["source"], "sensor", "the calibration came from the page, not an override: {v}");
        assert_eq!(p["counts_per_force"], 1e6, "{v}");
        assert_eq!(p["counts_per_torque"], 1e6, "{v}");
        assert_eq!((p["force_unit"].as_str(), p["torque_unit"].as_str()), (Some("N"), Some("N-m")), "{v}");
        assert_eq!(p["samples"], 200, "{v}");
        // Newtons are the counts scaled by the page's calibration.
        let (n, raw) = (p["fz_n"].as_f64().unwrap(), p["raw_fz"].as_f64().unwrap());
        assert!((n - raw / 1e6).abs() < 1e-6 && n.abs() > 0.1, "{v}");
    }
    if v["netft"] == "not installed" {
        skip_or_fail("NetFT is not installed (pip install NetFT==2.0.1)");
    } else {
        let one = v["netft"]["one"].as_array().unwrap();
        assert!(one[2].as_f64().unwrap().abs() > 1e5, "Fz carries the weight: {v}");
        let after = v["netft"]["after_tare"].as_array().unwrap();
        assert!(after[2].as_f64().unwrap().abs() < 0.01 * one[2].as_f64().unwrap().abs(), "tared: {v}");
    }
}

/// A box whose active calibration is not the vehicle file's refuses the rig run at connect,
/// with both sets of figures, before anything moves.
#[test]
fn a_rig_whose_calibration_disagrees_with_the_vehicle_file_is_refused() {
    let emu = emulator(&["--counts-per-force", "2000000"]);
    let mut rig = RigConfig::at("127.0.0.1", emu.rdt_port, emu.link_port);
    rig.transducer.http_port = emu.http_port;
    let mut s = spec(Backend::Rig, Some(rig));
    s.timeline = Timeline::default();
    let Err(e) = s.run() else { panic!("the run is refused") };
    let e = e.to_string();
    for want in ["refused", "calibration #0 (FT-EMU-0001)", "2000000 counts/N", "counts_per_force = 1000000"]
    {
        assert!(e.contains(want), "'{want}' missing from: {e}");
    }
}
