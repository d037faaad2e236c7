//! Properties of the discretised observers and of the law, computed, not asserted constants.

use super::gains::{CascadedLesoGains, PidGains, StandardLesoGains};
use super::*;
use nalgebra::{DMatrix, DVector};
use reference::RefSample;
use timing::RunTiming;
use valve_model::ValveParams;

/// A command path like the bench's: +-10 V in 10 uV steps.
fn actuator() -> Actuator {
    Actuator::new(10.0, 1e-5).unwrap()
}

fn model() -> NominalModel {
    NominalModel::new(&ValveParams::TABLE_2)
}

fn spectral_radius<const N: usize>(m: nalgebra::SMatrix<f64, N, N>) -> f64 {
    // The eigenvalue routine is unreliable for the defective clusters these matrices have;
    // Gelfand's formula on a high power is not.
    let mut p = m;
    for _ in 0..10 {
        p = p * p;
    }
    p.norm().powf(1.0 / 1024.0)
}

/// e^{A T} x0 by RK4 with many small steps, in the observer's scaled coordinates.
fn propagate_rk4(a: &DMatrix<f64>, x0: &DVector<f64>, t: f64, steps: usize) -> DVector<f64> {
    let h = t / steps as f64;
    let mut x = x0.clone();
    for _ in 0..steps {
        let k1 = a * &x;
        let k2 = a * (&x + &k1 * (h / 2.0));
        let k3 = a * (&x + &k2 * (h / 2.0));
        let k4 = a * (&x + &k3 * h);
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    x
}

#[test]
fn discrete_observers_are_stable_at_every_rate_and_delay() {
    let m = model();
    let c1 = observers::cascaded(&m, &CascadedLesoGains::default());
    let c2 = observers::standard(&m, &StandardLesoGains::default());
    for rate_hz in [1000.0, 2000.0, 5000.0, 10_000.0] {
        let t = 1.0 / rate_hz;
        for delay in [0.0, 0.5 * t, t] {
            let d1: DiscreteObserver<3> = DiscreteObserver::new(&c1, t, delay);
            let d2: DiscreteObserver<4> = DiscreteObserver::new(&c2, t, delay);
            // C1's stages are -l_i/eps; C2's slowest error pole is -107 rad/s (see
            // `observers::standard`): the discrete radius is e^{-p T}.
            let slowest_c1 = (-1.0 / 3.3e-4 * t).exp();
            let slowest_c2 = (-107.0 * t).exp();
            let r1 = spectral_radius(d1.transition());
            let r2 = spectral_radius(d2.transition());
            // Gelfand's estimate converges slowly for repeated poles: ask for 80 % of the design
            // decay rate, which a wrong discretisation (or Euler's) misses by far at 1 kHz.
            assert!(r1 < 1.0 && r1 <= slowest_c1.powf(0.8), "{rate_hz}: C1 {r1}");
            assert!(r2 < 1.0 && r2 <= slowest_c2.powf(0.8), "{rate_hz}: C2 {r2}");
        }
    }
}

#[test]
fn matrix_exponential_agrees_with_fine_integration() {
    let m = model();
    for obs in [
        observers::cascaded(&m, &CascadedLesoGains::default()),
        observers::standard(&m, &StandardLesoGains::default()),
    ] {
        let n = obs.a.nrows();
        let s = DMatrix::from_diagonal(&obs.scale);
        let s_inv = DMatrix::from_diagonal(&obs.scale.map(|v| 1.0 / v));
        let a = &s_inv * &obs.a * &s;
        let t = 1e-3;
        let phi = (&a * t).exp();
        for j in 0..n {
            let mut e = DVector::zeros(n);
            e[j] = 1.0;
            let reference = propagate_rk4(&a, &e, t, 20_000);
            let diff = (phi.column(j) - &reference).norm();
            assert!(diff < 1e-9 * (1.0 + reference.norm()), "column {j}: {diff}");
        }
    }
}

#[test]
fn cascaded_observer_is_exact_for_a_ramp_at_any_rate() {
    // A spool moving at constant speed with no command: x2 = v, x3 = 0, and Eq. 9 then needs
    // D = -h1(x2) = h1_coeff * v. The ramp-invariant discretisation gets this exactly.
    let m = model();
    let v_m_s = 0.01;
    for rate_hz in [1000.0, 10_000.0] {
        let t = 1.0 / rate_hz;
        let mut obs: DiscreteObserver<3> = DiscreteObserver::new(
            &observers::cascaded(&m, &CascadedLesoGains::default()),
            t,
            t,
        );
        let mut out = nalgebra::Vector3::zeros();
        for k in 0..(0.05 * rate_hz) as usize {
            out = obs.update(v_m_s * k as f64 * t);
            obs.commit_input(0.0);
        }
        assert!((out[0] - v_m_s).abs() < 1e-9, "{rate_hz}: x2 {}", out[0]);
        assert!(out[1].abs() < 1e-6, "{rate_hz}: x3 {}", out[1]);
        let d = m.h1_coeff * v_m_s;
        assert!(
            (out[2] - d).abs() < 1e-6 * d,
            "{rate_hz}: x4 {} vs {d}",
            out[2]
        );
    }
}

#[test]
fn standard_observer_tracks_the_same_ramp() {
    let m = model();
    let t = 1e-4;
    let mut obs: DiscreteObserver<4> = DiscreteObserver::new(
        &observers::standard(&m, &StandardLesoGains::default()),
        t,
        0.0,
    );
    let mut out = nalgebra::Vector3::zeros();
    for k in 0..1000 {
        out = obs.update(0.01 * k as f64 * t);
        obs.commit_input(0.0);
    }
    assert!((out[0] - 0.01).abs() < 1e-6);
    assert!((out[2] - m.h1_coeff * 0.01).abs() < 1e-4 * m.h1_coeff * 0.01);
}

#[test]
fn law_with_exact_state_commands_the_reference_jerk() {
    // On the trajectory (z1 = z2 = z3 = 0) with exact estimates, h u must equal
    // x1d''' - h1(x2) + (B/m) x3 - D, the feed-forward of Eq. 35.
    let m = model();
    let r = RefSample {
        t_s: 0.3,
        position_m: 0.004,
        vel_m_s: 0.006,
        acc_m_s2: -0.01,
        jerk_m_s3: 0.02,
    };
    let d = 2.0e6;
    let out = backstepping(
        &m,
        &gains::BacksteppingGains::default(),
        r.position_m,
        [r.vel_m_s, r.acc_m_s2, d],
        &r,
    );
    let hu = out.pilot_v * out.h;
    let expected = r.jerk_m_s3 + m.h1_coeff * r.vel_m_s + m.damping_per_mass * r.acc_m_s2 - d;
    assert!((hu - expected).abs() < 1e-9 * expected.abs());
    // And the sign inside h follows the command: a negative command sees P_s + P_Ld.
    let p_ld = m.expected_load_pressure_pa(r.position_m, r.vel_m_s, r.acc_m_s2);
    let expected_h = m.h(p_ld, expected.signum());
    assert_eq!(out.h, expected_h);
}

#[test]
fn pid_freezes_its_integral_while_saturated() {
    let gains = PidGains::default();
    let mut pid = Pid::new(gains, 1e-3, actuator());
    let far = RefSample {
        position_m: 1.0,
        ..RefSample::default()
    };
    for _ in 0..1000 {
        assert_eq!(pid.step(0.0, &far), 10.0);
    }
    // Back at the reference, the output is the integral alone; without the anti-windup it
    // would be ki * 1 m * 1 s = 50 V.
    let here = RefSample::default();
    let u = pid.step(0.0, &here);
    assert!(u.abs() < 1e-9, "{u}");
}

#[test]
fn bad_timing_and_names_are_refused() {
    let p = ValveParams::TABLE_2;
    let run = RunTiming::new(1000.0).unwrap();
    assert_eq!(
        build(ControllerKind::C1, &p, &actuator(), &run, 1.5).unwrap_err(),
        ControllerError::BadDelay(1.5)
    );
    assert!("c1-PRED".parse::<ControllerKind>().is_ok());
    assert!(matches!(
        "C4".parse::<ControllerKind>(),
        Err(ControllerError::UnknownKind(_))
    ));
}

/// A reference that keeps the loop busy: a 5 Hz sine of 2 mm with its derivatives.
fn sine(t_s: f64) -> RefSample {
    let w = 2.0 * std::f64::consts::PI * 5.0;
    let a = 0.002;
    RefSample {
        t_s,
        position_m: a * (w * t_s).sin(),
        vel_m_s: a * w * (w * t_s).cos(),
        acc_m_s2: -a * w * w * (w * t_s).sin(),
        jerk_m_s3: -a * w * w * w * (w * t_s).cos(),
    }
}

/// The nominal model's response over [0, T]: the older command until the delay, the newer
/// after it, by the predictor (its own matrix exponential), from a plant-state estimate.
fn time_update(
    m: &NominalModel,
    period_s: f64,
    delay_s: f64,
    (y, x): (f64, [f64; 3]),
    hu_older: f64,
    hu_newer: f64,
) -> (f64, [f64; 3]) {
    let r = RefSample::default();
    let (y, x, _) = Predictor::new(m, delay_s).predict(y, x, hu_older, &r);
    let (y, x, _) = Predictor::new(m, period_s - delay_s).predict(y, x, hu_newer, &r);
    (y, x)
}

#[test]
fn a_miss_is_the_pure_time_update_of_every_observer() {
    let m = model();
    let p = ValveParams::TABLE_2;
    for kind in [
        ControllerKind::C1,
        ControllerKind::C2,
        ControllerKind::C1Pred,
        ControllerKind::C1Qs,
    ] {
        for (rate_hz, delay) in [(1000.0, 1.0), (2000.0, 0.5), (10_000.0, 0.0)] {
            let run = RunTiming::new(rate_hz).unwrap();
            let t = run.period_s();
            let mut c = build(kind, &p, &actuator(), &run, delay).unwrap();
            let mut plant_y = 0.0;
            let mut hu = [0.0; 2];
            let mut last = (0.0, [0.0; 3]);
            // fresh samples from a made-up spool that follows the reference loosely
            for k in 0..200 {
                let r = sine(k as f64 * t);
                plant_y = 0.9 * plant_y + 0.1 * r.position_m;
                c.step(plant_y, &r);
                hu = [hu[1], observer_input(&c)];
                let e = c.estimates();
                last = (plant_y, [e.vel_m_s, e.acc_m_s2, e.dist_m_s3]);
            }
            // the first miss starts from the last sample; a second from the first prediction
            let mut expected = last;
            for miss in 0..2 {
                expected = time_update(&m, t, delay * t, expected, hu[0], hu[1]);
                let r = sine((200 + miss) as f64 * t);
                let u = c.step_missed(&r).expect("a model to predict with");
                assert!(u.is_finite());
                hu = [hu[1], observer_input(&c)];
                let e = c.estimates();
                let got = [e.vel_m_s, e.acc_m_s2, e.dist_m_s3];
                assert_close(got, expected.1, &format!("{kind} {rate_hz} Hz miss {miss}"));
            }
        }
    }
}

/// [x2, x3, x4] estimates equal to 1e-7 (relative; absolute near zero).
fn assert_close(got: [f64; 3], want: [f64; 3], what: &str) {
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let tol = 1e-7 * w.abs().max(1e-3);
        assert!((g - w).abs() <= tol, "{what} x{}: {g} vs {w}", i + 2);
    }
}

/// The command (times h) the controller committed last, as its observer saw it.
fn observer_input(c: &AnyController) -> f64 {
    match c {
        AnyController::Cascaded(c) => c.observer().last_input(),
        AnyController::Standard(c) => c.observer().last_input(),
        AnyController::Pid(_) => unreachable!("no observer"),
    }
}

#[test]
fn a_skipped_cycle_is_the_time_update_with_the_last_command_held() {
    let m = model();
    let run = RunTiming::new(1000.0).unwrap();
    let t = run.period_s();
    for kind in [ControllerKind::C1, ControllerKind::C2, ControllerKind::C1Qs] {
        let mut c = build(kind, &ValveParams::TABLE_2, &actuator(), &run, 1.0).unwrap();
        let mut hu = [0.0; 2];
        for k in 0..100 {
            let r = sine(k as f64 * t);
            c.step(0.5 * r.position_m, &r);
            hu = [hu[1], observer_input(&c)];
        }
        let e = c.estimates();
        let y = 0.5 * sine(99.0 * t).position_m;
        let once = time_update(
            &m,
            t,
            t,
            (y, [e.vel_m_s, e.acc_m_s2, e.dist_m_s3]),
            hu[0],
            hu[1],
        );
        // the second skipped period has the last command throughout
        let (_, twice) = time_update(&m, t, t, once, hu[1], hu[1]);
        c.skip_cycle();
        c.skip_cycle();
        assert_eq!(observer_input(&c), hu[1], "{kind}: the command stays");
        let e = c.estimates();
        let got = [e.vel_m_s, e.acc_m_s2, e.dist_m_s3];
        assert_close(got, twice, &kind.to_string());
    }
}

#[test]
fn without_a_model_or_a_first_sample_a_miss_holds() {
    let run = RunTiming::new(1000.0).unwrap();
    let p = ValveParams::TABLE_2;
    let r = sine(0.0);
    // C3 has no model: the caller holds its last command
    let mut c3 = build(ControllerKind::C3, &p, &actuator(), &run, 1.0).unwrap();
    c3.step(0.0, &r);
    assert_eq!(c3.step_missed(&r), None);
    // an observer before its first sample has nothing to predict from
    for kind in [ControllerKind::C1, ControllerKind::C2, ControllerKind::C1Qs] {
        let mut c = build(kind, &p, &actuator(), &run, 1.0).unwrap();
        assert_eq!(c.step_missed(&r), None, "{kind}");
        c.skip_cycle();
        assert!(c.estimates().vel_m_s.is_nan(), "{kind}: no estimate yet");
    }
}
