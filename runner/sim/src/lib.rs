//! The hybrid loop and what it flies: the transducer backend trait and the simulated
//! transducer, the plants, the per-step safety monitor, the pacer, the metrics and the
//! verdict. The loop never allocates per step, never waits on a reader and never runs
//! script code.

pub mod check;
pub mod engine;
pub mod envelope;
pub mod level;
pub mod metrics;
#[allow(unsafe_code)]
pub mod pacer;
pub mod plant;
pub mod safety;
pub mod transducer;
pub mod verdict;
