//! The campaign's error type: what flying and recording a plan can fail with, each the
//! lower crate's own error kept whole, and the class that says whose fault it is.

use model::error::ErrorClass;

/// What can go wrong flying, recording or judging a plan.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The vehicle, controller, rig or loop refused or failed (a rig's socket included).
    #[error(transparent)]
    Model(#[from] model::Error),
    /// The plan, or an override given to it, refused.
    #[error(transparent)]
    Plan(#[from] plan::PlanError),
    /// The recording could not be written.
    #[error(transparent)]
    Record(#[from] record::Error),
}

impl Error {
    /// Whose fault the failure is: a rig or file that cannot be reached is the environment's.
    pub fn class(&self) -> ErrorClass {
        match self {
            Self::Model(e) => e.class(),
            Self::Record(record::Error::Model(e)) => e.class(),
            Self::Record(record::Error::Io { source, .. }) => ErrorClass::of_io(source),
            Self::Plan(_) | Self::Record(_) => ErrorClass::Input,
        }
    }
}

/// Shorthand for results of the campaign.
pub type Result<T> = std::result::Result<T, Error>;
