//! `spoolbench sim --timing-from` on bench runs of the CANopen profiles (the emulator's CiA 408
//! valve, two of them for two spools, its CiA 401 module; plain and with lost TPDOs): each run
//! reproduces offline bit for bit with its recorded timing, and a copy of its log with one thing
//! changed (a measurement, an RPDO's set-point, the plant, the EDS's hash) does not, naming the
//! cycle and the cause.

mod support;
use support::{bin_dir, scratch};

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

use cli::timing_from::{timing_from, TimingFromOutcome};
use mcap_log::{read_run, Direction, FrameFlags, FrameRecord, RunFile};

static SERIAL: Mutex<()> = Mutex::new(());

/// A 2 s run of case 3 at 1 kHz with one period of delay: `args` add the profile, the axes
/// and a fault plan (`faults`, TOML; empty: none). Returns its log, read.
fn bench_run(tag: &str, args: &[&str], faults: &str) -> (PathBuf, RunFile) {
    let dir = scratch(&format!("timing-from-{tag}"));
    let mut cmd = Command::new(bin_dir().join("spoolbench"));
    cmd.current_dir(&dir)
        .args([
            "run",
            "--controller",
            "C1-pred",
            "--rate",
            "1000",
            "--delay",
            "1",
        ])
        .args(["--duration", "2", "--name", tag])
        .args(args);
    if !faults.is_empty() {
        std::fs::write(dir.join("faults.toml"), faults).unwrap();
        cmd.args(["--faults", "faults.toml"]);
    }
    let out = cmd.output().expect("spoolbench run starts");
    let err = String::from_utf8_lossy(&out.stderr);
    // exit 0 (pass) or 1 (a verdict short of pass: a loaded host, a fault), never an error
    assert!(matches!(out.status.code(), Some(0 | 1)), "{tag}: {err}");
    let run = read_run(&dir.join("runs").join(format!("{tag}.mcap")))
        .unwrap_or_else(|e| panic!("{tag}: {e:#}\n{err}"));
    assert!(
        run.cycles.iter().any(|c| c.enabled),
        "{tag}: the loop closed"
    );
    (dir, run)
}

fn reproduced(tag: &str, run: &RunFile) -> TimingFromOutcome {
    let out = timing_from(run).unwrap_or_else(|e| panic!("{tag}: {e:#}"));
    eprintln!("{tag}: {}", out.verdict_line());
    assert!(out.reproduced(), "{tag}: {}", out.verdict_line());
    let cycles = out.axes.iter().map(|(_, o)| o.cycles_matched).min();
    assert_eq!(cycles, Some(run.cycles.len() as u64), "{tag}: every cycle");
    out
}

/// A cycle in the run's second half that, with the cycle before, had every axis's measurement
/// and was enabled (so its measurement can only be the answer to its own SYNC).
fn measured_cycle(run: &RunFile) -> usize {
    let measured = |j: usize| {
        let k = run.cycles[j].cycle;
        run.cycles[j].enabled
            && !run.cycles[j].stale
            && run.cycles[j].position_m.is_finite()
            && run
                .other_axes
                .iter()
                .filter(|c| c.cycle == k)
                .all(|c| !c.stale && c.position_m.is_finite())
    };
    let half = run.cycles.len() / 2;
    (half..run.cycles.len())
        .find(|&j| {
            run.cycles[j - 1].cycle + 1 == run.cycles[j].cycle && measured(j - 1) && measured(j)
        })
        .expect("a measured cycle in the second half")
}

/// The copies with one thing changed, each refused at the cycle it changed (or before, for
/// the plant) with its cause named.
fn damaged_copies_differ(tag: &str, run: &RunFile) {
    // the bench's measurement of one cycle, one step of its scaling off
    let j = measured_cycle(run);
    let k = run.cycles[j].cycle;
    let mut copy = run.clone();
    copy.cycles[j].position_m += 1e-6;
    let d = timing_from(&copy)
        .unwrap()
        .first_difference
        .expect("a difference");
    assert_eq!(d.cycle, k, "{tag}: {d}");
    assert!(d.why.contains("sampled"), "{tag}: {d}");

    // the set-point of the RPDO that carries one cycle's command (the last frame of the
    // command is stamped with the cycle's t_pilot_tx_ns)
    let t = run
        .timing
        .iter()
        .find(|t| t.cycle == k)
        .map(|t| t.hops.t_pilot_tx_ns)
        .expect("the cycle's timing");
    let i = run
        .frames
        .iter()
        .position(|f| f.direction == Direction::Tx && f.t_monotonic_ns == t)
        .expect("the cycle's RPDO");
    let f = &run.frames[i];
    let mut data = f.data().to_vec();
    // CiA 408: control word, set-point; CiA 401: the outputs (the last one of the frame)
    let at = data.len() - 2;
    let raw = i16::from_le_bytes([data[at], data[at + 1]]).wrapping_add(1);
    data[at..].copy_from_slice(&raw.to_le_bytes());
    let mut copy = run.clone();
    copy.frames[i] = FrameRecord::new(
        f.t_monotonic_ns,
        f.direction,
        f.id,
        FrameFlags::default(),
        f.dlc,
        &data,
    )
    .unwrap();
    let d = timing_from(&copy)
        .unwrap()
        .first_difference
        .expect("a difference");
    assert_eq!(d.cycle, k, "{tag}: {d}");
    assert!(d.why.contains("RPDO the daemon sent carries"), "{tag}: {d}");

    // the plant the log describes: a heavier spool is measured otherwise from the start
    let mut copy = run.clone();
    let meta = copy.metadata.as_mut().unwrap();
    let mass = &mut meta.plant_params["emulator"]["plant"]["params"]["mass_kg"];
    *mass = serde_json::json!(mass.as_f64().unwrap() * 1.5);
    let d = timing_from(&copy)
        .unwrap()
        .first_difference
        .expect("a difference");
    assert!(d.why.contains("sampled"), "{tag}: {d}");

    // an EDS whose hash is not the run's is refused by name
    let mut copy = run.clone();
    let meta = copy.metadata.as_mut().unwrap();
    meta.extra
        .insert("device_eds_sha256".into(), "00".repeat(32));
    let e = format!("{:#}", timing_from(&copy).unwrap_err());
    assert!(e.contains("is not the run's"), "{tag}: {e}");
}

#[test]
fn a_cia408_run_reproduces_offline_and_its_damaged_copies_do_not() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let (dir, run) = bench_run("cia408", &["--profile", "cia408"], "");
    reproduced("cia408", &run);
    damaged_copies_differ("cia408", &run);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_two_valve_cia408_run_reproduces_offline_and_its_damaged_copies_do_not() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let args = ["--profile", "cia408", "--axis", "hp", "--axis", "lp:case=2"];
    let (dir, run) = bench_run("cia408-two", &args, "");
    assert_eq!(run.metadata.as_ref().unwrap().run.axes, 2);
    reproduced("cia408-two", &run);
    damaged_copies_differ("cia408-two", &run);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_two_spool_cia401_run_reproduces_offline_and_its_damaged_copies_do_not() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let args = ["--profile", "cia401", "--axis", "hp", "--axis", "lp:case=2"];
    let (dir, run) = bench_run("cia401-two", &args, "");
    reproduced("cia401-two", &run);
    damaged_copies_differ("cia401-two", &run);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cia408_run_with_lost_frames_reproduces_offline() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    // the emulator's transport drops 2 % of what the valve sends (TPDOs among it)
    let faults = "seed = 42\n[loss]\nrate = 0.02\nfrom_cycle = 300\ncycles = 1000\n";
    let (dir, run) = bench_run("cia408-loss", &["--profile", "cia408"], faults);
    let out = reproduced("cia408-loss", &run);
    // the lost TPDOs are cycles the core ran without feedback
    assert!(out.axes[0].1.missed >= 5, "{}", out.verdict_line());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cia408_run_whose_valve_stops_its_tpdos_reproduces_offline() {
    let _s = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    // a device fault: the offline valve stops its TPDOs in the same window
    let faults = "[tpdo_stop]\nfrom_cycle = 800\ncycles = 10\n";
    let (dir, run) = bench_run("cia408-tpdo-stop", &["--profile", "cia408"], faults);
    let out = reproduced("cia408-tpdo-stop", &run);
    assert!(out.axes[0].1.missed >= 10, "{}", out.verdict_line());
    let _ = std::fs::remove_dir_all(&dir);
}
