//! What the fan-out counts as it works, for the server's `/metrics` to read: open
//! connections and the frames dropped on the way to viewers (design decision 3: a slow
//! viewer loses frames, each one counted, and the loop never waits on it).

use std::sync::atomic::{AtomicU64, Ordering};

/// The fan-out's counters, shared by its hub, its Foxglove side, every run's sink and
/// every connection.
#[derive(Debug, Default)]
pub struct Counters {
    ws_clients: AtomicU64,
    dropped: AtomicU64,
    loop_dropped: AtomicU64,
    foxglove_dropped: [AtomicU64; 4],
}

/// A reading of [`Counters`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// WebSocket connections open now (live and Foxglove).
    pub ws_clients: u64,
    /// Live frames dropped for a slow client of `/api/v1/live`.
    pub dropped_frames: u64,
    /// Samples a loop dropped because its live channel was full.
    pub loop_dropped_frames: u64,
    /// Foxglove messages dropped for slow clients, by channel: sample, prediction, events,
    /// and unknown (lost before the connection saw them).
    pub foxglove_dropped_frames: [u64; 4],
}

impl Counters {
    /// The counts now.
    pub fn read(&self) -> Counts {
        let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Counts {
            ws_clients: load(&self.ws_clients),
            dropped_frames: load(&self.dropped),
            loop_dropped_frames: load(&self.loop_dropped),
            foxglove_dropped_frames: self.foxglove_dropped.each_ref().map(load),
        }
    }

    pub(crate) fn connected(&self) {
        self.ws_clients.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn disconnected(&self) {
        self.ws_clients.fetch_sub(1, Ordering::Relaxed);
    }

    pub(crate) fn dropped(&self, n: u64) {
        self.dropped.fetch_add(n, Ordering::Relaxed);
    }

    pub(crate) fn loop_dropped(&self) {
        self.loop_dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// `channel`: the index of a Foxglove channel kind, or 3 for unknown.
    pub(crate) fn foxglove_dropped(&self, channel: usize, n: u64) {
        if let Some(c) = self.foxglove_dropped.get(channel) {
            c.fetch_add(n, Ordering::Relaxed);
        }
    }
}
