//! `spoolbench test PLAN.toml` on small offline plans: one verdict of each kind with the numbers
//! the simulation computes, JUnit XML with the matching counts, the exit codes; and the shipped
//! plans (`tests/plans/*.toml`) load, name only known metrics and valid steps and fault plans.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::str::FromStr;

use cli::testplan::{fmt_value, BenchKind, Criterion, OfflineRunner, Plan, METRICS};
use controllers::ControllerKind;
use reference::Case;
use sim::SimConfig;

fn temp_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("testplan_cli")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn spoolbench_test(plan: &Path, junit: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .arg("test")
        .arg(plan)
        .arg("--junit")
        .arg(junit)
        .output()
        .expect("run spoolbench")
}

const STEP: &str =
    "case = 1\ncontroller = \"C1-qs\"\nrate_hz = 1000.0\ndelay_periods = 0.0\nduration_s = 0.5\n";

#[test]
fn each_verdict_with_its_numbers_junit_and_exit_codes() {
    let dir = temp_dir("verdicts");
    let plan = dir.join("mixed.toml");
    std::fs::write(
        &plan,
        format!(
            "[plan]\nname = \"mixed\"\n\n\
             [[step]]\nname = \"passes\"\n{STEP}criteria = [\"stable == true\", \"max_err_pct < 1000\"]\n\n\
             [[step]]\nname = \"fails\"\n{STEP}criteria = [\"max_err_pct < 0\"]\n\n\
             [[step]]\nname = \"unmeasured\"\n{STEP}criteria = [\"stable == true\", \"overruns == 0\"]\n\n\
             [[step]]\nname = \"typo\"\n{STEP}criteria = [\"max_error_pct < 6\"]\n\n\
             [[step]]\nname = \"bad-controller\"\ncase = 1\ncontroller = \"C9\"\nrate_hz = 1000.0\ncriteria = [\"stable == true\"]\n"
        ),
    )
    .unwrap();
    let junit = dir.join("mixed.xml");
    let out = spoolbench_test(&plan, &junit);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(3),
        "an error verdict: exit 3\n{stdout}"
    );

    // The number behind the verdicts is the simulation's own.
    let cfg = SimConfig {
        case: Case::One,
        controller: ControllerKind::from_str("C1-qs").unwrap(),
        rate_hz: 1000.0,
        duration_s: Some(0.5),
        ..SimConfig::paper(Case::One)
    };
    let m = sim::run(&cfg, 0).unwrap().metrics;
    let evidence = format!("max_err_pct = {}", fmt_value(m.max_err_pct));
    assert!(stdout.contains(&evidence), "{evidence} in\n{stdout}");
    for (verdict, step) in [
        ("PASS", "passes"),
        ("FAIL", "fails"),
        ("INCONCLUSIVE", "unmeasured"),
        ("ERROR", "typo"),
        ("ERROR", "bad-controller"),
    ] {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(verdict) && l.contains(step)),
            "{verdict} {step} in\n{stdout}"
        );
    }
    assert!(
        stdout.contains("unknown metric `max_error_pct`"),
        "{stdout}"
    );
    assert!(
        stdout.contains("\"C9\""),
        "the bad controller is named:\n{stdout}"
    );

    let xml = std::fs::read_to_string(&junit).unwrap();
    let doc = roxmltree::Document::parse(&xml).expect("well-formed JUnit XML");
    let suite = doc
        .descendants()
        .find(|n| n.has_tag_name("testsuite"))
        .unwrap();
    for (attr, want) in [("tests", 5), ("failures", 1), ("errors", 2), ("skipped", 1)] {
        assert_eq!(
            suite.attribute(attr),
            Some(want.to_string().as_str()),
            "{attr}"
        );
    }
    let case = |name: &str| {
        doc.descendants()
            .find(|n| n.has_tag_name("testcase") && n.attribute("name") == Some(name))
            .unwrap_or_else(|| panic!("testcase {name}"))
    };
    assert!(case("fails").children().any(|c| c.has_tag_name("failure")));
    assert!(case("typo").children().any(|c| c.has_tag_name("error")));
    assert!(case("unmeasured")
        .children()
        .any(|c| c.has_tag_name("skipped")));
    assert!(!case("passes")
        .children()
        .any(|c| c.has_tag_name("failure") || c.has_tag_name("error")));
    let out_text: String = case("fails")
        .descendants()
        .filter_map(|n| n.text())
        .collect();
    assert!(out_text.contains(&evidence), "{out_text}");
}

#[test]
fn exit_zero_when_all_pass_and_one_on_a_failure() {
    let dir = temp_dir("exit");
    let pass = dir.join("pass.toml");
    std::fs::write(
        &pass,
        format!("[plan]\nname = \"ok\"\n[[step]]\nname = \"a\"\n{STEP}criteria = [\"stable == true\"]\n"),
    )
    .unwrap();
    let out = spoolbench_test(&pass, &dir.join("pass.xml"));
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );

    let fail = dir.join("fail.toml");
    std::fs::write(
        &fail,
        format!(
            "[plan]\nname = \"bad\"\n[[step]]\nname = \"a\"\n{STEP}criteria = [\"stable == true\"]\n\
             [[step]]\nname = \"b\"\n{STEP}criteria = [\"samples > 1e12\"]\n"
        ),
    )
    .unwrap();
    let out = spoolbench_test(&fail, &dir.join("fail.xml"));
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );

    let broken = dir.join("broken.toml");
    std::fs::write(&broken, "[plan]\nname = \"x\"\n[[step]]\nname = \"a\"\n").unwrap();
    let out = spoolbench_test(&broken, &dir.join("broken.xml"));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.toml"), "{err}");
}

#[test]
fn the_shipped_plans_are_valid() {
    let plans = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/plans");
    for name in [
        "paper.toml",
        "acceptance.toml",
        "faults.toml",
        "characterise.toml",
    ] {
        let path = plans.join(name);
        let plan = Plan::load(&path).unwrap_or_else(|e| panic!("{e:#}"));
        for step in &plan.steps {
            assert!(
                !step.criteria.is_empty(),
                "{name} {}: no criteria",
                step.name
            );
            for text in &step.criteria {
                let c = Criterion::parse(text).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert!(
                    METRICS
                        .iter()
                        .chain(sim::characterise::FIGURES.iter())
                        .any(|(m, _)| *m == c.metric),
                    "{name} {}: unknown metric {}",
                    step.name,
                    c.metric
                );
            }
            if plan.bench_of(step) == BenchKind::Offline && step.kind.test().is_none() {
                OfflineRunner::config(step).unwrap_or_else(|e| panic!("{name} {}: {e}", step.name));
            }
            // a bench step's fault plan passes the emulator's own validation
            if let Some(f) = &step.faults {
                assert_eq!(
                    plan.bench_of(step),
                    BenchKind::Bench,
                    "{name} {}",
                    step.name
                );
                let fp = f
                    .load(&plan.base_dir)
                    .unwrap_or_else(|e| panic!("{name} {}: {e}", step.name));
                assert!(!fp.is_empty(), "{name} {}: an empty fault plan", step.name);
            }
        }
    }
    let paper = Plan::load(&plans.join("paper.toml")).unwrap();
    // The paper's 4 cases x 3 controllers, each with the paper's own bound.
    assert_eq!(paper.steps.len(), 12);
    for p in sim::paper::PAPER_RESULTS {
        let step = paper
            .steps
            .iter()
            .find(|s| s.case == Some(p.case.number()) && s.controller == p.controller)
            .unwrap_or_else(|| panic!("no step for case {} {}", p.case.number(), p.controller));
        if let Some(e) = p.max_err_pct {
            assert!(
                step.criteria.contains(&format!("max_err_pct <= {e:?}")),
                "{:?}",
                step.criteria
            );
        }
        if let Some(d) = p.dist_est_err_pct {
            assert!(
                step.criteria
                    .contains(&format!("dist_est_err_pct <= {d:?}")),
                "{:?}",
                step.criteria
            );
        }
        assert!(step.criteria.contains(&format!("stable == {}", p.stable)));
    }
}
