//! The severity of a logged line, shared by the loop's telemetry and the recording's
//! `foxglove.Log` messages (the values are foxglove's).

/// Severity of a `foxglove.Log` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}

impl Level {
    /// The stored name: info, warning or error.
    pub fn name(self) -> &'static str {
        match self {
            Self::Info => "info",
            Self::Warning => "warning",
            Self::Error => "error",
        }
    }
}
