//! `spoolbench sim` on several worker threads prints exactly what one thread prints (issue 12):
//! the rate x delay x case x controller grid and the loss study, in every format.

use std::process::Command;

fn sim(jobs: usize, extra: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args([
            "sim",
            "--case",
            "1,3",
            "--controller",
            "C1,C3",
            "--rate",
            "2000,10000",
            "--delay",
            "0,1",
            "--duration",
            "0.2",
            "--jobs",
        ])
        .arg(jobs.to_string())
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.stdout.is_empty());
    out.stdout
}

#[test]
fn parallel_sweeps_print_what_a_serial_run_prints() {
    for format in ["json", "table"] {
        let serial = sim(1, &["--format", format]);
        for jobs in [2, 5] {
            assert!(
                sim(jobs, &["--format", format]) == serial,
                "--jobs {jobs} --format {format} differs from --jobs 1"
            );
        }
    }
    let study = ["--loss", "0,5", "--burst", "0,3", "--format", "json"];
    assert!(sim(3, &study) == sim(1, &study), "the loss study differs");
}
