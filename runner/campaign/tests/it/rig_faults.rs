//! The rig backend against the in-process emulator over loopback: every injected fault
//! is detected and reported as an event; buffered streaming, start retry, stop on drop
//! and the connection errors. Waits poll with deadlines.

use model::vehicle::{Surfaces, Vehicle};
use plan::Backend;
use rig::emulator::{Emulator, EmulatorConfig, EmulatorHandle, Faults};
use rig::rdt::{RdtCommand, RdtRecord, RdtRequest};
use rig::{RdtMode, RigBackend, RigConfig};
use sim::transducer::{BackendEvent, EventSource, TransducerBackend};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn start(faults: Faults) -> EmulatorHandle {
    let cfg = EmulatorConfig { rdt_port: 0, link_port: 0, faults, ..EmulatorConfig::default() };
    Emulator::bind(&cfg).unwrap().spawn().unwrap()
}

fn connect(emu: &EmulatorHandle, mode: RdtMode) -> RigBackend {
    let mut c = RigConfig::at("127.0.0.1", emu.rdt_addr().port(), emu.link_addr().port());
    c.transducer.http_port = emu.http_addr().port();
    c.transducer.mode = mode;
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    RigBackend::connect(&c, &v, Surfaces::default()).unwrap()
}

/// Flies the backend in real time (1 ms steps, a command every 25) until `want` matches an
/// event or `secs` pass; returns every event seen.
fn watch(b: &mut RigBackend, secs: f64, mut want: impl FnMut(&BackendEvent) -> bool) -> Vec<BackendEvent> {
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let mut k = 0u64;
    let mut pacer = sim::pacer::Pacer::new(1e-3);
    while Instant::now() < deadline {
        pacer.wait(k);
        let t = k as f64 * 1e-3;
        if k.is_multiple_of(25) {
            b.command(t, Surfaces { cav: 0.01, fin: 0.0 });
        }
        b.read(t);
        k += 1;
        if k.is_multiple_of(10) {
            let mut hit = false;
            b.drain_events(&mut |e| {
                hit |= want(&e);
                seen.push(e);
            });
            if hit {
                return seen;
            }
        }
    }
    panic!("the expected event did not come within {secs} s; saw {seen:?}");
}

#[test]
fn lost_records_are_counted() {
    let emu = start(Faults { loss_pct: 10.0, ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
    let mut lost = 0;
    watch(&mut b, 10.0, |e| {
        if let BackendEvent::Lost { source: EventSource::Transducer, count } = e {
            lost += count;
        }
        lost >= 30
    });
    let s = b.rdt_stats();
    let frac = s.lost as f64 / (s.lost + s.records) as f64;
    assert!(frac > 0.03 && frac < 0.25, "{s:?}");
}

#[test]
fn reordered_records_are_counted() {
    let emu = start(Faults { reorder_pct: 10.0, ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
    watch(
        &mut b,
        10.0,
        |e| matches!(e, BackendEvent::Reordered { source: EventSource::Transducer, count } if *count > 0),
    );
    // Reordered records arrive late, so they are not counted as lost in the end.
    let s = b.rdt_stats();
    assert!(s.reordered > 0 && s.lost <= 1, "{s:?}");
}

#[test]
fn a_stalled_stream_goes_stale_and_the_start_is_retried() {
    let emu = start(Faults { stall_after_s: Some(0.3), ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
    let before = b.last_record_at().unwrap();
    let seen = watch(&mut b, 10.0, |e| matches!(e, BackendEvent::StartRetries { .. }));
    assert!(
        seen.iter().any(|e| matches!(e, BackendEvent::Stale { source: EventSource::Transducer, .. })),
        "{seen:?}"
    );
    let at = b.last_record_at().unwrap();
    assert!(at > before && at.elapsed() > Duration::from_millis(20));
}

#[test]
fn saturated_counts_are_reported() {
    let emu = start(Faults { saturate_after_s: Some(0.2), ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
    let seen = watch(&mut b, 10.0, |e| matches!(e, BackendEvent::Saturated { .. }));
    let Some(BackendEvent::Saturated { counts, .. }) = seen.last() else { unreachable!() };
    assert_eq!(*counts, [i32::MAX; 6]);
}

#[test]
fn a_bad_status_word_is_reported() {
    let emu = start(Faults {
        bad_status_after_s: Some(0.2),
        bad_status_word: Some(0x0000_0400),
        ..Faults::default()
    });
    let mut b = connect(&emu, RdtMode::Realtime);
    watch(&mut b, 10.0, |e| {
        matches!(e, BackendEvent::Status { source: EventSource::Transducer, status: 0x0000_0400 })
    });
    assert!(b.rdt_stats().bad_status_records > 0);
}

#[test]
fn damaged_link_packets_are_counted_as_checksum_errors() {
    let emu = start(Faults { corrupt_pct: 20.0, ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
    watch(&mut b, 10.0, |e| matches!(e, BackendEvent::ChecksumErrors { count } if *count > 0));
    let l = b.link_stats();
    assert!(l.checksum_errors > 0 && l.received > 0, "{l:?}");
}

#[test]
fn buffered_streaming_and_servo_positions_come_through() {
    let emu = start(Faults::default());
    let mut b = connect(&emu, RdtMode::Buffered);
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut cav = 0.0;
    // The servo follows the command after the 0.1 s delay: its measured position comes back.
    while t0.elapsed() < Duration::from_secs(10) && cav < 0.04 {
        if k.is_multiple_of(25) {
            b.command(k as f64 * 1e-3, Surfaces { cav: 0.05, fin: -0.02 });
        }
        cav = b.read(k as f64 * 1e-3).surfaces.cav;
        k += 1;
    }
    assert!(cav >= 0.04, "servo position {cav}");
    let s = b.rdt_stats();
    assert!(s.records >= 8 * s.datagrams, "buffered: {s:?}");
    let l = b.link_stats();
    assert!(l.received > 100 && l.checksum_errors == 0, "{l:?}");
    assert!(l.ack_latency_max_ns > 0, "{l:?}");
}

/// A fake device that ignores the first start command: the client sends it again, and
/// sends stop when dropped.
#[test]
fn the_start_command_is_retried_and_stop_is_sent_on_drop() {
    use rig::rdt_client::{RdtClient, RdtClientConfig};
    let dev = UdpSocket::bind("127.0.0.1:0").unwrap();
    dev.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let client = RdtClient::start(RdtClientConfig {
        peer: dev.local_addr().unwrap(),
        bind: "127.0.0.1:0".parse().unwrap(),
        mode: RdtMode::Realtime,
        start_retry: Duration::from_millis(50),
        saturation_counts: i32::MAX,
    })
    .unwrap();
    let mut buf = [0u8; 64];
    let mut recv = || {
        let (n, from) = dev.recv_from(&mut buf).unwrap();
        (RdtRequest::decode(&buf[..n]).unwrap(), from)
    };
    let (first, _) = recv();
    assert_eq!(first.command, RdtCommand::StartRealtime);
    let (second, from) = recv();
    assert_eq!(second.command, RdtCommand::StartRealtime);
    let rec = RdtRecord { rdt_sequence: 1, ft_sequence: 9, status: 0, counts: [1, 2, 3, 4, 5, 6] };
    dev.send_to(&rec.encode(), from).unwrap();
    client.wait_for_data(Duration::from_secs(5)).unwrap();
    assert_eq!(client.latest().unwrap().record, rec);
    assert!(client.stats().starts_sent >= 2);
    drop(client);
    // Further start retries may be in flight; a stop must follow.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        assert!(Instant::now() < deadline, "no stop command");
        if recv().0.command == RdtCommand::Stop {
            break;
        }
    }
}

#[test]
fn connecting_to_nothing_fails_clearly() {
    let free = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = free.local_addr().unwrap().port();
    drop(free);
    let mut c = RigConfig::at("127.0.0.1", port, port);
    c.link.connect_timeout_ms = 200;
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let e = RigBackend::connect(&c, &v, Surfaces::default()).err().unwrap().to_string();
    assert!(e.contains("no flight-computer status within 200 ms"), "{e}");
    // A rig run without a rig configured.
    let plan = scenario::compile_str("settle(0.1);", "t.rhai", &Default::default()).unwrap().plan;
    let mut spec = campaign::run::RunSpec::from_plan(&plan).unwrap();
    spec.backend = Backend::Rig;
    let e = spec.run().err().unwrap().to_string();
    assert!(e.contains("no rig configured"), "{e}");
}

#[test]
fn the_watchdog_neutralises_a_quiet_runner_and_stays_latched_until_a_reset() {
    let emu = start(Faults::default());
    let mut c = RigConfig::at("127.0.0.1", emu.rdt_addr().port(), emu.link_addr().port());
    c.transducer.http_port = emu.http_addr().port();
    // Heartbeats 1 s apart: the reads below send nothing within the 100 ms watchdog.
    c.link.heartbeat_ms = 1000;
    c.limits.max_fc_watchdog_ms = 2000;
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let mut b = RigBackend::connect(&c, &v, Surfaces::default()).unwrap();
    b.command(0.0, Surfaces { cav: 0.05, fin: 0.0 });
    let deadline = Instant::now() + Duration::from_secs(10);
    let (mut k, mut seen) = (1u64, Vec::new());
    let latched = |seen: &[BackendEvent]| {
        seen.iter().any(
            |e| matches!(e, BackendEvent::Status { source: EventSource::Link, status } if status & 1 == 1),
        )
    };
    while !latched(&seen) {
        assert!(Instant::now() < deadline, "no watchdog: {seen:?}");
        std::thread::sleep(Duration::from_millis(1));
        b.read(k as f64 * 1e-3);
        k += 1;
        b.drain_events(&mut |e| seen.push(e));
    }
    // A command does not release it: the watchdog is latched.
    b.command(k as f64 * 1e-3, Surfaces::default());
    seen.clear();
    let until = Instant::now() + Duration::from_millis(100);
    while Instant::now() < until {
        std::thread::sleep(Duration::from_millis(1));
        b.read(k as f64 * 1e-3);
        b.drain_events(&mut |e| seen.push(e));
    }
    assert!(
        !seen.iter().any(|e| matches!(e, BackendEvent::Status { source: EventSource::Link, status: 0 })),
        "{seen:?}"
    );
    drop(b);
    // Connecting again sends RESET and waits for the watchdog to clear.
    let b = RigBackend::connect(&c, &v, Surfaces::default()).unwrap();
    drop(b);
}

#[test]
fn a_rig_whose_watchdog_is_slower_than_allowed_is_refused() {
    let cfg = EmulatorConfig { rdt_port: 0, link_port: 0, watchdog_ms: 500, ..EmulatorConfig::default() };
    let emu = Emulator::bind(&cfg).unwrap().spawn().unwrap();
    let mut c = RigConfig::at("127.0.0.1", emu.rdt_addr().port(), emu.link_addr().port());
    c.transducer.http_port = emu.http_addr().port();
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let e = RigBackend::connect(&c, &v, Surfaces::default()).err().unwrap().to_string();
    assert!(e.contains("watchdog is 500 ms, slower than the 100 ms allowed"), "{e}");
}

#[test]
fn a_tare_bias_step_shifts_the_counts_by_its_force() {
    let emu = start(Faults { bias_step_after_s: Some(0.3), bias_step_n: Some(5.0), ..Faults::default() });
    let mut b = connect(&emu, RdtMode::Realtime);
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

#[test]
fn a_flight_computer_runs_the_controller_on_the_state_it_is_sent() {
    let cfg = EmulatorConfig {
        rdt_port: 0,
        link_port: 0,
        fc_controller: Some("reference".into()),
        ..EmulatorConfig::default()
    };
    let emu = Emulator::bind(&cfg).unwrap().spawn().unwrap();
    let mut c = RigConfig::at("127.0.0.1", emu.rdt_addr().port(), emu.link_addr().port());
    c.transducer.http_port = emu.http_addr().port();
    c.link.mode = rig::LinkMode::FlightComputer;
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    let mut b = RigBackend::connect(&c, &v, Surfaces::default()).unwrap();
    let state = model::vehicle::State { u: 4.39, w: 0.0, q: 0.0, theta: 0.0 };
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut k = 0u64;
    // θ below θ_ref: the flight computer's controller moves the cavitator off trim.
    loop {
        let t = k as f64 * 1e-3;
        b.send_state(t, &state, 5f64.to_radians());
        b.read(t);
        k += 1;
        if b.link_stats().received > 0 && b.read(t).surfaces.cav.abs() > 1e-3 {
            break;
        }
        assert!(Instant::now() < deadline, "the flight computer did not move the cavitator");
    }
}
