//! The measured small-amplitude Bode plot of the valve with C3 (simulation, sine-dwell
//! stimulus, `analysis::frequency_response`) against the frequency response of the linearised
//! loop computed in closed form.
//!
//! The model: Eq. 1-3 linearised about the centre (y = v = P_L = u = 0; Table 2; no
//! disturbance): m v' = A P_L - k y - B v, P_L' = (4 beta_e / V_t) (k_t sqrt(P_s - P_r) u - A v)
//! (the sqrt(P_s - sign(u) P_L) of Eq. 3 has no first-order term in P_L at u = 0). Discretised
//! exactly for the loop's period T and delay delta (u_{k-1} acts over [t_k, t_k + delta), u_k
//! over the rest), closed with C3's PID as `controllers::Pid` computes it (u_k = kp e_k + I_k,
//! I_{k+1} = I_k + ki T e_k, kd = 0), and H(z) = y(z) / r(z) evaluated at z = e^{j w T}: the
//! samples of the reference and of the position at t_k are what the analysis fits too, so the
//! two are the same quantity.
//!
//! Tolerance, per frequency: 0.02 dB + 8.7 q / A_y dB in gain and 0.1 deg + 57.3 q / A_y deg in
//! phase, q = 0.1 um the bus's position quantum and A_y the position's amplitude, at dwells of
//! 1 % of the stroke. The simulation differs from the model by the quantisation of the position
//! (a deterministic error of at most q / 2 per sample, which moves a least-squares fundamental
//! by at most q: a relative q / A_y, i.e. 8.7 q / A_y dB and q / A_y rad), of the pilot (10 uV
//! against ~20 mV), and by the nonlinearity of Eq. 3, which grows with the amplitude and near
//! the hydraulic mode (measured at 1 %: below 0.01 dB to 630 Hz; the 0.02 dB covers it). The
//! crossings: the analysis's (linear in log f between dwells 5 per decade apart) within 0.1 %
//! (-3 dB) and 1 % (-90 deg, where the phase is flat) of the same interpolation of the model
//! at the same frequencies, and within 5 % of the model's exact crossing (measured: 2.4 % for
//! the -3 dB of the 1 kHz loop, the interpolation's own error).

use controllers::gains::PidGains;
use controllers::ControllerKind;
use nalgebra::{Complex, DMatrix, DVector};
use sim::characterise::{offline_loop, plan_jobs, run_jobs, Figures, Test, TestSpec};
use valve_model::ValveParams;

/// Position quantum of the bus, m (`can_protocol::scale`).
const Q_M: f64 = 1e-7;
/// Amplitude of the dwells, % of the stroke (60 um): small enough that Eq. 3's nonlinearity
/// stays below 0.01 dB up to the hydraulic mode (at 5 % it reaches 0.2 dB at 1 kHz, near that
/// mode, where a 12 um motion already takes a quarter of the supply pressure).
const AMP: f64 = 1.0;

/// The linearised closed loop: (A_cl, B_cl, C_cl) with state [y, v, P_L / s_p, u_{k-1}, I_k].
fn closed_loop(p: &ValveParams, g: &PidGains, period_s: f64, delay_s: f64) -> [DMatrix<f64>; 3] {
    let c_h = p.hydraulic_capacitance_inv();
    // P_L scaled by s_p so that the two couplings are of one size (the matrix exponential of a
    // badly scaled matrix loses digits)
    let s_p = (p.mass_kg * c_h).sqrt();
    let a = DMatrix::from_row_slice(
        3,
        3,
        &[
            0.0,
            1.0,
            0.0,
            -p.spring_n_m / p.mass_kg,
            -p.damping_n_s_m / p.mass_kg,
            p.area_m2 * s_p / p.mass_kg,
            0.0,
            -c_h * p.area_m2 / s_p,
            0.0,
        ],
    );
    let b = DVector::from_column_slice(&[
        0.0,
        0.0,
        c_h * p.flow_gain * (p.supply_pa - p.return_pa).sqrt() / s_p,
    ]);
    // exp([[A, b], [0, 0]] tau) = [[e^{A tau}, int_0^tau e^{A s} ds b], [0, 1]]
    let exp_in = |tau: f64| {
        let mut m = DMatrix::zeros(4, 4);
        m.view_mut((0, 0), (3, 3)).copy_from(&(&a * tau));
        m.view_mut((0, 3), (3, 1)).copy_from(&(&b * tau));
        let e = m.exp();
        (
            e.view((0, 0), (3, 3)).into_owned(),
            e.view((0, 3), (3, 1)).into_owned(),
        )
    };
    let (phi, _) = exp_in(period_s);
    let (phi_late, gamma_late) = exp_in(period_s - delay_s);
    let (_, gamma_early) = exp_in(delay_s);
    let g1 = &phi_late * gamma_early; // u_{k-1}
    let g0 = gamma_late; // u_k
    let c = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]);
    let (kp, ki_t) = (g.kp_v_m, g.ki_v_m_s * period_s);
    let mut a_cl = DMatrix::zeros(5, 5);
    a_cl.view_mut((0, 0), (3, 3))
        .copy_from(&(&phi - &g0 * &c * kp));
    a_cl.view_mut((0, 3), (3, 1)).copy_from(&g1);
    a_cl.view_mut((0, 4), (3, 1)).copy_from(&g0);
    a_cl.view_mut((3, 0), (1, 3)).copy_from(&(&c * -kp));
    a_cl[(3, 4)] = 1.0;
    a_cl.view_mut((4, 0), (1, 3)).copy_from(&(&c * -ki_t));
    a_cl[(4, 4)] = 1.0;
    let mut b_cl = DMatrix::zeros(5, 1);
    b_cl.view_mut((0, 0), (3, 1)).copy_from(&(&g0 * kp));
    b_cl[(3, 0)] = kp;
    b_cl[(4, 0)] = ki_t;
    let mut c_cl = DMatrix::zeros(1, 5);
    c_cl[(0, 0)] = 1.0;
    [a_cl, b_cl, c_cl]
}

/// H(e^{j w T}) of the closed loop.
fn response(sys: &[DMatrix<f64>; 3], frequency_hz: f64, period_s: f64) -> Complex<f64> {
    let [a, b, c] = sys;
    let z = Complex::from_polar(1.0, std::f64::consts::TAU * frequency_hz * period_s);
    let n = a.nrows();
    let m = DMatrix::from_fn(n, n, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(a[(i, j)], 0.0)
    });
    let rhs = DMatrix::from_fn(n, 1, |i, _| Complex::new(b[(i, 0)], 0.0));
    let x = m
        .lu()
        .solve(&rhs)
        .expect("z is not a pole on the unit circle");
    (0..n)
        .map(|i| Complex::new(c[(0, i)], 0.0) * x[(i, 0)])
        .sum()
}

/// Where `f(frequency)` crosses `level` first, scanning up from `lo_hz` on a fine log grid,
/// then by bisection.
fn crossing(f: impl Fn(f64) -> f64, level: f64, lo_hz: f64, hi_hz: f64) -> Option<f64> {
    let n = 400;
    let at = |i: usize| lo_hz * (hi_hz / lo_hz).powf(i as f64 / n as f64);
    let i = (1..=n).find(|&i| f(at(i)) <= level)?;
    let (mut a, mut b) = (at(i - 1), at(i));
    for _ in 0..60 {
        let mid = (a * b).sqrt();
        if f(mid) > level {
            a = mid;
        } else {
            b = mid;
        }
    }
    Some((a * b).sqrt())
}

fn check(rate_hz: f64, delay_periods: f64) {
    let period_s = 1.0 / rate_hz;
    let sys = closed_loop(
        &ValveParams::TABLE_2,
        &PidGains::default(),
        period_s,
        delay_periods * period_s,
    );
    // the linear loop is stable (else no frequency response exists)
    let eig = sys[0].complex_eigenvalues();
    assert!(
        eig.iter().all(|l| l.norm() < 1.0),
        "closed loop unstable: {eig}"
    );
    let mut spec = TestSpec::new(Test::FrequencyResponse);
    spec.amplitudes_pct = vec![AMP];
    let lp = offline_loop(ControllerKind::C3, rate_hz, delay_periods);
    let jobs = plan_jobs(&[lp], &[spec]).unwrap();
    let result = run_jobs(&jobs, 1).pop().unwrap().unwrap();
    let Figures::Frequency(measured) = &result.figures else {
        panic!("a dwell stimulus gives a dwell report")
    };
    assert!(!measured.coverage.incomplete);
    let amplitude_m = AMP / 100.0 * ValveParams::TABLE_2.stroke_m;
    let freqs: Vec<f64> = measured.points.iter().map(|p| p.frequency_hz).collect();
    // unwrapped from the lowest frequency, as the analysis does
    let phases = unwrapped_phase(&sys, &freqs, period_s);
    for (p, &phase_deg) in measured.points.iter().zip(&phases) {
        let h = response(&sys, p.frequency_hz, period_s);
        let gain_db = 20.0 * h.norm().log10();
        let rel_q = Q_M / (amplitude_m * h.norm());
        let (tol_db, tol_deg) = (0.02 + 8.7 * rel_q, 0.1 + 57.3 * rel_q);
        let (g, ph) = (p.gain_db.unwrap(), p.phase_deg.unwrap());
        assert!(
            (g - gain_db).abs() <= tol_db,
            "{rate_hz} Hz loop, delay {delay_periods}, at {} Hz: gain {g} dB measured, {gain_db} dB linear (tolerance {tol_db})",
            p.frequency_hz
        );
        assert!(
            (ph - phase_deg).abs() <= tol_deg,
            "{rate_hz} Hz loop, delay {delay_periods}, at {} Hz: phase {ph} deg measured, {phase_deg} deg linear (tolerance {tol_deg})",
            p.frequency_hz
        );
    }
    // the crossings: the analysis's (linear in log f between the dwells) on the measured
    // points against the same interpolation on the model's values there, tightly, and both
    // against the model's exact crossing within what 5 points per decade allow
    let model_gain: Vec<f64> = freqs
        .iter()
        .map(|&f| 20.0 * response(&sys, f, period_s).norm().log10())
        .collect();
    let model_phase = unwrapped_phase(&sys, &freqs, period_s);
    let (lo, hi) = (freqs[0], freqs[freqs.len() - 1]);
    let gain = |f: f64| 20.0 * response(&sys, f, period_s).norm().log10();
    let exact_bw = crossing(gain, -3.0, lo, hi).expect("the linear loop's gain crosses -3 dB");
    let measured_bw = measured.bandwidth_3db_hz.unwrap();
    let interpolated_bw = interpolated_crossing(&freqs, &model_gain, -3.0).unwrap();
    assert!(
        (measured_bw / interpolated_bw - 1.0).abs() < 1e-3,
        "-3 dB: {measured_bw} Hz measured, {interpolated_bw} Hz from the model at the same points"
    );
    assert!(
        (measured_bw / exact_bw - 1.0).abs() < 0.05,
        "-3 dB: {measured_bw} Hz measured, {exact_bw} Hz exact"
    );
    let phase = |f: f64| unwrapped_phase(&sys, &log_grid(lo, f, 400), period_s)[400];
    match (
        crossing(phase, -90.0, lo, hi),
        interpolated_crossing(&freqs, &model_phase, -90.0),
        measured.phase_90_hz,
    ) {
        (Some(exact), Some(interpolated), Some(got)) => {
            // at 10 kHz the phase is flat there (3.3 deg between neighbouring dwells), so the
            // measurement's 0.03 deg moves the crossing by 0.4 %
            assert!(
                (got / interpolated - 1.0).abs() < 1e-2,
                "-90 deg: {got} Hz measured, {interpolated} Hz from the model at the same points"
            );
            assert!(
                (got / exact - 1.0).abs() < 0.05,
                "-90 deg: {got} Hz measured, {exact} Hz exact"
            );
        }
        (None, None, None) => {}
        other => panic!("-90 deg: (exact, interpolated, measured) = {other:?}"),
    }
}

fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..=n)
        .map(|i| lo * (hi / lo).powf(i as f64 / n as f64))
        .collect()
}

/// The model's phase at `freqs` (ascending), deg, unwrapped from the first.
fn unwrapped_phase(sys: &[DMatrix<f64>; 3], freqs: &[f64], period_s: f64) -> Vec<f64> {
    let mut prev = 0.0;
    freqs
        .iter()
        .map(|&f| {
            let mut ph = response(sys, f, period_s).arg().to_degrees();
            ph -= 360.0 * ((ph - prev) / 360.0).round();
            prev = ph;
            ph
        })
        .collect()
}

/// The first downward crossing of `level` by `values` at `freqs`, linear in log f between the
/// two points around it (the analysis's rule).
fn interpolated_crossing(freqs: &[f64], values: &[f64], level: f64) -> Option<f64> {
    let i = (1..values.len()).find(|&i| values[i] <= level)?;
    let (f0, f1, v0, v1) = (freqs[i - 1], freqs[i], values[i - 1], values[i]);
    let x = (level - v0) / (v1 - v0);
    Some(f0 * (f1 / f0).powf(x))
}

#[test]
fn c3_at_10_khz_without_delay_matches_the_linearised_valve() {
    check(10_000.0, 0.0);
}

#[test]
fn c3_at_the_bench_rate_with_a_period_of_delay_matches_the_linearised_valve() {
    check(1000.0, 1.0);
}
