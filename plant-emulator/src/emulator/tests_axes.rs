//! The two-spool valve: uncoupled, each axis equals a one-spool emulator bit for bit; with the
//! shared supply, both integrate at the drooped pressure its parameter gives; the axis count's
//! configuration and commands of the wrong axis count.

use super::*;
use can_protocol::codec::{PilotCommand, PilotCommand2};
use can_protocol::scale::quantise_pilot;
use std::path::Path;
use valve_model::ValveParams;

const RATE_HZ: f64 = 2000.0;

fn cfg(axes: usize, resistance_pa_s_m3: f64) -> EmulatorConfig {
    EmulatorConfig {
        rate_hz: Some(RATE_HZ),
        axes,
        supply_coupling: SupplyCoupling { resistance_pa_s_m3 },
        ..EmulatorConfig::default()
    }
}

/// Two command sequences that move the spools differently (and saturate now and then).
fn u_of(k: u64) -> [f64; 2] {
    let t = k as f64;
    [
        quantise_pilot((12.0 * (t * 0.2).sin()).clamp(-10.0, 10.0)),
        quantise_pilot(-7.0 * (t * 0.13).cos()),
    ]
}

fn cmd1(k: u64, u: f64) -> PilotCommand {
    PilotCommand::new(k as u32, true, u).unwrap()
}

#[test]
fn uncoupled_spools_equal_two_one_spool_valves_bit_for_bit() {
    let mut two = Emulator::new(cfg(2, 0.0)).unwrap();
    let mut one = [
        Emulator::new(cfg(1, 0.0)).unwrap(),
        Emulator::new(cfg(1, 0.0)).unwrap(),
    ];
    assert_eq!((two.axes(), two.supply_stats()), (2, None));
    for k in 0..600u64 {
        let r2 = two.on_sync(k as u32).unwrap();
        let r = [
            one[0].on_sync(k as u32).unwrap(),
            one[1].on_sync(k as u32).unwrap(),
        ];
        let both = r2
            .feedback2
            .expect("a 2-spool valve answers with ValveFeedback2");
        assert_eq!(
            both.position_raw,
            [r[0].feedback.position_raw, r[1].feedback.position_raw],
            "cycle {k}"
        );
        assert_eq!(both.state, r[0].feedback.state);
        assert_eq!(r2.feedback, r[0].feedback);
        assert_eq!(r2.pressures, r[0].pressures);
        assert!(r[0].feedback2.is_none());
        // the hold logic too: no command in cycles 100..103, one late in 200
        if (100..103).contains(&k) {
            continue;
        }
        let u = u_of(if k == 200 { k - 1 } else { k });
        let c = if k == 200 { k - 1 } else { k };
        let outcome = two.on_command2(&PilotCommand2::new(c, true, u).unwrap());
        assert_eq!(outcome, one[0].on_command(&cmd1(c, u[0])), "cycle {k}");
        assert_eq!(outcome, one[1].on_command(&cmd1(c, u[1])), "cycle {k}");
    }
    let (c2, c1) = (two.counters(), one[0].counters());
    assert_eq!(
        (c2.commands_on_time, c2.commands_late, c2.commands_missing),
        (c1.commands_on_time, c1.commands_late, c1.commands_missing)
    );
    assert_eq!(c2.commands_late, 1);
    assert!(c2.commands_missing >= 3);
}

#[test]
fn a_shared_supply_droops_with_the_spools_total_flow_as_its_parameter_says() {
    let nominal = cfg(2, 0.0).plant.params;
    // R_s such that one spool at 5 V (no load) takes 20 % of P_s
    let r_s = 0.2 * nominal.supply_pa / nominal.load_flow_m3_s(0.0, 5.0);
    let mut coupled = Emulator::new(cfg(2, r_s)).unwrap();
    let mut free = Emulator::new(cfg(2, 0.0)).unwrap();
    let mut differs = false;
    let mut lowest = f64::INFINITY;
    for k in 0..400u64 {
        // the flows at the start of the cycle Sync(k) integrates, at the nominal P_s
        let flow: f64 = (0..2)
            .map(|i| {
                let p = coupled.plant_of(i).unwrap();
                nominal
                    .load_flow_m3_s(p.state().load_pressure_pa, p.pilot_acting_v())
                    .abs()
            })
            .sum();
        let r = coupled.on_sync(k as u32).unwrap();
        let f = free.on_sync(k as u32).unwrap();
        if k > 0 {
            let s = coupled.supply_stats().expect("coupled");
            let expected = (nominal.supply_pa - r_s * flow).max(nominal.return_pa);
            assert_eq!(s.last_pa, expected, "cycle {k}");
            assert_eq!(s.cycles, k);
            lowest = lowest.min(expected);
            // the supply sensor reports it, at the bus's 1 kPa
            assert_eq!(
                f64::from(r.pressures.supply_raw),
                (expected / 1e3).round(),
                "cycle {k}"
            );
        }
        differs |= r.feedback2 != f.feedback2;
        let u = u_of(k);
        coupled.on_command2(&PilotCommand2::new(k, true, u).unwrap());
        free.on_command2(&PilotCommand2::new(k, true, u).unwrap());
    }
    let s = coupled.supply_stats().unwrap();
    assert_eq!(
        (s.resistance_pa_s_m3, s.nominal_pa),
        (r_s, nominal.supply_pa)
    );
    assert_eq!(s.min_pa, lowest);
    assert!(s.min_pa < 0.9 * nominal.supply_pa, "{s:?}");
    assert!(differs, "the coupling changed nothing");
    // uncoupled, the supply sensor reads the nominal P_s
    assert_eq!(
        free.on_sync(400).unwrap().pressures.supply_pa(),
        nominal.supply_pa
    );
}

#[test]
fn commands_of_the_other_axis_count_are_refused_and_counted() {
    let mut two = Emulator::new(cfg(2, 0.0)).unwrap();
    two.on_sync(0).unwrap();
    assert_eq!(two.on_command(&cmd1(0, 1.0)), CommandOutcome::WrongAxes);
    let mut one = Emulator::new(cfg(1, 0.0)).unwrap();
    one.on_sync(0).unwrap();
    let c2 = PilotCommand2::new(0, true, [1.0, 1.0]).unwrap();
    assert_eq!(one.on_command2(&c2), CommandOutcome::WrongAxes);
    assert_eq!(two.counters().commands_wrong_axes, 1);
    assert_eq!(one.counters().commands_wrong_axes, 1);
    assert_eq!(two.state(), ValveState::Disabled);
    // the 3-bit cycle: a command 1..4 cycles late is late, the current one on time
    for k in 1..=8u64 {
        two.on_sync(k as u32).unwrap();
    }
    for late in 1..=4u64 {
        let c = PilotCommand2::new(8 - late, true, [1.0, 1.0]).unwrap();
        assert_eq!(two.on_command2(&c), CommandOutcome::Late, "{late} late");
    }
    let c = PilotCommand2::new(8, true, [1.0, 1.0]).unwrap();
    assert_eq!(two.on_command2(&c), CommandOutcome::OnTime);
}

#[test]
fn the_axis_count_and_the_coupling_are_configured_and_checked_by_name() {
    let origin = Path::new("plant.toml");
    let ok = EmulatorConfig::parse(
        "axes = 2\n[supply_coupling]\nresistance_pa_s_m3 = 1e12\n",
        origin,
    )
    .unwrap();
    assert_eq!((ok.axes, ok.supply_coupling.resistance_pa_s_m3), (2, 1e12));
    assert_eq!(EmulatorConfig::default().axes, 1);
    assert!(!EmulatorConfig::default().supply_coupling.is_on());
    for (text, field) in [
        ("axes = 3\n", "`axes`"),
        ("axes = 0\n", "`axes`"),
        (
            "[supply_coupling]\nresistance_pa_s_m3 = -1.0\n",
            "`supply_coupling.resistance_pa_s_m3`",
        ),
        (
            "axes = 2\n[device]\nprofile = \"cia408\"\nnode_id = 127\n",
            "`device.node_id`",
        ),
    ] {
        let e = EmulatorConfig::parse(text, origin).unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("plant.toml"), "{text}: {e}");
    }
}

#[test]
fn a_spool_with_its_own_parameters_integrates_them_and_the_other_keeps_the_valves() {
    let lp = ValveParams {
        mass_kg: 0.6,
        spring_n_m: 12_000.0,
        ..ValveParams::TABLE_2
    };
    let mut two_cfg = cfg(2, 0.0);
    two_cfg
        .spools
        .insert("1".into(), SpoolSection { params: Some(lp) });
    two_cfg.validate(Path::new("plant.toml")).unwrap();
    assert_eq!(two_cfg.spool_params(), vec![ValveParams::TABLE_2, lp]);
    let mut two = Emulator::new(two_cfg).unwrap();
    let mut lone_lp = cfg(1, 0.0);
    lone_lp.plant.params = lp;
    let mut one = [
        Emulator::new(cfg(1, 0.0)).unwrap(),
        Emulator::new(lone_lp).unwrap(),
    ];
    let mut differs = false;
    for k in 0..400u64 {
        let both = two.on_sync(k as u32).unwrap().feedback2.unwrap();
        let r = one
            .each_mut()
            .map(|e| e.on_sync(k as u32).unwrap().feedback);
        // each spool is the 1-spool valve of its own parameters, bit for bit
        assert_eq!(
            both.position_raw,
            [r[0].position_raw, r[1].position_raw],
            "cycle {k}"
        );
        differs |= both.position_raw[0] != both.position_raw[1];
        let u = [u_of(k)[0]; 2];
        two.on_command2(&PilotCommand2::new(k, true, u).unwrap());
        for e in &mut one {
            e.on_command(&cmd1(k, u[0]));
        }
    }
    assert!(differs, "the same pilot moved both spools alike");
}

#[test]
fn a_spools_parameters_are_checked_by_field() {
    let origin = Path::new("plant.toml");
    let ok = EmulatorConfig::parse("axes = 2\n[spools.1.params]\nmass_kg = 0.6\n", origin).unwrap();
    assert_eq!(ok.spool_plant(1).params.mass_kg, 0.6);
    assert_eq!(
        ok.spool_plant(1).params.area_m2,
        ValveParams::TABLE_2.area_m2
    );
    assert_eq!(ok.spool_plant(0).params, ok.plant.params);
    for (text, field) in [
        ("axes = 2\n[spools.2.params]\n", "`spools.2`"),
        ("[spools.1.params]\nmass_kg = 0.6\n", "`spools.1`"),
        ("axes = 2\n[spools.hp.params]\n", "`spools.hp`"),
        (
            "axes = 2\n[spools.1.params]\nmass_kg = -1.0\n",
            "`spools.1.params`",
        ),
        ("axes = 2\n[spools.1]\nmass_kg = 1.0\n", "mass_kg"),
        (
            "axes = 2\n[supply_coupling]\nresistance_pa_s_m3 = 1e12\n[spools.1.params]\nsupply_pa = 4e6\n",
            "`spools.1.params.supply_pa`",
        ),
        (
            "[faults.stuck_lvdt]\naxis = 1\n",
            "`faults.stuck_lvdt.axis`",
        ),
    ] {
        let e = EmulatorConfig::parse(text, origin).unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("plant.toml"), "{text}: {e}");
    }
    // written out (the run log's record), a valve without own spools says nothing of them
    let text = toml::to_string(&EmulatorConfig::default()).unwrap();
    assert!(!text.contains("spools"), "{text}");
}
