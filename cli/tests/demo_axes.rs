//! `spoolbench demo` through the CLI (issue 18, item 6): by default both spools of the paper's
//! valve, the HP spool on case 3 and the LP spool on case 2, one row per controller and axis,
//! ValvePressures every 2nd cycle (`[device] pressures_every`) so that 1 kHz fits a real bus;
//! the emulator sends the pressures on even cycles only and the relay counts no frame lost for
//! the cycles between. `--axes 1` is the one-axis demo. The processes are the release build
//! (done by the test; `SPOOLBENCH_TEST_BIN_DIR` points at another).

mod support;
use support::{bin_dir, scratch};

use std::path::PathBuf;
use std::process::Command;

use can_protocol::codec::{decode_unchecked, Message};
use can_protocol::{CanFrame, CanId};
use mcap_log::{read_run, Direction};

/// The bench's frames of a run, decoded, with their direction.
fn messages(run: &mcap_log::RunFile) -> Vec<(Direction, Message)> {
    run.frames
        .iter()
        .filter(|f| !f.extended)
        .filter_map(|f| {
            let id = CanId::standard(u16::try_from(f.id).ok()?).ok()?;
            let frame = CanFrame::new_data(id, f.data()).ok()?;
            Some((f.direction, decode_unchecked(&frame).ok()?.0))
        })
        .collect()
}

#[test]
fn the_demo_runs_both_spools_by_default_and_one_with_axes_1() {
    let dir = scratch("demo-axes");
    let out = Command::new(bin_dir().join("spoolbench"))
        .current_dir(&dir)
        .args(["demo", "--duration", "0.5", "--udp"])
        .output()
        .unwrap();
    let (stdout, err) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    // 0 (every run completed) or 1 (a run failed on a loaded host), never an error
    assert!(matches!(out.status.code(), Some(0 | 1)), "{stdout}\n{err}");
    assert!(
        stdout.contains("both spools of the paper's valve"),
        "{stdout}"
    );
    assert!(
        stdout.contains("axis hp: the HP (inlet) spool on the paper's case 3"),
        "{stdout}"
    );
    assert!(
        stdout.contains("axis lp: the LP (return) spool on a reference of its own, case 2"),
        "{stdout}"
    );
    assert!(
        stdout.contains("both spools, ValvePressures every 2 cycles"),
        "{stdout}"
    );
    // the bus load it prints is the budget's, under the bench's limit
    let load: f64 = stdout
        .split("  bus: ")
        .nth(1)
        .and_then(|s| s.split(" %").next())
        .and_then(|s| s.parse().ok())
        .expect("a bus line");
    assert!(load < 50.0, "{stdout}");
    assert!(
        stdout.contains("reading: C1, C2, C3 are the paper's"),
        "{stdout}"
    );
    for kind in cli::demo::DEMO_CONTROLLERS {
        for axis in ["hp", "lp"] {
            let start = format!("{:<8} | {axis:<4} |", kind.name());
            assert!(
                stdout.lines().any(|l| l.starts_with(&start)),
                "no row {start}: {stdout}"
            );
        }
    }
    let logs: Vec<PathBuf> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .flat_map(|d| std::fs::read_dir(d.unwrap().path()).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(logs.len(), cli::demo::DEMO_CONTROLLERS.len(), "{logs:?}");
    for log in &logs {
        let run = read_run(log).unwrap();
        let meta = run.metadata.as_ref().unwrap();
        assert_eq!(meta.run.axes, 2, "{}", log.display());
        assert_eq!(meta.extra["pressures_every"], "2", "{}", log.display());
        let msgs = messages(&run);
        let pressures: Vec<u8> = msgs
            .iter()
            .filter_map(|m| match m {
                (Direction::Rx, Message::ValvePressures(p)) => Some(p.cycle_low),
                _ => None,
            })
            .collect();
        assert!(!pressures.is_empty(), "{}", log.display());
        // the emulator obeys: pressures on even cycles only (the low 8 bits keep the parity)
        assert!(
            pressures.iter().all(|c| c.is_multiple_of(2)),
            "{pressures:?}"
        );
        let syncs: Vec<u32> = msgs
            .iter()
            .filter_map(|m| match m {
                (Direction::Tx, Message::Sync(s)) => Some(s.cycle),
                _ => None,
            })
            .collect();
        let even_syncs = syncs.iter().filter(|c| c.is_multiple_of(2)).count();
        assert!(pressures.len() <= even_syncs, "{}", log.display());
        // the relay counts the pressures on their own grid: no E2E inconsistency on their
        // stream (1), where every-cycle accounting finds one frame lost by the cycle and none
        // by the alive counter on every frame, and far fewer lost frames than pressures
        let stream1: Vec<&str> = run
            .events
            .iter()
            .filter(|e| e.code.as_str() == "alive_mismatch" && e.text.starts_with("stream 1 "))
            .map(|e| e.text.as_str())
            .collect();
        assert!(stream1.is_empty(), "{}: {stream1:?}", log.display());
        let summary = run.summary.as_ref().unwrap();
        assert!(
            summary.lost_frames < pressures.len() as u64 / 2,
            "{}: {} lost, {} pressures",
            log.display(),
            summary.lost_frames,
            pressures.len()
        );
    }

    // --axes 1: the one-axis demo, pressures every cycle
    let one = Command::new(bin_dir().join("spoolbench"))
        .current_dir(&dir)
        .args(["demo", "--axes", "1", "--duration", "0.5", "--udp"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&one.stdout);
    assert!(matches!(one.status.code(), Some(0 | 1)), "{stdout}");
    assert!(stdout.contains("spoolbench demo: case 3,"), "{stdout}");
    assert!(stdout.contains("ValvePressures every cycle"), "{stdout}");
    assert!(!stdout.contains("| hp"), "{stdout}");
    // bad values are refused before anything starts, by option
    for (args, what) in [
        (vec!["--axes", "3"], "--axes 3"),
        (vec!["--pressures-every", "0"], "--pressures-every"),
    ] {
        let bad = Command::new(bin_dir().join("spoolbench"))
            .current_dir(&dir)
            .arg("demo")
            .args(&args)
            .output()
            .unwrap();
        assert!(!bad.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains(what), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
