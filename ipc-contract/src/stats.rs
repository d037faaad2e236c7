//! Allocation-free per-cycle statistics of the periodic loop: fixed log-linear histograms of
//! wake-up latency, execution time and feedback round trip, plus the loop's event counters.
//!
//! The histograms are plain `#[repr(C)]` arrays so that a snapshot is published as one iceoryx2
//! sample (`crate::CoreStats`) without conversion. `hdrhistogram` was not used because its buckets
//! live in a `Vec` (not shareable through shared memory) and it resizes on out-of-range records
//! unless auto-resize is off; the scheme below is the same HDR idea with a fixed range.

use iceoryx2::prelude::ZeroCopySend;

/// Sub-buckets per power of two: 2^5 = 32, so a bucket is at most 1/32 (3.1 %) of its value wide.
pub const SUB_BUCKET_BITS: u32 = 5;
const SUB_BUCKETS: u64 = 1 << SUB_BUCKET_BITS;
/// Values below this are counted exactly (one bucket per nanosecond).
const LINEAR_LIMIT_NS: u64 = 2 * SUB_BUCKETS;
/// Values at or above 2^24 ns (16.8 ms, 168 periods at 10 kHz) land in the last bucket; the
/// exact maximum is kept separately.
pub const TRACKED_MAX_NS: u64 = 1 << 24;
/// Number of buckets: 64 exact ones, then 32 per octave from 2^6 to 2^24 ns, then one overflow.
pub const HISTOGRAM_BUCKETS: usize =
    (LINEAR_LIMIT_NS + (24 - (SUB_BUCKET_BITS as u64 + 1)) * SUB_BUCKETS) as usize + 1;

/// A histogram of durations in nanoseconds with fixed log-linear buckets (HDR style).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("spoolbench.DurationHistogram.v1")]
#[repr(C)]
pub struct DurationHistogram {
    pub count: u64,
    pub sum_ns: u64,
    /// `u64::MAX` while empty.
    pub min_ns: u64,
    pub max_ns: u64,
    pub buckets: [u64; HISTOGRAM_BUCKETS],
}

impl Default for DurationHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl DurationHistogram {
    pub const fn new() -> Self {
        Self {
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            buckets: [0; HISTOGRAM_BUCKETS],
        }
    }

    /// Bucket index of a value; total (never out of range).
    pub const fn bucket_of(value_ns: u64) -> usize {
        if value_ns < LINEAR_LIMIT_NS {
            return value_ns as usize;
        }
        if value_ns >= TRACKED_MAX_NS {
            return HISTOGRAM_BUCKETS - 1;
        }
        let msb = 63 - value_ns.leading_zeros() as u64; // >= SUB_BUCKET_BITS + 1
        let shift = msb - SUB_BUCKET_BITS as u64;
        let top = value_ns >> shift; // in [SUB_BUCKETS, 2 * SUB_BUCKETS)
        (LINEAR_LIMIT_NS + (shift - 1) * SUB_BUCKETS + (top - SUB_BUCKETS)) as usize
    }

    /// Half-open value range `[low, high)` of a bucket in nanoseconds (the overflow bucket's high
    /// end is `u64::MAX`).
    pub const fn bucket_range(index: usize) -> (u64, u64) {
        let i = index as u64;
        if i < LINEAR_LIMIT_NS {
            return (i, i + 1);
        }
        if index >= HISTOGRAM_BUCKETS - 1 {
            return (TRACKED_MAX_NS, u64::MAX);
        }
        let rel = i - LINEAR_LIMIT_NS;
        let shift = rel / SUB_BUCKETS + 1;
        let top = rel % SUB_BUCKETS + SUB_BUCKETS;
        (top << shift, (top + 1) << shift)
    }

    #[inline]
    pub fn record(&mut self, value_ns: u64) {
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(value_ns);
        self.min_ns = self.min_ns.min(value_ns);
        self.max_ns = self.max_ns.max(value_ns);
        self.buckets[Self::bucket_of(value_ns)] += 1;
    }

    pub fn mean_ns(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ns as f64 / self.count as f64)
    }

    /// The value below which a fraction `q` (0..=1) of the records lie, reported as the upper
    /// edge of the bucket holding that rank (so it never under-reports), clamped to the exact
    /// min/max. `None` when empty or `q` is not in 0..=1.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        if self.count == 0 || !(0.0..=1.0).contains(&q) {
            return None;
        }
        // rank in 1..=count of the record that is the q-quantile
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                let (_, high) = Self::bucket_range(i);
                return Some((high - 1).clamp(self.min_ns, self.max_ns));
            }
        }
        Some(self.max_ns)
    }

    /// Adds another histogram's records to this one.
    pub fn merge(&mut self, other: &DurationHistogram) {
        self.count += other.count;
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
        for (a, b) in self.buckets.iter_mut().zip(other.buckets.iter()) {
            *a += b;
        }
    }
}

/// Everything the loop counts, in one `#[repr(C)]` block (also the payload of `crate::CoreStats`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("spoolbench.LoopStats.v1")]
#[repr(C)]
pub struct LoopStats {
    /// Cycles executed (grid points at which the loop ran).
    pub cycles_run: u64,
    /// Cycles whose work ended after the next grid point (t_{k+1}).
    pub overruns: u64,
    /// Grid points skipped because of overruns (never run late, never caught up).
    pub skipped_cycles: u64,
    /// Cycles in which Feedback(k) had not arrived by the feedback deadline.
    pub missed_feedback: u64,
    /// Feedback samples for an earlier cycle, drained and discarded.
    pub stale_feedback: u64,
    /// Feedback samples claiming a cycle later than the current one (a daemon bug), discarded.
    pub future_feedback: u64,
    /// Times the loop entered the safe state after too many consecutive misses.
    pub safe_state_entries: u64,
    /// iceoryx2 send/notify/receive calls that failed (the loop goes on).
    pub ipc_errors: u64,
    /// Cycles in which the controller returned a non-finite command (replaced by the safe one).
    pub controller_faults: u64,
    /// Feedback(k) taken while the core polled for it (`--spin-us` budget, issue 12).
    pub feedback_spun: u64,
    /// Feedback(k) taken after the spin budget, in the blocking wait (all of them at budget 0).
    pub feedback_blocked: u64,
    /// t_wake - t_k.
    pub wake_latency: DurationHistogram,
    /// From wake-up to the end of the cycle's work (including the wait for feedback).
    pub exec: DurationHistogram,
    /// From sending CycleStart(k) to receiving Feedback(k): the daemon + CAN + valve round trip.
    pub feedback_rtt: DurationHistogram,
}

impl Default for LoopStats {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopStats {
    pub const fn new() -> Self {
        Self {
            cycles_run: 0,
            overruns: 0,
            skipped_cycles: 0,
            missed_feedback: 0,
            stale_feedback: 0,
            future_feedback: 0,
            safe_state_entries: 0,
            ipc_errors: 0,
            controller_faults: 0,
            feedback_spun: 0,
            feedback_blocked: 0,
            wake_latency: DurationHistogram::new(),
            exec: DurationHistogram::new(),
            feedback_rtt: DurationHistogram::new(),
        }
    }
}

/// p50/p99/p99.9/max of a histogram, in microseconds, for printing.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatencySummary {
    pub samples: u64,
    pub min_us: f64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl LatencySummary {
    /// `None` for an empty histogram.
    pub fn of(h: &DurationHistogram) -> Option<Self> {
        let us = |ns: u64| ns as f64 / 1000.0;
        Some(Self {
            samples: h.count,
            min_us: us(h.min_ns.min(h.max_ns)),
            mean_us: h.mean_ns()? / 1000.0,
            p50_us: us(h.quantile_ns(0.5)?),
            p99_us: us(h.quantile_ns(0.99)?),
            p999_us: us(h.quantile_ns(0.999)?),
            max_us: us(h.max_ns),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn buckets_tile_the_range_without_gaps() {
        let mut expected_low = 0;
        for i in 0..HISTOGRAM_BUCKETS {
            let (low, high) = DurationHistogram::bucket_range(i);
            assert_eq!(low, expected_low, "bucket {i}");
            assert!(high > low);
            expected_low = high;
        }
        assert_eq!(expected_low, u64::MAX);
    }

    proptest! {
        #[test]
        fn value_falls_in_its_bucket(v in 0u64..u64::MAX) {
            let i = DurationHistogram::bucket_of(v);
            let (low, high) = DurationHistogram::bucket_range(i);
            prop_assert!(low <= v && (v < high || high == u64::MAX));
            if v < TRACKED_MAX_NS {
                // relative width bound promised in the doc of SUB_BUCKET_BITS
                prop_assert!((high - low) as f64 <= (low.max(1) as f64) / 32.0 + 1.0);
            }
        }

        #[test]
        fn quantile_brackets_the_exact_order_statistic(
            mut values in proptest::collection::vec(0u64..50_000_000, 1..400),
            q in 0.0f64..=1.0,
        ) {
            let mut h = DurationHistogram::new();
            for &v in &values { h.record(v); }
            values.sort_unstable();
            let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
            let exact = values[rank - 1];
            let got = h.quantile_ns(q).unwrap();
            let (low, high) = DurationHistogram::bucket_range(DurationHistogram::bucket_of(exact));
            prop_assert!(got >= exact, "got {got} < exact {exact}");
            prop_assert!(got >= low && (got < high || high == u64::MAX));
        }
    }

    #[test]
    fn empty_histogram_has_no_quantiles() {
        let h = DurationHistogram::new();
        assert_eq!(h.quantile_ns(0.5), None);
        assert!(LatencySummary::of(&h).is_none());
    }

    #[test]
    fn merge_equals_recording_both() {
        let (mut a, mut b, mut both) = (
            DurationHistogram::new(),
            DurationHistogram::new(),
            DurationHistogram::new(),
        );
        for v in [3u64, 900, 70_000, 20_000_000] {
            a.record(v);
            both.record(v);
        }
        for v in [1u64, 1_000_000] {
            b.record(v);
            both.record(v);
        }
        a.merge(&b);
        assert_eq!(a.buckets, both.buckets);
        assert_eq!(
            (a.count, a.sum_ns, a.min_ns, a.max_ns),
            (both.count, both.sum_ns, both.min_ns, both.max_ns)
        );
    }
}
