//! The campaign crate's integration tests: the paper's maneuver end to end, and runs on the
//! rig emulator with injected faults.
#![allow(clippy::unwrap_used)]

mod finite_overrides;
mod gust_restart;
mod paper_maneuver;
mod rig_faults;
