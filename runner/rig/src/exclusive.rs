//! The rig backend's own guard that one rig is flown by one run at a time (the queue's
//! rig slot is the first guard): a process-wide set of the rig addresses in use.

use model::error::{Result, config_err};
use std::net::SocketAddr;
use std::sync::{Mutex, PoisonError};

static IN_USE: Mutex<Vec<SocketAddr>> = Mutex::new(Vec::new());

/// The claim on a rig's transducer and link addresses; released when dropped.
#[derive(Debug)]
pub struct RigClaim {
    addrs: [SocketAddr; 2],
}

impl RigClaim {
    /// Claims both addresses, or fails naming the one another run holds.
    pub fn take(transducer: SocketAddr, link: SocketAddr) -> Result<Self> {
        let mut used = IN_USE.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(a) = [transducer, link].into_iter().find(|a| used.contains(a)) {
            return Err(config_err(format!(
                "the rig at {a} is in use by another run (one rig run at a time)"
            )));
        }
        used.extend([transducer, link]);
        Ok(Self { addrs: [transducer, link] })
    }
}

impl Drop for RigClaim {
    fn drop(&mut self) {
        let mut used = IN_USE.lock().unwrap_or_else(PoisonError::into_inner);
        used.retain(|a| !self.addrs.contains(a));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_in_use_cannot_be_claimed_again_until_released() {
        let (t, l): (SocketAddr, SocketAddr) =
            ("127.0.0.9:1".parse().unwrap(), "127.0.0.9:2".parse().unwrap());
        let first = RigClaim::take(t, l).unwrap();
        let e = RigClaim::take(t, "127.0.0.9:3".parse().unwrap()).unwrap_err();
        assert!(e.to_string().contains("in use by another run"), "{e}");
        drop(first);
        assert!(RigClaim::take(t, l).is_ok());
    }
}
