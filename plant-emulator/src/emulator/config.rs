//! The emulator's TOML configuration: the true plant, the bench timing (a fixed rate or none,
//! the delay), the command watchdog and the heartbeat, and the device profile it speaks
//! (`[device]`); every field has a default so an empty file is valid.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use ::timing::{RunTiming, TimingError};

use crate::faults::{FaultPlan, FaultPlanError};
use can_protocol::profile::{Cia401Scaling, Cia408Scaling, DeviceProfile, Profile};
use valve_model::{PlantConfig, PlantError, ValveParams, ValvePlant};

/// `[device]`: the profile the emulator speaks on the bus. `spoolbench` (the default) is our
/// own frames with the timing of `rate_hz` / `delay_periods`; `cia408` and `cia401` are CANopen
/// devices: their object dictionary from the EDS, their period from 0x1006 as the master
/// writes it, the set-point applied at the SYNC after its RPDO (delta = T: `rate_hz` and
/// `delay_periods` do not apply).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceSection {
    /// `spoolbench`, `cia408` or `cia401`.
    pub profile: Profile,
    /// CANopen node id, 1..=127.
    pub node_id: u8,
    /// The EDS file (CiA 306) the dictionary is loaded from; relative to the configuration
    /// file's directory. Absent: the shipped `canopen/eds/cia408_valve.eds` or
    /// `canopen/eds/cia401_io.eds` (compiled in).
    pub eds: Option<PathBuf>,
    /// CiA 408: what 100 % means (`set_point_100pct_v`, `actual_value_100pct_m`).
    pub cia408: Cia408Scaling,
    /// CiA 401: the LVDT's input and the pilot's output channel and their calibrations.
    pub cia401: Cia401Scaling,
}

/// The node id the emulator answers as when `[device] node_id` is not given.
pub const DEFAULT_NODE_ID: u8 = 32;

impl Default for DeviceSection {
    fn default() -> Self {
        Self {
            profile: Profile::Spoolbench,
            node_id: DEFAULT_NODE_ID,
            eds: None,
            cia408: Cia408Scaling::default(),
            cia401: Cia401Scaling::default(),
        }
    }
}

impl DeviceSection {
    /// The profile with its scaling (the quantisation the offline simulation shares).
    pub fn scaling(&self) -> DeviceProfile {
        DeviceProfile {
            profile: self.profile,
            cia408: self.cia408,
            cia401: self.cia401,
        }
    }
}

/// Everything the emulator process needs besides its transport, loadable from `plant.toml`.
///
/// Defaults: the offline simulation's defaults (Table 2, the paper's disturbance, no sensor
/// noise, the spool at 0), one period of delay, and the rate of whichever run the bench starts
/// (its `CycleConfig`), so that a bench run reproduces `spoolbench sim --rate R --delay 1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorConfig {
    /// The one control rate this valve serves, Hz (emulated time is `cycle / rate_hz`): a run
    /// the bench announces at another rate is refused (`CycleConfigAck` `FixedRate`). Absent
    /// (the default): the valve takes each run's rate from the bench's `CycleConfig`, and
    /// answers no Sync before one came.
    pub rate_hz: Option<f64>,
    /// Actuation delay delta in periods, [0, 1]: PilotCommand(k) acts from t_k + delta.
    pub delay_periods: f64,
    /// Syncs in a row not followed by an on-time valid command, while enabled, after which the
    /// valve goes to pilot 0 and `Fault(CommandWatchdog)`; >= 1.
    pub watchdog_cycles: u32,
    /// Wall-clock time without a valid command while enabled after which the watchdog also
    /// trips (covers the bench going silent altogether: no Syncs, so no cycles to count), ms.
    pub watchdog_timeout_ms: u64,
    /// `ValveStatus` heartbeat interval, ms (the DBC's `GenMsgCycleTime`: 100).
    pub status_interval_ms: u64,
    /// Oil temperature reported in `ValvePressures`, degC (the model has no thermal state).
    pub oil_temperature_c: f64,
    /// The true plant: parameters, disturbances, sensor noise, initial offset, RK4 step.
    pub plant: PlantConfig,
    /// Faults to inject (`[faults]`, see `crate::faults`); none by default.
    pub faults: FaultPlan,
    /// The device profile (`[device]`): spoolbench by default.
    pub device: DeviceSection,
    /// Spools of the valve, 1 or 2 (the paper's dual-spool valve, HP and LP core): each its own
    /// instance of Eq. 1-3 with `plant`'s parameters, disturbance and noise, its own pilot and
    /// state; 2 answers with ValveFeedback2 and takes PilotCommand2 (spoolbench profile only).
    pub axes: usize,
    /// A supply shared by the spools (`[supply_coupling]`); off by default.
    pub supply_coupling: SupplyCoupling,
    /// ValvePressures on every this many Syncs, 1..=[`MAX_PRESSURES_EVERY`]: on Sync(k) with
    /// k % N == 0 only (spoolbench profile). 1 (the default): every cycle. The pressures are
    /// auxiliary (the controllers use the position only), so a slower rate frees the bus for
    /// both spools (`spoolbench can budget --axes 2 --pressures-every 2`); the bench's
    /// `[device] pressures_every` must say the same.
    pub pressures_every: u32,
    /// What a spool has of its own (`[spools.1]`, keyed by the axis's slot in the frames: on
    /// the paper's valve 0 the HP core, 1 the LP core); a spool without an entry is `plant`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub spools: BTreeMap<String, SpoolSection>,
}

/// `[spools.<slot>]`: one spool's own true valve. The paper gives one parameter set (Table 2,
/// for the one spool it models) and none for the LP core; a bench whose spools differ says so
/// here (from the valve's data sheet or an identification), spool by spool.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpoolSection {
    /// This spool's Eq. 1-3 parameters (`[spools.1.params]`, Table 2's fields, each defaulting
    /// to Table 2); absent: `[plant.params]`. Disturbance, noise and step stay `plant`'s.
    pub params: Option<ValveParams>,
}

/// Largest `pressures_every`: one ValvePressures in 1000 cycles (1 s at 1 kHz) is the
/// slowest that still tells a pressure's trend within a run.
pub const MAX_PRESSURES_EVERY: u32 = 1000;

/// Most spools the emulator models (what our 2-axis frames carry).
pub const MAX_EMULATOR_AXES: usize = 2;

/// `[supply_coupling]`: the spools draw on one supply whose pressure drops with their total
/// flow. The paper models one spool on an ideal supply (P_s constant, Table 2) and the two
/// cores as independent; this coupling is the bench's assumption, not the paper's: a linear
/// supply line (pump droop plus line loss) of resistance R_s, so both spools integrate cycle k
/// with P_s,k = P_s - R_s (|Q_0| + |Q_1|), Q_i the pilot-stage flow of Eq. 3 of spool i at
/// the start of cycle k at the nominal P_s (explicit: one cycle behind, no algebraic loop),
/// floored at the return pressure.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupplyCoupling {
    /// R_s, Pa per m^3/s; 0 (the default): off, every spool sees the constant P_s.
    pub resistance_pa_s_m3: f64,
}

impl SupplyCoupling {
    /// Whether the supply is coupled at all.
    pub fn is_on(&self) -> bool {
        self.resistance_pa_s_m3 > 0.0
    }
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            rate_hz: None,
            delay_periods: 1.0,
            // above the core's default hold (10 misses), so that the bench's own policy
            // (hold, then the safe command) acts before the valve's last line of defence
            watchdog_cycles: 50,
            watchdog_timeout_ms: 100,
            status_interval_ms: 100,
            oil_temperature_c: 45.0,
            plant: PlantConfig::default(),
            faults: FaultPlan::default(),
            device: DeviceSection::default(),
            axes: 1,
            supply_coupling: SupplyCoupling::default(),
            pressures_every: 1,
            spools: BTreeMap::new(),
        }
    }
}

/// A configuration that could not be loaded; the message names the file and, for TOML
/// errors, the line and column.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read emulator config {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("emulator config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("emulator config {path}: `{field}` = {value} must be {need}")]
    Invalid {
        path: PathBuf,
        field: &'static str,
        value: f64,
        need: &'static str,
    },
    #[error("emulator config {path}: {source}")]
    Timing {
        path: PathBuf,
        #[source]
        source: TimingError,
    },
    #[error("emulator config {path}: {source}")]
    Faults {
        path: PathBuf,
        #[source]
        source: FaultPlanError,
    },
    #[error("emulator config {path}: `{field}` does not apply to the {profile} profile: {why}")]
    Profile {
        path: PathBuf,
        field: &'static str,
        profile: Profile,
        why: &'static str,
    },
    #[error("emulator config {path}: `{field}`: {problem}")]
    Spool {
        path: PathBuf,
        field: String,
        problem: String,
    },
    #[error("emulator config {path}: plant: {source}")]
    Plant {
        path: PathBuf,
        #[source]
        source: PlantError,
    },
}

impl EmulatorConfig {
    /// Reads and validates `path`; a relative `[device] eds` is taken relative to the file's
    /// directory.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let cfg = Self::read(path)?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// As [`Self::load`] without the validation, for a caller that overrides fields (the
    /// command line's `--axes`, `--faults`) and validates the result.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        let mut cfg: Self = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        if let (Some(eds), Some(dir)) = (&cfg.device.eds, path.parent()) {
            if eds.is_relative() {
                cfg.device.eds = Some(dir.join(eds));
            }
        }
        Ok(cfg)
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        // toml's message carries "at line L, column C" and the offending snippet
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Checks what serde cannot: ranges, and that the plant can be built.
    pub fn validate(&self, origin: &Path) -> Result<(), ConfigError> {
        let bad = |field, value, need| ConfigError::Invalid {
            path: origin.to_owned(),
            field,
            value,
            need,
        };
        self.timing().map_err(|source| ConfigError::Timing {
            path: origin.to_owned(),
            source,
        })?;
        if !(self.delay_periods.is_finite() && (0.0..=1.0).contains(&self.delay_periods)) {
            return Err(bad("delay_periods", self.delay_periods, "within [0, 1]"));
        }
        if self.watchdog_cycles == 0 {
            return Err(bad("watchdog_cycles", 0.0, ">= 1"));
        }
        if self.watchdog_timeout_ms == 0 {
            return Err(bad("watchdog_timeout_ms", 0.0, ">= 1"));
        }
        if self.status_interval_ms == 0 {
            return Err(bad("status_interval_ms", 0.0, ">= 1"));
        }
        if !(self.oil_temperature_c.is_finite()
            && (-40.0..=150.0).contains(&self.oil_temperature_c))
        {
            return Err(bad(
                "oil_temperature_c",
                self.oil_temperature_c,
                "within [-40, 150] (the bus range)",
            ));
        }
        if !(1..=MAX_EMULATOR_AXES).contains(&self.axes) {
            return Err(bad(
                "axes",
                self.axes as f64,
                "1 or 2 (the spools our frames carry)",
            ));
        }
        let last_slot = self.axes.saturating_sub(1);
        if self.device.profile == Profile::Cia408
            && last_slot > 0
            && can_protocol::profile::axis_node_id(self.device.node_id, last_slot).is_none()
        {
            let last_node = usize::from(self.device.node_id) + last_slot;
            // a valve per spool, at node_id + slot (`canopen_bus`)
            return Err(ConfigError::Spool {
                path: origin.to_owned(),
                field: "device.node_id".into(),
                problem: format!(
                    "{}: spool {last_slot}'s CiA 408 valve would be node {last_node} (node_id + \
                     its slot), beyond 127",
                    self.device.node_id,
                ),
            });
        }
        if self.axes > 1 && self.device.profile.is_canopen() && self.supply_coupling.is_on() {
            return Err(ConfigError::Profile {
                path: origin.to_owned(),
                field: "supply_coupling",
                profile: self.device.profile,
                why: "the CANopen module's spools are not coupled (the shared supply is our \
                      profile's emulator only)",
            });
        }
        if !(1..=MAX_PRESSURES_EVERY).contains(&self.pressures_every) {
            return Err(bad(
                "pressures_every",
                f64::from(self.pressures_every),
                "within 1..=1000 (Syncs per ValvePressures)",
            ));
        }
        if self.pressures_every != 1 && self.device.profile.is_canopen() {
            return Err(ConfigError::Profile {
                path: origin.to_owned(),
                field: "pressures_every",
                profile: self.device.profile,
                why: "ValvePressures is a frame of the spoolbench profile",
            });
        }
        let r = self.supply_coupling.resistance_pa_s_m3;
        if !(r.is_finite() && r >= 0.0) {
            return Err(bad(
                "supply_coupling.resistance_pa_s_m3",
                r,
                "finite and >= 0 (0: off)",
            ));
        }
        if !(1..=127).contains(&self.device.node_id) {
            return Err(bad(
                "device.node_id",
                f64::from(self.device.node_id),
                "a CANopen node id within 1..=127",
            ));
        }
        self.device
            .scaling()
            .validate()
            .map_err(|e| bad(e.field, e.value, e.need))?;
        self.faults
            .validate()
            .map_err(|source| ConfigError::Faults {
                path: origin.to_owned(),
                source,
            })?;
        let misplaced = if self.device.profile.is_canopen() {
            self.faults.spoolbench_only()
        } else {
            self.faults.canopen_only()
        };
        if let Some(field) = misplaced.first() {
            return Err(ConfigError::Profile {
                path: origin.to_owned(),
                field,
                profile: self.device.profile,
                why: if self.device.profile.is_canopen() {
                    "it acts on our own frames (E2E counters, ValveFeedback) only"
                } else {
                    "it acts on a CANopen device only (device.profile = \"cia408\" or \"cia401\")"
                },
            });
        }
        if self.faults.status_fault.is_some() && self.device.profile != Profile::Cia408 {
            return Err(ConfigError::Profile {
                path: origin.to_owned(),
                field: "faults.status_fault",
                profile: self.device.profile,
                why: "only a CiA 408 valve has a status word (device.profile = \"cia408\")",
            });
        }
        ValvePlant::new(self.plant).map_err(|source| ConfigError::Plant {
            path: origin.to_owned(),
            source,
        })?;
        self.validate_spools(origin)?;
        self.faults
            .validate_axes(self.axes)
            .map_err(|source| ConfigError::Faults {
                path: origin.to_owned(),
                source,
            })?;
        Ok(())
    }

    /// `[spools.*]`: keys are slots of the valve's spools, each spool's plant can be built,
    /// and a shared supply is one pressure.
    fn validate_spools(&self, origin: &Path) -> Result<(), ConfigError> {
        let bad = |field: String, problem: String| ConfigError::Spool {
            path: origin.to_owned(),
            field,
            problem,
        };
        for key in self.spools.keys() {
            let ok = key
                .parse::<usize>()
                .is_ok_and(|i| i < self.axes && *key == i.to_string());
            if !ok {
                return Err(bad(
                    format!("spools.{key}"),
                    format!(
                        "not a spool of this valve: its slots are 0..{} (`axes` = {})",
                        self.axes, self.axes
                    ),
                ));
            }
        }
        for axis in 0..self.axes {
            let field = || format!("spools.{axis}.params");
            let plant = self.spool_plant(axis);
            ValvePlant::new(plant).map_err(|e| bad(field(), e.to_string()))?;
            let p_s = plant.params.supply_pa;
            if self.supply_coupling.is_on() && p_s != self.plant.params.supply_pa {
                return Err(bad(
                    format!("{}.supply_pa", field()),
                    format!(
                        "{p_s} Pa, but a shared supply ([supply_coupling]) is one pressure: \
                         plant.params.supply_pa = {} Pa",
                        self.plant.params.supply_pa
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Spool `axis`'s true plant: `plant` with the spool's own parameters, if it has any.
    pub fn spool_plant(&self, axis: usize) -> PlantConfig {
        let own = self.spools.get(&axis.to_string()).and_then(|s| s.params);
        PlantConfig {
            params: own.unwrap_or(self.plant.params),
            ..self.plant
        }
    }

    /// Each spool's true parameters, axis 0 first (what a run logs per axis).
    pub fn spool_params(&self) -> Vec<ValveParams> {
        (0..self.axes.clamp(1, MAX_EMULATOR_AXES))
            .map(|i| self.spool_plant(i).params)
            .collect()
    }

    /// The fixed rate's timing, if the valve has one (checked against the bench's one range of
    /// rates).
    pub fn timing(&self) -> Result<Option<RunTiming>, TimingError> {
        self.rate_hz
            .map(|r| RunTiming::for_field("rate_hz", r))
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_is_the_defaults() {
        let text = include_str!("../../plant.example.toml");
        let cfg = EmulatorConfig::parse(text, Path::new("plant.example.toml")).unwrap();
        assert_eq!(cfg, EmulatorConfig::default());
    }

    #[test]
    fn empty_file_gives_the_defaults() {
        let cfg = EmulatorConfig::parse("", Path::new("plant.toml")).unwrap();
        assert_eq!(cfg, EmulatorConfig::default());
    }

    #[test]
    fn unknown_field_is_named_with_file_and_line() {
        let text = "rate_hz = 2000.0\n\n[plant]\nmax_step_s = 5e-6\nbogus = 1\n";
        let err = EmulatorConfig::parse(text, Path::new("bench/plant.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("bench/plant.toml"), "{err}");
        assert!(err.contains("line 5"), "{err}");
        assert!(err.contains("bogus"), "{err}");
    }

    #[test]
    fn nested_plant_fields_parse_and_ranges_are_checked() {
        let text = "delay_periods = 0.5\n[plant]\ninitial_position_m = 1e-3\n[plant.noise]\nstd_m = 1e-7\nseed = 7\n";
        let cfg = EmulatorConfig::parse(text, Path::new("p.toml")).unwrap();
        assert_eq!(cfg.delay_periods, 0.5);
        assert_eq!(cfg.plant.initial_position_m, 1e-3);
        assert_eq!(cfg.plant.noise.seed, 7);
        let err = EmulatorConfig::parse("delay_periods = 2.0", Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("delay_periods"), "{err}");
        let err = EmulatorConfig::parse("[plant]\nmax_step_s = -1.0", Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("max_step_s"), "{err}");
    }

    #[test]
    fn pressures_every_is_checked_and_ours_only() {
        let cfg = EmulatorConfig::parse("pressures_every = 2", Path::new("p.toml")).unwrap();
        assert_eq!(cfg.pressures_every, 2);
        assert_eq!(EmulatorConfig::default().pressures_every, 1);
        for text in [
            "pressures_every = 0".to_owned(),
            format!("pressures_every = {}", MAX_PRESSURES_EVERY + 1),
            "pressures_every = 2\n[device]\nprofile = \"cia408\"".to_owned(),
        ] {
            let err = EmulatorConfig::parse(&text, Path::new("p.toml"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("`pressures_every`"), "{text}: {err}");
        }
        let err = EmulatorConfig::parse("pressures_every = 0", Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(&format!("1..={MAX_PRESSURES_EVERY}")), "{err}");
    }

    #[test]
    fn unmodelled_effects_parse_and_bad_ones_are_named() {
        let text = "[plant.unmodelled.pilot_stage]\nnatural_freq_hz = 100.0\ndamping_ratio = 0.7\n\
                    [plant.unmodelled.friction]\nforce_n = 10.0\n";
        let cfg = EmulatorConfig::parse(text, Path::new("p.toml")).unwrap();
        let um = cfg.plant.unmodelled;
        assert_eq!(um.pilot_stage.map(|p| p.natural_freq_hz), Some(100.0));
        assert_eq!(um.friction.map(|f| f.force_n), Some(10.0));
        assert!(um.dead_band.is_none() && um.lvdt_filter.is_none());
        let err = EmulatorConfig::parse(
            "[plant.unmodelled.lvdt_filter]\ncutoff_hz = 500.0\norder = 4\n",
            Path::new("p.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("lvdt_filter.order"), "{err}");
    }
}
