//! One script must not take a process down: the worst script of each kind (a huge range
//! in a sweep, a Monte Carlo, an endless push, string doubling, nested maps, a plan that
//! holds too much) is refused with a located message by `hssv check` (exit 2) and by the
//! server's `/validate` and `/runs`, which stays alive, answering, and small.

use crate::support::server::{Server, assert_problem, fresh_dir};
use serde_json::json;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const HEAD: &str = "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); settle(0.5); hold(1.0);\n";

/// The worst script of each kind (line 2 of the script) and what its message says (any
/// of them: a debug build on a loaded machine may meet the time limit before the size one).
const BOMBS: &[(&str, &[&str])] = &[
    ("sweep(\"seed\", 1..=1000000000);", &["the range 1..=1000000000 has 1000000000 values"]),
    ("sweep(\"seed\", -9223372036854775808..=9223372036854775807);", &["more than the limit of"]),
    ("sweep_grid(#{ seed: 0..1000000000 });", &["the range 0..1000000000"]),
    ("monte_carlo(1e9, #{ \"vehicle.iyy\": normal_rel(0.05) });", &["points, more than"]),
    ("let a = []; for i in 0..1000000000 { a.push(i); }", &["Size of array", "ran longer than"]),
    ("let s = \"x\"; loop { s += s; }", &["Length of string", "ran longer than"]),
    ("let m = #{}; loop { m = #{ a: m, b: m }; }", &["Size of object map", "ran longer than"]),
    (
        "let s = \"x\"; while s.len() < 30000 { s += s; } for i in 0..100000 { param(\"p\" + i, s); }",
        &["of memory", "ran longer than"],
    ),
];

/// The peak resident memory of a process so far, MiB (`VmHWM`), if it is still alive.
fn peak_rss_mib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kb| kb / 1024)
}

/// Runs `hssv check FILE` under an address-space cap of `cap_mib` (so a runaway allocation
/// fails instead of swapping), watching its peak resident memory until it exits.
fn check_capped(file: &Path, cap_mib: u64) -> (Option<i32>, String, u64, Duration) {
    let start = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {}; exec \"$0\" check \"$1\"", cap_mib * 1024))
        .arg(env!("CARGO_BIN_EXE_hssv"))
        .arg(file)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut peak = 0;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        peak = peak.max(peak_rss_mib(child.id()).unwrap_or(0));
        assert!(
            start.elapsed() < crate::support::budget(Duration::from_secs(120)),
            "hssv check hangs on {}",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (status.code(), stderr, peak, start.elapsed())
}

#[test]
fn hssv_check_refuses_every_memory_bomb_with_exit_2_and_stays_small() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    for (i, (bomb, says)) in BOMBS.iter().enumerate() {
        let file = dir.join(format!("script_memory_{i}.rhai"));
        std::fs::write(&file, format!("{HEAD}{bomb}\n")).unwrap();
        // 256 MB of script data at most, plus the program: far below the 16 GB a range took.
        let (code, stderr, peak, took) = check_capped(&file, 2048);
        assert_eq!(code, Some(2), "{bomb}: {stderr}");
        assert!(stderr.contains("line 2") && says.iter().any(|w| stderr.contains(w)), "{bomb}: {stderr}");
        assert!(peak < 512, "{bomb}: hssv check held {peak} MiB");
        eprintln!("hssv check, {bomb}: exit 2 in {took:?}, peak RSS {peak} MiB");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_refuses_every_memory_bomb_and_stays_alive_and_small() {
    let dir = fresh_dir("script_memory");
    let s = Server::start_in(&dir, &["[limits]", "compile_memory_mb = 64"]);
    for (bomb, says) in BOMBS {
        let source = format!("{HEAD}{bomb}");
        for path in ["/api/v1/validate", "/api/v1/runs"] {
            let t = Instant::now();
            let r = s.post(path, &json!({"name": "bomb", "source": source})).await;
            let took = t.elapsed();
            let p = assert_problem(&r, 422, "invalid_script");
            let message = p["message"].as_str().unwrap();
            assert!(
                says.iter().any(|w| message.contains(w)) && message.contains("line 2"),
                "{path} {bomb}: {p}"
            );
            assert_eq!(p["errors"][0]["line"], 2, "{p}");
            let health = s.get("/api/v1/health").await;
            assert_eq!(health.status, 200, "the server answers after {bomb}");
            let peak = peak_rss_mib(s.pid()).expect("the server is alive");
            assert!(peak < 400, "{path} {bomb}: the server held {peak} MiB");
            eprintln!("{path}, {bomb}: 422 in {took:?}, server peak RSS {peak} MiB");
        }
    }
    // The ceiling is the configured one: a plan holding more than 64 MB names it.
    let hoard = format!(
        "{HEAD}let s = \"x\"; while s.len() < 30000 {{ s += s; }} s += s.sub_string(0, 30000);\nfor i in 0..3000 {{ param(\"p\" + i, s); }}"
    );
    let r = s.post("/api/v1/validate", &json!({"name": "hoard", "source": hoard})).await;
    let p = assert_problem(&r, 422, "invalid_script");
    assert!(p["message"].as_str().unwrap().contains("more than 64 MB of memory"), "{p}");
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
}
