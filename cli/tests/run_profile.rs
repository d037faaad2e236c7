//! `spoolbench run --profile` and `spoolbench demo --profile` for the CANopen profiles, through
//! the CLI: a private bench whose daemon is the master of the emulator's CiA 408 valve or CiA
//! 401 module; the run completes and its log names the profile and its EDS. The processes are
//! the release build (done by the test; `SPOOLBENCH_TEST_BIN_DIR` points at another).

mod support;
use support::{bin_dir, scratch};

use std::process::Command;
use std::sync::Mutex;

static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn run_with_a_canopen_profile_completes_and_logs_the_profile() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    for (profile, eds) in [("cia408", "cia408_valve.eds"), ("cia401", "cia401_io.eds")] {
        let dir = scratch(&format!("run-profile-{profile}"));
        let out = Command::new(bin_dir().join("spoolbench"))
            .current_dir(&dir)
            .args([
                "run",
                "--profile",
                profile,
                "--controller",
                "C3",
                "--rate",
                "1000",
            ])
            .args(["--delay", "1", "--duration", "1", "--name", "co"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        // exit 0 (pass) or 1 (a verdict short of pass on a loaded host), never an error
        assert!(matches!(out.status.code(), Some(0 | 1)), "{profile}: {err}");
        assert!(err.contains("run co: completed"), "{profile}: {err}");
        let run = mcap_log::read_run(&dir.join("runs").join("co.mcap")).unwrap();
        assert!(run.completeness.is_complete(), "{profile}");
        let meta = run.metadata.as_ref().unwrap();
        assert_eq!(meta.extra["device_profile"], profile);
        assert!(meta.extra["device_eds"].contains(eds), "{profile}");
        assert!(
            run.cycles.iter().any(|c| c.enabled),
            "{profile}: the loop closed"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn demo_with_a_canopen_profile_runs_every_controller() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    for profile in ["cia408", "cia401"] {
        let dir = scratch(&format!("demo-profile-{profile}"));
        let out = Command::new(bin_dir().join("spoolbench"))
            .current_dir(&dir)
            .args([
                "demo",
                "--profile",
                profile,
                "--delay",
                "1",
                "--duration",
                "0.5",
            ])
            .output()
            .unwrap();
        let (stdout, err) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "{profile}: {stdout}\n{err}"
        );
        assert!(
            stdout.contains(&format!("profile {profile}")),
            "{profile}: {stdout}"
        );
        // a CANopen demo refuses a delay other than 1, by name
        let bad = Command::new(bin_dir().join("spoolbench"))
            .current_dir(&dir)
            .args([
                "demo",
                "--profile",
                profile,
                "--delay",
                "0.5",
                "--duration",
                "0.5",
            ])
            .output()
            .unwrap();
        assert!(!bad.status.success());
        assert!(String::from_utf8_lossy(&bad.stderr).contains("use --delay 1"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
