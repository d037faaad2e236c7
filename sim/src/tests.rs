//! Tests of the simulation engine with small controllers of the tests' own (the paper's
//! controllers are exercised in `tests/paper_claims.rs`).

use super::*;
use controllers::Estimates;
use reference::RefSample;

/// Proportional feedback plus velocity feed-forward through the nominal velocity gain.
struct PFeedforward {
    kp_v_m: f64,
    ff_v_per_m_s: f64,
}

impl Controller for PFeedforward {
    fn name(&self) -> &'static str {
        "P+FF"
    }
    fn step(&mut self, position_m: f64, r: &RefSample) -> f64 {
        bus_actuator()
            .apply(self.kp_v_m * (r.position_m - position_m) + self.ff_v_per_m_s * r.vel_m_s)
    }
    fn estimates(&self) -> Estimates {
        Estimates::NONE
    }
    fn reset(&mut self) {}
}

fn pff() -> PFeedforward {
    PFeedforward {
        kp_v_m: 300.0,
        ff_v_per_m_s: 1.0 / ValveParams::TABLE_2.velocity_gain_m_s_v(),
    }
}

/// A command that depends on time only, and claims a disturbance estimate of 0.
struct OpenLoop;

impl Controller for OpenLoop {
    fn name(&self) -> &'static str {
        "open"
    }
    fn step(&mut self, _position_m: f64, r: &RefSample) -> f64 {
        bus_actuator().apply(0.2 * (40.0 * r.t_s).sin())
    }
    fn estimates(&self) -> Estimates {
        Estimates {
            dist_m_s3: 0.0,
            ..Estimates::NONE
        }
    }
    fn reset(&mut self) {}
}

/// Always 0 V, estimate 0.
struct Zero;

impl Controller for Zero {
    fn name(&self) -> &'static str {
        "zero"
    }
    fn step(&mut self, _position_m: f64, _r: &RefSample) -> f64 {
        0.0
    }
    fn estimates(&self) -> Estimates {
        Estimates {
            dist_m_s3: 0.0,
            ..Estimates::NONE
        }
    }
    fn reset(&mut self) {}
}

fn short(case: Case, duration_s: f64) -> SimConfig {
    SimConfig {
        case,
        duration_s: Some(duration_s),
        ..SimConfig::paper(case)
    }
}

#[test]
fn a_p_loop_tracks_case_3_within_the_disturbance_offset() {
    // Velocity feed-forward leaves the disturbance: d2 / A = 45 mm/s of spool velocity, which
    // a 300 V/m loop of gain kp * k_t sqrt(P_s) / A = 67 1/s holds at ~0.67 mm.
    let cfg = short(Case::Three, 2.0);
    let out = Simulation::new(&cfg, pff(), 0).unwrap().run();
    let loop_gain = 300.0 * ValveParams::TABLE_2.velocity_gain_m_s_v();
    let offset_m = 18_000e-9 / ValveParams::TABLE_2.area_m2 / loop_gain;
    assert!(out.metrics.stable, "{out:?}");
    assert!(out.diverged.is_none());
    assert_eq!(out.cycles_run, 20_000);
    let m = out.metrics.max_abs_err_m;
    assert!(
        m > 0.8 * offset_m && m < 1.2 * offset_m,
        "{m} vs {offset_m}"
    );
}

#[test]
fn runs_are_bit_reproducible_and_traced_as_asked() {
    let cfg = SimConfig {
        sensor_noise: SensorNoise {
            std_m: 2e-7,
            seed: 11,
        },
        ..short(Case::Two, 0.3)
    };
    let a = Simulation::new(&cfg, pff(), 10).unwrap().run();
    let b = Simulation::new(&cfg, pff(), 10).unwrap().run();
    assert_eq!(a.trace.len(), 300);
    assert_eq!(a.trace[7].t_s, 70.0 / 10_000.0);
    let bits = |o: &SimOutcome| {
        o.trace
            .iter()
            .map(|s| (s.position_m.to_bits(), s.pilot_v.to_bits()))
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.metrics, b.metrics);
}

#[test]
fn a_full_period_of_delay_shifts_an_open_loop_run_by_exactly_one_cycle() {
    let base = SimConfig {
        disturbance: Disturbance::NONE,
        ..short(Case::One, 0.05)
    };
    let delayed = SimConfig {
        delay_periods: 1.0,
        ..base.clone()
    };
    let a = Simulation::new(&base, OpenLoop, 1).unwrap().run().trace;
    let b = Simulation::new(&delayed, OpenLoop, 1).unwrap().run().trace;
    assert!(a.iter().any(|s| s.position_m != 0.0));
    for k in 0..a.len() - 1 {
        assert_eq!(
            a[k].position_m.to_bits(),
            b[k + 1].position_m.to_bits(),
            "cycle {k}"
        );
    }
}

#[test]
fn true_disturbance_with_no_command_is_the_d2_term_of_eq_5() {
    // With u = 0 and nominal = true params, Eq. 8 leaves D = 4 A beta_e / (m V_t) d2 (the
    // sign the physics gives: flow into the chambers pushes the spool).
    let cfg = SimConfig {
        ..short(Case::Three, 0.2)
    };
    let out = Simulation::new(&cfg, Zero, 1).unwrap().run();
    let p = ValveParams::TABLE_2;
    let gain = p.area_m2 / p.mass_kg * p.hydraulic_capacitance_inv();
    for s in out.trace.iter().step_by(97) {
        let expected = gain * Disturbance::PAPER.flow_m3_s(s.t_s);
        assert!(
            (s.dist_true_m_s3 - expected).abs() < 1e-9 * gain * 1.8e-5,
            "t={}: {} vs {expected}",
            s.t_s,
            s.dist_true_m_s3
        );
    }
    // The metric: an estimate of 0 is a 100 % error.
    assert!((out.metrics.dist_est_err_pct.unwrap() - 100.0).abs() < 1e-9);
}

#[test]
fn a_diverging_loop_stops_early_and_is_unstable() {
    // Positive feedback runs the spool away.
    let cfg = short(Case::Three, 5.0);
    let out = Simulation::new(
        &cfg,
        PFeedforward {
            kp_v_m: -300.0,
            ff_v_per_m_s: 0.0,
        },
        0,
    )
    .unwrap()
    .run();
    assert!(!out.metrics.stable);
    assert!(out.diverged.is_some());
    assert!(out.cycles_run < cfg.cycles());
}

#[test]
fn config_loads_from_toml_and_names_bad_fields() {
    let cfg: SimConfig = toml::from_str(
        "case = 2\ncontroller = \"C2\"\nrate_hz = 2000.0\ndelay_periods = 1.0\n\
         [true_params]\nbulk_modulus_pa = 4.9e8\n",
    )
    .unwrap();
    assert_eq!(cfg.case, Case::Two);
    assert_eq!(cfg.controller, ControllerKind::C2);
    assert_eq!(cfg.true_params.bulk_modulus_pa, 4.9e8);
    assert_eq!(cfg.true_params.mass_kg, 1.05);
    assert_eq!(cfg.nominal_params, ValveParams::TABLE_2);
    let variant: SimConfig = toml::from_str("controller = \"C1-pred\"").unwrap();
    assert_eq!(variant.controller.name(), "C1-pred");
    let back: SimConfig = toml::from_str(&toml::to_string(&variant).unwrap()).unwrap();
    assert_eq!(back, variant);
    let err = toml::from_str::<SimConfig>("controller = \"C9\"").unwrap_err();
    assert!(err.to_string().contains("C9"), "{err}");
    let err = toml::from_str::<SimConfig>("rate = 5.0").unwrap_err();
    assert!(err.to_string().contains("rate"), "{err}");
    let bad = SimConfig {
        delay_periods: 1.5,
        ..SimConfig::default()
    };
    let err = Simulation::new(&bad, Zero, 0).err().unwrap();
    assert!(err.to_string().contains("delay_periods"), "{err}");
    let bad = SimConfig {
        plant_step_s: -1.0,
        ..SimConfig::default()
    };
    let err = Simulation::new(&bad, Zero, 0).err().unwrap();
    assert!(err.to_string().contains("plant_step_s"), "{err}");
}

#[test]
fn a_stimulus_from_toml_is_the_reference_and_its_length_the_runs() {
    let cfg: SimConfig = toml::from_str(
        "controller = \"C3\"\nrate_hz = 1000.0\n[stimulus]\nkind = \"step\"\namplitude_m = 3e-4\n",
    )
    .unwrap();
    let built = cfg.trajectory().unwrap();
    let stimulus = built.stimulus().expect("the stimulus, not the case");
    assert_eq!(cfg.duration_s(), stimulus.duration_s());
    assert_eq!(
        cfg.cycles(),
        (stimulus.duration_s() * 1000.0).round() as u64
    );
    let out = run(&cfg, 1).unwrap();
    let peak = out
        .trace
        .iter()
        .map(|s| s.ref_position_m)
        .fold(0.0, f64::max);
    assert!((peak - 3e-4).abs() < 1e-15, "{peak}");
    assert_eq!(back_and_forth(&cfg), cfg);
    // beyond the nominal valve's stroke, or above what the rate carries: named at validation
    let err = toml::from_str::<SimConfig>("[stimulus]\nkind = \"step\"\namplitude_m = 7e-3\n")
        .unwrap()
        .validate()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("amplitude_m") && err.contains("stroke"),
        "{err}"
    );
    let err = toml::from_str::<SimConfig>(
        "rate_hz = 1000.0\n[stimulus]\nkind = \"sine_dwells\"\namplitude_m = 1e-4\nfrequencies_hz = [1, 200]\n",
    )
    .unwrap()
    .validate()
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("frequencies_hz[1]") && err.contains("100 Hz"),
        "{err}"
    );
    let err = toml::from_str::<SimConfig>("[stimulus]\nkind = \"step\"\namplitude = 7e-3\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("amplitude"), "{err}");
}

fn back_and_forth(cfg: &SimConfig) -> SimConfig {
    toml::from_str(&toml::to_string(cfg).unwrap()).unwrap()
}

#[test]
fn every_controller_brings_an_offset_spool_back() {
    // Case 4 holds x1d = 0 until t = 10 s: start the spool 1 mm off and let each controller
    // bring it back, at the paper's 10 kHz and at the bench's 1 kHz with a full period of delay.
    for (controller, rate_hz, delay) in [
        (ControllerKind::C1, 10_000.0, 0.0),
        (ControllerKind::C2, 10_000.0, 0.0),
        (ControllerKind::C3, 10_000.0, 0.0),
        (ControllerKind::C1Qs, 1000.0, 1.0),
        (ControllerKind::C1Pred, 1000.0, 1.0),
    ] {
        let kind = controller;
        let cfg = SimConfig {
            controller,
            rate_hz,
            delay_periods: delay,
            duration_s: Some(0.4),
            initial_offset_m: 1e-3,
            // Without d2, whose steady offset on C2 and C3 is the reproduction table's business.
            disturbance: valve_model::Disturbance {
                flow_amplitude_mm3_s: 0.0,
                ..valve_model::Disturbance::PAPER
            },
            ..SimConfig::paper(Case::Four)
        };
        let c = cfg.build_controller().unwrap();
        let out = Simulation::new(&cfg, c, 1).unwrap().run();
        let last = out.trace.last().unwrap();
        // PID's loop gain (kp * 0.22 m/s/V = 67 1/s) leaves e^{-67 * 0.4} of the offset. C1-pred
        // at 1 kHz keeps a lightly damped ~17 rad/s mode (the backstepping law cancels a
        // hydraulic stiffness the 1 kHz loop cannot see; C1-qs exists for that): it only has
        // to have shrunk the offset by half.
        let limit_m = if kind == ControllerKind::C1Pred {
            0.5e-3
        } else {
            20e-6
        };
        assert!(out.diverged.is_none(), "{kind}: {:?}", out.diverged);
        assert!(
            last.position_m.abs() < limit_m,
            "{kind}: {} m",
            last.position_m
        );
    }
}

#[test]
fn the_bus_actuator_is_a_valid_one_and_the_valves_range() {
    let a = bus_actuator();
    assert_eq!(Actuator::new(a.limit_v, a.resolution_v), Ok(a));
    // the bus carries exactly the valve's pilot range: no command is cut by the valve alone
    assert_eq!(a.limit_v, ValveParams::TABLE_2.pilot_limit_v);
    assert_eq!(a.apply(a.limit_v), a.limit_v);
}

#[test]
fn the_spoolbench_profile_is_the_bus_actuator() {
    assert_eq!(
        profile_actuator(&DeviceProfile::spoolbench()),
        Ok(bus_actuator())
    );
}

#[test]
fn each_profile_quantises_what_the_loop_sees_and_sends() {
    use can_protocol::profile::Profile;
    for profile in [Profile::Cia408, Profile::Cia401] {
        let device = DeviceProfile::of(profile);
        let cfg = SimConfig {
            case: Case::Three,
            controller: ControllerKind::C3,
            rate_hz: 1000.0,
            delay_periods: 1.0,
            duration_s: Some(0.5),
            device,
            ..SimConfig::default()
        };
        let out = run(&cfg, 1).unwrap();
        assert!(out.diverged.is_none(), "{profile}: {:?}", out.diverged);
        let (pos, pilot) = (device.position(), device.pilot());
        let mut moved = 0;
        for s in &out.trace {
            // every position seen and every command sent is a raw value of the device
            let raw = pos.to_raw(s.position_m);
            assert_eq!(
                pos.to_physical(raw).to_bits(),
                s.position_m.to_bits(),
                "{profile}"
            );
            let u = pilot.to_raw(s.pilot_v);
            assert_eq!(
                pilot.to_physical(u).to_bits(),
                s.pilot_v.to_bits(),
                "{profile}"
            );
            moved += usize::from(raw != 0);
        }
        assert!(moved > out.trace.len() / 2, "{profile}: the spool moved");
        // a coarser grid than the spoolbench profile's: some positions differ from 0.1 um's
        let fine = run(
            &SimConfig {
                device: DeviceProfile::spoolbench(),
                ..cfg.clone()
            },
            1,
        )
        .unwrap();
        assert_ne!(fine.metrics, out.metrics, "{profile}");
    }
}

fn qs_1khz() -> SimConfig {
    SimConfig {
        controller: ControllerKind::C1Qs,
        rate_hz: 1000.0,
        delay_periods: 1.0,
        duration_s: Some(1.0),
        ..SimConfig::paper(Case::Three)
    }
}

#[test]
fn a_loss_model_that_loses_nothing_changes_nothing() {
    let cfg = qs_1khz();
    let plain = Simulation::new(&cfg, cfg.build_controller().unwrap(), 1)
        .unwrap()
        .run();
    let none = Simulation::new(&cfg, cfg.build_controller().unwrap(), 1)
        .unwrap()
        .with_loss(LossConfig::default())
        .unwrap()
        .run();
    assert_eq!(none.lost_cycles + none.skipped_cycles, 0);
    assert_eq!(plain.trace.len(), none.trace.len());
    for (a, b) in plain.trace.iter().zip(&none.trace) {
        assert_eq!(
            a.position_m.to_bits(),
            b.position_m.to_bits(),
            "t {}",
            a.t_s
        );
        assert_eq!(a.pilot_v.to_bits(), b.pilot_v.to_bits(), "t {}", a.t_s);
    }
    assert_eq!(plain.metrics, none.metrics);
}

#[test]
fn lost_and_skipped_cycles_are_counted_and_a_long_burst_ends_in_the_safe_state() {
    let cfg = qs_1khz();
    let run = |loss| {
        Simulation::new(&cfg, cfg.build_controller().unwrap(), 0)
            .unwrap()
            .with_loss(loss)
            .unwrap()
            .run()
    };
    let lossy = run(LossConfig {
        loss_pct: 2.0,
        skip_pct: 1.0,
        ..LossConfig::default()
    });
    assert!(lossy.lost_cycles > 0 && lossy.skipped_cycles > 0);
    assert_eq!(lossy.safe_state_at_s, None);
    assert_eq!(lossy.cycles_run, cfg.cycles());
    // a burst as long as the hold limit: the safe command at its last cycle
    let burst = run(LossConfig {
        burst_cycles: 10,
        bursts_per_s: 5.0,
        max_misses: 10,
        ..LossConfig::default()
    });
    let at = burst.safe_state_at_s.expect("safe state");
    assert!(burst.cycles_run < cfg.cycles());
    assert_eq!(burst.lost_cycles % 10, 0, "{} lost", burst.lost_cycles);
    assert!(at > 0.0);
}

#[test]
fn a_bad_loss_configuration_is_refused_by_name() {
    let cfg = qs_1khz();
    let err = Simulation::new(&cfg, cfg.build_controller().unwrap(), 0)
        .unwrap()
        .with_loss(LossConfig {
            loss_pct: 120.0,
            ..LossConfig::default()
        })
        .err()
        .unwrap();
    assert!(err.to_string().contains("loss_pct"), "{err}");
}
