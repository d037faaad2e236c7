//! Plans parsed and refused by name, criteria judged into verdicts.

use super::*;
use controllers::ControllerKind;
use reference::Case;

fn step(criteria: &[&str]) -> Step {
    Step {
        name: "s".to_owned(),
        kind: StepKind::Case,
        case: Some(1),
        amplitudes_pct: Vec::new(),
        offset_pct: 0.0,
        frequencies_hz: Vec::new(),
        controller: "C1".to_owned(),
        rate_hz: 1000.0,
        delay_periods: 0.0,
        duration_s: None,
        bench: None,
        mismatch: BTreeMap::new(),
        faults: None,
        criteria: criteria.iter().map(|s| s.to_string()).collect(),
        note: String::new(),
        axes: Vec::new(),
        profile: None,
    }
}

fn run(pairs: &[(&'static str, Option<f64>)]) -> StepRun {
    StepRun {
        metrics: pairs.iter().copied().collect(),
        axis_metrics: Default::default(),
        figures: Vec::new(),
        mcap: None,
        detail: String::new(),
    }
}

#[test]
fn verdicts_follow_the_rules() {
    let r = run(&[
        ("max_err_pct", Some(4.0)),
        ("overruns", None),
        ("stable", Some(1.0)),
    ]);
    let v = |c: &[&str]| judge(&step(c), &r);
    assert_eq!(v(&["max_err_pct < 6", "stable == true"]).0, Verdict::Pass);
    let (verdict, reason, _) = v(&["max_err_pct < 3", "stable == true"]);
    assert_eq!(verdict, Verdict::Fail);
    assert!(reason.contains("max_err_pct = 4"), "{reason}");
    assert_eq!(
        v(&["max_err_pct < 6", "overruns == 0"]).0,
        Verdict::Inconclusive
    );
    // A failure outweighs an unmeasured metric; an error outweighs both.
    assert_eq!(v(&["max_err_pct < 3", "overruns == 0"]).0, Verdict::Fail);
    let (verdict, reason, _) = v(&["max_err_pct < 3", "max_error_pct < 6"]);
    assert_eq!(verdict, Verdict::Error);
    assert!(
        reason.contains("unknown metric `max_error_pct`"),
        "{reason}"
    );
    assert_eq!(v(&["max_err_pct <"]).0, Verdict::Error);
    assert_eq!(v(&[]).0, Verdict::Inconclusive);
}

#[test]
fn step_faults_are_the_emulators_fault_plan_inline_or_from_a_file() {
    let head = "[plan]\nname = \"p\"\nbench = \"bench\"\n[[step]]\nname = \"a\"\ncase = 3\ncontroller = \"C1\"\nrate_hz = 1000.0\n";
    let inline = format!("{head}faults = {{ silence = {{ from_cycle = 7, cycles = 3 }} }}\n");
    let sub = format!(
        "{head}[step.faults]\nseed = 2\n[step.faults.silence]\nfrom_cycle = 7\ncycles = 3\n"
    );
    let want = FaultPlan {
        silence: Some(plant_emulator::faults::SilenceFault {
            from_cycle: 7,
            cycles: Some(3),
            ..Default::default()
        }),
        ..FaultPlan::default()
    };
    for (text, seed) in [(inline, 0), (sub, 2)] {
        let plan = Plan::parse(&text, Path::new("dir/p.toml")).unwrap();
        let f = plan.steps[0].faults.as_ref().unwrap();
        assert_eq!(f.load(&plan.base_dir).unwrap(), FaultPlan { seed, ..want });
    }
    let file = format!("{head}faults = \"f/silence.toml\"\n");
    let plan = Plan::parse(&file, Path::new("dir/p.toml")).unwrap();
    assert_eq!(
        plan.steps[0].faults,
        Some(StepFaults::File(PathBuf::from("f/silence.toml")))
    );
    let e = plan.steps[0].faults.as_ref().unwrap().load(&plan.base_dir);
    assert!(e.unwrap_err().contains("dir/f/silence.toml"));
    let e = Plan::parse(&format!("{head}faults = 3\n"), Path::new("p.toml")).unwrap_err();
    assert!(e.to_string().contains("fault-plan table"), "{e}");
}

#[test]
fn plans_parse_and_refuse_duplicates_and_unknown_keys() {
    let ok = "[plan]\nname = \"p\"\n[[step]]\nname = \"a\"\ncase = 1\ncontroller = \"C1\"\nrate_hz = 1000.0\ncriteria = [\"stable == true\"]\n";
    let plan = Plan::parse(ok, Path::new("p.toml")).unwrap();
    assert_eq!(plan.bench_of(&plan.steps[0]), BenchKind::Offline);
    let dup = format!("{ok}[[step]]\nname = \"a\"\ncase = 2\ncontroller = \"C2\"\nrate_hz = 1.0\n");
    let e = Plan::parse(&dup, Path::new("p.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("p.toml") && e.contains("\"a\""), "{e}");
    let typo = ok.replace("rate_hz", "rate");
    let e = Plan::parse(&typo, Path::new("p.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("rate"), "{e}");
    // a step without rate_hz: the error says it is required, and which keys are
    let missing = ok.replace("rate_hz = 1000.0\n", "");
    let e = Plan::parse(&missing, Path::new("p.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`rate_hz`") && e.contains("required in every [[step]]"),
        "{e}"
    );
}

#[test]
fn a_two_axis_step_runs_offline_and_its_criteria_name_an_axis() {
    let text = "[plan]\nname = \"p\"\n[[step]]\nname = \"both\"\ncase = 3\n\
        controller = \"C1-pred\"\nrate_hz = 1000.0\ndelay_periods = 1.0\nduration_s = 1.0\n\
        axes = [{ name = \"hp\" }, { name = \"lp\", controller = \"C1\", case = 1 }]\n\
        criteria = [\"hp.stable == true\", \"lp.samples > 0\"]\n";
    let plan = Plan::parse(text, Path::new("p.toml")).unwrap();
    let step = &plan.steps[0];
    let run = OfflineRunner.run(&plan, step).unwrap();
    // each axis's metrics are its own one-axis offline run's
    for (name, case, controller) in [
        ("hp", Case::Three, ControllerKind::C1Pred),
        ("lp", Case::One, ControllerKind::C1),
    ] {
        let cfg = sim::SimConfig {
            case,
            controller,
            ..OfflineRunner::config(step).unwrap()
        };
        let alone = sim::run(&cfg, 0).unwrap().metrics;
        let got = run.axis_metrics[name]["max_err_pct"].unwrap();
        assert_eq!(got.to_bits(), alone.max_err_pct.to_bits(), "{name}");
    }
    // the step's own metrics are axis 0's
    assert_eq!(
        run.metrics["max_err_pct"].map(f64::to_bits),
        run.axis_metrics["hp"]["max_err_pct"].map(f64::to_bits)
    );
    let (verdict, reason, _) = judge(step, &run);
    assert_ne!(verdict, Verdict::Error, "{reason}");
    // an axis the step does not have is an error naming it
    let mut other = step.clone();
    other.criteria = vec!["xp.max_err_pct < 1".into()];
    let (verdict, reason, _) = judge(&other, &run);
    assert_eq!(verdict, Verdict::Error);
    assert!(
        reason.contains("`xp`") && reason.contains("hp, lp"),
        "{reason}"
    );
    // axes on a characterisation step are refused by name
    let bad = "[plan]\nname = \"p\"\n[[step]]\nname = \"s\"\nkind = \"step_response\"\n\
        controller = \"C1\"\nrate_hz = 1000.0\naxes = [{ name = \"hp\" }]\n";
    let e = Plan::parse(bad, Path::new("p.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`axes`"), "{e}");
}

#[test]
fn a_step_names_its_device_profile_and_runs_offline_quantised_as_it() {
    use can_protocol::profile::{DeviceProfile, Profile};
    let text = "[plan]\nname = \"p\"\n[[step]]\nname = \"valve\"\ncase = 3\n\
        controller = \"C3\"\nrate_hz = 1000.0\ndelay_periods = 1.0\nduration_s = 1.0\n\
        profile = \"cia408\"\ncriteria = [\"samples > 0\"]\n";
    let plan = Plan::parse(text, Path::new("p.toml")).unwrap();
    let step = &plan.steps[0];
    assert_eq!(step.profile, Some(Profile::Cia408));
    let cfg = OfflineRunner::config(step).unwrap();
    assert_eq!(cfg.device, DeviceProfile::of(Profile::Cia408));
    // the step's metrics are `sim --profile cia408`'s, not our profile's
    let got = OfflineRunner.run(&plan, step).unwrap().metrics["max_err_pct"].unwrap();
    let cia408 = sim::run(&cfg, 0).unwrap().metrics.max_err_pct;
    let ours = sim::run(
        &sim::SimConfig {
            device: DeviceProfile::of(Profile::Spoolbench),
            ..cfg.clone()
        },
        0,
    )
    .unwrap()
    .metrics
    .max_err_pct;
    assert_eq!(got.to_bits(), cia408.to_bits());
    assert_ne!(
        got.to_bits(),
        ours.to_bits(),
        "the profile's quantisation shows"
    );
    // a profile that does not exist is refused by name
    let bad = text.replace("cia408", "cia999");
    let e = Plan::parse(&bad, Path::new("p.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cia999"), "{e}");
}
