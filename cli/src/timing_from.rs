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
//!
//! A run of several axes (the dual-spool valve) runs offline as on the bench: one emulator with
//! both spools (and the shared supply when its logged configuration couples them) fed the
//! daemon's Syncs and PilotCommand2s, every axis's controller driven by the core's rules over
//! the valve (`sim::replay::ValveReplay`), each axis's measurement and command compared.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use can_protocol::codec::{decode_unchecked, Message, PilotCommand, PilotCommand2};
use can_protocol::profile::Profile;
use can_protocol::{unwrap_cycle64, unwrap_cycle64_mod8, CanFrame, CanId};
use mcap_log::{read_run, Direction, RunFile, META_PLANT};
use plant_emulator::emulator::{CommandOutcome, Emulator, EmulatorConfig};
use plant_emulator::faults::ValveFaults;
use sim::replay::{Divergence, LoggedCycle, ReplayOutcome, ValveReplay};

use crate::replay::{logged_setup, SetupParts};

/// What the offline closed loop found.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingFromOutcome {
    /// Each axis's name and counts over the cycles whose measurement (when the core had one)
    /// and command equal the log's (`cycles_matched`; of those `missed` without feedback at the
    /// core; `skipped` grid points); one entry for a one-axis run.
    pub axes: Vec<(String, ReplayOutcome)>,
    /// PilotCommands the valve got after the next Sync (late: the previous command acted).
    pub late_commands: u64,
    /// Measurements that were the valve's answer to an earlier Sync (a CANopen TPDO, no cycle
    /// field, that came after the next SYNC: the bench took it for that later cycle's).
    pub stale_feedback: u64,
    pub first_difference: Option<Divergence>,
    /// The axis whose measurement or command differed first (a run of several axes; None for
    /// one axis, or for what the log lacks for the whole valve).
    pub difference_axis: Option<String>,
}

impl TimingFromOutcome {
    pub fn reproduced(&self) -> bool {
        self.first_difference.is_none()
    }

    /// The one line `sim --timing-from` and `demo` print.
    pub fn verdict_line(&self) -> String {
        let counts = |o: &ReplayOutcome| {
            format!(
                "{} cycles, {} without feedback, {} skipped",
                o.cycles_matched, o.missed, o.skipped
            )
        };
        let mut late = format!("{} commands late at the valve", self.late_commands);
        if self.stale_feedback > 0 {
            late += &format!(
                ", {} measurements the answer to an earlier SYNC (a late TPDO)",
                self.stale_feedback
            );
        }
        match (&self.first_difference, self.axes.as_slice()) {
            (None, [(_, o)]) => format!(
                "bench reproduced offline with its recorded timing: yes ({}, {late})",
                counts(o)
            ),
            (None, axes) => format!(
                "bench reproduced offline with its recorded timing: yes ({}; {late})",
                axes.iter()
                    .map(|(name, o)| format!("axis {name}: {}", counts(o)))
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
            (Some(d), _) => match &self.difference_axis {
                Some(axis) => format!(
                    "bench reproduced offline with its recorded timing: no (axis {axis}, {d})"
                ),
                None => format!("bench reproduced offline with its recorded timing: no ({d})"),
            },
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

/// A PilotCommand the daemon sent, in the form of the run's axis count.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SentCommand {
    One(PilotCommand),
    Two(PilotCommand2),
}

impl SentCommand {
    /// The full cycle it is of, by the valve's last Sync (as the emulator unwraps it).
    fn cycle(&self, last_sync: u64) -> u64 {
        match self {
            Self::One(p) => unwrap_cycle64(last_sync, p.cycle_low),
            Self::Two(p) => unwrap_cycle64_mod8(last_sync, p.cycle_mod8),
        }
    }

    fn enable(&self) -> bool {
        match self {
            Self::One(p) => p.enable,
            Self::Two(p) => p.enable,
        }
    }

    fn pilot_raw(&self) -> Vec<i32> {
        match self {
            Self::One(p) => vec![p.pilot_raw],
            Self::Two(p) => p.pilot_raw.to_vec(),
        }
    }

    fn pilot_v(&self) -> Vec<f64> {
        match self {
            Self::One(p) => vec![p.pilot_v()],
            Self::Two(p) => p.pilot_v().to_vec(),
        }
    }

    /// The enabled command of cycle k carrying `pilot_v`, in this frame's form.
    fn offline(&self, k: u64, pilot_v: &[f64]) -> anyhow::Result<Self> {
        let err = |e| anyhow!("cycle {k}: the offline command: {e}");
        Ok(match self {
            Self::One(_) => Self::One(PilotCommand::new(k as u32, true, pilot_v[0]).map_err(err)?),
            Self::Two(_) => {
                Self::Two(PilotCommand2::new(k, true, [pilot_v[0], pilot_v[1]]).map_err(err)?)
            }
        })
    }

    fn name(&self) -> &'static str {
        match self {
            Self::One(_) => "PilotCommand",
            Self::Two(_) => "PilotCommand2",
        }
    }

    fn send_to(&self, emu: &mut Emulator) -> CommandOutcome {
        match self {
            Self::One(p) => emu.on_command(p),
            Self::Two(p) => emu.on_command2(p),
        }
    }
}

/// The daemon's transmitted frames that drive the valve, in send order.
enum TxFrame {
    Sync(u32),
    Command(SentCommand),
}

/// The frames of a run of `axes` axes (the other form of command is one the valve ignores).
fn tx_frames(file: &RunFile, axes: usize) -> Vec<TxFrame> {
    file.frames
        .iter()
        .filter(|f| f.direction == Direction::Tx && !f.extended)
        .filter_map(|f| {
            let id = CanId::standard(u16::try_from(f.id).ok()?).ok()?;
            let frame = CanFrame::new_data(id, f.data()).ok()?;
            match decode_unchecked(&frame).ok()?.0 {
                Message::Sync(s) => Some(TxFrame::Sync(s.cycle)),
                Message::PilotCommand(p) if axes == 1 => {
                    Some(TxFrame::Command(SentCommand::One(p)))
                }
                Message::PilotCommand2(p) if axes == 2 => {
                    Some(TxFrame::Command(SentCommand::Two(p)))
                }
                _ => None,
            }
        })
        .collect()
}

/// The emulator the run drove, from `spoolbench.plant` (the configuration the daemon started
/// it with).
pub(crate) fn logged_emulator(file: &RunFile) -> anyhow::Result<EmulatorConfig> {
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
    // a CANopen run's devices answer SYNCs and RPDOs, which carry no cycle number
    let profile = match file
        .metadata
        .as_ref()
        .and_then(|m| m.extra.get("device_profile"))
    {
        Some(p) => p.parse::<Profile>().map_err(|e| {
            anyhow!("metadata `spoolbench.extra` key `device_profile` is `{p}`: {e}")
        })?,
        None => Profile::Spoolbench,
    };
    if profile.is_canopen() {
        return crate::timing_from_canopen::timing_from(file, profile);
    }
    let SetupParts {
        timing,
        max_misses,
        names,
        mut controllers,
        trajectories,
        cycles,
    } = logged_setup(file)?.into_parts();
    let n = names.len();
    if n > plant_emulator::emulator::MAX_EMULATOR_AXES {
        return Err(anyhow!(
            "the run has {n} axes, the offline valve (our emulator) models at most {}",
            plant_emulator::emulator::MAX_EMULATOR_AXES
        ));
    }
    let mut emu_cfg = logged_emulator(file)?;
    let meta = file.metadata.as_ref();
    // the bench starts its emulator with the run's delay (`orchestrate`: `--delay`), which
    // overrides the configuration's; a valve that integrated another delay parts at cycle 1
    emu_cfg.delay_periods = meta.map_or(emu_cfg.delay_periods, |m| m.run.delay_periods);
    // and, for more than one axis, with the run's spools (`--axes`)
    if n > 1 {
        emu_cfg.axes = n;
    }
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
    let mut reference = |i: usize, k: u64| trajectories[i].sample(timing.t_s(k));
    let mut core = ValveReplay::new(n, max_misses);
    // the valve's reading of each axis at each Sync, offline
    let mut measured: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    // cycles every axis has a record of (a cut log may end between the axes of a cycle)
    let rows = cycles.iter().map(Vec::len).min().unwrap_or(0);
    let mut next = 0usize;
    let mut out = TimingFromOutcome {
        axes: vec![],
        late_commands: 0,
        stale_feedback: 0,
        first_difference: None,
        difference_axis: None,
    };
    let name_of = |i: usize| (n > 1).then(|| names[i].clone());
    let differ = |cycle, why: String| Divergence { cycle, why };
    for f in tx_frames(file, n) {
        match f {
            TxFrame::Sync(s) => {
                let reply = emu
                    .on_sync(s)
                    .map_err(|e| anyhow!("the offline valve at Sync({s}): {e}"))?;
                let k = emu.last_sync().unwrap_or(u64::from(s));
                // what the emulator process sent, by the Sync's own cycle number (each
                // valve-side fault on the spool it names)
                let y = match valve_faults.feedback_message(u64::from(s), &reply) {
                    Message::ValveFeedback2(both) => both.positions_m().to_vec(),
                    Message::ValveFeedback(one) => vec![one.position_m()],
                    other => {
                        return Err(anyhow!(
                            "the offline valve answered Sync({s}) with {:?}, not feedback",
                            other.kind()
                        ))
                    }
                };
                measured.insert(k, y);
            }
            TxFrame::Command(p) => {
                let Some(last) = emu.last_sync() else {
                    continue;
                };
                let k = p.cycle(last);
                // the core computed every cycle up to k before the daemon sent PilotCommand(k)
                let mut pilot_v = None;
                while next < rows && cycles[0][next].cycle <= k {
                    let mut row = Vec::with_capacity(n);
                    for (i, axis) in cycles.iter().enumerate() {
                        match closed_loop_cycle(&axis[next], &measured, i) {
                            Ok(c) => row.push(c),
                            Err(why) => {
                                out.first_difference = Some(differ(axis[next].cycle, why));
                                out.difference_axis = name_of(i);
                                return Ok(finish(out, &core, &names));
                            }
                        }
                    }
                    next += 1;
                    match core.cycle(&mut controllers, &mut reference, &row) {
                        Ok(u) if row[0].cycle == k => pilot_v = Some(u),
                        Ok(_) => {}
                        Err(d) => {
                            out.first_difference = Some(d.divergence);
                            out.difference_axis = name_of(d.axis);
                            return Ok(finish(out, &core, &names));
                        }
                    }
                }
                // what the daemon sent: the offline command where it sent the core's (a
                // latched safe state or a refusal sends its own safe command)
                let cmd = match pilot_v {
                    Some(u) if p.enable() => p.offline(k, &u)?,
                    _ => p,
                };
                let (ours, sent) = (cmd.pilot_raw(), p.pilot_raw());
                if let Some(i) = (0..ours.len()).find(|&i| ours[i] != sent[i]) {
                    out.first_difference = Some(differ(
                        k,
                        format!(
                            "the offline {} carries {} V, the one the daemon sent {} V",
                            p.name(),
                            cmd.pilot_v()[i],
                            p.pilot_v()[i]
                        ),
                    ));
                    out.difference_axis = name_of(i);
                    return Ok(finish(out, &core, &names));
                }
                if cmd.send_to(&mut emu) == CommandOutcome::Late {
                    out.late_commands += 1;
                }
            }
        }
    }
    if next < rows {
        out.first_difference = Some(differ(
            cycles[0][next].cycle,
            "the log has no PilotCommand frame for this cycle or a later one: the frame log \
             is incomplete"
                .to_owned(),
        ));
    } else if let Some(i) = (0..n).find(|&i| cycles[i].len() > rows) {
        out.first_difference = Some(differ(
            cycles[i][rows].cycle,
            "the log has a record of this axis for this cycle but not of every axis (a cut \
             log)"
                .to_owned(),
        ));
        out.difference_axis = name_of(i);
    }
    Ok(finish(out, &core, &names))
}

/// Axis `axis`'s logged cycle with the offline measurement in place of the logged one; an
/// error when they differ (or the offline valve got no Sync for a cycle the core had feedback
/// for).
fn closed_loop_cycle(
    c: &LoggedCycle,
    measured: &BTreeMap<u64, Vec<f64>>,
    axis: usize,
) -> Result<LoggedCycle, String> {
    let Some(logged) = c.position_m else {
        return Ok(*c);
    };
    let Some(&y) = measured.get(&c.cycle).and_then(|y| y.get(axis)) else {
        return Err(
            "the core had Feedback(k) but the log has no Sync(k) sent: the frame log \
                    is incomplete"
                .to_owned(),
        );
    };
    if y.to_bits() != logged.to_bits() {
        // our feedback carries its cycle: the bench never takes a late one for a later cycle's
        // (a CANopen TPDO has none: `crate::timing_from_canopen`)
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

pub(crate) fn finish(
    out: TimingFromOutcome,
    core: &ValveReplay,
    names: &[String],
) -> TimingFromOutcome {
    TimingFromOutcome {
        axes: names.iter().cloned().zip(core.outcomes(None)).collect(),
        ..out
    }
}
