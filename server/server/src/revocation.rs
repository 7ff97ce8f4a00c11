//! Token revocation as an event. Every request made with a token, and every connection it
//! opens (both WebSockets, the agents' long polls and uploads, any later stream), waits on
//! that token's [`Revoked`] and ends when it fires: a request with 401, a WebSocket with
//! close code 1008. `DELETE /api/v1/tokens/…` fires it at once; a revocation written by
//! another process (`hssv token revoke` on the data folder) is found by one sweep of the
//! token table every [`SWEEP`] while anything waits, not by a poll per connection.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::sync::watch;

/// How often the table is read for revocations made by another process (only while a
/// request or connection with a token is open).
pub const SWEEP: Duration = Duration::from_millis(250);

/// The tokens in use, each with the event its requests and connections wait on.
#[derive(Debug, Default)]
pub struct Revocations {
    watched: Mutex<HashMap<i64, watch::Sender<bool>>>,
}

/// Resolves once its token is revoked; cheap to clone (one per request or connection).
#[derive(Clone, Debug)]
pub struct Revoked(watch::Receiver<bool>);

impl Revoked {
    /// Waits until the token is revoked (for ever, if it never is).
    pub async fn wait(mut self) {
        if self.0.wait_for(|r| *r).await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

impl Revocations {
    fn watched(&self) -> std::sync::MutexGuard<'_, HashMap<i64, watch::Sender<bool>>> {
        self.watched.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The revocation of token `id`, for one request or connection to wait on.
    pub fn watch(&self, id: i64) -> Revoked {
        Revoked(self.watched().entry(id).or_insert_with(|| watch::channel(false).0).subscribe())
    }

    /// Token `id` was revoked: everything waiting on it ends.
    pub fn revoke(&self, id: i64) {
        if let Some(tx) = self.watched().remove(&id) {
            tx.send_replace(true);
        }
    }

    /// The tokens something waits on now (forgetting those nothing waits on any more).
    fn in_use(&self) -> Vec<i64> {
        let mut w = self.watched();
        w.retain(|_, tx| tx.receiver_count() > 0);
        w.keys().copied().collect()
    }

    /// The sweep for revocations by another process: every [`SWEEP`], while a token is in
    /// use, one read of the token table (a failed read is retried at the next sweep).
    pub fn spawn_sweep(self: &Arc<Self>, store: crate::store::Store) -> tokio::task::JoinHandle<()> {
        let me = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(SWEEP);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tick.tick().await;
                let in_use = me.in_use();
                if in_use.is_empty() {
                    continue;
                }
                match store.tokens().await {
                    Ok(rows) => {
                        for t in rows.iter().filter(|t| t.revoked_at.is_some() && in_use.contains(&t.id)) {
                            me.revoke(t.id);
                        }
                    }
                    Err(e) => tracing::warn!("reading the tokens for revocations: {e}"),
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_revocation_ends_every_wait_on_its_token_and_no_other() {
        let r = Revocations::default();
        let (a1, a2, b) = (r.watch(1), r.watch(1), r.watch(2));
        let waits = tokio::spawn(async move {
            a1.wait().await;
            a2.wait().await;
        });
        r.revoke(1);
        tokio::time::timeout(Duration::from_secs(5), waits).await.unwrap().unwrap();
        let other = tokio::time::timeout(Duration::from_millis(50), b.clone().wait()).await;
        assert!(other.is_err(), "token 2 was not revoked");
        assert_eq!(r.in_use(), vec![2]);
        drop(b);
        assert!(r.in_use().is_empty(), "nothing waits on token 2 any more");
    }
}
