//! The supercavitating vehicle's physics and control (docs/model.md): the vehicle and its
//! forces, trim, linearisation and discretisation, the controllers, the actuator, delay and
//! noise models, and the closed-loop analysis. Pure computation: no files but presets and
//! named configuration files, no threads, no sockets.

pub mod actuator;
pub mod analysis;
pub mod controller;
pub mod delay;
pub mod discretize;
pub mod error;
pub mod hash;
pub mod linearize;
pub mod mount;
pub mod noise;
pub mod numeric;
pub mod provenance;
pub mod report;
pub mod scalar;
pub mod trim;
pub mod vehicle;

pub use error::{Error, Result};
