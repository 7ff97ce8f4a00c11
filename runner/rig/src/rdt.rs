//! The ATI Net F/T "RDT" protocol over UDP (docs/model.md §13): the 8-byte request and the
//! 36-byte record, big-endian. Decoding never panics: every byte string is either a
//! value or an [`RdtError`].

use sim::transducer::Counts;

/// The Net F/T's RDT port.
pub const RDT_PORT: u16 = 49152;
/// The header every request starts with.
pub const RDT_HEADER: u16 = 0x1234;
/// Bytes in a request.
pub const REQUEST_LEN: usize = 8;
/// Bytes in one record.
pub const RECORD_LEN: usize = 36;
/// Most records a datagram this client accepts may carry (a 1 KiB-ish buffered packet is
/// about 28; the limit only bounds the receive buffer).
pub const MAX_RECORDS_PER_DATAGRAM: usize = 40;
/// The receive buffer a datagram of [`MAX_RECORDS_PER_DATAGRAM`] records fits in, plus one
/// byte so an oversized datagram is seen as oversized rather than silently cut.
pub const MAX_DATAGRAM: usize = RECORD_LEN * MAX_RECORDS_PER_DATAGRAM + 1;

/// An RDT command code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RdtCommand {
    /// 0x0000: stop streaming.
    Stop,
    /// 0x0002: start real-time streaming (one record per datagram).
    StartRealtime,
    /// 0x0003: start buffered streaming (several records per datagram).
    StartBuffered,
    /// 0x0004: start multi-unit streaming (real-time records, synchronised across boxes).
    StartMultiUnit,
    /// 0x0041: reset the threshold latch of the monitor conditions.
    ResetThresholdLatch,
    /// 0x0042: set the software bias (zero the outputs at the current load).
    SetSoftwareBias,
    /// Any other code (the device has more; this client never sends them).
    Other(u16),
}

impl RdtCommand {
    /// The wire code.
    pub fn code(self) -> u16 {
        match self {
            Self::Stop => 0x0000,
            Self::StartRealtime => 0x0002,
            Self::StartBuffered => 0x0003,
            Self::StartMultiUnit => 0x0004,
            Self::ResetThresholdLatch => 0x0041,
            Self::SetSoftwareBias => 0x0042,
            Self::Other(c) => c,
        }
    }

    /// The command of a wire code.
    pub fn from_code(code: u16) -> Self {
        match code {
            0x0000 => Self::Stop,
            0x0002 => Self::StartRealtime,
            0x0003 => Self::StartBuffered,
            0x0004 => Self::StartMultiUnit,
            0x0041 => Self::ResetThresholdLatch,
            0x0042 => Self::SetSoftwareBias,
            c => Self::Other(c),
        }
    }
}

/// A request to the device: command and sample count (0 = until stopped).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RdtRequest {
    pub command: RdtCommand,
    pub sample_count: u32,
}

/// Why bytes are not a valid request or record datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RdtError {
    /// A request must be exactly 8 bytes; got this many.
    RequestLength(usize),
    /// The request header is not 0x1234.
    BadHeader(u16),
    /// A record datagram must be a non-zero multiple of 36 bytes (at most
    /// [`MAX_RECORDS_PER_DATAGRAM`] records); got this many.
    DatagramLength(usize),
}

impl std::fmt::Display for RdtError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::RequestLength(n) => write!(f, "RDT request must be {REQUEST_LEN} bytes, got {n}"),
            Self::BadHeader(h) => write!(f, "RDT request header must be 0x{RDT_HEADER:04x}, got 0x{h:04x}"),
            Self::DatagramLength(n) => write!(
                f,
                "RDT datagram must be 1 to {MAX_RECORDS_PER_DATAGRAM} records of {RECORD_LEN} bytes, got {n} bytes"
            ),
        }
    }
}

impl std::error::Error for RdtError {}

impl RdtRequest {
    /// A request with sample count 0 (until stopped; ignored by stop and bias).
    pub fn new(command: RdtCommand) -> Self {
        Self { command, sample_count: 0 }
    }

    /// The 8 wire bytes.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut b = [0u8; REQUEST_LEN];
        b[0..2].copy_from_slice(&RDT_HEADER.to_be_bytes());
        b[2..4].copy_from_slice(&self.command.code().to_be_bytes());
        b[4..8].copy_from_slice(&self.sample_count.to_be_bytes());
        b
    }

    /// Parses 8 wire bytes.
    pub fn decode(b: &[u8]) -> Result<Self, RdtError> {
        let b: &[u8; REQUEST_LEN] = b.try_into().map_err(|_| RdtError::RequestLength(b.len()))?;
        let header = u16::from_be_bytes([b[0], b[1]]);
        if header != RDT_HEADER {
            return Err(RdtError::BadHeader(header));
        }
        Ok(Self {
            command: RdtCommand::from_code(u16::from_be_bytes([b[2], b[3]])),
            sample_count: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

/// One record: sequence numbers, status word and the six counts in sensor axes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RdtRecord {
    /// Position in this output stream: 1 for the first record after a start command.
    pub rdt_sequence: u32,
    /// The device's internal sample counter (runs across streams).
    pub ft_sequence: u32,
    /// Status word; 0 is healthy.
    pub status: u32,
    /// Fx, Fy, Fz, Tx, Ty, Tz in counts.
    pub counts: Counts,
}

#[inline]
fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

impl RdtRecord {
    /// Writes the 36 wire bytes into `out`.
    pub fn encode_into(&self, out: &mut [u8; RECORD_LEN]) {
        out[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        out[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        out[8..12].copy_from_slice(&self.status.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            out[12 + 4 * i..16 + 4 * i].copy_from_slice(&c.to_be_bytes());
        }
    }

    /// The 36 wire bytes.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        self.encode_into(&mut b);
        b
    }

    /// Parses exactly 36 wire bytes.
    #[inline]
    pub fn decode(b: &[u8; RECORD_LEN]) -> Self {
        Self {
            rdt_sequence: be_u32(b, 0),
            ft_sequence: be_u32(b, 4),
            status: be_u32(b, 8),
            counts: std::array::from_fn(|i| be_u32(b, 12 + 4 * i) as i32),
        }
    }
}

/// The records of one datagram, in order; an error for a length that is not 1 to
/// [`MAX_RECORDS_PER_DATAGRAM`] whole records.
pub fn records(datagram: &[u8]) -> Result<impl Iterator<Item = RdtRecord> + '_, RdtError> {
    let n = datagram.len();
    if n == 0 || !n.is_multiple_of(RECORD_LEN) || n / RECORD_LEN > MAX_RECORDS_PER_DATAGRAM {
        return Err(RdtError::DatagramLength(n));
    }
    Ok(datagram.chunks_exact(RECORD_LEN).map(|c| {
        // chunks_exact yields RECORD_LEN-byte slices only.
        let arr: &[u8; RECORD_LEN] = c.try_into().unwrap_or(&[0; RECORD_LEN]);
        RdtRecord::decode(arr)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::noise::Rng;

    #[test]
    fn request_bytes_are_as_ati_documents() {
        let r = RdtRequest { command: RdtCommand::StartBuffered, sample_count: 0x0102_0304 };
        assert_eq!(r.encode(), [0x12, 0x34, 0x00, 0x03, 0x01, 0x02, 0x03, 0x04]);
        assert_eq!(RdtRequest::new(RdtCommand::SetSoftwareBias).encode(), [0x12, 0x34, 0, 0x42, 0, 0, 0, 0]);
        assert_eq!(RdtRequest::decode(&r.encode()), Ok(r));
        assert_eq!(RdtRequest::decode(&[0x12, 0x35, 0, 2, 0, 0, 0, 0]), Err(RdtError::BadHeader(0x1235)));
        assert_eq!(RdtRequest::decode(&[0x12, 0x34, 0]), Err(RdtError::RequestLength(3)));
        let other = RdtRequest::decode(&[0x12, 0x34, 0x00, 0x11, 0, 0, 0, 9]).unwrap();
        assert_eq!(other.command, RdtCommand::Other(0x11));
        for c in [0u16, 2, 3, 0x42, 0x99] {
            assert_eq!(RdtCommand::from_code(c).code(), c);
        }
    }

    #[test]
    fn record_round_trips_and_is_big_endian() {
        let r = RdtRecord {
            rdt_sequence: 1,
            ft_sequence: 0xdead_beef,
            status: 0x8000_0000,
            counts: [1, -1, i32::MAX, i32::MIN, 0, 256],
        };
        let b = r.encode();
        assert_eq!(&b[0..4], &[0, 0, 0, 1]);
        assert_eq!(&b[4..8], &[0xde, 0xad, 0xbe, 0xef]);
        assert_eq!(&b[16..20], &[0xff, 0xff, 0xff, 0xff]);
        assert_eq!(&b[32..36], &[0, 0, 1, 0]);
        assert_eq!(RdtRecord::decode(&b), r);
    }

    #[test]
    fn multi_record_datagrams_split_in_order() {
        let mut d = Vec::new();
        for k in 0..5u32 {
            let r = RdtRecord { rdt_sequence: 10 + k, counts: [k as i32; 6], ..Default::default() };
            d.extend_from_slice(&r.encode());
        }
        let got: Vec<_> = records(&d).unwrap().map(|r| r.rdt_sequence).collect();
        assert_eq!(got, [10, 11, 12, 13, 14]);
        for bad in [0, 35, 37, 71, RECORD_LEN * (MAX_RECORDS_PER_DATAGRAM + 1)] {
            let v = vec![0u8; bad];
            assert_eq!(records(&v).err(), Some(RdtError::DatagramLength(bad)), "{bad}");
        }
    }

    /// Fuzz: any byte string decodes to a value or an error, never a panic; valid decodes re-encode identically.
    #[test]
    fn random_bytes_never_panic() {
        let mut rng = Rng::new(0x5eed);
        let mut buf = vec![0u8; MAX_DATAGRAM + 40];
        for i in 0..200_000 {
            let len = match i % 4 {
                0 => (rng.next_u64() % 16) as usize,
                1 => RECORD_LEN * (1 + (rng.next_u64() % 3) as usize),
                _ => (rng.next_u64() % buf.len() as u64) as usize,
            };
            for b in &mut buf[..len] {
                *b = rng.next_u64() as u8;
            }
            if i % 7 == 0 && len >= 2 {
                buf[0] = 0x12;
                buf[1] = 0x34;
            }
            let bytes = &buf[..len];
            if let Ok(r) = RdtRequest::decode(bytes) {
                assert_eq!(&r.encode()[..], bytes);
            }
            if let Ok(it) = records(bytes) {
                let mut again = Vec::with_capacity(len);
                for r in it {
                    again.extend_from_slice(&r.encode());
                }
                assert_eq!(&again[..], bytes);
            }
        }
    }
}
