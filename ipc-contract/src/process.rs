//! The `spoolbench-core` process contract: its command line (typed, so the daemon that starts it
//! per run cannot get a flag wrong), the controller it builds from it, and its JSON exit summary.

use controllers::{Actuator, AnyController, ControllerGains, ControllerKind};
use reference::{Case, Limits, StimulusSpec, Trajectory};
use rt_setup::RtReport;
use timing::RunTiming;
use valve_model::ValveParams;

use crate::axes::check_axis_count;
use crate::axis_args::AxisArgs;
use crate::stats::LatencySummary;

/// The command line of `spoolbench-core`.
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(
    name = "spoolbench-core",
    version,
    about = "The spoolbench hard-periodic core: one controller per axis, one run"
)]
pub struct CoreArgs {
    /// Bench id (names the iceoryx2 services: spoolbench/<bench>/...).
    #[arg(long)]
    pub bench: String,
    /// Control rate in Hz.
    #[arg(long = "rate", default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// Controller (C1, C2, C3 or any other `ControllerKind` name).
    #[arg(long, default_value = "C1")]
    pub controller: ControllerKind,
    /// Axes (main spools) the run closes loops on, 1..=`MAX_AXES`, all in the same cycle, each
    /// with its own controller instance: axis 0 from `--controller`/`--case`/`--stimulus`/
    /// `--params`, axis k >= 1 from the k-th `--axis-spec` (or, without one, as axis 0).
    #[arg(long, default_value_t = 1)]
    pub axes: usize,
    /// Axis k >= 1's controller, reference and nominal valve: an `AxisArgs` in JSON, e.g.
    /// `{"controller":"C1","case":1}` (repeated, in axis order).
    #[arg(long = "axis-spec", value_parser = crate::axis_args::parse_axis_args)]
    pub axis_specs: Vec<AxisArgs>,
    /// The nominal valve axis 0's controller is designed for, `ValveParams` in JSON (default:
    /// Table 2).
    #[arg(long, value_parser = crate::axis_args::parse_params)]
    pub params: Option<ValveParams>,
    /// Reference case 1-4.
    #[arg(long, default_value = "3")]
    pub case: Case,
    /// A characterisation stimulus as the reference instead of the case: a `StimulusSpec` in
    /// JSON, e.g. `{"kind":"step","amplitude_m":3e-4}` (a CSV trajectory's file is read by the
    /// core: it runs on the daemon's host).
    #[arg(long, value_parser = parse_stimulus)]
    pub stimulus: Option<StimulusSpec>,
    /// Run length in seconds (default: the case's default duration, or the stimulus's).
    #[arg(long = "duration")]
    pub duration_s: Option<f64>,
    /// Actuation delay in periods (0..=1) the controller is discretised for.
    #[arg(long = "delay", default_value_t = 1.0)]
    pub delay_periods: f64,
    /// Largest |pilot voltage| the command path carries, V (the daemon passes the bus's range;
    /// the default is the PilotCommand signal's +-10 V).
    #[arg(long = "pilot-limit-v", default_value_t = 10.0)]
    pub pilot_limit_v: f64,
    /// The command path's pilot step, V (the daemon passes the bus's resolution; the default is
    /// the PilotCommand signal's 10 uV).
    #[arg(long = "pilot-lsb-v", default_value_t = 1e-5)]
    pub pilot_lsb_v: f64,
    /// SCHED_FIFO priority 1-99; 0 keeps SCHED_OTHER.
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Pin the core thread to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Feedback deadline as a fraction of the period, in (0, 1).
    #[arg(long, default_value_t = 0.8)]
    pub feedback_deadline: f64,
    /// Consecutive feedback misses before the safe command.
    #[arg(long, default_value_t = 10)]
    pub max_misses: u32,
    /// Poll for Feedback(k) this many microseconds after CycleStart before blocking (0: block
    /// at once). The bench TOML's `[hot_path] core_spin_us`.
    #[arg(long = "spin-us", default_value_t = 0)]
    pub spin_us: u32,
    /// Publish a CoreStats sample every this many cycles (0: only at the end).
    #[arg(long, default_value_t = 1000)]
    pub stats_every: u64,
    /// Do not call mlockall (nor keep the heap).
    #[arg(long)]
    pub no_mlock: bool,
    /// Delay between opening the ports and cycle 0, in milliseconds.
    #[arg(long, default_value_t = 100)]
    pub start_lead_ms: u64,
    /// Run id carried by every sample (default: derived from pid and clock).
    #[arg(long)]
    pub run_id: Option<u64>,
}

impl CoreArgs {
    /// The defaults of every optional flag, for a bench.
    pub fn new(bench: &str) -> Self {
        <Self as clap::Parser>::parse_from(["spoolbench-core", "--bench", bench])
    }

    /// The argument list (without the program name) that parses back to `self`.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec![
            "--bench".into(),
            self.bench.clone(),
            "--rate".into(),
            self.rate_hz.to_string(),
            "--controller".into(),
            self.controller.to_string(),
            "--axes".into(),
            self.axes.to_string(),
            "--case".into(),
            self.case.to_string(),
            "--delay".into(),
            self.delay_periods.to_string(),
            "--pilot-limit-v".into(),
            self.pilot_limit_v.to_string(),
            "--pilot-lsb-v".into(),
            self.pilot_lsb_v.to_string(),
            "--priority".into(),
            self.priority.to_string(),
            "--feedback-deadline".into(),
            self.feedback_deadline.to_string(),
            "--max-misses".into(),
            self.max_misses.to_string(),
            "--spin-us".into(),
            self.spin_us.to_string(),
            "--stats-every".into(),
            self.stats_every.to_string(),
            "--start-lead-ms".into(),
            self.start_lead_ms.to_string(),
        ];
        if let Some(d) = self.duration_s {
            a.extend(["--duration".into(), d.to_string()]);
        }
        if let Some(s) = &self.stimulus {
            // a spec of plain fields always serialises (a non-finite number becomes null, which
            // the core then refuses by name)
            a.extend([
                "--stimulus".into(),
                serde_json::to_string(s).unwrap_or_default(),
            ]);
        }
        for spec in &self.axis_specs {
            a.extend([
                "--axis-spec".into(),
                serde_json::to_string(spec).unwrap_or_default(),
            ]);
        }
        if let Some(p) = &self.params {
            a.extend([
                "--params".into(),
                serde_json::to_string(p).unwrap_or_default(),
            ]);
        }
        if let Some(c) = self.cpu {
            a.extend(["--cpu".into(), c.to_string()]);
        }
        if let Some(r) = self.run_id {
            a.extend(["--run-id".into(), r.to_string()]);
        }
        if self.no_mlock {
            a.push("--no-mlock".into());
        }
        a
    }
}

impl CoreArgs {
    /// The run's timing; an error names `--rate`.
    pub fn run_timing(&self) -> Result<RunTiming, String> {
        RunTiming::for_field("--rate", self.rate_hz).map_err(|e| e.to_string())
    }

    /// The run length: `--duration`, or the case's (the stimulus's) default; 0 for a stimulus
    /// that cannot be built (`trajectory` says why).
    pub fn duration_s(&self) -> f64 {
        self.duration_s
            .unwrap_or_else(|| self.trajectory().map_or(0.0, |t| t.default_duration_s()))
    }

    /// The reference axis 0 follows: `--stimulus` if given (checked against the nominal
    /// valve's stroke and `--rate`), else `--case`; the error names the flag.
    pub fn trajectory(&self) -> Result<Trajectory, String> {
        self.axis_trajectory(0)
    }

    /// Axis `i`'s controller, reference and nominal valve (axis 0: the plain flags; an axis
    /// without its `--axis-spec`: as axis 0).
    pub fn axis(&self, i: usize) -> AxisArgs {
        match i.checked_sub(1).and_then(|k| self.axis_specs.get(k)) {
            Some(spec) => spec.clone(),
            None => AxisArgs {
                controller: self.controller,
                case: self.case,
                stimulus: self.stimulus.clone(),
                params: self.params,
            },
        }
    }

    /// Axis `i`'s reference (its stimulus checked against its nominal valve's stroke and
    /// `--rate`); the error names the flag.
    pub fn axis_trajectory(&self, i: usize) -> Result<Trajectory, String> {
        let a = self.axis(i);
        let limits = Limits {
            stroke_m: a.nominal_params().stroke_m,
            rate_hz: self.rate_hz,
        };
        Trajectory::new(
            a.case,
            reference::DEFAULT_CORNER_WIDTH_S,
            a.stimulus.as_ref(),
            &limits,
        )
        .map_err(|e| match i {
            0 => format!("--stimulus: {e}"),
            _ => format!("--axis-spec (axis {i}): stimulus: {e}"),
        })
    }

    /// Axis `i`'s controller design: axis 0's (`run_plan().design`) with this axis's
    /// controller and nominal valve.
    pub fn axis_design(&self, i: usize) -> Result<ControllerDesign, String> {
        let a = self.axis(i);
        Ok(ControllerDesign {
            kind: a.controller.name(),
            nominal_params: a.nominal_params(),
            ..self.run_plan()?.design
        })
    }

    /// The run these arguments describe, checked once: its timing (from `--rate`), its cycle
    /// count (from `--duration`) and what its controller is built with. The core builds its
    /// loop and controller from this; the daemon logs the design as the run's controller
    /// parameters.
    pub fn run_plan(&self) -> Result<CoreRun, String> {
        let timing = self.run_timing()?;
        let axes = check_axis_count("--axes", self.axes)?;
        if self.axis_specs.len() >= axes {
            return Err(format!(
                "--axis-spec: {} given for {axes} axes (one per axis after axis 0)",
                self.axis_specs.len()
            ));
        }
        let cycles = timing
            .cycles(self.duration_s())
            .map_err(|e| format!("--duration: {e}"))?;
        let actuator = Actuator::new(self.pilot_limit_v, self.pilot_lsb_v)
            .map_err(|e| format!("--pilot-limit-v/--pilot-lsb-v: {e}"))?;
        let design = ControllerDesign {
            kind: self.controller.name(),
            // the core's controllers are designed for the paper's valve unless told another
            nominal_params: self.params.unwrap_or(ValveParams::TABLE_2),
            // the paper's Table 3: logged with the design, so a replay needs no defaults
            gains: ControllerGains::default(),
            actuator,
            timing,
            delay_periods: self.delay_periods,
        };
        Ok(CoreRun {
            timing,
            cycles,
            axes,
            design,
        })
    }
}

/// What a stimulus of the core must keep within at `rate_hz`: the stroke of the valve its
/// controllers are designed for (Table 2's) and the rate.
pub fn stimulus_limits(rate_hz: f64) -> Limits {
    Limits {
        stroke_m: ValveParams::TABLE_2.stroke_m,
        rate_hz,
    }
}

fn parse_stimulus(text: &str) -> Result<StimulusSpec, String> {
    serde_json::from_str(text).map_err(|e| format!("not a stimulus spec (JSON): {e}"))
}

/// A run of the core, from its arguments ([`CoreArgs::run_plan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreRun {
    pub timing: RunTiming,
    /// Cycles to run: `timing.cycles(duration)`, as the offline simulation counts them.
    pub cycles: u64,
    /// Axes, 1..=`MAX_AXES`, each with its own controller built from `design`.
    pub axes: usize,
    pub design: ControllerDesign,
}

/// A controller as the core builds it: the nominal plant it is designed for, the command path
/// it drives, its timing and delay (serialised into the run log's controller parameters, the
/// timing as `rate_hz`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ControllerDesign {
    pub kind: &'static str,
    pub nominal_params: ValveParams,
    pub gains: ControllerGains,
    pub actuator: Actuator,
    #[serde(rename = "rate_hz", serialize_with = "rate_of")]
    pub timing: RunTiming,
    pub delay_periods: f64,
}

fn rate_of<S: serde::Serializer>(t: &RunTiming, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(t.rate_hz())
}

impl ControllerDesign {
    pub fn build(&self) -> Result<AnyController, String> {
        let kind: ControllerKind = self.kind.parse().map_err(|e| format!("{e}"))?;
        controllers::build_with_gains(
            kind,
            &self.nominal_params,
            &self.gains,
            &self.actuator,
            &self.timing,
            self.delay_periods,
        )
        .map_err(|e| format!("controller {kind}: {e}"))
    }
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StopReason {
    /// `total_cycles` reached.
    Completed,
    /// The stop flag was set (SIGINT/SIGTERM in the core process).
    Stopped,
}

/// A run id unlikely to repeat: process id in the high half, start time in the low half.
pub fn default_run_id() -> u64 {
    ((std::process::id() as u64) << 32) ^ (timing::monotonic_ns() & 0xffff_ffff)
}

fn one_axis() -> usize {
    1
}

/// The JSON object `spoolbench-core` prints on stdout (one line) when a run ends.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CoreSummary {
    pub bench: String,
    pub run_id: u64,
    pub controller: String,
    pub case: u8,
    pub rate_hz: f64,
    /// Axes the run closed loops on (absent in a summary of a core before axes: one).
    #[serde(default = "one_axis")]
    pub axes: usize,
    pub reason: StopReason,
    pub last_cycle: Option<u64>,
    pub cycles_run: u64,
    pub overruns: u64,
    pub skipped_cycles: u64,
    pub missed_feedback: u64,
    pub stale_feedback: u64,
    pub future_feedback: u64,
    pub safe_state_entries: u64,
    pub controller_faults: u64,
    pub ipc_errors: u64,
    /// Feedback taken while polling / after blocking (absent before issue 12: 0).
    #[serde(default)]
    pub feedback_spun: u64,
    #[serde(default)]
    pub feedback_blocked: u64,
    pub wake_latency: Option<LatencySummary>,
    pub exec: Option<LatencySummary>,
    pub feedback_rtt: Option<LatencySummary>,
    pub rt: RtReport,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn to_args_parses_back_to_the_same_arguments() {
        let mut a = CoreArgs::new("b1");
        a.rate_hz = 5000.0;
        a.controller = ControllerKind::C2;
        a.case = Case::Four;
        a.duration_s = Some(2.5);
        a.delay_periods = 0.5;
        a.priority = 0;
        a.cpu = Some(1);
        a.no_mlock = true;
        a.run_id = Some(42);
        a.pilot_limit_v = 5.0;
        a.pilot_lsb_v = 2.5e-4;
        a.spin_us = 150;
        let argv = std::iter::once("spoolbench-core".to_string()).chain(a.to_args());
        assert_eq!(CoreArgs::parse_from(argv), a);
        a.stimulus = Some(StimulusSpec::Step(reference::stimulus::StepSpec::new(
            3e-4, -1e-3,
        )));
        let argv = std::iter::once("spoolbench-core".to_string()).chain(a.to_args());
        assert_eq!(CoreArgs::parse_from(argv), a);
        let d = CoreArgs::new("b2");
        let argv = std::iter::once("spoolbench-core".to_string()).chain(d.to_args());
        assert_eq!(CoreArgs::parse_from(argv), d);
    }

    #[test]
    fn a_stimulus_is_the_reference_and_its_length_the_default_run() {
        let mut a = CoreArgs::new("b");
        a.rate_hz = 1000.0;
        assert_eq!(a.duration_s(), Case::Three.default_duration_s());
        a.stimulus = Some(StimulusSpec::Step(reference::stimulus::StepSpec::new(
            3e-4, 0.0,
        )));
        let t = a.trajectory().unwrap();
        let s = t.stimulus().expect("the stimulus");
        assert_eq!(a.duration_s(), s.duration_s());
        a.duration_s = Some(1.0);
        assert_eq!(a.duration_s(), 1.0);
        // beyond the stroke: refused by name
        a.stimulus = Some(StimulusSpec::Step(reference::stimulus::StepSpec::new(
            7e-3, 0.0,
        )));
        let e = a.trajectory().unwrap_err();
        assert!(e.contains("--stimulus") && e.contains("stroke"), "{e}");
        let e =
            CoreArgs::try_parse_from(["x", "--bench", "b", "--stimulus", "{\"kind\":\"ramp\"}"])
                .unwrap_err();
        assert!(e.to_string().contains("ramp"), "{e}");
    }

    #[test]
    fn the_axis_count_defaults_to_one_and_is_checked_by_name() {
        let mut a = CoreArgs::new("b");
        assert_eq!(a.run_plan().unwrap().axes, 1);
        a.axes = 2;
        assert_eq!(a.run_plan().unwrap().axes, 2);
        let argv = std::iter::once("spoolbench-core".to_string()).chain(a.to_args());
        assert_eq!(CoreArgs::parse_from(argv).axes, 2);
        a.axes = 3;
        let e = a.run_plan().unwrap_err();
        assert!(e.contains("--axes") && e.contains("3 axes"), "{e}");
    }

    #[test]
    fn each_axis_has_its_own_controller_reference_and_nominal_valve() {
        let mut a = CoreArgs::new("b");
        a.axes = 2;
        // without a spec, axis 1 is axis 0's
        assert_eq!(a.axis(1), a.axis(0));
        let lp = AxisArgs {
            controller: ControllerKind::C3,
            case: Case::One,
            stimulus: None,
            params: Some(ValveParams {
                mass_kg: 0.8,
                ..ValveParams::TABLE_2
            }),
        };
        a.axis_specs = vec![lp.clone()];
        a.params = Some(ValveParams {
            spring_n_m: 12_000.0,
            ..ValveParams::TABLE_2
        });
        let argv = std::iter::once("spoolbench-core".to_string()).chain(a.to_args());
        assert_eq!(CoreArgs::parse_from(argv), a);
        let d1 = a.axis_design(1).unwrap();
        assert_eq!((d1.kind, d1.nominal_params.mass_kg), ("C3", 0.8));
        assert_eq!(a.axis_design(0).unwrap(), a.run_plan().unwrap().design);
        assert_eq!(
            a.run_plan().unwrap().design.nominal_params.spring_n_m,
            12_000.0
        );
        assert_eq!(a.axis(1), lp);
        // one spec more than the further axes: refused by name
        a.axes = 1;
        let e = a.run_plan().unwrap_err();
        assert!(e.contains("--axis-spec"), "{e}");
        // a bad axis stimulus names the axis
        a.axes = 2;
        a.axis_specs[0].stimulus = Some(StimulusSpec::Step(reference::stimulus::StepSpec::new(
            7e-3, 0.0,
        )));
        let e = a.axis_trajectory(1).unwrap_err();
        assert!(e.contains("axis 1") && e.contains("stroke"), "{e}");
        let e = CoreArgs::try_parse_from(["x", "--bench", "b", "--params", "{\"mass_kg\":-1}"])
            .unwrap_err();
        assert!(e.to_string().contains("mass_kg"), "{e}");
    }

    #[test]
    fn a_bad_controller_is_a_parse_error_naming_it() {
        let e = CoreArgs::try_parse_from(["x", "--bench", "b", "--controller", "C9"]).unwrap_err();
        assert!(e.to_string().contains("C9"), "{e}");
    }
}
