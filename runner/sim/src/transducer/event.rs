//! Faults and state changes a backend reports to the loop (which forwards them to
//! telemetry): plain `Copy` values, so draining them never allocates.

/// Which part of the rig an event is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventSource {
    /// The force transducer's RDT stream.
    Transducer,
    /// The flight-computer / servo / gust-generator link.
    Link,
}

impl EventSource {
    /// A short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Transducer => "transducer",
            Self::Link => "link",
        }
    }
}

/// One event; counts are since the previous drain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BackendEvent {
    /// Records or packets never received (gaps in the sequence numbers).
    Lost {
        source: EventSource,
        count: u64,
    },
    /// Arrived after a newer one.
    Reordered {
        source: EventSource,
        count: u64,
    },
    Duplicated {
        source: EventSource,
        count: u64,
    },
    /// Datagrams that were not valid protocol messages (wrong length, magic, version …).
    Malformed {
        source: EventSource,
        count: u64,
    },
    /// Datagrams from another address or port than the device's (spoofed or stray); dropped.
    Foreign {
        source: EventSource,
        count: u64,
    },
    /// Link packets whose CRC-32 did not match.
    ChecksumErrors {
        count: u64,
    },
    /// The device's status word changed (0: healthy again).
    Status {
        source: EventSource,
        status: u32,
    },
    /// No data for `age_s` seconds (raised once when the stream goes stale).
    Stale {
        source: EventSource,
        age_s: f64,
    },
    /// Data again after a stale period of `gap_s` seconds.
    Resumed {
        source: EventSource,
        gap_s: f64,
    },
    /// Records with a count at the saturation limit; `counts` is the newest such record's.
    Saturated {
        count: u64,
        counts: crate::transducer::Counts,
    },
    /// The untared load went above a configured limit (raised once per excursion).
    Overload {
        force_n: f64,
        torque_nm: f64,
    },
    /// The start command was sent again because no data came.
    StartRetries {
        count: u64,
    },
}

impl BackendEvent {
    /// Severity in the run's events: data resumed is information, every fault a warning.
    pub fn level(&self) -> crate::level::Level {
        match self {
            Self::Resumed { .. } => crate::level::Level::Info,
            _ => crate::level::Level::Warning,
        }
    }
}

impl std::fmt::Display for BackendEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Lost { source, count } => write!(f, "{}: {count} lost", source.name()),
            Self::Reordered { source, count } => write!(f, "{}: {count} reordered", source.name()),
            Self::Duplicated { source, count } => write!(f, "{}: {count} duplicated", source.name()),
            Self::Malformed { source, count } => write!(f, "{}: {count} malformed datagrams", source.name()),
            Self::Foreign { source, count } => write!(
                f,
                "{}: {count} datagrams from another address or port dropped (spoofed or stray)",
                source.name()
            ),
            Self::ChecksumErrors { count } => write!(f, "link: {count} checksum errors"),
            Self::Status { source: EventSource::Link, status } => {
                write!(f, "{}: status {}", EventSource::Link.name(), crate::safety::FcStatus(status))
            }
            Self::Status { source, status } => write!(f, "{}: status 0x{status:08x}", source.name()),
            Self::Stale { source, age_s } => {
                write!(f, "{}: stale, no data for {:.1} ms", source.name(), age_s * 1e3)
            }
            Self::Resumed { source, gap_s } => {
                write!(f, "{}: resumed after {:.1} ms", source.name(), gap_s * 1e3)
            }
            Self::Saturated { count, counts } => {
                write!(f, "transducer: {count} saturated records, last {counts:?}")
            }
            Self::Overload { force_n, torque_nm } => {
                write!(f, "transducer: overload, |F| = {force_n:.1} N, |T| = {torque_nm:.2} N m")
            }
            Self::StartRetries { count } => write!(f, "transducer: start command resent {count} times"),
        }
    }
}
