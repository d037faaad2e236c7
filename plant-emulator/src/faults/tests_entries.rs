//! Several `stuck_lvdt` / `noise` entries: both TOML forms, each entry on its own spool and
//! window, the rules (capacity, overlaps, indexed field names), and one-entry plans unchanged.

use std::path::Path;

use can_protocol::codec::{Message, PilotCommand2};
use can_protocol::scale::{quantise_pilot, POSITION_LSB_M};

use super::*;
use crate::emulator::{Emulator, EmulatorConfig};

fn plan(text: &str) -> FaultPlan {
    FaultPlan::parse(text, Path::new("f.toml")).unwrap()
}

fn plan_err(text: &str) -> String {
    FaultPlan::parse(text, Path::new("f.toml"))
        .unwrap_err()
        .to_string()
}

fn stuck(from_cycle: u64, cycles: Option<u64>, axis: usize) -> StuckLvdtFault {
    StuckLvdtFault {
        from_cycle,
        cycles,
        axis,
    }
}

#[test]
fn a_table_and_an_array_of_tables_both_parse() {
    let one = stuck(5, None, 1);
    for text in [
        "[stuck_lvdt]\nfrom_cycle = 5\naxis = 1\n",
        "stuck_lvdt = { from_cycle = 5, axis = 1 }\n",
        "[[stuck_lvdt]]\nfrom_cycle = 5\naxis = 1\n",
    ] {
        assert_eq!(&*plan(text).stuck_lvdt, &[one], "{text}");
    }
    let two = [stuck(5, Some(10), 0), stuck(7, None, 1)];
    for text in [
        "[[stuck_lvdt]]\nfrom_cycle = 5\ncycles = 10\n[[stuck_lvdt]]\nfrom_cycle = 7\naxis = 1\n",
        "stuck_lvdt = [{ from_cycle = 5, cycles = 10 }, { from_cycle = 7, axis = 1 }]\n",
    ] {
        let p = plan(text);
        assert_eq!(&*p.stuck_lvdt, &two, "{text}");
        assert!(p.noise.is_empty() && !p.is_empty());
    }
    let p = plan("[[noise]]\nstd_m = 1e-6\n[[noise]]\nstd_m = 2e-6\naxis = 1\n");
    assert_eq!(p.noise.iter().map(|n| n.axis).collect::<Vec<_>>(), [0, 1]);
    assert!(plan("stuck_lvdt = []\n").is_empty());
    // in the emulator's own file, under [faults]
    let cfg = EmulatorConfig::parse(
        "axes = 2\n[[faults.stuck_lvdt]]\naxis = 0\n[[faults.stuck_lvdt]]\naxis = 1\n",
        Path::new("plant.toml"),
    )
    .unwrap();
    assert_eq!(cfg.faults.stuck_lvdt.len(), 2);
}

#[test]
fn a_plan_writes_one_entry_as_a_table_and_several_as_an_array_and_reads_them_back() {
    let single = plan("[stuck_lvdt]\nfrom_cycle = 5\n");
    let text = toml::to_string(&single).unwrap();
    assert!(
        text.contains("[stuck_lvdt]") && !text.contains("[[stuck_lvdt]]"),
        "{text}"
    );
    assert!(!text.contains("noise"), "{text}");
    assert_eq!(plan(&text), single);
    let both = plan("seed = 3\n[[stuck_lvdt]]\naxis = 0\n[[stuck_lvdt]]\naxis = 1\n");
    let text = toml::to_string(&both).unwrap();
    assert!(text.contains("[[stuck_lvdt]]"), "{text}");
    assert_eq!(plan(&text), both);
}

#[test]
fn more_entries_than_the_capacity_are_refused_by_field_and_limit() {
    let five = "[[stuck_lvdt]]\n".repeat(MAX_ENTRIES + 1);
    let e = plan_err(&five);
    assert!(e.contains("`faults.stuck_lvdt`"), "{e}");
    assert!(
        e.contains("5 entries, at most 4") && e.contains("f.toml"),
        "{e}"
    );
    let e = plan_err(&"[[noise]]\nstd_m = 1e-6\n".repeat(7));
    assert!(e.contains("`faults.noise`: 7 entries, at most 4"), "{e}");
    // exactly the capacity is fine
    let four = "[[stuck_lvdt]]\ncycles = 1\n[[stuck_lvdt]]\nfrom_cycle = 1\n".repeat(2);
    let four = four.replacen("[[stuck_lvdt]]\n", "[[stuck_lvdt]]\naxis = 1\n", 2);
    assert_eq!(plan(&four).stuck_lvdt.len(), 4);
}

#[test]
fn overlapping_windows_on_one_spool_are_refused_naming_both() {
    let e =
        plan_err("[[stuck_lvdt]]\nfrom_cycle = 10\ncycles = 20\n[[stuck_lvdt]]\nfrom_cycle = 25\n");
    assert!(
        e.contains("`faults.stuck_lvdt[1]` (cycles 25.. (to the end))")
            && e.contains("`faults.stuck_lvdt[0]` (cycles 10..30)")
            && e.contains("spool 0"),
        "{e}"
    );
    // the third overlaps the first only
    let e = plan_err(
        "[[stuck_lvdt]]\ncycles = 5\n[[stuck_lvdt]]\nfrom_cycle = 10\ncycles = 5\n\
         [[stuck_lvdt]]\nfrom_cycle = 4\ncycles = 2\n",
    );
    assert!(
        e.contains("`faults.stuck_lvdt[2]`") && e.contains("`faults.stuck_lvdt[0]`"),
        "{e}"
    );
    // touching windows, and one window on each spool, are fine
    plan("[[stuck_lvdt]]\ncycles = 10\n[[stuck_lvdt]]\nfrom_cycle = 10\n");
    plan("[[stuck_lvdt]]\naxis = 0\n[[stuck_lvdt]]\naxis = 1\n");
    // noise entries may overlap: they add
    plan("[[noise]]\nstd_m = 1e-6\n[[noise]]\nstd_m = 2e-6\n");
}

#[test]
fn an_entrys_bad_field_is_named_with_its_index() {
    for (text, field) in [
        (
            "[[noise]]\nstd_m = 1e-6\n[[noise]]\nstd_m = -1.0\n",
            "`faults.noise[1].std_m`",
        ),
        (
            "[[noise]]\ncycles = 0\n[[noise]]\n",
            "`faults.noise[0].cycles`",
        ),
        (
            "[[stuck_lvdt]]\naxis = 1\n[[stuck_lvdt]]\ncycles = 0\n",
            "`faults.stuck_lvdt[1].cycles`",
        ),
        ("[noise]\nstd_m = -1.0\n", "`faults.noise.std_m`"),
    ] {
        assert!(plan_err(text).contains(field), "{text}: {}", plan_err(text));
    }
    let p = plan("[[stuck_lvdt]]\naxis = 1\n[[stuck_lvdt]]\naxis = 2\n[[noise]]\naxis = 1\n");
    let e = p.validate_axes(2).unwrap_err().to_string();
    assert!(e.contains("`faults.stuck_lvdt[1].axis` = 2"), "{e}");
    let e = p.validate_axes(1).unwrap_err().to_string();
    assert!(e.contains("`faults.stuck_lvdt[0].axis` = 1"), "{e}");
    let e = EmulatorConfig::parse(
        "[faults]\nnoise = [{ axis = 0 }, { axis = 1 }]\n",
        Path::new("plant.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`faults.noise[1].axis`") && e.contains("plant.toml"),
        "{e}"
    );
}

#[test]
fn malformed_lists_are_errors_not_panics() {
    for text in [
        "stuck_lvdt = 3\n",
        "stuck_lvdt = [1, 2]\n",
        "stuck_lvdt = \"axis 1\"\n",
        "[[stuck_lvdt]]\naxiss = 1\n",
        "noise = [{ std_m = nan }]\n",
    ] {
        assert!(
            FaultPlan::parse(text, Path::new("f.toml")).is_err(),
            "{text}"
        );
    }
    let e = plan_err("[[stuck_lvdt]]\n[[stuck_lvdt]]\naxiss = 1\n");
    assert!(e.contains("axiss") && e.contains("line 3"), "{e}");
    // windows to the largest cycle TOML can write: no overflow
    let big = i64::MAX;
    let e = plan_err(&format!(
        "[[stuck_lvdt]]\nfrom_cycle = {big}\ncycles = {big}\n[[stuck_lvdt]]\nfrom_cycle = {big}\n"
    ));
    assert!(e.contains("overlaps"), "{e}");
}

/// Runs a 2-spool emulator with moving spools for `cycles`, the plan's valve faults applied to
/// its feedback frames: per cycle, the clean positions and the ones sent.
fn two_spool_frames(faults: &str, cycles: u64) -> (Vec<[i32; 2]>, Vec<[i32; 2]>, ValveFaults) {
    let text = format!("rate_hz = 2000.0\naxes = 2\n{faults}");
    let cfg = EmulatorConfig::parse(&text, Path::new("plant.toml")).unwrap();
    let mut vf = ValveFaults::new(cfg.faults);
    let mut emu = Emulator::new(cfg).unwrap();
    let (mut clean, mut sent) = (vec![], vec![]);
    for k in 0..cycles {
        let reply = emu.on_sync(k as u32).unwrap();
        clean.push(reply.feedback2.unwrap().position_raw);
        match vf.feedback_message(k, &reply) {
            Message::ValveFeedback2(both) => sent.push(both.position_raw),
            other => panic!("cycle {k}: {other:?}"),
        }
        let t = k as f64;
        let u = [
            quantise_pilot(8.0 * (t * 0.05).sin()),
            quantise_pilot(-6.0 * (t * 0.03).cos()),
        ];
        emu.on_command2(&PilotCommand2::new(k, true, u).unwrap());
    }
    (clean, sent, vf)
}

#[test]
fn an_array_of_two_stuck_lvdts_freezes_both_spools_over_their_windows() {
    let (clean, sent, vf) = two_spool_frames(
        "[[faults.stuck_lvdt]]\nfrom_cycle = 100\ncycles = 100\naxis = 0\n\
         [[faults.stuck_lvdt]]\nfrom_cycle = 150\ncycles = 150\naxis = 1\n",
        400,
    );
    let windows = [100..200, 150..300];
    for (k, (c, s)) in clean.iter().zip(&sent).enumerate() {
        for axis in 0..2 {
            let w = &windows[axis];
            let expect = if w.contains(&k) {
                clean[w.start][axis]
            } else {
                c[axis]
            };
            assert_eq!(s[axis], expect, "cycle {k}, axis {axis}");
        }
    }
    // the spools moved while frozen: the freeze is visible in the frames
    for axis in 0..2 {
        let w = windows[axis].clone();
        assert!(
            w.clone().any(|k| clean[k][axis] != clean[w.start][axis]),
            "axis {axis}"
        );
    }
    let st = vf.stats();
    assert_eq!(
        st.lvdt_stuck, 200,
        "frames with either spool frozen: 100..300"
    );
    assert_eq!(
        [st.by_axis[0].lvdt_stuck, st.by_axis[1].lvdt_stuck],
        [100, 150]
    );
}

#[test]
fn two_windows_on_one_spool_freeze_it_twice_at_their_own_readings() {
    let (clean, sent, vf) = two_spool_frames(
        "[faults]\nstuck_lvdt = [{ from_cycle = 50, cycles = 50 }, { from_cycle = 100, cycles = 80 },\
         { from_cycle = 250 }]\n",
        320,
    );
    for (k, (c, s)) in clean.iter().zip(&sent).enumerate() {
        let held = match k {
            50..100 => clean[50][0],
            100..180 => clean[100][0],
            250.. => clean[250][0],
            _ => c[0],
        };
        assert_eq!(*s, [held, c[1]], "cycle {k}");
    }
    assert_ne!(
        clean[50][0], clean[100][0],
        "the second window holds its own reading"
    );
    assert_eq!(vf.stats().by_axis[0].lvdt_stuck, 50 + 80 + 70);
    assert_eq!(vf.stats().by_axis[1].lvdt_stuck, 0);
}

#[test]
fn a_one_entry_plan_gives_the_faults_it_gave_before_lists() {
    // FNV-1a of the positions sent, pinned from the code before lists (one Option per kind)
    let p = plan(
        "seed = 11\n[noise]\nstd_m = 3e-6\naxis = 1\nfrom_cycle = 3\ncycles = 50\n\
         [stuck_lvdt]\nfrom_cycle = 10\ncycles = 20\naxis = 0\n",
    );
    let mut vf = ValveFaults::new(p);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for k in 0..100u64 {
        let mut raw = [37 * k as i32 - 900, 2000 - 41 * k as i32];
        vf.apply_positions(k, &mut raw);
        for b in raw.iter().flat_map(|r| r.to_le_bytes()) {
            h = (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }
    assert_eq!(h, 0xc047_2700_452e_ffb7);
    let st = vf.stats();
    assert_eq!((st.lvdt_stuck, st.noisy), (20, 50));
}

/// The noise `vf` adds to a spool held at 0, per cycle, in m.
fn noise_of(vf: &mut ValveFaults, n: u64) -> Vec<[f64; 2]> {
    (0..n)
        .map(|k| {
            let mut raw = [0, 0];
            vf.apply_positions(k, &mut raw);
            raw.map(|r| f64::from(r) * POSITION_LSB_M)
        })
        .collect()
}

#[test]
fn noise_entries_add_each_with_its_own_draws() {
    let n = 20_000;
    let first = "seed = 9\n[[noise]]\nstd_m = 3e-6\n";
    let alone = noise_of(&mut ValveFaults::new(plan(first)), n);
    // a second entry on the other spool leaves the first one's draws as they were
    let other = format!("{first}[[noise]]\nstd_m = 4e-6\naxis = 1\n");
    let mut vf = ValveFaults::new(plan(&other));
    let with_other = noise_of(&mut vf, n);
    assert!(alone.iter().zip(&with_other).all(|(a, b)| a[0] == b[0]));
    assert!(with_other.iter().filter(|x| x[1] != 0.0).count() > (n as usize) / 2);
    assert_eq!(vf.stats().noisy, n, "frames, not entries");
    assert_eq!(
        [vf.stats().by_axis[0].noisy, vf.stats().by_axis[1].noisy],
        [n, n]
    );
    // on the same spool they add: variances sum (3^2 + 4^2 = 5^2), and the draws differ
    let same = format!("{first}[[noise]]\nstd_m = 4e-6\n");
    let both = noise_of(&mut ValveFaults::new(plan(&same)), n);
    let sd = (both.iter().map(|x| x[0] * x[0]).sum::<f64>() / n as f64).sqrt();
    assert!((sd / 5e-6 - 1.0).abs() < 0.03, "sd {sd}");
    let twice = format!("{first}[[noise]]\nstd_m = 3e-6\n");
    let doubled = noise_of(&mut ValveFaults::new(plan(&twice)), n);
    assert!(doubled.iter().zip(&alone).any(|(d, a)| d[0] != 2.0 * a[0]));
}

#[test]
fn an_emulator_config_with_lists_writes_out_and_reads_back() {
    // as `spoolbench run --faults` hands a plan to the emulator: in its config, other fault
    // tables after the array
    let text = "axes = 2\n[faults]\nseed = 4\n[[faults.stuck_lvdt]]\naxis = 1\n\
                [[faults.stuck_lvdt]]\ncycles = 3\n[faults.crash]\nat_cycle = 9\n\
                [faults.noise]\nstd_m = 1e-6\n";
    let cfg = EmulatorConfig::parse(text, Path::new("plant.toml")).unwrap();
    let written = toml::to_string(&cfg).unwrap();
    let back = EmulatorConfig::parse(&written, Path::new("again.toml")).unwrap();
    assert_eq!(back.faults, cfg.faults, "{written}");
    assert_eq!(back.faults.stuck_lvdt.len(), 2);
    assert_eq!(back.faults.crash.map(|c| c.at_cycle), Some(9));
}
