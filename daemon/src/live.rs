//! Decimated live samples of the run in progress, broadcast to the web dashboard and Foxglove:
//! the bridge feeds a [`LiveFeed`] each cycle; subscribers of the [`LiveHub`] get batches.
//!
//! Decimation rule: at a run rate `r` and a hub limit `m` (<= 1 kHz) the decimation is
//! `D = ceil(r / m)`, and one sample is kept per window of `D` cycles: the first cycle whose
//! number reaches the next multiple of `D` (so gaps in the cycle numbers do not shift the grid).
//! That sample carries its own cycle's values except for three that are taken over the whole
//! window since the previous kept sample, so that a peak between two kept cycles is not hidden:
//! `error_m` is the window's error of largest magnitude (with its sign), and `wake_latency_us` /
//! `exec_us` are the window's maxima. The bridge never blocks on the hub: batches are sent with
//! `tokio::sync::broadcast` (non-blocking, bounded); a subscriber that lags loses the oldest
//! batches, which it counts with [`LiveHub::note_lagged`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use can_protocol::CanFrame;
use tokio::sync::broadcast;

use mcap_log::{CycleRecord, TimingRecord};

/// Largest rate of samples sent to subscribers, Hz: what a screen can show (issue 6).
pub const MAX_LIVE_RATE_HZ: f64 = 1000.0;
/// A batch is sent when it covers this much bench time, s (~40 batches/s: smooth plots, few
/// messages).
pub const BATCH_PERIOD_S: f64 = 0.025;
/// The bus-load window, s.
pub const BUS_LOAD_WINDOW_S: f64 = 0.1;
/// Batches the broadcast channel holds for a slow subscriber (~6 s at 40 batches/s) before it
/// starts losing the oldest.
const CHANNEL_CAPACITY: usize = 256;

/// One kept cycle of the run in progress (see the module doc for the decimation rule).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LiveSample {
    /// Bench time `cycle * period`, s.
    pub t_s: f64,
    pub cycle: u64,
    pub ref_position_m: f64,
    pub position_m: f64,
    /// Largest-magnitude tracking error (position - reference) of the decimation window.
    pub error_m: f64,
    /// x4 hat, the lumped disturbance estimate (NaN, `null` in JSON, when the controller has none).
    pub disturbance_est_m_s3: f64,
    pub pilot_command_v: f64,
    /// Largest wake-up latency of the decimation window, µs.
    pub wake_latency_us: f64,
    /// Largest execution time of the decimation window, µs.
    pub exec_us: f64,
    pub overruns_total: u64,
    /// Measured bus load over the last ~100 ms: worst-case bits of the frames sent and received
    /// (`can_protocol::budget::bits_of`) relative to a 1 Mbit/s bus, %.
    pub bus_load_pct: f64,
    pub enabled: bool,
}

/// What subscribers receive (JSON: `{"type": "run_started", ...}`).
#[derive(Debug, Clone, serde::Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LiveMsg {
    RunStarted {
        name: String,
        controller: String,
        case: u8,
        rate_hz: f64,
        decimation: u32,
    },
    /// Samples of consecutive kept cycles, every ~25 ms of bench time.
    Samples {
        samples: Arc<[LiveSample]>,
    },
    RunEnded {
        name: String,
        reason: String,
    },
}

struct Shared {
    max_rate_hz: f64,
    /// The `RunStarted` of the run in progress, for subscribers that join mid-run.
    current: Mutex<Option<LiveMsg>>,
    lagged_batches: AtomicU64,
}

/// The broadcast point of live samples: cheap to clone, one per daemon (made in `server.rs`).
#[derive(Clone)]
pub struct LiveHub {
    tx: broadcast::Sender<LiveMsg>,
    shared: Arc<Shared>,
}

impl LiveHub {
    /// A hub sending at most `max_rate_hz` samples per second of bench time (clamped to
    /// 1..=[`MAX_LIVE_RATE_HZ`]; the bench config validates its own value).
    pub fn new(max_rate_hz: f64) -> Self {
        let max_rate_hz = if max_rate_hz.is_finite() {
            max_rate_hz.clamp(1.0, MAX_LIVE_RATE_HZ)
        } else {
            MAX_LIVE_RATE_HZ
        };
        let (tx, _) = broadcast::channel(CHANNEL_CAPACITY);
        Self {
            tx,
            shared: Arc::new(Shared {
                max_rate_hz,
                current: Mutex::new(None),
                lagged_batches: AtomicU64::new(0),
            }),
        }
    }

    /// A new subscriber; it sees messages sent from now on (see [`Self::current_run`]).
    pub fn subscribe(&self) -> broadcast::Receiver<LiveMsg> {
        self.tx.subscribe()
    }

    /// The sample-rate limit, Hz.
    pub fn max_rate_hz(&self) -> f64 {
        self.shared.max_rate_hz
    }

    /// The decimation for a run at `rate_hz`: `ceil(rate / max)`, at least 1.
    pub fn decimation(&self, rate_hz: f64) -> u32 {
        let d = (rate_hz / self.shared.max_rate_hz).ceil();
        if d.is_finite() && d >= 1.0 {
            d.min(f64::from(u32::MAX)) as u32
        } else {
            1
        }
    }

    /// The `RunStarted` message of the run in progress, if any (send it to a new subscriber
    /// first so that it knows what it is looking at).
    pub fn current_run(&self) -> Option<LiveMsg> {
        self.shared
            .current
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// A subscriber lost `n` batches (it lagged); counted for [`Self::lagged_batches`].
    pub fn note_lagged(&self, n: u64) {
        self.shared.lagged_batches.fetch_add(n, Ordering::Relaxed);
    }

    /// Batches lost by lagging subscribers since the daemon started.
    pub fn lagged_batches(&self) -> u64 {
        self.shared.lagged_batches.load(Ordering::Relaxed)
    }

    /// Announces a run and returns the feed the bridge pushes its cycles into.
    pub fn run_started(&self, name: &str, controller: &str, case: u8, rate_hz: f64) -> LiveFeed {
        let decimation = self.decimation(rate_hz);
        let msg = LiveMsg::RunStarted {
            name: name.to_owned(),
            controller: controller.to_owned(),
            case,
            rate_hz,
            decimation,
        };
        *self
            .shared
            .current
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = Some(msg.clone());
        // no subscriber is not an error: nobody is watching
        let _ = self.tx.send(msg);
        LiveFeed::new(self.clone(), name.to_owned(), decimation)
    }

    fn send(&self, msg: LiveMsg) {
        let _ = self.tx.send(msg);
    }
}

/// Measured bus load: worst-case bits of the frames seen in a window, relative to the bitrate.
#[derive(Debug, Clone)]
pub struct BusLoadMeter {
    bitrate: f64,
    window_ns: u64,
    window_start_ns: Option<u64>,
    bits: u64,
    load_pct: f64,
}

impl BusLoadMeter {
    /// A meter over windows of `window_s` on a bus of `bitrate` bit/s.
    pub fn new(bitrate: u32, window_s: f64) -> Self {
        Self {
            bitrate: f64::from(bitrate.max(1)),
            window_ns: (window_s * 1e9) as u64,
            window_start_ns: None,
            bits: 0,
            load_pct: 0.0,
        }
    }

    /// Counts one frame seen (sent or received) at `t_ns` (CLOCK_MONOTONIC); FD and error
    /// frames have no worst-case bit count and are left out.
    pub fn count(&mut self, t_ns: u64, frame: &CanFrame) {
        if let Some(bits) = can_protocol::budget::bits_of(frame) {
            self.count_bits(t_ns, bits);
        }
    }

    /// Counts `bits` on the wire at `t_ns`; a window that has lasted its length is closed and
    /// its load becomes [`Self::load_pct`].
    pub fn count_bits(&mut self, t_ns: u64, bits: u32) {
        let start = *self.window_start_ns.get_or_insert(t_ns);
        let elapsed = t_ns.saturating_sub(start);
        if elapsed >= self.window_ns && elapsed > 0 {
            self.load_pct = self.bits as f64 / (elapsed as f64 * 1e-9 * self.bitrate) * 100.0;
            self.window_start_ns = Some(t_ns);
            self.bits = 0;
        }
        self.bits += u64::from(bits);
    }

    /// The load of the last closed window, %.
    pub fn load_pct(&self) -> f64 {
        self.load_pct
    }
}

/// The bridge's side of one run: decimates its cycles into batches for the hub. Owned by the
/// bridge's run; allocation only when a batch is sent.
pub struct LiveFeed {
    hub: LiveHub,
    name: String,
    decimation: u64,
    next_keep_cycle: u64,
    /// Largest-|error| (signed), wake latency and execution maxima of the open window.
    window_err_m: f64,
    window_wake_ns: u64,
    window_exec_ns: u64,
    batch: Vec<LiveSample>,
    batch_start_t_s: f64,
    /// Bus load of this run's frames.
    pub bus: BusLoadMeter,
}

impl LiveFeed {
    fn new(hub: LiveHub, name: String, decimation: u32) -> Self {
        let per_batch = (hub.max_rate_hz() * BATCH_PERIOD_S).ceil() as usize + 1;
        Self {
            hub,
            name,
            decimation: u64::from(decimation.max(1)),
            next_keep_cycle: 0,
            window_err_m: f64::NAN,
            window_wake_ns: 0,
            window_exec_ns: 0,
            batch: Vec::with_capacity(per_batch),
            batch_start_t_s: f64::NAN,
            bus: BusLoadMeter::new(can_protocol::spec::DEFAULT_BITRATE, BUS_LOAD_WINDOW_S),
        }
    }

    /// The decimation of this run.
    pub fn decimation(&self) -> u32 {
        self.decimation as u32
    }

    /// One cycle of the run, as logged to the MCAP.
    pub fn push(&mut self, rec: &CycleRecord, timing: &TimingRecord) {
        self.push_cycle(
            rec,
            timing.wake_latency_max_ns,
            timing.exec_max_ns,
            timing.overruns_total,
        );
    }

    /// [`Self::push`] with the timing given by its parts.
    pub fn push_cycle(
        &mut self,
        rec: &CycleRecord,
        wake_latency_ns: u64,
        exec_ns: u64,
        overruns_total: u64,
    ) {
        // the window's extremes (a NaN error, a cycle without a measurement, never wins)
        if !rec.error_m.is_nan()
            && (self.window_err_m.is_nan() || rec.error_m.abs() > self.window_err_m.abs())
        {
            self.window_err_m = rec.error_m;
        }
        self.window_wake_ns = self.window_wake_ns.max(wake_latency_ns);
        self.window_exec_ns = self.window_exec_ns.max(exec_ns);
        if rec.cycle < self.next_keep_cycle {
            return;
        }
        self.next_keep_cycle = (rec.cycle / self.decimation + 1) * self.decimation;
        let sample = LiveSample {
            t_s: rec.t_s,
            cycle: rec.cycle,
            ref_position_m: rec.ref_position_m,
            position_m: rec.position_m,
            error_m: self.window_err_m,
            disturbance_est_m_s3: rec.x4_hat_m_s3,
            pilot_command_v: rec.pilot_command_v,
            wake_latency_us: self.window_wake_ns as f64 * 1e-3,
            exec_us: self.window_exec_ns as f64 * 1e-3,
            overruns_total,
            bus_load_pct: self.bus.load_pct(),
            enabled: rec.enabled,
        };
        self.window_err_m = f64::NAN;
        self.window_wake_ns = 0;
        self.window_exec_ns = 0;
        if self.batch.is_empty() {
            self.batch_start_t_s = sample.t_s;
        }
        self.batch.push(sample);
        if sample.t_s - self.batch_start_t_s >= BATCH_PERIOD_S
            || self.batch.len() == self.batch.capacity()
        {
            self.flush();
        }
    }

    /// Sends the samples gathered so far (if any).
    pub fn flush(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let samples: Arc<[LiveSample]> = Arc::from(&self.batch[..]);
        self.batch.clear();
        self.hub.send(LiveMsg::Samples { samples });
    }

    /// Flushes and announces the end of the run.
    pub fn end(mut self, reason: &str) {
        self.flush();
        *self
            .hub
            .shared
            .current
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = None;
        self.hub.send(LiveMsg::RunEnded {
            name: std::mem::take(&mut self.name),
            reason: reason.to_owned(),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cycle k of a run with the given error and wake-up latency.
    fn push(feed: &mut LiveFeed, k: u64, period_s: f64, err_m: f64, wake_ns: u64) {
        let rec = CycleRecord {
            cycle: k,
            t_s: k as f64 * period_s,
            ref_position_m: 1e-3,
            ref_velocity_m_s: 0.0,
            position_m: 1e-3 + err_m,
            error_m: err_m,
            x2_hat_m_s: f64::NAN,
            x3_hat_m_s2: f64::NAN,
            x4_hat_m_s3: f64::NAN,
            true_disturbance_m_s3: f64::NAN,
            pilot_command_v: 0.5,
            enabled: true,
            stale: false,
            core: None,
            axis: 0,
        };
        feed.push_cycle(&rec, wake_ns, 1000, 0);
    }

    fn samples_of(rx: &mut broadcast::Receiver<LiveMsg>) -> Vec<LiveSample> {
        let mut out = Vec::new();
        while let Ok(m) = rx.try_recv() {
            if let LiveMsg::Samples { samples } = m {
                out.extend_from_slice(&samples);
            }
        }
        out
    }

    #[test]
    fn decimation_is_the_ceiling_of_rate_over_limit() {
        let hub = LiveHub::new(1000.0);
        assert_eq!(hub.decimation(500.0), 1);
        assert_eq!(hub.decimation(1000.0), 1);
        assert_eq!(hub.decimation(2000.0), 2);
        assert_eq!(hub.decimation(2500.0), 3);
        assert_eq!(hub.decimation(10_000.0), 10);
        assert_eq!(LiveHub::new(f64::NAN).max_rate_hz(), MAX_LIVE_RATE_HZ);
        assert_eq!(LiveHub::new(5000.0).max_rate_hz(), MAX_LIVE_RATE_HZ);
    }

    #[test]
    fn kept_samples_carry_the_peak_of_their_window() {
        let hub = LiveHub::new(1000.0);
        let mut rx = hub.subscribe();
        let rate_hz = 3000.0;
        let mut feed = hub.run_started("r", "C1", 3, rate_hz);
        assert_eq!(feed.decimation(), 3);
        // a single large error and a single late wake-up at cycles no multiple of 3
        let errs: Vec<(u64, f64, u64)> = (0..300u64)
            .map(|k| {
                let e = match k {
                    100 => -5e-4,
                    _ => 1e-6 * (k % 7) as f64,
                };
                (k, e, if k == 200 { 90_000 } else { 10_000 })
            })
            .collect();
        for &(k, e, w) in &errs {
            push(&mut feed, k, 1.0 / rate_hz, e, w);
        }
        feed.end("completed");
        let got = samples_of(&mut rx);
        assert_eq!(got.len(), 100);
        assert!(got.windows(2).all(|w| w[1].cycle == w[0].cycle + 3));
        // the sample closing each window has that window's largest |error|
        for s in &got {
            let window = errs
                .iter()
                .filter(|(k, _, _)| *k <= s.cycle && *k + 3 > s.cycle)
                .map(|(_, e, _)| *e)
                .fold(0.0_f64, |a: f64, e| if e.abs() > a.abs() { e } else { a });
            assert_eq!(s.error_m, window, "cycle {}", s.cycle);
        }
        // the peaks of the skipped cycles 100 and 200 are not hidden
        let peak = got.iter().find(|s| s.cycle == 102).unwrap();
        assert_eq!(peak.error_m, -5e-4);
        let late = got.iter().find(|s| s.cycle == 201).unwrap();
        assert_eq!(late.wake_latency_us, 90.0);
        // rate of kept samples on the bench clock
        let span = got.last().unwrap().t_s - got[0].t_s;
        assert!((got.len() - 1) as f64 / span <= hub.max_rate_hz() + 1e-9);
    }

    #[test]
    fn gaps_in_cycle_numbers_keep_the_grid() {
        let hub = LiveHub::new(1000.0);
        let mut rx = hub.subscribe();
        let mut feed = hub.run_started("r", "C1", 3, 2000.0);
        for k in [0u64, 1, 3, 5, 6, 9, 10] {
            push(&mut feed, k, 5e-4, 0.0, 0);
        }
        feed.flush();
        let kept: Vec<u64> = samples_of(&mut rx).iter().map(|s| s.cycle).collect();
        assert_eq!(kept, vec![0, 3, 5, 6, 9, 10]);
    }

    #[test]
    fn run_messages_frame_the_samples_and_late_joiners_see_the_run() {
        let hub = LiveHub::new(1000.0);
        assert!(hub.current_run().is_none());
        let mut feed = hub.run_started("name", "C4", 2, 1000.0);
        let mut late = hub.subscribe();
        assert!(matches!(
            hub.current_run(),
            Some(LiveMsg::RunStarted {
                decimation: 1,
                case: 2,
                ..
            })
        ));
        for k in 0..100 {
            push(&mut feed, k, 1e-3, 0.0, 0);
        }
        feed.end("stopped");
        assert!(hub.current_run().is_none());
        let mut n = 0;
        let mut batches = 0;
        let mut ended = false;
        while let Ok(m) = late.try_recv() {
            match m {
                LiveMsg::Samples { samples } => {
                    assert!(!ended);
                    batches += 1;
                    n += samples.len();
                }
                LiveMsg::RunEnded { name, reason } => {
                    assert_eq!((name.as_str(), reason.as_str()), ("name", "stopped"));
                    ended = true;
                }
                LiveMsg::RunStarted { .. } => panic!("sent before subscribing"),
            }
        }
        assert!(ended);
        assert_eq!(n, 100);
        // 100 ms of bench time in batches of ~25 ms
        assert!((3..=5).contains(&batches), "{batches}");
        let json = serde_json::to_string(&LiveMsg::RunEnded {
            name: "a".into(),
            reason: "b".into(),
        })
        .unwrap();
        assert_eq!(json, r#"{"type":"run_ended","name":"a","reason":"b"}"#);
    }

    #[test]
    fn a_lagging_subscriber_loses_old_batches_without_blocking_the_sender() {
        let hub = LiveHub::new(1000.0);
        let mut rx = hub.subscribe();
        let mut feed = hub.run_started("r", "C1", 3, 1000.0);
        let cycles = 1000 * 10;
        for k in 0..cycles {
            push(&mut feed, k, 1e-3, 0.0, 0);
        }
        feed.end("completed");
        let lost = match rx.try_recv() {
            Err(broadcast::error::TryRecvError::Lagged(n)) => n,
            other => panic!("expected a lag, got {other:?}"),
        };
        hub.note_lagged(lost);
        assert_eq!(hub.lagged_batches(), lost);
        let mut kept = 0;
        while rx.try_recv().is_ok() {
            kept += 1;
        }
        assert_eq!(kept, CHANNEL_CAPACITY);
    }

    #[test]
    fn bus_load_is_bits_over_window_time() {
        let mut m = BusLoadMeter::new(1_000_000, 0.1);
        // 3 frames of 119 bits (11-bit id, 8 bytes) per 1 ms for 100 ms: 35.7 %
        let mut t = 0u64;
        for _ in 0..=100 {
            for _ in 0..3 {
                m.count_bits(t, can_protocol::budget::frame_bits(false, 8));
            }
            t += 1_000_000;
        }
        let expected = 100.0 * 3.0 * 100.0 * f64::from(can_protocol::budget::frame_bits(false, 8))
            / (0.1 * 1e6);
        assert!((m.load_pct() - expected).abs() < 1e-6, "{}", m.load_pct());
    }
}
