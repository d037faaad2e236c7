//! `spoolbench sim --timing-from RUN.mcap`: the closed loop offline with the bench's recorded
//! timing: the plant emulator's own state machine fed the daemon's Syncs and PilotCommands in
//! the order it sent them, the controller rebuilt from the log and driven by the core's rules
//! over the cycles as the core ran them (which had feedback in time, which were skipped); the
//! offline measurement and command of every cycle compared bit for bit with `/control`.
//!
//! Which command acts at the valve is the emulator's rule ([`Emulator::on_command`]): a
//! PilotCommand(k) that reaches it after Sync(k+1) is late. The daemon sends both on one socket,
//! and the log's transmit order is the order the emulator received them (CAN-over-UDP on one
//! loopback socket keeps it). What the log cannot tell is named where it matters: a frame sent
//! that never reached the valve (a real bus), or valve-side effects of an emulator the daemon
//! did not start (and so did not log).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use can_protocol::codec::{decode_unchecked, Message, PilotCommand};
use can_protocol::{unwrap_cycle64, CanFrame, CanId};
use mcap_log::{read_run, Direction, RunFile, META_PLANT};
use plant_emulator::emulator::{Emulator, EmulatorConfig};
use plant_emulator::faults::ValveFaults;
use sim::replay::{CoreReplay, Divergence, LoggedCycle};

use crate::replay::{logged_setup, LoggedSetup};

/// What the offline closed loop found.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingFromOutcome {
    /// Cycles whose measurement (when the core had one) and command equal the log's.
    pub cycles_matched: u64,
    /// Of those, cycles without feedback at the core.
    pub missed: u64,
    /// Grid points the core skipped.
    pub skipped: u64,
    /// PilotCommands the valve got after the next Sync (late: the previous command acted).
    pub late_commands: u64,
    pub first_difference: Option<Divergence>,
}

impl TimingFromOutcome {
    pub fn reproduced(&self) -> bool {
        self.first_difference.is_none()
    }

    /// The one line `sim --timing-from` and `demo` print.
    pub fn verdict_line(&self) -> String {
        match &self.first_difference {
            None => format!(
                "bench reproduced offline with its recorded timing: yes ({} cycles, {} without \
                 feedback, {} skipped, {} commands late at the valve)",
                self.cycles_matched, self.missed, self.skipped, self.late_commands
            ),
            Some(d) => format!("bench reproduced offline with its recorded timing: no ({d})"),
        }
    }
}

pub fn run(path: &Path) -> anyhow::Result<ExitCode> {
    let file = read_run(path).with_context(|| format!("sim --timing-from {}", path.display()))?;
    let out =
        timing_from(&file).with_context(|| format!("sim --timing-from {}", path.display()))?;
    println!("{}", out.verdict_line());
    Ok(if out.reproduced() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// The daemon's transmitted frames that drive the valve, in send order.
enum TxFrame {
    Sync(u32),
    Command(PilotCommand),
}

fn tx_frames(file: &RunFile) -> Vec<TxFrame> {
    file.frames
        .iter()
        .filter(|f| f.direction == Direction::Tx && !f.extended)
        .filter_map(|f| {
            let id = CanId::standard(u16::try_from(f.id).ok()?).ok()?;
            let frame = CanFrame::new_data(id, f.data()).ok()?;
            match decode_unchecked(&frame).ok()?.0 {
                Message::Sync(s) => Some(TxFrame::Sync(s.cycle)),
                Message::PilotCommand(p) => Some(TxFrame::Command(p)),
                _ => None,
            }
        })
        .collect()
}

/// The emulator the run drove, from `spoolbench.plant` (the configuration the daemon started
/// it with).
fn logged_emulator(file: &RunFile) -> anyhow::Result<EmulatorConfig> {
    let plant = &file
        .metadata
        .as_ref()
        .ok_or_else(|| anyhow!("the log has no `spoolbench.run` metadata"))?
        .plant_params;
    if plant.get("emulated").and_then(|v| v.as_bool()) != Some(true) {
        return Err(anyhow!(
            "metadata record `{META_PLANT}` does not describe an emulated valve: there is no \
             plant model to run offline (a real valve's run can be replayed, `spoolbench replay`)"
        ));
    }
    let emu = plant
        .get("emulator")
        .ok_or_else(|| anyhow!("metadata record `{META_PLANT}` has no `emulator`"))?;
    serde_json::from_value(emu.clone())
        .map_err(|e| anyhow!("metadata record `{META_PLANT}`, `emulator`: {e}"))
}

/// The closed loop offline with the run's recorded timing; an error says what the log lacks.
pub fn timing_from(file: &RunFile) -> anyhow::Result<TimingFromOutcome> {
    // the offline valve is our own emulator's state machine, which answers our protocol's
    // frames only; a CANopen valve's rules (the RPDO acts at the next SYNC) are not modelled
    if let Some(p) = file
        .metadata
        .as_ref()
        .and_then(|m| m.extra.get("device_profile"))
        .filter(|p| p.as_str() != "spoolbench")
    {
        return Err(anyhow!(
            "metadata `spoolbench.extra` key `device_profile` is `{p}`: --timing-from reruns runs \
             of the spoolbench profile only (its offline valve speaks our own frames); \
             `spoolbench replay` checks this run's controller"
        ));
    }
    let LoggedSetup {
        mut controller,
        timing,
        trajectory,
        max_misses,
        cycles,
    } = logged_setup(file)?;
    let mut emu_cfg = logged_emulator(file)?;
    // the bench starts its emulator with the run's delay (`orchestrate`: `--delay`), which
    // overrides the configuration's; a valve that integrated another delay parts at cycle 1
    emu_cfg.delay_periods = file
        .metadata
        .as_ref()
        .map_or(emu_cfg.delay_periods, |m| m.run.delay_periods);
    let rate_mhz = timing.rate_mhz();
    let mut valve_faults = ValveFaults::new(emu_cfg.faults);
    let mut emu = Emulator::new(emu_cfg).map_err(|e| anyhow!("the logged emulator: {e}"))?;
    let ack = emu.on_cycle_config(&can_protocol::CycleConfig {
        sequence: 0,
        rate_mhz,
    });
    if ack.rate_mhz != rate_mhz {
        return Err(anyhow!(
            "the logged emulator refuses the run's rate ({:?})",
            ack.result
        ));
    }
    let mut reference = |k: u64| trajectory.sample(timing.t_s(k));
    let mut core = CoreReplay::new(max_misses);
    // the valve's reading at each Sync, offline
    let mut measured: BTreeMap<u64, f64> = BTreeMap::new();
    let mut next = 0usize;
    let mut out = TimingFromOutcome {
        cycles_matched: 0,
        missed: 0,
        skipped: 0,
        late_commands: 0,
        first_difference: None,
    };
    let differ = |cycle, why: String| Divergence { cycle, why };
    for f in tx_frames(file) {
        match f {
            TxFrame::Sync(s) => {
                let mut reply = emu
                    .on_sync(s)
                    .map_err(|e| anyhow!("the offline valve at Sync({s}): {e}"))?;
                let k = emu.last_sync().unwrap_or(u64::from(s));
                // as the emulator process does, by the Sync's own cycle number
                valve_faults.apply_feedback(u64::from(s), &mut reply.feedback);
                measured.insert(k, reply.feedback.position_m());
            }
            TxFrame::Command(p) => {
                let Some(last) = emu.last_sync() else {
                    continue;
                };
                let k = unwrap_cycle64(last, p.cycle_low);
                // the core computed every cycle up to k before the daemon sent PilotCommand(k)
                let mut pilot_v = None;
                while let Some(c) = cycles.get(next).filter(|c| c.cycle <= k) {
                    next += 1;
                    let offline = match closed_loop_cycle(c, &measured) {
                        Ok(c) => c,
                        Err(why) => {
                            out.first_difference = Some(differ(c.cycle, why));
                            return Ok(finish(out, &core));
                        }
                    };
                    match core.cycle(&mut controller, &mut reference, &offline) {
                        Ok(u) if c.cycle == k => pilot_v = Some(u),
                        Ok(_) => {}
                        Err(d) => {
                            out.first_difference = Some(d);
                            return Ok(finish(out, &core));
                        }
                    }
                }
                // what the daemon sent: the offline command where it sent the core's (a
                // latched safe state or a refusal sends its own safe command)
                let cmd = match pilot_v {
                    Some(u) if p.enable => PilotCommand::new(k as u32, true, u)
                        .map_err(|e| anyhow!("cycle {k}: the offline command: {e}"))?,
                    _ => p,
                };
                if cmd.pilot_raw != p.pilot_raw {
                    out.first_difference = Some(differ(
                        k,
                        format!(
                            "the offline PilotCommand carries {} V, the one the daemon sent {} V",
                            cmd.pilot_v(),
                            p.pilot_v()
                        ),
                    ));
                    return Ok(finish(out, &core));
                }
                if emu.on_command(&cmd) == plant_emulator::emulator::CommandOutcome::Late {
                    out.late_commands += 1;
                }
            }
        }
    }
    if next < cycles.len() {
        let c = &cycles[next];
        out.first_difference = Some(differ(
            c.cycle,
            "the log has no PilotCommand frame for this cycle or a later one: the frame log \
             is incomplete"
                .to_owned(),
        ));
    }
    Ok(finish(out, &core))
}

/// The logged cycle with the offline measurement in place of the logged one; an error when
/// they differ (or the offline valve got no Sync for a cycle the core had feedback for).
fn closed_loop_cycle(
    c: &LoggedCycle,
    measured: &BTreeMap<u64, f64>,
) -> Result<LoggedCycle, String> {
    let Some(logged) = c.position_m else {
        return Ok(*c);
    };
    let Some(&y) = measured.get(&c.cycle) else {
        return Err(
            "the core had Feedback(k) but the log has no Sync(k) sent: the frame log \
                    is incomplete"
                .to_owned(),
        );
    };
    if y.to_bits() != logged.to_bits() {
        return Err(format!(
            "the offline valve reads {y:e} m, the bench's measurement was {logged:e} m (the \
             plant, or what the log does not describe: the fault plan or configuration of an \
             emulator the daemon did not start, a command sent that never reached the valve)"
        ));
    }
    Ok(LoggedCycle {
        position_m: Some(y),
        ..*c
    })
}

fn finish(out: TimingFromOutcome, core: &CoreReplay) -> TimingFromOutcome {
    let counts = core.outcome(None);
    TimingFromOutcome {
        cycles_matched: counts.cycles_matched,
        missed: counts.missed,
        skipped: counts.skipped,
        ..out
    }
}
