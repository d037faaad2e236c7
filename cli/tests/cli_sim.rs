//! `spoolbench sim` end to end: the JSON shape, the plots, and errors that name the bad flag.

use std::process::Command;

fn spoolbench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_spoolbench"))
}

#[test]
fn json_is_one_array_of_rows_with_exactly_the_agreed_keys() {
    let out = spoolbench()
        .args([
            "sim",
            "--case",
            "3",
            "--controller",
            "C1,C3",
            "--rate",
            "2000,10000",
            "--duration",
            "0.3",
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let mut keys: Vec<&str> = rows[0]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "case",
            "controller",
            "delay_periods",
            "dist_est_err_pct",
            "max_abs_err_m",
            "max_err_pct",
            "rate_hz",
            "rms_err_pct",
            "stable"
        ]
    );
    for row in rows {
        assert_eq!(row["case"], 3);
        assert_eq!(row["delay_periods"], 0.0);
        assert!(row["max_err_pct"].as_f64().unwrap() > 0.0);
        match row["controller"].as_str().unwrap() {
            "C1" => assert!(row["dist_est_err_pct"].as_f64().is_some()),
            "C3" => assert!(row["dist_est_err_pct"].is_null()),
            other => panic!("unexpected controller {other}"),
        }
    }
    assert_eq!(rows[0]["rate_hz"], 2000.0);
    assert_eq!(rows[3]["rate_hz"], 10000.0);
}

#[test]
fn plots_are_written_as_svg() {
    let dir = std::env::temp_dir().join(format!("spoolbench-plots-{}", std::process::id()));
    let out = spoolbench()
        .args(["sim", "--case", "2", "--duration", "0.2", "--plots"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("paper_max"), "{table}");
    for name in [
        "case2_10000Hz_delay0_tracking.svg",
        "case2_10000Hz_delay0_disturbance.svg",
    ] {
        let svg = std::fs::read_to_string(dir.join(name)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("polyline"),
            "{name}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_arguments_fail_naming_what_was_wrong() {
    let out = spoolbench().args(["sim", "--case", "5"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("'5'") && err.contains("--case"), "{err}");
    // the values it accepts, from the enum
    assert!(err.contains("[possible values: 1, 2, 3, 4, all]"), "{err}");
    let out = spoolbench().args(["sim", "--delay", "2"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("delay_periods"));
}

#[test]
fn a_config_file_runs_its_own_case_and_controller_unless_flags_say_otherwise() {
    let path = std::env::temp_dir().join(format!("spoolbench-sim-{}.toml", std::process::id()));
    std::fs::write(
        &path,
        "case = 2\ncontroller = \"C3\"\nduration_s = 0.3\nrate_hz = 2000.0\n",
    )
    .unwrap();
    let rows = |extra: &[&str]| {
        let out = spoolbench()
            .args(["sim", "--format", "json", "--config"])
            .arg(&path)
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<Vec<serde_json::Value>>(&out.stdout).unwrap()
    };
    let own = rows(&[]);
    assert_eq!(own.len(), 1);
    assert_eq!(own[0]["case"], 2);
    assert_eq!(own[0]["controller"], "C3");
    assert_eq!(own[0]["rate_hz"], 2000.0);
    let overridden = rows(&["--case", "1,3", "--rate", "5000"]);
    assert_eq!(overridden.len(), 2);
    assert_eq!(overridden[1]["case"], 3);
    assert_eq!(overridden[1]["rate_hz"], 5000.0);
    std::fs::write(&path, "rate = 1.0\n").unwrap();
    let out = spoolbench()
        .args(["sim", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("rate"));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_config_without_case_or_controller_runs_what_the_flags_say_and_says_what_it_took() {
    let path = std::env::temp_dir().join(format!("spoolbench-sim-tp-{}.toml", std::process::id()));
    std::fs::write(&path, "duration_s = 0.2\n[true_params]\nmass_kg = 1.1\n").unwrap();
    let run = |extra: &[&str]| {
        let out = spoolbench()
            .args(["sim", "--format", "json", "--rate", "2000", "--config"])
            .arg(&path)
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows = serde_json::from_slice::<Vec<serde_json::Value>>(&out.stdout).unwrap();
        (rows, String::from_utf8_lossy(&out.stderr).into_owned())
    };
    // the file sets neither: every case x every controller, as without a file
    let (rows, _) = run(&[]);
    assert_eq!(rows.len(), 4 * controllers::ControllerKind::ALL.len());
    // --controller C1,C2 with such a file: both, in every case (not case 1 only)
    let (rows, _) = run(&["--controller", "C1,C2"]);
    let cases: std::collections::BTreeSet<u64> =
        rows.iter().map(|r| r["case"].as_u64().unwrap()).collect();
    assert_eq!((rows.len(), cases.len()), (8, 4));
    // a file that sets its case: that case, and stderr says so
    std::fs::write(&path, "case = 2\nduration_s = 0.2\n").unwrap();
    let (rows, err) = run(&["--controller", "C1"]);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["case"], 2);
    assert!(
        err.contains("case 2 from") && err.contains(path.to_str().unwrap()),
        "{err}"
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_run_shorter_than_the_transient_says_so() {
    let out = spoolbench()
        .args([
            "sim",
            "--case",
            "1",
            "--controller",
            "C1",
            "--duration",
            "0.05",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("0.05 s") && err.contains("0.1 s start-up transient"),
        "{err}"
    );
    // nothing was measured: no verdict on stability either
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(!table.contains(" NO"), "{table}");
}

#[test]
fn the_table_columns_line_up_for_every_controller() {
    let out = spoolbench()
        .args(["sim", "--case", "1", "--duration", "0.2"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<&str> = text.lines().filter(|l| l.contains(" | ")).collect();
    assert_eq!(
        rows.len(),
        1 + controllers::ControllerKind::ALL.len(),
        "{text}"
    );
    let bars = |l: &str| -> Vec<usize> { l.match_indices('|').map(|(i, _)| i).collect() };
    for r in &rows {
        assert_eq!(bars(r), bars(rows[0]), "misaligned:\n{text}");
        assert_eq!(r.len(), rows[0].len(), "misaligned:\n{text}");
    }
}
