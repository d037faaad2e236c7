//! The control loop against a fake daemon thread over real iceoryx2 shared memory: cycle order,
//! gaps, feedback misses (hold, then safe state, then recovery), stale feedback, and the daemon's
//! view of a core that stops. Low rates, short runs, no timing assertions (the machine is shared).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use controllers::{Controller, Estimates};
use daemon::daemon_ports::{CoreLiveness, DaemonPorts};
use ipc_contract::StopReason;
use ipc_contract::{command_flags, feedback_flags, Command, CoreStats, CycleStart, Feedback};
use reference::RefSample;
use rt_core::ports::CorePorts;
use rt_core::rt::{self, AxisLoop, LoopConfig, RunReport};

const RATE_HZ: f64 = 500.0;
const KP: f64 = 2.0e4;

/// A bench id no other test (or earlier run) uses.
fn bench_id(name: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "t-{name}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Proportional test controller; optionally stalls once to provoke an overrun.
struct Proportional {
    steps: u64,
    stall_at_step: Option<u64>,
    nan_at_step: Option<u64>,
    resets: u64,
    /// Answer a miss with [`PREDICTED_V`] (as a controller with a model does) instead of `None`.
    predicts: bool,
    predicted: u64,
    skipped: u64,
}

/// What a predicting test controller returns for a cycle without feedback.
const PREDICTED_V: f64 = -1.25;

impl Proportional {
    fn new() -> Self {
        Self {
            steps: 0,
            stall_at_step: None,
            nan_at_step: None,
            resets: 0,
            predicts: false,
            predicted: 0,
            skipped: 0,
        }
    }
}

impl Controller for Proportional {
    fn name(&self) -> &'static str {
        "P"
    }
    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64 {
        if self.stall_at_step == Some(self.steps) {
            // 4 periods at 500 Hz: the next grid points pass while this cycle works
            thread::sleep(Duration::from_millis(8));
        }
        let faulty = self.nan_at_step == Some(self.steps);
        self.steps += 1;
        if faulty {
            return f64::NAN;
        }
        KP * (reference.position_m - position_m)
    }
    fn step_missed(&mut self, _reference: &RefSample) -> Option<f64> {
        // like an observer: nothing to predict from before the first sample
        (self.predicts && self.steps > 0).then(|| {
            self.predicted += 1;
            PREDICTED_V
        })
    }
    fn skip_cycle(&mut self) {
        self.skipped += 1;
    }
    fn estimates(&self) -> Estimates {
        Estimates::NONE
    }
    fn reset(&mut self) {
        self.resets += 1;
    }
}

fn reference(cycle: u64) -> RefSample {
    let t_s = cycle as f64 / RATE_HZ;
    RefSample {
        t_s,
        position_m: 1e-4 * (6.0 * t_s).sin(),
        vel_m_s: 6e-4 * (6.0 * t_s).cos(),
        acc_m_s2: 0.0,
        jerk_m_s3: 0.0,
    }
}

/// The position the fake valve reports for a cycle (a deterministic function, so the test can
/// recompute the controller's output).
fn valve_position(cycle: u64) -> f64 {
    1e-6 * (cycle % 97) as f64
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Answer {
    Fresh,
    Silent,
    /// Reply with the previous cycle's feedback instead (a late valve).
    Previous,
    /// Fresh, flagged `feedback_flags::RESET_CONTROLLER` (the daemon re-armed a latch).
    FreshReset,
}

#[derive(Default)]
struct DaemonLog {
    cycle_starts: Vec<CycleStart>,
    commands: Vec<Command>,
    stats: Vec<CoreStats>,
}

/// Runs a fake daemon on its own thread until it has seen the core's FINAL command and final
/// statistics (or `give_up` passes). `ready` is set once its ports exist.
fn spawn_daemon(
    bench: String,
    answer: impl Fn(u64) -> Answer + Send + 'static,
    ready: Arc<AtomicBool>,
) -> thread::JoinHandle<DaemonLog> {
    thread::spawn(move || {
        let mut ports = DaemonPorts::open(&bench).expect("daemon ports");
        ready.store(true, Ordering::SeqCst);
        let mut log = DaemonLog::default();
        let give_up = Instant::now() + Duration::from_secs(60);
        let mut final_cmd = false;
        let mut final_stats = false;
        while !(final_cmd && final_stats) && Instant::now() < give_up {
            ports.wait(Duration::from_millis(100)).expect("daemon wait");
            while let Some(cs) = ports.recv_cycle_start().expect("recv cycle") {
                log.cycle_starts.push(cs);
                let a = answer(cs.cycle);
                let flags = if a == Answer::FreshReset {
                    feedback_flags::RESET_CONTROLLER
                } else {
                    0
                };
                let reply_for = match a {
                    Answer::Fresh | Answer::FreshReset => Some(cs.cycle),
                    Answer::Silent => None,
                    Answer::Previous => cs.cycle.checked_sub(1),
                };
                if let Some(c) = reply_for {
                    ports
                        .send_feedback(Feedback {
                            cycle: c,
                            position_m: [valve_position(c), 0.0],
                            flags,
                            ..Feedback::default()
                        })
                        .expect("send feedback");
                }
            }
            while let Some(cmd) = ports.recv_command().expect("recv command") {
                final_cmd |= cmd.flags & command_flags::FINAL != 0;
                log.commands.push(cmd);
            }
            while let Some(s) = ports.recv_stats().expect("recv stats") {
                final_stats |= s.final_sample;
                log.stats.push(*s);
            }
        }
        log
    })
}

fn run_core(bench: &str, controller: &mut Proportional, cycles: u64, max_misses: u32) -> RunReport {
    let ports = CorePorts::open(bench).expect("core ports");
    let cfg = LoopConfig {
        total_cycles: Some(cycles),
        max_consecutive_misses: max_misses,
        stats_every: 100,
        start_lead: Duration::from_millis(20),
        ..LoopConfig::new(timing::RunTiming::new(RATE_HZ).unwrap())
    };
    let stop = AtomicBool::new(false);
    // the loop owns its axes; the test reads the controller's counts back afterwards
    let own = std::mem::replace(controller, Proportional::new());
    let mut axes = [AxisLoop::new(own, reference)];
    let report = rt::run(&ports, &mut axes, &cfg, 0, &stop).expect("loop runs");
    let [axis] = axes;
    *controller = axis.controller;
    report
}

fn with_daemon(
    name: &str,
    cycles: u64,
    max_misses: u32,
    controller: &mut Proportional,
    answer: impl Fn(u64) -> Answer + Send + 'static,
) -> (RunReport, DaemonLog) {
    let bench = bench_id(name);
    let ready = Arc::new(AtomicBool::new(false));
    let daemon = spawn_daemon(bench.clone(), answer, ready.clone());
    while !ready.load(Ordering::SeqCst) {
        thread::sleep(Duration::from_millis(1));
    }
    let report = run_core(&bench, controller, cycles, max_misses);
    let log = daemon.join().expect("daemon thread");
    (report, log)
}

fn is_fresh(c: &Command) -> bool {
    c.flags & (command_flags::STALE | command_flags::SAFE_STATE) == 0
}

/// The rules every command sequence obeys, whatever the machine's load did to it.
fn check_rules(commands: &[Command], max_misses: u32) {
    check_rules_from(commands, max_misses, true)
}

/// `from_start`: the sequence begins at the core's first cycle (else the history before the
/// first command is unknown and the rules that need it are skipped for it).
fn check_rules_from(commands: &[Command], max_misses: u32, from_start: bool) {
    let (run, fin) = commands.split_at(commands.len() - 1);
    assert_ne!(
        fin[0].flags & command_flags::FINAL,
        0,
        "last command is FINAL"
    );
    assert_eq!((fin[0].axis[0].pilot_v, fin[0].enable), (0.0, false));
    let mut prev: Option<&Command> = None;
    // None: unknown (sequence observed from the middle, before its first fresh command)
    let mut was_safe = from_start.then_some(false);
    for c in run {
        if let Some(p) = prev {
            assert!(
                c.cycle > p.cycle,
                "cycles strictly increase: {} then {}",
                p.cycle,
                c.cycle
            );
        }
        if is_fresh(c) {
            assert_eq!(c.feedback_cycle, c.cycle, "fresh command uses Feedback(k)");
            assert_eq!(c.axis[0].position_m, valve_position(c.cycle));
            let expected = KP * (reference(c.cycle).position_m - valve_position(c.cycle));
            assert_eq!(c.axis[0].pilot_v, expected, "cycle {}", c.cycle);
            assert!(c.enable);
            assert_eq!(c.consecutive_missed, 0);
            if let Some(was_safe) = was_safe {
                assert_eq!(
                    c.flags & command_flags::RECOVERED != 0,
                    was_safe,
                    "cycle {}",
                    c.cycle
                );
            }
            was_safe = Some(false);
        } else if c.flags & command_flags::CONTROLLER_FAULT != 0 {
            assert_eq!(
                (c.axis[0].pilot_v, c.enable),
                (0.0, false),
                "fault at {}",
                c.cycle
            );
            assert_eq!(c.feedback_cycle, c.cycle);
            assert_eq!(c.consecutive_missed, 0);
        } else if c.flags & command_flags::STALE != 0 {
            match prev {
                Some(p) => assert_eq!(
                    (c.axis[0].pilot_v, c.enable),
                    (p.axis[0].pilot_v, p.enable),
                    "held at {}",
                    c.cycle
                ),
                // the very first cycle holds the initial (safe) command
                None if from_start => assert_eq!((c.axis[0].pilot_v, c.enable), (0.0, false)),
                None => {}
            }
            assert!(c.axis[0].position_m.is_nan());
            assert!(c.consecutive_missed >= 1 && c.consecutive_missed < max_misses);
        } else {
            assert_eq!(
                (c.axis[0].pilot_v, c.enable),
                (0.0, false),
                "safe at {}",
                c.cycle
            );
            assert!(c.consecutive_missed >= max_misses);
            was_safe = Some(true);
        }
        prev = Some(c);
    }
}

fn final_stats(log: &DaemonLog) -> &CoreStats {
    let s = log.stats.last().expect("stats received");
    assert!(s.final_sample);
    s
}

#[test]
fn every_cycle_is_answered_in_order_and_counted() {
    let mut c = Proportional::new();
    let (report, log) = with_daemon("order", 300, 5, &mut c, |_| Answer::Fresh);
    assert_eq!(report.reason, StopReason::Completed);
    check_rules(&log.commands, 5);
    let st = final_stats(&log);
    assert_eq!(st.run_id, report.run_id);
    assert_eq!(st.stats.cycles_run, report.stats.cycles_run);
    // one command per executed cycle plus the FINAL one
    assert_eq!(log.commands.len() as u64, report.stats.cycles_run + 1);
    assert_eq!(log.cycle_starts.len() as u64, report.stats.cycles_run);
    let fresh = log.commands.iter().filter(|c| is_fresh(c)).count() as u64;
    assert_eq!(
        fresh,
        report.stats.cycles_run - report.stats.missed_feedback
    );
    assert_eq!(c.steps, fresh, "the controller ran once per fresh command");
    assert_eq!(report.stats.wake_latency.count, report.stats.cycles_run);
    assert_eq!(report.stats.feedback_rtt.count, fresh);
    // one periodic snapshot per `stats_every` (100) cycles the core ran (a loaded host that
    // skips grid points runs fewer), then the final one
    let periodic = log.stats.iter().filter(|s| !s.final_sample).count() as u64;
    assert_eq!(
        periodic,
        report.stats.cycles_run / 100,
        "{} stats samples",
        log.stats.len()
    );
}

#[test]
fn an_overrun_skips_grid_points_and_the_receiver_sees_the_gap() {
    let mut c = Proportional::new();
    c.stall_at_step = Some(30);
    let (report, log) = with_daemon("gap", 120, 5, &mut c, |_| Answer::Fresh);
    check_rules(&log.commands, 5);
    assert!(report.stats.overruns >= 1);
    assert!(
        report.stats.skipped_cycles >= 3,
        "an 8 ms stall skips >= 3 points at 2 ms"
    );
    // grid points skipped = gaps between received cycles + those skipped after the last cycle
    // that ran (an overrun at the very end jumps past the run's last grid point, 119)
    let skipped = |cycles: Vec<u64>| -> u64 {
        let gaps: u64 = cycles.windows(2).map(|w| w[1] - w[0] - 1).sum();
        gaps + (119 - cycles.last().unwrap())
    };
    let run = &log.commands[..log.commands.len() - 1];
    assert_eq!(
        skipped(run.iter().map(|c| c.cycle).collect()),
        report.stats.skipped_cycles
    );
    assert_eq!(
        skipped(log.cycle_starts.iter().map(|c| c.cycle).collect()),
        report.stats.skipped_cycles
    );
    assert_eq!(
        log.commands.last().unwrap().skipped_total,
        report.stats.skipped_cycles
    );
}

#[test]
fn missing_feedback_holds_then_goes_safe_then_recovers() {
    const N: u32 = 5;
    let silent = 50..80u64;
    let window = silent.clone();
    let mut c = Proportional::new();
    let (report, log) = with_daemon("miss", 160, N, &mut c, move |k| {
        if window.contains(&k) {
            Answer::Silent
        } else {
            Answer::Fresh
        }
    });
    check_rules(&log.commands, N);
    // (overruns on a loaded machine may skip some of the silent cycles: count those that ran)
    let ran_silent = log
        .commands
        .iter()
        .filter(|c| silent.contains(&c.cycle))
        .count() as u64;
    assert!(ran_silent >= 1);
    assert!(report.stats.missed_feedback >= ran_silent);
    assert!(report.stats.safe_state_entries >= 1);
    for (ran, cmd) in log
        .commands
        .iter()
        .filter(|c| silent.contains(&c.cycle))
        .enumerate()
    {
        assert!(!is_fresh(cmd), "cycle {} had no feedback", cmd.cycle);
        // the N-th silent cycle that ran, and every one after it, is safe
        if ran + 1 >= N as usize {
            assert_ne!(
                cmd.flags & command_flags::SAFE_STATE,
                0,
                "cycle {}",
                cmd.cycle
            );
            assert_eq!(cmd.flags & command_flags::STALE, 0, "cycle {}", cmd.cycle);
        }
    }
    let first_back = log
        .commands
        .iter()
        .find(|c| c.cycle >= silent.end && is_fresh(c))
        .expect("control resumes after the silence");
    assert_ne!(first_back.flags & command_flags::RECOVERED, 0);
    assert!(c.resets >= 1, "the controller is reset on recovery");
}

#[test]
fn stale_feedback_is_drained_and_never_used() {
    let late = 20..31u64;
    let window = late.clone();
    let mut c = Proportional::new();
    let (report, log) = with_daemon("stale", 80, 1000, &mut c, move |k| {
        if window.contains(&k) {
            Answer::Previous
        } else {
            Answer::Fresh
        }
    });
    check_rules(&log.commands, 1000);
    assert!(report.stats.stale_feedback >= 1);
    for cmd in log.commands.iter().filter(|c| late.contains(&c.cycle)) {
        assert!(!is_fresh(cmd), "cycle {} only had Feedback(k-1)", cmd.cycle);
    }
}

#[test]
fn the_daemon_sees_a_core_that_stops() {
    let bench = bench_id("stop");
    let core_bench = bench.clone();
    let mut daemon = DaemonPorts::open(&bench).expect("daemon ports");
    assert_eq!(daemon.check_core().unwrap(), CoreLiveness::Absent);
    let core = thread::spawn(move || {
        let mut c = Proportional::new();
        run_core(&core_bench, &mut c, 50, 5)
        // the ports are dropped here: the core is gone
    });
    let mut saw_connected = false;
    let mut saw_disconnected = false;
    let mut saw_final = false;
    let give_up = Instant::now() + Duration::from_secs(30);
    while !saw_disconnected && Instant::now() < give_up {
        let wake = daemon.wait(Duration::from_millis(100)).unwrap();
        saw_connected |= wake.core_connected;
        saw_disconnected |= wake.core_disconnected;
        while let Some(cmd) = daemon.recv_command().unwrap() {
            saw_final |= cmd.flags & command_flags::FINAL != 0;
        }
        while daemon.recv_cycle_start().unwrap().is_some() {}
        while daemon.recv_stats().unwrap().is_some() {}
    }
    core.join().expect("core thread");
    assert!(
        saw_connected,
        "NOTIFIER_CREATED seen when the core opened its ports"
    );
    assert!(saw_final, "the core said FINAL");
    assert!(
        saw_disconnected,
        "NOTIFIER_DROPPED seen when the core closed its ports"
    );
    assert_eq!(daemon.check_core().unwrap(), CoreLiveness::Absent);
    let wake = daemon.wait(Duration::from_millis(20)).unwrap();
    assert!(wake.timed_out);
    assert!(daemon.core_silent_for().is_some());
}

#[test]
fn the_core_survives_a_daemon_restart() {
    let bench = bench_id("restart");
    let core_bench = bench.clone();
    let first = DaemonPorts::open(&bench).expect("first daemon");
    let core = thread::spawn(move || {
        let mut c = Proportional::new();
        let report = run_core(&core_bench, &mut c, 400, 5);
        (report, c.steps)
    });
    // first daemon: answer until cycle 100, then go away
    let serve = |ports: &mut DaemonPorts, until: Option<u64>, log: &mut Vec<Command>| {
        let give_up = Instant::now() + Duration::from_secs(30);
        while Instant::now() < give_up {
            ports.wait(Duration::from_millis(100)).unwrap();
            while let Some(cs) = ports.recv_cycle_start().unwrap() {
                ports
                    .send_feedback(Feedback {
                        cycle: cs.cycle,
                        position_m: [valve_position(cs.cycle), 0.0],
                        ..Feedback::default()
                    })
                    .unwrap();
                if until.is_some_and(|u| cs.cycle >= u) {
                    return;
                }
            }
            while let Some(cmd) = ports.recv_command().unwrap() {
                let fin = cmd.flags & command_flags::FINAL != 0;
                log.push(cmd);
                if fin {
                    return;
                }
            }
        }
    };
    let mut first = first;
    let mut before = Vec::new();
    serve(&mut first, Some(100), &mut before);
    drop(first);
    thread::sleep(Duration::from_millis(100));
    let mut second = DaemonPorts::open(&bench).expect("second daemon");
    let mut after = Vec::new();
    serve(&mut second, None, &mut after);
    let (report, _steps) = core.join().expect("core thread");
    assert_eq!(report.reason, StopReason::Completed);
    assert!(
        report.stats.missed_feedback >= 1,
        "the gap between daemons was noticed"
    );
    check_rules_from(&after, 5, false);
    assert!(
        after.iter().any(is_fresh),
        "the core controls again with the second daemon"
    );
}

#[test]
fn a_non_finite_command_is_replaced_by_the_safe_one() {
    let mut c = Proportional::new();
    c.nan_at_step = Some(40);
    let (report, log) = with_daemon("nan", 300, 5, &mut c, |_| Answer::Fresh);
    check_rules(&log.commands, 5);
    // the controller steps on fresh feedback only: a host that starves the loop may never let
    // it reach its 41st step (the controller's own count says whether it did)
    let reached = c.steps > 40;
    if !reached {
        eprintln!("nan: the controller stepped only {} times", c.steps);
    }
    assert_eq!(report.stats.controller_faults, u64::from(reached));
    let recoveries = log
        .commands
        .iter()
        .filter(|c| c.flags & command_flags::RECOVERED != 0)
        .count() as u64;
    assert_eq!(
        c.resets,
        u64::from(reached) + recoveries,
        "one reset for the fault, one per recovery"
    );
    let faults: Vec<_> = log
        .commands
        .iter()
        .filter(|c| c.flags & command_flags::CONTROLLER_FAULT != 0)
        .collect();
    assert_eq!(faults.len() as u64, u64::from(reached));
    assert!(log.commands.iter().all(|c| c.axis[0].pilot_v.is_finite()));
}

#[test]
fn a_reset_request_in_the_feedback_resets_the_controller() {
    let mut c = Proportional::new();
    let (_, log) = with_daemon("reset", 100, 5, &mut c, |k| {
        if k == 50 {
            Answer::FreshReset
        } else {
            Answer::Fresh
        }
    });
    // the usual rules after the request (RECOVERED without a safe state is its point)
    let after = log
        .commands
        .iter()
        .position(|c| c.cycle > 50)
        .expect("cycles after 50");
    check_rules_from(&log.commands[after..], 5, false);
    let recovered: Vec<u64> = log
        .commands
        .iter()
        .filter(|c| c.flags & command_flags::RECOVERED != 0)
        .map(|c| c.cycle)
        .collect();
    // each reset is one RECOVERED command (a loaded host may add recoveries from the safe
    // state); cycle 50's, if its feedback was in time, is one of them
    assert_eq!(c.resets, recovered.len() as u64, "{recovered:?}");
    // a loaded host may skip grid point 50 (an overrun): then no request was sent
    match log.commands.iter().find(|c| c.cycle == 50) {
        Some(c50) if is_fresh(c50) => assert!(recovered.contains(&50), "{recovered:?}"),
        Some(_) => eprintln!("reset: cycle 50's feedback came too late"),
        None => eprintln!("reset: cycle 50 was skipped"),
    }
}

#[test]
fn a_second_core_on_the_same_bench_is_refused() {
    let bench = bench_id("twice");
    let first = CorePorts::open(&bench).expect("first core");
    match CorePorts::open(&bench) {
        Err(ipc_contract::IpcError::CoreAlreadyRunning { pid, .. }) => {
            assert_eq!(pid as u32, std::process::id())
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("two cores on one bench"),
    }
    drop(first);
    CorePorts::open(&bench).expect("the bench is free again");
}

#[test]
fn a_controller_with_a_model_commands_its_prediction_on_a_miss_and_sees_skipped_points() {
    let mut c = Proportional::new();
    c.predicts = true;
    c.stall_at_step = Some(30);
    let (report, log) = with_daemon("predict", 200, 5, &mut c, |k| {
        if (100..103).contains(&k) {
            Answer::Silent
        } else {
            Answer::Fresh
        }
    });
    let run = &log.commands[..log.commands.len() - 1];
    let mut predicted = 0;
    let mut seen_fresh = false;
    let mut prev: Option<&Command> = None;
    for cmd in run {
        if is_fresh(cmd) {
            seen_fresh = true;
        } else if cmd.flags & command_flags::STALE != 0 {
            assert!(
                cmd.axis[0].position_m.is_nan(),
                "cycle {}: no measurement",
                cmd.cycle
            );
            let latched = prev.is_none_or(|p| p.flags & command_flags::SAFE_STATE != 0);
            if seen_fresh && !latched {
                assert_eq!(cmd.axis[0].pilot_v, PREDICTED_V, "cycle {}", cmd.cycle);
                assert!(cmd.enable);
                predicted += 1;
            } else {
                let held = prev.map_or((0.0, false), |p| (p.axis[0].pilot_v, p.enable));
                assert_eq!(
                    (cmd.axis[0].pilot_v, cmd.enable),
                    held,
                    "held at {}",
                    cmd.cycle
                );
            }
        }
        prev = Some(cmd);
    }
    assert!(predicted >= 1, "the silent cycles 100-102 ran predicted");
    assert_eq!(c.predicted, predicted);
    // skip_cycle once per grid point skipped between two cycles that ran
    let gaps: u64 = run.windows(2).map(|w| w[1].cycle - w[0].cycle - 1).sum();
    assert!(
        report.stats.skipped_cycles >= 3,
        "the 8 ms stall skips grid points"
    );
    assert_eq!(c.skipped, gaps);
}
