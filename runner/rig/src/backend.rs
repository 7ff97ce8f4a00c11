//! `RigBackend`: the real rig as a [`TransducerBackend`]. `command` sends a servo-command
//! packet on the link, `set_gust` a gust packet, and `read(t)` returns the newest RDT
//! record with the newest servo positions and gust angle from the link status.
//!
//! It never paces and never waits on the network: the loop's one pacer (`sim::pacer`)
//! keeps the deadlines. While it flies it measures how old its data is (the transducer
//! record's age at each read, the link's round trip from STATUS echoes), feeds the flight
//! computer's watchdog with a HEARTBEAT every `link.heartbeat_ms`, and watches the RDT
//! loss rate and the round trip against their limits.

use crate::config::{LinkMode, RigConfig, RigLimits};
use crate::exclusive::RigClaim;
use crate::link::{GustCommand, Heartbeat, Message, Reset, ServoCommand, StateMsg, fc_status};
use crate::link_client::{LinkClient, LinkStats};
use crate::lock::RigLock;
pub use crate::loop_delay::ProbeReport;
use crate::loop_delay::{Doublet, Lag, LagWindow};
use crate::rdt_client::{RdtClient, RdtClientConfig, RdtStats};
use crate::sample_clock::SampleClock;
use model::error::{Result, config_err};
use model::noise::Biquad;
use model::vehicle::{State, Surfaces, Vehicle};
use sim::pacer::{Hist, TransportTiming};
use sim::safety::{Inputs, Monitor, Trip};
use sim::transducer::{BackendEvent, EventSource, Gust, Mount, Reading, TransducerBackend};
use std::time::{Duration, Instant};

/// Events raised inside `read` and held until the next drain (beyond that, counted as dropped).
const PENDING: usize = 16;

/// Buckets of the sliding windows (loss rate, lowest round trip).
const WINDOW_BUCKETS: usize = 10;

/// A sliding window in `WINDOW_BUCKETS` buckets: counts lost and expected records, and the
/// lowest round trip seen, per bucket. Fixed size: never allocates.
#[derive(Clone, Copy, Debug)]
struct Window {
    bucket: Duration,
    origin: Instant,
    current: u64,
    lost: [u64; WINDOW_BUCKETS],
    expected: [u64; WINDOW_BUCKETS],
}

/// The lowest link round trip over the newest two buckets of [`RTT_BUCKET`]: a whole-VM
/// freeze raises some round trips, a transport delay raises all of them, the lowest too.
#[derive(Clone, Copy, Debug)]
struct RttFloor {
    origin: Instant,
    bucket: u64,
    min_ns: [u64; 2],
}

/// One bucket of the round-trip floor.
const RTT_BUCKET: Duration = Duration::from_millis(25);

impl RttFloor {
    fn add(&mut self, now: Instant, rtt_ns: u64) {
        let k = (now.saturating_duration_since(self.origin).as_nanos() / RTT_BUCKET.as_nanos()) as u64;
        if k > self.bucket {
            self.min_ns = if k == self.bucket + 1 { [self.min_ns[1], u64::MAX] } else { [u64::MAX; 2] };
            self.bucket = k;
        }
        self.min_ns[1] = self.min_ns[1].min(rtt_ns);
    }

    /// The floor, once both buckets (the newest one current) have a round trip.
    fn floor_ns(&self, now: Instant) -> Option<u64> {
        let k = (now.saturating_duration_since(self.origin).as_nanos() / RTT_BUCKET.as_nanos()) as u64;
        (k == self.bucket && self.min_ns.iter().all(|&m| m != u64::MAX))
            .then(|| self.min_ns[0].min(self.min_ns[1]))
    }

    /// The lowest round trip of the newest two buckets that saw one (None before the first
    /// echo): what the loop-delay estimate adds to the force lag. Unlike [`Self::floor_ns`] it
    /// does not lapse at each bucket's start, before its first echo (up to a heartbeat later).
    fn newest_ns(&self) -> Option<u64> {
        let m = self.min_ns[0].min(self.min_ns[1]);
        (m != u64::MAX).then_some(m)
    }

    /// [`Self::newest_ns`] in ms, 0 before the first echo: what both loop-delay watches add.
    fn newest_ms(&self) -> f64 {
        self.newest_ns().map_or(0.0, |ns| ns as f64 * 1e-6)
    }
}

impl Window {
    fn new(span: Duration, now: Instant) -> Self {
        Self {
            bucket: span / WINDOW_BUCKETS as u32,
            origin: now,
            current: 0,
            lost: [0; WINDOW_BUCKETS],
            expected: [0; WINDOW_BUCKETS],
        }
    }

    /// Moves to the bucket of `now`, clearing the buckets passed over.
    fn advance(&mut self, now: Instant) -> usize {
        let k =
            (now.saturating_duration_since(self.origin).as_nanos() / self.bucket.as_nanos().max(1)) as u64;
        let skip = k.saturating_sub(self.current).min(WINDOW_BUCKETS as u64);
        for j in 1..=skip {
            let i = ((self.current + j) % WINDOW_BUCKETS as u64) as usize;
            self.lost[i] = 0;
            self.expected[i] = 0;
        }
        self.current = self.current.max(k);
        (self.current % WINDOW_BUCKETS as u64) as usize
    }

    /// Lost and expected records over the whole window (the window is full once it has run that long).
    fn loss(&self, now: Instant) -> Option<(u64, u64)> {
        let full = now.saturating_duration_since(self.origin) >= self.bucket * WINDOW_BUCKETS as u32;
        full.then(|| (self.lost.iter().sum(), self.expected.iter().sum()))
    }
}

/// A measured position beyond this many times the rig's deflection limit is no real position.
const PLAUSIBLE: f64 = 2.0;

/// The largest plausible gust flow angle at the fins, rad (45°).
const MAX_FLOW_ANGLE: f64 = std::f64::consts::FRAC_PI_4;

/// Whether the rig confirmed the safe stop (neutral, gust off) in its STATUS, and when.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SafeConfirmation {
    /// A STATUS after the resend showed neutral and the gust off (`by_watchdog`: the rig's
    /// own watchdog had neutralised it).
    Confirmed { after: Duration, sends: u32, by_watchdog: bool },
    /// No STATUS confirmed it within the time; neutral and gust off were sent `sends` times.
    Unconfirmed { within: Duration, sends: u32 },
}

impl SafeConfirmation {
    /// Whether the rig confirmed it.
    pub fn confirmed(&self) -> bool {
        matches!(self, Self::Confirmed { .. })
    }
}

impl std::fmt::Display for SafeConfirmation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Confirmed { after, sends, by_watchdog } => write!(
                f,
                "safe stop confirmed: the flight computer's STATUS shows {} and the gust off {:.1} ms after \
                 the run ended (neutral and gust off sent {sends} more times)",
                if by_watchdog { "its watchdog's neutral" } else { "neutral commanded" },
                after.as_secs_f64() * 1e3
            ),
            Self::Unconfirmed { within, sends } => write!(
                f,
                "safe stop NOT confirmed: no STATUS showed neutral and the gust off within {:.0} ms \
                 (neutral and gust off sent {sends} more times); check the rig",
                within.as_secs_f64() * 1e3
            ),
        }
    }
}

/// The largest force lag behind the deflections searched, s (beyond it a lag reads as this).
pub const MAX_LAG_S: f64 = 0.25;

/// The in-run sliding window of the loop-delay estimate, s.
pub const LAG_WINDOW_S: f64 = 0.8;

/// The in-run window weighs a sample this much older than its newest by 1/e, s: the estimate
/// follows a changing delay within about this rather than half the window, while the whole
/// window still fits the lag (a shorter window scattered more; docs/rig-protocol.md §3).
pub const LAG_RECENCY_S: f64 = 0.2;

/// Lags evaluated per loop step (a sweep of every lag takes a few tens of steps).
const LAGS_PER_STEP: usize = 12;

/// The in-run window holds the mean of this many loop steps per sample (2 ms at 1 kHz): a
/// quarter of the work of full resolution, still well below the allowance's scale.
const LAG_DECIMATION: u32 = 2;

/// Both signals of the in-run estimate are low-passed at this corner, Hz, before the sweep
/// (docs/rig-protocol.md §3): the unmodelled hydrodynamic force lies above it (docs/model.md §8,
/// 3–15 Hz), and so does most of what the loop feeds back of it into the deflection, while the
/// maneuver's and the gust's deflections lie below. The same filter on both keeps the lag.
pub const LAG_LOWPASS_HZ: f64 = 1.5;

/// A departing lag's force per deflection must be within this share of the reference gain:
/// a changed delay leaves the gain as it was, while a slow deflection matched at a spurious lag
/// needs another gain (measured: 0.4–0.85 of the true one, a real delay 0.92–0.99; docs/rig-protocol.md §3).
const LAG_GAIN_TOLERANCE: f64 = 0.1;

/// How fast the reference gain follows the sweeps that fit well within the allowance, per sweep.
const LAG_GAIN_FOLLOW: f64 = 0.05;

/// A sweep that fits this well within the allowance refines the reference gain.
const LAG_GAIN_MIN_R2: f64 = 0.95;

/// The newest sweeps looked at (about 0.3 s of them): the run trips when the newest and at
/// least [`LAG_SWEEPS_BEYOND`] of them find a lag beyond the allowance that fits clearly better
/// than the probe's, in a run where each lag rises at most [`LAG_RISE_MS`] or falls at most
/// [`LAG_FALL_MS`] from the one before, all within [`LAG_SPREAD_MS`]. A changed delay stays or
/// climbs and the estimate with it; an excitation's transient carries a few sweeps to lags that
/// rise and fall back by 10 ms and more (docs/rig-protocol.md §3).
const LAG_SWEEPS: usize = 12;

/// See [`LAG_SWEEPS`].
const LAG_SWEEPS_BEYOND: usize = 8;

/// The most a departing lag may rise from the one before, ms: during a 40 ms/s ramp the
/// estimate climbs by up to 10 ms a sweep as the window follows it (docs/rig-protocol.md §3).
const LAG_RISE_MS: f64 = 12.0;

/// The most a departing lag may fall from the one before, ms: a ramp's estimate dips by up to
/// 8 ms on a loaded host, a transient's falls back by 10–70 ms (docs/rig-protocol.md §3).
const LAG_FALL_MS: f64 = 8.0;

/// The most the departing lags of a run may differ, ms: during a 40 ms/s ramp the estimate
/// climbs 40 → 56 ms over its first 8 departing sweeps (docs/rig-protocol.md §3).
const LAG_SPREAD_MS: f64 = 50.0;

/// The pre-run probe's resolution at the nominal delay, ms (it reads −15…+15 ms there,
/// docs/rig-protocol.md §3): the sample-clock watch counts the probe's force lag only beyond it,
/// so that the probe's noise neither trips a run early nor hides a delay it measured.
const PROBE_RESOLUTION_MS: f64 = 15.0;

/// The most the transducer's clock is taken to drift against the runner's after the fit,
/// parts per million: a growth below what it accumulates is not counted.
const CLOCK_DRIFT_PPM: f64 = 100.0;

/// The departing lags of the newest [`LAG_SWEEPS`] sweeps (a fixed ring, no allocation).
#[derive(Clone, Copy, Debug)]
struct Departures {
    /// The lag each sweep found beyond the allowance, ms, if it did; `seen` counts the sweeps.
    lags: [Option<f64>; LAG_SWEEPS],
    seen: usize,
}

impl Departures {
    const fn new() -> Self {
        Self { lags: [None; LAG_SWEEPS], seen: 0 }
    }

    /// Records one sweep's departing lag (`None`: it did not depart) and returns how many of
    /// the newest sweeps departed in a run ending with this one: counted back from it, skipping
    /// the sweeps that did not depart, while each lag is at most `rise_ms` below and `fall_ms`
    /// above the next newer one and all lie within `spread_ms` (0 when this one did not depart).
    fn record(&mut self, lag_ms: Option<f64>, rise_ms: f64, fall_ms: f64, spread_ms: f64) -> usize {
        self.lags[self.seen % LAG_SWEEPS] = lag_ms;
        self.seen += 1;
        let Some(mut newer) = lag_ms else { return 0 };
        let (mut lo, mut hi, mut n) = (newer, newer, 0);
        for k in 0..LAG_SWEEPS {
            let Some(l) = self.lags[(self.seen - 1 + LAG_SWEEPS - k) % LAG_SWEEPS] else { continue };
            (lo, hi) = (lo.min(l), hi.max(l));
            if newer - l > rise_ms || l - newer > fall_ms || hi - lo > spread_ms {
                break;
            }
            n += 1;
            newer = l;
        }
        n
    }
}

#[derive(Clone, Debug)]
struct LagWatch {
    window: LagWindow,
    step_ms: f64,
    /// The sums of the loop steps of the sample in progress (deflection, force, steps).
    acc: (f64, f64, u32),
    /// The low-pass of each signal ([`LAG_LOWPASS_HZ`]), fed the departure from `origin` (the
    /// first sample), so it starts settled.
    lowpass: [Biquad; 2],
    origin: Option<(f64, f64)>,
    /// The force per deflection a departing lag must show, N/rad: the probe's, then refined by
    /// the sweeps that fit well within the allowance.
    gain_ref: f64,
    allowance_ms: f64,
    analysed_ms: f64,
    /// The lags the newest sweeps found beyond the allowance.
    beyond: Departures,
    /// A read whose transducer record is older than this (half the allowance) taints the window:
    /// a force held back on the host while the deflection moves on reads as up to as much lag
    /// as the hold, which no loop delay caused; a shorter hold cannot alone carry the nominal
    /// lag beyond the allowance. (A held deflection reads as a lead, never beyond.)
    hold: Duration,
    /// Samples pushed so far, and the count from which the window holds no held-back read
    /// again: sweeps before it count neither way (docs/rig-protocol.md §3).
    pushed: u64,
    clean_from: u64,
    /// The window, every lag and the low-pass's settling: how long a hold taints.
    span: u64,
}

/// The counters last reported by `drain_events`.
#[derive(Clone, Copy, Debug, Default)]
struct Reported {
    rdt: RdtStats,
    link: LinkStats,
}

/// The real rig: Net F/T over RDT plus the flight-computer link.
pub struct RigBackend {
    rdt: RdtClient,
    link: LinkClient,
    mount: Mount,
    limits: RigLimits,
    mode: LinkMode,
    gust_retry: Duration,
    heartbeat: Duration,
    last_sent: Instant,
    reading: Reading,
    gust: Gust,
    gust_sent_at: Option<Instant>,
    reported: Reported,
    stale_since: Option<Instant>,
    link_stale_since: Option<Instant>,
    overload: bool,
    fc_status: u32,
    pending: [Option<BackendEvent>; PENDING],
    n_pending: usize,
    /// Events raised in `read` that did not fit the pending buffer before a drain.
    dropped_events: u64,
    /// Age of the record each read used, and the link's round trips, µs.
    age_hist: Hist,
    rtt_hist: Hist,
    last_ack: Option<u32>,
    window: Window,
    window_base: (u64, u64),
    rtt_floor: RttFloor,
    /// The largest round trip the gate's margins allow (None: not watched).
    delay_limit: Option<Duration>,
    /// The in-run safety monitor (watchdogs, overload, deflection and rate limits).
    monitor: Monitor,
    /// The deflections a trip or the end of a run returns the surfaces to (trim).
    neutral: Surfaces,
    /// When the newest valid link status arrived.
    link_at: Option<Instant>,
    /// When the newest transducer record arrived (kept here: a read that races the
    /// receiver's write gets no record, and must not look like a silent transducer).
    record_at: Option<Instant>,
    /// Surfaces commanded to neutral and the gust off already (after a trip or abort).
    safed: bool,
    /// The in-run estimate of the loop's transport delay (None: not watched).
    lag_watch: Option<LagWatch>,
    /// The transducer's sample clock against the runner's, fed every record from the start,
    /// and the probe's force lag it adds its growth to once the run watches it (None: not watched).
    sample_clock: SampleClock,
    clock_origin: Instant,
    clock_base_lag_ms: Option<f64>,
    /// Where the overload limits came from, when a default was derived (or could not be).
    overload_note: Option<String>,
    /// Dropped last: the rig stays claimed until the sockets are closed.
    _claim: RigClaim,
    _locks: Vec<RigLock>,
}

impl RigBackend {
    /// Opens the transducer stream and the link, and waits (up to the configured connect
    /// timeouts) for the first record and the first status. The surfaces start at `neutral`.
    pub fn connect(cfg: &RigConfig, vehicle: &Vehicle, neutral: Surfaces) -> Result<Self> {
        cfg.validate()?;
        let mount = cfg.mount(vehicle)?;
        let claim = RigClaim::take(cfg.transducer_addr()?, cfg.link_addr()?)?;
        // One process per rig on the host (by its name and by each of its addresses), decided
        // before a single packet is sent.
        let locks = cfg
            .lock_names()?
            .iter()
            .map(|n| RigLock::acquire(&cfg.lock_dir(), n))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let (rdt_bind, link_bind) = cfg.bind_addrs()?;
        let t = &cfg.transducer;
        let rdt = RdtClient::start(RdtClientConfig {
            peer: cfg.transducer_addr()?,
            bind: rdt_bind,
            mode: t.mode,
            start_retry: Duration::from_millis(t.start_retry_ms),
            saturation_counts: cfg.limits.saturation_counts,
        })?;
        let mut link = LinkClient::open(cfg.link_addr()?, link_bind)?;
        link.wait_for_status(
            Duration::from_millis(cfg.link.connect_timeout_ms),
            Message::Heartbeat(Heartbeat { t_s: f64::NAN }),
        )?;
        rdt.wait_for_data(Duration::from_millis(t.connect_timeout_ms))?;
        // Before anything moves: the box must scale counts as the mount decodes them.
        let mut limits = cfg.limits.clone();
        let mut overload_note = None;
        if t.check_calibration {
            let page = check_calibration(cfg, &mount)?;
            // Overload watched by default: an unset limit is the calibration's rated range.
            if limits.max_force_n.is_none() || limits.max_torque_nm.is_none() {
                let timeout = Duration::from_millis(t.connect_timeout_ms);
                overload_note = Some(
                    match crate::netft_http::read_range(cfg.transducer_http_addr()?, &page, timeout) {
                        Ok((f, tq)) => {
                            let f = *limits.max_force_n.get_or_insert(f);
                            let tq = *limits.max_torque_nm.get_or_insert(tq);
                            format!(
                                "overload limits |F| {f:.1} N, |T| {tq:.2} N m: the unset ones from calibration #{} ({})'s \
                             rated range (netftcalapi.xml calmr); [rig.limits] max_force_n / max_torque_nm override",
                                page.calibration_index, page.calibration_serial
                            )
                        }
                        Err(e) => format!(
                            "overload not watched where no limit is set: the calibration's range is unknown ({e})"
                        ),
                    },
                );
            }
        }
        // Last before the run's own packets: a watchdog latched meanwhile is released here.
        check_watchdog(&mut link, cfg)?;
        if t.software_bias {
            rdt.set_software_bias()?;
        }
        let mut me = Self {
            rdt,
            link,
            mount,
            limits: limits.clone(),
            mode: cfg.link.mode,
            gust_retry: Duration::from_millis(cfg.link.gust_retry_ms),
            heartbeat: Duration::from_millis(cfg.link.heartbeat_ms),
            last_sent: Instant::now(),
            reading: Reading { surfaces: neutral, ..Reading::default() },
            gust: Gust::default(),
            gust_sent_at: None,
            reported: Reported::default(),
            stale_since: None,
            link_stale_since: None,
            overload: false,
            fc_status: 0,
            pending: [None; PENDING],
            n_pending: 0,
            dropped_events: 0,
            age_hist: Hist::new(),
            rtt_hist: Hist::new(),
            last_ack: None,
            window: Window::new(Duration::from_millis(cfg.limits.loss_window_ms), Instant::now()),
            window_base: (0, 0),
            rtt_floor: RttFloor { origin: Instant::now(), bucket: 0, min_ns: [u64::MAX; 2] },
            delay_limit: None,
            monitor: Monitor::new(sim::safety::MonitorLimits {
                max_force_n: limits.max_force_n,
                max_torque_nm: limits.max_torque_nm,
                ..cfg.monitor_limits(vehicle)
            }),
            overload_note,
            neutral,
            link_at: None,
            record_at: None,
            safed: false,
            lag_watch: None,
            sample_clock: SampleClock::new(),
            clock_origin: Instant::now(),
            clock_base_lag_ms: None,
            _claim: claim,
            _locks: locks,
        };
        me.reported = Reported { rdt: me.rdt.stats(), link: me.link.stats() };
        if let Some(s) = me.link.latest() {
            me.fc_status = s.status.status;
            me.link_at = Some(s.received);
        }
        me.record_at = me.rdt.last_record_at();
        Ok(me)
    }

    /// Where the overload limits came from when one was not set: the transducer's rated
    /// range, or why it is unknown (None: both set, or the calibration not read).
    pub fn overload_note(&self) -> Option<&str> {
        self.overload_note.as_deref()
    }

    /// Watches the link's round trip against `limit` from now on (the gate's delay budget).
    pub fn set_delay_limit(&mut self, limit: Duration) {
        self.delay_limit = Some(limit);
    }

    /// Watches the loop's transport delay from the physics from now on: a sliding window of
    /// the reported cavitator deflection and the cavitator force, both low-passed, weighted
    /// toward the newest samples ([`LAG_RECENCY_S`]), tripping when
    /// the force lag plus the link round trip exceeds `allowance` (loop step `h`, s) with the
    /// probe's force per deflection and clearly better than the probe's lag (docs/rig-protocol.md §3).
    /// The transducer's sample clock is watched too (`sample_clock`): the probe's force lag
    /// beyond its resolution, plus how much later the force records arrive than at the probe,
    /// plus the link round trip, beyond `allowance` trips the run at once.
    /// Returns whether the sample clock is watched (false: the box's `ft_sequence` did not
    /// advance before the run, so the physics alone watches).
    pub fn watch_loop_delay(
        &mut self,
        allowance: Duration,
        analysed: Duration,
        h: f64,
        probe: &ProbeReport,
    ) -> bool {
        let now_ns = self.clock_ns(Instant::now());
        self.clock_base_lag_ms = self.sample_clock.freeze(now_ns).then(|| {
            let beyond = probe.lag_ms.abs() - PROBE_RESOLUTION_MS;
            if beyond > 0.0 { beyond.copysign(probe.lag_ms) } else { 0.0 }
        });
        let hd = h * f64::from(LAG_DECIMATION);
        let (window, neg, pos) = lag_window_steps(allowance, hd, LAG_WINDOW_S);
        self.lag_watch = Some(LagWatch {
            window: LagWindow::new(window, neg, pos)
                .with_baseline((probe.lag_ms * 1e-3 / hd).round() as i64)
                .with_recency(LAG_RECENCY_S / hd),
            step_ms: hd * 1e3,
            acc: (0.0, 0.0, 0),
            lowpass: [Biquad::butterworth_low_pass(LAG_LOWPASS_HZ, hd); 2],
            origin: None,
            gain_ref: probe.gain,
            allowance_ms: allowance.as_secs_f64() * 1e3,
            analysed_ms: analysed.as_secs_f64() * 1e3,
            beyond: Departures::new(),
            hold: allowance / 2,
            pushed: 0,
            clean_from: 0,
            // The low-pass settles in about one period of its corner.
            span: (window + neg + pos) as u64 + (1.0 / (LAG_LOWPASS_HZ * hd)).ceil() as u64,
        });
        self.clock_base_lag_ms.is_some()
    }

    /// The newest in-run loop-delay estimate, if one was trusted: force lag, ms.
    pub fn loop_lag(&self) -> Option<Lag> {
        self.lag_watch.as_ref().and_then(|w| w.window.last())
    }

    /// The pre-run probe (docs/rig-protocol.md §7): with the loop's pacing (`pace(k)` waits for
    /// step `k0 + k`), holds neutral, flies `doublet` on the cavitator, holds neutral again, and
    /// estimates the force samples' lag behind the reported deflections by cross-correlation.
    /// A trip meanwhile (a refused command, a fault) is returned as the error.
    pub fn probe_loop_delay(
        &mut self,
        doublet: Doublet,
        allowance: Duration,
        analysed_s: f64,
        h: f64,
        pace: &mut dyn FnMut(u64),
    ) -> std::result::Result<Option<ProbeReport>, Trip> {
        let (_, neg, pos) = lag_window_steps(allowance, h, 0.0);
        let lead = pos;
        let moving = (doublet.duration_s() / h).ceil() as usize;
        let tail = ((analysed_s + 0.15) / h).ceil() as usize + pos + neg;
        let n = lead + moving + tail;
        let mut w = LagWindow::new(n - neg - pos - 1, neg, pos);
        let n0 = self.neutral;
        let mut rtt = u64::MAX;
        // The longest record and status ages seen, and how many statuses arrived.
        let (mut held_rdt, mut held_link, mut statuses, mut last_status) =
            (Duration::ZERO, Duration::ZERO, 0u64, None);
        for k in 0..n {
            pace(k as u64);
            let t = k as f64 * h;
            let cav = n0.cav + doublet.at((k as f64 - lead as f64) * h);
            self.command(t, Surfaces { cav, fin: n0.fin });
            let r = self.read(t);
            let now = Instant::now();
            let age = |at: Option<Instant>| at.map_or(Duration::ZERO, |a| now.saturating_duration_since(a));
            held_rdt = held_rdt.max(age(self.record_at));
            held_link = held_link.max(age(self.link_at));
            if self.link_at != last_status {
                statuses += 1;
                last_status = self.link_at;
            }
            if let Some(l) = self.link.latest()
                && l.rtt_ns > 0
            {
                rtt = rtt.min(l.rtt_ns);
            }
            w.push(r.surfaces.cav, self.mount.split(&self.mount.to_body(&r.counts)).cav);
            if let Some(trip) = self.check(t) {
                return Err(trip);
            }
        }
        let status_period_ms = n as f64 * h * 1e3 / statuses.max(1) as f64;
        let held_ms = (held_rdt.as_secs_f64() * 1e3).max(held_link.as_secs_f64() * 1e3 - status_period_ms);
        Ok(w.estimate().filter(|_| rtt != u64::MAX).map(|e| ProbeReport {
            lag_ms: e.steps as f64 * h * 1e3,
            rtt_ms: rtt as f64 * 1e-6,
            rho: e.rho,
            excitation_deg: e.excitation.to_degrees(),
            gain: e.gain,
            max_lag_ms: pos as f64 * h * 1e3,
            held_ms,
            hold_limit_ms: (self.limits.stale_ms.max(2) / 2) as f64,
        }))
    }

    /// The transducer sample age and link round trip measured so far.
    pub fn transport(&self) -> TransportTiming {
        let foreign = self.rdt.stats().foreign + self.link.stats().foreign;
        TransportTiming::of(&self.age_hist, &self.rtt_hist).with_foreign(foreign)
    }

    /// Feeds the watchdog with heartbeats for `span` and returns the lowest link round trip
    /// seen (before a run: how much delay the transport adds).
    pub fn measure_round_trip(&mut self, span: Duration) -> Option<Duration> {
        let end = Instant::now() + span;
        let mut best: Option<u64> = None;
        let mut last_ack = None;
        while Instant::now() < end {
            self.send(Message::Heartbeat(Heartbeat { t_s: f64::NAN }));
            std::thread::sleep(self.heartbeat.min(Duration::from_millis(5)));
            if let Some(l) = self.link.latest()
                && l.rtt_ns > 0
                && last_ack != Some(l.status.ack_sequence)
            {
                last_ack = Some(l.status.ack_sequence);
                best = Some(best.map_or(l.rtt_ns, |b| b.min(l.rtt_ns)));
            }
        }
        best.map(Duration::from_nanos)
    }

    /// Sends a message on the link (every packet also feeds the flight computer's watchdog).
    #[inline]
    fn send(&mut self, m: Message) {
        self.link.send(m);
        self.last_sent = Instant::now();
    }

    /// The tunnel speed the flight computer reports, m/s (None before a status or when not sent).
    pub fn tunnel_speed(&self) -> Option<f64> {
        self.link.latest().map(|s| s.status.tunnel_speed_m_s).filter(|v| v.is_finite())
    }

    /// The monitor's first trip, if any.
    pub fn tripped(&self) -> Option<Trip> {
        self.monitor.tripped()
    }

    /// Commands the surfaces to neutral and the gust generator off, bypassing the monitor;
    /// each message sent three times (UDP). Idempotent.
    pub fn safe_stop_now(&mut self, t: f64) {
        if self.safed {
            return;
        }
        self.safed = true;
        let n = self.neutral;
        self.gust = Gust::default();
        for _ in 0..3 {
            self.send(Message::ServoCommand(ServoCommand { t_s: t, cav: n.cav, fin: n.fin }));
            self.send(Message::GustCommand(GustCommand {
                t_s: t,
                on: false,
                amplitude: 0.0,
                frequency_hz: 0.0,
            }));
        }
    }

    /// Whether an active command (a deflection, the gust on) may leave: never once a trip started or the flight computer's
    /// newest STATUS reports any fault bit; then the trip is raised and the rig made safe.
    #[inline]
    fn may_command(&mut self, t: f64) -> bool {
        if self.safed {
            return false;
        }
        let fc = self.link.latest().map_or(self.fc_status, |l| l.status.status);
        if fc != 0 {
            self.monitor.raise(Trip::LinkStatus { word: fc });
        }
        if self.monitor.tripped().is_some() {
            self.safe_stop_now(t);
            return false;
        }
        true
    }

    /// After the safe stop: sends neutral and gust off again every `link.heartbeat_ms` until a
    /// STATUS received after the first resend shows neutral commanded (or the watchdog's own
    /// neutral) with the gust off, or `within` passes. A rig that restarted, or lost the first
    /// three packets, still gets them. Returns which.
    pub fn confirm_safe(&mut self, within: Duration) -> SafeConfirmation {
        let start = Instant::now();
        let n = self.neutral;
        let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
        let mut sends = 0u32;
        loop {
            let now = Instant::now();
            if let Some(l) = self.link.latest()
                && sends > 0
                && l.received > start
            {
                let s = l.status;
                let by_watchdog = s.status & fc_status::WATCHDOG != 0;
                let neutral = by_watchdog || (near(s.cmd_cav, n.cav) && near(s.cmd_fin, n.fin));
                if neutral && !s.gust_on {
                    return SafeConfirmation::Confirmed { after: now - start, sends, by_watchdog };
                }
            }
            if now - start >= within {
                return SafeConfirmation::Unconfirmed { within, sends };
            }
            sends += 1;
            for m in [
                Message::ServoCommand(ServoCommand { t_s: f64::NAN, cav: n.cav, fin: n.fin }),
                Message::GustCommand(GustCommand {
                    t_s: f64::NAN,
                    on: false,
                    amplitude: 0.0,
                    frequency_hz: 0.0,
                }),
            ] {
                self.send(m);
            }
            std::thread::sleep(self.heartbeat.clamp(Duration::from_millis(1), Duration::from_millis(10)));
        }
    }

    /// The mount (with the rig's overrides) the counts are to be decoded with.
    pub fn mount(&self) -> Mount {
        self.mount
    }

    /// When the newest transducer record arrived: the stale-data watch.
    pub fn last_record_at(&self) -> Option<Instant> {
        self.rdt.last_record_at()
    }

    /// The transducer client's totals.
    pub fn rdt_stats(&self) -> RdtStats {
        self.rdt.stats()
    }

    /// The link's totals.
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// Sends the vehicle state to the flight computer (flight-computer mode; the loop calls it
    /// every step). Angles rad.
    pub fn send_state(&mut self, t: f64, state: &State, theta_ref: f64) {
        // Not after a trip; but a reported CONTROLLER_FAULT (no fresh state yet) is what the
        // state itself clears, so the status bits do not stop it.
        if self.monitor.tripped().is_some() {
            self.safe_stop_now(t);
        }
        if self.safed {
            return;
        }
        let s = StateMsg { t_s: t, theta: state.theta, q: state.q, u: state.u, w: state.w, theta_ref };
        self.send(Message::State(s));
    }

    fn push(&mut self, e: BackendEvent) {
        if self.n_pending < PENDING {
            self.pending[self.n_pending] = Some(e);
            self.n_pending += 1;
        } else {
            self.dropped_events += 1;
        }
    }

    fn send_gust(&mut self, t: f64, now: Instant) {
        let g = self.gust;
        self.send(Message::GustCommand(GustCommand {
            t_s: t,
            on: g.on,
            amplitude: g.amplitude,
            frequency_hz: g.frequency_hz,
        }));
        self.gust_sent_at = Some(now);
    }

    /// The loop-delay watch of one read: the newest deflection and cavitator force into the
    /// window, a few lags of the sweep; see [`LAG_SWEEPS`] for when the run trips (with the figures).
    #[inline]
    fn watch_lag(&mut self, now: Instant) {
        let Some(w) = self.lag_watch.as_mut() else { return };
        if self.record_at.is_none_or(|a| now.saturating_duration_since(a) > w.hold) {
            w.clean_from = w.pushed + w.span;
        }
        let force = self.mount.split(&self.mount.to_body(&self.reading.counts)).cav;
        w.acc = (w.acc.0 + self.reading.surfaces.cav, w.acc.1 + force, w.acc.2 + 1);
        if w.acc.2 < LAG_DECIMATION {
            return;
        }
        let n = f64::from(w.acc.2);
        let (p, f) = (w.acc.0 / n, w.acc.1 / n);
        let (p0, f0) = *w.origin.get_or_insert((p, f));
        let (pf, ff) = (w.lowpass[0].step(p - p0), w.lowpass[1].step(f - f0));
        w.window.push(pf, ff);
        w.pushed += 1;
        #[cfg(feature = "lag-trace")]
        eprintln!("lag-push t={:.3} p={pf:.6e} f={ff:.6e}", w.pushed as f64 * w.step_ms * 1e-3);
        w.acc = (0.0, 0.0, 0);
        let Some(e) = w.window.advance(LAGS_PER_STEP) else { return };
        if w.pushed < w.clean_from {
            w.beyond.record(None, 0.0, 0.0, 0.0);
            #[cfg(feature = "lag-trace")]
            eprintln!("lag-sweep t={:.3} clean=false", w.pushed as f64 * w.step_ms * 1e-3);
            return;
        }
        let rtt_ms = self.rtt_floor.newest_ms();
        let lag_ms = e.steps as f64 * w.step_ms;
        let delay_ms = lag_ms + rtt_ms;
        #[cfg(feature = "lag-trace")]
        let gain_ref = w.gain_ref;
        let same_gain = (e.gain / w.gain_ref - 1.0).abs() <= LAG_GAIN_TOLERANCE;
        let beyond = e.departs() && same_gain && delay_ms > w.allowance_ms;
        if e.trusted() && e.rho >= LAG_GAIN_MIN_R2 && delay_ms <= w.allowance_ms && e.gain.is_finite() {
            w.gain_ref += LAG_GAIN_FOLLOW * (e.gain - w.gain_ref);
        }
        let run =
            w.beyond.record(beyond.then_some(lag_ms), LAG_RISE_MS, LAG_FALL_MS.max(w.step_ms), LAG_SPREAD_MS);
        #[cfg(feature = "lag-trace")]
        eprintln!(
            "lag-sweep t={:.3} clean=true lag={lag_ms:.1} rtt={rtt_ms:.2} rho={:.4} exc={:.5} gain={:.3} ref={:.3} \
             contrast={:.3} trusted={} departs={} beyond={beyond} run={run} allowance={:.2}",
            w.pushed as f64 * w.step_ms * 1e-3,
            e.rho,
            e.excitation.to_degrees(),
            e.gain,
            gain_ref,
            e.contrast,
            e.trusted(),
            e.departs(),
            w.allowance_ms
        );
        if run >= LAG_SWEEPS_BEYOND && !lag_trip_off() {
            let (allowance_ms, analysed_ms) = (w.allowance_ms, w.analysed_ms);
            self.monitor.raise(Trip::LoopDelay { delay_ms, lag_ms, rtt_ms, allowance_ms, analysed_ms });
        }
    }

    /// Nanoseconds of `at` since the sample clock's origin (negative before it: a record that
    /// arrived before the backend was built).
    fn clock_ns(&self, at: Instant) -> f64 {
        match at.checked_duration_since(self.clock_origin) {
            Some(d) => d.as_nanos() as f64,
            None => -(self.clock_origin.saturating_duration_since(at).as_nanos() as f64),
        }
    }

    /// The sample-clock watch of one read (see [`Self::watch_loop_delay`]).
    #[inline]
    fn watch_clock(&mut self, now: Instant) {
        let (Some(probe_lag_ms), Some(w)) = (self.clock_base_lag_ms, self.lag_watch.as_ref()) else { return };
        let Some(g) = self.sample_clock.growth(self.clock_ns(now)) else { return };
        let grown_ms = g.ms - CLOCK_DRIFT_PPM * 1e-3 * g.since_fit_s.max(0.0);
        let rtt_ms = self.rtt_floor.newest_ms();
        let delay_ms = probe_lag_ms + grown_ms + rtt_ms;
        if delay_ms > w.allowance_ms && !lag_trip_off() {
            let (allowance_ms, analysed_ms) = (w.allowance_ms, w.analysed_ms);
            self.monitor.raise(Trip::LoopDelayGrown {
                delay_ms,
                grown_ms,
                probe_lag_ms,
                rtt_ms,
                allowance_ms,
                analysed_ms,
            });
        }
    }

    /// The loss-rate and round-trip watch of one read (fixed-size windows, no allocation).
    #[inline]
    fn watch_transport(&mut self, now: Instant) {
        let i = self.window.advance(now);
        let r = self.rdt.stats();
        let (lost, expected) = (r.lost, r.lost + r.records);
        // A reordered record is lost first and found later: the count may go down.
        let add = |v: u64, now: u64, base: u64| (v as i64 + now as i64 - base as i64).max(0) as u64;
        self.window.lost[i] = add(self.window.lost[i], lost, self.window_base.0);
        self.window.expected[i] = add(self.window.expected[i], expected, self.window_base.1);
        self.window_base = (lost, expected);
        if let Some((lost, expected)) = self.window.loss(now)
            && expected >= 20
            && lost as f64 * 100.0 > self.limits.max_loss_pct * expected as f64
        {
            self.monitor.raise(Trip::LossRate {
                lost,
                expected,
                limit_pct: self.limits.max_loss_pct,
                window_s: self.limits.loss_window_ms as f64 * 1e-3,
            });
        }
        if let (Some(limit), Some(floor)) = (self.delay_limit, self.rtt_floor.floor_ns(now))
            && floor > limit.as_nanos() as u64
        {
            self.monitor.raise(Trip::Delay {
                what: "the link round trip (its lowest over the last 50 ms)",
                delay_ms: floor as f64 * 1e-6,
                limit_ms: limit.as_secs_f64() * 1e3,
            });
        }
    }
}

/// The diagnostic build's `HSSV_LAG_TRIP=off`: both loop-delay watches log but never trip, so
/// that a run flies to its end for `scripts/lag-replay` (docs/rig-protocol.md §3).
#[cfg(feature = "lag-trace")]
fn lag_trip_off() -> bool {
    std::env::var_os("HSSV_LAG_TRIP").is_some_and(|v| v == "off")
}

/// Without the diagnostic build the loop-delay watches always trip.
#[cfg(not(feature = "lag-trace"))]
const fn lag_trip_off() -> bool {
    false
}

/// The window, negative and positive lag ranges in steps: lags down to −(allowance + 5 ms)
/// (below that the round trip alone exceeds the allowance) and up to [`MAX_LAG_S`].
fn lag_window_steps(allowance: Duration, h: f64, window_s: f64) -> (usize, usize, usize) {
    let steps = |s: f64| (s / h).ceil().max(1.0) as usize;
    (steps(window_s), steps(allowance.as_secs_f64() + 0.005), steps(MAX_LAG_S))
}

/// The flight computer must protect the rig by itself (docs/rig-protocol.md §2): a watchdog
/// no slower than `limits.max_fc_watchdog_ms`, reported in STATUS. A watchdog latched by an
/// earlier run (or a runner that died) is released with RESET, and connecting waits until
/// STATUS shows it released.
fn check_watchdog(link: &mut LinkClient, cfg: &RigConfig) -> Result<()> {
    let max = cfg.limits.max_fc_watchdog_ms as f64;
    let Some(s) = link.latest() else { return Ok(()) };
    let wd = s.status.watchdog_ms;
    if !(wd.is_finite() && wd > 0.0) {
        return Err(config_err(format!(
            "the flight computer at {} reports no watchdog time in STATUS: a rig must neutralise its \
             surfaces and stop the gust by itself within {max} ms (limits.max_fc_watchdog_ms) when hssv goes silent",
            link.peer()
        )));
    }
    if wd > max {
        return Err(config_err(format!(
            "the flight computer's watchdog is {wd} ms, slower than the {max} ms allowed (limits.max_fc_watchdog_ms)"
        )));
    }
    let deadline = Instant::now() + Duration::from_millis(cfg.link.connect_timeout_ms);
    while link.latest().is_some_and(|s| s.status.status & fc_status::WATCHDOG != 0) {
        if Instant::now() >= deadline {
            return Err(config_err(format!(
                "the flight computer's watchdog stayed latched after RESET for {} ms",
                cfg.link.connect_timeout_ms
            )));
        }
        link.send(Message::Reset(Reset { t_s: f64::NAN }));
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}

impl TransducerBackend for RigBackend {
    /// Servo mode: sends the command to the servo controller. Flight-computer mode: the
    /// flight computer commands the surfaces itself; a heartbeat is sent instead.
    fn command(&mut self, t: f64, cmd: Surfaces) {
        if !self.may_command(t) {
            return;
        }
        // A command beyond the rig's limits is never sent: the monitor trips instead.
        if self.monitor.command(t, cmd).is_err() {
            self.safe_stop_now(t);
            return;
        }
        match self.mode {
            LinkMode::Servo => {
                self.send(Message::ServoCommand(ServoCommand { t_s: t, cav: cmd.cav, fin: cmd.fin }))
            }
            LinkMode::FlightComputer => self.send(Message::Heartbeat(Heartbeat { t_s: t })),
        }
    }

    /// Sends the gust setting; resent from `read` while the status does not confirm it.
    fn set_gust(&mut self, t: f64, gust: Gust) {
        if gust.on && !self.may_command(t) {
            return;
        }
        if self.safed {
            return;
        }
        self.gust = gust;
        self.send_gust(t, Instant::now());
    }

    /// The newest record and link status (never waits); a heartbeat when one is due.
    #[inline]
    fn read(&mut self, t: f64) -> Reading {
        let now = Instant::now();
        if !self.safed && now.saturating_duration_since(self.last_sent) >= self.heartbeat {
            self.send(Message::Heartbeat(Heartbeat { t_s: t }));
        }
        if let Some(s) = self.rdt.latest() {
            self.record_at = Some(s.received);
            let at_ns = self.clock_ns(s.received);
            self.sample_clock.add(at_ns, s.record.ft_sequence);
            let r = &mut self.reading;
            if s.record.status != r.status {
                let status = s.record.status;
                r.status = status;
                self.push(BackendEvent::Status { source: EventSource::Transducer, status });
            }
            self.reading.counts = s.record.counts;
            let age = now.saturating_duration_since(s.received);
            self.age_hist.add(age.as_secs_f64() * 1e6);
            let stale = age > Duration::from_millis(self.limits.stale_ms);
            match (stale, self.stale_since) {
                (true, None) => {
                    self.stale_since = Some(s.received);
                    self.push(BackendEvent::Stale {
                        source: EventSource::Transducer,
                        age_s: age.as_secs_f64(),
                    });
                }
                (false, Some(since)) => {
                    self.stale_since = None;
                    let gap_s = s.received.saturating_duration_since(since).as_secs_f64();
                    self.push(BackendEvent::Resumed { source: EventSource::Transducer, gap_s });
                }
                _ => {}
            }
        }
        if let Some(l) = self.link.latest() {
            let st = l.status;
            self.link_at = Some(l.received);
            if l.rtt_ns > 0 && self.last_ack != Some(st.ack_sequence) {
                self.last_ack = Some(st.ack_sequence);
                self.rtt_hist.add(l.rtt_ns as f64 * 1e-3);
                self.rtt_floor.add(now, l.rtt_ns);
            }
            // A value no rig can report trips the run (naming it) and never reaches the loop:
            // the reading keeps the last valid one.
            let max = self.monitor.limits().max_deflection;
            let checks = [
                ("measured cavitator position", st.pos_cav, PLAUSIBLE * max.cav),
                ("measured fin position", st.pos_fin, PLAUSIBLE * max.fin),
                ("gust flow angle", st.gust_angle, MAX_FLOW_ANGLE),
            ];
            match checks.iter().find(|(_, v, lim)| v.is_nan() || v.abs() > *lim) {
                Some(&(what, v, lim)) => {
                    self.monitor.raise(Trip::RigValue {
                        source: "flight computer",
                        what,
                        value_deg: v.to_degrees(),
                        limit_deg: lim.to_degrees(),
                    });
                }
                None => {
                    self.reading.surfaces = Surfaces { cav: st.pos_cav, fin: st.pos_fin };
                    self.reading.gust_angle = st.gust_angle;
                }
            }
            if st.status != self.fc_status {
                self.fc_status = st.status;
                self.push(BackendEvent::Status { source: EventSource::Link, status: st.status });
            }
            let age = now.saturating_duration_since(l.received);
            let stale = age > Duration::from_millis(self.limits.link_stale_ms);
            match (stale, self.link_stale_since) {
                (true, None) => {
                    self.link_stale_since = Some(l.received);
                    self.push(BackendEvent::Stale { source: EventSource::Link, age_s: age.as_secs_f64() });
                }
                (false, Some(since)) => {
                    self.link_stale_since = None;
                    let gap_s = l.received.saturating_duration_since(since).as_secs_f64();
                    self.push(BackendEvent::Resumed { source: EventSource::Link, gap_s });
                }
                _ => {}
            }
            let g = self.gust;
            let differs = st.gust_on != g.on || (g.on && st.gust_frequency_hz != g.frequency_hz);
            if differs
                && self.gust_sent_at.is_some_and(|at| now - at >= self.gust_retry)
                && (!g.on || self.may_command(t))
                && !self.safed
            {
                self.send_gust(t, now);
            }
        }
        if self.limits.max_force_n.is_some() || self.limits.max_torque_nm.is_some() {
            let w = self.mount.to_body(&self.reading.counts);
            let (f, tq) = (w.force.norm(), w.torque.norm());
            let over = self.limits.max_force_n.is_some_and(|m| f > m)
                || self.limits.max_torque_nm.is_some_and(|m| tq > m);
            if over && !self.overload {
                self.push(BackendEvent::Overload { force_n: f, torque_nm: tq });
            }
            self.overload = over;
        }
        self.watch_transport(now);
        self.watch_lag(now);
        self.watch_clock(now);
        self.reading
    }

    /// The safety monitor on the newest reading: record and status ages, saturation,
    /// status words, overload (untared); a command refused earlier is reported here too.
    #[inline]
    fn check(&mut self, _t: f64) -> Option<Trip> {
        let now = Instant::now();
        let age = |at: Option<Instant>| at.map_or(Duration::MAX, |a| now.saturating_duration_since(a));
        let inputs = Inputs {
            record_age: age(self.record_at),
            link_age: age(self.link_at),
            counts: self.reading.counts,
            transducer_status: self.reading.status,
            link_status: self.fc_status,
            wrench: self.mount.to_body(&self.reading.counts),
            checksum_errors: self.link.stats().checksum_errors,
        };
        self.monitor.check(&inputs)
    }

    fn safe_stop(&mut self, t: f64) {
        self.safe_stop_now(t);
    }

    fn drain_events(&mut self, out: &mut dyn FnMut(BackendEvent)) {
        for e in self.pending.iter_mut().take(self.n_pending) {
            if let Some(e) = e.take() {
                out(e);
            }
        }
        self.n_pending = 0;
        let (r, l) = (self.rdt.stats(), self.link.stats());
        let (pr, pl) = (self.reported.rdt, self.reported.link);
        let (tr, ln) = (EventSource::Transducer, EventSource::Link);
        let deltas = [
            (r.lost.saturating_sub(pr.lost), BackendEvent::Lost { source: tr, count: 0 }),
            (r.reordered.saturating_sub(pr.reordered), BackendEvent::Reordered { source: tr, count: 0 }),
            (r.duplicated.saturating_sub(pr.duplicated), BackendEvent::Duplicated { source: tr, count: 0 }),
            (r.malformed.saturating_sub(pr.malformed), BackendEvent::Malformed { source: tr, count: 0 }),
            (r.starts_sent.saturating_sub(pr.starts_sent), BackendEvent::StartRetries { count: 0 }),
            (l.lost.saturating_sub(pl.lost), BackendEvent::Lost { source: ln, count: 0 }),
            (l.reordered.saturating_sub(pl.reordered), BackendEvent::Reordered { source: ln, count: 0 }),
            (l.duplicated.saturating_sub(pl.duplicated), BackendEvent::Duplicated { source: ln, count: 0 }),
            (l.malformed.saturating_sub(pl.malformed), BackendEvent::Malformed { source: ln, count: 0 }),
            (l.checksum_errors.saturating_sub(pl.checksum_errors), BackendEvent::ChecksumErrors { count: 0 }),
            (r.foreign.saturating_sub(pr.foreign), BackendEvent::Foreign { source: tr, count: 0 }),
            (l.foreign.saturating_sub(pl.foreign), BackendEvent::Foreign { source: ln, count: 0 }),
        ];
        for (n, e) in deltas {
            if n == 0 {
                continue;
            }
            out(match e {
                BackendEvent::Lost { source, .. } => BackendEvent::Lost { source, count: n },
                BackendEvent::Reordered { source, .. } => BackendEvent::Reordered { source, count: n },
                BackendEvent::Duplicated { source, .. } => BackendEvent::Duplicated { source, count: n },
                BackendEvent::Malformed { source, .. } => BackendEvent::Malformed { source, count: n },
                BackendEvent::StartRetries { .. } => BackendEvent::StartRetries { count: n },
                BackendEvent::Foreign { source, .. } => BackendEvent::Foreign { source, count: n },
                _ => BackendEvent::ChecksumErrors { count: n },
            });
        }
        let sat = r.saturated_records.saturating_sub(pr.saturated_records);
        if sat > 0 {
            out(BackendEvent::Saturated { count: sat, counts: self.rdt.last_saturated() });
        }
        // A stream that stopped altogether: `read` only sees ages of records that arrived.
        if self.stale_since.is_none()
            && let Some(at) = self.rdt.last_record_at()
        {
            let age = at.elapsed();
            if age > Duration::from_millis(self.limits.stale_ms) {
                self.stale_since = Some(at);
                out(BackendEvent::Stale { source: EventSource::Transducer, age_s: age.as_secs_f64() });
            }
        }
        self.reported = Reported { rdt: r, link: l };
    }
}

/// However a rig run ends (finished, refused, error, panic): surfaces to neutral, gust off.
impl Drop for RigBackend {
    fn drop(&mut self) {
        self.safe_stop_now(f64::NAN);
    }
}

/// Reads the box's active calibration from its configuration page and refuses, with both
/// sets of figures, when it does not scale counts as the mount (the vehicle file, or the
/// rig's overrides) does: forces decoded with the wrong counts per unit would fly the
/// vehicle on wrong loads without any other check noticing.
pub fn check_calibration(cfg: &RigConfig, mount: &Mount) -> Result<crate::netft_http::ConfigPage> {
    let addr = cfg.transducer_http_addr()?;
    let timeout = Duration::from_millis(cfg.transducer.connect_timeout_ms);
    let page = crate::netft_http::read_config(addr, timeout)?;
    let (cpf, cpt) = (page.counts_per_newton()?, page.counts_per_newton_metre()?);
    let differs = |a: f64, b: f64| (a - b).abs() > 1e-6 * a.abs().max(b.abs());
    if differs(cpf, mount.counts_per_force) || differs(cpt, mount.counts_per_torque) {
        let overridden =
            cfg.transducer.counts_per_force.is_some() || cfg.transducer.counts_per_torque.is_some();
        let source = if overridden { "the rig's [transducer] overrides" } else { "the vehicle file" };
        return Err(model::error::config_err(format!(
            "rig: refused: the Net F/T at {addr} reports calibration #{} ({}) with {} counts/{} = {cpf} counts/N \
             and {} counts/{} = {cpt} counts/N m, but {source} says counts_per_force = {} and \
             counts_per_torque = {}; select the matching calibration on the box or correct the file",
            page.calibration_index,
            page.calibration_serial,
            page.counts_per_force,
            page.force_unit,
            page.counts_per_torque,
            page.torque_unit,
            mount.counts_per_force,
            mount.counts_per_torque,
        )));
    }
    Ok(page)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor(origin: Instant) -> RttFloor {
        RttFloor { origin, bucket: 0, min_ns: [u64::MAX; 2] }
    }

    /// Feeds the sweeps' departing lags in order; the run's length after each.
    fn runs(lags: &[Option<f64>]) -> Vec<usize> {
        let mut d = Departures::new();
        lags.iter().map(|&l| d.record(l, LAG_RISE_MS, LAG_FALL_MS, LAG_SPREAD_MS)).collect()
    }

    #[test]
    fn a_scattered_step_cluster_does_not_trip_the_loop_delay_while_a_steady_climb_does() {
        // A step's transient in a logged nominal Fig. 12 run (52, 58, 66, 66, 56 ms), continued
        // by as scattered lags: every sweep departs, all within 26 ms of each other (which the
        // spread alone let trip), but the lags fall back by 10–22 ms or jump by 14 ms and more.
        let cluster = [52.0, 58.0, 66.0, 66.0, 56.0, 70.0, 48.0, 62.0, 76.0, 60.0, 50.0, 68.0].map(Some);
        assert_eq!(runs(&cluster), [1, 2, 3, 4, 1, 1, 1, 1, 1, 1, 1, 1]);
        // A logged 40 ms/s ramp's first departing sweeps, one of them not departing: the eighth
        // departing sweep trips, not one before.
        let ramp = [
            Some(40.0),
            Some(42.0),
            Some(42.0),
            None,
            Some(44.0),
            Some(46.0),
            Some(48.0),
            Some(46.0),
            Some(46.0),
        ];
        let n = runs(&ramp);
        assert_eq!(n, [1, 2, 3, 0, 4, 5, 6, 7, 8]);
        assert!(n[..8].iter().all(|&n| n < LAG_SWEEPS_BEYOND) && n[8] >= LAG_SWEEPS_BEYOND, "{n:?}");
        // Later in a logged ramp the estimate climbs fast and dips: still one run.
        assert_eq!(runs(&[44.0, 50.0, 58.0, 64.0, 68.0, 70.0, 66.0, 62.0].map(Some))[7], 8);
        // A jump breaks the run, and only the newest twelve sweeps count.
        let mut jump = vec![Some(40.0); 7];
        jump.extend([Some(60.0), Some(60.0), Some(50.0)]);
        assert_eq!(runs(&jump)[7..], [1, 2, 1]);
        let mut old = vec![Some(40.0); 7];
        old.extend([None; 11]);
        old.push(Some(40.0));
        assert_eq!(runs(&old)[18], 1, "seven departing sweeps, all older than the newest twelve");
    }

    #[test]
    fn the_round_trip_beside_the_force_lag_does_not_lapse_before_a_buckets_first_echo() {
        // Echoes every 10 ms (the heartbeat), 300 µs each: the current bucket is empty for up
        // to 10 ms after each 25 ms boundary, where the floor of the watch lapses.
        let t0 = Instant::now();
        let mut f = floor(t0);
        let ms = |m: u64| t0 + Duration::from_millis(m);
        assert_eq!(f.newest_ns(), None, "no echo yet: no round trip");
        for m in [0, 10, 20, 30, 40] {
            f.add(ms(m), 300_000);
        }
        assert_eq!(f.floor_ns(ms(45)), Some(300_000));
        // 51 ms: bucket 2 has begun, its first echo comes at 50 + a heartbeat.
        assert_eq!(f.floor_ns(ms(51)), None, "the watch's floor waits for the bucket's first echo");
        assert_eq!(f.newest_ns(), Some(300_000), "the loop-delay estimate keeps the newest round trip");
        f.add(ms(52), 400_000);
        assert_eq!(f.newest_ns(), Some(300_000), "the lowest of the newest two buckets");
        // A link silent for several buckets: only what came after it counts.
        f.add(ms(200), 900_000);
        assert_eq!(f.newest_ns(), Some(900_000));
    }
}
