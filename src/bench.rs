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
}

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

/// `hssv bench realtime`: runs [`realtime`] on its own Tokio runtime and returns the text.
pub fn realtime_cli(b: &RealtimeBench, as_json: bool) -> Result<String, String> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start: {e}"))?;
    let r = rt.block_on(realtime(b))?;
    Ok(if as_json { serde_json::to_string_pretty(&r).unwrap_or_default() } else { r.to_text() })
}
