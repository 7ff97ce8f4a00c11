//! What the coordinator needs of the server's run queue: the queue itself is the `runs`
//! table (the store's); the server keeps in memory the order its own workers take runs in,
//! the wake-up of waiting claims, and the rig gate every rig run passes at its start.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use tokio::sync::Notify;

/// Why the rig gate refused a run at its start (its reason, with the figures).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GateRefused(pub String);

/// The rig gate's answer, when it has read the store.
pub type Gate<'a> = Pin<Box<dyn Future<Output = Result<(), GateRefused>> + Send + 'a>>;

/// The server's queue as the coordinator sees it; every call but the gate returns at once.
pub trait Queue: Send + Sync {
    /// Woken on every submission and requeue: agents' claims wait on it.
    fn work(&self) -> Arc<Notify>;
    /// Runs an agent claimed (the store has them `running`) leave the in-memory queue.
    fn forget(&self, ids: &[i64]);
    /// A run whose agent lost its lease goes back into the queue, in its place.
    fn requeue(&self, id: i64, priority: i64, backend: &str);
    /// Whether the server is stopping (long polls answer at once then).
    fn is_shutting_down(&self) -> bool;
    /// The store's id of the server's own workers (their runs are stopped by the queue).
    fn embedded_agent(&self) -> i64;
    /// The rig gate's approval check of rig run `run` at its start (design decision 8: its
    /// controller may have been retired or revoked while it was queued).
    fn rig_gate<'a>(&'a self, plan: &'a plan::Plan, run: i64) -> Gate<'a>;
}
