//! Wrap-safe tracking of a stream's sequence numbers (RDT `rdt_sequence`, the link's
//! packet sequence): counts lost, duplicated, reordered and too-late records, and tells
//! which record is the newest. Differences are taken modulo 2^32, so the tracker runs
//! through the wrap from `u32::MAX` to 0 without a hiccup.

/// Records behind the newest that are still told apart (bitmap width).
pub const REORDER_WINDOW: u32 = 64;
/// A forward jump larger than this is taken as a restarted stream, not as loss.
pub const MAX_GAP: u32 = 1 << 24;

/// With explicit restarts, the highest number taken as the first of a new stream (a device
/// counts from 1 after a start command; beyond this, a record of the stream before it).
pub const FIRST_AFTER_START_MAX: u32 = 1 << 16;

/// What one sequence number turned out to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The first number after a reset: the newest.
    First,
    /// The next one after the newest (the usual case): the newest now.
    InOrder,
    /// Newer than the newest with `lost` numbers skipped: the newest now.
    Gap { lost: u32 },
    /// Older than the newest, not seen before, within the window: arrived out of order.
    Late,
    /// Already seen.
    Duplicate,
    /// Too old to tell (beyond the window); dropped.
    TooOld,
    /// The stream restarted (a huge forward jump, or two consecutive numbers far behind):
    /// tracking starts again from this one, the newest.
    Restart,
}

impl SeqVerdict {
    /// Whether the record is now the newest of the stream.
    pub fn is_newest(self) -> bool {
        matches!(self, Self::First | Self::InOrder | Self::Gap { .. } | Self::Restart)
    }
}

/// Running totals of a tracker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeqStats {
    /// Distinct numbers accepted (newest or late).
    pub received: u64,
    /// Numbers skipped and not (yet) arrived late.
    pub lost: u64,
    pub duplicated: u64,
    /// Arrived after a newer one (within the window).
    pub reordered: u64,
    /// Arrived more than [`REORDER_WINDOW`] behind the newest; dropped.
    pub too_old: u64,
    pub restarts: u64,
}

/// The tracker: the newest number, a bitmap of the [`REORDER_WINDOW`] before it, totals.
#[derive(Clone, Copy, Debug, Default)]
pub struct SequenceTracker {
    newest: Option<u32>,
    /// Bit i set: number `newest − i` was received.
    seen: u64,
    /// A number far behind the newest that may be the start of a restarted stream.
    candidate: Option<u32>,
    stats: SeqStats,
    /// Only [`SequenceTracker::reset`] restarts the stream (RDT: only a start command restarts
    /// `rdt_sequence`); a huge jump is lost records, numbers far behind are too old.
    explicit_restarts: bool,
}

impl SequenceTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// A tracker whose stream restarts only when told ([`SequenceTracker::reset`]).
    pub fn explicit_restarts() -> Self {
        Self { explicit_restarts: true, ..Self::default() }
    }

    /// Forgets the stream position (e.g. after sending a new start command) but keeps the totals.
    pub fn reset(&mut self) {
        self.newest = None;
        self.seen = 0;
        self.candidate = None;
    }

    /// The totals so far.
    pub fn stats(&self) -> SeqStats {
        self.stats
    }

    /// The newest number accepted, if any.
    pub fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// Classifies `seq` and updates the totals.
    pub fn observe(&mut self, seq: u32) -> SeqVerdict {
        let Some(newest) = self.newest else {
            // After a start command the device counts from 1: a high number is a straggler
            // of the stream before it.
            if self.explicit_restarts && seq > FIRST_AFTER_START_MAX {
                self.stats.too_old += 1;
                return SeqVerdict::TooOld;
            }
            return self.restart(seq, SeqVerdict::First);
        };
        let ahead = seq.wrapping_sub(newest);
        let behind = newest.wrapping_sub(seq);
        if ahead == 0 {
            self.stats.duplicated += 1;
            return SeqVerdict::Duplicate;
        }
        if ahead < (1 << 31) {
            if ahead > MAX_GAP && !self.explicit_restarts {
                self.stats.restarts += 1;
                return self.restart(seq, SeqVerdict::Restart);
            }
            self.candidate = None;
            self.seen = if ahead >= 64 { 1 } else { (self.seen << ahead) | 1 };
            self.newest = Some(seq);
            self.stats.received += 1;
            self.stats.lost += u64::from(ahead - 1);
            return if ahead == 1 { SeqVerdict::InOrder } else { SeqVerdict::Gap { lost: ahead - 1 } };
        }
        if behind < REORDER_WINDOW {
            self.candidate = None;
            let bit = 1u64 << behind;
            if self.seen & bit != 0 {
                self.stats.duplicated += 1;
                return SeqVerdict::Duplicate;
            }
            self.seen |= bit;
            self.stats.received += 1;
            self.stats.reordered += 1;
            self.stats.lost = self.stats.lost.saturating_sub(1);
            return SeqVerdict::Late;
        }
        // Far behind: a straggler, or the first two records of a restarted stream.
        if !self.explicit_restarts && self.candidate.is_some_and(|c| seq.wrapping_sub(c) == 1) {
            // The candidate was a record of the new stream after all.
            self.stats.too_old -= 1;
            self.stats.received += 2;
            self.stats.restarts += 1;
            self.newest = Some(seq);
            self.seen = 0b11;
            self.candidate = None;
            return SeqVerdict::Restart;
        }
        self.candidate = Some(seq);
        self.stats.too_old += 1;
        SeqVerdict::TooOld
    }

    fn restart(&mut self, seq: u32, v: SeqVerdict) -> SeqVerdict {
        self.newest = Some(seq);
        self.seen = 1;
        self.candidate = None;
        self.stats.received += 1;
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn with_explicit_restarts_a_jump_is_lost_records_and_old_numbers_are_too_old() {
        let mut t = SequenceTracker::explicit_restarts();
        for s in 1..=10 {
            t.observe(s);
        }
        assert_eq!(t.observe(10 + (1 << 25)), SeqVerdict::Gap { lost: (1 << 25) - 1 });
        assert_eq!(t.stats().lost, (1 << 25) - 1);
        assert_eq!((t.observe(1), t.observe(2)), (SeqVerdict::TooOld, SeqVerdict::TooOld));
        assert_eq!(t.stats().restarts, 0);
        t.reset();
        assert_eq!(t.observe(5_000_000), SeqVerdict::TooOld, "a straggler of the old stream");
        assert_eq!(t.observe(1), SeqVerdict::First);
    }
    use model::noise::Rng;

    fn feed(t: &mut SequenceTracker, seqs: &[u32]) -> Vec<SeqVerdict> {
        seqs.iter().map(|&s| t.observe(s)).collect()
    }

    #[test]
    fn in_order_loss_duplicate_and_reorder() {
        use SeqVerdict::*;
        let mut t = SequenceTracker::new();
        let v = feed(&mut t, &[1, 2, 3, 5, 6, 4, 4, 6, 9, 8, 7, 10]);
        assert_eq!(
            v,
            [
                First,
                InOrder,
                InOrder,
                Gap { lost: 1 },
                InOrder,
                Late,
                Duplicate,
                Duplicate,
                Gap { lost: 2 },
                Late,
                Late,
                InOrder
            ]
        );
        let s = t.stats();
        assert_eq!((s.received, s.lost, s.duplicated, s.reordered), (10, 0, 2, 3), "{s:?}");
        feed(&mut t, &[14, 15]);
        assert_eq!(t.stats().lost, 3);
        assert_eq!(t.newest(), Some(15));
    }

    #[test]
    fn wraps_through_u32_max() {
        let mut t = SequenceTracker::new();
        let start = u32::MAX - 5;
        let mut v = Vec::new();
        for k in 0..12u32 {
            if k != 7 {
                v.push(t.observe(start.wrapping_add(k)));
            }
        }
        assert_eq!(t.stats().lost, 1);
        assert_eq!(t.stats().restarts, 0);
        assert_eq!(v[7], SeqVerdict::Gap { lost: 1 });
        // A late arrival across the wrap.
        assert_eq!(t.observe(u32::MAX), SeqVerdict::Duplicate);
        assert_eq!(t.observe(start.wrapping_add(7)), SeqVerdict::Late);
        assert_eq!(t.stats().lost, 0);
    }

    #[test]
    fn restarted_stream_is_followed() {
        let mut t = SequenceTracker::new();
        for s in 1..=5000 {
            t.observe(s);
        }
        // A device that restarts its stream counts from 1 again.
        assert_eq!(t.observe(1), SeqVerdict::TooOld);
        assert_eq!(t.observe(2), SeqVerdict::Restart);
        assert_eq!(t.observe(3), SeqVerdict::InOrder);
        let s = t.stats();
        assert_eq!((s.restarts, s.too_old, s.lost, s.received), (1, 0, 0, 5003), "{s:?}");
        // A huge forward jump is a restart too, not 2^24 lost records.
        assert_eq!(t.observe(3 + MAX_GAP + 1), SeqVerdict::Restart);
        assert_eq!(t.stats().lost, 0);
        // One straggler far behind is dropped.
        assert_eq!(t.observe(5), SeqVerdict::TooOld);
        assert_eq!(t.observe(3 + MAX_GAP + 2), SeqVerdict::InOrder);
        assert_eq!(t.stats().too_old, 1);
    }

    /// Random permutations within a small window with losses and duplicates: the totals add up.
    #[test]
    fn totals_add_up_on_random_streams() {
        let mut rng = Rng::new(9);
        for round in 0..200 {
            let base = if round % 2 == 0 { u32::MAX - 500 } else { rng.next_u64() as u32 };
            let n = 2000u32;
            let mut seqs: Vec<u32> = (0..n).map(|k| base.wrapping_add(k)).collect();
            // Swap neighbours (reorder by at most a few places).
            for i in 1..seqs.len() {
                if rng.uniform() < 0.05 {
                    seqs.swap(i - 1, i);
                }
            }
            let mut sent = Vec::new();
            let mut dropped = std::collections::HashSet::new();
            for (i, &s) in seqs.iter().enumerate() {
                // Never drop the first or last, so the window ends where the stream does.
                if i > 0 && i + 1 < seqs.len() && rng.uniform() < 0.03 {
                    dropped.insert(s);
                    continue;
                }
                sent.push(s);
                if rng.uniform() < 0.01 {
                    sent.push(s);
                }
            }
            let mut t = SequenceTracker::new();
            for &s in &sent {
                t.observe(s);
            }
            let st = t.stats();
            let distinct = n as u64 - dropped.len() as u64;
            assert_eq!(st.received, distinct, "round {round}: {st:?}");
            assert_eq!(st.duplicated, (sent.len() as u64) - distinct, "round {round}: {st:?}");
            assert_eq!(st.restarts + st.too_old, 0, "round {round}: {st:?}");
            // The first may itself have been swapped behind the second: then it counts as lost-then-late.
            assert!(st.lost <= dropped.len() as u64 + 1, "round {round}: {st:?} vs {}", dropped.len());
            assert!(st.lost + 1 >= dropped.len() as u64, "round {round}: {st:?} vs {}", dropped.len());
        }
    }
}
