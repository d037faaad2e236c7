//! The live view over the Foxglove WebSocket protocol: the [`LiveHub`]'s decimated samples and
//! run events published by the `foxglove` SDK's server on a loopback address, so that Foxglove
//! or Lichtblick can connect to a running bench (`ws://ADDR`, see `dashboards/README.md`).
//!
//! Channels (JSON messages with JSON schemas generated from the structs below; field names are
//! the run log's where the quantity is the same, so plots read alike on a log and a live bench):
//! [`TOPIC_CONTROL`] ([`LiveControl`]), [`TOPIC_TIMING`] ([`LiveTiming`]), [`TOPIC_EVENTS`]
//! ([`LiveEvent`]), and [`TOPIC_LOG`] (the well-known `foxglove.Log`, for the Log panel).
//!
//! Log time: the bench time of a sample mapped to the wall clock, not its receive time. Samples
//! reach the daemon in batches (~25 ms, see `live::BATCH_PERIOD_S`), so receive times would
//! stack a batch on one instant; instead each run is anchored when its first batch arrives
//! (`anchor = now - t_s` of the batch's last sample) and every sample is logged at
//! `anchor + t_s`, so the spacing on the plot is the bench's own. Events are logged at their
//! receive time. Log times never go backwards (each is at least the previous one). A client
//! that subscribes to the events during a run gets that run's `run_started` at once (to it
//! alone), so that it knows what it is looking at.
//!
//! The server speaks the `foxglove.sdk.v1` / `foxglove.sdk.v1.1` subprotocols of the SDK (the
//! former is the old `foxglove.websocket.v1` under a new name); a client that offers only
//! `foxglove.websocket.v1` is refused with HTTP 400 by the SDK (see `dashboards/README.md`).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use foxglove::messages::{log::Level, Log, Timestamp};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    Channel, Context, Encode, PartialMetadata, Schema, WebSocketServer, WebSocketServerHandle,
};
use schemars::JsonSchema;
use serde::Serialize;
use tokio::sync::broadcast::error::RecvError;
use tokio::task::JoinHandle;

use super::live::{LiveHub, LiveMsg, LiveSample};

/// Tracking of the run in progress.
pub const TOPIC_CONTROL: &str = "/live/control";
/// Loop timing and bus load of the run in progress.
pub const TOPIC_TIMING: &str = "/live/timing";
/// Run started / ended.
pub const TOPIC_EVENTS: &str = "/live/events";
/// The same events (and live-view notices) as `foxglove.Log` messages.
pub const TOPIC_LOG: &str = "/live/log";
/// Schema names of the JSON channels (as the run log's ros2msg names, by package and type).
pub const SCHEMA_CONTROL: &str = "spoolbench_live/Control";
pub const SCHEMA_TIMING: &str = "spoolbench_live/Timing";
pub const SCHEMA_EVENT: &str = "spoolbench_live/Event";
/// Every topic the server advertises.
pub const TOPICS: [&str; 4] = [TOPIC_CONTROL, TOPIC_TIMING, TOPIC_EVENTS, TOPIC_LOG];

/// Messages the server queues per client before dropping the oldest: ~5 s of samples at the
/// hub's largest rate (1 kHz, two sample channels), so a viewer stalled by a loaded host
/// catches up instead of losing data.
const CLIENT_BACKLOG_MESSAGES: usize = 10_000;
/// How long [`FoxgloveLive::stop`] waits for the clients' tasks to end.
const STOP_GRACE: Duration = Duration::from_secs(1);

/// Event levels, as in the run log's `/events` (`spoolbench_msgs/msg/Event`).
const LEVEL_INFO: u8 = 2;
const LEVEL_WARNING: u8 = 3;

/// `/live/control`: one kept cycle of the run in progress.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LiveControl {
    /// The axis (main spool) of the sample, 0-based: one message per axis per kept cycle, axis
    /// 0 first, as the run log's `/control` (a layout splits them with `{axis==1}`).
    pub axis: u8,
    /// Cycle number in the run (0 = the first cycle).
    pub cycle: u64,
    /// Bench time, cycle x period, s.
    pub t_s: f64,
    /// Reference x1d, m.
    pub ref_position_m: f64,
    /// Measured position y, m.
    pub position_m: f64,
    /// Tracking error position - reference of largest magnitude since the previous kept
    /// cycle (so that a peak between two kept cycles shows), m.
    pub error_m: f64,
    /// Lumped disturbance estimate x4_hat, m/s^3; null when the controller has none.
    pub x4_hat_m_s3: f64,
    /// Pilot command u, V.
    pub pilot_command_v: f64,
    /// The valve is enabled (not in the safe state).
    pub enabled: bool,
}

/// `/live/timing`: the core's loop timing and the measured bus load at a kept cycle.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LiveTiming {
    /// Cycle number in the run.
    pub cycle: u64,
    /// Bench time, s.
    pub t_s: f64,
    /// Largest wake-up latency (actual wake - deadline) since the previous kept cycle, ns.
    pub wake_latency_max_ns: f64,
    /// Largest execution time since the previous kept cycle, ns.
    pub exec_max_ns: f64,
    /// Overruns of the core since the run started (cumulative).
    pub overruns_total: u64,
    /// Measured bus load over the last ~100 ms (worst-case frame bits over a 1 Mbit/s bus), %.
    pub bus_load_pct: f64,
}

/// `/live/events`: a run started or ended. Fields that do not apply to the event are empty
/// strings or 0 (one flat schema: viewers plot and filter flat fields best).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LiveEvent {
    /// `run_started`, `run_ended` or `live_samples_lost`.
    pub code: String,
    /// 2 info, 3 warning (the run log's event levels).
    pub level: u8,
    /// One human-readable line.
    pub text: String,
    /// The run's name (its MCAP is `<log_dir>/<run>.mcap`).
    pub run: String,
    /// Controller of the run (`run_started`).
    pub controller: String,
    /// Paper case 1-4 of the run (`run_started`).
    pub case: u8,
    /// Control rate of the run, Hz (`run_started`).
    pub rate_hz: f64,
    /// One sample is published per this many cycles (`run_started`).
    pub decimation: u32,
    /// Why the run ended (`run_ended`).
    pub reason: String,
    /// Sample batches the live view lost because it fell behind (`live_samples_lost`).
    pub lost_batches: u64,
}

/// An address the Foxglove server may not use, or a server that did not start.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveLiveError {
    #[error(
        "foxglove live view: {0} is not a loopback address (the Foxglove WebSocket server has \
         no authentication, so it only listens on 127.0.0.1/::1)"
    )]
    NotLoopback(SocketAddr),
    #[error("foxglove live view: cannot start the WebSocket server on {addr}: {source}")]
    Start {
        addr: SocketAddr,
        #[source]
        source: foxglove::FoxgloveError,
    },
}

/// The running server and the task that feeds it from the hub.
pub struct FoxgloveLive {
    server: WebSocketServerHandle,
    pump: JoinHandle<()>,
    addr: SocketAddr,
}

impl FoxgloveLive {
    /// Starts the server on `addr` (loopback only; port 0 picks a free port) in the current
    /// tokio runtime and publishes everything `hub` broadcasts from now on.
    pub async fn start(
        addr: SocketAddr,
        bench_id: &str,
        hub: &LiveHub,
    ) -> Result<Self, FoxgloveLiveError> {
        if !addr.ip().is_loopback() {
            return Err(FoxgloveLiveError::NotLoopback(addr));
        }
        // subscribe before the server accepts anyone: nothing sent after start is missed
        let rx = hub.subscribe();
        let ctx = Context::new();
        let publisher = Publisher::new(&ctx, bench_id);
        let late = Arc::new(LateJoiner {
            hub: hub.clone(),
            events: Arc::clone(&publisher.events),
        });
        let host = match addr {
            SocketAddr::V4(a) => a.ip().to_string(),
            SocketAddr::V6(a) => format!("[{}]", a.ip()),
        };
        let server = WebSocketServer::new()
            .context(&ctx)
            .name(format!("spoolbench {bench_id}"))
            .bind(host, addr.port())
            .message_backlog_size(CLIENT_BACKLOG_MESSAGES)
            .listener(late)
            .start()
            .await
            .map_err(|source| FoxgloveLiveError::Start { addr, source })?;
        let addr = SocketAddr::new(addr.ip(), server.port());
        let pump = tokio::spawn(pump(rx, hub.clone(), publisher, ctx));
        Ok(Self { server, pump, addr })
    }

    /// The address the server listens on (with the port it got if 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL a Foxglove/Lichtblick "Foxglove WebSocket" connection opens.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Closes the clients' connections and stops publishing.
    pub async fn stop(self) {
        self.pump.abort();
        let _ = tokio::time::timeout(STOP_GRACE, self.server.stop().wait()).await;
    }
}

/// Moves the hub's messages to the Foxglove channels until the hub is gone.
async fn pump(
    mut rx: tokio::sync::broadcast::Receiver<LiveMsg>,
    hub: LiveHub,
    mut publisher: Publisher,
    // the channels' context: kept alive as long as they publish
    _ctx: Arc<Context>,
) {
    loop {
        match rx.recv().await {
            Ok(msg) => publisher.publish(&msg, wall_clock_ns()),
            Err(RecvError::Lagged(n)) => {
                hub.note_lagged(n);
                tracing::debug!("foxglove live view: lost {n} sample batches (fell behind)");
                publisher.samples_lost(n, wall_clock_ns());
            }
            Err(RecvError::Closed) => return,
        }
    }
}

fn wall_clock_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Bench time -> log time (see the module doc): anchored per run, never going backwards.
#[derive(Debug, Default, Clone)]
struct LogClock {
    /// Wall-clock ns of bench time 0 of the run in progress; `None` until its first batch.
    /// Integer ns: an f64 of ns since 1970 has a resolution of only 256 ns.
    anchor_ns: Option<i128>,
    last_ns: u64,
}

impl LogClock {
    /// A new run: the next batch sets the anchor.
    fn new_run(&mut self) {
        self.anchor_ns = None;
    }

    /// Log times of a batch received at `now_ns`, in order; a sample with a non-finite bench
    /// time is logged at the previous one's time.
    fn batch(&mut self, samples: &[LiveSample], now_ns: u64) -> Vec<u64> {
        if self.anchor_ns.is_none() {
            if let Some(last) = samples.iter().rev().find(|s| s.t_s.is_finite()) {
                self.anchor_ns = Some(i128::from(now_ns) - bench_ns(last.t_s));
            }
        }
        samples
            .iter()
            .map(|s| {
                let t = match self.anchor_ns {
                    Some(a) if s.t_s.is_finite() => {
                        u64::try_from((a + bench_ns(s.t_s)).max(0)).unwrap_or(u64::MAX)
                    }
                    _ => self.last_ns,
                };
                self.stamp(t)
            })
            .collect()
    }

    /// `t_ns`, or the previous log time if that is later.
    fn stamp(&mut self, t_ns: u64) -> u64 {
        self.last_ns = self.last_ns.max(t_ns);
        self.last_ns
    }
}

/// Tells a client that subscribes to [`TOPIC_EVENTS`] during a run which run it is looking at
/// (the run's `run_started`, sent to that client only, at its subscription time).
struct LateJoiner {
    hub: LiveHub,
    events: Arc<Channel<LiveEvent>>,
}

impl ServerListener for LateJoiner {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.topic() != TOPIC_EVENTS {
            return;
        }
        if let Some(run) = self.hub.current_run() {
            self.events.log_with_meta_to_sink(
                &event_of(&run),
                PartialMetadata::with_log_time(wall_clock_ns()),
                client.sink_id(),
            );
        }
    }
}

/// A channel of `T` with its generated JSON schema under a stable `name` (the SDK names it after
/// the Rust type path, which would change with any refactoring of this module).
fn json_channel<T: Encode>(ctx: &Arc<Context>, topic: &str, name: &str) -> Channel<T> {
    let schema = T::get_schema().map(|s| Schema::new(name, s.encoding, s.data));
    ctx.channel_builder(topic).schema(schema).build()
}

/// A finite bench time in whole ns (saturating far beyond any run's length).
fn bench_ns(t_s: f64) -> i128 {
    (t_s * 1e9).round() as i128
}

/// The channels and the clock.
struct Publisher {
    control: Channel<LiveControl>,
    timing: Channel<LiveTiming>,
    /// Shared with the [`LateJoiner`].
    events: Arc<Channel<LiveEvent>>,
    log: Channel<Log>,
    clock: LogClock,
    /// `Log.name`: which bench said it.
    source: String,
}

impl Publisher {
    fn new(ctx: &Arc<Context>, bench_id: &str) -> Self {
        Self {
            control: json_channel(ctx, TOPIC_CONTROL, SCHEMA_CONTROL),
            timing: json_channel(ctx, TOPIC_TIMING, SCHEMA_TIMING),
            events: Arc::new(json_channel(ctx, TOPIC_EVENTS, SCHEMA_EVENT)),
            log: ctx.channel_builder(TOPIC_LOG).build(),
            clock: LogClock::default(),
            source: format!("spoolbench {bench_id}"),
        }
    }

    fn publish(&mut self, msg: &LiveMsg, now_ns: u64) {
        match msg {
            LiveMsg::Samples { samples } => {
                let times = self.clock.batch(samples, now_ns);
                for (s, t) in samples.iter().zip(times) {
                    let meta = || PartialMetadata::with_log_time(t);
                    self.control.log_with_meta(&control_of(s), meta());
                    // the loop's timing is one per cycle: axis 0's sample carries it
                    if s.axis == 0 {
                        self.timing.log_with_meta(&timing_of(s), meta());
                    }
                }
            }
            LiveMsg::RunStarted { .. } => {
                self.clock.new_run();
                self.event(event_of(msg), now_ns);
            }
            LiveMsg::RunEnded { .. } => {
                self.event(event_of(msg), now_ns);
                self.clock.new_run();
            }
        }
    }

    fn samples_lost(&mut self, batches: u64, now_ns: u64) {
        let ev = LiveEvent {
            code: "live_samples_lost".into(),
            level: LEVEL_WARNING,
            text: format!("the live view fell behind and lost {batches} sample batches"),
            lost_batches: batches,
            ..empty_event()
        };
        self.event(ev, now_ns);
    }

    fn event(&mut self, ev: LiveEvent, now_ns: u64) {
        let t = self.clock.stamp(now_ns);
        let level = if ev.level >= LEVEL_WARNING {
            Level::Warning
        } else {
            Level::Info
        };
        self.log.log_with_meta(
            &Log {
                timestamp: Some(Timestamp::new(
                    (t / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
                    (t % 1_000_000_000) as u32,
                )),
                level: level as i32,
                message: ev.text.clone(),
                name: self.source.clone(),
                ..Log::default()
            },
            PartialMetadata::with_log_time(t),
        );
        self.events
            .log_with_meta(&ev, PartialMetadata::with_log_time(t));
    }
}

fn control_of(s: &LiveSample) -> LiveControl {
    LiveControl {
        axis: s.axis,
        cycle: s.cycle,
        t_s: s.t_s,
        ref_position_m: s.ref_position_m,
        position_m: s.position_m,
        error_m: s.error_m,
        x4_hat_m_s3: s.disturbance_est_m_s3,
        pilot_command_v: s.pilot_command_v,
        enabled: s.enabled,
    }
}

fn timing_of(s: &LiveSample) -> LiveTiming {
    LiveTiming {
        cycle: s.cycle,
        t_s: s.t_s,
        wake_latency_max_ns: s.wake_latency_us * 1e3,
        exec_max_ns: s.exec_us * 1e3,
        overruns_total: s.overruns_total,
        bus_load_pct: s.bus_load_pct,
    }
}

fn empty_event() -> LiveEvent {
    LiveEvent {
        code: String::new(),
        level: LEVEL_INFO,
        text: String::new(),
        run: String::new(),
        controller: String::new(),
        case: 0,
        rate_hz: 0.0,
        decimation: 0,
        reason: String::new(),
        lost_batches: 0,
    }
}

/// The event of a run message (`Samples` has none: an empty event).
fn event_of(msg: &LiveMsg) -> LiveEvent {
    match msg {
        LiveMsg::RunStarted {
            name,
            controller,
            case,
            rate_hz,
            decimation,
            axes,
        } => LiveEvent {
            code: "run_started".into(),
            text: format!(
                "run {name} started: case {case}, {controller} at {rate_hz} Hz, one sample \
                 published per {decimation} cycles{}",
                match axes.len() {
                    0 | 1 => String::new(),
                    _ => format!(", axes {} (/live/control's axis 0..)", axes.join(" + ")),
                }
            ),
            run: name.clone(),
            controller: controller.clone(),
            case: *case,
            rate_hz: *rate_hz,
            decimation: *decimation,
            ..empty_event()
        },
        LiveMsg::RunEnded { name, reason } => LiveEvent {
            code: "run_ended".into(),
            text: format!("run {name} ended: {reason}"),
            run: name.clone(),
            reason: reason.clone(),
            ..empty_event()
        },
        LiveMsg::Samples { .. } => empty_event(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(cycle: u64, t_s: f64) -> LiveSample {
        LiveSample {
            axis: 0,
            t_s,
            cycle,
            ref_position_m: 1e-3,
            position_m: 1.1e-3,
            error_m: 1e-4,
            disturbance_est_m_s3: f64::NAN,
            pilot_command_v: 0.25,
            wake_latency_us: 12.5,
            exec_us: 3.0,
            overruns_total: 7,
            bus_load_pct: 30.0,
            enabled: true,
        }
    }

    #[test]
    fn samples_are_spaced_by_bench_time_from_an_anchor_at_the_first_batch() {
        let mut clock = LogClock::default();
        let now = 1_700_000_000_000_000_000u64;
        let first: Vec<LiveSample> = (0..5).map(|k| sample(k, k as f64 * 1e-3)).collect();
        let t = clock.batch(&first, now);
        // the batch's last sample is "now", the others before it by their bench time
        assert_eq!(*t.last().unwrap(), now);
        assert_eq!(t[0], now - 4_000_000);
        assert!(t.windows(2).all(|w| w[1] - w[0] == 1_000_000), "{t:?}");
        // a later batch, received late, keeps the bench spacing (not its receive time)
        let second: Vec<LiveSample> = (5..8).map(|k| sample(k, k as f64 * 1e-3)).collect();
        let t2 = clock.batch(&second, now + 50_000_000);
        assert_eq!(t2, vec![now + 1_000_000, now + 2_000_000, now + 3_000_000]);
    }

    #[test]
    fn a_new_run_is_anchored_again_and_log_time_never_goes_back() {
        let mut clock = LogClock::default();
        let now = 1_000_000_000_000u64;
        let t = clock.batch(&[sample(900, 0.9)], now);
        assert_eq!(t, vec![now]);
        let ended = clock.stamp(now - 5);
        assert_eq!(
            ended, now,
            "an event received 'earlier' is not logged before a sample"
        );
        clock.new_run();
        // the next run starts again at bench time 0, one second later on the wall clock
        let t = clock.batch(&[sample(0, 0.0), sample(1, 1e-3)], now + 1_000_000_000);
        assert_eq!(t, vec![now + 999_000_000, now + 1_000_000_000]);
        // a sample without a usable bench time takes the previous log time
        let t = clock.batch(&[sample(2, f64::NAN)], now + 2_000_000_000);
        assert_eq!(t, vec![now + 1_000_000_000]);
    }

    #[test]
    fn messages_carry_the_live_sample_in_the_run_log_units() {
        let s = sample(42, 0.042);
        let c = control_of(&s);
        assert_eq!((c.cycle, c.t_s, c.error_m), (42, 0.042, 1e-4));
        assert!(c.x4_hat_m_s3.is_nan());
        let t = timing_of(&s);
        assert_eq!((t.wake_latency_max_ns, t.exec_max_ns), (12_500.0, 3_000.0));
        assert_eq!((t.overruns_total, t.bus_load_pct), (7, 30.0));
        // no estimate: null in JSON (a viewer shows a gap)
        let json = serde_json::to_value(&c).unwrap();
        assert!(json["x4_hat_m_s3"].is_null(), "{json}");
        let ev = event_of(&LiveMsg::RunStarted {
            name: "r1".into(),
            controller: "C1-pred".into(),
            case: 3,
            rate_hz: 2000.0,
            decimation: 2,
            axes: vec!["axis0".into()],
        });
        assert_eq!(
            (ev.code.as_str(), ev.run.as_str(), ev.case, ev.decimation),
            ("run_started", "r1", 3, 2)
        );
        assert!(!ev.text.contains("axes"), "{}", ev.text);
        // a two-axis run: its axes named, each sample's axis on /live/control
        let ev = event_of(&LiveMsg::RunStarted {
            name: "r2".into(),
            controller: "C1-pred".into(),
            case: 3,
            rate_hz: 1000.0,
            decimation: 1,
            axes: vec!["hp".into(), "lp".into()],
        });
        assert!(ev.text.contains("axes hp + lp"), "{}", ev.text);
        let c1 = control_of(&LiveSample { axis: 1, ..s });
        assert_eq!(serde_json::to_value(&c1).unwrap()["axis"], 1);
        let ev = event_of(&LiveMsg::RunEnded {
            name: "r1".into(),
            reason: "completed".into(),
        });
        assert_eq!(
            (ev.code.as_str(), ev.reason.as_str()),
            ("run_ended", "completed")
        );
    }

    #[test]
    fn the_schemas_name_every_field_of_the_messages() {
        for (schema, value) in [
            (
                LiveControl::get_schema(),
                serde_json::to_value(control_of(&sample(1, 1e-3))).unwrap(),
            ),
            (
                LiveTiming::get_schema(),
                serde_json::to_value(timing_of(&sample(1, 1e-3))).unwrap(),
            ),
            (
                LiveEvent::get_schema(),
                serde_json::to_value(empty_event()).unwrap(),
            ),
        ] {
            let schema = schema.expect("a JSON schema");
            assert_eq!(schema.encoding, "jsonschema");
            let parsed: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            let props = parsed["properties"].as_object().expect("properties");
            let fields = value.as_object().unwrap();
            assert_eq!(
                props.keys().collect::<Vec<_>>(),
                fields.keys().collect::<Vec<_>>(),
                "{}",
                schema.name
            );
        }
    }

    #[tokio::test]
    async fn a_non_loopback_address_is_refused_before_anything_listens() {
        let hub = LiveHub::new(1000.0);
        let addr: SocketAddr = "0.0.0.0:0".parse().unwrap();
        let err = FoxgloveLive::start(addr, "b", &hub)
            .await
            .err()
            .expect("refused");
        assert!(matches!(err, FoxgloveLiveError::NotLoopback(a) if a == addr));
        assert!(err.to_string().contains("0.0.0.0:0"), "{err}");
    }
}
