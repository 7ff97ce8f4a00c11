//! The recording's error type: a file that is not the recording it should be, or the
//! model's errors (a file that cannot be read or written) underneath.

/// What can go wrong writing or reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A recording that could not be written or read (other than an I/O error); names the file.
    #[error("recording: {0}")]
    Format(String),
    /// A recording's file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A file that could not be read or written, or a configuration the recording holds refused.
    #[error(transparent)]
    Model(#[from] model::Error),
}

/// Shorthand for results of the recording.
pub type Result<T> = std::result::Result<T, Error>;
