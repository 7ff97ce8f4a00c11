//! `[agents]` of the server's configuration: how the coordinator hands runs to `hssv agent`
//! processes (design decision 7 (ARCHITECTURE.md)).

use serde::Deserialize;

/// `[agents]`: how the coordinator hands runs to `hssv agent` processes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentsConfig {
    /// A lease not renewed by a heartbeat for this long is lost, s (at most 60).
    pub lease_s: f64,
    /// Attempts a simulated run gets when its agents keep losing their leases.
    pub max_attempts: i64,
    /// The server's own workers fly simulated runs too (the embedded agent); `false` leaves
    /// them all to remote agents.
    pub embedded_sims: bool,
    /// Rig runs are flown by a rig agent (`hssv agent --rig`), not by this server's `[rig]`.
    pub remote_rig: bool,
    /// Longest a long poll waits before it answers with nothing, s: a claim for work, and
    /// the control poll that carries aborts.
    pub claim_wait_max_s: f64,
}

impl Default for AgentsConfig {
    fn default() -> Self {
        Self {
            lease_s: 10.0,
            max_attempts: 3,
            embedded_sims: true,
            remote_rig: false,
            claim_wait_max_s: 30.0,
        }
    }
}

impl AgentsConfig {
    /// Every value within its range, or the first that is not, named with its key.
    pub fn check(&self) -> Result<(), InvalidAgents> {
        let bad = |m: String| Err(InvalidAgents(m));
        if !(self.lease_s.is_finite() && (0.2..=60.0).contains(&self.lease_s)) {
            return bad(format!("agents.lease_s must be 0.2 to 60, got {}", self.lease_s));
        }
        if !(1..=100).contains(&self.max_attempts) {
            return bad(format!("agents.max_attempts must be 1 to 100, got {}", self.max_attempts));
        }
        if !(self.claim_wait_max_s.is_finite() && (0.0..=300.0).contains(&self.claim_wait_max_s)) {
            return bad(format!("agents.claim_wait_max_s must be 0 to 300, got {}", self.claim_wait_max_s));
        }
        Ok(())
    }
}

/// A value of `[agents]` out of its range: the message names the key and the value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidAgents(pub String);
