//! The coordinator of remote agents (design decision 7 (ARCHITECTURE.md)): leases claimed
//! in one transaction, heartbeats, operator aborts, chunked recording uploads, reports
//! judged against their runs' plans, the reaper of lapsed leases, and what a restart makes
//! of runs left running. The server mounts its routes and implements [`Queue`] for it; this
//! crate holds no HTTP and no SQL (the store's calls are its only queries).

mod config;
mod coordinator;
pub mod ends;
mod judge;
mod queue;
pub mod recovery;

pub use api::agents as protocol;
pub use config::{AgentsConfig, InvalidAgents};
pub use coordinator::*;
pub use queue::{Gate, GateRefused, Queue};
