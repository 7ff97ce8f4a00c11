//! `hssv bench realtime`: a rig run against the real emulator process through a
//! real `hssv serve` with a `[rig]` section, with live WebSocket clients watching, then
//! operator aborts timed end to end: `POST /runs/{id}/cancel` → the emulator logs the
//! neutral servo command (both stamp the same wall clock). A benchmark, not a test: it
//! reports figures against the goals (p99 jitter < 200 µs, max < 1 ms, 0 overruns, abort < 50 ms).
//! In the same run, on the loop's CPU and priority, it measures the platform's own limit:
//! a bare SCHED_FIFO absolute-deadline sleep loop (`sim::pacer::probe`), and cyclictest
//! where installed (Debian `rt-tests`). The loop's step-start lateness goes beside them:
//! goal p99 ≤ probe p99 + 20 µs and p99.9 ≤ probe p99.9 + 50 µs. The loop flies in the
//! `hssv serve` process (with the server's threads beside it), or with `--agent` in an
//! `hssv agent --rig` process of its own, as a lab deploys it.
//! With `--runs N` it flies instead N short rig runs at the rig's default limits (the
//! server's `[rig]` names none) and reports how many tripped, by kind, with the step-start
//! lateness and the machine's load: whether this computer holds the defaults
//! (docs/rig-protocol.md §4).

use client::Client;
use serde_json::{Value, json};
use server::clock::now_us;
use server::store::RunStatus;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What to measure.
#[derive(Clone, Debug)]
pub struct RealtimeBench {
    /// The `hssv` executable (the emulator and the server are started from it).
    pub exe: PathBuf,
    /// Length of the timed rig run, s.
    pub duration_s: f64,
    /// WebSocket clients subscribed to the run's telemetry.
    pub clients: usize,
    /// Operator aborts to time after the run.
    pub aborts: usize,
    /// Folder for the server's data.
    pub dir: PathBuf,
    /// Fly the rig runs on an `hssv agent --rig` process instead of in the server.
    pub agent: bool,
    /// Instead of the timed run: this many short rig runs at the rig's default limits, for
    /// the trip rate ([`trip_rate`]); 0 for the timed run.
    pub runs: usize,
    /// Length of each short run's timeline, s.
    pub run_s: f64,
}

/// The most short runs one trip-rate benchmark flies (a bound on its time and its report).
pub const MAX_RUNS: usize = 1000;
/// The shortest and longest timeline of a short run, s.
pub const RUN_S: std::ops::RangeInclusive<f64> = 2.0..=600.0;

/// The measured figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RealtimeReport {
    pub duration_s: f64,
    pub clients: usize,
    pub jitter_p50_us: f64,
    pub jitter_p99_us: f64,
    pub jitter_max_us: f64,
    pub overruns: f64,
    /// The loop's step-start lateness against its absolute deadlines.
    pub loop_late: Lateness,
    /// The platform probe's wake-up lateness, same CPU, priority and period, same run.
    pub probe: Lateness,
    /// cyclictest's latency (same CPU, priority, interval, length), when installed.
    pub cyclictest: Option<Lateness>,
    /// Telemetry frames the slowest and the fastest client received.
    pub frames_min: u64,
    pub frames_max: u64,
    /// Operator abort, POST → emulator sees neutral, ms (each trial).
    pub abort_latency_ms: Vec<f64>,
    /// Abort runs that ended by themselves before they could be aborted (why).
    pub abort_runs_skipped: Vec<String>,
    pub verdict: String,
    /// Which process flew the loop: `hssv serve` or `hssv agent`.
    pub loop_process: String,
}

impl RealtimeReport {
    /// The report as text, each figure beside its goal.
    pub fn to_text(&self) -> String {
        let max_abort = self.abort_latency_ms.iter().cloned().fold(0.0, f64::max);
        let ok = |b: bool| if b { "ok" } else { "MISSED" };
        let (l, p) = (&self.loop_late, &self.probe);
        let lateness = format!(
            "lateness against absolute deadlines (same CPU and priority, same run):\n{}\n{}\n{}\
             loop p99 ≤ probe p99 + 20 µs: {} ({:+.0} µs); p99.9 ≤ probe p99.9 + 50 µs: {} ({:+.0} µs)\n\
             (the loop flies in the `{}` process{})\n",
            l.line("loop"),
            p.line("probe"),
            self.cyclictest
                .map(|c| c.line("cyclictest") + "\n")
                .unwrap_or_else(|| "cyclictest   not installed (Debian rt-tests)\n".into()),
            ok(l.p99_us <= p.p99_us + 20.0),
            l.p99_us - p.p99_us,
            ok(l.p999_us <= p.p999_us + 50.0),
            l.p999_us - p.p999_us,
            self.loop_process,
            if self.loop_process == "hssv agent" {
                " of its own, no server threads beside it"
            } else {
                ", with the server's threads beside it"
            },
        );
        lateness
            + format!(
                "rig run of {:.0} s with {} WebSocket clients (frames per client {}–{}), verdict {}\n\
             period jitter p50 {:.0} µs, p99 {:.0} µs (goal < 200: {}), max {:.0} µs (goal < 1000: {})\n\
             overruns {} (goal 0: {})\n\
             operator abort, POST cancel → emulator sees neutral: {} ms (max {:.1} ms, goal < 50: {})",
                self.duration_s,
                self.clients,
                self.frames_min,
                self.frames_max,
                self.verdict,
                self.jitter_p50_us,
                self.jitter_p99_us,
                ok(self.jitter_p99_us < 200.0),
                self.jitter_max_us,
                ok(self.jitter_max_us < 1000.0),
                self.overruns,
                ok(self.overruns == 0.0),
                self.abort_latency_ms.iter().map(|v| format!("{v:.1}")).collect::<Vec<_>>().join(", "),
                max_abort,
                ok(max_abort < 50.0)
            )
            .as_str()
            + self.abort_runs_skipped.iter().map(|w| format!("\nskipped: {w}")).collect::<String>().as_str()
    }
}

/// Lateness against absolute deadlines, µs, and the wake-ups over 1 ms.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Lateness {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub over_1ms: u64,
    pub samples: u64,
}

impl Lateness {
    fn of(t: &sim::pacer::LoopTiming) -> Self {
        // Buckets above 1 ms: LATE_BUCKETS_US[6] is 1000 µs.
        let over = t.late_hist.iter().skip(7).sum();
        Self {
            p50_us: t.late_p50_us,
            p99_us: t.late_p99_us,
            p999_us: t.late_p999_us,
            max_us: t.late_max_us,
            over_1ms: over,
            samples: t.steps,
        }
    }

    fn line(&self, name: &str) -> String {
        format!(
            "{name:<12} p50 {:>6.0} µs  p99 {:>6.0} µs  p99.9 {:>6.0} µs  max {:>7.0} µs  >1 ms {:>4} of {}",
            self.p50_us, self.p99_us, self.p999_us, self.max_us, self.over_1ms, self.samples
        )
    }
}

/// The platform probe on a thread made real-time exactly like the loop's (the rig's
/// default `[realtime]`: SCHED_FIFO 80, the last CPU), for `duration_s` at the loop's 1 ms.
fn platform_probe(duration_s: f64) -> Result<(Lateness, Option<usize>), String> {
    std::thread::spawn(move || {
        let cfg = rig::rt::RealtimeConfig { lock_memory: false, ..Default::default() };
        let r = rig::rt::enter_realtime(&cfg);
        for w in &r.warnings {
            eprintln!("bench realtime: probe: {w}");
        }
        let t = sim::pacer::probe(1e-3, duration_s);
        (Lateness::of(&t), r.cpu)
    })
    .join()
    .map_err(|_| "the platform probe panicked".to_string())
}

/// cyclictest on `cpu` at priority 80, 1 ms interval, for `duration_s`; None when absent.
fn cyclictest(cpu: Option<usize>, duration_s: f64) -> Option<Lateness> {
    let loops = ((duration_s * 1000.0).round() as u64).max(1).to_string();
    let mut cmd = Command::new("cyclictest");
    cmd.args(["-m", "-p", "80", "-i", "1000", "-l", &loops, "-q", "-h", "20000"]);
    if let Some(c) = cpu {
        cmd.args(["-a", &c.to_string()]);
    }
    let out = cmd.output().ok().filter(|o| o.status.success())?;
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist: Vec<(f64, u64)> = Vec::new();
    let (mut max, mut overflows) = (0.0, 0u64);
    for l in text.lines() {
        let mut w = l.split_whitespace();
        if let Some(rest) = l.strip_prefix("# Max Latencies:") {
            max = rest.trim().parse().unwrap_or(0.0);
        } else if let Some(rest) = l.strip_prefix("# Histogram Overflows:") {
            overflows = rest.trim().parse().unwrap_or(0);
        } else if let (Some(a), Some(b), None) = (w.next(), w.next(), w.next())
            && let (Ok(us), Ok(n)) = (a.parse::<f64>(), b.parse::<u64>())
        {
            hist.push((us, n));
        }
    }
    let total: u64 = hist.iter().map(|h| h.1).sum::<u64>() + overflows;
    if total == 0 {
        return None;
    }
    let pct = |p: f64| {
        let want = (p * total as f64).ceil() as u64;
        let mut seen = 0;
        hist.iter()
            .find(|(_, n)| {
                seen += n;
                seen >= want
            })
            .map_or(max, |h| h.0)
    };
    let over = hist.iter().filter(|h| h.0 > 1000.0).map(|h| h.1).sum::<u64>() + overflows;
    Some(Lateness {
        p50_us: pct(0.5),
        p99_us: pct(0.99),
        p999_us: pct(0.999),
        max_us: max,
        over_1ms: over,
        samples: total,
    })
}

/// A child process killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The emulator's `servo … neutral=1 … wall_us=N` lines: the wall clock of each.
type Neutrals = Arc<Mutex<Vec<i64>>>;

/// The emulator process and what its command log tells.
struct Emu {
    _proc: Proc,
    rdt: u16,
    link: u16,
    /// Port of its configuration page (`netftapi2.xml`).
    http: u16,
    neutrals: Neutrals,
    /// A non-neutral servo command arrived (since last cleared).
    moving: Arc<Mutex<bool>>,
}

fn start_emulator(exe: &PathBuf, exit_after_s: f64) -> Result<Emu, String> {
    let mut child = Command::new(exe)
        .args(["rig-emulator", "--rdt-port", "0", "--link-port", "0", "--log-commands", "--realtime"])
        .args(["--exit-after-s", &format!("{exit_after_s}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| format!("cannot start {} rig-emulator: {e}", exe.display()))?;
    let mut out = BufReader::new(child.stdout.take().ok_or("no emulator stdout")?);
    let mut first = String::new();
    out.read_line(&mut first).map_err(|e| e.to_string())?;
    let port = |key: &str| -> Result<u16, String> {
        first
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("the emulator did not print {key}: {first:?}"))
    };
    let (rdt, link, http) = (port("rdt_port=")?, port("link_port=")?, port("http_port=")?);
    let neutrals: Neutrals = Arc::default();
    let moving = Arc::new(Mutex::new(false));
    let (n, m) = (neutrals.clone(), moving.clone());
    std::thread::spawn(move || {
        let mut l = String::new();
        while out.read_line(&mut l).map(|k| k > 0).unwrap_or(false) {
            if l.starts_with("servo ") {
                let wall = l
                    .split_whitespace()
                    .find_map(|w| w.strip_prefix("wall_us="))
                    .and_then(|v| v.parse().ok());
                if l.contains("neutral=1") {
                    if let (Some(w), Ok(mut n)) = (wall, n.lock()) {
                        n.push(w);
                    }
                } else if let Ok(mut m) = m.lock() {
                    *m = true;
                }
            }
            l.clear();
        }
    });
    Ok(Emu { _proc: Proc(child), rdt, link, http, neutrals, moving })
}

fn start_server(b: &RealtimeBench, emu: &Emu) -> Result<(Proc, String), String> {
    let (rdt, link, http) = (emu.rdt, emu.link, emu.http);
    std::fs::create_dir_all(&b.dir).map_err(|e| format!("{}: {e}", b.dir.display()))?;
    let cfg = b.dir.join("bench-realtime.toml");
    let text = format!(
        "bind = \"127.0.0.1:0\"\n[rig.transducer]\nhost = \"127.0.0.1\"\nport = {rdt}\nhttp_port = {http}\nbind = \"127.0.0.1:0\"\n[rig.link]\nhost = \"127.0.0.1\"\nport = {link}\nbind = \"127.0.0.1:0\"\n"
    );
    let text = if b.agent {
        // The rig agent's own file holds the same rig, its sections at the top level.
        let rig = b.dir.join("bench-rig.toml");
        let sections = text.split_once('\n').map_or("", |(_, rest)| rest);
        std::fs::write(&rig, sections.replace("[rig.", "["))
            .map_err(|e| format!("{}: {e}", rig.display()))?;
        text + "[agents]\nremote_rig = true\nembedded_sims = false\n"
    } else {
        text
    };
    std::fs::write(&cfg, text).map_err(|e| format!("{}: {e}", cfg.display()))?;
    let help = Command::new(&b.exe).args(["serve", "--help"]).output().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(&b.exe);
    cmd.arg("serve").arg("--config").arg(&cfg).arg("--data").arg(b.dir.join("data"));
    // With authentication built in, the loopback benchmark runs without tokens.
    if String::from_utf8_lossy(&help.stdout).contains("--no-auth") {
        cmd.arg("--no-auth");
    }
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().map_err(|e| e.to_string())?;
    let mut out = BufReader::new(child.stdout.take().ok_or("no server stdout")?);
    let mut line = String::new();
    out.read_line(&mut line).map_err(|e| e.to_string())?;
    let url = line
        .trim()
        .strip_prefix("listening on ")
        .map(str::to_string)
        .ok_or_else(|| format!("serve: {line:?}"))?;
    std::thread::spawn(move || {
        let mut s = String::new();
        while out.read_line(&mut s).map(|k| k > 0).unwrap_or(false) {
            s.clear();
        }
    });
    Ok((Proc(child), url))
}

/// Starts `hssv agent --rig` for the bench's rig (its output in `agent.log`); it registers
/// before the first run is submitted, so the run waits for no one else.
async fn start_agent(b: &RealtimeBench, url: &str, c: &Client) -> Result<Proc, String> {
    let log = std::fs::File::create(b.dir.join("agent.log")).map_err(|e| e.to_string())?;
    let child = Command::new(&b.exe)
        .args(["agent", "--server", url, "--name", "bench-rig", "--slots", "0", "--rig"])
        .arg(b.dir.join("bench-rig.toml"))
        .arg("--work-dir")
        .arg(b.dir.join("agent"))
        .env_remove("HSSV_TOKEN")
        .stdout(Stdio::null())
        .stderr(Stdio::from(log))
        .spawn()
        .map_err(|e| e.to_string())?;
    let agent = Proc(child);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let v = c.get("/api/v1/agents").await?.json()?;
        if v["agents"].as_array().is_some_and(|a| a.iter().any(|a| a["name"] == "bench-rig")) {
            return Ok(agent);
        }
        if tokio::time::Instant::now() > deadline {
            let text = std::fs::read_to_string(b.dir.join("agent.log")).unwrap_or_default();
            return Err(format!("the rig agent did not register within 30 s: {text}"));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The timed scenario: `duration_s` of pitch steps, then the gust.
fn scenario(duration_s: f64) -> String {
    let steps = ((duration_s - 2.0) * 0.7 / 8.0).floor().max(1.0) as usize;
    let gust = (duration_s - 2.0 - 8.0 * steps as f64).max(1.0);
    format!(
        "backend(\"rig\"); record_rate(200.0); settle(2.0);\n\
         for i in 0..{steps} {{ pitch_to(deg(5.0)); hold(4.0); pitch_to(deg(0.0)); hold(4.0); }}\n\
         gust_on(0.5, deg(1.0)); hold({gust}); gust_off();"
    )
}

async fn submit(c: &Client, name: &str, source: &str) -> Result<i64, String> {
    let r = c.post_json("/api/v1/runs", &json!({"name": name, "source": source})).await?;
    if r.status != 201 {
        return Err(format!("submit: {}", r.text()));
    }
    r.json()?["runs"][0]["id"].as_i64().ok_or_else(|| "submit: no run id".into())
}

async fn wait_status(c: &Client, id: i64, within: Duration, want: fn(&str) -> bool) -> Result<Value, String> {
    let deadline = tokio::time::Instant::now() + within;
    loop {
        let v = c.get(&format!("/api/v1/runs/{id}")).await?.json()?;
        if v["status"].as_str().is_some_and(want) {
            return Ok(v);
        }
        if tokio::time::Instant::now() > deadline {
            return Err(format!(
                "run {id} did not reach the awaited status within {within:?}: {}",
                v["status"]
            ));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Runs the benchmark; returns the figures.
pub async fn realtime(b: &RealtimeBench) -> Result<RealtimeReport, String> {
    let emu = start_emulator(&b.exe, b.duration_s + 120.0 + 10.0 * b.aborts as f64)?;
    let (neutrals, moving) = (&emu.neutrals, &emu.moving);
    let (_srv, url) = start_server(b, &emu)?;
    let c = Client::new(&url)?;
    let _agent = if b.agent { Some(start_agent(b, &url, &c).await?) } else { None };
    let id = submit(&c, "bench-realtime", &scenario(b.duration_s)).await?;
    let frames: Vec<Arc<std::sync::atomic::AtomicU64>> = (0..b.clients).map(|_| Arc::default()).collect();
    let mut tasks = Vec::new();
    for f in &frames {
        let mut live = c.live(&format!("run={id}&rate_hz=50")).await?;
        let f = f.clone();
        tasks.push(tokio::spawn(async move {
            while let Ok(Some(m)) = live.next().await {
                if m["type"] == "telemetry" {
                    f.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                if m["type"] == "end" {
                    break;
                }
            }
        }));
    }
    let done =
        wait_status(&c, id, Duration::from_secs_f64(b.duration_s + 60.0), RunStatus::is_final_text).await?;
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
    }
    let m = &done["metrics"];
    let get = |k: &str| m[k].as_f64().unwrap_or(f64::NAN);
    // The platform's own limit right after the loop, as long, on the same CPU and priority.
    let (probe, cpu) = platform_probe(b.duration_s)?;
    let cyclic = cyclictest(cpu, b.duration_s);
    let loop_late = Lateness {
        p50_us: get("loop_late_p50_us"),
        p99_us: get("loop_late_p99_us"),
        p999_us: get("loop_late_p999_us"),
        max_us: get("loop_late_max_us"),
        over_1ms: [
            "loop_late_hist_le_2000us",
            "loop_late_hist_le_5000us",
            "loop_late_hist_le_10000us",
            "loop_late_hist_le_20000us",
            "loop_late_hist_gt_20000us",
        ]
        .iter()
        .map(|k| get(k).max(0.0) as u64)
        .sum(),
        samples: m["loop_late_hist_le_10us"].as_f64().map_or(0, |_| {
            m.as_object().map_or(0.0, |o| {
                o.iter()
                    .filter(|(k, _)| k.starts_with("loop_late_hist_"))
                    .filter_map(|(_, v)| v.as_f64())
                    .sum()
            }) as u64
        }),
    };
    let counts: Vec<u64> = frames.iter().map(|f| f.load(std::sync::atomic::Ordering::Relaxed)).collect();
    let mut latencies = Vec::new();
    let mut skipped = Vec::new();
    for k in 0..b.aborts * 3 {
        if latencies.len() == b.aborts {
            break;
        }
        if let Ok(mut m) = moving.lock() {
            *m = false;
        }
        let a = submit(&c, &format!("bench-abort-{k}"), &scenario(20.0)).await?;
        wait_status(&c, a, Duration::from_secs(30), |s| s == "running").await?;
        // Wait until the first step has been commanded (the surfaces are away from neutral).
        let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
        let mut ended = None;
        while !moving.lock().map(|m| *m).unwrap_or(false) {
            let v = c.get(&format!("/api/v1/runs/{a}")).await?.json()?;
            if tokio::time::Instant::now() > deadline || v["status"] != "running" {
                ended = Some(format!("run {a} ended {} before the abort: {}", v["status"], v["error"]));
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(Duration::from_millis(2500)).await;
        let v = c.get(&format!("/api/v1/runs/{a}")).await?.json()?;
        if ended.is_none() && v["status"] != "running" {
            ended = Some(format!("run {a} ended {} before the abort: {}", v["status"], v["error"]));
        }
        if let Some(why) = ended {
            // A safety trip of its own (e.g. a watchdog on a starved machine): not an abort to time.
            skipped.push(why);
            let _ = wait_status(&c, a, Duration::from_secs(10), RunStatus::is_final_text).await;
            continue;
        }
        let t0 = now_us();
        let r = c.post_json(&format!("/api/v1/runs/{a}/cancel"), &json!({})).await?;
        if r.status != 202 {
            return Err(format!("cancel: {}", r.text()));
        }
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        let seen = loop {
            if let Some(w) = neutrals.lock().ok().and_then(|n| n.iter().copied().find(|w| *w >= t0)) {
                break w;
            }
            if tokio::time::Instant::now() > deadline {
                return Err("the emulator never saw the neutral command after the abort".into());
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        };
        latencies.push((seen - t0) as f64 / 1e3);
        let v = wait_status(&c, a, Duration::from_secs(10), RunStatus::is_final_text).await?;
        if v["status"] != "aborted" {
            return Err(format!("the aborted run ended {}", v["status"]));
        }
    }
    Ok(RealtimeReport {
        duration_s: b.duration_s,
        clients: b.clients,
        jitter_p50_us: get("loop_jitter_p50_us"),
        jitter_p99_us: get("loop_jitter_p99_us"),
        jitter_max_us: get("loop_jitter_max_us"),
        overruns: get("loop_overruns"),
        loop_late,
        probe,
        cyclictest: cyclic,
        frames_min: counts.iter().copied().min().unwrap_or(0),
        frames_max: counts.iter().copied().max().unwrap_or(0),
        abort_latency_ms: latencies,
        abort_runs_skipped: skipped,
        loop_process: if b.agent { "hssv agent" } else { "hssv serve" }.into(),
        verdict: match done["abort_reason"].as_str() {
            Some(why) => format!("aborted: {why}"),
            None => format!(
                "{} / {}",
                done["status"].as_str().unwrap_or("?"),
                done["verdict"].as_str().unwrap_or("?")
            ),
        },
    })
}

/// `hssv bench realtime`: runs [`realtime`] (or, with `runs`, [`trip_rate`]) on its own
/// Tokio runtime and returns the text.
pub(crate) fn realtime_cli(b: &RealtimeBench, as_json: bool) -> Result<String, String> {
    if b.runs > MAX_RUNS {
        return Err(format!("bench realtime: --runs must be at most {MAX_RUNS}, got {}", b.runs));
    }
    if b.runs > 0 && !RUN_S.contains(&b.run_s) {
        return Err(format!(
            "bench realtime: --run-s must be between {} and {} s, got {}",
            RUN_S.start(),
            RUN_S.end(),
            b.run_s
        ));
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start: {e}"))?;
    if b.runs > 0 {
        let r = rt.block_on(trip_rate(b))?;
        return Ok(if as_json { serde_json::to_string_pretty(&r).unwrap_or_default() } else { r.to_text() });
    }
    let r = rt.block_on(realtime(b))?;
    Ok(if as_json { serde_json::to_string_pretty(&r).unwrap_or_default() } else { r.to_text() })
}

/// The limits the short runs fly at: the rig's defaults (`[rig.limits]` left out).
#[derive(Clone, Debug, serde::Serialize)]
pub struct DefaultLimits {
    pub max_late_ms: f64,
    pub max_overruns_in_row: u64,
    pub watchdog_ms: u64,
    pub link_watchdog_ms: u64,
    pub stale_ms: u64,
}

impl DefaultLimits {
    fn of(l: &rig::config::RigLimits) -> Self {
        Self {
            max_late_ms: l.max_late_ms,
            max_overruns_in_row: l.max_overruns_in_row,
            watchdog_ms: l.watchdog_ms,
            link_watchdog_ms: l.link_watchdog_ms,
            stale_ms: l.stale_ms,
        }
    }
}

/// How one short run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Flew its whole timeline (whatever its verdict).
    Flown,
    /// Aborted by a safety trip.
    Tripped,
    /// Ended in an error without flying: refused by the gate or at connect.
    Refused,
    /// Cancelled, interrupted or anything else.
    Other,
}

/// One short run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShortRun {
    pub id: i64,
    pub outcome: Outcome,
    /// The trip's or the refusal's message.
    pub reason: Option<String>,
    /// Step-start lateness against the absolute deadlines, µs (None: the loop never ran).
    pub late_p50_us: Option<f64>,
    pub late_p99_us: Option<f64>,
    pub late_max_us: Option<f64>,
    /// The 1-minute load average before and after the run.
    pub load_before: Option<f64>,
    pub load_after: Option<f64>,
}

/// Step-start lateness over the runs whose loop ran: the median of their p50s, the largest
/// of their p99s and of their maxima, µs.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LatenessOverRuns {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Runs that gave lateness figures.
    pub runs: usize,
}

/// The machine's load over the benchmark: 1-minute load averages read before and after
/// each run, and the CPUs the process may use.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Load {
    pub cpus: usize,
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

/// The trip rate at the default limits.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TripRateReport {
    pub runs: usize,
    pub run_s: f64,
    pub limits: DefaultLimits,
    pub flown: usize,
    pub tripped: usize,
    pub refused: usize,
    pub other: usize,
    /// Tripped runs per run flown or tripped (a refused run never started its timeline).
    pub trip_rate: f64,
    /// Trips by kind (the trip message up to its figures), and refusals likewise.
    pub trips_by_kind: std::collections::BTreeMap<String, usize>,
    pub refusals_by_kind: std::collections::BTreeMap<String, usize>,
    pub lateness: Option<LatenessOverRuns>,
    /// None where `/proc/loadavg` is not readable.
    pub load: Option<Load>,
    pub loop_process: String,
    pub per_run: Vec<ShortRun>,
}

impl TripRateReport {
    /// The report as text: the rate, the kinds, the lateness and the load.
    pub fn to_text(&self) -> String {
        let l = &self.limits;
        let kinds = |m: &std::collections::BTreeMap<String, usize>| {
            m.iter().map(|(k, n)| format!("\n  {n} × {k}")).collect::<String>()
        };
        let late = self.lateness.map_or_else(
            || "step-start lateness: no run's loop ran".to_string(),
            |x| {
                format!(
                    "step-start lateness over {} runs: p50 {:.0} µs (median of the runs'), p99 {:.0} µs, max {:.0} µs (largest of the runs')",
                    x.runs, x.p50_us, x.p99_us, x.max_us
                )
            },
        );
        format!(
            "{} short rig runs of {:.1} s at the default limits (max_late_ms {}, max_overruns_in_row {}, \
             watchdog_ms {}, link_watchdog_ms {}, stale_ms {}), the loop in the `{}` process\n\
             flown {}, tripped {}, refused {}, other {}: trip rate {:.1} % of the runs that started{}\n\
             refusals:{}\n{late}\n\
             {}",
            self.runs,
            self.run_s,
            l.max_late_ms,
            l.max_overruns_in_row,
            l.watchdog_ms,
            l.link_watchdog_ms,
            l.stale_ms,
            self.loop_process,
            self.flown,
            self.tripped,
            self.refused,
            self.other,
            100.0 * self.trip_rate,
            kinds(&self.trips_by_kind),
            if self.refusals_by_kind.is_empty() {
                " none".to_string()
            } else {
                kinds(&self.refusals_by_kind)
            },
            self.load.map_or_else(
                || "load average: not readable".to_string(),
                |x| format!(
                    "load average (1 min) {:.2}–{:.2}, mean {:.2}, on {} CPUs",
                    x.min, x.max, x.mean, x.cpus
                )
            ),
        )
    }
}

/// A trip's or refusal's kind: its message up to the colon before its figures ("loop
/// deadline", "transducer watchdog"), or its words up to the first figure; a leading "rig:"
/// or "refused:" says nothing of the kind and is passed over.
pub fn reason_kind(reason: &str) -> String {
    let mut reason = reason.trim();
    while let Some(rest) = ["rig:", "refused:", "gate:"].iter().find_map(|p| reason.strip_prefix(p)) {
        reason = rest.trim_start();
    }
    let head = match reason.split_once(':') {
        Some((head, _)) if head.len() <= 40 => head.to_string(),
        _ => reason
            .split_whitespace()
            .take_while(|w| !w.chars().any(|c| c.is_ascii_digit()))
            .take(6)
            .collect::<Vec<_>>()
            .join(" "),
    };
    if head.is_empty() { "other".into() } else { head }
}

/// The 1-minute load average (None where `/proc/loadavg` is not readable).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .filter(|v: &f64| v.is_finite())
}

/// A short rig plan of `run_s` s: the gust on at 0.5 s, a pitch step at 1 s, held to the end.
fn short_scenario(run_s: f64) -> String {
    format!(
        "backend(\"rig\"); record_rate(200.0); settle(0.5); gust_on(0.5, deg(1.0)); hold(0.5);\n\
         pitch_to(deg(2.0)); hold({});",
        run_s - 1.0
    )
}

/// Flies `b.runs` short rig runs one after another against a spawned emulator at the rig's
/// default limits (the server's `[rig]` names no limits) and reports how they ended.
pub async fn trip_rate(b: &RealtimeBench) -> Result<TripRateReport, String> {
    let per_run_s = b.run_s + 60.0;
    let emu = start_emulator(&b.exe, b.runs as f64 * per_run_s + 60.0)?;
    let (_srv, url) = start_server(b, &emu)?;
    let c = Client::new(&url)?;
    let _agent = if b.agent { Some(start_agent(b, &url, &c).await?) } else { None };
    let source = short_scenario(b.run_s);
    let mut per_run = Vec::with_capacity(b.runs);
    for k in 0..b.runs {
        let load_before = load_average();
        let id = submit(&c, &format!("bench-trips-{k}"), &source).await?;
        let v = wait_status(&c, id, Duration::from_secs_f64(per_run_s), RunStatus::is_final_text).await?;
        let status = v["status"].as_str().unwrap_or_default();
        let verdict = v["verdict"].as_str().and_then(api::Verdict::parse);
        let (outcome, reason) = match RunStatus::parse(status) {
            Some(RunStatus::Aborted) => (Outcome::Tripped, v["abort_reason"].as_str().map(str::to_string)),
            Some(RunStatus::Done) if verdict == Some(api::Verdict::Error) => {
                (Outcome::Refused, v["error"].as_str().map(str::to_string))
            }
            Some(RunStatus::Done) => (Outcome::Flown, None),
            _ => (Outcome::Other, Some(format!("{status}: {}", v["error"]))),
        };
        let m = &v["metrics"];
        let get = |k: &str| m[k].as_f64().filter(|x| x.is_finite());
        per_run.push(ShortRun {
            id,
            outcome,
            reason,
            late_p50_us: get("loop_late_p50_us"),
            late_p99_us: get("loop_late_p99_us"),
            late_max_us: get("loop_late_max_us"),
            load_before,
            load_after: load_average(),
        });
    }
    Ok(summarise(b, DefaultLimits::of(&rig::config::RigLimits::default()), per_run))
}

/// The counts, kinds, lateness and load of the short runs.
fn summarise(b: &RealtimeBench, limits: DefaultLimits, per_run: Vec<ShortRun>) -> TripRateReport {
    let count = |o: Outcome| per_run.iter().filter(|r| r.outcome == o).count();
    let (flown, tripped, refused) = (count(Outcome::Flown), count(Outcome::Tripped), count(Outcome::Refused));
    let kinds = |o: Outcome| {
        let mut m = std::collections::BTreeMap::new();
        for r in per_run.iter().filter(|r| r.outcome == o) {
            *m.entry(r.reason.as_deref().map_or_else(|| "other".into(), reason_kind)).or_insert(0) += 1;
        }
        m
    };
    let late: Vec<(f64, f64, f64)> =
        per_run.iter().filter_map(|r| Some((r.late_p50_us?, r.late_p99_us?, r.late_max_us?))).collect();
    let lateness = (!late.is_empty()).then(|| {
        let mut p50: Vec<f64> = late.iter().map(|l| l.0).collect();
        p50.sort_by(f64::total_cmp);
        LatenessOverRuns {
            p50_us: p50[p50.len() / 2],
            p99_us: late.iter().map(|l| l.1).fold(0.0, f64::max),
            max_us: late.iter().map(|l| l.2).fold(0.0, f64::max),
            runs: late.len(),
        }
    });
    let loads: Vec<f64> = per_run.iter().flat_map(|r| [r.load_before, r.load_after]).flatten().collect();
    let load = (!loads.is_empty()).then(|| Load {
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        min: loads.iter().copied().fold(f64::INFINITY, f64::min),
        mean: loads.iter().sum::<f64>() / loads.len() as f64,
        max: loads.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    });
    TripRateReport {
        runs: per_run.len(),
        run_s: b.run_s,
        limits,
        flown,
        tripped,
        refused,
        other: count(Outcome::Other),
        trip_rate: tripped as f64 / (flown + tripped).max(1) as f64,
        trips_by_kind: kinds(Outcome::Tripped),
        refusals_by_kind: kinds(Outcome::Refused),
        lateness,
        load,
        loop_process: if b.agent { "hssv agent" } else { "hssv serve" }.into(),
        per_run,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(outcome: Outcome, reason: Option<&str>, late: Option<(f64, f64, f64)>) -> ShortRun {
        ShortRun {
            id: 1,
            outcome,
            reason: reason.map(str::to_string),
            late_p50_us: late.map(|l| l.0),
            late_p99_us: late.map(|l| l.1),
            late_max_us: late.map(|l| l.2),
            load_before: Some(2.0),
            load_after: Some(4.0),
        }
    }

    #[test]
    fn a_reasons_kind_is_its_message_without_the_figures() {
        let kind = |t: &str| reason_kind(t);
        assert_eq!(
            kind(
                "loop deadline: a step started 20.6 ms after its deadline (limit 20 ms), 0 overruns in a row (limit 50) (at 1.2 s; …)"
            ),
            "loop deadline"
        );
        assert_eq!(kind("transducer watchdog: no sample for 57.1 ms (limit 50 ms)"), "transducer watchdog");
        assert_eq!(kind("transducer status 0x00000002 (not healthy)"), "transducer status");
        assert_eq!(kind("cavitator command 9.00° beyond the rig limit ±8.00°"), "cavitator command");
        assert_eq!(kind("42"), "other");
    }

    #[test]
    fn the_short_runs_counts_kinds_and_lateness_add_up() {
        let b = RealtimeBench {
            exe: PathBuf::new(),
            duration_s: 0.0,
            clients: 0,
            aborts: 0,
            dir: PathBuf::new(),
            agent: false,
            runs: 5,
            run_s: 3.0,
        };
        let runs = vec![
            run(Outcome::Flown, None, Some((1.0, 20.0, 300.0))),
            run(
                Outcome::Tripped,
                Some("loop deadline: a step started 32.8 ms late"),
                Some((3.0, 900.0, 32800.0)),
            ),
            run(
                Outcome::Tripped,
                Some("loop deadline: a step started 20.6 ms late"),
                Some((2.0, 50.0, 20600.0)),
            ),
            run(Outcome::Refused, Some("rig: refused: the delay probe measured 57.0 ms; the margins"), None),
            run(Outcome::Other, Some("cancelled: x"), None),
        ];
        let r = summarise(&b, DefaultLimits::of(&rig::config::RigLimits::default()), runs);
        assert_eq!((r.runs, r.flown, r.tripped, r.refused, r.other), (5, 1, 2, 1, 1));
        assert_eq!(r.trips_by_kind.get("loop deadline"), Some(&2));
        assert_eq!(r.refusals_by_kind.get("the delay probe measured"), Some(&1), "{:?}", r.refusals_by_kind);
        assert!((r.trip_rate - 2.0 / 3.0).abs() < 1e-12, "refused runs never started: {}", r.trip_rate);
        let l = r.lateness.unwrap();
        assert_eq!((l.p50_us, l.p99_us, l.max_us, l.runs), (2.0, 900.0, 32800.0, 3));
        let load = r.load.unwrap();
        assert_eq!((load.min, load.mean, load.max), (2.0, 3.0, 4.0));
        let text = r.to_text();
        assert!(text.contains("trip rate 66.7 %") && text.contains("2 × loop deadline"), "{text}");
    }
}
