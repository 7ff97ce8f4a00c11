//! The transducer's own sample clock against the runner's (docs/rig-protocol.md §3): each
//! record's arrival minus when the box sampled it (its `ft_sequence` times the sampling
//! period). A delay on the force path after the box sampled raises every arrival, so the
//! lowest of that offset over a short window rises by exactly the delay's growth, within a
//! window's time, whatever the surfaces do; the physics estimate (`loop_delay`) needs the
//! cavitator to bend for as much.
//!
//! The sampling period and the two clocks' drift are fitted before the run (a line through
//! the offset's lowest per bucket), so only a change from then on reads as growth. Fixed
//! size: no allocation.

/// The fit's buckets before the run, ns.
const FIT_BUCKET_NS: f64 = 50e6;

/// The fit needs this many buckets (0.5 s).
const FIT_MIN_BUCKETS: u32 = 10;

/// The first estimate of the sampling period waits for this much arrival time, ns.
const PERIOD_AFTER_NS: f64 = 200e6;

/// The watch's buckets during the run, ns: the growth is the lowest offset of the newest
/// two, 50–100 ms of records (a host that holds the records back raises some of them, a
/// transport delay all).
const WATCH_BUCKET_NS: f64 = 50e6;

/// A forward step of `ft_sequence` beyond this between two records is no stream the fit
/// describes (a restarted box); the clock is not read again in the run.
const MAX_SEQUENCE_STEP: u32 = 1 << 20;

/// Least-squares sums of (x, y) pairs.
#[derive(Clone, Copy, Debug, Default)]
struct LineSums {
    n: u32,
    x: f64,
    y: f64,
    xx: f64,
    xy: f64,
}

impl LineSums {
    fn add(&mut self, x: f64, y: f64) {
        self.n += 1;
        self.x += x;
        self.y += y;
        self.xx += x * x;
        self.xy += x * y;
    }

    /// Intercept and slope, when the points are spread.
    fn line(&self) -> Option<(f64, f64)> {
        let n = f64::from(self.n);
        let det = n * self.xx - self.x * self.x;
        (det > 0.0).then(|| {
            let b = (n * self.xy - self.x * self.y) / det;
            ((self.y - b * self.x) / n, b)
        })
    }
}

/// The lowest value per bucket of a fixed width; `bucket` is the current one's index.
#[derive(Clone, Copy, Debug)]
struct Bucket {
    index: i64,
    min: f64,
}

impl Bucket {
    const EMPTY: Self = Self { index: -1, min: f64::INFINITY };
}

/// What the clock says, once fitted: how much later the newest records arrive than the fit
/// expects, ms (the force path's delay grown since the fit), and when the fit ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Growth {
    pub ms: f64,
    /// Arrival time since the fit ended, s (a clock drift grows with it).
    pub since_fit_s: f64,
}

/// See the module documentation. Fed every new record's arrival (ns since any fixed origin)
/// and `ft_sequence`.
#[derive(Clone, Copy, Debug)]
pub struct SampleClock {
    /// The first record: its arrival, ns, and `ft_sequence`.
    origin: Option<(f64, u32)>,
    last_seq: u32,
    /// `ft_sequence` since the origin, unwrapped.
    seq: i64,
    /// Arrival per `ft_sequence` step, ns (0 until estimated).
    period_ns: f64,
    fit: LineSums,
    fit_bucket: Bucket,
    /// Intercept (ns) and slope of the offset against arrival time, and when the fit ended.
    line: Option<(f64, f64, f64)>,
    /// The newest two watch buckets (the older first).
    watch: [Bucket; 2],
    /// A sequence step no stream explains was seen: nothing is read any more.
    lost: bool,
}

impl Default for SampleClock {
    fn default() -> Self {
        Self::new()
    }
}

impl SampleClock {
    pub const fn new() -> Self {
        Self {
            origin: None,
            last_seq: 0,
            seq: 0,
            period_ns: 0.0,
            fit: LineSums { n: 0, x: 0.0, y: 0.0, xx: 0.0, xy: 0.0 },
            fit_bucket: Bucket::EMPTY,
            line: None,
            watch: [Bucket::EMPTY; 2],
            lost: false,
        }
    }

    /// A record that arrived at `at_ns` with `ft_sequence`; the same record again is ignored.
    pub fn add(&mut self, at_ns: f64, ft_sequence: u32) {
        let Some((t0, _)) = self.origin else {
            self.origin = Some((at_ns, ft_sequence));
            self.last_seq = ft_sequence;
            return;
        };
        let step = ft_sequence.wrapping_sub(self.last_seq);
        if step == 0 || self.lost {
            return;
        }
        if step > MAX_SEQUENCE_STEP {
            self.lost = true;
            return;
        }
        self.last_seq = ft_sequence;
        self.seq += i64::from(step);
        let x = at_ns - t0;
        if self.period_ns == 0.0 {
            if x >= PERIOD_AFTER_NS {
                self.period_ns = x / self.seq as f64;
            }
            return;
        }
        let offset = x - self.seq as f64 * self.period_ns;
        match self.line {
            None => {
                let k = (x / FIT_BUCKET_NS) as i64;
                if k != self.fit_bucket.index {
                    self.close_fit_bucket();
                    self.fit_bucket = Bucket { index: k, min: offset };
                } else {
                    self.fit_bucket.min = self.fit_bucket.min.min(offset);
                }
            }
            Some((a, b, _)) => {
                let r = offset - (a + b * x);
                let k = (x / WATCH_BUCKET_NS) as i64;
                if k != self.watch[1].index {
                    self.watch = if k == self.watch[1].index + 1 {
                        [self.watch[1], Bucket::EMPTY]
                    } else {
                        [Bucket::EMPTY; 2]
                    };
                    self.watch[1] = Bucket { index: k, min: r };
                } else {
                    self.watch[1].min = self.watch[1].min.min(r);
                }
            }
        }
    }

    fn close_fit_bucket(&mut self) {
        let b = self.fit_bucket;
        if b.index >= 0 && b.min.is_finite() {
            self.fit.add((b.index as f64 + 0.5) * FIT_BUCKET_NS, b.min);
        }
    }

    /// Ends the fit (the run starts): from now on [`Self::growth`] reads. False when too little
    /// was seen to fit (then nothing is read in the run).
    pub fn freeze(&mut self, at_ns: f64) -> bool {
        if self.line.is_some() {
            return true;
        }
        self.close_fit_bucket();
        self.fit_bucket = Bucket::EMPTY;
        let Some((t0, _)) = self.origin else { return false };
        if self.lost || self.fit.n < FIT_MIN_BUCKETS {
            return false;
        }
        self.line = self.fit.line().map(|(a, b)| (a, b, at_ns - t0));
        self.line.is_some()
    }

    /// The growth, once both watch buckets (the newest one current at `now_ns`) hold a record.
    pub fn growth(&self, now_ns: f64) -> Option<Growth> {
        let (t0, _) = self.origin?;
        let (_, _, fitted) = self.line?;
        let k = ((now_ns - t0) / WATCH_BUCKET_NS) as i64;
        let [older, newer] = self.watch;
        (!self.lost && newer.index == k && older.index == k - 1 && older.min.is_finite()).then(|| Growth {
            ms: older.min.min(newer.min) * 1e-6,
            since_fit_s: (now_ns - t0 - fitted) * 1e-9,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records once a millisecond of the box's clock (running `ppm` fast against the runner's),
    /// `ft_sequence` advancing `step` a record, arriving `delay(t)` ns later plus a jitter that
    /// leaves one in ten on time. Returns the last arrival.
    fn feed(
        c: &mut SampleClock,
        from_s: f64,
        to_s: f64,
        step: u32,
        ppm: f64,
        delay: &dyn Fn(f64) -> f64,
    ) -> f64 {
        let mut at = 0.0;
        for k in (from_s * 1e3) as u32..(to_s * 1e3) as u32 {
            let sampled = f64::from(k) * 1e6 * (1.0 - ppm * 1e-6);
            let jitter = if k % 10 == 0 { 0.0 } else { f64::from(k % 7) * 0.15e6 };
            at = sampled + 0.3e6 + delay(sampled) + jitter;
            c.add(at, 1000u32.wrapping_add(k.wrapping_mul(step)));
        }
        at
    }

    #[test]
    fn a_constant_delay_and_a_drifting_clock_read_as_no_growth() {
        for (step, ppm) in [(1, 0.0), (7, 80.0), (1, -80.0)] {
            let mut c = SampleClock::new();
            let at = feed(&mut c, 0.0, 1.5, step, ppm, &|_| 20e6);
            assert!(c.freeze(at));
            let at = feed(&mut c, 1.5, 60.0, step, ppm, &|_| 20e6);
            let g = c.growth(at).expect("a reading");
            assert!(g.ms.abs() < 0.05, "step {step}, {ppm} ppm: {g:?}");
        }
    }

    #[test]
    fn a_ramped_delay_reads_as_its_growth_within_a_window() {
        let mut c = SampleClock::new();
        let ramp = |t: f64| if t > 2e9 { (t - 2e9) * 0.04 } else { 0.0 };
        let at = feed(&mut c, 0.0, 1.5, 1, 30.0, &ramp);
        assert!(c.freeze(at));
        let at = feed(&mut c, 1.5, 3.0, 1, 30.0, &ramp);
        let g = c.growth(at).expect("a reading");
        // 40 ms at 3 s; the window's lowest is up to 100 ms of the ramp (4 ms) older.
        assert!((35.5..40.5).contains(&g.ms), "{g:?}");
    }

    #[test]
    fn too_short_a_fit_or_a_restarted_box_reads_nothing() {
        let mut c = SampleClock::new();
        let at = feed(&mut c, 0.0, 0.3, 1, 0.0, &|_| 0.0);
        assert!(!c.freeze(at));
        assert_eq!(c.growth(at), None);

        let mut c = SampleClock::new();
        let at = feed(&mut c, 0.0, 1.0, 1, 0.0, &|_| 0.0);
        assert!(c.freeze(at));
        c.add(at + 1e6, 5);
        let at = feed(&mut c, 1.0, 2.0, 1, 0.0, &|_| 0.0);
        assert_eq!(c.growth(at), None);
    }
}
