//! The bench configuration (`bench.toml`): transport, log directory, API address, core and
//! emulator settings, supervision limits. Unknown fields are errors naming the file and line.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use can_protocol::TransportConfig;
use serde::{Deserialize, Serialize};

/// The whole bench, as loaded from TOML. Relative paths are relative to the file's directory;
/// without a `log_dir`, run logs go to `runs/` in the working directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BenchConfig {
    /// Names the iceoryx2 services (`spoolbench/<bench_id>/...`): `[A-Za-z0-9_-]`, 1-48 chars.
    pub bench_id: String,
    /// The daemon's CAN transport URL (see can-protocol's README).
    pub transport: String,
    /// Where run logs go; the daemon never writes anywhere else. Default `runs` in the
    /// working directory (where the daemon or the command is started, as a user expects);
    /// a relative path set in the file is relative to the file, like its other paths.
    pub log_dir: PathBuf,
    /// Control API address; must be a loopback address.
    pub api: SocketAddr,
    /// SCHED_FIFO priority of the daemon's bridge threads (iceoryx2 thread, tokio workers),
    /// below the core's; 0: SCHED_OTHER. Without the privilege the daemon runs anyway and
    /// says so.
    pub bridge_priority: i32,
    /// CPU to pin the bridge thread to.
    pub bridge_cpu: Option<usize>,
    /// Foxglove WebSocket server address for live publishing; loopback only; absent: none.
    /// (A plain value: it must come before the tables when the config is written as TOML.)
    pub foxglove: Option<SocketAddr>,
    pub core: CoreSettings,
    /// The plant emulator `spoolbench run`/`demo` start; absent: a real valve is on the bus.
    pub emulator: Option<EmulatorSettings>,
    pub supervision: Supervision,
    /// What the run log records.
    pub log: LogSettings,
    /// The live view (web dashboard and its WebSocket on the API's address).
    pub live: LiveSettings,
    /// How the control API defends itself (credential, limits, timeouts): docs/security.md.
    pub api_guard: ApiGuardSettings,
    /// The device's profile (`spoolbench`, `cia408`), node, EDS and scaling.
    pub device: crate::device_settings::DeviceSettings,
    /// The polled waits of the hot path (issue 12); default: none.
    pub hot_path: crate::hot_path::HotPathSettings,
    /// The valve's axes (`[[axes]]`: name and slot in the device's frames, e.g. the paper's
    /// valve's `hp` and `lp`); none: one axis, as a bench before axes.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<crate::axes_settings::BenchAxis>,
}

/// The control API's defences against other local users, browser pages and bad clients
/// (`daemon::guard`, `daemon::listener`, docs/security.md). Every request's Host and Origin are
/// checked whatever these say; every state-changing request needs the daemon's token.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApiGuardSettings {
    /// Require the token for the read-only views too (`GET /status`, the live WebSocket); the
    /// page's static files stay open (they hold no data). Default false: on a lab PC the run
    /// data are not secret from its other users, while a credential on reads would cost the
    /// owner's tools (and the Foxglove view, which cannot carry one) for no safety gain.
    pub private_reads: bool,
    /// Open connections served at once; more are answered 503 and closed.
    pub max_connections: usize,
    /// Largest request body, bytes (a scenario is ~200); larger: 413.
    pub max_body_bytes: usize,
    /// A connection must deliver a complete request header within this time of being opened or
    /// of its previous response, else it is closed (hyper's header read timeout, which is the
    /// keep-alive idle timeout too), ms.
    pub header_timeout_ms: u64,
    /// A request body must arrive within this time of its header, else 408, ms.
    pub body_timeout_ms: u64,
    /// An HTTP connection (not an upgraded WebSocket) is closed after this time, finishing the
    /// request in progress: no client keeps a connection slot forever, ms.
    pub connection_lifetime_ms: u64,
}

impl Default for ApiGuardSettings {
    fn default() -> Self {
        Self {
            private_reads: false,
            max_connections: 32,
            max_body_bytes: 16 * 1024,
            header_timeout_ms: 5_000,
            body_timeout_ms: 5_000,
            connection_lifetime_ms: 60_000,
        }
    }
}

/// The live web dashboard: served at `http://<api>/` with its WebSocket at `/live/ws`, on the
/// control API's own loopback address and port (one listener, the same access rule).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSettings {
    /// Serve the page and its WebSocket.
    pub web: bool,
    /// Largest rate of live samples sent to a viewer, Hz, 1..=1000 (what a screen can show);
    /// faster runs are decimated (see `crate::live`).
    pub max_rate_hz: f64,
    /// Live WebSocket viewers served at once; more are refused with 503.
    pub max_viewers: usize,
}

impl Default for LiveSettings {
    fn default() -> Self {
        Self {
            web: true,
            max_rate_hz: super::live::MAX_LIVE_RATE_HZ,
            max_viewers: 8,
        }
    }
}

/// What goes into a run's MCAP log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSettings {
    /// Log the per-cycle records (`/control`, `/timing`, `/can/frames`). false keeps only
    /// the metadata, summary, events and the 10 Hz histograms: for measuring the loop
    /// without the logger's load (issue 8: the core must never wait for the logger).
    pub per_cycle: bool,
}

impl Default for LogSettings {
    fn default() -> Self {
        Self { per_cycle: true }
    }
}

/// How the daemon starts the core process for a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoreSettings {
    /// SCHED_FIFO priority 1-99 (0: SCHED_OTHER). Without the privilege the core runs anyway
    /// and says so.
    pub priority: i32,
    /// CPU to pin the core thread to.
    pub cpu: Option<usize>,
    /// Feedback deadline as a fraction of the period, (0, 1).
    pub feedback_deadline: f64,
    /// Consecutive feedback misses before the core sends the safe command.
    pub max_misses: u32,
    /// Time between the core opening its ports and cycle 0, ms.
    pub start_lead_ms: u64,
    /// `spoolbench-core` binary (default: next to the daemon's own executable).
    pub binary: Option<PathBuf>,
}

/// The emulator process of a simulated bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorSettings {
    /// The emulator's transport URL.
    pub transport: String,
    /// Its TOML configuration (plant, watchdog); default settings without it.
    pub config: Option<PathBuf>,
    /// `spoolbench-plant-emulator` binary (default: next to the current executable).
    pub binary: Option<PathBuf>,
    /// SCHED_FIFO priority of the emulator (it stands for the valve's own controller);
    /// 0: SCHED_OTHER.
    pub priority: i32,
    /// CPU to pin the emulator to.
    pub cpu: Option<usize>,
}

/// Supervision limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervision {
    /// A core silent this long beyond one control period during a run is lost: safe state,
    /// run ended, ms.
    pub core_silence_ms: u64,
    /// A valve (no frame from it) silent this long during a run is reported, ms.
    pub valve_silence_ms: u64,
    /// The core must send its first cycle within this time of being started, ms.
    pub start_timeout_ms: u64,
    /// Once the core commands the safe state, keep the valve disabled (0 V) until an explicit
    /// re-arm (`POST /runs/rearm`, `spoolbench ctl rearm`) or the next run, although the core
    /// resynchronises and re-enables by itself when feedback returns. Default true: a valve
    /// that lost its loop must not restart moving without an operator's decision; false is the
    /// old automatic recovery (for benches where a host stall is not a valve fault).
    pub latch_safe_state: bool,
    /// Stuck-sensor check: the position (bit-identical on the bus) unchanged over this much
    /// run time of commands at least `stuck_min_pilot_v` means a frozen LVDT (or a jammed
    /// spool): `sensor_stuck` event, safe state latched. 0: off. ms.
    pub stuck_after_ms: f64,
    /// The command magnitude that must move a working spool by more than one LSB (0.1 um)
    /// per cycle, V; below it a constant position is a valve at rest, never a fault.
    pub stuck_min_pilot_v: f64,
}

impl Supervision {
    /// The stuck-sensor check's parameters for a run at `timing` (its window in cycles,
    /// rounded up, never under [`MIN_STUCK_DEMAND_CYCLES`] while the check is on).
    pub fn stuck_params(
        &self,
        timing: &timing::RunTiming,
    ) -> crate::relay::supervision::StuckParams {
        let cycles = timing.cycles_covering(self.stuck_after_ms * 1e-3) as u32;
        crate::relay::supervision::StuckParams {
            demand_cycles: if cycles == 0 {
                0
            } else {
                cycles.max(MIN_STUCK_DEMAND_CYCLES)
            },
            min_pilot_v: self.stuck_min_pilot_v,
        }
    }
}

/// With delta = T a command acts from the next trigger and shows in the feedback sampled at
/// the one after (CiA 408: RPDO at the next SYNC, TPDO at each SYNC), so a working valve's
/// position stays put for up to two demanding cycles after the first command: a shorter
/// window (50 ms is one or two cycles up to 40 Hz) tripped on it (seen at 2 Hz and 10 Hz in
/// tests/vm/canopen-device.sh).
pub const MIN_STUCK_DEMAND_CYCLES: u32 = 3;

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            bench_id: "bench0".into(),
            transport: "udp://127.0.0.1:20000?remote=127.0.0.1:20001".into(),
            log_dir: PathBuf::from("runs"),
            api: SocketAddr::from(([127, 0, 0, 1], 7878)),
            bridge_priority: 70,
            bridge_cpu: None,
            core: CoreSettings::default(),
            emulator: None,
            supervision: Supervision::default(),
            log: LogSettings::default(),
            live: LiveSettings::default(),
            api_guard: ApiGuardSettings::default(),
            foxglove: None,
            device: Default::default(),
            hot_path: Default::default(),
            axes: vec![],
        }
    }
}

impl Default for CoreSettings {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            feedback_deadline: 0.9,
            max_misses: 10,
            start_lead_ms: 200,
            binary: None,
        }
    }
}

impl Default for EmulatorSettings {
    fn default() -> Self {
        Self {
            transport: "udp://127.0.0.1:20001?remote=127.0.0.1:20000".into(),
            config: None,
            binary: None,
            priority: 60,
            cpu: None,
        }
    }
}

impl Default for Supervision {
    fn default() -> Self {
        Self {
            core_silence_ms: 250,
            valve_silence_ms: 200,
            start_timeout_ms: 10_000,
            latch_safe_state: true,
            // docs/faults.md (stuck sensor): fault-free case-3/4 runs of the bench command at
            // most 0.21 V, and about 0.2 V moves the spool ~10 mm/s (~100 LSB per 1 ms cycle);
            // 0.5 V is 2.5 times the largest normal command, and 50 ms of it without a single
            // LSB of motion is no working spool (a frozen LVDT drives the command to 10 V)
            stuck_after_ms: 50.0,
            stuck_min_pilot_v: 0.5,
        }
    }
}

/// A bench configuration that cannot be used; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum BenchConfigError {
    #[error("cannot read bench config {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("bench config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("bench config {path}: `{field}`: {problem}")]
    Invalid {
        path: PathBuf,
        field: &'static str,
        problem: String,
    },
}

impl BenchConfig {
    /// The valve's axes on this bench: `[[axes]]`'s count, 1 without it.
    pub fn axis_count(&self) -> usize {
        self.axes.len().max(1)
    }

    /// Reads, parses and validates `path`; relative paths inside become relative to its
    /// directory. Returns the config and its text (recorded in every run log).
    pub fn load(path: &Path) -> Result<(Self, String), BenchConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| BenchConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        let mut cfg = Self::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        // parsed above: the text is a TOML table
        let sets_log_dir =
            toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.contains_key("log_dir"));
        cfg.resolve_paths(base, sets_log_dir);
        Ok((cfg, text))
    }

    /// Parses and validates TOML text; `origin` names it in errors (toml's message carries the
    /// line and column).
    pub fn parse(text: &str, origin: &Path) -> Result<Self, BenchConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| BenchConfigError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Makes the file's relative paths relative to `base`, its directory (`log_dir` only when
    /// the file sets it: the default is the working directory's `runs`).
    fn resolve_paths(&mut self, base: &Path, sets_log_dir: bool) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if sets_log_dir {
            fix(&mut self.log_dir);
        }
        if let Some(b) = self.core.binary.as_mut() {
            fix(b);
        }
        self.device.resolve_paths(base);
        if let Some(e) = self.emulator.as_mut() {
            if let Some(c) = e.config.as_mut() {
                fix(c);
            }
            if let Some(b) = e.binary.as_mut() {
                fix(b);
            }
        }
    }

    /// Checks ranges, URLs and ids.
    pub fn validate(&self, origin: &Path) -> Result<(), BenchConfigError> {
        let bad = |field, problem: String| BenchConfigError::Invalid {
            path: origin.to_owned(),
            field,
            problem,
        };
        ipc_contract::validate_bench_id(&self.bench_id)
            .map_err(|e| bad("bench_id", e.to_string()))?;
        self.device
            .validate()
            .map_err(|e| bad(e.field, e.problem))?;
        self.hot_path.validate().map_err(|(f, why)| bad(f, why))?;
        crate::axes_settings::validate_bench_axes(&self.axes)
            .map_err(|(field, problem)| bad("axes", format!("{field}: {problem}")))?;
        self.transport
            .parse::<TransportConfig>()
            .map_err(|e| bad("transport", e.to_string()))?;
        if let Some(e) = &self.emulator {
            e.transport
                .parse::<TransportConfig>()
                .map_err(|err| bad("emulator.transport", err.to_string()))?;
        }
        if !self.api.ip().is_loopback() {
            return Err(bad(
                "api",
                format!(
                    "{} is not a loopback address (the API is local only)",
                    self.api
                ),
            ));
        }
        if let Some(f) = self.foxglove.filter(|f| !f.ip().is_loopback()) {
            return Err(bad(
                "foxglove",
                format!("{f} is not a loopback address (the live view is local only)"),
            ));
        }
        let max = super::live::MAX_LIVE_RATE_HZ;
        if !(self.live.max_rate_hz >= 1.0 && self.live.max_rate_hz <= max) {
            return Err(bad(
                "live.max_rate_hz",
                format!("{} is not within 1..={max}", self.live.max_rate_hz),
            ));
        }
        if !(1..=1000).contains(&self.live.max_viewers) {
            return Err(bad(
                "live.max_viewers",
                format!("{} is not within 1..=1000", self.live.max_viewers),
            ));
        }
        let g = &self.api_guard;
        for (field, v, range) in [
            (
                "api_guard.max_connections",
                g.max_connections as u64,
                1..=10_000,
            ),
            (
                "api_guard.max_body_bytes",
                g.max_body_bytes as u64,
                1024..=16 << 20,
            ),
            (
                "api_guard.header_timeout_ms",
                g.header_timeout_ms,
                100..=600_000,
            ),
            (
                "api_guard.body_timeout_ms",
                g.body_timeout_ms,
                100..=600_000,
            ),
            (
                "api_guard.connection_lifetime_ms",
                g.connection_lifetime_ms,
                1_000..=86_400_000,
            ),
        ] {
            if !range.contains(&v) {
                return Err(bad(
                    field,
                    format!("{v} is not within {}..={}", range.start(), range.end()),
                ));
            }
        }
        if self.log_dir.as_os_str().is_empty() {
            return Err(bad("log_dir", "is empty".into()));
        }
        if !(0..=99).contains(&self.bridge_priority) {
            return Err(bad(
                "bridge_priority",
                format!("{} is not within 0..=99", self.bridge_priority),
            ));
        }
        if let Some(e) = &self.emulator {
            if !(0..=99).contains(&e.priority) {
                return Err(bad(
                    "emulator.priority",
                    format!("{} is not within 0..=99", e.priority),
                ));
            }
        }
        let c = &self.core;
        if !(0..=99).contains(&c.priority) {
            return Err(bad(
                "core.priority",
                format!("{} is not within 0..=99", c.priority),
            ));
        }
        if !(c.feedback_deadline > 0.0 && c.feedback_deadline < 1.0) {
            return Err(bad(
                "core.feedback_deadline",
                format!("{} is not within (0, 1)", c.feedback_deadline),
            ));
        }
        if c.max_misses == 0 {
            return Err(bad("core.max_misses", "must be >= 1".into()));
        }
        let s = &self.supervision;
        for (field, v) in [
            ("supervision.core_silence_ms", s.core_silence_ms),
            ("supervision.valve_silence_ms", s.valve_silence_ms),
            ("supervision.start_timeout_ms", s.start_timeout_ms),
        ] {
            if v == 0 {
                return Err(bad(field, "must be >= 1".into()));
            }
        }
        if !(s.stuck_after_ms.is_finite() && (0.0..=60_000.0).contains(&s.stuck_after_ms)) {
            return Err(bad(
                "supervision.stuck_after_ms",
                format!("{} is not within 0..=60000 (0: off)", s.stuck_after_ms),
            ));
        }
        if !(s.stuck_min_pilot_v > 0.0 && s.stuck_min_pilot_v <= 10.0) {
            return Err(bad(
                "supervision.stuck_min_pilot_v",
                format!(
                    "{} is not within (0, 10] V (the bus pilot range)",
                    s.stuck_min_pilot_v
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_is_the_defaults_plus_an_emulator() {
        let text = include_str!("../bench.example.toml");
        let cfg = BenchConfig::parse(text, Path::new("bench.example.toml")).unwrap();
        let expected = BenchConfig {
            emulator: Some(EmulatorSettings::default()),
            ..BenchConfig::default()
        };
        assert_eq!(cfg, expected);
    }

    #[test]
    fn defaults_parse_from_an_empty_file() {
        assert_eq!(
            BenchConfig::parse("", Path::new("b.toml")).unwrap(),
            BenchConfig::default()
        );
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let e = BenchConfig::parse(
            "bench_id = \"b\"\n[core]\nprio = 3\n",
            Path::new("x/bench.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("x/bench.toml") && e.contains("line 3") && e.contains("prio"),
            "{e}"
        );
        let e = BenchConfig::parse("api = \"0.0.0.0:80\"", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("loopback"), "{e}");
        let e = BenchConfig::parse("transport = \"tcp://x\"", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("transport"), "{e}");
        let e = BenchConfig::parse("foxglove = \"0.0.0.0:8765\"", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("foxglove") && e.contains("loopback"), "{e}");
        let e = BenchConfig::parse("[live]\nmax_rate_hz = 2000", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("live.max_rate_hz"), "{e}");
        let cfg = BenchConfig::parse(
            "foxglove = \"127.0.0.1:8765\"\n[live]\nweb = false\nmax_rate_hz = 250",
            Path::new("b.toml"),
        )
        .unwrap();
        assert_eq!(cfg.foxglove, Some(SocketAddr::from(([127, 0, 0, 1], 8765))));
        assert!(!cfg.live.web && cfg.live.max_rate_hz == 250.0);
        let e = BenchConfig::parse("bench_id = \"../x\"", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bench_id"), "{e}");
    }

    #[test]
    fn stuck_check_parameters_are_validated_and_resolved_to_cycles() {
        for (text, field) in [
            (
                "[supervision]\nstuck_after_ms = -1.0",
                "supervision.stuck_after_ms",
            ),
            (
                "[supervision]\nstuck_after_ms = nan",
                "supervision.stuck_after_ms",
            ),
            (
                "[supervision]\nstuck_min_pilot_v = 0.0",
                "supervision.stuck_min_pilot_v",
            ),
            (
                "[supervision]\nstuck_min_pilot_v = 11.0",
                "supervision.stuck_min_pilot_v",
            ),
        ] {
            let e = BenchConfig::parse(text, Path::new("b.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(field), "{text}: {e}");
        }
        let s = Supervision::default();
        assert!(s.latch_safe_state, "latching is the default");
        assert_eq!(
            s.stuck_params(&timing::RunTiming::new(1000.0).unwrap())
                .demand_cycles,
            50
        );
        assert_eq!(
            s.stuck_params(&timing::RunTiming::new(10_000.0).unwrap())
                .demand_cycles,
            500
        );
        // up to 40 Hz 50 ms covers fewer than three cycles: the floor, the valve's own dead time
        for rate_hz in [2.0, 20.0] {
            assert_eq!(
                s.stuck_params(&timing::RunTiming::new(rate_hz).unwrap())
                    .demand_cycles,
                MIN_STUCK_DEMAND_CYCLES,
                "{rate_hz} Hz"
            );
        }
        let off =
            BenchConfig::parse("[supervision]\nstuck_after_ms = 0", Path::new("b.toml")).unwrap();
        assert_eq!(
            off.supervision
                .stuck_params(&timing::RunTiming::new(1000.0).unwrap())
                .demand_cycles,
            0
        );
    }

    #[test]
    fn relative_paths_follow_the_file() {
        let mut cfg = BenchConfig::parse(
            "log_dir = \"logs\"\n[emulator]\nconfig = \"plant.toml\"\n",
            Path::new("b.toml"),
        )
        .unwrap();
        cfg.resolve_paths(Path::new("/etc/bench"), true);
        assert_eq!(cfg.log_dir, PathBuf::from("/etc/bench/logs"));
        assert_eq!(
            cfg.emulator.unwrap().config,
            Some(PathBuf::from("/etc/bench/plant.toml"))
        );
    }

    #[test]
    fn without_a_log_dir_the_logs_go_to_the_working_directory() {
        let dir = std::env::temp_dir().join(format!("spoolbench-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bench.toml");
        std::fs::write(&path, "bench_id = \"b\"\n").unwrap();
        assert_eq!(
            BenchConfig::load(&path).unwrap().0.log_dir,
            PathBuf::from("runs")
        );
        std::fs::write(&path, "log_dir = \"logs\"\n").unwrap();
        assert_eq!(
            BenchConfig::load(&path).unwrap().0.log_dir,
            dir.join("logs")
        );
        // the shipped example writes where it is started, not into the source tree
        let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench.example.toml");
        assert_eq!(
            BenchConfig::load(&example).unwrap().0.log_dir,
            PathBuf::from("runs")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_axes_of_a_bench_are_checked_by_field() {
        let cfg = BenchConfig::parse(
            "[[axes]]\nname = \"hp\"\nslot = 0\n[[axes]]\nname = \"lp\"\nslot = 1\n",
            Path::new("b.toml"),
        )
        .unwrap();
        assert_eq!(cfg.axes.len(), 2);
        let e = BenchConfig::parse("[[axes]]\nname = \"hp\"\nslot = 1\n", Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("axes[0].slot") && e.contains("b.toml"), "{e}");
        // written back, a bench without axes has no [[axes]]
        let text = toml::to_string(&BenchConfig::default()).unwrap();
        assert!(!text.contains("axes"), "{text}");
    }
}
