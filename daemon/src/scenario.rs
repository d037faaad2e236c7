//! What a run is asked to do ([`Scenario`]) and what it produced ([`RunResult`]), plus the
//! daemon's [`Status`]: the JSON bodies of the control API.

use std::path::PathBuf;
use std::str::FromStr;

use analysis::RunSummary;
use ipc_contract::AxisArgs;
use reference::Limits;

use crate::axes_settings::validate_scenario_axes;
pub use crate::axes_settings::{ScenarioAxis, ValidAxis};
use controllers::ControllerKind;
use reference::{Case, StimulusSpec};
use serde::{Deserialize, Serialize};
use timing::RunTiming;

/// Longest run the API accepts, s.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Longest run name.
pub const MAX_NAME_LEN: usize = 64;

/// One scenario: `POST /runs` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The paper's case, 1-4.
    pub case: u8,
    /// A `ControllerKind` name ("C1", "C1-qs", ...; `ControllerKind::names()` lists them).
    pub controller: String,
    /// Control rate, Hz: within the bench's range (`timing::MIN_RATE_HZ..=MAX_RATE_HZ`), whole mHz.
    pub rate_hz: f64,
    /// Actuation delay the controller is designed for, periods in [0, 1].
    pub delay_periods: f64,
    /// Run length, s (default: the case's).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Run name = MCAP file stem (default: derived from the scenario and the time).
    #[serde(default)]
    pub name: Option<String>,
    /// A characterisation stimulus as the reference instead of the case (`reference::stimulus`;
    /// the default run length is then the stimulus's). The case still labels the run's
    /// summary row and log metadata.
    #[serde(default)]
    pub stimulus: Option<StimulusSpec>,
    /// The valve's axes this run closes loops on (`hp`, `lp`), each with its controller,
    /// reference and nominal valve, defaulting to the fields above; none: one axis, as above.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<ScenarioAxis>,
}

/// Why a scenario or name was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scenario `{field}`: {problem}")]
pub struct ScenarioError {
    pub field: String,
    pub problem: String,
}

/// A checked scenario, with the parsed case and controller and the run's timing (built here,
/// once, and passed to the core, the device, the log and the live views).
#[derive(Debug, Clone, PartialEq)]
pub struct ValidScenario {
    pub case: Case,
    pub controller: ControllerKind,
    pub timing: RunTiming,
    pub delay_periods: f64,
    pub duration_s: f64,
    /// Cycles of the run (`timing.cycles(duration_s)`: as the simulation and the core count).
    pub cycles: u64,
    pub name: String,
    /// Checked against the nominal valve's stroke and the rate.
    pub stimulus: Option<StimulusSpec>,
    /// The axes the run closes loops on, in the device's slot order once the bench has
    /// ordered them (`axes_settings::order_for_device`); axis 0's controller, case and stimulus
    /// are the fields above.
    pub named_axes: Vec<ValidAxis>,
}

impl ValidScenario {
    /// Axes the run closes loops on (the device's profile must carry as many).
    pub fn axes(&self) -> usize {
        self.named_axes.len()
    }
}

/// Checks a run name: 1-64 characters of `[A-Za-z0-9_.-]`, not starting with `.`, so that
/// `<log_dir>/<name>.mcap` can never leave the log directory.
pub fn validate_name(name: &str) -> Result<(), ScenarioError> {
    let bad = |problem: &str| ScenarioError {
        field: "name".into(),
        problem: format!("{name:?} {problem}"),
    };
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(bad("must be 1 to 64 characters"));
    }
    if name.starts_with('.') {
        return Err(bad("must not start with '.'"));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
    {
        return Err(bad("may only hold A-Z a-z 0-9 _ - ."));
    }
    Ok(())
}

impl Scenario {
    /// Checks every field; `now_unix_s` makes the default name unique.
    pub fn validate(&self, now_unix_s: u64) -> Result<ValidScenario, ScenarioError> {
        let bad = |field: &str, problem: String| ScenarioError {
            field: field.into(),
            problem,
        };
        let case =
            Case::from_str(&self.case.to_string()).map_err(|e| bad("case", e.to_string()))?;
        let controller = ControllerKind::from_str(&self.controller)
            .map_err(|e| bad("controller", e.to_string()))?;
        let timing = RunTiming::for_field("rate_hz", self.rate_hz)
            .map_err(|e| bad("rate_hz", e.to_string()))?;
        if !(self.delay_periods.is_finite() && (0.0..=1.0).contains(&self.delay_periods)) {
            return Err(bad(
                "delay_periods",
                format!("{} is not within [0, 1]", self.delay_periods),
            ));
        }
        let stimulus_s = match &self.stimulus {
            None => None,
            Some(spec) => {
                let built = spec
                    .build(&ipc_contract::stimulus_limits(self.rate_hz))
                    .map_err(|e| bad("stimulus", e.to_string()))?;
                Some(built.duration_s())
            }
        };
        let base = AxisArgs {
            controller,
            case,
            stimulus: self.stimulus.clone(),
            params: None,
        };
        let named_axes = validate_scenario_axes(&self.axes, &base, self.rate_hz)?;
        // the run's length and labels are axis 0's
        let first = named_axes[0].args.clone();
        let (case, controller) = (first.case, first.controller);
        let stimulus_s = match (&first.stimulus, self.axes.is_empty()) {
            (None, _) => None,
            (Some(_), true) => stimulus_s,
            (Some(spec), false) => spec
                .build(&Limits {
                    stroke_m: first.nominal_params().stroke_m,
                    rate_hz: self.rate_hz,
                })
                .ok()
                .map(|b| b.duration_s()),
        };
        let duration_s = self
            .duration_s
            .or(stimulus_s)
            .unwrap_or_else(|| case.default_duration_s());
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_DURATION_S) {
            return Err(bad(
                "duration_s",
                format!("{duration_s} is not within (0, 3600] s"),
            ));
        }
        let cycles = timing
            .cycles(duration_s)
            .map_err(|e| bad("duration_s", e.to_string()))?;
        let name = match &self.name {
            Some(n) => n.clone(),
            None => format!(
                "case{}-{}-{}hz-d{}-{now_unix_s}",
                case.number(),
                controller.name(),
                self.rate_hz,
                self.delay_periods
            ),
        };
        validate_name(&name)?;
        Ok(ValidScenario {
            case,
            controller,
            timing,
            delay_periods: self.delay_periods,
            duration_s,
            cycles,
            name,
            stimulus: first.stimulus,
            named_axes,
        })
    }
}

/// The outcome of one run (in `GET /status` as `last_result`, and printed by `spoolbench run`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub name: String,
    pub mcap: PathBuf,
    /// The same JSON row as `spoolbench sim --format json`, computed live by the daemon.
    pub summary: RunSummary,
    pub end_reason: String,
    pub verdict: String,
    pub cycles_expected: u64,
    pub cycles_logged: u64,
    /// ValveFeedback frames that came after the next Sync (not forwarded to the core).
    pub late_feedback: u64,
    /// Cycles the core ran without its feedback.
    pub missed_feedback: u64,
    /// Frames failing the E2E/format checks.
    pub rejected_frames: u64,
    /// Frames lost, from skipped alive counters.
    pub lost_frames: u64,
    /// Frames with identifiers the bench does not own (ignored).
    pub foreign_frames: u64,
    /// UDP datagrams from an address other than the transport's peer during the run (dropped
    /// by the transport; another process sending to the bench's port). 0 on SocketCAN.
    #[serde(default)]
    pub foreign_datagrams: u64,
    pub overruns: u64,
    /// Commands the core sent flagged SAFE_STATE, plus the daemon's own safe commands.
    pub safe_commands: u64,
    /// The valve went silent during the run.
    pub valve_lost: bool,
    /// The core died or stopped answering during the run.
    pub core_lost: bool,
    /// Log records the writer had to drop (full queue).
    pub log_records_dropped: u64,
}

/// `GET /status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub bench_id: String,
    pub transport: String,
    pub log_dir: PathBuf,
    /// "idle", "running" or "finishing".
    pub state: String,
    /// Name of the run in progress.
    pub current: Option<String>,
    /// Last cycle bridged in the current run.
    pub cycle: Option<u64>,
    /// Process id of the current run's core.
    pub core_pid: Option<u32>,
    /// Valve state from the last ValveFeedback/ValveStatus, and its fault.
    pub valve_state: Option<String>,
    pub valve_fault: Option<String>,
    pub runs_completed: u64,
    pub last_result: Option<RunResult>,
    /// Frames with identifiers the bench does not own, since the daemon started.
    pub foreign_frames_total: u64,
}

impl Status {
    /// A bench that has started and run nothing yet.
    pub fn idle(
        bench_id: impl Into<String>,
        transport: impl Into<String>,
        log_dir: impl Into<PathBuf>,
    ) -> Self {
        Self {
            bench_id: bench_id.into(),
            transport: transport.into(),
            log_dir: log_dir.into(),
            state: "idle".into(),
            current: None,
            cycle: None,
            core_pid: None,
            valve_state: None,
            valve_fault: None,
            runs_completed: 0,
            last_result: None,
            foreign_frames_total: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sc() -> Scenario {
        Scenario {
            case: 3,
            controller: "C1".into(),
            rate_hz: 1000.0,
            delay_periods: 1.0,
            duration_s: Some(5.0),
            name: None,
            stimulus: None,
            axes: vec![],
        }
    }

    #[test]
    fn names_cannot_leave_the_log_directory() {
        for bad in [
            "../x",
            "a/b",
            "",
            ".hidden",
            "x\0y",
            "a\\b",
            &"n".repeat(65),
        ] {
            assert!(validate_name(bad).is_err(), "{bad:?} accepted");
        }
        for good in ["run-1", "case3_C1.2000hz", "A"] {
            validate_name(good).unwrap();
        }
    }

    #[test]
    fn scenario_fields_are_checked() {
        let v = sc().validate(7).unwrap();
        assert_eq!(v.cycles, 5000);
        assert_eq!(v.timing, RunTiming::new(1000.0).unwrap());
        assert_eq!(v.name, "case3-C1-1000hz-d1-7");
        let mut s = sc();
        s.case = 9;
        assert_eq!(s.validate(0).unwrap_err().field, "case");
        let mut s = sc();
        s.controller = "PID".into();
        assert_eq!(s.validate(0).unwrap_err().field, "controller");
        for rate in [f64::NAN, 0.5, 10_000.5, 1000.0001] {
            let mut s = sc();
            s.rate_hz = rate;
            let e = s.validate(0).unwrap_err();
            assert_eq!(e.field, "rate_hz", "{rate}");
            // the one range, as timing states it
            assert_eq!(e.problem, RunTiming::new(rate).unwrap_err().to_string());
        }
        let mut s = sc();
        s.delay_periods = 1.5;
        assert_eq!(s.validate(0).unwrap_err().field, "delay_periods");
        let mut s = sc();
        s.name = Some("../../etc/passwd".into());
        assert_eq!(s.validate(0).unwrap_err().field, "name");
        let bad_json =
            r#"{"case":3,"controller":"C1","rate_hz":1000,"delay_periods":1,"path":"/"}"#;
        assert!(serde_json::from_str::<Scenario>(bad_json).is_err());
    }

    #[test]
    fn named_axes_go_to_the_device_slots_of_the_bench_and_label_the_run() {
        use crate::axes_settings::{order_for_device, BenchAxis};
        // no axes: today's one axis, the scenario's own
        let v = sc().validate(0).unwrap();
        assert_eq!(
            (v.axes(), v.named_axes[0].args.controller),
            (1, v.controller)
        );
        let json = r#"{"case":3,"controller":"C1-pred","rate_hz":1000,"delay_periods":1,
            "axes":[{"name":"lp","controller":"C1","case":1},{"name":"hp"}]}"#;
        let s: Scenario = serde_json::from_str(json).unwrap();
        let mut v = s.validate(0).unwrap();
        assert_eq!(
            (v.axes(), v.controller, v.case),
            (2, ControllerKind::C1, Case::One)
        );
        let bench = [
            BenchAxis {
                name: "hp".into(),
                slot: 0,
            },
            BenchAxis {
                name: "lp".into(),
                slot: 1,
            },
        ];
        order_for_device(&mut v, &bench).unwrap();
        let names: Vec<_> = v.named_axes.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["hp", "lp"]);
        // axis 0 (hp, slot 0) now labels the run
        assert_eq!(
            (v.controller, v.case),
            (ControllerKind::C1Pred, Case::Three)
        );
        let mut one = sc().validate(0).unwrap();
        let e = order_for_device(&mut one, &bench).unwrap_err();
        assert!(e.contains("1 axes asked") && e.contains("hp, lp"), "{e}");
        let json = r#"{"case":3,"controller":"C1","rate_hz":1000,"delay_periods":1,
            "axes":[{"name":"hp"},{"name":"xp"}]}"#;
        let mut v = serde_json::from_str::<Scenario>(json)
            .unwrap()
            .validate(0)
            .unwrap();
        let e = order_for_device(&mut v, &bench).unwrap_err();
        assert!(e.contains("\"xp\""), "{e}");
        let json = r#"{"case":3,"controller":"C1","rate_hz":1000,"delay_periods":1,
            "axes":[{"name":"hp"},{"name":"lp","controller":"C9"}]}"#;
        let e = serde_json::from_str::<Scenario>(json)
            .unwrap()
            .validate(0)
            .unwrap_err();
        assert_eq!(e.field, "axes[1].controller");
        assert!(e.to_string().contains("axes[1].controller"), "{e}");
    }

    #[test]
    fn a_stimulus_is_checked_and_gives_the_default_length() {
        let json = r#"{"case":3,"controller":"C3","rate_hz":1000,"delay_periods":1,
            "stimulus":{"kind":"step","amplitude_m":3e-4}}"#;
        let s: Scenario = serde_json::from_str(json).unwrap();
        let v = s.validate(0).unwrap();
        let built = v
            .stimulus
            .as_ref()
            .unwrap()
            .build(&ipc_contract::stimulus_limits(1000.0))
            .unwrap();
        assert_eq!(v.duration_s, built.duration_s());
        let json = r#"{"case":3,"controller":"C3","rate_hz":1000,"delay_periods":1,
            "stimulus":{"kind":"sine_dwells","amplitude_m":3e-4,"frequencies_hz":[5,500]}}"#;
        let e = serde_json::from_str::<Scenario>(json)
            .unwrap()
            .validate(0)
            .unwrap_err();
        assert_eq!(e.field, "stimulus");
        assert!(e.problem.contains("frequencies_hz[1]"), "{e}");
    }
}
