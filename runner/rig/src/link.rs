//! The flight-computer link ("HSLK" version 1, `docs/rig-protocol.md`): small UDP
//! messages between the runner and the flight computer / servo controller / gust
//! generator, big-endian, each with a sequence number, a sender timestamp and a
//! CRC-32. Decoding never panics: every byte string is a [`Packet`] or a [`LinkError`].

/// "HSLK": the first four bytes of every packet.
pub const MAGIC: u32 = 0x4853_4C4B;
/// The protocol version this code speaks.
pub const VERSION: u8 = 1;
/// Bytes before the payload: magic, version, type, payload length, sequence, timestamp.
pub const HEADER_LEN: usize = 20;
/// Bytes of the CRC-32 after the payload.
pub const CRC_LEN: usize = 4;
/// The largest packet this code builds or accepts, bytes.
pub const MAX_PACKET: usize = 512;
/// The link's default UDP port on the flight computer.
pub const LINK_PORT: u16 = 49160;

/// Message type codes.
pub mod kind {
    /// Runner → flight computer: the vehicle state (flight-computer mode).
    pub const STATE: u8 = 0x01;
    /// Runner → servo controller: surface deflection commands (controller in the runner).
    pub const SERVO_COMMAND: u8 = 0x02;
    /// Runner → gust generator: on/off, amplitude, frequency.
    pub const GUST_COMMAND: u8 = 0x03;
    /// Runner → flight computer: "I am here" (asks for status, feeds the watchdog).
    pub const HEARTBEAT: u8 = 0x04;
    /// Runner → flight computer: release a latched watchdog.
    pub const RESET: u8 = 0x05;
    /// Flight computer → runner: commands, measured servo positions, gust state, status.
    pub const STATUS: u8 = 0x10;
}

/// Bits of the flight computer's status word (0 is healthy).
pub mod fc_status {
    /// No runner message within the watchdog time: surfaces commanded to neutral, gust off.
    pub const WATCHDOG: u32 = 1 << 0;
    /// A servo reports a fault (or its position is not measured).
    pub const SERVO_FAULT: u32 = 1 << 1;
    /// The gust generator reports a fault.
    pub const GUST_FAULT: u32 = 1 << 2;
    /// Flight-computer mode: the controller is not running (e.g. no fresh state).
    pub const CONTROLLER_FAULT: u32 = 1 << 3;
    /// Emergency stop pressed.
    pub const ESTOP: u32 = 1 << 4;
}

/// The vehicle state the runner sends the flight computer every step (angles rad).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StateMsg {
    /// Run time, s.
    pub t_s: f64,
    pub theta: f64,
    pub q: f64,
    pub u: f64,
    pub w: f64,
    pub theta_ref: f64,
}

/// Surface commands, rad (absolute deflections).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoCommand {
    /// Run time the command was issued at, s.
    pub t_s: f64,
    pub cav: f64,
    pub fin: f64,
}

/// The gust generator's setting.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GustCommand {
    /// Run time, s.
    pub t_s: f64,
    pub on: bool,
    /// Flow-angle amplitude at the fins, rad.
    pub amplitude: f64,
    pub frequency_hz: f64,
}

/// What the flight computer reports (angles rad).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Status {
    /// The flight computer's own clock, s since it started.
    pub t_s: f64,
    /// [`fc_status`] bits; 0 is healthy.
    pub status: u32,
    /// 0: servo mode (the runner commands the surfaces); 1: flight-computer mode.
    pub mode: u8,
    /// Sequence number of the last runner packet received.
    pub ack_sequence: u32,
    /// Timestamp of that packet, echoed (ns, the runner's clock).
    pub echo_timestamp_ns: u64,
    /// Deflections the servos are being commanded to.
    pub cmd_cav: f64,
    pub cmd_fin: f64,
    /// Measured servo positions.
    pub pos_cav: f64,
    pub pos_fin: f64,
    pub gust_on: bool,
    pub gust_amplitude: f64,
    pub gust_frequency_hz: f64,
    /// The gust generator's flow angle at the fins now.
    pub gust_angle: f64,
    /// The tunnel's flow speed, m/s (NaN when the sender's payload has no such field).
    pub tunnel_speed_m_s: f64,
    /// The flight computer's watchdog time, ms (NaN when the sender's payload has no such field).
    pub watchdog_ms: f64,
}

/// A heartbeat: run time, s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Heartbeat {
    pub t_s: f64,
}

/// Releases the flight computer's latched watchdog: run time, s (NaN before a run).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reset {
    pub t_s: f64,
}

/// One message of the link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    State(StateMsg),
    ServoCommand(ServoCommand),
    GustCommand(GustCommand),
    Heartbeat(Heartbeat),
    Reset(Reset),
    Status(Status),
}

impl Message {
    /// The type code.
    pub fn kind(&self) -> u8 {
        match self {
            Self::State(_) => kind::STATE,
            Self::ServoCommand(_) => kind::SERVO_COMMAND,
            Self::GustCommand(_) => kind::GUST_COMMAND,
            Self::Heartbeat(_) => kind::HEARTBEAT,
            Self::Reset(_) => kind::RESET,
            Self::Status(_) => kind::STATUS,
        }
    }

    /// Payload bytes of this version.
    pub fn payload_len(&self) -> usize {
        payload_len(self.kind()).unwrap_or(0)
    }
}

/// Payload bytes of a type in this version, or `None` for an unknown type.
pub fn payload_len(kind: u8) -> Option<usize> {
    match kind {
        kind::STATE => Some(48),
        kind::SERVO_COMMAND => Some(24),
        kind::GUST_COMMAND => Some(28),
        kind::HEARTBEAT | kind::RESET => Some(8),
        kind::STATUS => Some(100),
        _ => None,
    }
}

/// The shortest payload a receiver accepts: STATUS before the tunnel speed was added (84).
fn min_payload_len(kind: u8) -> Option<usize> {
    if kind == kind::STATUS { Some(84) } else { payload_len(kind) }
}

/// A message with its header fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Packet {
    /// Per-sender counter, +1 per packet, wrapping.
    pub sequence: u32,
    /// Sender's monotonic clock, ns.
    pub timestamp_ns: u64,
    pub message: Message,
}

/// Why bytes are not a valid packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkError {
    /// Shorter than a header and a CRC, or longer than [`MAX_PACKET`].
    Length(usize),
    BadMagic(u32),
    /// A version this code does not speak.
    Version(u8),
    /// The header's payload length disagrees with the datagram's size.
    PayloadLength {
        declared: usize,
        actual: usize,
    },
    /// The CRC-32 does not match: the packet was damaged.
    Checksum {
        expected: u32,
        computed: u32,
    },
    /// A type this version does not know (the CRC was good).
    UnknownType(u8),
    /// A payload shorter than its type needs.
    ShortPayload {
        kind: u8,
        len: usize,
    },
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Length(n) => {
                write!(f, "link packet of {n} bytes (must be {} to {MAX_PACKET})", HEADER_LEN + CRC_LEN)
            }
            Self::BadMagic(m) => write!(f, "link packet magic 0x{m:08x} is not 0x{MAGIC:08x} (\"HSLK\")"),
            Self::Version(v) => {
                write!(f, "link protocol version {v} is not supported (this is version {VERSION})")
            }
            Self::PayloadLength { declared, actual } => {
                write!(f, "link header declares {declared} payload bytes, the packet has {actual}")
            }
            Self::Checksum { expected, computed } => {
                write!(f, "link packet CRC-32 0x{expected:08x} does not match the computed 0x{computed:08x}")
            }
            Self::UnknownType(k) => write!(f, "link message type 0x{k:02x} is unknown"),
            Self::ShortPayload { kind, len } => {
                write!(f, "link message type 0x{kind:02x} needs a longer payload than {len} bytes")
            }
        }
    }
}

impl std::error::Error for LinkError {}

/// CRC-32 (IEEE 802.3, as zlib's `crc32`) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytes);
    h.finalize()
}

/// A bounded big-endian writer over a fixed buffer.
struct W<'a> {
    b: &'a mut [u8],
    at: usize,
}

impl W<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.b[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
    }
    fn f64(&mut self, v: f64) {
        self.put(&v.to_bits().to_be_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_be_bytes());
    }
}

/// A big-endian reader; the caller checked the length first.
struct R<'a> {
    b: &'a [u8],
    at: usize,
}

impl R<'_> {
    fn take<const K: usize>(&mut self) -> [u8; K] {
        let mut out = [0u8; K];
        if let Some(s) = self.b.get(self.at..self.at + K) {
            out.copy_from_slice(s);
        }
        self.at += K;
        out
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(u64::from_be_bytes(self.take()))
    }
    fn u32(&mut self) -> u32 {
        u32::from_be_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_be_bytes(self.take())
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
}

impl Packet {
    /// Writes the packet into `out` and returns its length in bytes.
    pub fn encode(&self, out: &mut [u8; MAX_PACKET]) -> usize {
        let len = self.message.payload_len();
        let mut w = W { b: out, at: 0 };
        w.u32(MAGIC);
        w.put(&[VERSION, self.message.kind()]);
        w.put(&(len as u16).to_be_bytes());
        w.u32(self.sequence);
        w.put(&self.timestamp_ns.to_be_bytes());
        match self.message {
            Message::State(s) => {
                for v in [s.t_s, s.theta, s.q, s.u, s.w, s.theta_ref] {
                    w.f64(v);
                }
            }
            Message::ServoCommand(c) => {
                for v in [c.t_s, c.cav, c.fin] {
                    w.f64(v);
                }
            }
            Message::GustCommand(g) => {
                w.f64(g.t_s);
                w.u32(u32::from(g.on));
                w.f64(g.amplitude);
                w.f64(g.frequency_hz);
            }
            Message::Heartbeat(h) => w.f64(h.t_s),
            Message::Reset(r) => w.f64(r.t_s),
            Message::Status(s) => {
                w.f64(s.t_s);
                w.u32(s.status);
                w.put(&[s.mode, u8::from(s.gust_on), 0, 0]);
                w.u32(s.ack_sequence);
                w.put(&s.echo_timestamp_ns.to_be_bytes());
                for v in [
                    s.cmd_cav,
                    s.cmd_fin,
                    s.pos_cav,
                    s.pos_fin,
                    s.gust_amplitude,
                    s.gust_frequency_hz,
                    s.gust_angle,
                    s.tunnel_speed_m_s,
                    s.watchdog_ms,
                ] {
                    w.f64(v);
                }
            }
        }
        let end = w.at;
        let crc = crc32(&out[..end]);
        out[end..end + CRC_LEN].copy_from_slice(&crc.to_be_bytes());
        end + CRC_LEN
    }

    /// Parses one datagram. A payload longer than this version's is accepted and its
    /// extra bytes ignored (room for compatible additions).
    pub fn decode(b: &[u8]) -> Result<Self, LinkError> {
        let n = b.len();
        if !(HEADER_LEN + CRC_LEN..=MAX_PACKET).contains(&n) {
            return Err(LinkError::Length(n));
        }
        let mut r = R { b, at: 0 };
        let magic = r.u32();
        if magic != MAGIC {
            return Err(LinkError::BadMagic(magic));
        }
        let (version, kind) = (r.u8(), r.u8());
        if version != VERSION {
            return Err(LinkError::Version(version));
        }
        let declared = usize::from(u16::from_be_bytes(r.take()));
        let actual = n - HEADER_LEN - CRC_LEN;
        if declared != actual {
            return Err(LinkError::PayloadLength { declared, actual });
        }
        let expected = u32::from_be_bytes([b[n - 4], b[n - 3], b[n - 2], b[n - 1]]);
        let computed = crc32(&b[..n - CRC_LEN]);
        if expected != computed {
            return Err(LinkError::Checksum { expected, computed });
        }
        let sequence = r.u32();
        let timestamp_ns = r.u64();
        let need = min_payload_len(kind).ok_or(LinkError::UnknownType(kind))?;
        if actual < need {
            return Err(LinkError::ShortPayload { kind, len: actual });
        }
        let message = match kind {
            kind::STATE => Message::State(StateMsg {
                t_s: r.f64(),
                theta: r.f64(),
                q: r.f64(),
                u: r.f64(),
                w: r.f64(),
                theta_ref: r.f64(),
            }),
            kind::SERVO_COMMAND => {
                Message::ServoCommand(ServoCommand { t_s: r.f64(), cav: r.f64(), fin: r.f64() })
            }
            kind::GUST_COMMAND => {
                let t_s = r.f64();
                let on = r.u32() & 1 == 1;
                Message::GustCommand(GustCommand { t_s, on, amplitude: r.f64(), frequency_hz: r.f64() })
            }
            kind::HEARTBEAT => Message::Heartbeat(Heartbeat { t_s: r.f64() }),
            kind::RESET => Message::Reset(Reset { t_s: r.f64() }),
            _ => {
                let t_s = r.f64();
                let status = r.u32();
                let [mode, gust_on, _, _] = r.take::<4>();
                Message::Status(Status {
                    t_s,
                    status,
                    mode,
                    ack_sequence: r.u32(),
                    echo_timestamp_ns: r.u64(),
                    cmd_cav: r.f64(),
                    cmd_fin: r.f64(),
                    pos_cav: r.f64(),
                    pos_fin: r.f64(),
                    gust_on: gust_on & 1 == 1,
                    gust_amplitude: r.f64(),
                    gust_frequency_hz: r.f64(),
                    gust_angle: r.f64(),
                    tunnel_speed_m_s: if actual >= 92 { r.f64() } else { f64::NAN },
                    watchdog_ms: if actual >= 100 { r.f64() } else { f64::NAN },
                })
            }
        };
        Ok(Self { sequence, timestamp_ns, message })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::noise::Rng;

    pub(crate) fn examples() -> Vec<Packet> {
        let p = |sequence, message| Packet { sequence, timestamp_ns: 1_234_567_890, message };
        vec![
            p(
                1,
                Message::State(StateMsg {
                    t_s: 1.5,
                    theta: 0.05,
                    q: -0.1,
                    u: 4.39,
                    w: 0.01,
                    theta_ref: 0.0873,
                }),
            ),
            p(2, Message::ServoCommand(ServoCommand { t_s: 1.5, cav: 0.0436, fin: -0.01 })),
            p(
                3,
                Message::GustCommand(GustCommand {
                    t_s: 2.0,
                    on: true,
                    amplitude: 0.01745,
                    frequency_hz: 0.5,
                }),
            ),
            p(4, Message::Heartbeat(Heartbeat { t_s: 2.5 })),
            p(
                u32::MAX,
                Message::Status(Status {
                    t_s: 10.0,
                    status: fc_status::WATCHDOG,
                    mode: 1,
                    ack_sequence: 2,
                    echo_timestamp_ns: 99,
                    cmd_cav: 0.01,
                    cmd_fin: 0.0,
                    pos_cav: 0.009,
                    pos_fin: 0.0,
                    gust_on: true,
                    gust_amplitude: 0.0175,
                    gust_frequency_hz: 0.5,
                    gust_angle: -0.003,
                    tunnel_speed_m_s: 4.39,
                    watchdog_ms: 100.0,
                }),
            ),
            p(5, Message::Reset(Reset { t_s: 3.0 })),
        ]
    }

    #[test]
    fn every_message_round_trips() {
        let mut buf = [0u8; MAX_PACKET];
        for p in examples() {
            let n = p.encode(&mut buf);
            assert_eq!(n, HEADER_LEN + p.message.payload_len() + CRC_LEN);
            assert_eq!(Packet::decode(&buf[..n]), Ok(p));
        }
    }

    /// The byte-by-byte example of docs/rig-protocol.md.
    #[test]
    fn the_documented_servo_command_bytes() {
        let p = Packet {
            sequence: 7,
            timestamp_ns: 1_000_000,
            message: Message::ServoCommand(ServoCommand { t_s: 0.025, cav: 0.05, fin: 0.0 }),
        };
        let mut buf = [0u8; MAX_PACKET];
        let n = p.encode(&mut buf);
        let hex: String = buf[..n].iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "48534c4b010200180000000700000000000f4240\
             3f9999999999999a3fa999999999999a00000000000000001c8835f2"
        );
        // The CRC is zlib's crc32 of everything before it.
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn damage_is_detected_and_named() {
        let mut buf = [0u8; MAX_PACKET];
        let p = examples()[1];
        let n = p.encode(&mut buf);
        for i in 0..n {
            let mut d = buf;
            d[i] ^= 0x10;
            assert!(Packet::decode(&d[..n]).is_err(), "flipped byte {i} went unnoticed");
        }
        let mut d = buf;
        d[25] ^= 1;
        assert!(matches!(Packet::decode(&d[..n]), Err(LinkError::Checksum { .. })));
        d = buf;
        d[4] = 2;
        assert_eq!(Packet::decode(&d[..n]), Err(LinkError::Version(2)));
        assert!(Packet::decode(&buf[..n - 1]).is_err());
        assert_eq!(Packet::decode(&buf[..10]), Err(LinkError::Length(10)));
        // A longer payload with a good CRC is accepted (a compatible addition).
        let mut long = buf;
        long[7] = 28;
        long[n - 4..n].fill(0xaa);
        let crc = crc32(&long[..n]);
        long[n..n + 4].copy_from_slice(&crc.to_be_bytes());
        assert_eq!(Packet::decode(&long[..n + 4]), Ok(p));
        // An unknown type with a good CRC.
        let mut u = buf;
        u[5] = 0x7f;
        let crc = crc32(&u[..n - 4]);
        u[n - 4..n].copy_from_slice(&crc.to_be_bytes());
        assert_eq!(Packet::decode(&u[..n]), Err(LinkError::UnknownType(0x7f)));
        // A version-1 STATUS from before the tunnel speed (84 bytes) reads with the speed unknown.
        let st = examples()[4];
        let n = st.encode(&mut buf);
        let mut old = buf;
        old[7] = 84;
        let crc = crc32(&old[..n - 20]);
        old[n - 20..n - 16].copy_from_slice(&crc.to_be_bytes());
        let Ok(Packet { message: Message::Status(s), .. }) = Packet::decode(&old[..n - 16]) else { panic!() };
        assert!(s.tunnel_speed_m_s.is_nan() && s.watchdog_ms.is_nan() && s.gust_angle == -0.003);
        // One from before the watchdog time (92 bytes) reads with the watchdog unknown.
        let mut v92 = buf;
        v92[7] = 92;
        let crc = crc32(&v92[..n - 12]);
        v92[n - 12..n - 8].copy_from_slice(&crc.to_be_bytes());
        let Ok(Packet { message: Message::Status(s), .. }) = Packet::decode(&v92[..n - 8]) else { panic!() };
        assert!(s.tunnel_speed_m_s == 4.39 && s.watchdog_ms.is_nan());
        let e = LinkError::Checksum { expected: 1, computed: 2 }.to_string();
        assert!(e.contains("CRC-32"), "{e}");
    }

    /// Fuzz: random bytes, and valid packets with random damage, never panic.
    #[test]
    fn random_bytes_never_panic() {
        let mut rng = Rng::new(77);
        let mut buf = [0u8; MAX_PACKET + 8];
        let valid = examples();
        let mut enc = [0u8; MAX_PACKET];
        let mut accepted = 0;
        for i in 0..200_000 {
            let len = if i % 3 == 0 {
                let p = valid[i % valid.len()];
                let n = p.encode(&mut enc);
                buf[..n].copy_from_slice(&enc[..n]);
                for _ in 0..(rng.next_u64() % 3) {
                    let at = (rng.next_u64() as usize) % n;
                    buf[at] = rng.next_u64() as u8;
                }
                n
            } else {
                let len = (rng.next_u64() as usize) % buf.len();
                for b in &mut buf[..len] {
                    *b = rng.next_u64() as u8;
                }
                if len >= 8 && i % 2 == 0 {
                    buf[..4].copy_from_slice(&MAGIC.to_be_bytes());
                    buf[4] = VERSION;
                    buf[6..8].copy_from_slice(&(len.saturating_sub(24) as u16).to_be_bytes());
                }
                len
            };
            if let Ok(p) = Packet::decode(&buf[..len]) {
                accepted += 1;
                let n = p.encode(&mut enc);
                // NaN payloads keep their bits, so the re-encoding is identical.
                assert_eq!(&enc[..n], &buf[..n]);
            }
        }
        assert!(accepted > 10_000, "{accepted}");
    }
}
