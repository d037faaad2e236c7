//! The relay's supervision parts: exact lost-frame counting from the cycle each periodic device
//! frame answers (an alive counter, where the protocol has one, as the E2E cross-check), and
//! the stuck-sensor check.

use super::profile::MAX_STREAMS;

/// Which Sync each cycle slot last carried, numbered in send order: the cycle field of a
/// valve frame maps back to "the n-th Sync sent", so a gap between two frames is an exact
/// count of Syncs whose answer never came, however long (cycles the core skipped had no Sync
/// and are not counted). Slots are the cycle's low 8 bits, as on the bus. A stream sent on
/// every N-th Sync only (cycles k % N == 0) is numbered on its own grid ([`Self::seq_in`]), so
/// the Syncs between its frames are no gap.
#[derive(Debug, Clone)]
pub struct SyncLedger {
    sent: u64,
    slots: Box<[(u64, u64); 256]>,
    /// Per stream: Syncs per frame, and the Syncs on its grid sent so far.
    grids: [(u64, u64); MAX_STREAMS],
    /// Per slot: each stream's grid number of that Sync.
    grid_seq: Box<[[u64; MAX_STREAMS]; 256]>,
}

impl Default for SyncLedger {
    fn default() -> Self {
        Self::with_strides([1; MAX_STREAMS])
    }
}

impl SyncLedger {
    /// A ledger whose stream `i` has a frame on every `every[i]`-th Sync (0 is taken as 1).
    pub fn with_strides(every: [u64; MAX_STREAMS]) -> Self {
        Self {
            sent: 0,
            slots: Box::new([(u64::MAX, 0); 256]),
            grids: every.map(|n| (n.max(1), 0)),
            grid_seq: Box::new([[0; MAX_STREAMS]; 256]),
        }
    }

    /// Sync(`cycle`) went on the bus.
    pub fn sent(&mut self, cycle: u64) {
        self.sent += 1;
        let slot = (cycle % 256) as usize;
        self.slots[slot] = (cycle, self.sent);
        for (i, (every, on_grid)) in self.grids.iter_mut().enumerate() {
            if cycle.is_multiple_of(*every) {
                *on_grid += 1;
            }
            self.grid_seq[slot][i] = *on_grid;
        }
    }

    /// The number of Sync(`cycle`) among the Syncs on `stream`'s grid, if it is on the grid
    /// and still in the ledger; for a stream of one frame per Sync, [`Self::seq_of`].
    pub fn seq_in(&self, stream: usize, cycle: u64) -> Option<u64> {
        let &(every, _) = self.grids.get(stream)?;
        let slot = (cycle % 256) as usize;
        (self.slots[slot].0 == cycle && cycle.is_multiple_of(every))
            .then(|| self.grid_seq[slot][stream])
    }

    /// Syncs sent so far (the send number of the last one).
    pub fn sent_total(&self) -> u64 {
        self.sent
    }

    /// The send number of Sync(`cycle`), if it is still in the ledger (the last 256 cycles).
    pub fn seq_of(&self, cycle: u64) -> Option<u64> {
        let (c, seq) = self.slots[(cycle % 256) as usize];
        (c == cycle).then_some(seq)
    }
}

/// How a rejected frame relates to the receiver's alive-counter checker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// The checker never saw its counter (bad CRC, DLC, frame kind): the next valid frame
    /// shows an alive gap for it.
    CounterUnseen,
    /// The checker saw the counter (repeated counter, value out of range): no alive gap.
    CounterSeen,
}

/// What one accepted frame told about the frames before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gap {
    /// Frames that never arrived since the previous accepted one (Syncs left unanswered,
    /// less the frames that came but were rejected).
    pub lost: u64,
    /// The alive counter disagrees with the cycle field (E2E inconsistency: e.g. a counter
    /// that jumped with no frame missing).
    pub alive_mismatch: bool,
}

/// Lost-frame accounting of one periodic valve message (one frame per Sync).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameGaps {
    last_seq: Option<u64>,
    rejected_since: u64,
    unseen_since: u64,
}

impl FrameGaps {
    /// Forgets the previous frame (a new run): the next accepted frame counts no gap.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Whether a frame answering the Sync with send number `seq` is one not accepted before.
    pub fn is_new(&self, seq: u64) -> bool {
        self.last_seq.is_none_or(|last| seq > last)
    }

    /// A frame of this message was rejected.
    pub fn rejected(&mut self, how: Rejected) {
        self.rejected_since += 1;
        if how == Rejected::CounterUnseen {
            self.unseen_since += 1;
        }
    }

    /// A frame answering the Sync with send number `seq` was accepted; `alive_lost` is the
    /// gap its alive counter showed (0 when in sequence; None: the protocol has no counter, so
    /// there is nothing to cross-check).
    pub fn accepted(&mut self, seq: u64, alive_lost: Option<u8>) -> Gap {
        let Some(last) = self.last_seq else {
            self.last_seq = Some(seq);
            self.rejected_since = 0;
            self.unseen_since = 0;
            return Gap::default();
        };
        if seq <= last {
            // a duplicate or an out-of-order frame: no gap to count (the alive check has
            // rejected a true duplicate already)
            return Gap::default();
        }
        let missing = seq - last - 1;
        let lost = missing.saturating_sub(self.rejected_since);
        // the sender's counter advanced for every frame the checker did not see (lost or
        // rejected unseen), modulo 16
        let expected = (lost + self.unseen_since) % u64::from(can_protocol::e2e::ALIVE_MODULUS);
        let alive_mismatch = alive_lost.is_some_and(|n| u64::from(n) != expected);
        self.last_seq = Some(seq);
        self.rejected_since = 0;
        self.unseen_since = 0;
        Gap {
            lost,
            alive_mismatch,
        }
    }
}

/// Parameters of the stuck-sensor check (`[supervision]`, resolved to cycles for a run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckParams {
    /// Cycles with demand (|pilot| >= `min_pilot_v`) over which the position must stay
    /// bit-identical to trip; 0: the check is off.
    pub demand_cycles: u32,
    /// A command at least this large (V) must move a working spool by more than one LSB
    /// per cycle.
    pub min_pilot_v: f64,
}

/// Position frozen to the bit while the controller demands motion: a stuck sensor (or a
/// spool jammed at a stop). A valve at rest (command below `min_pilot_v`) never trips it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckDetector {
    params: StuckParams,
    last_bits: Option<u64>,
    frozen_demand: u32,
    frozen_cycles: u32,
    tripped: bool,
}

/// A trip of the stuck-sensor check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckTrip {
    /// Fresh cycles the position has been identical for.
    pub frozen_cycles: u32,
    /// Of those, cycles whose command was at least `min_pilot_v`.
    pub demand_cycles: u32,
    pub position_m: f64,
}

impl StuckDetector {
    pub fn new(params: StuckParams) -> Self {
        Self {
            params,
            last_bits: None,
            frozen_demand: 0,
            frozen_cycles: 0,
            tripped: false,
        }
    }

    /// Starts over (after a re-arm): a sensor still stuck trips again.
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    /// One cycle: the position the controller used (NaN when the feedback was missed: the
    /// cycle is skipped) and the pilot voltage it computed from it. Returns the trip, once,
    /// when the check fires.
    pub fn observe(&mut self, position_m: f64, pilot_v: f64) -> Option<StuckTrip> {
        if self.params.demand_cycles == 0 || !position_m.is_finite() {
            return None;
        }
        let bits = position_m.to_bits();
        if self.last_bits != Some(bits) {
            self.last_bits = Some(bits);
            self.frozen_cycles = 0;
            self.frozen_demand = 0;
            self.tripped = false;
            return None;
        }
        self.frozen_cycles += 1;
        if pilot_v.abs() >= self.params.min_pilot_v {
            self.frozen_demand += 1;
        }
        if !self.tripped && self.frozen_demand >= self.params.demand_cycles {
            self.tripped = true;
            return Some(StuckTrip {
                frozen_cycles: self.frozen_cycles,
                demand_cycles: self.frozen_demand,
                position_m,
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ledger(cycles: impl IntoIterator<Item = u64>) -> SyncLedger {
        let mut l = SyncLedger::default();
        for c in cycles {
            l.sent(c);
        }
        l
    }

    #[test]
    fn a_burst_longer_than_the_alive_counter_is_counted_exactly() {
        let l = ledger(0..100);
        let mut g = FrameGaps::default();
        assert_eq!(g.accepted(l.seq_of(10).unwrap(), Some(0)), Gap::default());
        // frames 11..=30 lost: the alive counter shows 20 mod 16 = 4
        let gap = g.accepted(l.seq_of(31).unwrap(), Some(4));
        assert_eq!(
            gap,
            Gap {
                lost: 20,
                alive_mismatch: false
            }
        );
        // the counter says 5 where 20 are missing: inconsistent
        let gap = g.accepted(l.seq_of(52).unwrap(), Some(5));
        assert_eq!(gap.lost, 20);
        assert!(gap.alive_mismatch);
    }

    #[test]
    fn skipped_cycles_without_a_sync_are_not_lost() {
        // the core overran: cycles 5 and 6 had no Sync
        let l = ledger([1, 2, 3, 4, 7, 8]);
        let mut g = FrameGaps::default();
        g.accepted(l.seq_of(4).unwrap(), Some(0));
        assert_eq!(g.accepted(l.seq_of(7).unwrap(), Some(0)), Gap::default());
        assert_eq!(l.seq_of(5), None);
    }

    #[test]
    fn rejected_frames_are_not_lost_and_the_alive_check_follows_them() {
        let l = ledger(0..10);
        let mut g = FrameGaps::default();
        g.accepted(l.seq_of(1).unwrap(), Some(0));
        // frame 2 had a bad CRC: the checker did not see its counter
        g.rejected(Rejected::CounterUnseen);
        assert_eq!(g.accepted(l.seq_of(3).unwrap(), Some(1)), Gap::default());
        // frame 4 repeated the counter of 3: seen, so no alive gap at 5
        g.rejected(Rejected::CounterSeen);
        assert_eq!(g.accepted(l.seq_of(5).unwrap(), Some(0)), Gap::default());
        // a counter that skips with no frame missing is the E2E inconsistency
        let gap = g.accepted(l.seq_of(6).unwrap(), Some(3));
        assert_eq!(gap.lost, 0);
        assert!(gap.alive_mismatch);
        // a protocol without a counter: the gap alone, nothing to cross-check
        let gap = g.accepted(l.seq_of(9).unwrap(), None);
        assert_eq!(
            gap,
            Gap {
                lost: 2,
                alive_mismatch: false
            }
        );
    }

    #[test]
    fn a_stream_on_every_nth_sync_counts_its_own_grid_only() {
        // stream 1 on every 3rd Sync; the core skipped cycles 7 and 8 (no Sync)
        let mut every = [1; MAX_STREAMS];
        every[1] = 3;
        let mut l = SyncLedger::with_strides(every);
        for c in (0..7).chain(9..20) {
            l.sent(c);
        }
        assert_eq!(l.seq_in(0, 12), l.seq_of(12));
        assert_eq!(l.seq_in(1, 4), None, "off the grid");
        assert_eq!(l.seq_in(1, 7), None, "never sent");
        let mut g = FrameGaps::default();
        g.accepted(l.seq_in(1, 3).unwrap(), Some(0));
        // 6 and 9 are the next on the grid: no gap, though Syncs came between
        assert_eq!(g.accepted(l.seq_in(1, 6).unwrap(), Some(0)), Gap::default());
        assert_eq!(g.accepted(l.seq_in(1, 9).unwrap(), Some(0)), Gap::default());
        // 12 lost: 15 shows it, and the alive counter agrees (one frame it did not see)
        assert_eq!(
            g.accepted(l.seq_in(1, 15).unwrap(), Some(1)),
            Gap {
                lost: 1,
                alive_mismatch: false
            }
        );
    }

    #[test]
    fn the_first_frame_of_a_run_and_duplicates_count_nothing() {
        let l = ledger(0..300);
        let mut g = FrameGaps::default();
        assert_eq!(g.accepted(l.seq_of(250).unwrap(), Some(7)), Gap::default());
        assert_eq!(g.accepted(l.seq_of(250).unwrap(), Some(0)), Gap::default());
        g.reset();
        assert_eq!(g.accepted(l.seq_of(299).unwrap(), Some(0)), Gap::default());
        // the ledger keeps the last 256 cycles: cycle 43's slot holds 299 now
        assert_eq!(l.seq_of(43), None);
    }

    const P: StuckParams = StuckParams {
        demand_cycles: 50,
        min_pilot_v: 0.5,
    };

    #[test]
    fn a_frozen_position_under_demand_trips_once() {
        let mut d = StuckDetector::new(P);
        let mut trips = vec![];
        for k in 0..200 {
            // moving until 100, then frozen with the command saturating
            let (x, u) = if k < 100 {
                (k as f64 * 1e-6, 0.1)
            } else {
                (1e-3, 10.0)
            };
            if let Some(t) = d.observe(x, u) {
                trips.push((k, t));
            }
        }
        assert_eq!(trips.len(), 1, "{trips:?}");
        let (k, t) = trips[0];
        assert_eq!(k, 150);
        assert_eq!(t.demand_cycles, 50);
        assert_eq!(t.position_m, 1e-3);
    }

    #[test]
    fn a_valve_at_rest_and_missed_cycles_do_not_trip() {
        let mut d = StuckDetector::new(P);
        for _ in 0..10_000 {
            assert_eq!(d.observe(1e-3, 0.01), None);
            assert_eq!(d.observe(f64::NAN, 10.0), None);
        }
        // a position that moves by one LSB resets the count
        let mut d = StuckDetector::new(P);
        for k in 0..10_000u32 {
            let x = if k % 40 == 0 { 2e-7 } else { 1e-7 };
            assert_eq!(d.observe(x, 10.0), None, "cycle {k}");
        }
        // off
        let mut d = StuckDetector::new(StuckParams {
            demand_cycles: 0,
            ..P
        });
        for _ in 0..1000 {
            assert_eq!(d.observe(0.0, 10.0), None);
        }
    }
}
