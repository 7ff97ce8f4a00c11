//! A single-writer sequence lock over a few 64-bit words: the receiver thread publishes
//! the newest record, the loop copies it out without a lock and without waiting on the
//! writer (a copy that raced a write is retried a bounded number of times, then skipped).

use std::sync::atomic::{AtomicU64, Ordering, fence};

/// Attempts before [`SeqSlot::load`] gives up on a copy that keeps racing the writer.
const MAX_ATTEMPTS: usize = 64;

/// The newest value of `N` words, written by one thread and read by others.
#[derive(Debug)]
pub struct SeqSlot<const N: usize> {
    /// Even: stable; odd: a write is in progress. Counts writes × 2.
    version: AtomicU64,
    words: [AtomicU64; N],
}

impl<const N: usize> Default for SeqSlot<N> {
    fn default() -> Self {
        Self { version: AtomicU64::new(0), words: std::array::from_fn(|_| AtomicU64::new(0)) }
    }
}

impl<const N: usize> SeqSlot<N> {
    /// Publishes `v`. Only one thread may call this.
    pub fn store(&self, v: &[u64; N]) {
        let s = self.version.load(Ordering::Relaxed);
        self.version.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, x) in self.words.iter().zip(v) {
            w.store(*x, Ordering::Relaxed);
        }
        self.version.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The newest value and how many stores produced it (0: never written), or `None`
    /// when every attempt raced a store. Never blocks.
    #[inline]
    pub fn load(&self) -> Option<([u64; N], u64)> {
        for _ in 0..MAX_ATTEMPTS {
            let s1 = self.version.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let v: [u64; N] = std::array::from_fn(|i| self.words[i].load(Ordering::Relaxed));
            fence(Ordering::Acquire);
            if self.version.load(Ordering::Relaxed) == s1 {
                return Some((v, s1 / 2));
            }
        }
        None
    }
}

/// Packs two u32 into a word (high, low).
#[inline]
pub(crate) fn pack(hi: u32, lo: u32) -> u64 {
    (u64::from(hi) << 32) | u64::from(lo)
}

/// Unpacks a word into (high, low).
#[inline]
pub(crate) fn unpack(w: u64) -> (u32, u32) {
    ((w >> 32) as u32, w as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn readers_never_see_a_torn_value() {
        let slot = Arc::new(SeqSlot::<4>::default());
        assert_eq!(slot.load(), Some(([0; 4], 0)));
        let done = Arc::new(AtomicBool::new(false));
        let writer = {
            let (slot, done) = (slot.clone(), done.clone());
            std::thread::spawn(move || {
                let mut k = 0u64;
                while !done.load(Ordering::Relaxed) {
                    k += 1;
                    slot.store(&[k, k.wrapping_mul(3), !k, k ^ 0x55]);
                }
            })
        };
        let mut good = 0;
        let deadline = std::time::Instant::now() + std::time::Duration::from_millis(300);
        while std::time::Instant::now() < deadline || good < 1000 {
            if let Some(([a, b, c, d], version)) = slot.load()
                && version > 0
            {
                assert!(b == a.wrapping_mul(3) && c == !a && d == a ^ 0x55, "torn: {a} {b} {c} {d}");
                good += 1;
            }
        }
        done.store(true, Ordering::Relaxed);
        writer.join().unwrap();
        assert_eq!(unpack(pack(7, u32::MAX)), (7, u32::MAX));
    }
}
