//! The rig loop's real-time thread (design decision 6 (ARCHITECTURE.md)): SCHED_FIFO, locked memory
//! and a pinned CPU where the system allows. Each one not obtained is a warning for the
//! run's events, never an error: a CI box without the privilege still runs (less steadily).

use serde::{Deserialize, Serialize};

/// What the real-time thread asks the OS for; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority 1–99 (default 80); 0 keeps the normal scheduler.
    pub fifo_priority: i32,
    /// Lock the process's current memory (mlockall MCL_CURRENT) for the run (default true).
    pub lock_memory: bool,
    /// Pin the loop to this CPU (default: the last one the process may use that no other rig
    /// loop of the process holds; none free: not pinned); -1: no pinning.
    pub cpu: Option<i64>,
    /// Test hook: the loop's own thread stalls once, at this run time, s (with `inject_stall_ms`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inject_stall_at_s: Option<f64>,
    /// Test hook: how long the injected stall lasts, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inject_stall_ms: Option<f64>,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            fifo_priority: 80,
            lock_memory: true,
            cpu: None,
            inject_stall_at_s: None,
            inject_stall_ms: None,
        }
    }
}

impl RealtimeConfig {
    /// Checks the values, naming the field.
    pub fn validate(&self) -> model::Result<()> {
        if !(0..=99).contains(&self.fifo_priority) {
            return Err(model::error::config_err(format!(
                "rig: realtime.fifo_priority must be 0 to 99, got {}",
                self.fifo_priority
            )));
        }
        for (name, v) in
            [("inject_stall_at_s", self.inject_stall_at_s), ("inject_stall_ms", self.inject_stall_ms)]
        {
            if let Some(v) = v
                && !(v.is_finite() && (0.0..=60_000.0).contains(&v))
            {
                return Err(model::error::config_err(format!(
                    "rig: realtime.{name} must be a number from 0 to 60000, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// What the calling thread obtained; `warnings` names each thing it did not get and why.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RealtimeReport {
    pub fifo: bool,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub warnings: Vec<String>,
}

impl RealtimeReport {
    /// One line for the run's events.
    pub fn summary(&self) -> String {
        format!(
            "real-time thread: SCHED_FIFO {}, memory {}, CPU {}",
            if self.fifo { "on" } else { "off" },
            if self.memory_locked { "locked" } else { "not locked" },
            self.cpu.map_or("not pinned".to_string(), |c| c.to_string())
        )
    }
}

/// Makes the calling thread real-time as far as the system allows (call it on the loop's
/// own thread, never on an async runtime's). Undo the memory lock with [`leave_realtime`].
pub fn enter_realtime(cfg: &RealtimeConfig) -> RealtimeReport {
    let mut r = RealtimeReport::default();
    os::apply(cfg, &mut r);
    r
}

/// Releases the memory lock and the CPU taken by [`enter_realtime`] (the scheduler and CPU
/// mask die with the thread).
pub fn leave_realtime(r: &RealtimeReport) {
    if r.memory_locked {
        os::unlock();
    }
    if let Some(c) = r.cpu {
        os::release(c);
    }
}

#[cfg(target_os = "linux")]
mod os {
    use super::{RealtimeConfig, RealtimeReport};

    fn last_error() -> String {
        std::io::Error::last_os_error().to_string()
    }

    /// Rig runs holding the memory lock (the lock is the process's: the last one out unlocks).
    static LOCKS: std::sync::Mutex<usize> = std::sync::Mutex::new(0);

    /// The CPUs the process's rig loops are pinned to, one entry per loop. Two loops (and the
    /// receiver threads they start, which inherit the mask) on one CPU at one SCHED_FIFO priority
    /// hold each other's samples back by tens of ms: a default pin takes a CPU no loop holds.
    static PINNED: std::sync::Mutex<Vec<usize>> = std::sync::Mutex::new(Vec::new());

    pub(super) fn release(cpu: usize) {
        let mut p = PINNED.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(i) = p.iter().position(|&c| c == cpu) {
            p.swap_remove(i);
        }
    }

    pub(super) fn apply(cfg: &RealtimeConfig, r: &mut RealtimeReport) {
        if cfg.lock_memory {
            let mut n = LOCKS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            // MCL_CURRENT only: with MCL_FUTURE every later allocation of the process (the
            // server's other work) would be populated under the address-space lock, which
            // stalled the rig's receiver threads for tens of ms in tests.
            // SAFETY: mlockall takes flags only; it affects the process's pages.
            if *n > 0 || unsafe { libc::mlockall(libc::MCL_CURRENT) } == 0 {
                *n += 1;
                r.memory_locked = true;
            } else {
                r.warnings.push(format!("memory not locked (mlockall: {})", last_error()));
            }
        }
        match cfg.cpu {
            Some(c) if c < 0 => {}
            want => pin(want.map(|c| c as usize), r),
        }
        if cfg.fifo_priority > 0 {
            let p = libc::sched_param { sched_priority: cfg.fifo_priority };
            // SAFETY: pid 0 is the calling thread; `p` lives across the call.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) } == 0 {
                r.fifo = true;
            } else {
                r.warnings.push(format!(
                    "SCHED_FIFO {} not granted (sched_setscheduler: {}); the loop runs on the normal scheduler",
                    cfg.fifo_priority,
                    last_error()
                ));
            }
        }
    }

    fn pin(want: Option<usize>, r: &mut RealtimeReport) {
        // SAFETY: cpu_set_t is plain data; the calls read and write only `set`.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                r.warnings.push(format!("CPU not pinned (sched_getaffinity: {})", last_error()));
                return;
            }
            let allowed: Vec<usize> =
                (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect();
            let mut pinned = PINNED.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            let cpu = match want {
                Some(c) if allowed.contains(&c) => {
                    if pinned.contains(&c) {
                        r.warnings.push(format!("CPU {c} also holds another rig loop of this process"));
                    }
                    c
                }
                Some(c) => {
                    r.warnings.push(format!("CPU {c} is not available to the process; not pinned"));
                    return;
                }
                None => match allowed.iter().rev().find(|c| !pinned.contains(c)) {
                    Some(&c) => c,
                    None if allowed.is_empty() => return,
                    None => {
                        r.warnings.push(format!(
                            "every CPU the process may use ({}) holds another rig loop; not pinned",
                            allowed.len()
                        ));
                        return;
                    }
                },
            };
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one) == 0 {
                r.cpu = Some(cpu);
                pinned.push(cpu);
            } else {
                r.warnings.push(format!("CPU {cpu} not pinned (sched_setaffinity: {})", last_error()));
            }
        }
    }

    pub(super) fn unlock() {
        let mut n = LOCKS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *n = n.saturating_sub(1);
        if *n == 0 {
            // SAFETY: no arguments; undoes mlockall.
            unsafe {
                libc::munlockall();
            }
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod os {
    use super::{RealtimeConfig, RealtimeReport};

    pub(super) fn apply(_cfg: &RealtimeConfig, r: &mut RealtimeReport) {
        r.warnings.push(
            "real-time scheduling, memory locking and CPU pinning are only implemented on Linux".into(),
        );
    }

    pub(super) fn unlock() {}

    pub(super) fn release(_cpu: usize) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_not_obtained_is_a_warning_and_nothing_fails() {
        let cfg = RealtimeConfig {
            fifo_priority: 10,
            lock_memory: false,
            cpu: Some(100_000),
            ..Default::default()
        };
        let r = std::thread::spawn(move || enter_realtime(&cfg)).join().unwrap();
        // CPU 100000 does not exist: pinning is refused with a warning.
        assert!(r.cpu.is_none());
        assert!(r.warnings.iter().any(|w| w.contains("CPU")), "{r:?}");
        assert_eq!(r.warnings.len(), usize::from(!r.fifo) + 1, "{r:?}");
        assert!(RealtimeConfig { fifo_priority: 100, ..RealtimeConfig::default() }.validate().is_err());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn two_loops_at_once_never_share_a_default_cpu() {
        let cfg = RealtimeConfig { fifo_priority: 0, lock_memory: false, ..Default::default() };
        let (tx, rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let first = {
            let cfg = cfg.clone();
            std::thread::spawn(move || {
                let r = enter_realtime(&cfg);
                tx.send(r.clone()).unwrap();
                go_rx.recv().unwrap();
                leave_realtime(&r);
            })
        };
        let a = rx.recv().unwrap();
        let b = std::thread::spawn({
            let cfg = cfg.clone();
            move || {
                let r = enter_realtime(&cfg);
                leave_realtime(&r);
                r
            }
        })
        .join()
        .unwrap();
        go_tx.send(()).unwrap();
        first.join().unwrap();
        // One CPU (a container's mask): the second is not pinned, with a warning; more: another CPU.
        match (a.cpu, b.cpu) {
            (Some(x), Some(y)) => assert_ne!(x, y, "{a:?} {b:?}"),
            (Some(_), None) => {
                assert!(b.warnings.iter().any(|w| w.contains("holds another rig loop")), "{b:?}")
            }
            other => panic!("the first loop was not pinned: {other:?} {a:?}"),
        }
        // Released: a third one takes the first's CPU again.
        let c = std::thread::spawn(move || {
            let r = enter_realtime(&cfg);
            leave_realtime(&r);
            r
        })
        .join()
        .unwrap();
        assert_eq!(c.cpu, a.cpu, "{c:?}");
    }
}
