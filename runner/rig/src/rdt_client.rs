//! The Net F/T client: starts the stream (resending the start command while no data
//! comes), receives on its own thread, tracks `rdt_sequence`, and keeps only the newest
//! record in a [`SeqSlot`] the loop copies without waiting. Sends stop when dropped.

use crate::config::RdtMode;
use crate::rdt::{MAX_DATAGRAM, RdtCommand, RdtRecord, RdtRequest, records};
use crate::sequence::SequenceTracker;
use crate::slot::{SeqSlot, pack, unpack};
use sim::transducer::Counts;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How to reach and drive the transducer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RdtClientConfig {
    /// The Net F/T's address (port 49152 on a real box).
    pub peer: SocketAddr,
    /// The local address to bind.
    pub bind: SocketAddr,
    pub mode: RdtMode,
    /// Resend the start command after this long without a record.
    pub start_retry: Duration,
    /// A count at or beyond ± this is saturated.
    pub saturation_counts: i32,
}

/// The newest record and when it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RdtSample {
    pub record: RdtRecord,
    /// When the datagram holding it was received.
    pub received: Instant,
    /// How many times the newest record was replaced so far (changes with every new one).
    pub version: u64,
}

/// Running totals of the client (since it started).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RdtStats {
    pub datagrams: u64,
    pub records: u64,
    /// Datagrams that were not whole records.
    pub malformed: u64,
    pub lost: u64,
    pub duplicated: u64,
    pub reordered: u64,
    /// Records too far behind the newest to place; dropped.
    pub too_old: u64,
    pub restarts: u64,
    /// Start commands sent, the first included.
    pub starts_sent: u64,
    /// Records with a non-zero status word.
    pub bad_status_records: u64,
    /// Records with a count at the saturation limit.
    pub saturated_records: u64,
    pub receive_errors: u64,
    /// Datagrams from another address or port than the transducer's; dropped.
    pub foreign: u64,
}

#[derive(Default)]
struct Counters {
    datagrams: AtomicU64,
    records: AtomicU64,
    malformed: AtomicU64,
    lost: AtomicU64,
    duplicated: AtomicU64,
    reordered: AtomicU64,
    too_old: AtomicU64,
    restarts: AtomicU64,
    starts_sent: AtomicU64,
    bad_status_records: AtomicU64,
    saturated_records: AtomicU64,
    receive_errors: AtomicU64,
    foreign: AtomicU64,
}

struct Shared {
    newest: SeqSlot<6>,
    last_saturated: SeqSlot<3>,
    stop: AtomicBool,
    epoch: Instant,
    counters: Counters,
}

/// The transducer client. `latest` and `stats` never block.
pub struct RdtClient {
    socket: UdpSocket,
    cfg: RdtClientConfig,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

fn io_err(peer: SocketAddr, e: std::io::Error) -> model::Error {
    model::Error::Io { path: format!("transducer {peer}"), source: e }
}

impl RdtClient {
    /// Binds, starts the receiver thread (which sends the start command) and returns at once.
    pub fn start(cfg: RdtClientConfig) -> model::Result<Self> {
        // Not connected: a connected socket lets the kernel drop datagrams from any other
        // source silently; the receiver filters by source itself and counts what it drops.
        let socket = UdpSocket::bind(cfg.bind).map_err(|e| io_err(cfg.peer, e))?;
        let poll = (cfg.start_retry / 4).clamp(Duration::from_millis(1), Duration::from_millis(20));
        socket.set_read_timeout(Some(poll)).map_err(|e| io_err(cfg.peer, e))?;
        socket.set_write_timeout(Some(Duration::from_millis(5))).map_err(|e| io_err(cfg.peer, e))?;
        let rx = socket.try_clone().map_err(|e| io_err(cfg.peer, e))?;
        let shared = Arc::new(Shared {
            newest: SeqSlot::default(),
            last_saturated: SeqSlot::default(),
            stop: AtomicBool::new(false),
            epoch: Instant::now(),
            counters: Counters::default(),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("rdt-rx".into())
            .spawn(move || receive(rx, cfg, &s))
            .map_err(|e| io_err(cfg.peer, e))?;
        Ok(Self { socket, cfg, shared, thread: Some(thread) })
    }

    /// Waits (before a run, never in the loop) until a record arrived or `timeout` passed.
    pub fn wait_for_data(&self, timeout: Duration) -> model::Result<()> {
        let deadline = Instant::now() + timeout;
        while self.latest().is_none() {
            if Instant::now() >= deadline {
                let e = std::io::Error::new(
                    ErrorKind::TimedOut,
                    format!(
                        "no RDT record within {} ms after {} start command(s) (is the Net F/T on, \
                         streaming allowed and the address right?)",
                        timeout.as_millis(),
                        self.stats().starts_sent
                    ),
                );
                return Err(io_err(self.cfg.peer, e));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// The newest record, if any arrived yet. Never blocks.
    #[inline]
    pub fn latest(&self) -> Option<RdtSample> {
        let (w, version) = self.shared.newest.load()?;
        if version == 0 {
            return None;
        }
        let (rdt_sequence, ft_sequence) = unpack(w[0]);
        let (status, c0) = unpack(w[1]);
        let (c1, c2) = unpack(w[2]);
        let (c3, c4) = unpack(w[3]);
        let (c5, _) = unpack(w[4]);
        let counts = [c0, c1, c2, c3, c4, c5].map(|c| c as i32);
        Some(RdtSample {
            record: RdtRecord { rdt_sequence, ft_sequence, status, counts },
            received: self.shared.epoch + Duration::from_nanos(w[5]),
            version,
        })
    }

    /// When the newest record arrived (the stale-data watch).
    pub fn last_record_at(&self) -> Option<Instant> {
        self.latest().map(|s| s.received)
    }

    /// The counts of the newest saturated record (zeros if none).
    pub fn last_saturated(&self) -> Counts {
        let Some((w, _)) = self.shared.last_saturated.load() else { return [0; 6] };
        let p = |x: u64| {
            let (a, b) = unpack(x);
            [a as i32, b as i32]
        };
        let ([a, b], [c, d], [e, f]) = (p(w[0]), p(w[1]), p(w[2]));
        [a, b, c, d, e, f]
    }

    /// The totals so far.
    pub fn stats(&self) -> RdtStats {
        let c = &self.shared.counters;
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        RdtStats {
            datagrams: g(&c.datagrams),
            records: g(&c.records),
            malformed: g(&c.malformed),
            lost: g(&c.lost),
            duplicated: g(&c.duplicated),
            reordered: g(&c.reordered),
            too_old: g(&c.too_old),
            restarts: g(&c.restarts),
            starts_sent: g(&c.starts_sent),
            bad_status_records: g(&c.bad_status_records),
            saturated_records: g(&c.saturated_records),
            receive_errors: g(&c.receive_errors),
            foreign: g(&c.foreign),
        }
    }

    /// Sends "set software bias" (0x0042): the device zeroes its outputs at the present load.
    pub fn set_software_bias(&self) -> model::Result<()> {
        let req = RdtRequest::new(RdtCommand::SetSoftwareBias).encode();
        self.socket.send_to(&req, self.cfg.peer).map(|_| ()).map_err(|e| io_err(self.cfg.peer, e))
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &RdtClientConfig {
        &self.cfg
    }
}

impl Drop for RdtClient {
    /// Stops the receiver and tells the device to stop streaming (twice: it is UDP).
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        let stop = RdtRequest::new(RdtCommand::Stop).encode();
        for _ in 0..2 {
            let _ = self.socket.send_to(&stop, self.cfg.peer);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn start_request(mode: RdtMode) -> [u8; 8] {
    let command = match mode {
        RdtMode::Realtime => RdtCommand::StartRealtime,
        RdtMode::Buffered => RdtCommand::StartBuffered,
    };
    RdtRequest { command, sample_count: 0 }.encode()
}

/// Whether a datagram from `from` comes from `peer`: the same port and address, an IPv4
/// address and its IPv6-mapped form counted as one.
pub(crate) fn same_peer(from: SocketAddr, peer: SocketAddr) -> bool {
    let canon = |a: SocketAddr| match a.ip() {
        std::net::IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(a.ip(), std::net::IpAddr::V4),
        ip => ip,
    };
    from.port() == peer.port() && canon(from) == canon(peer)
}

fn is_saturated(c: &Counts, limit: i32) -> bool {
    c.iter().any(|&x| i64::from(x).abs() >= i64::from(limit))
}

/// The receiver thread: start, receive, track, publish; resend start while no data.
fn receive(socket: UdpSocket, cfg: RdtClientConfig, sh: &Shared) {
    let c = &sh.counters;
    let start = start_request(cfg.mode);
    let mut buf = [0u8; MAX_DATAGRAM];
    // Only a start command (below) restarts rdt_sequence.
    let mut tracker = SequenceTracker::explicit_restarts();
    let mut last_data: Option<Instant> = None;
    let mut last_start: Option<Instant> = None;
    while !sh.stop.load(Ordering::Acquire) {
        let now = Instant::now();
        let quiet = last_data.is_none_or(|t| now - t >= cfg.start_retry);
        if quiet && last_start.is_none_or(|t| now - t >= cfg.start_retry) {
            // A (re)started stream counts rdt_sequence from 1 again.
            tracker.reset();
            if socket.send_to(&start, cfg.peer).is_ok() {
                c.starts_sent.fetch_add(1, Ordering::Relaxed);
            }
            last_start = Some(now);
        }
        let n = match socket.recv_from(&mut buf) {
            Ok((n, from)) if same_peer(from, cfg.peer) => n,
            Ok(_) => {
                c.foreign.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Err(e) => {
                match e.kind() {
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted => {}
                    // ICMP port unreachable (reported on some systems): nobody listens (yet).
                    ErrorKind::ConnectionRefused => std::thread::sleep(Duration::from_millis(1)),
                    _ => {
                        c.receive_errors.fetch_add(1, Ordering::Relaxed);
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                continue;
            }
        };
        let received = Instant::now();
        c.datagrams.fetch_add(1, Ordering::Relaxed);
        let Ok(recs) = records(&buf[..n]) else {
            c.malformed.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        let mut newest = None;
        for r in recs {
            c.records.fetch_add(1, Ordering::Relaxed);
            if r.status != 0 {
                c.bad_status_records.fetch_add(1, Ordering::Relaxed);
            }
            if is_saturated(&r.counts, cfg.saturation_counts) {
                c.saturated_records.fetch_add(1, Ordering::Relaxed);
                let k = r.counts.map(|x| x as u32);
                sh.last_saturated.store(&[pack(k[0], k[1]), pack(k[2], k[3]), pack(k[4], k[5])]);
            }
            if tracker.observe(r.rdt_sequence).is_newest() {
                newest = Some(r);
            }
        }
        let s = tracker.stats();
        c.lost.store(s.lost, Ordering::Relaxed);
        c.duplicated.store(s.duplicated, Ordering::Relaxed);
        c.reordered.store(s.reordered, Ordering::Relaxed);
        c.too_old.store(s.too_old, Ordering::Relaxed);
        c.restarts.store(s.restarts, Ordering::Relaxed);
        if let Some(r) = newest {
            last_data = Some(received);
            let k = r.counts.map(|x| x as u32);
            let at = u64::try_from((received - sh.epoch).as_nanos()).unwrap_or(u64::MAX);
            sh.newest.store(&[
                pack(r.rdt_sequence, r.ft_sequence),
                pack(r.status, k[0]),
                pack(k[1], k[2]),
                pack(k[3], k[4]),
                pack(k[5], 0),
                at,
            ]);
        }
    }
}
