//! The 6-axis force transducer as the loop sees it (docs/model.md §6, paper eq. 16): counts in
//! the sensor's own axes, scaled and rotated to body axes, tared, and split into the
//! cavitator and fin z-forces.

mod event;
pub mod sim;

pub use event::{BackendEvent, EventSource};
pub use model::mount::{Counts, Gust, Mount, SurfaceForces, Wrench};

/// What a transducer backend returns each step: the newest record and what the rig reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reading {
    /// Raw counts in sensor axes (not tared).
    pub counts: Counts,
    /// Measured surface positions, rad.
    pub surfaces: model::vehicle::Surfaces,
    /// Gust flow angle at the fins as the gust generator reports it, rad.
    pub gust_angle: f64,
    /// Device status word; 0 is healthy.
    pub status: u32,
}

/// A source of transducer samples and a sink of surface commands: the simulated
/// transducer and the real rig differ only here (design decision 2 (ARCHITECTURE.md)). Calls never allocate.
pub trait TransducerBackend {
    /// The flight computer's surface command (rad), issued at time `t` (s from run start).
    fn command(&mut self, t: f64, cmd: model::vehicle::Surfaces);
    /// Switches the gust generator.
    fn set_gust(&mut self, t: f64, gust: Gust);
    /// Advances the backend to time `t` and returns the newest reading.
    fn read(&mut self, t: f64) -> Reading;
    /// Hands every fault or state change since the last call to `out` (lost or reordered
    /// records, bad status, stale stream, checksum errors …). Never allocates; the default
    /// has none to report.
    fn drain_events(&mut self, _out: &mut dyn FnMut(BackendEvent)) {}
    /// The rig's safety monitor on the newest reading: the first trip, if any.
    /// Backends without one never trip.
    fn check(&mut self, _t: f64) -> Option<crate::safety::Trip> {
        None
    }
    /// Surfaces to neutral and the gust generator off at once (a trip or an abort).
    fn safe_stop(&mut self, _t: f64) {}
}
