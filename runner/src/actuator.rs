//! The surface servo (spec §8): a second-order actuator with position and rate limits.

use serde::{Deserialize, Serialize};

/// Servo dynamics: ω²/(s² + 2ζωs + ω²) on the command; limits come from the vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Natural frequency ω, rad/s (default 35, estimate).
    #[serde(default = "default_omega")]
    pub omega_rad_s: f64,
    /// Damping ratio ζ (default 0.7, estimate).
    #[serde(default = "default_zeta")]
    pub zeta: f64,
}

fn default_omega() -> f64 {
    35.0
}
fn default_zeta() -> f64 {
    0.7
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self { omega_rad_s: default_omega(), zeta: default_zeta() }
    }
}
