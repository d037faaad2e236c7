//! Each unmodelled effect against its analytic behaviour (the lag's and the filter's step
//! responses, the dead band's zero flow, friction's hold below breakaway, seeded noise), the
//! extended integrator against Eq. 1-3 with every effect neutral, and the errors that name keys.

use super::*;
use crate::{PlantConfig, PlantState, SensorNoise, ValvePlant};

const PERIOD_S: f64 = 1e-3;

fn quiet(unmodelled: Unmodelled) -> PlantConfig {
    PlantConfig {
        disturbance: Disturbance::NONE,
        unmodelled,
        ..PlantConfig::default()
    }
}

/// Runs `cycles` of 1 ms with the constant command `u_v` (no delay); calls `each` after every
/// cycle with its end time.
fn hold(plant: &mut ValvePlant, u_v: f64, cycles: u64, mut each: impl FnMut(f64, &ValvePlant)) {
    for k in 0..cycles {
        let t = k as f64 * PERIOD_S;
        plant.advance_cycle(t, PERIOD_S, 0.0, u_v, u_v).unwrap();
        each(t + PERIOD_S, plant);
    }
}

/// Unit step response of a second-order lag, w_n and zeta < 1.
fn second_order_step(wn: f64, zeta: f64, t: f64) -> f64 {
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    1.0 - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin())
}

#[test]
fn all_off_is_the_default_and_selects_the_paper_plant() {
    assert!(Unmodelled::default().is_off());
    assert!(PlantConfig::default().unmodelled.is_off());
    assert!(Unmodelled::OFF.describe().is_empty());
    let cfg: PlantConfig = toml::from_str("max_step_s = 5e-6\n").unwrap();
    assert!(cfg.unmodelled.is_off());
}

#[test]
fn the_pilot_stage_follows_its_second_order_step_response() {
    let stage = PilotStage {
        natural_freq_hz: 100.0,
        damping_ratio: 0.5,
    };
    let mut plant = ValvePlant::new(quiet(Unmodelled {
        pilot_stage: Some(stage),
        ..Unmodelled::OFF
    }))
    .unwrap();
    let wn = std::f64::consts::TAU * stage.natural_freq_hz;
    let u = 0.5;
    let mut worst: f64 = 0.0;
    hold(&mut plant, u, 100, |t, p| {
        let expected = u * second_order_step(wn, stage.damping_ratio, t);
        worst = worst.max((p.pilot_opening_v() - expected).abs());
    });
    assert!(
        worst < 1e-9 * u,
        "pilot stage off its step response by {worst} V"
    );
    // overshoot of a zeta = 0.5 lag is exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %: the response
    // really is second order, and after 100 ms it has settled at the command
    assert!((plant.pilot_opening_v() - u).abs() < 1e-9);
}

#[test]
fn the_lvdt_filters_follow_their_step_responses() {
    for order in [1u8, 2] {
        let filter = LvdtFilter {
            cutoff_hz: 200.0,
            order,
        };
        let mut plant = ValvePlant::new(quiet(Unmodelled {
            lvdt_filter: Some(filter),
            ..Unmodelled::OFF
        }))
        .unwrap();
        // the spool jumps to 1 mm and rests there (static equilibrium, no flow at u = 0)
        let y1 = 1e-3;
        let p = ValveParams::TABLE_2;
        plant.set_state(PlantState {
            position_m: y1,
            velocity_m_s: 0.0,
            load_pressure_pa: p.spring_n_m * y1 / p.area_m2,
        });
        assert_eq!(plant.lvdt_position_m(), 0.0, "the filter has not moved yet");
        let wc = std::f64::consts::TAU * filter.cutoff_hz;
        let mut worst: f64 = 0.0;
        hold(&mut plant, 0.0, 30, |t, p| {
            let expected = y1
                * match order {
                    1 => 1.0 - (-wc * t).exp(),
                    _ => second_order_step(wc, std::f64::consts::FRAC_1_SQRT_2, t),
                };
            worst = worst.max((p.lvdt_position_m() - expected).abs());
            assert!((p.state().position_m - y1).abs() < 1e-15, "the spool moved");
        });
        assert!(worst < 1e-9 * y1, "order {order}: off by {worst} m");
    }
}

#[test]
fn the_dead_band_passes_no_flow_inside_and_shifts_the_command_outside() {
    let band = DeadBand { half_width_v: 0.2 };
    let um = Unmodelled {
        dead_band: Some(band),
        ..Unmodelled::OFF
    };
    assert_eq!(um.dead_band_v(0.2), 0.0);
    assert_eq!(um.dead_band_v(-0.15), 0.0);
    assert!((um.dead_band_v(0.5) - 0.3).abs() < 1e-15);
    assert!((um.dead_band_v(-0.5) + 0.3).abs() < 1e-15);
    let mut plant = ValvePlant::new(quiet(um)).unwrap();
    hold(&mut plant, 0.19, 50, |_, p| {
        assert_eq!(p.state(), PlantState::default(), "flow inside the band");
        assert_eq!(p.pilot_opening_v(), 0.0);
    });
    hold(&mut plant, 0.3, 5, |_, _| {});
    assert!(plant.state().position_m > 0.0, "no flow outside the band");
    assert!((plant.pilot_opening_v() - 0.1).abs() < 1e-15);
}

#[test]
fn friction_holds_the_spool_below_its_breakaway_force() {
    let friction = CoulombFriction { force_n: 5.0 };
    let um = Unmodelled {
        friction: Some(friction),
        ..Unmodelled::OFF
    };
    let pushed = |force_amplitude_n: f64| {
        let mut plant = ValvePlant::new(PlantConfig {
            disturbance: Disturbance {
                force_amplitude_n,
                force_freq_rad_s: 20.0,
                ..Disturbance::NONE
            },
            ..quiet(um)
        })
        .unwrap();
        let mut furthest_m: f64 = 0.0;
        hold(&mut plant, 0.0, 200, |_, p| {
            furthest_m = furthest_m.max(p.state().position_m.abs());
        });
        furthest_m
    };
    // a force that never reaches F_c leaves the spool exactly where it is
    assert_eq!(pushed(0.99 * friction.force_n), 0.0);
    // one that exceeds it moves the spool: at u = 0 the pilot is closed, the oil columns lock
    // it with 4 beta_e A^2 / V_t + k (5.6e7 N/m), so by about (F - F_c) / that at the peak
    let p = ValveParams::TABLE_2;
    let locked_n_m = p.hydraulic_capacitance_inv() * p.area_m2 * p.area_m2 + p.spring_n_m;
    let moved_m = pushed(2.0 * friction.force_n);
    assert!(
        moved_m > 0.5 * friction.force_n / locked_n_m,
        "moved {moved_m} m"
    );
    // and without friction the small force moves it too
    let mut free = ValvePlant::new(PlantConfig {
        disturbance: Disturbance {
            force_amplitude_n: 0.99 * friction.force_n,
            force_freq_rad_s: 20.0,
            ..Disturbance::NONE
        },
        ..quiet(Unmodelled::OFF)
    })
    .unwrap();
    hold(&mut free, 0.0, 200, |_, _| {});
    let mut furthest_m: f64 = 0.0;
    hold(&mut free, 0.0, 1, |_, p| {
        furthest_m = p.state().position_m.abs()
    });
    assert!(furthest_m > 0.0);
}

#[test]
fn lvdt_noise_after_the_filter_has_its_seeded_statistics() {
    let std_m = 1e-6;
    let mut plant = ValvePlant::new(PlantConfig {
        noise: SensorNoise { std_m, seed: 7 },
        ..quiet(Unmodelled {
            lvdt_filter: Some(LvdtFilter {
                cutoff_hz: 500.0,
                order: 2,
            }),
            ..Unmodelled::OFF
        })
    })
    .unwrap();
    let n = 20_000;
    let mut readings = Vec::with_capacity(n);
    hold(&mut plant, 0.0, n as u64, |_, p| {
        readings.push(p.lvdt_position_m())
    });
    let mean = readings.iter().sum::<f64>() / n as f64;
    let var = readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    // the spool rests at 0 and the filter on it: the readings are the noise alone
    assert!(mean.abs() < 4.0 * std_m / (n as f64).sqrt(), "mean {mean}");
    assert!(
        (var.sqrt() / std_m - 1.0).abs() < 0.03,
        "std {}",
        var.sqrt()
    );
    // and a reset replays the same sequence
    plant.reset();
    hold(&mut plant, 0.0, 1, |_, p| {
        assert_eq!(p.lvdt_position_m(), readings[0])
    });
}

#[test]
fn the_extended_integrator_with_neutral_effects_is_eq_1_3() {
    // zero friction and a zero-width dead band take the extended path but change nothing
    let neutral = Unmodelled {
        dead_band: Some(DeadBand { half_width_v: 0.0 }),
        friction: Some(CoulombFriction { force_n: 0.0 }),
        ..Unmodelled::OFF
    };
    let mut paper = ValvePlant::new(PlantConfig::default()).unwrap();
    let mut ext = ValvePlant::new(PlantConfig {
        unmodelled: neutral,
        ..PlantConfig::default()
    })
    .unwrap();
    let p = ValveParams::TABLE_2;
    for k in 0..2000u64 {
        let t = k as f64 * PERIOD_S;
        let u = 0.3 * (20.0 * t).sin() + if k % 6 < 3 { 0.2 } else { -0.2 };
        let u_prev = if k == 0 { 0.0 } else { paper.pilot_acting_v() };
        for plant in [&mut paper, &mut ext] {
            plant
                .advance_cycle(t, PERIOD_S, PERIOD_S / 2.0, u_prev, u)
                .unwrap();
        }
        let (a, b) = (paper.state(), ext.state());
        assert!((a.position_m - b.position_m).abs() < 1e-9 * p.stroke_m);
        assert!((a.load_pressure_pa - b.load_pressure_pa).abs() < 1e-9 * p.supply_pa);
        let t1 = t + PERIOD_S;
        let (ja, jb) = (paper.jerk_m_s3(t1), ext.jerk_m_s3(t1));
        assert!(
            (ja - jb).abs() <= 1e-6 * ja.abs().max(1.0),
            "jerk {ja} vs {jb}"
        );
    }
}

#[test]
fn bad_keys_are_named() {
    let p = ValveParams::TABLE_2;
    let cases = [
        (
            Unmodelled {
                pilot_stage: Some(PilotStage {
                    natural_freq_hz: 0.0,
                    damping_ratio: 0.7,
                }),
                ..Unmodelled::OFF
            },
            "pilot_stage.natural_freq_hz",
        ),
        (
            Unmodelled {
                pilot_stage: Some(PilotStage {
                    natural_freq_hz: 100.0,
                    damping_ratio: f64::NAN,
                }),
                ..Unmodelled::OFF
            },
            "pilot_stage.damping_ratio",
        ),
        (
            Unmodelled {
                lvdt_filter: Some(LvdtFilter {
                    cutoff_hz: 500.0,
                    order: 3,
                }),
                ..Unmodelled::OFF
            },
            "lvdt_filter.order",
        ),
        (
            Unmodelled {
                lvdt_filter: Some(LvdtFilter {
                    cutoff_hz: -1.0,
                    order: 1,
                }),
                ..Unmodelled::OFF
            },
            "lvdt_filter.cutoff_hz",
        ),
        (
            Unmodelled {
                dead_band: Some(DeadBand { half_width_v: 10.0 }),
                ..Unmodelled::OFF
            },
            "dead_band.half_width_v",
        ),
        (
            Unmodelled {
                friction: Some(CoulombFriction { force_n: -1.0 }),
                ..Unmodelled::OFF
            },
            "friction.force_n",
        ),
    ];
    for (um, field) in cases {
        let err = um.validate(&p).unwrap_err();
        assert_eq!(err.field, field);
        let plant_err = ValvePlant::new(quiet(um)).unwrap_err().to_string();
        assert!(plant_err.contains(field), "{plant_err}");
    }
    let err = toml::from_str::<PlantConfig>("[unmodelled.friction]\nforce_newton = 1.0\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("force_newton"), "{err}");
}
