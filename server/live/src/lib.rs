//! The live fan-out (design decision 3 (ARCHITECTURE.md)): what viewers see of runs while
//! they fly. [`Hub`] serves run status and each run's telemetry over `/api/v1/live`;
//! [`foxglove`] the same runs to Foxglove clients. The loop's [`LiveSink`] never waits on
//! either. The server hands in upgraded WebSockets, a run-status lookup and a [`Revoked`]
//! future, and reads [`Counters`] for its `/metrics`; this crate holds no store and no routes.

pub mod counters;
pub mod foxglove;
pub mod hub;
pub mod revoked;
pub mod time;

pub use counters::{Counters, Counts};
pub use hub::*;
pub use revoked::Revoked;
