//! Shared by the integration tests: the real `hssv serve` ([`server`]) and the rig emulator
//! process ([`rig`]).

pub mod rig;
pub mod server;
