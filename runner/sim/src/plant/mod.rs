//! What the loop flies (design decision 2 (ARCHITECTURE.md)): a `Plant` takes surface commands and
//! returns the vehicle's motion each step. The hybrid plant integrates the linear
//! model with measured forces from a transducer backend (sim or rig); the
//! nonlinear plant is the prediction (docs/model.md §3, RK4).

pub(crate) mod actuation;
mod hybrid;
mod linear;
mod nonlinear;

pub use hybrid::HybridPlant;
pub use linear::LinearPlant;
pub use nonlinear::NonlinearPlant;

use crate::transducer::{BackendEvent, Counts, Gust, SurfaceForces};
use model::vehicle::{State, Surfaces};

/// Everything one step of a plant makes known: the motion and what produced it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// Absolute state (trim plus deviation): u, w (m/s), q (rad/s), θ (rad).
    pub state: State,
    /// Actual surface positions, rad.
    pub surfaces: Surfaces,
    /// Cavitator and fin z-forces relative to trim, N (decomposed from the transducer, or modelled).
    pub forces: SurfaceForces,
    /// Raw transducer counts (zero for the nonlinear prediction).
    pub counts: Counts,
    /// Gust flow angle at the fins, rad.
    pub gust_angle: f64,
    /// Transducer status word; 0 is healthy.
    pub status: u32,
}

/// A vehicle the loop can fly. Every method runs in the hard loop: no allocation, no waiting.
pub trait Plant {
    /// The surface command (absolute, rad) issued at time `t`.
    fn command(&mut self, t: f64, cmd: Surfaces);
    /// Switches the gust generator.
    fn set_gust(&mut self, t: f64, gust: Gust);
    /// What the plant observes at t = 0, before the first step, when it has read something
    /// real (the hybrid plant's last tare reading); `None`: the trim with zero counts.
    fn initial(&self) -> Option<Observation> {
        None
    }
    /// Advances one loop step ending at `t` and returns what it observed.
    fn step(&mut self, t: f64) -> Observation;
    /// Holds the vehicle on the strut for an open-loop (characterisation) run: the surfaces
    /// and gust act, the vehicle stays at trim (paper §III-D/E). Default: no hold.
    fn hold_static(&mut self) {}
    /// Hands over the faults and state changes the backend saw since the last call.
    fn drain_events(&mut self, _out: &mut dyn FnMut(BackendEvent)) {}
    /// The safety monitor's first trip, checked after every step (rig only).
    fn check(&mut self, _t: f64) -> Option<crate::safety::Trip> {
        None
    }
    /// Surfaces to neutral and the gust generator off at once (a trip, an abort or a stop).
    fn safe_stop(&mut self, _t: f64) {}
}
