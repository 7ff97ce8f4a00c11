//! The runner's end of the flight-computer link: sends commands, state and heartbeats
//! from the loop's thread (encoded on the stack, no allocation), and receives the
//! flight computer's status on its own thread into a [`SeqSlot`].

use crate::link::{LinkError, MAX_PACKET, Message, Packet, Status};
use crate::sequence::SequenceTracker;
use crate::slot::{SeqSlot, pack, unpack};
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The newest status and when it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkSample {
    pub status: Status,
    /// The packet's sequence number.
    pub sequence: u32,
    pub received: Instant,
    /// The newest round trip measured from an echo, ns (0: none yet).
    pub rtt_ns: u64,
}

/// Running totals of the link (since it opened).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub sent: u64,
    pub send_errors: u64,
    /// Valid status packets received.
    pub received: u64,
    /// Packets whose CRC-32 did not match.
    pub checksum_errors: u64,
    /// Packets with a wrong length, magic, version, or an unexpected type.
    pub malformed: u64,
    pub lost: u64,
    pub reordered: u64,
    pub duplicated: u64,
    /// Time from sending a packet to the first status acknowledging it: last and worst, ns.
    pub ack_latency_last_ns: u64,
    pub ack_latency_max_ns: u64,
    /// Datagrams from another address or port than the flight computer's; dropped.
    pub foreign: u64,
}

#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    send_errors: AtomicU64,
    received: AtomicU64,
    checksum_errors: AtomicU64,
    malformed: AtomicU64,
    lost: AtomicU64,
    reordered: AtomicU64,
    duplicated: AtomicU64,
    ack_last: AtomicU64,
    ack_max: AtomicU64,
    foreign: AtomicU64,
}

struct Shared {
    newest: SeqSlot<15>,
    stop: AtomicBool,
    epoch: Instant,
    counters: Counters,
}

/// The link client. Sending and `latest` never block on the peer (the socket has a 2 ms
/// write timeout; UDP sends to a live interface return at once).
pub struct LinkClient {
    socket: UdpSocket,
    peer: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    sequence: u32,
    buf: [u8; MAX_PACKET],
}

fn io_err(peer: SocketAddr, e: std::io::Error) -> model::Error {
    model::Error::Io { path: format!("flight-computer link {peer}"), source: e }
}

impl LinkClient {
    /// Binds and starts the receiver thread. The socket is not connected: a connected
    /// socket lets the kernel drop datagrams from any other source silently; the receiver
    /// keeps only `peer`'s and counts the rest ([`LinkStats::foreign`]).
    pub fn open(peer: SocketAddr, bind: SocketAddr) -> model::Result<Self> {
        let socket = UdpSocket::bind(bind).map_err(|e| io_err(peer, e))?;
        socket.set_read_timeout(Some(Duration::from_millis(10))).map_err(|e| io_err(peer, e))?;
        socket.set_write_timeout(Some(Duration::from_millis(2))).map_err(|e| io_err(peer, e))?;
        let rx = socket.try_clone().map_err(|e| io_err(peer, e))?;
        let shared = Arc::new(Shared {
            newest: SeqSlot::default(),
            stop: AtomicBool::new(false),
            epoch: Instant::now(),
            counters: Counters::default(),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("link-rx".into())
            .spawn(move || receive(rx, peer, &s))
            .map_err(|e| io_err(peer, e))?;
        Ok(Self { socket, peer, shared, thread: Some(thread), sequence: 0, buf: [0; MAX_PACKET] })
    }

    /// Sends one message with the next sequence number; returns that number. A failed
    /// send is counted, not returned (the next command supersedes it).
    #[inline]
    pub fn send(&mut self, message: Message) -> u32 {
        self.sequence = self.sequence.wrapping_add(1);
        let timestamp_ns = u64::try_from(self.shared.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let p = Packet { sequence: self.sequence, timestamp_ns, message };
        let n = p.encode(&mut self.buf);
        let c = &self.shared.counters;
        match self.socket.send_to(&self.buf[..n], self.peer) {
            Ok(_) => c.sent.fetch_add(1, Ordering::Relaxed),
            Err(_) => c.send_errors.fetch_add(1, Ordering::Relaxed),
        };
        self.sequence
    }

    /// Waits (before a run) until a status arrived, sending `hello` every 50 ms.
    pub fn wait_for_status(&mut self, timeout: Duration, hello: Message) -> model::Result<()> {
        let deadline = Instant::now() + timeout;
        let mut next_hello = Instant::now();
        while self.latest().is_none() {
            let now = Instant::now();
            if now >= deadline {
                let e = std::io::Error::new(
                    ErrorKind::TimedOut,
                    format!(
                        "no flight-computer status within {} ms ({} packets sent, {} checksum errors)",
                        timeout.as_millis(),
                        self.stats().sent,
                        self.stats().checksum_errors
                    ),
                );
                return Err(io_err(self.peer, e));
            }
            if now >= next_hello {
                self.send(hello);
                next_hello = now + Duration::from_millis(50);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// The newest status, if any arrived yet. Never blocks.
    #[inline]
    pub fn latest(&self) -> Option<LinkSample> {
        let (w, version) = self.shared.newest.load()?;
        if version == 0 {
            return None;
        }
        let f = f64::from_bits;
        let (status, flags) = unpack(w[1]);
        let (ack_sequence, sequence) = unpack(w[2]);
        Some(LinkSample {
            status: Status {
                t_s: f(w[0]),
                status,
                mode: (flags >> 8) as u8,
                ack_sequence,
                echo_timestamp_ns: w[3],
                cmd_cav: f(w[4]),
                cmd_fin: f(w[5]),
                pos_cav: f(w[6]),
                pos_fin: f(w[7]),
                gust_on: flags & 1 == 1,
                gust_amplitude: f(w[8]),
                gust_frequency_hz: f(w[9]),
                gust_angle: f(w[10]),
                tunnel_speed_m_s: f(w[12]),
                watchdog_ms: f(w[14]),
            },
            sequence,
            received: self.shared.epoch + Duration::from_nanos(w[11]),
            rtt_ns: w[13],
        })
    }

    /// The totals so far.
    pub fn stats(&self) -> LinkStats {
        let c = &self.shared.counters;
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LinkStats {
            sent: g(&c.sent),
            send_errors: g(&c.send_errors),
            received: g(&c.received),
            checksum_errors: g(&c.checksum_errors),
            malformed: g(&c.malformed),
            lost: g(&c.lost),
            reordered: g(&c.reordered),
            duplicated: g(&c.duplicated),
            ack_latency_last_ns: g(&c.ack_last),
            ack_latency_max_ns: g(&c.ack_max),
            foreign: g(&c.foreign),
        }
    }

    /// The flight computer's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }
}

impl Drop for LinkClient {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn receive(socket: UdpSocket, peer: SocketAddr, sh: &Shared) {
    let c = &sh.counters;
    let mut buf = [0u8; MAX_PACKET + 1];
    let mut tracker = SequenceTracker::new();
    let mut last_ack: Option<u32> = None;
    let mut rtt_ns = 0u64;
    while !sh.stop.load(Ordering::Acquire) {
        let n = match socket.recv_from(&mut buf) {
            Ok((n, from)) if crate::rdt_client::same_peer(from, peer) => n,
            Ok(_) => {
                c.foreign.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Err(e) => {
                if !matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                continue;
            }
        };
        let now_ns = u64::try_from(sh.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let p = match Packet::decode(&buf[..n]) {
            Ok(p) => p,
            Err(LinkError::Checksum { .. }) => {
                c.checksum_errors.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Err(_) => {
                c.malformed.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        // A status word with bits no version defines is garbage, not a status: malformed.
        let Message::Status(s) = p.message else {
            c.malformed.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        if s.status & sim::safety::FC_STATUS_UNDEFINED != 0 {
            c.malformed.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        c.received.fetch_add(1, Ordering::Relaxed);
        let verdict = tracker.observe(p.sequence);
        let st = tracker.stats();
        c.lost.store(st.lost, Ordering::Relaxed);
        c.reordered.store(st.reordered, Ordering::Relaxed);
        c.duplicated.store(st.duplicated, Ordering::Relaxed);
        if !verdict.is_newest() {
            continue;
        }
        if last_ack != Some(s.ack_sequence) && s.echo_timestamp_ns <= now_ns && s.echo_timestamp_ns > 0 {
            let lat = now_ns - s.echo_timestamp_ns;
            rtt_ns = lat;
            c.ack_last.store(lat, Ordering::Relaxed);
            c.ack_max.fetch_max(lat, Ordering::Relaxed);
        }
        last_ack = Some(s.ack_sequence);
        let b = f64::to_bits;
        sh.newest.store(&[
            b(s.t_s),
            pack(s.status, (u32::from(s.mode) << 8) | u32::from(s.gust_on)),
            pack(s.ack_sequence, p.sequence),
            s.echo_timestamp_ns,
            b(s.cmd_cav),
            b(s.cmd_fin),
            b(s.pos_cav),
            b(s.pos_fin),
            b(s.gust_amplitude),
            b(s.gust_frequency_hz),
            b(s.gust_angle),
            now_ns,
            b(s.tunnel_speed_m_s),
            rtt_ns,
            b(s.watchdog_ms),
        ]);
    }
}
