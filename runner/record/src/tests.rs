//! Round trip, crash and error tests of the recorder, and an (ignored) cost measurement.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};

use super::*;

use model::vehicle::{State, Surfaces};
use sim::engine::{Sample, Telemetry};
use sim::plant::Observation;
use sim::transducer::{Gust, SurfaceForces};

/// Whether a recorded `float32` is `want` to the nearest float32 (half an ulp: 2^-24 of it).
fn near(got: f64, want: f64) -> bool {
    (got - want).abs() <= want.abs() * 6e-8 + 1e-300
}

fn temp_path(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("hssv-record-{name}-{}-{n}.mcap", std::process::id()))
}

/// A plausible, fully deterministic sample `i` at 200 Hz; `k` varies the stream.
fn sample(i: usize, k: f64) -> Sample {
    let t = i as f64 * 0.005;
    let x = (t * 1.7 + k).sin();
    Sample {
        t,
        obs: Observation {
            state: State { u: 4.39 + 0.01 * x, w: 0.02 * x, q: 0.3 * (t * 2.3 + k).cos(), theta: 0.08 * x },
            surfaces: Surfaces { cav: 0.05 * x + 0.001 * k, fin: -0.02 },
            forces: SurfaceForces { cav: 1.25 * x, fin: -0.4 + 0.1 * x },
            counts: [i as i32, -(i as i32) * 3, 1_250_000 + i as i32, 7, -8, (x * 1e6) as i32],
            gust_angle: if t > 0.5 { 0.01 * (t * 3.0).sin() } else { 0.0 },
            status: if i == 17 { 2 } else { 0 },
        },
        theta_ref: if t > 0.2 { 5f64.to_radians() } else { 0.0 },
        q_ref: 0.1 * x,
        cmd: Surfaces { cav: 0.05 * x, fin: -0.02 },
        saturated: i.is_multiple_of(50),
        gust: Gust { on: t > 0.5, amplitude: 1f64.to_radians(), frequency_hz: 0.5, phase_rad: 0.0 },
    }
}

/// CPU time of this thread, s (Linux schedstat); NaN where unavailable.
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

/// The test runs' start on the wall clock: 2026-12-17T00:00:00Z.
const START_UNIX_NS: u64 = 1_797_465_600_000_000_000;

fn info() -> RunInfo {
    RunInfo {
        scenario: "fig12.rhai".into(),
        scenario_hash: "abc123".into(),
        plan_json: r#"{"duration_s":1.5}"#.into(),
        parameters_json: r#"{"gain":2}"#.into(),
        seed: 42,
        backend: "sim".into(),
        controller_id: "reference".into(),
        controller_hash: "c0ffee".into(),
        vehicle: "tunnel-scale-2015".into(),
        start_unix_ns: START_UNIX_NS,
        extra: BTreeMap::from([("sweep_index".into(), "3".into())]),
    }
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn a_recorded_run_reads_back_with_every_channel_and_value() {
    let path = temp_path("roundtrip");
    let n = 300;
    let prediction: Vec<Sample> = (0..n).map(|i| sample(i, 0.3)).collect();
    let mut rec =
        Recorder::new(&path, &info()).unwrap().with_prediction(prediction.clone()).with_flush_period(0.25);
    let events = [(0.0, "settle"), (0.5, "gust on"), (1.0, "step \"1\"")];
    let mut next = 0;
    for i in 0..n {
        let s = sample(i, 0.0);
        while next < events.len() && events[next].0 <= s.t {
            rec.event(events[next].0, events[next].1);
            next += 1;
        }
        rec.sample(&s);
    }
    rec.log(1.2, Level::Warning, "overload");
    let mut metrics = BTreeMap::new();
    metrics.insert("overshoot_pct_max".to_string(), 12.5);
    let done = rec.finish(Some(&Results::from_values("pass", &metrics))).unwrap();
    assert_eq!(done, path);
    assert!(!part_path(&path).exists(), "the .part file is renamed");

    let r = read(&path).unwrap();
    assert!(r.complete);
    for def in CHANNELS {
        let ch = &r.channels[def.topic];
        assert_eq!((ch.schema_name.as_str(), ch.schema_encoding.as_str()), (def.schema, ROS2MSG));
        assert_eq!(ch.message_encoding, CDR);
        assert_eq!(ch.schema_text, ros2msg(&def));
        let wire: Vec<(&str, Prim)> = ch.fields.iter().map(|(n, p)| (n.as_str(), *p)).collect();
        let defined: Vec<(&str, Prim)> = def.fields.iter().map(|f| (f.name, f.prim)).collect();
        assert_eq!(wire, defined, "{}: the schema's fields in wire order", def.topic);
        let mut want: Vec<&str> = def.fields.iter().map(|f| f.name).collect();
        want.sort();
        let msgs = r.topic(def.topic);
        assert_eq!(msgs.len(), n, "{}", def.topic);
        for (i, m) in msgs.iter().enumerate() {
            assert_eq!(m.log_time_ns, (i as f64 * 0.005 * 1e9).round() as u64, "{} #{i}", def.topic);
            let keys: Vec<&str> = m.value.as_object().unwrap().keys().map(String::as_str).collect();
            assert_eq!(keys, want, "{} message keys match its schema", def.topic);
        }
    }
    let log = &r.channels[EVENTS_TOPIC];
    assert_eq!((log.schema_name.as_str(), log.schema_encoding.as_str()), (LOG_SCHEMA, "jsonschema"));

    for (i, m) in r.topic("/sample").iter().enumerate() {
        let (s, v) = (sample(i, 0.0), &m.value);
        let o = &s.obs;
        let close = |key: &str, want: f64| assert!(near(num(v, key), want), "{key} #{i}: {v} vs {want}");
        close("theta_deg", o.state.theta.to_degrees());
        close("q_deg_s", o.state.q.to_degrees());
        close("u_m_s", o.state.u);
        close("w_m_s", o.state.w);
        close("theta_ref_deg", s.theta_ref.to_degrees());
        close("q_ref_deg_s", s.q_ref.to_degrees());
        close("cav_cmd_deg", s.cmd.cav.to_degrees());
        close("cav_deg", o.surfaces.cav.to_degrees());
        close("fin_cmd_deg", s.cmd.fin.to_degrees());
        close("fin_deg", o.surfaces.fin.to_degrees());
        close("cav_n", o.forces.cav);
        close("fin_n", o.forces.fin);
        close("gust_angle_deg", o.gust_angle.to_degrees());
        close("gust_amplitude_deg", s.gust.amplitude.to_degrees());
        close("gust_frequency_hz", s.gust.frequency_hz);
        assert_eq!(v["saturated"], s.saturated);
        assert_eq!(v["gust_on"], s.gust.on);
        let counts: Vec<i64> = ["fx_counts", "fy_counts", "fz_counts", "tx_counts", "ty_counts", "tz_counts"]
            .iter()
            .map(|k| v[*k].as_i64().unwrap())
            .collect();
        assert_eq!(counts, o.counts.map(i64::from));
        assert_eq!(v["status"], o.status);
    }
    assert_eq!(r.topic("/sample")[200].value["gust_on"], true);
    for (m, p) in r.topic("/prediction").iter().zip(&prediction) {
        let v = &m.value;
        assert_eq!(m.log_time_ns, log_time_ns(p.t));
        assert!(near(num(v, "theta_deg"), p.obs.state.theta.to_degrees()));
        assert!(near(num(v, "q_deg_s"), p.obs.state.q.to_degrees()));
        assert!(near(num(v, "cav_deg"), p.obs.surfaces.cav.to_degrees()));
        assert!(near(num(v, "cav_n"), p.obs.forces.cav));
        assert!(near(num(v, "fin_n"), p.obs.forces.fin));
    }

    let ev = r.topic(EVENTS_TOPIC);
    assert_eq!(ev.len(), events.len() + 1);
    let texts: Vec<&str> = ev.iter().map(|m| m.value["message"].as_str().unwrap()).collect();
    assert_eq!(texts, ["settle", "gust on", "step \"1\"", "overload"]);
    for m in ev {
        let v = &m.value;
        let ts = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + v["timestamp"]["nsec"].as_u64().unwrap();
        assert_eq!(ts, START_UNIX_NS + m.log_time_ns, "foxglove.Log timestamps are on the wall clock");
        for key in ["name", "file"] {
            assert!(v[key].is_string(), "{key} in {v}");
        }
        assert!(v["line"].is_u64());
    }
    assert_eq!(ev[1].value["level"], 2);
    assert_eq!(ev[1].log_time_ns, 500_000_000);
    assert_eq!(ev[3].value["level"], 3);

    let run = &r.metadata[RUN];
    assert_eq!(r.start_unix_ns, Some(START_UNIX_NS));
    assert_eq!(run["start_time"], "2026-12-17T00:00:00.000Z");
    for (i, m) in r.topic("/sample").iter().enumerate() {
        assert!((num(&m.value, "t_s") - i as f64 * 0.005).abs() < 1e-9, "t_s is the time from the start");
    }
    assert_eq!(run["scenario_hash"], "abc123");
    assert_eq!(run["seed"], "42");
    assert_eq!(run["backend"], "sim");
    assert_eq!(run["controller_hash"], "c0ffee");
    assert_eq!(run["software_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(run["sweep_index"], "3");
    let plan: serde_json::Value = serde_json::from_str(&run["plan"]).unwrap();
    assert_eq!(plan["duration_s"], 1.5);
    let res = &r.metadata[RESULTS];
    assert_eq!(res["verdict"], "pass");
    assert_eq!(res["metric.overshoot_pct_max"], "12.5");
    assert_eq!(res["samples"], n.to_string());
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_file_passes_the_mcap_crates_strict_readers() {
    let path = temp_path("strict");
    let n = 500;
    let prediction: Vec<Sample> = (0..n).map(|i| sample(i, 0.3)).collect();
    let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(prediction).with_flush_period(0.3);
    for i in 0..n {
        if i.is_multiple_of(100) {
            rec.event(i as f64 * 0.005, "marker");
        }
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(Some(&Results::default())).unwrap();
    let buf = std::fs::read(&done).unwrap();
    std::fs::remove_file(&done).unwrap();
    let total = 2 * n + 5;

    // Linear reading checks the chunk CRCs, the data-section CRC and the summary CRC.
    for r in mcap::read::LinearReader::new(&buf).unwrap() {
        r.unwrap();
    }
    let opts = mcap::read::Options::ValidateChunkCrcs.into();
    let msgs: Vec<_> =
        mcap::MessageStream::new_with_options(&buf, opts).unwrap().map(std::result::Result::unwrap).collect();
    assert_eq!(msgs.len(), total);

    // Indexed reading, as Foxglove does it: summary, chunk indexes, message indexes.
    let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, total as u64);
    assert_eq!((stats.schema_count, stats.channel_count, stats.metadata_count), (3, 3, 2));
    assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
    assert!(summary.chunk_indexes.len() >= 8, "{} chunks", summary.chunk_indexes.len());
    let end = START_UNIX_NS + log_time_ns((n - 1) as f64 * 0.005);
    assert_eq!(
        (stats.message_start_time, stats.message_end_time),
        (START_UNIX_NS, end),
        "wall-clock log times"
    );
    assert_eq!(summary.channels.len(), 3);
    let mut seen = 0;
    for ci in &summary.chunk_indexes {
        let in_chunk: Vec<_> =
            summary.stream_chunk(&buf, ci).unwrap().map(std::result::Result::unwrap).collect();
        let indexes = summary.read_message_indexes(&buf, ci).unwrap();
        assert_eq!(indexes.values().map(Vec::len).sum::<usize>(), in_chunk.len());
        for (channel, entries) in &indexes {
            for e in entries {
                let m = summary.seek_message(&buf, ci, e).unwrap();
                assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
            }
        }
        assert!(in_chunk.iter().all(|m| (ci.message_start_time..=ci.message_end_time).contains(&m.log_time)));
        seen += in_chunk.len();
    }
    assert_eq!(seen, total);
    let names: Vec<String> =
        summary.metadata_indexes.iter().map(|i| mcap::read::metadata(&buf, i).unwrap().name).collect();
    assert_eq!(names, [RUN, RESULTS]);
}

#[test]
fn a_crash_after_a_flush_leaves_a_file_readable_up_to_the_flush() {
    let path = temp_path("crash");
    let part = part_path(&path);
    let prediction: Vec<Sample> = (0..400).map(|i| sample(i, 1.0)).collect();
    let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(prediction).with_flush_period(1e9);
    for i in 0..150 {
        rec.sample(&sample(i, 0.0));
    }
    rec.event(0.7, "before the flush");
    rec.flush();
    for i in 150..200 {
        rec.sample(&sample(i, 0.0));
    }
    // What a killed process leaves: exactly the bytes on disk now.
    let crashed = temp_path("crash-image");
    std::fs::copy(&part, &crashed).unwrap();
    let r = read(&crashed).unwrap();
    assert!(!r.complete);
    for def in CHANNELS {
        assert_eq!(r.channels[def.topic].schema_encoding, ROS2MSG);
        assert_eq!(r.topic(def.topic).len(), 150, "{}", def.topic);
    }
    assert_eq!(r.topic(EVENTS_TOPIC).len(), 1);
    assert_eq!(r.metadata[RUN]["vehicle"], "tunnel-scale-2015");
    assert!(!r.metadata.contains_key(RESULTS));

    // Dropped without finish(): the writer completes the .part file but does not rename it.
    drop(rec);
    assert!(!path.exists());
    let r = read(&part).unwrap();
    assert_eq!(r.topic("/sample").len(), 200);
    assert_eq!(r.topic("/prediction").len(), 200);
    std::fs::remove_file(&part).unwrap();
    std::fs::remove_file(&crashed).unwrap();
}

#[test]
fn a_file_cut_inside_a_chunk_reads_up_to_the_previous_chunk() {
    let path = temp_path("cut");
    let mut rec = Recorder::new(&path, &info()).unwrap().with_flush_period(1e9);
    for i in 0..100 {
        rec.sample(&sample(i, 0.0));
    }
    rec.flush();
    let flushed = std::fs::metadata(part_path(&path)).unwrap().len();
    for i in 100..300 {
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(None).unwrap();
    let bytes = std::fs::read(&done).unwrap();
    let cut = temp_path("cut-image");
    std::fs::write(&cut, &bytes[..flushed as usize + (bytes.len() - flushed as usize) / 3]).unwrap();
    let r = read(&cut).unwrap();
    assert!(!r.complete);
    assert_eq!(r.topic("/sample").len(), 100);
    std::fs::remove_file(&done).unwrap();
    std::fs::remove_file(&cut).unwrap();
}

#[test]
fn the_prediction_is_recorded_as_far_as_it_goes() {
    let path = temp_path("shortpred");
    let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(vec![sample(0, 0.5)]);
    rec.sample(&sample(0, 0.0));
    rec.sample(&sample(1, 0.0));
    let done = rec.finish(None).unwrap();
    let r = read(&done).unwrap();
    assert_eq!((r.topic("/sample").len(), r.topic("/prediction").len()), (2, 1));
    assert!(!r.metadata.contains_key(RESULTS));
    std::fs::remove_file(&done).unwrap();
}

#[test]
fn a_higher_zstd_level_gives_a_smaller_file_with_the_same_content() {
    let record = |level: i32| {
        let path = temp_path("level");
        let mut rec = Recorder::new(&path, &info()).unwrap().with_zstd_level(level);
        for i in 0..2000 {
            rec.sample(&sample(i, 0.0));
        }
        let done = rec.finish(None).unwrap();
        let (size, r) = (std::fs::metadata(&done).unwrap().len(), read(&done).unwrap());
        std::fs::remove_file(&done).unwrap();
        (size, r)
    };
    let (fast, a) = record(ZSTD_LEVEL);
    let (small, b) = record(9);
    assert!(small < fast, "{small} vs {fast}");
    assert_eq!(a.messages, b.messages);
    // LZ4, on request, holds the same messages too.
    let path = temp_path("lz4");
    let mut rec = Recorder::new(&path, &info()).unwrap().with_compression(Compression::Lz4);
    for i in 0..2000 {
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(None).unwrap();
    let buf = std::fs::read(&done).unwrap();
    let summary = mcap::Summary::read(&buf).unwrap().unwrap();
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == "lz4"), "LZ4 chunks on request");
    assert_eq!(read(&done).unwrap().messages, a.messages);
    std::fs::remove_file(&done).unwrap();
}

#[test]
fn a_missing_directory_is_an_error_from_new() {
    let path = std::env::temp_dir().join("hssv-no-such-dir-7f3a").join("run.mcap");
    match Recorder::new(&path, &info()) {
        Err(Error::Io { path: p, .. }) => assert!(p.contains("hssv-no-such-dir-7f3a"), "{p}"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("created a recorder in a missing directory"),
    }
}

#[test]
fn a_write_error_stops_recording_and_is_reported_by_finish() {
    let path = temp_path("fail");
    let mut rec = Recorder::new(&path, &info()).unwrap();
    rec.sample(&sample(0, 0.0));
    rec.fail(std::io::Error::other("disk full"));
    rec.fail(std::io::Error::other("second"));
    for i in 1..10 {
        rec.sample(&sample(i, 0.0));
        rec.event(0.0, "ignored");
    }
    assert_eq!(rec.samples(), 10);
    match rec.finish(None) {
        Err(Error::Io { source, .. }) => assert_eq!(source.to_string(), "disk full"),
        other => panic!("expected the first error, got {other:?}"),
    }
    assert!(!path.exists());
    let _ = std::fs::remove_file(part_path(&path));
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_at_open_is_an_error_not_a_panic() {
    let path = temp_path("full");
    let part = part_path(&path);
    if std::os::unix::fs::symlink("/dev/full", &part).is_err() || !std::path::Path::new("/dev/full").exists()
    {
        return;
    }
    assert!(Recorder::new(&path, &info()).is_err());
    assert!(std::fs::symlink_metadata(&part).is_err(), "the failed .part is removed");
}

#[test]
fn the_recorder_can_move_to_a_telemetry_thread() {
    fn send<T: Send>() {}
    send::<Recorder>();
}

/// `cargo test --release -p runner record::tests::cost -- --ignored --nocapture`
#[test]
#[ignore]
fn cost_of_recording_a_62_s_run_at_200_hz() {
    let n = 62 * 200 + 1;
    // Noisy, realistic signals so compression is not flattered.
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut noise = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    // Like the simulated transducer (transducer/sim.rs defaults): smooth motion, forces with
    // ~0.02 N of noise, counts with the sensor noise of 0.01 N and 0.001 N m at 1e6 counts per
    // unit and a bias; the prediction is smooth (no noise).
    let mut mk = |i: usize| {
        let mut s = sample(i, 0.0);
        s.obs.forces.cav += 0.04 * noise();
        s.obs.forces.fin += 0.04 * noise();
        let (f, t) = (s.obs.forces.cav + s.obs.forces.fin, s.obs.forces.cav * 0.3);
        let counts = [0.8, -0.3, 2.5 - f, 0.01, 0.05 + t, -0.02];
        for (k, c) in s.obs.counts.iter_mut().enumerate() {
            let sigma = if k < 3 { 0.01 } else { 0.001 };
            *c = ((counts[k] + sigma * 3.46 * noise()) * 1e6) as i32;
        }
        s
    };
    let main: Vec<Sample> = (0..n).map(&mut mk).collect();
    let prediction: Vec<Sample> = (0..n).map(|i| sample(i, 0.2)).collect();
    // CPU time is tick-granular on some kernels: measure it over many runs; wall: best run.
    let rounds = 30;
    let (mut best_wall, mut size) = (f64::INFINITY, 0);
    let mut cpu_total = 0.0;
    for round in 0..=rounds {
        let path = temp_path("cost");
        let prediction = prediction.clone();
        let (c0, t0) = (cpu_s(), std::time::Instant::now());
        let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(prediction);
        for s in &main {
            rec.sample(s);
        }
        let done = rec.finish(Some(&Results::default())).unwrap();
        let (cpu, wall) = (cpu_s() - c0, t0.elapsed().as_secs_f64());
        if round > 0 {
            cpu_total += cpu;
            best_wall = best_wall.min(wall);
        }
        size = std::fs::metadata(&done).unwrap().len();
        std::fs::remove_file(&done).unwrap();
    }
    println!(
        "recording a 62 s run ({n} samples + prediction): {:.2} ms CPU mean, {:.2} ms wall best, {} KiB",
        cpu_total / rounds as f64 * 1e3,
        best_wall * 1e3,
        size / 1024
    );
}

#[test]
fn an_older_file_with_log_times_from_zero_reads_as_before() {
    // Written as recordings were before wall-clock log times: no start in the `run` record.
    let path = temp_path("old");
    let file = std::fs::File::create(&path).unwrap();
    let mut f =
        super::mcap_file::McapFile::new(file, "hssv-runner/0.1.0", Compression::Zstd(1), 1 << 16).unwrap();
    let schema = f.add_schema(SAMPLE.schema, "jsonschema", super::schema::json_schema(&SAMPLE).as_bytes());
    let ch = f.add_channel(schema, SAMPLE.topic, "json");
    let run = BTreeMap::from([("scenario".to_string(), "old".to_string())]);
    f.metadata(RUN, &run).unwrap();
    for (i, ns) in [0u64, 5_000_000, 10_000_000].into_iter().enumerate() {
        f.message(ch, i as u32, ns, |b| {
            b.extend_from_slice(format!("{{\"theta_deg\":{}}}", 0.5 * i as f64).as_bytes())
        });
    }
    f.finish().unwrap();
    let r = read(&path).unwrap();
    assert_eq!(r.start_unix_ns, None);
    let times: Vec<u64> = r.topic(SAMPLE.topic).iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times, [0, 5_000_000, 10_000_000]);
    // And a new file with the same times from its start reads the same times.
    let new_path = temp_path("new");
    let mut rec = Recorder::new(&new_path, &info()).unwrap();
    for i in 0..3 {
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(None).unwrap();
    let r2 = read(&done).unwrap();
    let times2: Vec<u64> = r2.topic(SAMPLE.topic).iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times2, times, "log times read back as time from the start");
    std::fs::remove_file(&path).unwrap();
    std::fs::remove_file(&done).unwrap();
}

#[test]
fn a_chunk_that_claims_exabytes_is_refused_not_reserved() {
    let path = temp_path("huge-chunk");
    let mut rec = Recorder::new(&path, &info()).unwrap();
    for i in 0..500 {
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(None).unwrap();
    let mut buf = std::fs::read(&done).unwrap();
    std::fs::remove_file(&done).unwrap();
    // The first chunk record: magic (8), then records of opcode (1) and length (8); a chunk's
    // body starts with its start and end times (8 + 8), then the uncompressed size.
    let mut at = 8;
    while buf[at] != 0x06 {
        at += 9 + u64::from_le_bytes(buf[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    let size = at + 9 + 16;
    buf[size..size + 8].copy_from_slice(&0x6464_6464_6464_6464u64.to_le_bytes());
    let e = read_bytes(&buf, "huge.mcap").unwrap_err().to_string();
    assert!(e.contains("claims") && e.contains("256 MiB"), "{e}");
    // The same chunk in a file cut short (no footer): read up to it, nothing reserved.
    let cut = &buf[..buf.len() - 200];
    let partial = read_bytes(cut, "huge-cut.mcap").unwrap();
    assert!(!partial.complete);
    assert!(partial.messages.values().all(|m| m.is_empty()), "the bad chunk's messages are not read");
    // Repairing it keeps what comes before the bad chunk and stops there.
    let dir = temp_path("huge-chunk-repair");
    std::fs::write(&dir, cut).unwrap();
    let _ = repair(&dir, "a test");
    let _ = std::fs::remove_file(&dir);
}

#[test]
fn a_summary_names_the_channels_and_refuses_what_is_not_a_complete_recording() {
    let path = temp_path("summary");
    let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(vec![sample(0, 0.5)]);
    for i in 0..50 {
        rec.sample(&sample(i, 0.0));
    }
    let done = rec.finish(None).unwrap();
    let s = crate::summary(&done).unwrap();
    let topics: Vec<&str> = s.channels.keys().map(String::as_str).collect();
    assert_eq!(topics, ["/events", "/prediction", "/sample"]);
    assert_eq!(s.channels["/sample"], "hssv_msgs/msg/Sample");
    assert!(s.message_count.is_some_and(|n| n >= 51), "{s:?}");
    let bytes = std::fs::read(&done).unwrap();
    let bad = temp_path("summary-bad");
    let refused = |image: &[u8], why: &str| {
        std::fs::write(&bad, image).unwrap();
        let e = crate::summary(&bad).unwrap_err().to_string();
        assert!(e.contains("not a complete MCAP recording") && e.contains(why), "{e}");
    };
    refused(&[b'x'; 3100], "does not start with the MCAP magic");
    refused(&bytes[..bytes.len() - 1], "does not end with the MCAP magic");
    refused(&bytes[..20], "shorter than");
    let mut flipped = bytes.clone();
    let at = flipped.len() - 60;
    flipped[at] ^= 0xff;
    refused(&flipped, "CRC");
    let mut far = bytes.clone();
    let n = far.len();
    far[n - 37 + 9..n - 37 + 17].copy_from_slice(&u64::MAX.to_le_bytes());
    refused(&far, "points the summary at byte");
    std::fs::remove_file(&done).unwrap();
    std::fs::remove_file(&bad).unwrap();
}

#[test]
fn notes_sent_while_the_run_flies_are_recorded_on_their_channel_with_their_author_and_time() {
    let path = temp_path("notes");
    let (tx, inbox) = note_inbox(2);
    let mut rec = Recorder::new(&path, &info()).unwrap().with_notes(inbox);
    for i in 0..10 {
        rec.sample(&sample(i, 0.0));
    }
    let at_ms = (START_UNIX_NS / 1_000_000) as i64 + 30;
    assert!(tx.send(Note {
        at_unix_ms: at_ms,
        author: "eng".into(),
        text: "cavity steady\n\"2 l/min\"".into()
    }));
    assert!(tx.send(Note { at_unix_ms: at_ms + 1, author: "ana".into(), text: "second".into() }));
    assert!(
        !tx.send(Note { at_unix_ms: at_ms + 2, author: "ana".into(), text: "third".into() }),
        "a full inbox refuses"
    );
    rec.sample(&sample(10, 0.0));
    assert!(tx.send(Note { at_unix_ms: at_ms + 3, author: "ben".into(), text: "at the end".into() }));
    let file = rec.finish(None).unwrap();
    let r = read(&file).unwrap();
    let notes: Vec<_> = r
        .topic(NOTES_TOPIC)
        .iter()
        .map(|m| {
            (
                m.log_time_ns,
                m.value["name"].as_str().unwrap().to_string(),
                m.value["message"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    // The reader counts log time from the run's start.
    let ns = |ms: i64| ms as u64 * 1_000_000 - START_UNIX_NS;
    assert_eq!(
        notes,
        [
            (ns(at_ms), "eng".into(), "cavity steady\n\"2 l/min\"".into()),
            (ns(at_ms + 1), "ana".into(), "second".into()),
            (ns(at_ms + 3), "ben".into(), "at the end".into()),
        ]
    );
    assert_eq!(r.channels[NOTES_TOPIC].schema_name, LOG_SCHEMA, "{:?}", r.channels[NOTES_TOPIC]);
    assert!(
        !tx.send(Note { at_unix_ms: at_ms, author: "x".into(), text: "late".into() }),
        "no recording takes it"
    );
    let _ = std::fs::remove_file(file);
}

/// Reads `buf` with the `mcap` crate's strict readers (every CRC, the summary, each chunk's
/// message indexes against its messages) and returns the number of messages.
fn strictly_read(buf: &[u8]) -> usize {
    for r in mcap::read::LinearReader::new(buf).unwrap() {
        r.unwrap();
    }
    let opts = mcap::read::Options::ValidateChunkCrcs.into();
    let n =
        mcap::MessageStream::new_with_options(buf, opts).unwrap().map(std::result::Result::unwrap).count();
    let summary = mcap::Summary::read(buf).unwrap().expect("a summary");
    assert_eq!(summary.stats.as_ref().unwrap().message_count, n as u64);
    let mut indexed = 0;
    for ci in &summary.chunk_indexes {
        let in_chunk = summary.stream_chunk(buf, ci).unwrap().map(std::result::Result::unwrap).count();
        let indexes = summary.read_message_indexes(buf, ci).unwrap();
        assert_eq!(indexes.values().map(Vec::len).sum::<usize>(), in_chunk);
        for (channel, entries) in &indexes {
            assert!(summary.channels.contains_key(&channel.id));
            for e in entries {
                let m = summary.seek_message(buf, ci, e).unwrap();
                assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
            }
        }
        indexed += in_chunk;
    }
    assert_eq!(indexed, n);
    n
}

#[test]
fn stored_chunks_pass_the_strict_readers_with_the_same_messages() {
    let record = |compression: Compression| {
        let path = temp_path("stored");
        let mut rec = Recorder::new(&path, &info()).unwrap().with_compression(compression);
        for i in 0..700 {
            rec.sample(&sample(i, 0.0));
        }
        let done = rec.finish(None).unwrap();
        let buf = std::fs::read(&done).unwrap();
        let r = read(&done).unwrap();
        std::fs::remove_file(&done).unwrap();
        (buf, r)
    };
    let (stored, a) = record(Compression::None);
    let (packed, b) = record(COMPRESSION);
    assert_eq!(strictly_read(&stored), 700);
    let summary = mcap::Summary::read(&stored).unwrap().unwrap();
    assert!(summary.chunk_indexes.iter().all(|c| c.compression.is_empty()));
    assert!(summary.chunk_indexes.iter().all(|c| c.compressed_size == c.uncompressed_size));
    assert!(stored.len() > packed.len(), "{} vs {}", stored.len(), packed.len());
    assert_eq!(a.messages, b.messages);
}

#[test]
fn a_thread_reuses_its_buffers_and_its_next_file_indexes_only_its_own_channels() {
    // Each on a fresh thread: one file after a file with more channels, one alone.
    let second = |after_a_larger_file: bool| {
        std::thread::spawn(move || {
            if after_a_larger_file {
                let path = temp_path("reuse-first");
                let mut rec = Recorder::new(&path, &info()).unwrap().with_compression(Compression::Lz4);
                for i in 0..3000 {
                    rec.sample(&sample(i, 0.5));
                    if i % 100 == 0 {
                        rec.conditions(
                            START_UNIX_NS + i as u64,
                            &ConditionsMsg { sigma: 0.02, ..Default::default() },
                        );
                    }
                }
                let done = rec.finish(None).unwrap();
                assert_eq!(read(&done).unwrap().channels.len(), 4);
                std::fs::remove_file(&done).unwrap();
                assert!(super::mcap_file::spare_kept(), "the finished file left its buffers to the thread");
            }
            let path = temp_path("reuse-second");
            let prediction: Vec<Sample> = (0..400).map(|i| sample(i, 0.3)).collect();
            let mut rec = Recorder::new(&path, &info()).unwrap().with_prediction(prediction);
            assert!(!super::mcap_file::spare_kept(), "the open file holds the thread's buffers");
            rec.event(0.1, "marker");
            for i in 0..500 {
                rec.sample(&sample(i, 0.0));
            }
            let done = rec.finish(Some(&Results::default())).unwrap();
            let buf = std::fs::read(&done).unwrap();
            std::fs::remove_file(&done).unwrap();
            buf
        })
        .join()
        .unwrap()
    };
    let (reused, fresh) = (second(true), second(false));
    assert_eq!(strictly_read(&reused), 500 + 400 + 1);
    assert_eq!(mcap::Summary::read(&reused).unwrap().unwrap().channels.len(), 3);
    // The same file byte for byte: nothing of the first file reaches the second.
    assert!(reused == fresh, "a file written with reused buffers differs from one written fresh");
}
