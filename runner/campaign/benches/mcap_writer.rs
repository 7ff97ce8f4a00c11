//! The recorder's own MCAP writer against the `mcap` crate's `Writer` on the same work: the
//! paper's 62 s maneuver at 200 Hz (12,401 samples and their prediction), the same JSON
//! bodies, schemas, metadata, a chunk per second of run, zstd single-threaded at the same
//! level (the crate takes levels ≥ 1 only, so level 1 is the common ground; the recorder's
//! default −3 is shown too). Both files are read back by the strict reader. CPU time of this
//! thread and wall time per file, best and median of alternating rounds.
//!
//! `cargo bench -p runner --bench mcap_writer` (release). Set `ROUNDS` to change the count.

use campaign::run::RunSpec;
use record::{Recorder, Results, RunInfo, crate_writer};
use scenario::{ScenarioOptions, compile_file};
use sim::engine::Sample;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// CPU time of this thread, s (Linux schedstat, ns resolution).
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn info() -> RunInfo {
    RunInfo {
        scenario: "fig12_tracking_and_gust.rhai".into(),
        scenario_hash: "bench".into(),
        plan_json: "{}".into(),
        parameters_json: "{}".into(),
        seed: 1,
        backend: "sim".into(),
        controller_id: "reference".into(),
        controller_hash: "bench".into(),
        vehicle: "tunnel-scale-2015".into(),
        start_unix_ns: 1_797_465_600_000_000_000,
        extra: Default::default(),
    }
}

struct Figures {
    cpu_ms: Vec<f64>,
    wall_ms: Vec<f64>,
    bytes: u64,
}

impl Figures {
    fn line(&mut self, name: &str) -> String {
        self.cpu_ms.sort_by(f64::total_cmp);
        self.wall_ms.sort_by(f64::total_cmp);
        let med = |v: &[f64]| v[v.len() / 2];
        format!(
            "{name:<34} CPU best {:6.2} ms, median {:6.2} ms; wall best {:6.2} ms; {:5} KiB",
            self.cpu_ms[0],
            med(&self.cpu_ms),
            self.wall_ms[0],
            self.bytes / 1024
        )
    }
}

fn measure(path: &Path, write: &dyn Fn(&Path), into: &mut Figures) {
    let (c0, t0) = (cpu_s(), Instant::now());
    write(path);
    into.cpu_ms.push((cpu_s() - c0) * 1e3);
    into.wall_ms.push(t0.elapsed().as_secs_f64() * 1e3);
    into.bytes = std::fs::metadata(path).map_or(0, |m| m.len());
    let rec = record::read(path).expect("the file reads back");
    assert!(rec.complete && rec.topic("/sample").len() > 12_000, "{}", path.display());
    std::fs::remove_file(path).expect("the file is removed");
}

fn main() {
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper/fig12_tracking_and_gust.rhai");
    let plan = compile_file(&script, &ScenarioOptions::default()).expect("the paper scenario compiles").plan;
    let spec = RunSpec::from_plan(&plan).expect("the paper scenario resolves");
    let out = spec.run().expect("the paper maneuver flies");
    let (trace, prediction): (Vec<Sample>, Vec<Sample>) = (out.trace, out.prediction.to_vec());
    let rounds: usize = std::env::var("ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(15);
    let dir: PathBuf = std::env::temp_dir().join(format!("hssv-bench-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temp folder");

    let ours = |level: i32| {
        let (trace, prediction) = (&trace, &prediction);
        move |path: &Path| {
            let mut rec = Recorder::new(path, &info())
                .expect("created")
                .with_prediction(prediction.clone())
                .with_zstd_level(level);
            rec.replay(trace, &[]);
            rec.finish(Some(&Results::default())).expect("finished");
        }
    };
    let theirs = |level: u32| {
        let (trace, prediction) = (&trace, &prediction);
        move |path: &Path| {
            let f = std::fs::File::create(path).expect("created");
            crate_writer::write(f, &info(), trace, prediction, level).expect("written");
        }
    };
    let new = || Figures { cpu_ms: Vec::new(), wall_ms: Vec::new(), bytes: 0 };
    let (mut own1, mut crate1, mut own_default) = (new(), new(), new());
    // One warm-up round, then the three writers in turn.
    for round in 0..=rounds {
        let mut sink = [new(), new(), new()];
        let targets: [&mut Figures; 3] = if round == 0 {
            let [a, b, c] = &mut sink;
            [a, b, c]
        } else {
            [&mut own1, &mut crate1, &mut own_default]
        };
        let [a, b, c] = targets;
        measure(&dir.join("own-1.mcap"), &ours(1), a);
        measure(&dir.join("crate-1.mcap"), &theirs(1), b);
        measure(&dir.join("own-default.mcap"), &ours(record::ZSTD_LEVEL), c);
    }
    let _ = std::fs::remove_dir(&dir);
    println!(
        "62 s run at 200 Hz: {} samples + {} prediction messages, {rounds} rounds",
        trace.len(),
        prediction.len()
    );
    println!("{}", own1.line("hssv writer, zstd 1"));
    println!("{}", crate1.line("mcap crate Writer, zstd 1"));
    println!("{}", own_default.line(&format!("hssv writer, zstd {} (default)", record::ZSTD_LEVEL)));
    let ratio = crate1.cpu_ms[crate1.cpu_ms.len() / 2] / own1.cpu_ms[own1.cpu_ms.len() / 2];
    println!("the crate takes {ratio:.2}x the CPU of the hssv writer on the same work (median)");
}
