//! The offline closed-loop simulation: one controller against the true plant, cycle by cycle,
//! with the bench's timing model and its bus quantisation, scored by the run metrics.
//!
//! Cycle k (t_k = k T from the integer k):
//! 1. y_k = the plant's LVDT reading at t_k (noise, then the device profile's quantisation:
//!    [`DeviceProfile::quantise_position`], 0.1 um for our frames, the INT16 actual value of a
//!    CiA 408 valve, the 16-bit analog input of a CiA 401 module);
//! 2. r_k = the reference at t_k; u_k = controller.step(y_k, r_k), saturated and quantised by
//!    the controller's actuator ([`profile_actuator`]: the profile's pilot range and step, the
//!    PilotCommand signal's for our frames);
//! 3. the metrics take (t_k, r_k, y_k) and, for a controller with an observer, its estimate of
//!    the lumped disturbance D against the true D(t_k) (Eq. 8 with the *nominal* parameters on
//!    the true state, the pilot acting just before t_k, and P_Ld of Eq. 6 from r_k);
//! 4. the plant integrates [t_k, t_{k+1}) with u_{k-1} until t_k + delay and u_k after it.
//!
//! A run stops early, unstable, when the controller returns a non-finite command or the spool
//! is more than [`DIVERGED_POSITION_M`] from the reference (it has left the valve).
//!
//! With a [`loss::LossModel`] ([`Simulation::with_loss`]) a cycle may lose its sample (step 2 is
//! then `Controller::step_missed`, or the last command held) or be skipped (no step, the last
//! command goes on acting); step 3 still scores the plant's reading at t_k, which the simulation
//! knows even when the controller did not see it. Without one, every cycle is as above.

pub mod axes;
pub mod characterise;
pub mod loss;
pub mod paper;
pub mod parallel;
pub mod replay;

use analysis::{Metrics, MetricsAccumulator, DEFAULT_TRANSIENT_S};
use can_protocol::profile::DeviceProfile;
use can_protocol::scale::PILOT_LSB_V;
use can_protocol::PilotCommand;
use controllers::{Actuator, AnyController, Controller, ControllerKind};
use loss::{CycleEvent, LossConfig, LossModel};
use reference::{
    BadCornerWidth, Case, Limits, StimulusError, StimulusSpec, Trajectory, TrajectoryError,
    DEFAULT_CORNER_WIDTH_S,
};
use serde::{Deserialize, Serialize};
use timing::{RunTiming, TimingError};
use valve_model::{
    Disturbance, PlantConfig, PlantError, SensorNoise, Unmodelled, ValveParams, ValvePlant,
    DEFAULT_MAX_STEP_S,
};

/// The pilot command path as the bus carries it (`PilotCommand.PilotVoltage`: +-10 V in 10 uV
/// steps), what the simulated controller drives, as the bench's daemon describes it to the core.
/// (Constants of the DBC, checked to make a valid [`Actuator`] by the tests.)
pub fn bus_actuator() -> Actuator {
    Actuator {
        limit_v: PilotCommand::PILOT_MAX_V,
        resolution_v: PILOT_LSB_V,
    }
}

/// The pilot command path of a device profile, what the simulated controller drives (the range
/// and step of [`DeviceProfile::pilot`], the numbers the plant emulator converts with); for the
/// spoolbench profile the same as [`bus_actuator`].
pub fn profile_actuator(device: &DeviceProfile) -> Result<Actuator, SimError> {
    device
        .validate()
        .map_err(|e| SimError::Device(e.to_string()))?;
    Actuator::new(device.pilot_limit_v(), device.pilot_step_v())
        .map_err(|e| SimError::Device(e.to_string()))
}

/// Distance from the reference beyond which a run is declared diverged and stopped, m (the
/// main spool's stroke is a few mm; 0.1 m is far outside any valve body).
pub const DIVERGED_POSITION_M: f64 = 0.1;

/// One simulated run, loadable from TOML (every field optional, defaults: the paper's setup
/// at 10 kHz without delay).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The paper's test case (1-4): reference trajectory (unless `stimulus` is given).
    pub case: Case,
    /// A characterisation stimulus (`[stimulus]`, `kind = "step"` ...: `reference::stimulus`)
    /// as the reference instead of the case; checked against the nominal valve's stroke and
    /// the rate.
    pub stimulus: Option<StimulusSpec>,
    /// The controller ("C1", "C2", "C3" or a variant's name such as "C1-pred"), built with the
    /// nominal params. Written as the name tables and JSON rows print.
    #[serde(with = "kind_as_name")]
    pub controller: ControllerKind,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Actuation delay, in control periods, within [0, 1] (0: the paper's idealisation).
    pub delay_periods: f64,
    /// Simulated time, s; `None`: the case's default ([`Case::default_duration_s`]).
    pub duration_s: Option<f64>,
    /// Width of the windows that round the corners of cases 2 and 4, s.
    pub corner_width_s: f64,
    /// Start-up window excluded from the metrics, s.
    pub transient_s: f64,
    /// Largest RK4 step of the plant, s.
    pub plant_step_s: f64,
    /// The valve the plant integrates.
    pub true_params: ValveParams,
    /// The valve the controller is designed for (Table 2 unless a mismatch is studied).
    pub nominal_params: ValveParams,
    pub disturbance: Disturbance,
    /// Spool position at t = 0 (at rest in static equilibrium), m; the reference starts at 0.
    pub initial_offset_m: f64,
    pub sensor_noise: SensorNoise,
    /// What Eq. 1-3 leave out, in the true plant (`[unmodelled]`: `valve_model::unmodelled`);
    /// all off by default, and then not written out.
    #[serde(skip_serializing_if = "Unmodelled::is_off")]
    pub unmodelled: Unmodelled,
    /// The device profile whose quantisation the loop sees (`[device]`: spoolbench by default;
    /// `profile = "cia408"` with `[device.cia408]`, `"cia401"` with `[device.cia401]`).
    pub device: DeviceProfile,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            case: Case::One,
            stimulus: None,
            controller: ControllerKind::C1,
            rate_hz: 10_000.0,
            delay_periods: 0.0,
            duration_s: None,
            corner_width_s: DEFAULT_CORNER_WIDTH_S,
            transient_s: DEFAULT_TRANSIENT_S,
            plant_step_s: DEFAULT_MAX_STEP_S,
            true_params: ValveParams::TABLE_2,
            nominal_params: ValveParams::TABLE_2,
            disturbance: Disturbance::PAPER,
            initial_offset_m: 0.0,
            sensor_noise: SensorNoise::default(),
            unmodelled: Unmodelled::OFF,
            device: DeviceProfile::default(),
        }
    }
}

impl SimConfig {
    /// The paper's setup for one case.
    pub fn paper(case: Case) -> Self {
        Self {
            case,
            ..Self::default()
        }
    }

    /// `duration_s`, else the stimulus's length, else the case's default (a stimulus that
    /// cannot be built counts 0 s: `validate` says why).
    pub fn duration_s(&self) -> f64 {
        self.duration_s.unwrap_or_else(|| match &self.stimulus {
            Some(spec) => spec
                .build(&self.stimulus_limits())
                .map_or(0.0, |s| s.duration_s()),
            None => self.case.default_duration_s(),
        })
    }

    /// What a stimulus must keep within: the nominal valve's stroke (what the bench is told
    /// the valve is) and the rate.
    pub fn stimulus_limits(&self) -> Limits {
        Limits {
            stroke_m: self.nominal_params.stroke_m,
            rate_hz: self.rate_hz,
        }
    }

    /// The reference of the run: the stimulus, else the case with its rounded corners.
    pub fn trajectory(&self) -> Result<Trajectory, SimError> {
        Trajectory::new(
            self.case,
            self.corner_width_s,
            self.stimulus.as_ref(),
            &self.stimulus_limits(),
        )
        .map_err(|e| match e {
            TrajectoryError::Case(e) => SimError::Reference(e),
            TrajectoryError::Stimulus(e) => SimError::Stimulus(e),
        })
    }

    /// The run's timing at `rate_hz` (the bench's one range of rates).
    pub fn timing(&self) -> Result<RunTiming, SimError> {
        Ok(RunTiming::new(self.rate_hz)?)
    }

    /// Number of control cycles the run has, as the core counts them (0 for a rate out of
    /// range: `validate` refuses it).
    pub fn cycles(&self) -> u64 {
        self.timing()
            .map_or(0, |t| t.cycles_unchecked(self.duration_s()))
    }

    /// The configured controller, designed for the nominal params, rate and delay, driving the
    /// device profile's command path ([`profile_actuator`]).
    pub fn build_controller(&self) -> Result<AnyController, SimError> {
        let run = self.timing()?;
        controllers::build(
            self.controller,
            &self.nominal_params,
            &profile_actuator(&self.device)?,
            &run,
            self.delay_periods,
        )
        .map_err(|e| SimError::Controller(e.to_string()))
    }

    /// Checks what the plant and reference do not check themselves.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field, value, need| Err(SimError::Config { field, value, need });
        self.timing()?;
        self.nominal_params
            .validate()
            .map_err(|e| SimError::NominalParams(e.to_string()))?;
        if self.stimulus.is_some() {
            self.trajectory()?;
        }
        if !(self.delay_periods.is_finite() && (0.0..=1.0).contains(&self.delay_periods)) {
            return bad("delay_periods", self.delay_periods, "within [0, 1]");
        }
        let d = self.duration_s();
        if !(d.is_finite() && d > 0.0 && d * self.rate_hz < 1e10) {
            return bad("duration_s", d, "finite, > 0 and < 1e10 cycles");
        }
        if !(self.transient_s.is_finite() && self.transient_s >= 0.0) {
            return bad("transient_s", self.transient_s, "finite and >= 0");
        }
        if !(self.plant_step_s.is_finite() && self.plant_step_s > 0.0) {
            return bad("plant_step_s", self.plant_step_s, "finite and > 0");
        }
        if !self.initial_offset_m.is_finite() {
            return bad("initial_offset_m", self.initial_offset_m, "finite");
        }
        self.unmodelled
            .validate(&self.true_params)
            .map_err(|e| SimError::Plant(e.into()))?;
        profile_actuator(&self.device)?;
        Ok(())
    }
}

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("sim config: `{field}` = {value} must be {need}")]
    Config {
        field: &'static str,
        value: f64,
        need: &'static str,
    },
    #[error("sim config, {0}")]
    Timing(#[from] TimingError),
    #[error("sim config, true_params/plant: {0}")]
    Plant(#[from] PlantError),
    #[error("sim config, corner_width_s: {0}")]
    Reference(#[from] BadCornerWidth),
    #[error("sim config, {0}")]
    Stimulus(#[from] StimulusError),
    #[error("sim config, nominal_params: {0}")]
    NominalParams(String),
    #[error("sim config: cannot build the controller: {0}")]
    Controller(String),
    #[error("sim config, device profile: {0}")]
    Device(String),
}

/// One cycle as recorded for plots.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceSample {
    pub t_s: f64,
    pub ref_position_m: f64,
    /// The position the controller saw.
    pub position_m: f64,
    /// The command computed in this cycle, as sent on the bus.
    pub pilot_v: f64,
    /// D(t_k) of Eq. 8 as the plant really has it, m/s^3.
    pub dist_true_m_s3: f64,
    /// The controller's estimate of D (NaN without an observer), m/s^3.
    pub dist_est_m_s3: f64,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOutcome {
    pub controller: &'static str,
    pub metrics: Metrics,
    /// Cycles simulated (fewer than planned when the run diverged).
    pub cycles_run: u64,
    /// Why the run stopped early, if it did.
    pub diverged: Option<String>,
    /// Every `trace_every`-th cycle, when a trace was requested.
    pub trace: Vec<TraceSample>,
    /// Cycles that ran without their sample, and grid points skipped (loss model only).
    pub lost_cycles: u64,
    pub skipped_cycles: u64,
    /// When the loop commanded the safe state after too many misses in a row (the run ends
    /// there: the valve latches it).
    pub safe_state_at_s: Option<f64>,
}

/// A closed loop in progress; drive it with [`Simulation::run_cycles`] (e.g. to report
/// progress) or [`Simulation::run`].
pub struct Simulation<C: Controller> {
    controller: C,
    plant: ValvePlant,
    reference: Trajectory,
    nominal: ValveParams,
    device: DeviceProfile,
    metrics: MetricsAccumulator,
    timing: RunTiming,
    delay_s: f64,
    cycles: u64,
    k: u64,
    u_prev_v: f64,
    diverged: Option<String>,
    trace_every: u64,
    trace: Vec<TraceSample>,
    loss: Option<LossModel>,
    consecutive_misses: u32,
    lost_cycles: u64,
    skipped_cycles: u64,
    safe_state_at_s: Option<f64>,
}

impl<C: Controller> Simulation<C> {
    /// A run of `cfg` with a controller built for it (same nominal params, rate and delay).
    /// `trace_every`: record every n-th cycle (0: no trace); the trace is preallocated.
    pub fn new(cfg: &SimConfig, mut controller: C, trace_every: u64) -> Result<Self, SimError> {
        cfg.validate()?;
        let reference = cfg.trajectory()?;
        let plant = ValvePlant::new(PlantConfig {
            params: cfg.true_params,
            disturbance: cfg.disturbance,
            max_step_s: cfg.plant_step_s,
            noise: cfg.sensor_noise,
            initial_position_m: cfg.initial_offset_m,
            unmodelled: cfg.unmodelled,
        })?;
        controller.reset();
        let timing = cfg.timing()?;
        let duration_s = cfg
            .duration_s
            .unwrap_or_else(|| reference.default_duration_s());
        let cycles = timing.cycles_unchecked(duration_s);
        let trace = match cycles.checked_div(trace_every) {
            Some(n) => Vec::with_capacity(n as usize + 1),
            None => Vec::new(),
        };
        let period_s = timing.period_s();
        Ok(Self {
            controller,
            plant,
            reference,
            nominal: cfg.nominal_params,
            device: cfg.device,
            metrics: MetricsAccumulator::new(cfg.transient_s),
            timing,
            delay_s: (cfg.delay_periods * period_s).min(period_s),
            cycles,
            k: 0,
            u_prev_v: 0.0,
            diverged: None,
            trace_every,
            trace,
            loss: None,
            consecutive_misses: 0,
            lost_cycles: 0,
            skipped_cycles: 0,
            safe_state_at_s: None,
        })
    }

    /// The same run with lost samples and skipped cycles drawn by `loss` (see [`loss`]).
    pub fn with_loss(mut self, loss: LossConfig) -> Result<Self, SimError> {
        loss.validate()?;
        self.loss = Some(LossModel::new(loss, self.timing.period_s()));
        Ok(self)
    }

    pub fn cycles_total(&self) -> u64 {
        self.cycles
    }

    pub fn cycles_done(&self) -> u64 {
        self.k
    }

    pub fn is_done(&self) -> bool {
        self.k >= self.cycles || self.diverged.is_some() || self.safe_state_at_s.is_some()
    }

    pub fn plant(&self) -> &ValvePlant {
        &self.plant
    }

    /// The reference the run follows.
    pub fn trajectory(&self) -> &Trajectory {
        &self.reference
    }

    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// Runs up to `n` more cycles; returns how many ran. Allocates nothing (the trace was
    /// preallocated).
    pub fn run_cycles(&mut self, n: u64) -> u64 {
        let mut ran = 0;
        while ran < n && !self.is_done() {
            self.cycle();
            ran += 1;
        }
        ran
    }

    /// Runs to the end and scores the run.
    pub fn run(mut self) -> SimOutcome {
        self.run_cycles(u64::MAX);
        self.finish()
    }

    pub fn finish(self) -> SimOutcome {
        SimOutcome {
            controller: self.controller.name(),
            metrics: self.metrics.finish(),
            cycles_run: self.k,
            diverged: self.diverged,
            trace: self.trace,
            lost_cycles: self.lost_cycles,
            skipped_cycles: self.skipped_cycles,
            safe_state_at_s: self.safe_state_at_s,
        }
    }

    fn cycle(&mut self) {
        let t_k = self.timing.t_s(self.k);
        // the LVDT's reading as the device carries it, as the emulator sends it
        let y_k = self.device.quantise_position(self.plant.lvdt_position_m());
        let r_k = self.reference.sample(t_k);
        let event = match &mut self.loss {
            None => CycleEvent::Fresh,
            Some(l) => l.next_event(),
        };
        let u_k = match event {
            CycleEvent::Fresh => {
                self.consecutive_misses = 0;
                self.controller.step(y_k, &r_k)
            }
            CycleEvent::Lost => {
                self.lost_cycles += 1;
                self.consecutive_misses += 1;
                let max = self
                    .loss
                    .as_ref()
                    .map_or(u32::MAX, |l| l.config().max_misses);
                if self.consecutive_misses >= max {
                    self.safe_state_at_s = Some(t_k);
                    self.metrics.push(t_k, r_k.position_m, y_k, None);
                    self.k += 1;
                    return;
                }
                self.controller.step_missed(&r_k).unwrap_or(self.u_prev_v)
            }
            CycleEvent::Skipped => {
                self.skipped_cycles += 1;
                self.controller.skip_cycle();
                self.u_prev_v
            }
        };
        let est = self.controller.estimates().dist_m_s3;
        let p_ld =
            self.nominal
                .expected_load_pressure_pa(r_k.position_m, r_k.vel_m_s, r_k.acc_m_s2);
        let d_true = self.plant.lumped_disturbance_m_s3(t_k, &self.nominal, p_ld);
        let dist = (!est.is_nan()).then_some((d_true, est));
        self.metrics.push(t_k, r_k.position_m, y_k, dist);
        if self.k.checked_rem(self.trace_every) == Some(0) {
            self.trace.push(TraceSample {
                t_s: t_k,
                ref_position_m: r_k.position_m,
                position_m: y_k,
                pilot_v: u_k,
                dist_true_m_s3: d_true,
                dist_est_m_s3: est,
            });
        }
        if !u_k.is_finite() {
            self.diverge(
                t_k,
                format!("controller returned a non-finite command at t = {t_k} s"),
            );
            return;
        }
        if (y_k - r_k.position_m).abs() > DIVERGED_POSITION_M {
            self.diverge(
                t_k,
                format!(
                    "spool {y_k} m is > {DIVERGED_POSITION_M} m from the reference at t = {t_k} s"
                ),
            );
            return;
        }
        if let Err(e) = self.plant.advance_cycle(
            t_k,
            self.timing.period_s(),
            self.delay_s,
            self.u_prev_v,
            u_k,
        ) {
            self.diverge(t_k, e.to_string());
            return;
        }
        self.u_prev_v = u_k;
        self.k += 1;
    }

    fn diverge(&mut self, t_k: f64, why: String) {
        // A non-finite sample marks the run unstable in the metrics.
        self.metrics.push(t_k, 0.0, f64::NAN, None);
        self.diverged = Some(why);
        self.k += 1;
    }
}

/// Runs `cfg` with its configured controller to the end; `trace_every` as in
/// [`Simulation::new`].
pub fn run(cfg: &SimConfig, trace_every: u64) -> Result<SimOutcome, SimError> {
    Ok(Simulation::new(cfg, cfg.build_controller()?, trace_every)?.run())
}

mod kind_as_name {
    use controllers::ControllerKind;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(k: &ControllerKind, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(k.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ControllerKind, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests;
