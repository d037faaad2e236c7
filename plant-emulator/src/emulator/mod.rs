//! The valve as the bench sees it on the bus, without I/O: Sync(k) advances the plant to t_k
//! with the commands then in force and yields ValveFeedback(k) + ValvePressures(k); PilotCommand
//! frames feed the valve state machine and the command watchdog.
//!
//! # Timing (the offline simulation's, bit for bit)
//!
//! The period is the run's: the bench announces the run's rate (`CycleConfig`) before its first
//! Sync, and the valve takes it ([`Emulator::on_cycle_config`]), or, if its configuration fixes
//! another rate, refuses it (the bench then does not start the run). Without a rate the valve
//! answers no Sync. Emulated time is `k * period` from the Sync's cycle number, independent of
//! when frames arrive. At Sync(k) the plant integrates every cycle c since the previous Sync with
//! [`ValvePlant::advance_cycle`]`(c T, T, delta, u_{c-1}, u_c)`: u_{c-1} until t_c + delta, u_c
//! after. u_c is the PilotCommand of cycle c if it arrived before Sync(c+1); otherwise it is
//! *late*: counted, and the previous command stays in force (u_c = u_{c-1}). Since emulated time
//! only moves at Syncs, the same "before the next Sync" rule holds for any delta in [0, T].
//!
//! # State machine (`ValveState`)
//!
//! - `Init` until the first Sync, then `Disabled` (pilot 0).
//! - `Disabled` -> `Active` on an on-time command with Enable = 1; it is applied.
//! - `Active` -> `Hold` for a cycle without an on-time valid command (the previous command is
//!   held); back to `Active` with the next on-time command.
//! - `Active`/`Hold` -> `Fault(CommandWatchdog)`, pilot 0, after `watchdog_cycles` Syncs in a
//!   row not followed by an on-time valid command, or `watchdog_timeout_ms` of wall-clock time
//!   without one (the bench went silent). Cycles the bench skipped (no Sync: an overrun of the
//!   core) hold the command in force without counting towards the cycle watchdog: no command
//!   was due in them.
//! - Any command with Enable = 0 (even a late one: disabling is always safe) -> `Disabled`,
//!   pilot 0 from t_k + delta.
//! - **Re-enable rule**: `Fault` is left only through `Disabled`: the bench must send at least
//!   one valid command with Enable = 0 (acknowledging the fault) before a command with
//!   Enable = 1 is obeyed again. Enabled commands in `Fault` are refused and counted.
//! - A Sync whose cycle is not after the previous one (0 included) starts a new run: the plant
//!   is reset to its initial state, the command in force becomes 0, `Active`/`Hold` become
//!   `Disabled`; `Fault` stays.
//!
//! # Two spools (`axes = 2`)
//!
//! Each spool is its own [`ValvePlant`] (its own state, pilot, disturbance and noise stream;
//! its own parameters if `[spools.<slot>]` gives them, else `[plant]`'s), integrated with the
//! same timing; one state machine, one Enable and one
//! watchdog for the valve. Sync(k) is answered with `ValveFeedback2` (both positions) and
//! `ValvePressures` (axis 0's load pressure); `PilotCommand2` carries both pilots. Without
//! [`SupplyCoupling`] the spools are independent: each axis equals a 1-axis emulator bit for
//! bit. With it, both integrate cycle k at the drooped supply pressure it defines (reported in
//! `ValvePressures` and [`Emulator::supply_stats`]).

pub mod config;
pub mod silence;
pub mod timing;

use ::timing::RunTiming;
use can_protocol::codec::{FaultCode, PilotCommand, ValveFeedback, ValvePressures, ValveState};
use can_protocol::{
    unwrap_cycle64, unwrap_cycle64_mod8, ConfigResult, CycleConfig, CycleConfigAck, ValveStatus,
};
use serde::Serialize;

use can_protocol::codec::{PilotCommand2, ValveFeedback2};
pub use config::{ConfigError, EmulatorConfig, SpoolSection, SupplyCoupling, MAX_EMULATOR_AXES};
pub use silence::CommandSilence;
use valve_model::{PlantError, ValvePlant};

/// Raw bus limit of `ValveFeedback.Position` (the spec's range).
const POSITION_RAW_LIMIT: i32 = can_protocol::spec::POSITION_RAW_MAX;
/// Syncs further apart than this are a new time base, not cycles to integrate (a bench that
/// restarted with another counter would otherwise make the emulator integrate for minutes).
const MAX_SYNC_GAP_CYCLES: u64 = 100_000;

/// Counters of the emulator process (printed at exit).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct EmulatorCounters {
    /// Syncs received (valid frames).
    pub syncs: u64,
    /// Syncs left unanswered because no rate was known yet (no `CycleConfig` came, none fixed).
    pub syncs_without_rate: u64,
    /// Syncs left unanswered because the plant refused to integrate (a non-finite state).
    pub syncs_plant_refused: u64,
    /// Syncs answered (ValveFeedback and ValvePressures handed to the bus, where the fault
    /// plan may still drop, delay or corrupt them): `syncs` less the two unanswered counts.
    pub syncs_answered: u64,
    /// `CycleConfig` requests accepted (the rate in force since).
    pub configs_accepted: u64,
    /// `CycleConfig` requests refused (another fixed rate, or one outside the range).
    pub configs_refused: u64,
    /// Runs started (a Sync not after the previous one, or the first Sync).
    pub runs: u64,
    /// Cycles integrated (Sync gaps included).
    pub cycles_integrated: u64,
    /// Cycles whose Sync never came (integrated with the command in force).
    pub syncs_skipped: u64,
    /// Sync gaps too large to integrate (taken as a new time base).
    pub sync_jumps: u64,
    /// PilotCommands applied on time.
    pub commands_on_time: u64,
    /// PilotCommands that arrived after the next Sync (the previous command stayed in force).
    pub commands_late: u64,
    /// Cycles, while enabled, whose command was missing at the next Sync (held).
    pub commands_missing: u64,
    /// PilotCommands for a cycle after the last Sync (refused).
    pub commands_future: u64,
    /// Commands for another axis count (PilotCommand to a 2-spool valve, PilotCommand2 to a
    /// 1-spool one): refused, the configurations disagree.
    pub commands_wrong_axes: u64,
    /// Second PilotCommand for the same cycle (the first one counts).
    pub commands_duplicate: u64,
    /// Enabled commands refused in `Fault` (re-enable rule) or before any Sync.
    pub commands_refused: u64,
    /// Frames failing the E2E/format checks (CRC, DLC, repeated counter, range).
    pub rejected_frames: u64,
    /// Frames lost before us, from skipped alive counters.
    pub lost_frames: u64,
    /// Frames with identifiers this valve does not own (ignored).
    pub foreign_frames: u64,
    /// Watchdog trips.
    pub watchdog_faults: u64,
    /// Times the bench's commands stopped for `watchdog_timeout_ms` (each listed, up to a
    /// limit, in the exit report's `command_silences`).
    pub command_silences: u64,
    /// Feedback positions outside the bus range (sent saturated), any spool.
    pub position_saturated: u64,
    /// The same per spool, axis 0 first.
    pub position_saturated_by_axis: [u64; MAX_EMULATOR_AXES],
    /// Transport receive errors.
    pub transport_errors: u64,
}

/// The frames answering Sync(k): `feedback` (axis 0's, the one a 1-spool valve sends) or, for
/// two spools, `feedback2`; and `pressures`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncReply {
    pub feedback: ValveFeedback,
    /// Both spools (Some for a 2-spool valve: it sends this instead of `feedback`).
    pub feedback2: Option<ValveFeedback2>,
    pub pressures: ValvePressures,
}

/// The shared supply of a coupled valve (see [`SupplyCoupling`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SupplyStats {
    /// R_s, Pa per m^3/s.
    pub resistance_pa_s_m3: f64,
    /// The nominal P_s, Pa.
    pub nominal_pa: f64,
    /// P_s of the last cycle integrated, Pa.
    pub last_pa: f64,
    /// The lowest P_s of any cycle integrated, Pa.
    pub min_pa: f64,
    /// Cycles integrated at a drooped supply.
    pub cycles: u64,
}

/// What became of a PilotCommand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    OnTime,
    Late,
    Future,
    Duplicate,
    Refused,
    Disabled,
    /// A command for another axis count than the valve's.
    WrongAxes,
}

/// Why a Sync got no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SyncError {
    #[error(
        "no control rate yet: the bench sent no CycleConfig (and no rate_hz/--rate fixes one)"
    )]
    NoRate,
    #[error(transparent)]
    Plant(#[from] PlantError),
}

/// The emulated valve.
#[derive(Debug)]
pub struct Emulator {
    cfg: EmulatorConfig,
    /// One plant per spool (`cfg.axes`), axis 0 first.
    plants: Vec<ValvePlant>,
    /// The run's timing: the fixed rate's, or the one the bench announced (None: none yet).
    timing: Option<RunTiming>,
    delay_s: f64,
    state: ValveState,
    fault: FaultCode,
    last_sync: Option<u64>,
    /// The command in force at the end of the last integrated cycle per spool, V (as the bus
    /// delivered it, already quantised; the plant saturates it at the valve's range).
    u_prev_v: [f64; MAX_EMULATOR_AXES],
    /// The on-time command of cycle `last_sync` per spool, V (0 for a disable).
    pending_v: Option<[f64; MAX_EMULATOR_AXES]>,
    /// The shared supply (None: not coupled).
    supply: Option<SupplyStats>,
    cycles_without_command: u32,
    counters: EmulatorCounters,
    /// Each time the bench's commands stopped (the first [`silence::MAX_SILENCES_KEPT`]).
    silences: Vec<CommandSilence>,
}

impl Emulator {
    /// A valve with `cfg` (validated by `EmulatorConfig::validate`: a fixed rate out of range
    /// counts as none).
    pub fn new(cfg: EmulatorConfig) -> Result<Self, PlantError> {
        let timing = cfg.timing().ok().flatten();
        let plants = (0..cfg.axes.clamp(1, MAX_EMULATOR_AXES))
            .map(|i| ValvePlant::new(cfg.spool_plant(i)))
            .collect::<Result<Vec<_>, _>>()?;
        let p_s = cfg.plant.params.supply_pa;
        let supply = cfg.supply_coupling.is_on().then_some(SupplyStats {
            resistance_pa_s_m3: cfg.supply_coupling.resistance_pa_s_m3,
            nominal_pa: p_s,
            last_pa: p_s,
            min_pa: p_s,
            cycles: 0,
        });
        Ok(Self {
            plants,
            supply,
            delay_s: timing.map_or(0.0, |t| t.delay_s(cfg.delay_periods)),
            timing,
            cfg,
            state: ValveState::Init,
            fault: FaultCode::None,
            last_sync: None,
            u_prev_v: [0.0; MAX_EMULATOR_AXES],
            pending_v: None,
            cycles_without_command: 0,
            counters: EmulatorCounters::default(),
            silences: Vec::new(),
        })
    }

    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// Axis 0's plant (the one spool of a 1-spool valve).
    pub fn plant(&self) -> &ValvePlant {
        &self.plants[0]
    }

    /// Spool `axis`'s plant (None beyond the valve's spools).
    pub fn plant_of(&self, axis: usize) -> Option<&ValvePlant> {
        self.plants.get(axis)
    }

    /// The valve's spools.
    pub fn axes(&self) -> usize {
        self.plants.len()
    }

    /// The shared supply's record (None: not coupled).
    pub fn supply_stats(&self) -> Option<SupplyStats> {
        self.supply
    }

    /// The timing the valve integrates at (None: no rate yet).
    pub fn timing(&self) -> Option<RunTiming> {
        self.timing
    }

    /// The bench announced the next run's rate: take it (a new time base: the next Sync starts
    /// the run), or refuse it if the configuration fixes another rate or it is out of range.
    /// The answer carries the rate in force afterwards.
    pub fn on_cycle_config(&mut self, req: &CycleConfig) -> CycleConfigAck {
        let result = match self.cfg.rate_hz {
            Some(_) => match self.timing {
                Some(own) if own.rate_mhz() == req.rate_mhz => ConfigResult::Accepted,
                _ => ConfigResult::FixedRate,
            },
            None => match RunTiming::from_rate_mhz("CycleConfig.Rate", req.rate_mhz) {
                Ok(t) => {
                    self.timing = Some(t);
                    self.delay_s = t.delay_s(self.cfg.delay_periods);
                    ConfigResult::Accepted
                }
                Err(_) => ConfigResult::Unsupported,
            },
        };
        if result == ConfigResult::Accepted {
            self.counters.configs_accepted += 1;
            self.last_sync = None;
            self.pending_v = None;
        } else {
            self.counters.configs_refused += 1;
        }
        CycleConfigAck {
            sequence: req.sequence,
            result,
            rate_mhz: self.timing.map_or(0, |t| t.rate_mhz()),
        }
    }

    pub fn state(&self) -> ValveState {
        self.state
    }

    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    /// The full cycle number of the last Sync (None before the first).
    pub fn last_sync(&self) -> Option<u64> {
        self.last_sync
    }

    pub fn counters(&self) -> &EmulatorCounters {
        &self.counters
    }

    pub fn counters_mut(&mut self) -> &mut EmulatorCounters {
        &mut self.counters
    }

    /// The heartbeat frame's content.
    pub fn status(&self) -> ValveStatus {
        ValveStatus {
            state: self.state,
            fault: self.fault,
            cycle_low: self.last_sync.unwrap_or(0) as u8,
        }
    }

    fn enabled(&self) -> bool {
        matches!(self.state, ValveState::Active | ValveState::Hold)
    }

    fn trip_watchdog(&mut self) {
        self.state = ValveState::Fault;
        self.fault = FaultCode::CommandWatchdog;
        self.u_prev_v = [0.0; MAX_EMULATOR_AXES];
        self.pending_v = None;
        self.counters.watchdog_faults += 1;
    }

    fn start_run(&mut self) {
        for plant in &mut self.plants {
            plant.reset();
        }
        self.u_prev_v = [0.0; MAX_EMULATOR_AXES];
        self.pending_v = None;
        self.cycles_without_command = 0;
        if self.state != ValveState::Fault {
            self.state = ValveState::Disabled;
        }
        self.counters.runs += 1;
    }

    /// Sync(cycle) arrived: integrate up to t_cycle and answer. Errors when no rate is known
    /// yet, or the plant refuses a cycle (it diverged to a non-finite state).
    pub fn on_sync(&mut self, cycle: u32) -> Result<SyncReply, SyncError> {
        self.counters.syncs += 1;
        let reply = self.integrate_to(cycle);
        match &reply {
            Ok(_) => self.counters.syncs_answered += 1,
            Err(SyncError::Plant(_)) => self.counters.syncs_plant_refused += 1,
            Err(SyncError::NoRate) => self.counters.syncs_without_rate += 1,
        }
        reply
    }

    /// The Sync's integration and answer, uncounted.
    fn integrate_to(&mut self, cycle: u32) -> Result<SyncReply, SyncError> {
        let Some(timing) = self.timing else {
            return Err(SyncError::NoRate);
        };
        // full cycle number, continued across the 32-bit wrap
        let k = match self.last_sync {
            Some(prev) => {
                let delta = u64::from(cycle.wrapping_sub(prev as u32));
                if delta < 1 << 31 {
                    prev + delta
                } else {
                    u64::from(cycle)
                }
            }
            None => u64::from(cycle),
        };
        match self.last_sync {
            None => self.start_run(),
            Some(prev) if k <= prev => self.start_run(),
            Some(prev) if k - prev > MAX_SYNC_GAP_CYCLES => {
                self.counters.sync_jumps += 1;
                self.pending_v = None;
            }
            Some(prev) => {
                for c in prev..k {
                    let u_new_v = self.command_for_cycle(c == prev);
                    self.couple_supply();
                    for (i, plant) in self.plants.iter_mut().enumerate() {
                        plant.advance_cycle(
                            timing.t_s(c),
                            timing.period_s(),
                            self.delay_s,
                            self.u_prev_v[i],
                            u_new_v[i],
                        )?;
                    }
                    self.u_prev_v = u_new_v;
                    self.counters.cycles_integrated += 1;
                    if c != prev {
                        self.counters.syncs_skipped += 1;
                    }
                }
            }
        }
        self.last_sync = Some(k);
        self.pending_v = None;
        Ok(self.reply(cycle))
    }

    /// A coupled supply: every spool's P_s for the next cycle from their flows now.
    fn couple_supply(&mut self) {
        let Some(supply) = &mut self.supply else {
            return;
        };
        let nominal = &self.cfg.plant.params;
        // each spool's flow by its own parameters at the nominal P_s (one for all: validated)
        let total_flow_m3_s: f64 = self
            .plants
            .iter()
            .enumerate()
            .map(|(i, p)| {
                self.cfg
                    .spool_plant(i)
                    .params
                    .load_flow_m3_s(p.state().load_pressure_pa, p.pilot_acting_v())
                    .abs()
            })
            .sum();
        let p_s = (supply.nominal_pa - supply.resistance_pa_s_m3 * total_flow_m3_s)
            .max(nominal.return_pa);
        for plant in &mut self.plants {
            plant.set_supply_pa(p_s);
        }
        supply.last_pa = p_s;
        supply.min_pa = supply.min_pa.min(p_s);
        supply.cycles += 1;
    }

    /// The command acting from t_c + delta in cycle c (`own_sync`: c had a Sync, so its
    /// command may have come); runs the hold/watchdog logic.
    fn command_for_cycle(&mut self, own_sync: bool) -> [f64; MAX_EMULATOR_AXES] {
        let off = [0.0; MAX_EMULATOR_AXES];
        let commanded = if own_sync {
            self.pending_v.take()
        } else {
            None
        };
        if let Some(u) = commanded {
            self.cycles_without_command = 0;
            return if self.enabled() { u } else { off };
        }
        if !self.enabled() {
            return off;
        }
        if !own_sync {
            // no Sync, so no command was due: the bench skipped the cycle (an overrun); a
            // silent bench is the wall-clock watchdog's case
            self.state = ValveState::Hold;
            return self.u_prev_v;
        }
        self.counters.commands_missing += 1;
        self.cycles_without_command = self.cycles_without_command.saturating_add(1);
        if self.cycles_without_command >= self.cfg.watchdog_cycles {
            self.trip_watchdog();
            return off;
        }
        self.state = ValveState::Hold;
        self.u_prev_v
    }

    /// Spool `axis`'s LVDT as the bus carries it (0.1 um), counted when saturated.
    fn position_raw(&mut self, axis: usize) -> i32 {
        // the LVDT signal quantises the reading here, on the bus side (0.1 um)
        let y = self.plants[axis].lvdt_position_m();
        let raw = can_protocol::scale::position_to_raw(y).unwrap_or(if y > 0.0 {
            i32::MAX
        } else {
            i32::MIN
        });
        if raw.abs() > POSITION_RAW_LIMIT {
            self.counters.position_saturated += 1;
            self.counters.position_saturated_by_axis[axis] += 1;
        }
        raw.clamp(-POSITION_RAW_LIMIT, POSITION_RAW_LIMIT)
    }

    fn reply(&mut self, cycle: u32) -> SyncReply {
        let feedback = ValveFeedback {
            cycle_low: cycle as u8,
            state: self.state,
            position_raw: self.position_raw(0),
        };
        let feedback2 = (self.plants.len() == 2).then(|| ValveFeedback2 {
            cycle_mod8: (cycle % 8) as u8,
            state: self.state,
            position_raw: [feedback.position_raw, self.position_raw(1)],
        });
        // what the supply sensor reads: the drooped P_s of a coupled supply
        let p = self.plants[0].config().params;
        let load_pa = self.plants[0].state().load_pressure_pa;
        let load_pa = if load_pa.is_finite() {
            load_pa.clamp(-32e6, 32e6)
        } else {
            0.0
        };
        let pressures = ValvePressures::new(
            cycle,
            p.supply_pa.clamp(0.0, 40e6),
            load_pa,
            self.cfg.oil_temperature_c,
        )
        // the values were clamped to the DBC ranges above; only NaN could fail
        .unwrap_or(ValvePressures {
            cycle_low: cycle as u8,
            supply_raw: 0,
            load_raw: 0,
            oil_temperature_raw: 0,
        });
        SyncReply {
            feedback,
            feedback2,
            pressures,
        }
    }

    /// A valid (decoded, E2E-checked) PilotCommand arrived (a 1-spool valve's command).
    pub fn on_command(&mut self, cmd: &PilotCommand) -> CommandOutcome {
        if self.plants.len() != 1 {
            return self.wrong_axes();
        }
        let cycle = self
            .last_sync
            .map(|prev| unwrap_cycle64(prev, cmd.cycle_low));
        self.take_command(cycle, cmd.enable, [cmd.pilot_v(), 0.0])
    }

    /// A valid PilotCommand2 arrived (a 2-spool valve's command).
    pub fn on_command2(&mut self, cmd: &PilotCommand2) -> CommandOutcome {
        if self.plants.len() != 2 {
            return self.wrong_axes();
        }
        let cycle = self
            .last_sync
            .map(|prev| unwrap_cycle64_mod8(prev, cmd.cycle_mod8));
        self.take_command(cycle, cmd.enable, cmd.pilot_v())
    }

    fn wrong_axes(&mut self) -> CommandOutcome {
        self.counters.commands_wrong_axes += 1;
        CommandOutcome::WrongAxes
    }

    /// A command for full cycle `cycle` (None: no Sync yet) with each spool's pilot.
    fn take_command(
        &mut self,
        cycle: Option<u64>,
        enable: bool,
        pilot_v: [f64; MAX_EMULATOR_AXES],
    ) -> CommandOutcome {
        let (Some(prev), Some(c)) = (self.last_sync, cycle) else {
            if !enable {
                self.state = ValveState::Disabled;
                return CommandOutcome::Disabled;
            }
            self.counters.commands_refused += 1;
            return CommandOutcome::Refused;
        };
        let on_time = c == prev;
        if !enable {
            // disabling is always obeyed, even late; it acknowledges a fault
            self.state = ValveState::Disabled;
            self.fault = FaultCode::None;
            self.cycles_without_command = 0;
            if on_time {
                self.pending_v = Some([0.0; MAX_EMULATOR_AXES]);
            } else if c < prev {
                self.counters.commands_late += 1;
            }
            return CommandOutcome::Disabled;
        }
        if c < prev {
            self.counters.commands_late += 1;
            return CommandOutcome::Late;
        }
        if c > prev {
            self.counters.commands_future += 1;
            return CommandOutcome::Future;
        }
        if self.pending_v.is_some() {
            self.counters.commands_duplicate += 1;
            return CommandOutcome::Duplicate;
        }
        if matches!(self.state, ValveState::Fault | ValveState::Init) {
            self.counters.commands_refused += 1;
            return CommandOutcome::Refused;
        }
        self.state = ValveState::Active;
        self.pending_v = Some(pilot_v);
        self.counters.commands_on_time += 1;
        CommandOutcome::OnTime
    }

    /// Wall-clock watchdog: call once per silence, when no valid command came for
    /// `watchdog_timeout_ms` after one had come. Returns true if the valve went to `Fault`; the
    /// silence is recorded either way, so a bench that died while the valve was already
    /// disabled is told apart from a watchdog that failed to trip.
    pub fn on_command_timeout(&mut self) -> bool {
        let tripped = self.enabled();
        self.counters.command_silences += 1;
        if self.silences.len() < silence::MAX_SILENCES_KEPT {
            self.silences.push(CommandSilence {
                after_sync: self.last_sync,
                state: self.state.name(),
                tripped,
            });
        }
        if tripped {
            self.trip_watchdog();
        }
        tripped
    }

    /// The silences found so far, in order (see [`Self::on_command_timeout`]).
    pub fn command_silences(&self) -> &[CommandSilence] {
        &self.silences
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_axes;
