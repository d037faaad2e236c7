//! The Foxglove live view on a real loopback bench: a hand-written Foxglove WebSocket client
//! (the protocol's JSON `serverInfo` / `advertise` / `subscribe` and binary `messageData`)
//! connects to the daemon's `foxglove` server, checks the advertised channels and the live
//! layout against them, and follows a run: its samples must be the run log's own cycles,
//! decimated as announced, with increasing cycles and log times.

use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use daemon::client::ApiClient;
use daemon::foxglove_live::{
    SCHEMA_CONTROL, SCHEMA_EVENT, SCHEMA_TIMING, TOPICS, TOPIC_CONTROL, TOPIC_EVENTS, TOPIC_LOG,
    TOPIC_TIMING,
};
use daemon::launch::build_release_bins;
use daemon::orchestrate::{free_tcp_port, loopback_bench, BenchProcesses};
use daemon::{BenchConfig, RunResult, Scenario};
use futures_util::{SinkExt, StreamExt};
use mcap_log::read_run;
use serde_json::{json, Value};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::{self, Message};
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

const RATE_HZ: f64 = 1000.0;
const DELAY_PERIODS: f64 = 1.0;
/// The live rate limit of this bench: a 1 kHz run is published every 4th cycle, so the test
/// sees the decimation at work.
const LIVE_MAX_RATE_HZ: f64 = 250.0;
const RUN_S: f64 = 1.5;
/// Generous: a loaded 2-core CI host starts processes and runs slowly.
const TIMEOUT: Duration = Duration::from_secs(120);
/// The SDK's subprotocol with inline schemas (the old `foxglove.websocket.v1` renamed).
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

/// One advertised channel.
#[derive(Debug, Clone)]
struct ChannelAd {
    id: u64,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
    /// The schema's top-level `properties` (JSON schemas only).
    properties: BTreeSet<String>,
}

/// A binary `messageData` frame: opcode 0x01, u32 subscription id, u64 log time (both little
/// endian), payload.
fn message_data(frame: &[u8]) -> Result<(u32, u64, &[u8]), String> {
    if frame.len() < 13 {
        return Err(format!("binary frame of {} bytes", frame.len()));
    }
    if frame[0] != 0x01 {
        return Err(format!("binary opcode {:#04x}", frame[0]));
    }
    let sub = u32::from_le_bytes(frame[1..5].try_into().unwrap());
    let t = u64::from_le_bytes(frame[5..13].try_into().unwrap());
    Ok((sub, t, &frame[13..]))
}

async fn connect(url: &str, subprotocol: &str) -> Result<(Ws, String), tungstenite::Error> {
    let mut req = url.into_client_request()?;
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_str(subprotocol).unwrap(),
    );
    let (ws, resp) = tokio_tungstenite::connect_async(req).await?;
    let agreed = resp
        .headers()
        .get("sec-websocket-protocol")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_owned();
    Ok((ws, agreed))
}

/// The next text (JSON) or binary message, skipping pings, within `deadline`.
async fn next(ws: &mut Ws, deadline: Instant) -> Message {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = tokio::time::timeout(left, ws.next())
            .await
            .expect("timed out waiting for the Foxglove server")
            .expect("the Foxglove server closed the connection")
            .expect("WebSocket error");
        match msg {
            Message::Text(_) | Message::Binary(_) => return msg,
            Message::Close(c) => panic!("the Foxglove server closed the connection: {c:?}"),
            _ => {}
        }
    }
}

fn parse_ad(ch: &Value) -> (String, ChannelAd) {
    let s = |k: &str| {
        ch[k]
            .as_str()
            .unwrap_or_else(|| panic!("{k} in {ch}"))
            .to_owned()
    };
    let schema_encoding = s("schemaEncoding");
    let properties = if schema_encoding == "jsonschema" {
        let schema: Value = serde_json::from_str(&s("schema")).expect("JSON schema");
        schema["properties"]
            .as_object()
            .map(|p| p.keys().cloned().collect())
            .unwrap_or_default()
    } else {
        BTreeSet::new()
    };
    (
        s("topic"),
        ChannelAd {
            id: ch["id"].as_u64().expect("channel id"),
            encoding: s("encoding"),
            schema_name: s("schemaName"),
            schema_encoding,
            properties,
        },
    )
}

/// The server's first messages: `serverInfo`, then `advertise` until every live topic is known.
async fn handshake(ws: &mut Ws, deadline: Instant) -> (Value, BTreeMap<String, ChannelAd>) {
    let Message::Text(first) = next(ws, deadline).await else {
        panic!("a binary message before serverInfo")
    };
    let info: Value = serde_json::from_str(first.as_str()).unwrap();
    assert_eq!(info["op"], "serverInfo", "{info}");
    let mut channels: BTreeMap<String, ChannelAd> = BTreeMap::new();
    while !TOPICS.iter().all(|t| channels.contains_key(*t)) {
        if let Message::Text(t) = next(ws, deadline).await {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["op"] == "advertise" {
                channels.extend(v["channels"].as_array().unwrap().iter().map(parse_ad));
            }
        }
    }
    (info, channels)
}

/// The next `messageData` of subscription `sub`, as JSON, with its log time.
async fn next_data(ws: &mut Ws, sub: u32, deadline: Instant) -> (u64, Value) {
    loop {
        if let Message::Binary(frame) = next(ws, deadline).await {
            let (s, t, payload) = message_data(&frame).unwrap();
            if s == sub {
                return (t, serde_json::from_slice(payload).expect("JSON payload"));
            }
        }
    }
}

/// Every `topic.field` a Foxglove layout names (plot paths, state transitions, raw messages).
fn layout_references(layout: &Value) -> Vec<(String, Option<String>)> {
    let mut out = Vec::new();
    for (id, panel) in layout["configById"].as_object().expect("configById") {
        for p in panel["paths"].as_array().into_iter().flatten() {
            let v = p["value"].as_str().unwrap_or_else(|| panic!("{id}: path"));
            let (topic, field) = v.split_once('.').unwrap_or((v, ""));
            // a `{field==value}` filter (one axis of `/live/control`) names a field too
            let (topic, filter) = match topic.split_once('{') {
                Some((t, f)) => (t, f.trim_end_matches('}').split("==").next()),
                None => (topic, None),
            };
            out.push((topic.to_owned(), Some(field.to_owned())));
            if let Some(f) = filter {
                out.push((topic.to_owned(), Some(f.to_owned())));
            }
        }
        // RawMessages and the Log ("RosOut") panel name a topic only
        for key in ["topicPath", "topicToRender"] {
            if let Some(t) = panel[key].as_str() {
                out.push((t.to_owned(), None));
            }
        }
    }
    out
}

/// The panel ids placed in a layout's mosaic tree.
fn placed_panels(node: &Value, out: &mut BTreeSet<String>) {
    match node {
        Value::String(id) => {
            out.insert(id.clone());
        }
        Value::Object(o) => {
            for key in ["first", "second"] {
                if let Some(n) = o.get(key) {
                    placed_panels(n, out);
                }
            }
        }
        _ => {}
    }
}

struct Received {
    started: Option<Value>,
    ended: Option<Value>,
    /// (log time, message) per topic, in arrival order.
    by_topic: BTreeMap<String, Vec<(u64, Value)>>,
    /// Raw `foxglove.Log` payloads.
    logs: usize,
}

/// One bench at a time: two would share the two CPUs and disturb each other's timing.
static SERIAL: Mutex<()> = Mutex::new(());

/// A loopback bench with the Foxglove server on a free port, and the run the tests follow.
struct LiveBench {
    bench: BenchProcesses,
    cfg: BenchConfig,
    fox: SocketAddr,
    dir: PathBuf,
    sc: Scenario,
}

impl LiveBench {
    fn start(tag: &str) -> Self {
        let bins = build_release_bins(&workspace_root()).expect("release binaries");
        let id = format!("fox{tag}-{}", std::process::id());
        let dir = std::env::temp_dir().join(format!("spoolbench-{id}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut cfg = loopback_bench(&id, &dir).unwrap();
        let fox = SocketAddr::from(([127, 0, 0, 1], free_tcp_port().unwrap()));
        cfg.foxglove = Some(fox);
        cfg.live.max_rate_hz = LIVE_MAX_RATE_HZ;
        let bench = BenchProcesses::start_from(&cfg, tag, RATE_HZ, DELAY_PERIODS, Some(&bins))
            .expect("bench start");
        let sc = Scenario {
            case: 3,
            controller: "C1-pred".into(),
            rate_hz: RATE_HZ,
            delay_periods: DELAY_PERIODS,
            duration_s: Some(RUN_S),
            name: Some(id),
            stimulus: None,
            axes: vec![],
        };
        Self {
            bench,
            cfg,
            fox,
            dir,
            sc,
        }
    }

    /// Stops the bench and removes its files.
    fn finish(self) {
        let _ = self.bench.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn a_foxglove_client_follows_a_run_on_the_live_channels() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let live = LiveBench::start("ws");
    let (cfg, fox, sc) = (live.cfg.clone(), live.fox, live.sc.clone());
    let name = sc.name.clone().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (channels, rx, result) = rt.block_on(async {
        let url = format!("ws://{fox}");
        let deadline = Instant::now() + TIMEOUT;
        // the daemon's API answered, so its Foxglove server listens already; the old
        // subprotocol name alone is refused by the SDK (HTTP 400)
        match connect(&url, "foxglove.websocket.v1").await {
            Err(tungstenite::Error::Http(r)) => assert_eq!(r.status().as_u16(), 400),
            Err(e) => panic!("expected HTTP 400 for foxglove.websocket.v1, got {e}"),
            Ok(_) => panic!("foxglove.websocket.v1 alone was accepted (update the docs)"),
        }
        let (mut ws, agreed) = connect(&url, SUBPROTOCOL).await.expect("connect");
        assert_eq!(agreed, SUBPROTOCOL);

        let (info, channels) = handshake(&mut ws, deadline).await;
        let server_name = info["name"].as_str().unwrap_or("");
        assert!(server_name.contains(&cfg.bench_id), "{info}");
        let subs: Vec<Value> = TOPICS
            .iter()
            .zip(1u64..)
            .map(|(t, id)| json!({"id": id, "channelId": channels[*t].id}))
            .collect();
        let topic_of_sub: BTreeMap<u32, &str> = TOPICS
            .iter()
            .copied()
            .zip(1u32..)
            .map(|(t, i)| (i, t))
            .collect();
        ws.send(Message::Text(
            json!({"op": "subscribe", "subscriptions": subs})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();

        // the run, started through the control API as the CLI does, while this task reads
        let api_addr = cfg.api;
        let run = tokio::task::spawn_blocking(move || {
            ApiClient::new(api_addr).run(&sc, TIMEOUT).expect("the run")
        });
        let mut rx = Received {
            started: None,
            ended: None,
            by_topic: BTreeMap::new(),
            logs: 0,
        };
        while rx.ended.is_none() {
            let Message::Binary(frame) = next(&mut ws, deadline).await else {
                continue;
            };
            let (sub, t, payload) = message_data(&frame).unwrap();
            let topic = *topic_of_sub
                .get(&sub)
                .unwrap_or_else(|| panic!("subscription {sub}"));
            if topic == TOPIC_LOG {
                assert!(!payload.is_empty());
                rx.logs += 1;
                continue;
            }
            let v: Value = serde_json::from_slice(payload)
                .unwrap_or_else(|e| panic!("{topic}: not JSON ({e})"));
            if topic == TOPIC_EVENTS && v["run"] == name.as_str() {
                match v["code"].as_str() {
                    Some("run_started") => rx.started = Some(v.clone()),
                    Some("run_ended") => rx.ended = Some(v.clone()),
                    _ => {}
                }
            }
            // samples of this run only: between its start and end events
            if rx.started.is_some() || topic == TOPIC_EVENTS {
                rx.by_topic
                    .entry(topic.to_owned())
                    .or_default()
                    .push((t, v));
            }
        }
        let result: RunResult = run.await.unwrap();
        let _ = ws.close(None).await;
        (channels, rx, result)
    });

    // the advertised channels: JSON with JSON schemas, Log as the well-known protobuf type
    for topic in [TOPIC_CONTROL, TOPIC_TIMING, TOPIC_EVENTS] {
        let ch = &channels[topic];
        assert_eq!(
            (ch.encoding.as_str(), ch.schema_encoding.as_str()),
            ("json", "jsonschema"),
            "{topic}"
        );
    }
    for (topic, schema) in [
        (TOPIC_CONTROL, SCHEMA_CONTROL),
        (TOPIC_TIMING, SCHEMA_TIMING),
        (TOPIC_EVENTS, SCHEMA_EVENT),
        (TOPIC_LOG, "foxglove.Log"),
    ] {
        assert_eq!(channels[topic].schema_name, schema, "{topic}");
    }
    assert_eq!(channels[TOPIC_LOG].encoding, "protobuf");
    for f in [
        "axis",
        "cycle",
        "ref_position_m",
        "position_m",
        "error_m",
        "x4_hat_m_s3",
        "pilot_command_v",
        "enabled",
    ] {
        assert!(
            channels[TOPIC_CONTROL].properties.contains(f),
            "{TOPIC_CONTROL}.{f}"
        );
    }
    for f in [
        "cycle",
        "wake_latency_max_ns",
        "exec_max_ns",
        "overruns_total",
        "bus_load_pct",
    ] {
        assert!(
            channels[TOPIC_TIMING].properties.contains(f),
            "{TOPIC_TIMING}.{f}"
        );
    }
    // the live layout names only what the live connection advertises
    let layout_path = workspace_root().join("dashboards/foxglove-live-layout.json");
    let layout: Value =
        serde_json::from_str(&std::fs::read_to_string(&layout_path).unwrap()).unwrap();
    let mut placed = BTreeSet::new();
    placed_panels(&layout["layout"], &mut placed);
    let configured: BTreeSet<String> = layout["configById"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(
        placed,
        configured,
        "{}: panels placed vs configured",
        layout_path.display()
    );
    let refs = layout_references(&layout);
    assert!(refs.len() >= 8, "{refs:?}");
    for (topic, field) in &refs {
        let ch = channels.get(topic).unwrap_or_else(|| {
            panic!("{}: topic {topic} is not advertised", layout_path.display())
        });
        if let Some(f) = field
            .as_deref()
            .filter(|f| !f.is_empty() && !ch.properties.is_empty())
        {
            assert!(
                ch.properties.contains(f),
                "{}: {topic}.{f} is not in the schema",
                layout_path.display()
            );
        }
    }

    // the run's events
    let started = rx.started.as_ref().expect("run_started");
    assert_eq!(started["controller"], "C1-pred");
    assert_eq!(started["case"], 3);
    assert_eq!(started["rate_hz"].as_f64(), Some(RATE_HZ));
    let decimation = started["decimation"].as_u64().expect("decimation");
    assert_eq!(decimation, (RATE_HZ / LIVE_MAX_RATE_HZ).ceil() as u64);
    let ended = rx.ended.as_ref().expect("run_ended");
    assert_eq!(ended["reason"].as_str(), Some(result.end_reason.as_str()));
    assert!(
        rx.logs >= 2,
        "run started/ended on {TOPIC_LOG}: {}",
        rx.logs
    );

    // samples: increasing cycles and log times, and the run log's own values
    let control = rx
        .by_topic
        .get(TOPIC_CONTROL)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    let timing = rx
        .by_topic
        .get(TOPIC_TIMING)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    assert!(
        control.len() >= 2,
        "{} control samples during the run",
        control.len()
    );
    assert_eq!(control.len(), timing.len());
    let cycle = |v: &Value| v["cycle"].as_u64().expect("cycle");
    assert!(
        control.windows(2).all(|w| cycle(&w[1].1) > cycle(&w[0].1)),
        "cycles do not increase"
    );
    assert!(
        control.windows(2).all(|w| w[1].0 >= w[0].0),
        "log times go back"
    );
    for ((_, c), (_, t)) in control.iter().zip(timing) {
        assert_eq!(cycle(c), cycle(t));
    }

    let log = read_run(&result.mcap).expect("the run's MCAP");
    let by_cycle: BTreeMap<u64, usize> = log
        .cycles
        .iter()
        .enumerate()
        .map(|(i, r)| (r.cycle, i))
        .collect();
    let timing_of: BTreeMap<u64, _> = log.timing.iter().map(|t| (t.cycle, t)).collect();
    // kept cycles, by the announced rule: the first cycle reaching the next multiple of D
    let mut kept = Vec::new();
    let mut next_keep = 0;
    for (i, r) in log.cycles.iter().enumerate() {
        if r.cycle >= next_keep {
            kept.push(i);
            next_keep = (r.cycle / decimation + 1) * decimation;
        }
    }
    let kept_cycles: BTreeSet<u64> = kept.iter().map(|&i| log.cycles[i].cycle).collect();
    let complete_log = log.writer_records_dropped == Some(0) && result.log_records_dropped == 0;
    let mut checked_windows = 0;
    for ((_, c), (_, t)) in control.iter().zip(timing) {
        let k = cycle(c);
        assert!(
            kept_cycles.contains(&k) || !complete_log,
            "cycle {k} is not a kept cycle"
        );
        let Some(&i) = by_cycle.get(&k) else {
            assert!(!complete_log, "cycle {k} is not in the run log");
            continue;
        };
        let r = &log.cycles[i];
        // JSON null is a NaN of the log (no measurement, no estimate)
        let f = |v: &Value, key: &str| v[key].as_f64().unwrap_or(f64::NAN);
        for (key, want) in [
            ("ref_position_m", r.ref_position_m),
            ("position_m", r.position_m),
            ("pilot_command_v", r.pilot_command_v),
            ("x4_hat_m_s3", r.x4_hat_m_s3),
        ] {
            let got = f(c, key);
            assert!(
                got == want || (got.is_nan() && want.is_nan()),
                "cycle {k}: {key} {got} vs the log's {want}"
            );
        }
        assert_eq!(c["enabled"].as_bool(), Some(r.enabled), "cycle {k}");
        assert_eq!(
            t["overruns_total"].as_u64(),
            Some(timing_of[&k].overruns_total)
        );
        if !complete_log {
            continue;
        }
        // the window since the previous kept cycle: error peak, latency and exec maxima
        let pos = kept.iter().position(|&j| j == i).unwrap();
        let from = if pos == 0 { 0 } else { kept[pos - 1] + 1 };
        let window = &log.cycles[from..=i];
        // (a window without a measured error has none: null)
        let peak = window
            .iter()
            .map(|r| r.error_m.abs())
            .filter(|e| !e.is_nan())
            .reduce(f64::max);
        let err = f(c, "error_m");
        assert_eq!(
            (!err.is_nan()).then_some(err.abs()),
            peak,
            "cycle {k}: error peak of its window"
        );
        let max_ns = |g: fn(&mcap_log::TimingRecord) -> u64| {
            window
                .iter()
                .filter_map(|r| timing_of.get(&r.cycle))
                .map(|t| g(t))
                .max()
                .unwrap_or(0)
        };
        let close = |got: f64, want: u64| (got - want as f64).abs() <= 1e-6 * (want as f64) + 1e-3;
        let wake = max_ns(|t| t.wake_latency_max_ns);
        assert!(
            close(f(t, "wake_latency_max_ns"), wake),
            "cycle {k}: wake {t} vs {wake} ns"
        );
        let exec = max_ns(|t| t.exec_max_ns);
        assert!(
            close(f(t, "exec_max_ns"), exec),
            "cycle {k}: exec {t} vs {exec} ns"
        );
        checked_windows += 1;
    }
    eprintln!(
        "foxglove live: {} of {} kept cycles received ({checked_windows} windows checked), \
         decimation {decimation}, run {} cycles, end {}",
        control.len(),
        kept.len(),
        log.cycles.len(),
        result.end_reason
    );
    live.finish();
}

/// The independent check: Foxglove's own protocol client (`@foxglove/ws-protocol`, what the
/// Foxglove app was built on) in node, with `ws` offering `foxglove.sdk.v1`. It prints `ready`
/// once it has subscribed to every live topic, then one JSON line when the run has ended.
const NODE_CLIENT: &str = r#"
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const [url, run] = process.argv.slice(2);
const client = new FoxgloveClient({ ws: new WebSocket(url, ["foxglove.sdk.v1"]) });
const subs = new Map();
const missing = new Set(["/live/control", "/live/timing", "/live/events", "/live/log"]);
const out = { server: null, channels: {}, control: 0, timing: 0, increasing: true,
              last_cycle: -1, started: null, ended: null };
client.on("serverInfo", (info) => { out.server = info.name; });
client.on("advertise", (channels) => {
  for (const c of channels) {
    out.channels[c.topic] = { encoding: c.encoding, schemaName: c.schemaName };
    subs.set(client.subscribe(c.id), c);
    missing.delete(c.topic);
  }
  if (missing.size === 0) console.log("ready");
});
const text = new TextDecoder();
client.on("message", ({ subscriptionId, data }) => {
  const c = subs.get(subscriptionId);
  if (!c || c.encoding !== "json") return;
  const m = JSON.parse(text.decode(data));
  if (c.topic === "/live/control") {
    out.control++;
    if (m.cycle <= out.last_cycle) out.increasing = false;
    out.last_cycle = m.cycle;
  } else if (c.topic === "/live/timing") {
    out.timing++;
  } else if (c.topic === "/live/events" && m.run === run) {
    if (m.code === "run_started") out.started = m;
    if (m.code === "run_ended") {
      out.ended = m;
      console.log(JSON.stringify(out));
      client.close();
      process.exit(0);
    }
  }
});
client.on("error", (e) => { console.error("error:", (e && e.message) || e); process.exit(2); });
"#;

/// Kills the node client if the test fails before it exits.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
#[ignore = "needs node and npm: installs @foxglove/ws-protocol 0.8.0 and ws 8.23.2 into target/"]
fn the_official_ws_protocol_client_follows_a_run() {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let root = workspace_root();
    let client_dir = daemon::launch::release_dir(&root)
        .parent()
        .unwrap()
        .join("foxglove-ws-protocol-client");
    std::fs::create_dir_all(&client_dir).unwrap();
    let npm = Command::new("npm")
        .args(["install", "--no-audit", "--no-fund", "--prefix"])
        .arg(&client_dir)
        .args(["@foxglove/ws-protocol@0.8.0", "ws@8.23.2"])
        .status()
        .expect("npm");
    assert!(npm.success(), "npm install: {npm}");
    let script = client_dir.join("client.js");
    std::fs::write(&script, NODE_CLIENT).unwrap();

    let live = LiveBench::start("npm");
    let name = live.sc.name.clone().unwrap();
    let mut node = KillOnDrop(
        Command::new("node")
            .arg(&script)
            .arg(format!("ws://{}", live.fox))
            .arg(&name)
            .stdout(Stdio::piped())
            .spawn()
            .expect("node"),
    );
    let stdout = node.0.stdout.take().unwrap();
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    let ready = lines
        .recv_timeout(TIMEOUT)
        .expect("the node client did not subscribe");
    assert_eq!(ready, "ready");
    let result = ApiClient::new(live.cfg.api)
        .run(&live.sc, TIMEOUT)
        .expect("the run");
    let report = lines
        .recv_timeout(TIMEOUT)
        .expect("the node client did not see the run end");
    let status = node.0.wait().unwrap();
    assert!(status.success(), "node client: {status}");
    let v: Value = serde_json::from_str(&report).unwrap();
    assert!(
        v["server"].as_str().unwrap().contains(&live.cfg.bench_id),
        "{v}"
    );
    for topic in [TOPIC_CONTROL, TOPIC_TIMING, TOPIC_EVENTS] {
        assert_eq!(v["channels"][topic]["encoding"], "json", "{v}");
    }
    assert_eq!(
        v["channels"][TOPIC_LOG]["schemaName"], "foxglove.Log",
        "{v}"
    );
    assert_eq!(
        v["ended"]["reason"].as_str(),
        Some(result.end_reason.as_str())
    );
    let control = v["control"].as_u64().unwrap();
    assert!(control >= 2, "{v}");
    assert_eq!(v["timing"].as_u64(), Some(control), "{v}");
    assert_eq!(v["increasing"], true, "{v}");
    // the last sample is a cycle of the run
    let log = read_run(&result.mcap).expect("the run's MCAP");
    let last = v["last_cycle"].as_u64().unwrap();
    assert!(log.cycles.iter().any(|r| r.cycle == last), "cycle {last}");
    eprintln!("@foxglove/ws-protocol client: {control} control samples, last cycle {last}");
    live.finish();
}

/// No bench, the hub alone: a client that subscribes to the events while a run is in progress
/// is told which run it is looking at, then sees it end.
#[test]
fn a_client_joining_during_a_run_is_told_the_run() {
    use daemon::foxglove_live::FoxgloveLive;
    use daemon::live::LiveHub;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let deadline = Instant::now() + TIMEOUT;
        let hub = LiveHub::new(LIVE_MAX_RATE_HZ);
        let fox = FoxgloveLive::start(SocketAddr::from(([127, 0, 0, 1], 0)), "hubonly", &hub)
            .await
            .expect("server");
        assert_ne!(fox.local_addr().port(), 0);
        let feed = hub.run_started("late-run", "C2", 1, 500.0);
        let (mut ws, agreed) = connect(&fox.url(), SUBPROTOCOL).await.expect("connect");
        assert_eq!(agreed, SUBPROTOCOL);
        let (info, channels) = handshake(&mut ws, deadline).await;
        assert!(info["name"].as_str().unwrap().contains("hubonly"), "{info}");
        let sub = 7;
        ws.send(Message::Text(
            json!({"op": "subscribe", "subscriptions": [
                {"id": sub, "channelId": channels[TOPIC_EVENTS].id}
            ]})
            .to_string()
            .into(),
        ))
        .await
        .unwrap();
        let (t_started, started) = next_data(&mut ws, sub, deadline).await;
        assert_eq!(started["code"], "run_started", "{started}");
        assert_eq!(started["run"], "late-run");
        assert_eq!(started["controller"], "C2");
        assert_eq!(started["case"], 1);
        assert_eq!(started["rate_hz"].as_f64(), Some(500.0));
        assert_eq!(
            started["decimation"].as_u64(),
            Some(u64::from(hub.decimation(500.0)))
        );
        feed.end("stopped");
        let (t_ended, ended) = next_data(&mut ws, sub, deadline).await;
        assert_eq!(ended["code"], "run_ended", "{ended}");
        assert_eq!(ended["reason"], "stopped");
        assert!(t_ended >= t_started);
        fox.stop().await;
    });
}
