//! Decimated live samples of the run in progress, broadcast to the web dashboard and Foxglove:
//! the bridge feeds a [`LiveFeed`] each cycle; subscribers of the [`LiveHub`] get batches.
//!
//! Decimation rule: at a run rate `r` and a hub limit `m` (<= 1 kHz) the decimation is
//! `D = ceil(r / m)`, and one sample is kept per window of `D` cycles: the first cycle whose
//! number reaches the next multiple of `D` (so gaps in the cycle numbers do not shift the grid).
//! That sample carries its own cycle's values except for three that are taken over the whole
//! window since the previous kept sample, so that a peak between two kept cycles is not hidden:
//! `error_m` is the window's error of largest magnitude (with its sign), and `wake_latency_us` /
//! `exec_us` are the window's maxima. A run of more than one axis gives one sample per axis per
//! kept cycle (`axis`, axis 0 first, as `/control`), each axis with its own error window; the
//! loop's timing is one for the cycle, and an axis's sample carries axis 0's of the same cycle.
//! The bridge never blocks on the hub: batches are sent with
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
    /// The axis (main spool) of the sample, 0-based, in the core's order (`RunStarted::axes`).
    pub axis: u8,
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
        /// The axes' names in the core's order (one per `LiveSample::axis`); one entry in a
        /// one-axis run.
        axes: Vec<String>,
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

    /// Announces a one-axis run and returns the feed the bridge pushes its cycles into.
    pub fn run_started(&self, name: &str, controller: &str, case: u8, rate_hz: f64) -> LiveFeed {
        self.run_started_axes(name, controller, case, rate_hz, &["axis0".to_owned()])
    }

    /// Announces a run of the named `axes` (the core's order; at least one) and returns the
    /// feed the bridge pushes each axis's cycles into.
    pub fn run_started_axes(
        &self,
        name: &str,
        controller: &str,
        case: u8,
        rate_hz: f64,
        axes: &[String],
    ) -> LiveFeed {
        let decimation = self.decimation(rate_hz);
        let axes = match axes {
            [] => vec!["axis0".to_owned()],
            a => a.to_vec(),
        };
        let count = axes.len();
        let msg = LiveMsg::RunStarted {
            name: name.to_owned(),
            controller: controller.to_owned(),
            case,
            rate_hz,
            decimation,
            axes,
        };
        *self
            .shared
            .current
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = Some(msg.clone());
        // no subscriber is not an error: nobody is watching
        let _ = self.tx.send(msg);
        LiveFeed::new(self.clone(), name.to_owned(), decimation, count)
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
    /// Per axis: the next cycle to keep and the largest-|error| (signed) of its open window.
    axes: Vec<AxisWindow>,
    /// The loop's window at axis 0's last record (its kept sample and the other axes' samples
    /// of that cycle carry it): wake latency and execution maxima (µs), overruns, bus load.
    loop_of_kept: (f64, f64, u64, f64),
    /// Wake latency and execution maxima of the open window (the loop's: one per cycle).
    window_wake_ns: u64,
    window_exec_ns: u64,
    batch: Vec<LiveSample>,
    batch_start_t_s: f64,
    /// Bus load of this run's frames.
    pub bus: BusLoadMeter,
}

/// One axis's decimation window in a [`LiveFeed`].
#[derive(Debug, Clone, Copy)]
struct AxisWindow {
    next_keep_cycle: u64,
    err_m: f64,
}

impl LiveFeed {
    fn new(hub: LiveHub, name: String, decimation: u32, axes: usize) -> Self {
        let axes = axes.max(1);
        let per_batch = ((hub.max_rate_hz() * BATCH_PERIOD_S).ceil() as usize + 1) * axes;
        Self {
            hub,
            name,
            decimation: u64::from(decimation.max(1)),
            axes: vec![
                AxisWindow {
                    next_keep_cycle: 0,
                    err_m: f64::NAN,
                };
                axes
            ],
            loop_of_kept: (0.0, 0.0, 0, 0.0),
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

    /// [`Self::push`] with the timing given by its parts (axis 0's record: the loop's timing
    /// is counted with it).
    pub fn push_cycle(
        &mut self,
        rec: &CycleRecord,
        wake_latency_ns: u64,
        exec_ns: u64,
        overruns_total: u64,
    ) {
        if rec.axis != 0 {
            return self.push_axis(rec);
        }
        self.window_wake_ns = self.window_wake_ns.max(wake_latency_ns);
        self.window_exec_ns = self.window_exec_ns.max(exec_ns);
        self.loop_of_kept = (
            self.window_wake_ns as f64 * 1e-3,
            self.window_exec_ns as f64 * 1e-3,
            overruns_total,
            self.bus.load_pct(),
        );
        let Some(sample) = self.keep(rec) else {
            return;
        };
        self.window_wake_ns = 0;
        self.window_exec_ns = 0;
        self.add(sample);
    }

    /// The record of a further axis (1..) of the cycle whose axis 0 was pushed last; a record
    /// of an axis the run does not have is left out.
    pub fn push_axis(&mut self, rec: &CycleRecord) {
        if rec.axis == 0 || usize::from(rec.axis) >= self.axes.len() {
            return;
        }
        if let Some(sample) = self.keep(rec) {
            self.add(sample);
        }
    }

    /// Counts `rec` in its axis's error window; the sample when its cycle is kept.
    fn keep(&mut self, rec: &CycleRecord) -> Option<LiveSample> {
        let w = self.axes.get_mut(usize::from(rec.axis))?;
        // the window's extreme (a NaN error, a cycle without a measurement, never wins)
        if !rec.error_m.is_nan() && (w.err_m.is_nan() || rec.error_m.abs() > w.err_m.abs()) {
            w.err_m = rec.error_m;
        }
        if rec.cycle < w.next_keep_cycle {
            return None;
        }
        w.next_keep_cycle = (rec.cycle / self.decimation + 1) * self.decimation;
        let error_m = std::mem::replace(&mut w.err_m, f64::NAN);
        // the loop's window as axis 0's record of the cycle left it
        let (wake_latency_us, exec_us, overruns_total, bus_load_pct) = self.loop_of_kept;
        Some(LiveSample {
            axis: rec.axis,
            t_s: rec.t_s,
            cycle: rec.cycle,
            ref_position_m: rec.ref_position_m,
            position_m: rec.position_m,
            error_m,
            disturbance_est_m_s3: rec.x4_hat_m_s3,
            pilot_command_v: rec.pilot_command_v,
            wake_latency_us,
            exec_us,
            overruns_total,
            bus_load_pct,
            enabled: rec.enabled,
        })
    }

    /// Adds a kept sample to the batch; a batch is sent once it spans [`BATCH_PERIOD_S`] (or is
    /// full) at the last axis of a cycle, so that a cycle's axes travel together.
    fn add(&mut self, sample: LiveSample) {
        if self.batch.is_empty() {
            self.batch_start_t_s = sample.t_s;
        }
        self.batch.push(sample);
        let last_axis = usize::from(sample.axis) + 1 == self.axes.len();
        if (last_axis && sample.t_s - self.batch_start_t_s >= BATCH_PERIOD_S)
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
#[path = "live_tests.rs"]
mod tests;
