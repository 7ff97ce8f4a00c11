//! `/metrics` in the Prometheus text format, written by hand: counters the queue, the
//! listener and the agents' coordinator bump as they work (process-wide: one server a
//! process), the live fan-out's own counters (`live::Counters`, read from the hub), and
//! gauges read when scraped (queue depth, runs by status and verdict from the store).
//! Also `hssv_build_info` (version and git commit) and the standard process metrics (CPU
//! seconds, resident memory, open and maximum file descriptors, start time) read from `/proc`.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

/// Upper bounds of the run-duration histogram's buckets, s (wall-clock, start to stored).
pub const DURATION_BUCKETS_S: [f64; 11] = [0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0];

/// Loop periods that missed their deadline, summed over finished real-time runs.
pub static LOOP_OVERRUNS: AtomicU64 = AtomicU64::new(0);
/// Requests refused by the per-token rate limit.
pub static RATE_LIMITED: AtomicU64 = AtomicU64::new(0);
/// Connections refused because their address held `limits.connections_per_ip` already.
pub static CONNECTIONS_REFUSED: AtomicU64 = AtomicU64::new(0);

struct Histogram {
    /// The run's backend (`sim`, `nonlinear`, `rig`): 0.1 s simulations and 60 s rig runs apart.
    backend: String,
    counts: [u64; DURATION_BUCKETS_S.len()],
    count: u64,
    sum: f64,
}

/// One histogram per backend seen, in the order first seen.
static DURATIONS: Mutex<Vec<Histogram>> = Mutex::new(Vec::new());

/// The histogram of `backend`, made at zero when new.
fn histogram<'a>(all: &'a mut Vec<Histogram>, backend: &str) -> &'a mut Histogram {
    let i = match all.iter().position(|h| h.backend == backend) {
        Some(i) => i,
        None => {
            all.push(Histogram {
                backend: backend.to_string(),
                counts: [0; DURATION_BUCKETS_S.len()],
                count: 0,
                sum: 0.0,
            });
            all.len() - 1
        }
    };
    &mut all[i]
}

/// Notes a finished run: its backend, its wall-clock duration and its loop's overruns.
pub fn run_finished(backend: &str, duration_s: f64, overruns: Option<f64>) {
    if duration_s.is_finite() && duration_s >= 0.0 {
        let mut all = DURATIONS.lock().unwrap_or_else(PoisonError::into_inner);
        let h = histogram(&mut all, backend);
        for (i, le) in DURATION_BUCKETS_S.iter().enumerate() {
            if duration_s <= *le {
                h.counts[i] += 1;
            }
        }
        h.count += 1;
        h.sum += duration_s;
    }
    if let Some(n) = overruns.filter(|n| n.is_finite() && *n > 0.0) {
        LOOP_OVERRUNS.fetch_add(n as u64, Ordering::Relaxed);
    }
}

/// What is read at scrape time.
pub struct Gauges {
    pub queued: usize,
    pub running: usize,
    pub sim_slots: usize,
    /// (status, verdict, count) of every stored run.
    pub runs: Vec<(String, Option<String>, i64)>,
    /// (state, count) of the stored controller versions.
    pub controllers: Vec<(String, i64)>,
    /// The live fan-out's connections and dropped frames.
    pub live: live::Counts,
    /// Agents' long polls waiting now.
    pub agents: agents::Polls,
}

fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
}

/// The exposition text (format 0.0.4).
pub fn render(g: &Gauges) -> String {
    let mut out = String::new();
    family(&mut out, "hssv_queue_depth", "gauge", "Runs queued and not started.");
    let _ = writeln!(out, "hssv_queue_depth {}", g.queued);
    family(&mut out, "hssv_runs_running", "gauge", "Runs running now.");
    let _ = writeln!(out, "hssv_runs_running {}", g.running);
    family(&mut out, "hssv_sim_slots", "gauge", "Simulated runs that may run at once.");
    let _ = writeln!(out, "hssv_sim_slots {}", g.sim_slots);
    family(&mut out, "hssv_runs", "gauge", "Stored runs by status and verdict.");
    for (status, verdict, n) in &g.runs {
        let verdict = verdict.as_deref().unwrap_or("none");
        let _ = writeln!(out, "hssv_runs{{status=\"{}\",verdict=\"{}\"}} {n}", label(status), label(verdict));
    }
    family(
        &mut out,
        "hssv_controller_versions",
        "gauge",
        "Stored controller versions by promotion state (failed_verification: refused on the rig until verified again).",
    );
    for state in crate::promotion::STATES {
        let n = g.controllers.iter().find(|(s, _)| s == state).map_or(0, |(_, n)| *n);
        let _ = writeln!(out, "hssv_controller_versions{{state=\"{state}\"}} {n}");
    }
    family(
        &mut out,
        "hssv_run_duration_seconds",
        "histogram",
        "Wall-clock time of finished runs, by backend.",
    );
    let mut all = DURATIONS.lock().unwrap_or_else(PoisonError::into_inner);
    // Every backend's histogram exists (at zero) before its first run.
    for b in plan::Backend::NAMES {
        histogram(&mut all, b);
    }
    for h in all.iter() {
        let b = label(&h.backend);
        for (le, n) in DURATION_BUCKETS_S.iter().zip(h.counts) {
            let _ = writeln!(out, "hssv_run_duration_seconds_bucket{{backend=\"{b}\",le=\"{le}\"}} {n}");
        }
        let _ = writeln!(out, "hssv_run_duration_seconds_bucket{{backend=\"{b}\",le=\"+Inf\"}} {}", h.count);
        let _ = writeln!(out, "hssv_run_duration_seconds_sum{{backend=\"{b}\"}} {}", h.sum);
        let _ = writeln!(out, "hssv_run_duration_seconds_count{{backend=\"{b}\"}} {}", h.count);
    }
    drop(all);
    let counters = [
        (
            "hssv_loop_overruns_total",
            "Loop periods that missed their deadline (real-time runs).",
            &LOOP_OVERRUNS,
        ),
        ("hssv_rate_limited_requests_total", "Requests refused by the per-token rate limit.", &RATE_LIMITED),
        (
            "hssv_connections_refused_total",
            "Connections refused: their address held limits.connections_per_ip already.",
            &CONNECTIONS_REFUSED,
        ),
    ];
    for (name, help, c) in counters {
        family(&mut out, name, "counter", help);
        let _ = writeln!(out, "{name} {}", c.load(Ordering::Relaxed));
    }
    family(
        &mut out,
        "hssv_telemetry_dropped_frames_total",
        "counter",
        "Live telemetry frames dropped: by the loop (its live channel full) or for a slow client, by stream and channel.",
    );
    let live = &g.live;
    let _ =
        writeln!(out, "hssv_telemetry_dropped_frames_total{{stream=\"loop\"}} {}", live.loop_dropped_frames);
    let _ = writeln!(out, "hssv_telemetry_dropped_frames_total{{stream=\"live\"}} {}", live.dropped_frames);
    for (channel, n) in ["sample", "prediction", "events", "unknown"].iter().zip(live.foxglove_dropped_frames)
    {
        let _ = writeln!(
            out,
            "hssv_telemetry_dropped_frames_total{{stream=\"foxglove\",channel=\"{channel}\"}} {n}"
        );
    }
    family(&mut out, "hssv_ws_clients", "gauge", "Live WebSocket connections open.");
    let _ = writeln!(out, "hssv_ws_clients {}", live.ws_clients);
    family(&mut out, "hssv_agent_claims_waiting", "gauge", "Agents' claims waiting for work now.");
    let _ = writeln!(out, "hssv_agent_claims_waiting {}", g.agents.claims);
    family(&mut out, "hssv_agent_controls_waiting", "gauge", "Agents' control long polls waiting now.");
    let _ = writeln!(out, "hssv_agent_controls_waiting {}", g.agents.controls);
    family(&mut out, "hssv_build_info", "gauge", "The hssv build: version and git commit (always 1).");
    let _ = writeln!(
        out,
        "hssv_build_info{{version=\"{}\",commit=\"{}\"}} 1",
        label(model::provenance::VERSION),
        label(chart::GIT_COMMIT)
    );
    process(&mut out);
    out
}

/// The standard process metrics of this process, from `/proc/self` (omitted where unreadable).
fn process(out: &mut String) {
    // Linux reports process times in /proc in USER_HZ: 100 per second, its ABI on every
    // architecture this server builds for.
    const TICKS_PER_S: f64 = 100.0;
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which may hold spaces) in parentheses; field 3 is index 0.
    let fields: Vec<&str> = stat.rsplit_once(')').map_or(Vec::new(), |(_, r)| r.split_whitespace().collect());
    let field = |n: usize| fields.get(n - 3).and_then(|v| v.parse::<f64>().ok());
    if let (Some(utime), Some(stime)) = (field(14), field(15)) {
        family(
            out,
            "process_cpu_seconds_total",
            "counter",
            "Total user and system CPU time spent in seconds.",
        );
        let _ = writeln!(out, "process_cpu_seconds_total {}", (utime + stime) / TICKS_PER_S);
    }
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let rss_kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok());
    if let Some(kib) = rss_kib {
        family(out, "process_resident_memory_bytes", "gauge", "Resident memory size in bytes.");
        let _ = writeln!(out, "process_resident_memory_bytes {}", kib * 1024.0);
    }
    if let Some(vsize) = field(23) {
        family(out, "process_virtual_memory_bytes", "gauge", "Virtual memory size in bytes.");
        let _ = writeln!(out, "process_virtual_memory_bytes {vsize}");
    }
    if let Ok(dir) = std::fs::read_dir("/proc/self/fd") {
        family(out, "process_open_fds", "gauge", "Number of open file descriptors.");
        let _ = writeln!(out, "process_open_fds {}", dir.count());
    }
    let limits = std::fs::read_to_string("/proc/self/limits").unwrap_or_default();
    let max = limits
        .lines()
        .find(|l| l.starts_with("Max open files"))
        .and_then(|l| l.split_whitespace().nth(3))
        .and_then(|v| v.parse::<f64>().ok());
    if let Some(max) = max {
        family(out, "process_max_fds", "gauge", "Maximum number of open file descriptors.");
        let _ = writeln!(out, "process_max_fds {max}");
    }
    let boot = std::fs::read_to_string("/proc/stat")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("btime ").and_then(|v| v.trim().parse::<f64>().ok()));
    if let (Some(start), Some(boot)) = (field(22), boot) {
        family(
            out,
            "process_start_time_seconds",
            "gauge",
            "Start time of the process since unix epoch in seconds.",
        );
        let _ = writeln!(out, "process_start_time_seconds {}", boot + start / TICKS_PER_S);
    }
}

/// A label value with `\`, `"` and newlines escaped.
fn label(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_is_cumulative_and_labels_are_escaped() {
        run_finished("sim", 0.3, Some(2.0));
        let text = render(&Gauges {
            queued: 1,
            running: 0,
            sim_slots: 2,
            runs: vec![("do\"ne".into(), None, 3)],
            controllers: vec![("failed_verification".into(), 2)],
            live: live::Counts { ws_clients: 3, foxglove_dropped_frames: [0, 0, 5, 0], ..Default::default() },
            agents: agents::Polls { claims: 2, controls: 1 },
        });
        assert!(text.contains("hssv_ws_clients 3\n"), "{text}");
        assert!(text.contains("hssv_agent_claims_waiting 2\n"), "{text}");
        assert!(text.contains("hssv_agent_controls_waiting 1\n"), "{text}");
        assert!(text.contains("{stream=\"foxglove\",channel=\"events\"} 5\n"), "{text}");
        assert!(text.contains("hssv_controller_versions{state=\"failed_verification\"} 2"), "{text}");
        assert!(text.contains("hssv_controller_versions{state=\"approved\"} 0"), "{text}");
        assert!(text.contains("hssv_runs{status=\"do\\\"ne\",verdict=\"none\"} 3"), "{text}");
        let bucket = |le: &str| -> u64 {
            let key = format!("hssv_run_duration_seconds_bucket{{backend=\"sim\",le=\"{le}\"}} ");
            text.lines().find_map(|l| l.strip_prefix(key.as_str())).unwrap().parse().unwrap()
        };
        assert!(bucket("0.25") < bucket("0.5") && bucket("0.5") <= bucket("+Inf"), "{text}");
        assert!(LOOP_OVERRUNS.load(Ordering::Relaxed) >= 2);
        assert!(text.contains("hssv_build_info{version=\""), "{text}");
        // CPU seconds count in clock ticks: a young test process may not have used one yet.
        for (name, least) in [
            ("process_cpu_seconds_total ", 0.0),
            ("process_resident_memory_bytes ", 1e6),
            ("process_open_fds ", 1.0),
            ("process_start_time_seconds ", 1e9),
        ] {
            let v: f64 = text
                .lines()
                .find_map(|l| l.strip_prefix(name))
                .unwrap_or_else(|| panic!("{name}: {text}"))
                .parse()
                .unwrap();
            assert!(v >= least, "{name}{v}");
        }
    }
}
