//! The hssv runner: the supercavitating vehicle's physics (spec `hssv-model.md`),
//! trim and linearisation, and (in later modules) control, backends, the hybrid
//! loop, metrics and recording. No HTTP and no SQL live here.

pub mod actuator;
pub mod error;
pub mod linearize;
pub mod report;
pub mod scalar;
pub mod transducer;
pub mod trim;
pub mod vehicle;

pub use error::{Error, Result};
