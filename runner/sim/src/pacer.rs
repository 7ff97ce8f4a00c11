//! Real-time pacing of the loop against absolute deadlines (design decision 6 (ARCHITECTURE.md)): step k
//! starts at start + k·h on CLOCK_MONOTONIC, never drifting. The pacer sleeps with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to a short spin before the deadline,
//! then spins. It measures two statistics, kept apart because they answer different
//! questions: the lateness of each step's start against its absolute deadline (what the
//! platform probe and cyclictest report) and the period jitter |period − h|. Both go
//! into preallocated histograms so the loop never allocates.
//!
//! The catch-up policy (docs/rig-protocol.md §4): a late step is never skipped (the
//! integration covers every h of real time), the steps behind run back to back, and a
//! step that starts a whole period or more late is an overrun; the loop sends no command
//! from such a step, only the current one once it is back on time.

use std::time::Duration;

/// How long before a deadline the pacer stops sleeping and spins, ns (the kernel wakes late).
const SPIN_NS: u64 = 50_000;
/// Upper bounds of the coarse lateness histogram kept with each run, µs (the last is open).
pub const LATE_BUCKETS_US: [u64; 11] = [10, 20, 50, 100, 200, 500, 1_000, 2_000, 5_000, 10_000, 20_000];

/// Loop timing of a paced run (stored as `loop_late_p99_us`, `loop_jitter_p99_us`, `loop_overruns`, …).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopTiming {
    /// Step start minus its absolute deadline, µs.
    pub late_p50_us: f64,
    pub late_p99_us: f64,
    pub late_p999_us: f64,
    pub late_max_us: f64,
    /// Steps whose lateness was at most `LATE_BUCKETS_US[i]` (and above the bucket before);
    /// the last entry counts the rest.
    pub late_hist: [u64; LATE_BUCKETS_US.len() + 1],
    /// |time between two step starts − h|, µs.
    pub jitter_p50_us: f64,
    pub jitter_p99_us: f64,
    pub jitter_max_us: f64,
    /// Steps that started a whole period or more after their deadline.
    pub overruns: u64,
    /// The longest run of consecutive overruns.
    pub overruns_in_row_max: u64,
    pub steps: u64,
}

/// How the step just started stands against its deadline.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStart {
    /// Start minus deadline, s (0 when on time).
    pub late_s: f64,
    /// A whole period or more late: a catch-up step (an overrun).
    pub behind: bool,
    /// Consecutive overruns up to and including this step.
    pub overruns_in_row: u64,
}

/// Now on CLOCK_MONOTONIC, ns (the clock `Instant` uses on Linux).
#[inline]
pub fn mono_ns() -> u64 {
    os::now_ns()
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute; no drift, no spin).
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    os::sleep_until_ns(deadline_ns)
}

/// Fine buckets of 1 µs up to this, µs; beyond, 100 µs buckets up to `HIST_MAX_US`.
const FINE_US: usize = 2_000;
/// Histogram range, µs; larger values land in the last bucket.
const HIST_MAX_US: usize = 1_000_000;
const COARSE_STEP_US: usize = 100;
const BUCKETS: usize = FINE_US + (HIST_MAX_US - FINE_US) / COARSE_STEP_US + 1;

/// A histogram of µs values: 1 µs buckets to 2 ms, 100 µs buckets to 1 s (about 12 000
/// buckets, so reading percentiles once a second costs some µs on the loop's thread);
/// larger values count in the last bucket (the maximum is kept exactly).
pub struct Hist {
    counts: Vec<u32>,
    coarse: [u64; LATE_BUCKETS_US.len() + 1],
    n: u64,
    max_us: f64,
}

impl Default for Hist {
    fn default() -> Self {
        Self::new()
    }
}

impl Hist {
    /// An empty histogram (allocates once).
    pub fn new() -> Self {
        Self { counts: vec![0; BUCKETS], coarse: [0; LATE_BUCKETS_US.len() + 1], n: 0, max_us: 0.0 }
    }

    /// Counts one value, µs. Never allocates.
    #[inline]
    pub fn add(&mut self, us: f64) {
        let u = us.max(0.0) as usize;
        let i = if u < FINE_US { u } else { (FINE_US + (u - FINE_US) / COARSE_STEP_US).min(BUCKETS - 1) };
        self.counts[i] += 1;
        let c = LATE_BUCKETS_US.iter().position(|&b| u as u64 <= b).unwrap_or(LATE_BUCKETS_US.len());
        self.coarse[c] += 1;
        self.n += 1;
        self.max_us = self.max_us.max(us);
    }

    /// The `p`-quantile (0–1), µs (0 when empty).
    pub fn pct(&self, p: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let want = (p * self.n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += u64::from(c);
            if seen >= want {
                let us = if i < FINE_US { i } else { FINE_US + (i - FINE_US) * COARSE_STEP_US };
                return us as f64;
            }
        }
        HIST_MAX_US as f64
    }
}

/// Waits for each step's deadline and measures how well it was kept.
pub struct Pacer {
    period_ns: u64,
    start_ns: Option<u64>,
    last_ns: Option<u64>,
    late: Hist,
    jitter: Hist,
    overruns: u64,
    in_row: u64,
    in_row_max: u64,
    steps: u64,
}

impl Pacer {
    /// A pacer for loop step `step_s` seconds.
    pub fn new(step_s: f64) -> Self {
        Self {
            period_ns: Duration::from_secs_f64(step_s).as_nanos() as u64,
            start_ns: None,
            last_ns: None,
            late: Hist::new(),
            jitter: Hist::new(),
            overruns: 0,
            in_row: 0,
            in_row_max: 0,
            steps: 0,
        }
    }

    /// Blocks until the deadline of step `k` (the first call starts the clock) and says
    /// how late the step starts.
    #[inline]
    pub fn wait(&mut self, k: u64) -> StepStart {
        let start = *self.start_ns.get_or_insert_with(mono_ns);
        let deadline = start + self.period_ns * k;
        let now = mono_ns();
        if deadline > now + SPIN_NS {
            sleep_until_ns(deadline - SPIN_NS);
        }
        let mut now = mono_ns();
        while now < deadline {
            std::hint::spin_loop();
            now = mono_ns();
        }
        let late_ns = now - deadline;
        let behind = late_ns >= self.period_ns;
        if behind {
            self.overruns += 1;
            self.in_row += 1;
            self.in_row_max = self.in_row_max.max(self.in_row);
        } else {
            self.in_row = 0;
        }
        self.late.add(late_ns as f64 * 1e-3);
        if let Some(last) = self.last_ns {
            self.jitter.add((now.saturating_sub(last) as f64 - self.period_ns as f64).abs() * 1e-3);
        }
        self.last_ns = Some(now);
        self.steps += 1;
        StepStart { late_s: late_ns as f64 * 1e-9, behind, overruns_in_row: self.in_row }
    }

    /// The timing so far (walks the histograms: call it off the hot path, about once a second).
    pub fn timing(&self) -> LoopTiming {
        LoopTiming {
            late_p50_us: self.late.pct(0.50),
            late_p99_us: self.late.pct(0.99),
            late_p999_us: self.late.pct(0.999),
            late_max_us: self.late.max_us,
            late_hist: self.late.coarse,
            jitter_p50_us: self.jitter.pct(0.50),
            jitter_p99_us: self.jitter.pct(0.99),
            jitter_max_us: self.jitter.max_us,
            overruns: self.overruns,
            overruns_in_row_max: self.in_row_max,
            steps: self.steps,
        }
    }
}

/// The transducer's zero before and after a rig run, each the mean untared force over the
/// tare window with the surfaces neutral and the gust off (docs/rig-protocol.md §7): a zero
/// that moved during the run biased every force the loop used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TareDrift {
    /// The mean force before the run (the tare) and after it, N, body axes.
    pub before_n: [f64; 3],
    pub after_n: [f64; 3],
    /// |after − before|, N.
    pub drift_n: f64,
    /// The largest drift allowed (`[rig.limits] max_tare_drift_n`), N.
    pub limit_n: f64,
}

impl TareDrift {
    pub fn new(before_n: [f64; 3], after_n: [f64; 3], limit_n: f64) -> Self {
        let drift_n = (0..3).map(|i| (after_n[i] - before_n[i]).powi(2)).sum::<f64>().sqrt();
        Self { before_n, after_n, drift_n, limit_n }
    }

    /// Whether the zero moved more than allowed (a reading that is not a number counts as moved).
    pub fn beyond(&self) -> bool {
        self.drift_n.is_nan() || self.drift_n > self.limit_n
    }
}

impl std::fmt::Display for TareDrift {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = |x: [f64; 3]| format!("({:.2}, {:.2}, {:.2})", x[0], x[1], x[2]);
        write!(
            f,
            "tare drift {:.2} N {} the {} N allowed (rig.limits.max_tare_drift_n): mean force before the run {} N, after it {} N, surfaces neutral and gust off",
            self.drift_n,
            if self.beyond() { "beyond" } else { "within" },
            self.limit_n,
            v(self.before_n),
            v(self.after_n)
        )
    }
}

/// How old the rig's data was while the loop flew (docs/rig-protocol.md §3): the age of
/// the transducer record each step used, and the link's round trip from STATUS echoes, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TransportTiming {
    pub sample_age_p50_ms: f64,
    pub sample_age_p99_ms: f64,
    pub sample_age_max_ms: f64,
    pub link_rtt_p50_ms: f64,
    pub link_rtt_p99_ms: f64,
    pub link_rtt_max_ms: f64,
    /// Datagrams from another address or port than the rig's, both channels (dropped).
    pub foreign_datagrams: f64,
}

impl TransportTiming {
    /// From histograms of the sample age and the round trip (µs).
    pub fn of(age: &Hist, rtt: &Hist) -> Self {
        Self {
            sample_age_p50_ms: age.pct(0.5) * 1e-3,
            sample_age_p99_ms: age.pct(0.99) * 1e-3,
            sample_age_max_ms: age.max_us * 1e-3,
            link_rtt_p50_ms: rtt.pct(0.5) * 1e-3,
            link_rtt_p99_ms: rtt.pct(0.99) * 1e-3,
            link_rtt_max_ms: rtt.max_us * 1e-3,
            foreign_datagrams: 0.0,
        }
    }

    /// With the count of datagrams dropped for their source.
    pub fn with_foreign(self, count: u64) -> Self {
        Self { foreign_datagrams: count as f64, ..self }
    }

    /// The run's metrics `rig_sample_age_…_ms`, `rig_link_rtt_…_ms`.
    pub fn metrics(&self) -> Vec<(String, f64)> {
        vec![
            ("rig_sample_age_p50_ms".into(), self.sample_age_p50_ms),
            ("rig_sample_age_p99_ms".into(), self.sample_age_p99_ms),
            ("rig_sample_age_max_ms".into(), self.sample_age_max_ms),
            ("rig_link_rtt_p50_ms".into(), self.link_rtt_p50_ms),
            ("rig_link_rtt_p99_ms".into(), self.link_rtt_p99_ms),
            ("rig_link_rtt_max_ms".into(), self.link_rtt_max_ms),
            ("rig_foreign_datagrams".into(), self.foreign_datagrams),
        ]
    }
}

impl std::fmt::Display for TransportTiming {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "transport: transducer sample age p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; \
             link round trip p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; \
             {} datagrams from foreign sources dropped",
            self.sample_age_p50_ms,
            self.sample_age_p99_ms,
            self.sample_age_max_ms,
            self.link_rtt_p50_ms,
            self.link_rtt_p99_ms,
            self.link_rtt_max_ms,
            self.foreign_datagrams
        )
    }
}

/// The platform's own limit, as `hssv bench realtime` measures it beside the loop: a bare
/// absolute-deadline sleep loop (`clock_nanosleep` to each deadline, no spin, no work) on
/// the calling thread for `duration_s`, every `step_s`; the wake-up lateness of each step,
/// the same statistic as the loop's `late_*` and cyclictest's latency. Run it on a thread
/// made real-time like the loop's (same CPU, same priority).
pub fn probe(step_s: f64, duration_s: f64) -> LoopTiming {
    let period = Duration::from_secs_f64(step_s).as_nanos() as u64;
    let n = (duration_s / step_s).round().max(1.0) as u64;
    let mut late = Hist::new();
    let (mut overruns, mut in_row, mut in_row_max) = (0, 0, 0);
    let start = mono_ns() + period;
    for k in 0..n {
        let deadline = start + k * period;
        sleep_until_ns(deadline);
        let l = mono_ns().saturating_sub(deadline);
        late.add(l as f64 * 1e-3);
        if l >= period {
            overruns += 1;
            in_row += 1;
            in_row_max = in_row_max.max(in_row);
        } else {
            in_row = 0;
        }
    }
    LoopTiming {
        late_p50_us: late.pct(0.5),
        late_p99_us: late.pct(0.99),
        late_p999_us: late.pct(0.999),
        late_max_us: late.max_us,
        late_hist: late.coarse,
        overruns,
        overruns_in_row_max: in_row_max,
        steps: n,
        ..LoopTiming::default()
    }
}

impl LoopTiming {
    /// The run's metrics: name and value (µs, counts).
    pub fn metrics(&self) -> Vec<(String, f64)> {
        let mut m = vec![
            ("loop_late_p50_us".to_string(), self.late_p50_us),
            ("loop_late_p99_us".into(), self.late_p99_us),
            ("loop_late_p999_us".into(), self.late_p999_us),
            ("loop_late_max_us".into(), self.late_max_us),
            ("loop_jitter_p50_us".into(), self.jitter_p50_us),
            ("loop_jitter_p99_us".into(), self.jitter_p99_us),
            ("loop_jitter_max_us".into(), self.jitter_max_us),
            ("loop_overruns".into(), self.overruns as f64),
            ("loop_overruns_in_row_max".into(), self.overruns_in_row_max as f64),
        ];
        for (i, n) in self.late_hist.iter().enumerate() {
            let name = match LATE_BUCKETS_US.get(i) {
                Some(b) => format!("loop_late_hist_le_{b}us"),
                None => format!("loop_late_hist_gt_{}us", LATE_BUCKETS_US[LATE_BUCKETS_US.len() - 1]),
            };
            m.push((name, *n as f64));
        }
        m
    }
}

#[cfg(target_os = "linux")]
mod os {
    #[inline]
    pub(super) fn now_ns() -> u64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `ts` is a valid timespec the call writes.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }

    #[inline]
    pub(super) fn sleep_until_ns(deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        // Bounded: an absolute sleep resumed after a signal still ends at the deadline.
        for _ in 0..1000 {
            // SAFETY: `ts` lives across the call; no remainder is asked for (absolute time).
            let rc = unsafe {
                libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut())
            };
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod os {
    use std::sync::OnceLock;
    use std::time::{Duration, Instant};

    static EPOCH: OnceLock<Instant> = OnceLock::new();

    pub(super) fn now_ns() -> u64 {
        EPOCH.get_or_init(Instant::now).elapsed().as_nanos() as u64
    }

    pub(super) fn sleep_until_ns(deadline_ns: u64) {
        let now = now_ns();
        if deadline_ns > now {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_loop_timing_metric_is_in_the_metric_catalogue() {
        for (name, _) in LoopTiming::default().metrics() {
            let info =
                plan::metric_info(&name).unwrap_or_else(|| panic!("{name} is not in plan::METRIC_NAMES"));
            assert!(name.ends_with("_us") || info.unit == "count", "{name}: {}", info.unit);
        }
    }
    use std::time::Instant;

    #[test]
    fn a_paced_loop_takes_its_real_time_and_counts_its_steps() {
        let mut p = Pacer::new(0.002);
        let t0 = Instant::now();
        for k in 0..=50 {
            p.wait(k);
        }
        // 50 periods of 2 ms cannot pass in less than 100 ms of wall time.
        assert!(t0.elapsed() >= Duration::from_millis(100));
        let t = p.timing();
        assert_eq!(t.steps, 51);
        assert_eq!(t.late_hist.iter().sum::<u64>(), 51);
        assert!(t.jitter_p50_us <= t.jitter_p99_us && t.jitter_p99_us <= t.jitter_max_us.ceil());
        assert!(t.late_p50_us <= t.late_p99_us && t.late_p99_us <= t.late_p999_us);
    }

    #[test]
    fn the_probe_measures_wake_up_lateness_of_each_step() {
        let t = probe(0.001, 0.05);
        assert_eq!(t.steps, 50);
        assert_eq!(t.late_hist.iter().sum::<u64>(), 50);
        assert!(t.late_p50_us <= t.late_p99_us && t.late_p99_us <= t.late_max_us.ceil(), "{t:?}");
    }

    #[test]
    fn a_stall_is_one_late_start_then_catch_up_overruns_counted_in_a_row() {
        let mut p = Pacer::new(0.001);
        p.wait(0);
        std::thread::sleep(Duration::from_millis(5));
        // Steps 1..=4 are all due already: each starts a whole period late or more.
        let s = p.wait(1);
        assert!(s.behind && s.late_s >= 0.004, "{s:?}");
        let mut last = s;
        for k in 2..=4 {
            last = p.wait(k);
        }
        assert!(last.overruns_in_row >= 2, "{last:?}");
        let t = p.timing();
        assert!(t.overruns >= 2 && t.overruns_in_row_max >= 2, "{t:?}");
        // The 5 ms stall is one lateness of ≥ 4 ms (deadline based), not several "1 ms jitters".
        assert!(t.late_max_us >= 4000.0, "{t:?}");
        // Far ahead, a step is on time again (retried: this VM itself freezes at times).
        let on_time = (1..=10).map(|i| p.wait(100 * i)).find(|s| !s.behind);
        assert!(on_time.is_some_and(|s| s.overruns_in_row == 0), "{on_time:?}");
    }
}
