//! `spoolbench characterise` end to end, offline: its JSON is what the library's analysis
//! computes for the same runs, the figures and the report are written, a stimulus beyond the
//! stroke is refused by name, and characterisation steps of a test plan get verdicts.

use std::path::PathBuf;
use std::process::{Command, Output};

use controllers::ControllerKind;
use sim::characterise::{offline_loop, plan_jobs, run_jobs, Test, TestSpec};

fn spoolbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(args)
        .output()
        .expect("run spoolbench")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("characterise_cli")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const FREQUENCIES: [f64; 5] = [2.0, 5.0, 10.0, 20.0, 40.0];

#[test]
fn json_is_the_analysis_of_the_same_runs_under_the_stable_keys() {
    let out = spoolbench(&[
        "characterise",
        "--test",
        "step,frequency-response",
        "--controller",
        "C3",
        "--rate",
        "1000",
        "--delay",
        "1",
        "--amplitude-pct",
        "5",
        "--frequencies",
        "2,5,10,20,40",
        "--format",
        "json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let step = TestSpec {
        amplitudes_pct: vec![5.0],
        ..TestSpec::new(Test::StepResponse)
    };
    let frequency = TestSpec {
        amplitudes_pct: vec![5.0],
        frequencies_hz: Some(FREQUENCIES.to_vec()),
        ..TestSpec::new(Test::FrequencyResponse)
    };
    let jobs = plan_jobs(
        &[offline_loop(ControllerKind::C3, 1000.0, 1.0)],
        &[step, frequency],
    )
    .unwrap();
    let expected: Vec<_> = run_jobs(&jobs, 1).into_iter().map(|r| r.unwrap()).collect();
    // through the same text and parser as the command's output
    let expected: serde_json::Value =
        serde_json::from_str(&serde_json::to_string_pretty(&expected).unwrap()).unwrap();
    assert_eq!(got, expected);

    let rows = got.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for key in ["rise_time_s", "overshoot_pct", "settling_time_s"] {
        assert!(rows[0][key].is_number(), "step response: {key}");
    }
    // the -3 dB frequency lies between the measured frequencies whose gains bracket -3 dB
    let bw = rows[1]["bandwidth_3db_hz"]
        .as_f64()
        .expect("bandwidth_3db_hz");
    let points = rows[1]["points"].as_array().unwrap();
    assert_eq!(points.len(), FREQUENCIES.len());
    let reference_db = rows[1]["gain_reference_db"].as_f64().unwrap_or(0.0);
    let below = points
        .iter()
        .find(|p| p["gain_db"].as_f64().unwrap() - reference_db <= -3.0)
        .expect("a frequency below -3 dB");
    assert!(bw <= below["frequency_hz"].as_f64().unwrap());
    assert!(rows[1]["phase_90_hz"].is_number());
    for p in points {
        for key in ["frequency_hz", "gain_db", "phase_deg"] {
            assert!(p[key].is_number(), "{key} in {p}");
        }
    }
}

#[test]
fn plots_write_the_figures_and_a_report_with_the_numbers() {
    let dir = temp_dir("plots");
    let out = spoolbench(&[
        "characterise",
        "--test",
        "step,frequency-response,hysteresis",
        "--controller",
        "C3",
        "--amplitude-pct",
        "5",
        "--frequencies",
        "2,10,40",
        "--format",
        "json",
        "--plots",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let svgs: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".svg"))
        .collect();
    assert!(svgs.len() >= 3, "{svgs:?}");
    for svg in &svgs {
        let text = std::fs::read_to_string(dir.join(svg)).unwrap();
        assert!(text.contains("<svg"), "{svg}");
    }
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("<svg"), "the report embeds its figures");
    // the report carries the hysteresis the JSON gives (formatted as the table formats it)
    let h = rows[2]["hysteresis_pct"].as_f64().unwrap();
    let shown = cli::characterise::format::sig3(h);
    assert!(html.contains(&shown), "{shown} not in the report");
}

#[test]
fn an_amplitude_beyond_the_stroke_is_refused_by_name() {
    let out = spoolbench(&[
        "characterise",
        "--test",
        "step",
        "--controller",
        "C3",
        "--amplitude-pct",
        "150",
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("stroke") && e.contains("150"), "{e}");
}

#[test]
fn characterisation_steps_of_a_plan_get_verdicts_with_their_numbers() {
    let dir = temp_dir("plan");
    let plan = dir.join("char.toml");
    let step = "kind = \"frequency_response\"\ncontroller = \"C3\"\nrate_hz = 1000.0\n\
                delay_periods = 1.0\namplitudes_pct = [5]\nfrequencies_hz = [2, 10, 40]\n";
    std::fs::write(
        &plan,
        format!(
            "[plan]\nname = \"char\"\n\n\
             [[step]]\nname = \"passes\"\n{step}criteria = [\"bandwidth_3db_hz > 1\"]\n\n\
             [[step]]\nname = \"fails\"\n{step}criteria = [\"bandwidth_3db_hz > 1000\"]\n\n\
             [[step]]\nname = \"other-test\"\n{step}criteria = [\"overshoot_pct < 5\"]\n"
        ),
    )
    .unwrap();
    let junit = dir.join("char.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .arg("test")
        .arg(&plan)
        .arg("--junit")
        .arg(&junit)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    let verdict = |name: &str| {
        stdout
            .lines()
            .find(|l| l.split_whitespace().nth(1) == Some(name))
            .and_then(|l| l.split_whitespace().next())
            .unwrap_or_else(|| panic!("no line for {name}: {stdout}"))
            .to_owned()
    };
    assert_eq!(verdict("passes"), "PASS");
    assert_eq!(verdict("fails"), "FAIL");
    assert_eq!(verdict("other-test"), "INCONCLUSIVE");
    // the evidence is the measured figure
    let jobs = plan_jobs(
        &[offline_loop(ControllerKind::C3, 1000.0, 1.0)],
        &[TestSpec {
            amplitudes_pct: vec![5.0],
            frequencies_hz: Some(vec![2.0, 10.0, 40.0]),
            ..TestSpec::new(Test::FrequencyResponse)
        }],
    )
    .unwrap();
    let r = run_jobs(&jobs, 1).remove(0).unwrap();
    let bw = r.figures.figure("bandwidth_3db_hz").unwrap().unwrap();
    assert!(
        stdout.contains(&cli::testplan::fmt_value(bw)),
        "{bw} not in {stdout}"
    );
    assert!(junit.exists());

    // a characterisation step with a case is refused at load, by name
    std::fs::write(
        &plan,
        format!("[plan]\nname = \"bad\"\n\n[[step]]\nname = \"x\"\ncase = 3\n{step}"),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .arg("test")
        .arg(&plan)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("\"x\"") && e.contains("case"), "{e}");
}
