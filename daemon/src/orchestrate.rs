//! Starting a whole bench (plant emulator, daemon) as child processes and running scenarios on
//! it through the control API: what `spoolbench run`, `spoolbench demo` and the end-to-end tests
//! share. Children are stopped with SIGTERM (then SIGKILL) by pid when the handle is dropped,
//! and get SIGTERM from the kernel if the process that started them dies first.
//!
//! Every private bench has names of its own, so that benches started in the same second (two
//! `spoolbench run`, two test plans) never share a file or a port: the files of a start are
//! claimed atomically under a free tag ([`BenchProcesses::start`]), and a private bench whose
//! freshly picked port was taken meanwhile is started again on new ones ([`start_private`]).

use std::fs::File;
use std::io::Write as _;
use std::net::{SocketAddr, TcpListener, UdpSocket};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

use super::client::ApiClient;
use super::config::BenchConfig;
use super::launch::{self, DAEMON_BIN, EMULATOR_BIN};
use super::scenario::RunResult;

/// The frame set of a run with `device` at `rate_hz`: the profile's (our frames; SYNC, the
/// node's PDOs and heartbeat, the master's heartbeat for CiA 408 / CiA 401), the heartbeats at
/// the faster of the device's and the master's periods.
pub fn run_budget(
    device: &crate::device_settings::DeviceSettings,
    axes: usize,
    rate_hz: f64,
) -> anyhow::Result<can_protocol::budget::BusBudget> {
    use can_protocol::budget::{BusBudget, ProfileFrames, TrafficPlan};
    let mut plan = TrafficPlan::at_rate(rate_hz);
    plan.pressures_every = device.pressures_every;
    let mut frames = ProfileFrames::of(device.profile);
    frames.axes = u8::try_from(axes).map_err(|_| anyhow::anyhow!("{axes} axes"))?;
    if device.profile.is_canopen() {
        frames.first_node = device.node_id;
        frames.master_node = device.master_node_id;
        // the master's SYNC carries no counter (0x1019 is not written)
        frames.sync_counter = false;
        frames.master_heartbeat = device.master_heartbeat_ms > 0;
        let fastest_ms = [device.heartbeat_ms, device.master_heartbeat_ms]
            .into_iter()
            .filter(|&ms| ms > 0)
            .min();
        if let Some(ms) = fastest_ms {
            plan.heartbeat_hz = 1000.0 / f64::from(ms);
        }
    }
    BusBudget::for_profile(&frames, plan).map_err(|e| {
        anyhow::anyhow!(
            "bus-load budget of profile {} at {rate_hz} Hz: {e}",
            device.profile
        )
    })
}

/// The 50 % bus-load rule for a run at `rate_hz` with `device`'s profile ([`run_budget`]) on
/// `transport`: refused on a real bus unless `force`, a warning on vcan/UDP (on stderr).
pub fn check_bus_load(
    transport: &str,
    device: &crate::device_settings::DeviceSettings,
    axes: usize,
    rate_hz: f64,
    force: bool,
) -> anyhow::Result<()> {
    use can_protocol::budget::{self, LoadVerdict};
    let config: can_protocol::TransportConfig = transport.parse()?;
    let b = run_budget(device, axes, rate_hz)?;
    match budget::check_planned_load(&b, config.has_bit_timing(), force) {
        Ok(LoadVerdict::Ok) => {}
        Ok(LoadVerdict::WarnNoBitTiming { load, over_limit }) => {
            if over_limit {
                eprintln!(
                    "note: planned bus load {:.1} % (profile {}) at {rate_hz} Hz would exceed \
                     {:.0} % on a real 1 Mbit/s bus; {transport} has no bit timing, so the \
                     budget is advisory",
                    load * 100.0,
                    device.profile,
                    budget::MAX_PLANNED_LOAD * 100.0
                );
            }
        }
        Ok(LoadVerdict::Forced(e)) => eprintln!("warning: --force: {e}"),
        Err(e) => bail!(
            "profile {}: {e} (use --force to run anyway)",
            device.profile
        ),
    }
    Ok(())
}

/// A free loopback UDP port (the OS picks it; released for the child to bind).
pub fn free_udp_port() -> anyhow::Result<u16> {
    Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// A free loopback TCP port.
pub fn free_tcp_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// A bench config for a private UDP-on-loopback bench with an emulator: free ports, a bench id
/// of its own (so concurrent benches on one host do not share iceoryx2 services).
pub fn loopback_bench(bench_id: &str, log_dir: &Path) -> anyhow::Result<BenchConfig> {
    let mut cfg = BenchConfig {
        bench_id: bench_id.to_owned(),
        log_dir: log_dir.to_owned(),
        ..BenchConfig::default()
    };
    // on two or more CPUs: the core alone on CPU 1, the daemon and the emulator (which wake
    // each other every cycle) together on CPU 0, where a wake-up is a context switch, not an
    // inter-processor interrupt
    // hold the last command through a stall of the host of up to 25 cycles before the safe
    // command (which resets the controller): the shared hosts these benches run on stall for
    // several milliseconds now and then
    cfg.core.max_misses = 25;
    let pin = std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2);
    if pin {
        cfg.core.cpu = Some(1);
        cfg.bridge_cpu = Some(0);
    }
    cfg.emulator = Some(super::config::EmulatorSettings {
        cpu: pin.then_some(0),
        ..Default::default()
    });
    new_loopback_ports(&mut cfg)?;
    Ok(cfg)
}

/// Gives a loopback bench new free ports: the daemon's and the emulator's UDP ports (each end
/// names its peer, so neither learns it from traffic another process could send) and the API's.
pub fn new_loopback_ports(cfg: &mut BenchConfig) -> anyhow::Result<()> {
    let (daemon_port, emu_port) = (free_udp_port()?, free_udp_port()?);
    cfg.transport = format!("udp://127.0.0.1:{daemon_port}?remote=127.0.0.1:{emu_port}");
    cfg.api = SocketAddr::from(([127, 0, 0, 1], free_tcp_port()?));
    if let Some(e) = cfg.emulator.as_mut() {
        e.transport = format!("udp://127.0.0.1:{emu_port}?remote=127.0.0.1:{daemon_port}");
    }
    Ok(())
}

/// How many times [`start_private`] picks new ports when the ones it picked were taken.
const PORT_ATTEMPTS: usize = 4;

/// Starts a private loopback bench (from [`loopback_bench`]): as [`BenchProcesses::start_from`],
/// and when a port it picked was taken between the pick and the child's bind (another bench
/// starting at the same moment), again on new ports.
pub fn start_private(
    cfg: &mut BenchConfig,
    tag: &str,
    rate_hz: f64,
    delay_periods: f64,
    bin_dir: Option<&Path>,
) -> anyhow::Result<BenchProcesses> {
    let mut attempt = 1;
    loop {
        match BenchProcesses::start_from(cfg, tag, rate_hz, delay_periods, bin_dir) {
            Err(e) if attempt < PORT_ATTEMPTS && format!("{e:#}").contains("in use") => {
                attempt += 1;
                new_loopback_ports(cfg)?;
            }
            other => return other,
        }
    }
}

/// Creates a directory of its own: `base`, or `base-2`, `base-3`, ... if that exists already
/// (`create_dir` is atomic: two processes never get the same one).
pub fn create_unique_dir(base: &Path) -> anyhow::Result<PathBuf> {
    if let Some(parent) = base.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    for i in 1u32.. {
        let dir = if i == 1 {
            base.to_owned()
        } else {
            let mut name = base.as_os_str().to_owned();
            name.push(format!("-{i}"));
            PathBuf::from(name)
        };
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("cannot create {}", dir.display())),
        }
    }
    unreachable!("u32 tags exhausted")
}

/// Creates `<log_dir>/<tag>-bench.toml` with `text` under a tag of its own: `tag`, else
/// `tag-2`, `tag-3`, ... (`create_new` is atomic: two benches never claim the same tag, so
/// neither reads the other's config nor writes into its logs). Returns the tag and the path.
fn claim_tag(log_dir: &Path, tag: &str, text: &str) -> anyhow::Result<(String, PathBuf)> {
    for i in 1u32.. {
        let t = if i == 1 {
            tag.to_owned()
        } else {
            format!("{tag}-{i}")
        };
        let path = log_dir.join(format!("{t}-bench.toml"));
        match File::options().write(true).create_new(true).open(&path) {
            Ok(mut f) => {
                f.write_all(text.as_bytes())
                    .with_context(|| format!("cannot write {}", path.display()))?;
                return Ok((t, path));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("cannot create {}", path.display())),
        }
    }
    unreachable!("u32 tags exhausted")
}

/// A child of this process that gets SIGTERM when the thread that started it ends (the
/// process died: killed, or SIGPIPE on a closed stdout), so that a bench never outlives the
/// command that started it. Children are started and kept by one thread (the handle's owner).
fn die_with_parent(cmd: &mut Command) {
    let parent = std::process::id();
    // SAFETY: prctl and getppid are async-signal-safe and touch no memory of the parent.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            // the parent may have died before the prctl: then nobody would send it
            if u32::try_from(libc::getppid()).ok() != Some(parent) {
                libc::raise(libc::SIGTERM);
            }
            Ok(())
        });
    }
}

/// The last `lines` lines of a child's log (empty if it cannot be read), for an error message.
pub fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The running processes of a bench.
pub struct BenchProcesses {
    daemon: Option<Child>,
    emulator: Option<Child>,
    pub api: ApiClient,
    /// The tag this start claimed: its files in the log directory are `<tag>-bench.toml`,
    /// `<tag>-daemon.log`, ... (the tag asked for, or it with `-2`, `-3`, ... if taken).
    pub tag: String,
    /// Where the emulator writes its exit counters.
    pub emulator_stats: Option<PathBuf>,
    /// Where the children's stderr goes.
    pub daemon_log: PathBuf,
    pub emulator_log: Option<PathBuf>,
}

fn log_file(path: &Path) -> anyhow::Result<File> {
    File::create(path).with_context(|| format!("cannot create {}", path.display()))
}

/// How long a daemon may take to answer its API after it was started.
const START_TIMEOUT: Duration = Duration::from_secs(20);

impl BenchProcesses {
    /// Writes `cfg` to `<log_dir>/<tag>-bench.toml` (under a tag of its own: see
    /// [`BenchProcesses::tag`]), starts the emulator (if the config has one) for
    /// `rate_hz`/`delay_periods`, then the daemon, and waits for its API.
    pub fn start(
        cfg: &BenchConfig,
        tag: &str,
        rate_hz: f64,
        delay_periods: f64,
    ) -> anyhow::Result<Self> {
        Self::start_from(cfg, tag, rate_hz, delay_periods, None)
    }

    /// As [`Self::start`], with every binary (daemon, core, emulator) taken from `bin_dir`
    /// instead of next to the current executable (tests use the release build this way).
    pub fn start_from(
        cfg: &BenchConfig,
        tag: &str,
        rate_hz: f64,
        delay_periods: f64,
        bin_dir: Option<&Path>,
    ) -> anyhow::Result<Self> {
        let mut cfg = cfg.clone();
        if let Some(dir) = bin_dir {
            cfg.core.binary = Some(dir.join(launch::CORE_BIN));
            if let Some(e) = cfg.emulator.as_mut() {
                e.binary = Some(dir.join(EMULATOR_BIN));
            }
        }
        let cfg = &cfg;
        std::fs::create_dir_all(&cfg.log_dir)
            .with_context(|| format!("cannot create {}", cfg.log_dir.display()))?;
        let mut abs = cfg.clone();
        abs.log_dir = std::path::absolute(&cfg.log_dir)?;
        if let Some(b) = abs.core.binary.as_mut() {
            *b = std::path::absolute(&*b)?;
        }
        let (tag, config_path) = claim_tag(&cfg.log_dir, tag, &toml::to_string_pretty(&abs)?)?;
        let mut emulator = None;
        let mut emulator_stats = None;
        let mut emulator_log = None;
        if let Some(e) = &cfg.emulator {
            let bin = match &e.binary {
                Some(b) => b.clone(),
                None => launch::sibling_binary(EMULATOR_BIN)?,
            };
            let stats = abs.log_dir.join(format!("{tag}-emulator-stats.json"));
            let elog = abs.log_dir.join(format!("{tag}-emulator.log"));
            let mut cmd = Command::new(&bin);
            cmd.arg("--transport")
                .arg(&e.transport)
                .arg("--rate")
                .arg(rate_hz.to_string())
                .arg("--delay")
                .arg(delay_periods.to_string())
                .arg("--stats")
                .arg(&stats)
                .arg("--priority")
                .arg(e.priority.to_string());
            if let Some(cpu) = e.cpu {
                cmd.arg("--cpu").arg(cpu.to_string());
            }
            if let Some(c) = &e.config {
                cmd.arg("--config").arg(c);
            }
            if cfg.axis_count() > 1 {
                cmd.arg("--axes").arg(cfg.axis_count().to_string());
            }
            // the emulated device speaks the profile the daemon drives
            let d = &cfg.device;
            if !d.profile.is_canopen() {
                cmd.arg("--pressures-every")
                    .arg(d.pressures_every.to_string());
            }
            if d.profile.is_canopen() {
                cmd.arg("--profile")
                    .arg(d.profile.name())
                    .arg("--node-id")
                    .arg(d.node_id.to_string());
                if let Some(eds) = &d.eds {
                    cmd.arg("--eds").arg(std::path::absolute(eds)?);
                }
            }
            cmd.stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log_file(&elog)?);
            die_with_parent(&mut cmd);
            emulator = Some(
                cmd.spawn()
                    .with_context(|| format!("cannot start {}", bin.display()))?,
            );
            emulator_stats = Some(stats);
            emulator_log = Some(elog);
        }
        let daemon_log = abs.log_dir.join(format!("{tag}-daemon.log"));
        let bin = match bin_dir {
            Some(dir) => dir.join(DAEMON_BIN),
            None => launch::sibling_binary(DAEMON_BIN)?,
        };
        let mut cmd = Command::new(&bin);
        cmd.arg("--config")
            .arg(&config_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log_file(&daemon_log)?);
        die_with_parent(&mut cmd);
        let daemon = cmd
            .spawn()
            .with_context(|| format!("cannot start {}", bin.display()))?;
        let mut me = Self {
            daemon: Some(daemon),
            emulator,
            api: ApiClient::new(cfg.api),
            tag,
            emulator_stats,
            daemon_log,
            emulator_log,
        };
        me.wait_ready()?;
        Ok(me)
    }

    /// Waits for the daemon's API; fails at once, with the child's exit status and the end of
    /// its log, when the daemon or the emulator exits first.
    fn wait_ready(&mut self) -> anyhow::Result<()> {
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            if let Some(dead) = self.exited() {
                bail!("{dead}");
            }
            match self.api.status() {
                Ok(_) => return Ok(()),
                Err(e) if Instant::now() > deadline => bail!(
                    "the daemon did not answer within {START_TIMEOUT:?} ({e:#}); see {}",
                    self.daemon_log.display()
                ),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }

    /// If the daemon or the emulator has exited: which, its exit status, the end of its log
    /// and the log's path. A bench whose process died says so instead of the connection
    /// error its API then gives.
    pub fn exited(&mut self) -> Option<String> {
        let children = [
            ("daemon", self.daemon.as_mut(), Some(&self.daemon_log)),
            (
                "emulator",
                self.emulator.as_mut(),
                self.emulator_log.as_ref(),
            ),
        ];
        for (what, child, log) in children {
            let Some(status) = child.and_then(|c| c.try_wait().ok().flatten()) else {
                continue;
            };
            let log = log.map_or_else(String::new, |p| {
                let tail = log_tail(p, 3);
                let tail = if tail.is_empty() {
                    String::new()
                } else {
                    format!(": {}", tail.replace('\n', " | "))
                };
                format!("; its log {}{tail}", p.display())
            });
            return Some(format!(
                "the bench's {what} exited ({}){log}",
                launch::describe_exit(&status)
            ));
        }
        None
    }

    /// Runs `sc` on this bench (as [`ApiClient::run`]); when it fails because the daemon or the
    /// emulator died, the error says that, with the exit status and the log.
    pub fn run(&mut self, sc: &super::Scenario, margin: Duration) -> anyhow::Result<RunResult> {
        let e = match self.api.run(sc, margin) {
            Ok(r) => return Ok(r),
            Err(e) => e,
        };
        // a daemon that was killed closes its socket a moment before it is reaped
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            if let Some(dead) = self.exited() {
                bail!(
                    "{dead}, during run {}",
                    sc.name.as_deref().unwrap_or("(unnamed)")
                );
            }
            if Instant::now() > deadline {
                return Err(e);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The emulator's pid (to kill it in a fault test).
    pub fn emulator_pid(&self) -> Option<u32> {
        self.emulator.as_ref().map(Child::id)
    }

    /// The daemon's pid.
    pub fn daemon_pid(&self) -> Option<u32> {
        self.daemon.as_ref().map(Child::id)
    }

    /// Stops the daemon, then the emulator (SIGTERM, SIGKILL after 8 s), and returns the
    /// emulator's exit counters if it wrote them.
    pub fn stop(mut self) -> Option<serde_json::Value> {
        self.stop_children();
        let path = self.emulator_stats.as_ref()?;
        let text = std::fs::read_to_string(path).ok()?;
        serde_json::from_str(&text).ok()
    }

    fn stop_children(&mut self) {
        for child in [self.daemon.take(), self.emulator.take()]
            .into_iter()
            .flatten()
        {
            stop_child(child, Duration::from_secs(8));
        }
    }
}

impl Drop for BenchProcesses {
    fn drop(&mut self) {
        self.stop_children();
    }
}

/// SIGTERM, wait up to `grace`, then SIGKILL.
fn stop_child(mut child: Child, grace: Duration) {
    if child.try_wait().ok().flatten().is_some() {
        return;
    }
    launch::signal_pid(child.id(), libc::SIGTERM);
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

#[cfg(test)]
mod budget_tests {
    use super::*;
    use crate::device_settings::DeviceSettings;
    use can_protocol::budget::MAX_PLANNED_LOAD;
    use can_protocol::profile::Profile;

    fn device(profile: Profile) -> DeviceSettings {
        DeviceSettings {
            profile,
            ..DeviceSettings::default()
        }
    }

    #[test]
    fn a_run_is_budgeted_with_its_profiles_frame_set_and_enforced_on_a_real_bus() {
        let limit = |p| {
            run_budget(&device(p), 1, 1000.0)
                .unwrap()
                .max_rate_hz(MAX_PLANNED_LOAD)
        };
        let (ours, cia408, cia401) = (
            limit(Profile::Spoolbench),
            limit(Profile::Cia408),
            limit(Profile::Cia401),
        );
        // SYNC and two small PDOs need less than our 6/8-byte frames
        assert!(ours < cia408 && cia408 < cia401, "{ours} {cia408} {cia401}");
        // the node and the master's node the bench TOML names are the frames budgeted
        let b = run_budget(&device(Profile::Cia401), 1, 1000.0).unwrap();
        let ids: Vec<u16> = b.lines.iter().map(|l| l.id).collect();
        assert!(
            ids.contains(&(0x180 + 32)) && ids.contains(&(0x700 + 127)),
            "{ids:?}"
        );
        // between our limit and CiA 408's: refused for ours on can0, accepted for CANopen
        let rate = (ours + cia408) / 2.0;
        let e = check_bus_load(
            "socketcan:can0",
            &device(Profile::Spoolbench),
            1,
            rate,
            false,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("profile spoolbench"), "{e}");
        check_bus_load("socketcan:can0", &device(Profile::Cia408), 1, rate, false).unwrap();
        check_bus_load("socketcan:can0", &device(Profile::Cia401), 1, rate, false).unwrap();
        // beyond CiA 401's own limit it is refused too, by profile; on UDP only advised
        let over = cia401 * 1.1;
        let e = check_bus_load("socketcan:can0", &device(Profile::Cia401), 1, over, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("profile cia401"), "{e}");
        check_bus_load(
            "udp://127.0.0.1:20000?remote=127.0.0.1:20001",
            &device(Profile::Cia401),
            1,
            over,
            false,
        )
        .unwrap();
    }

    #[test]
    fn two_spools_on_our_profile_need_their_own_budget() {
        use can_protocol::profile::Profile;
        let one = run_budget(&device(Profile::Spoolbench), 1, 1000.0).unwrap();
        let two = run_budget(&device(Profile::Spoolbench), 2, 1000.0).unwrap();
        let (one_hz, two_hz) = (
            one.max_rate_hz(MAX_PLANNED_LOAD),
            two.max_rate_hz(MAX_PLANNED_LOAD),
        );
        assert!(two_hz < one_hz, "2 axes {two_hz} Hz, 1 axis {one_hz} Hz");
        // between the two limits: a 1-axis run is accepted on can0, a 2-axis run refused
        let rate = (one_hz + two_hz) / 2.0;
        let d = device(Profile::Spoolbench);
        check_bus_load("socketcan:can0", &d, 1, rate, false).unwrap();
        let e = check_bus_load("socketcan:can0", &d, 2, rate, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("profile spoolbench"), "{e}");
    }
}
