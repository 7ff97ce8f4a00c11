//! Fault injection for the emulator's outgoing packets: loss and reordering of the RDT
//! stream, delay and jitter on everything it sends, damaged checksums on the link.

use model::error::{Result, config_err};
use model::noise::Rng;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering as CmpOrdering;
use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Which faults to inject (all off by default). Times are from the first stream start.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Faults {
    /// RDT datagrams dropped, % (0–100).
    pub loss_pct: f64,
    /// Extra delay on every datagram sent (RDT and link status), ms.
    pub delay_ms: f64,
    /// Uniform random extra delay 0..jitter on every datagram sent, ms (reorders when larger than a period).
    pub jitter_ms: f64,
    /// The RDT stream stops for good after this many seconds of streaming.
    pub stall_after_s: Option<f64>,
    /// Counts pinned at i32::MAX on every axis after this many seconds.
    pub saturate_after_s: Option<f64>,
    /// The status word turns bad after this many seconds.
    pub bad_status_after_s: Option<f64>,
    /// The bad status word (default 0x80000000 when not given).
    pub bad_status_word: Option<u32>,
    /// Link status packets sent with a damaged byte (bad CRC), % (0–100).
    pub corrupt_pct: f64,
    /// RDT datagrams held back and sent after the next one, % (0–100).
    pub reorder_pct: f64,
    /// A burst of RDT loss (every datagram dropped) starts after this many seconds.
    pub loss_burst_after_s: Option<f64>,
    /// How long the loss burst lasts, ms (default 200 when a burst is asked for).
    pub loss_burst_ms: Option<f64>,
    /// The link goes silent (no more STATUS) after this many seconds.
    pub link_loss_after_s: Option<f64>,
    /// Every STATUS is sent damaged (bad CRC-32) after this many seconds.
    pub corrupt_after_s: Option<f64>,
    /// Loss, delay, jitter, reordering and corruption (`…_pct`, `…_ms`) start after this
    /// many seconds (default: from the start).
    pub faults_after_s: Option<f64>,
    /// An overload: `overload_n` newtons added along the sensor's z force axis after this many seconds.
    pub overload_after_s: Option<f64>,
    /// The overload's force, N (default 1000).
    pub overload_n: Option<f64>,
    /// A tare bias step: `bias_step_n` newtons added along the sensor's x force axis after this many seconds.
    pub bias_step_after_s: Option<f64>,
    /// The bias step's force, N (default 2).
    pub bias_step_n: Option<f64>,
    /// Flight-computer status bits (SERVO_FAULT 0x02, GUST_FAULT 0x04, CONTROLLER_FAULT 0x08,
    /// ESTOP 0x10; any other bit makes the STATUS garbage) reported after `fc_status_after_s`.
    pub fc_status_bits: Option<u32>,
    pub fc_status_after_s: Option<f64>,
    /// Extra delay on the force stream alone (every RDT datagram), ms.
    pub force_delay_ms: f64,
    /// The force stream's extra delay grows by this much per second from when the faults
    /// start (`faults_after_s`, or the first datagram), ms/s.
    pub force_delay_ramp_ms_per_s: f64,
    /// Extra delay on the link's status direction alone (every STATUS), ms.
    pub status_delay_ms: f64,
    /// Extra delay on the link's command direction alone: every runner packet takes effect
    /// (and is acknowledged) this much later, ms.
    pub command_delay_ms: f64,
    /// The measured cavitator position in STATUS becomes `bad_position_rad` after this many seconds.
    pub bad_position_after_s: Option<f64>,
    /// The bad measured position, rad (default NaN).
    pub bad_position_rad: Option<f64>,
    /// Every record's `ft_sequence` is 0 (a box or relay that does not fill the sample
    /// counter): the runner then watches the loop delay from the physics alone.
    pub frozen_ft_sequence: bool,
}

impl Faults {
    /// Checks every value, naming the field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("loss_pct", self.loss_pct),
            ("corrupt_pct", self.corrupt_pct),
            ("reorder_pct", self.reorder_pct),
        ] {
            if !(0.0..=100.0).contains(&v) {
                return Err(config_err(format!("emulator: faults.{name} must be 0 to 100 %, got {v}")));
            }
        }
        for (name, v) in [
            ("delay_ms", self.delay_ms),
            ("jitter_ms", self.jitter_ms),
            ("force_delay_ms", self.force_delay_ms),
            ("force_delay_ramp_ms_per_s", self.force_delay_ramp_ms_per_s),
            ("status_delay_ms", self.status_delay_ms),
            ("command_delay_ms", self.command_delay_ms),
        ] {
            if !(0.0..=10_000.0).contains(&v) {
                return Err(config_err(format!("emulator: faults.{name} must be 0 to 10000 ms, got {v}")));
            }
        }
        for (name, v) in [
            ("stall_after_s", self.stall_after_s),
            ("saturate_after_s", self.saturate_after_s),
            ("bad_status_after_s", self.bad_status_after_s),
            ("loss_burst_after_s", self.loss_burst_after_s),
            ("loss_burst_ms", self.loss_burst_ms),
            ("link_loss_after_s", self.link_loss_after_s),
            ("corrupt_after_s", self.corrupt_after_s),
            ("faults_after_s", self.faults_after_s),
            ("overload_after_s", self.overload_after_s),
            ("bias_step_after_s", self.bias_step_after_s),
            ("fc_status_after_s", self.fc_status_after_s),
            ("bad_position_after_s", self.bad_position_after_s),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(config_err(format!(
                    "emulator: faults.{name} must be a finite number >= 0 s, got {v}"
                )));
            }
        }
        for (name, v) in [("overload_n", self.overload_n), ("bias_step_n", self.bias_step_n)] {
            if let Some(v) = v
                && !(v.is_finite() && v.abs() <= 1e6)
            {
                return Err(config_err(format!(
                    "emulator: faults.{name} must be a force within ±1e6 N, got {v}"
                )));
            }
        }
        // Bits beyond 0x10 are allowed: garbage the runner must take for a malformed record.
        if self.fc_status_bits == Some(0) {
            return Err(config_err("emulator: faults.fc_status_bits must be non-zero (0 is healthy)"));
        }
        if self.fc_status_bits.is_some() != self.fc_status_after_s.is_some() {
            return Err(config_err(
                "emulator: faults.fc_status_bits and faults.fc_status_after_s go together",
            ));
        }
        if self.bad_status_word == Some(0) {
            return Err(config_err("emulator: faults.bad_status_word must be non-zero (0 is healthy)"));
        }
        Ok(())
    }
}

/// Which socket a packet leaves by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Channel {
    Rdt,
    Link,
}

struct Queued {
    due: Instant,
    order: u64,
    channel: Channel,
    dest: SocketAddr,
    bytes: Vec<u8>,
}

impl PartialEq for Queued {
    fn eq(&self, o: &Self) -> bool {
        (self.due, self.order) == (o.due, o.order)
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, o: &Self) -> Option<CmpOrdering> {
        Some(self.cmp(o))
    }
}
impl Ord for Queued {
    /// Reversed: the heap's top is the earliest.
    fn cmp(&self, o: &Self) -> CmpOrdering {
        (o.due, o.order).cmp(&(self.due, self.order))
    }
}

/// What the outbox did, for the emulator's statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OutboxStats {
    pub rdt_datagrams: u64,
    pub link_packets: u64,
    pub dropped: u64,
    pub reordered: u64,
    pub corrupted: u64,
    pub send_errors: u64,
}

/// Sends packets through the configured faults.
pub(super) struct Outbox {
    faults: Faults,
    rng: Rng,
    queue: BinaryHeap<Queued>,
    held: Option<(Instant, SocketAddr, Vec<u8>)>,
    order: u64,
    pub stats: OutboxStats,
    /// The percentage and delay faults apply (false before `faults_after_s`).
    pub active: bool,
    /// When the first packet went out with the faults active (the ramp's origin).
    active_since: Option<Instant>,
}

/// The force stream's ramped delay is capped here (a ramp left running), ms.
const MAX_RAMPED_DELAY_MS: f64 = 10_000.0;

/// How long a held-back datagram waits for a successor before it goes anyway.
const HOLD_MAX: Duration = Duration::from_millis(5);

impl Outbox {
    pub fn new(faults: Faults, rng: Rng) -> Self {
        let active = faults.faults_after_s.is_none();
        Self {
            faults,
            rng,
            queue: BinaryHeap::new(),
            held: None,
            order: 0,
            stats: OutboxStats::default(),
            active,
            active_since: None,
        }
    }

    fn chance(&mut self, pct: f64) -> bool {
        self.active && pct > 0.0 && self.rng.uniform() * 100.0 < pct
    }

    /// Sends `bytes` to `dest` by `channel`, through the faults.
    pub fn send(
        &mut self,
        socks: (&UdpSocket, &UdpSocket),
        channel: Channel,
        dest: SocketAddr,
        bytes: &[u8],
        now: Instant,
    ) {
        let mut bytes = bytes.to_vec();
        if channel == Channel::Rdt {
            if self.chance(self.faults.loss_pct) {
                self.stats.dropped += 1;
                return;
            }
            if self.held.is_none() && self.chance(self.faults.reorder_pct) {
                self.stats.reordered += 1;
                self.held = Some((now, dest, bytes));
                return;
            }
        } else if self.chance(self.faults.corrupt_pct) && bytes.len() > 24 {
            let at = 20 + (self.rng.next_u64() as usize) % (bytes.len() - 24);
            bytes[at] ^= 0x5a;
            self.stats.corrupted += 1;
        }
        self.queue_or_send(socks, channel, dest, bytes, now);
        if channel == Channel::Rdt
            && let Some((_, d, b)) = self.held.take()
        {
            self.queue_or_send(socks, Channel::Rdt, d, b, now);
        }
    }

    fn queue_or_send(
        &mut self,
        socks: (&UdpSocket, &UdpSocket),
        channel: Channel,
        dest: SocketAddr,
        bytes: Vec<u8>,
        now: Instant,
    ) {
        let extra = if self.active {
            let since = *self.active_since.get_or_insert(now);
            let f = &self.faults;
            let own = match channel {
                Channel::Rdt => (f.force_delay_ms
                    + f.force_delay_ramp_ms_per_s * now.saturating_duration_since(since).as_secs_f64())
                .min(MAX_RAMPED_DELAY_MS),
                Channel::Link => f.status_delay_ms,
            };
            f.delay_ms + own + f.jitter_ms * self.rng.uniform()
        } else {
            0.0
        };
        if extra <= 0.0 {
            self.transmit(socks, channel, dest, &bytes);
            return;
        }
        self.order += 1;
        let due = now + Duration::from_secs_f64(extra * 1e-3);
        self.queue.push(Queued { due, order: self.order, channel, dest, bytes });
    }

    fn transmit(
        &mut self,
        socks: (&UdpSocket, &UdpSocket),
        channel: Channel,
        dest: SocketAddr,
        bytes: &[u8],
    ) {
        let sock = if channel == Channel::Rdt { socks.0 } else { socks.1 };
        match sock.send_to(bytes, dest) {
            Ok(_) if channel == Channel::Rdt => self.stats.rdt_datagrams += 1,
            Ok(_) => self.stats.link_packets += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    /// Sends everything due by `now`; returns when the next queued packet is due.
    pub fn flush(&mut self, socks: (&UdpSocket, &UdpSocket), now: Instant) -> Option<Instant> {
        if let Some((at, _, _)) = &self.held
            && now - *at >= HOLD_MAX
            && let Some((_, d, b)) = self.held.take()
        {
            self.queue_or_send(socks, Channel::Rdt, d, b, now);
        }
        while self.queue.peek().is_some_and(|q| q.due <= now) {
            if let Some(q) = self.queue.pop() {
                self.transmit(socks, q.channel, q.dest, &q.bytes);
            }
        }
        let held_due = self.held.as_ref().map(|(at, _, _)| *at + HOLD_MAX);
        match (self.queue.peek().map(|q| q.due), held_due) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}
