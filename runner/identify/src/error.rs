//! The identification's error type: a recording that lacks what identification needs, or
//! the lower crates' errors (the model's, the recording reader's) kept whole.

/// What can go wrong identifying from recordings.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A recording that reads but lacks what identification needs; names the file.
    #[error("recording: {0}")]
    Recording(String),
    /// A recording that cannot be read.
    #[error(transparent)]
    Record(#[from] record::Error),
    /// A value, vehicle or file refused, or a fit that failed.
    #[error(transparent)]
    Model(#[from] model::Error),
}

/// Shorthand for results of the identification.
pub type Result<T> = std::result::Result<T, Error>;
