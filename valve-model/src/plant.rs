//! The main spool of Eq. 1-3 integrated with fixed-step RK4, the bench's timing model
//! ([`ValvePlant::advance_cycle`]) and the LVDT's reading (true position plus noise, unquantised:
//! the device that carries it quantises it).
//!
//! States: y (m), v = y' (m/s), P_L (Pa).
//! - m v' = A P_L - k y - B v + d1(t)                      (Eq. 1, with the B of Eq. 4)
//! - V_t / (4 beta_e) P_L' = Q_L - A v + d2(t)             (Eq. 2; the paper's "A y" is A y')
//! - Q_L = k_t sqrt(P_s - sign(u) P_L) u, root clamped at 0 (Eq. 3)
//!
//! Timing model, shared bit for bit by the offline simulation and the emulator process: the
//! controller samples y at t_k = k T (computed from the integer k, never accumulated); the
//! command u_{k-1} of the previous cycle keeps acting until t_k + delta and u_k acts from then
//! until t_{k+1}. Each of the two segments is cut into n = ceil(len / max_step) equal RK4 steps,
//! so the same call always performs the same floating-point operations.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::disturbance::{Disturbance, M3_PER_MM3};
use crate::params::{sign, ParamsError, ValveParams};
use crate::unmodelled::{ExtState, Unmodelled, UnmodelledError};

/// Default largest RK4 step, s. The hydraulic mode is ~7300 rad/s, so omega h = 0.037; halving
/// the step changes a 1 s trajectory that excites the mode by 1.5e-9 (position) and 6e-8
/// (velocity, pressure) of each signal's range, where 10 us would give 1e-6 (test
/// `halving_the_step_changes_a_1_s_trajectory_by_less_than_1e_6`). It divides every control
/// period of the bench (1, 2, 5, 10 kHz) into whole steps.
pub const DEFAULT_MAX_STEP_S: f64 = 5e-6;

/// The continuous state of the main spool.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantState {
    pub position_m: f64,
    pub velocity_m_s: f64,
    pub load_pressure_pa: f64,
}

/// Gaussian noise added to the LVDT reading; deterministic for a seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Standard deviation, m (default 0: the paper's simulation has no sensor noise).
    pub std_m: f64,
    /// Seed of the ChaCha8 generator (value-stable across platforms and versions).
    pub seed: u64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            std_m: 0.0,
            seed: 1,
        }
    }
}

/// Everything the plant needs, loadable from TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// The *true* valve (a controller designs with its own, nominal, copy).
    pub params: ValveParams,
    pub disturbance: Disturbance,
    /// Largest RK4 step, s.
    pub max_step_s: f64,
    pub noise: SensorNoise,
    /// Initial spool position, m. The spool starts at rest in static equilibrium there
    /// (A P_L = k y), as a valve held at an offset before the run starts would be.
    pub initial_position_m: f64,
    /// What Eq. 1-3 leave out (`[unmodelled]`), each off by default (and then not written
    /// out, so the configuration a run logs is unchanged).
    #[serde(skip_serializing_if = "Unmodelled::is_off")]
    pub unmodelled: Unmodelled,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            params: ValveParams::TABLE_2,
            disturbance: Disturbance::PAPER,
            max_step_s: DEFAULT_MAX_STEP_S,
            noise: SensorNoise::default(),
            initial_position_m: 0.0,
            unmodelled: Unmodelled::OFF,
        }
    }
}

/// Why the plant refused a configuration or a cycle.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("plant parameters: {0}")]
    Params(#[from] ParamsError),
    #[error("plant config: {0}")]
    Unmodelled(#[from] UnmodelledError),
    #[error("plant config: `{field}` = {value} must be {need}")]
    Config {
        field: &'static str,
        value: f64,
        need: &'static str,
    },
    #[error("advance_cycle: `{arg}` = {value} must be {need}")]
    Cycle {
        arg: &'static str,
        value: f64,
        need: &'static str,
    },
}

/// The main-spool plant with its LVDT.
#[derive(Debug)]
pub struct ValvePlant {
    cfg: PlantConfig,
    state: PlantState,
    /// The pilot voltage acting at the end of the last cycle (within the valve's range).
    pilot_acting_v: f64,
    lvdt_position_m: f64,
    rng: ChaCha8Rng,
    /// The states of the unmodelled effects (unused while all are off).
    ext: ExtState,
}

impl ValvePlant {
    pub fn new(cfg: PlantConfig) -> Result<Self, PlantError> {
        cfg.params.validate()?;
        cfg.unmodelled.validate(&cfg.params)?;
        let check = |field, value: f64, ok: bool, need| {
            if ok {
                Ok(())
            } else {
                Err(PlantError::Config { field, value, need })
            }
        };
        check(
            "max_step_s",
            cfg.max_step_s,
            cfg.max_step_s.is_finite() && cfg.max_step_s > 0.0,
            "finite and > 0",
        )?;
        check(
            "noise.std_m",
            cfg.noise.std_m,
            cfg.noise.std_m.is_finite() && cfg.noise.std_m >= 0.0,
            "finite and >= 0",
        )?;
        check(
            "initial_position_m",
            cfg.initial_position_m,
            cfg.initial_position_m.is_finite(),
            "finite",
        )?;
        check(
            "disturbance",
            f64::NAN,
            cfg.disturbance.is_finite(),
            "finite in every field",
        )?;
        let mut plant = Self {
            cfg,
            state: PlantState::default(),
            pilot_acting_v: 0.0,
            lvdt_position_m: 0.0,
            rng: ChaCha8Rng::seed_from_u64(cfg.noise.seed),
            ext: ExtState::default(),
        };
        plant.reset();
        Ok(plant)
    }

    /// Back to the initial state of the configuration, the noise generator reseeded.
    pub fn reset(&mut self) {
        let p = &self.cfg.params;
        let y0 = self.cfg.initial_position_m;
        self.state = PlantState {
            position_m: y0,
            velocity_m_s: 0.0,
            load_pressure_pa: p.spring_n_m * y0 / p.area_m2,
        };
        self.pilot_acting_v = 0.0;
        self.ext = self.cfg.unmodelled.initial(y0);
        self.rng = ChaCha8Rng::seed_from_u64(self.cfg.noise.seed);
        self.measure();
    }

    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    pub fn state(&self) -> PlantState {
        self.state
    }

    /// The supply pressure P_s the next cycles integrate with, Pa (an emulator's shared supply
    /// drooping under the spools' flows); `reset` does not restore it, the caller owns it.
    pub fn set_supply_pa(&mut self, supply_pa: f64) {
        self.cfg.params.supply_pa = supply_pa;
    }

    /// Overwrites the continuous state (tests, or an emulator resuming from a snapshot).
    pub fn set_state(&mut self, state: PlantState) {
        self.state = state;
        self.measure();
    }

    /// The LVDT's reading for the current state: the true position plus the sensor noise, not
    /// quantised (the device carrying it does that). Drawn once per cycle, so calling this twice
    /// is the same.
    pub fn lvdt_position_m(&self) -> f64 {
        self.lvdt_position_m
    }

    /// The opening Eq. 3's flow law sees now, V: the acting pilot voltage through the dead band
    /// and the pilot stage when those are on (`unmodelled`), else the acting pilot voltage.
    pub fn pilot_opening_v(&self) -> f64 {
        let um = &self.cfg.unmodelled;
        um.opening_v(
            &self.ext,
            um.dead_band_v(self.pilot_acting_v),
            self.cfg.params.pilot_limit_v,
        )
    }

    /// The pilot voltage acting at the end of the last cycle, as the valve applied it.
    pub fn pilot_acting_v(&self) -> f64 {
        self.pilot_acting_v
    }

    /// What the valve does with a commanded pilot voltage: the pilot stage saturates at its
    /// range (`pilot_limit_v`); within it the voltage acts as given (a command path's resolution
    /// is the caller's: the bus has already quantised what reaches a valve).
    pub fn applied_pilot_v(&self, pilot_v: f64) -> f64 {
        let limit = self.cfg.params.pilot_limit_v;
        pilot_v.clamp(-limit, limit)
    }

    /// Integrates one control cycle [t_k, t_k + period): `u_prev_v` acts until t_k + delay,
    /// `u_new_v` from then on. `t_k_s` must be computed from the integer cycle count (k * T).
    /// Allocates nothing.
    pub fn advance_cycle(
        &mut self,
        t_k_s: f64,
        period_s: f64,
        delay_s: f64,
        u_prev_v: f64,
        u_new_v: f64,
    ) -> Result<(), PlantError> {
        let bad = |arg, value, need| Err(PlantError::Cycle { arg, value, need });
        if !t_k_s.is_finite() {
            return bad("t_k_s", t_k_s, "finite");
        }
        if !(period_s.is_finite() && period_s > 0.0) {
            return bad("period_s", period_s, "finite and > 0");
        }
        if !(delay_s.is_finite() && (0.0..=period_s).contains(&delay_s)) {
            return bad("delay_s", delay_s, "within [0, period_s]");
        }
        if !u_prev_v.is_finite() {
            return bad("u_prev_v", u_prev_v, "finite");
        }
        if !u_new_v.is_finite() {
            return bad("u_new_v", u_new_v, "finite");
        }
        let u_prev = self.applied_pilot_v(u_prev_v);
        let u_new = self.applied_pilot_v(u_new_v);
        let second_s = period_s - delay_s;
        if delay_s > 0.0 {
            self.integrate_any(t_k_s, delay_s, u_prev);
            self.pilot_acting_v = u_prev;
        }
        if second_s > 0.0 {
            self.integrate_any(t_k_s + delay_s, second_s, u_new);
            self.pilot_acting_v = u_new;
        }
        self.measure();
        Ok(())
    }

    /// Spool acceleration y'' = x3 at time t for the current state, m/s^2.
    pub fn acceleration_m_s2(&self, t_s: f64) -> f64 {
        if !self.cfg.unmodelled.is_off() {
            return self.ext_derivative_now(t_s)[1];
        }
        let x = [
            self.state.position_m,
            self.state.velocity_m_s,
            self.state.load_pressure_pa,
        ];
        self.derivative(t_s, &x, self.pilot_acting_v)[1]
    }

    /// Spool jerk y''' = x3' at time t for the current state and the acting pilot voltage,
    /// m/s^3, exactly from the model (the time derivative of Eq. 1 with Eq. 2-3 substituted).
    pub fn jerk_m_s3(&self, t_s: f64) -> f64 {
        let p = &self.cfg.params;
        if !self.cfg.unmodelled.is_off() {
            // Coulomb friction is constant while the spool slides, and holds it still at rest.
            let dx = self.ext_derivative_now(t_s);
            if self.cfg.unmodelled.friction.is_some() && dx[0] == 0.0 && dx[1] == 0.0 {
                return 0.0;
            }
            return (p.area_m2 * dx[2] - p.spring_n_m * dx[0] - p.damping_n_s_m * dx[1]
                + self.cfg.disturbance.force_rate_n_s(t_s))
                / p.mass_kg;
        }
        let x = [
            self.state.position_m,
            self.state.velocity_m_s,
            self.state.load_pressure_pa,
        ];
        let dx = self.derivative(t_s, &x, self.pilot_acting_v);
        (p.area_m2 * dx[2] - p.spring_n_m * dx[0] - p.damping_n_s_m * dx[1]
            + self.cfg.disturbance.force_rate_n_s(t_s))
            / p.mass_kg
    }

    /// The lumped disturbance D of Eq. 7-8 the plant really has at time t, m/s^3: the part of
    /// x3' that the nominal model h(P_Ld) u + h1(x2) - B/m x3 does not explain, evaluated on the
    /// true state with the acting pilot voltage. `expected_load_pressure_pa` is P_Ld of Eq. 6.
    pub fn lumped_disturbance_m_s3(
        &self,
        t_s: f64,
        nominal: &ValveParams,
        expected_load_pressure_pa: f64,
    ) -> f64 {
        let u = self.pilot_acting_v;
        self.jerk_m_s3(t_s)
            - nominal.input_gain(expected_load_pressure_pa, u) * u
            - nominal.h1(self.state.velocity_m_s)
            + nominal.damping_n_s_m / nominal.mass_kg * self.acceleration_m_s2(t_s)
    }

    fn measure(&mut self) {
        let noise_m = if self.cfg.noise.std_m > 0.0 {
            let z: f64 = self.rng.sample(StandardNormal);
            z * self.cfg.noise.std_m
        } else {
            0.0
        };
        let sensed_m = match self.cfg.unmodelled.lvdt_filter {
            Some(_) => self.ext.lvdt_m,
            None => self.state.position_m,
        };
        self.lvdt_position_m = sensed_m + noise_m;
    }

    /// One segment with Eq. 1-3 alone (the paper's plant, bit for bit) or with the unmodelled
    /// effects that are on.
    fn integrate_any(&mut self, t0_s: f64, len_s: f64, u_v: f64) {
        if self.cfg.unmodelled.is_off() {
            self.integrate(t0_s, len_s, u_v);
        } else {
            self.integrate_extended(t0_s, len_s, u_v);
        }
    }

    fn ext_vector(&self) -> [f64; 7] {
        [
            self.state.position_m,
            self.state.velocity_m_s,
            self.state.load_pressure_pa,
            self.ext.pilot_v,
            self.ext.pilot_rate_v_s,
            self.ext.lvdt_m,
            self.ext.lvdt_rate_m_s,
        ]
    }

    fn ext_derivative_now(&self, t_s: f64) -> [f64; 7] {
        let um = &self.cfg.unmodelled;
        um.derivative(
            &self.cfg.params,
            &self.cfg.disturbance,
            t_s,
            &self.ext_vector(),
            um.dead_band_v(self.pilot_acting_v),
        )
    }

    /// RK4 on the extended state (`unmodelled`), the same steps as [`Self::integrate`]. With
    /// friction on, a spool whose velocity crosses zero within a step stops there (v = 0): the
    /// next step's derivative then holds it or lets it break away.
    fn integrate_extended(&mut self, t0_s: f64, len_s: f64, u_v: f64) {
        let n = ((len_s / self.cfg.max_step_s) * (1.0 - 1e-9))
            .ceil()
            .max(1.0) as u64;
        let h = len_s / n as f64;
        let um = self.cfg.unmodelled;
        let (p, d) = (&self.cfg.params, &self.cfg.disturbance);
        let command_v = um.dead_band_v(u_v);
        let f = |t: f64, x: &[f64; 7]| um.derivative(p, d, t, x, command_v);
        let mut x = self.ext_vector();
        for i in 0..n {
            let t = t0_s + i as f64 * h;
            let k1 = f(t, &x);
            let k2 = f(t + 0.5 * h, &axpy7(&x, 0.5 * h, &k1));
            let k3 = f(t + 0.5 * h, &axpy7(&x, 0.5 * h, &k2));
            let k4 = f(t + h, &axpy7(&x, h, &k3));
            let v_before = x[1];
            for j in 0..7 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
            if um.friction.is_some_and(|c| c.force_n > 0.0)
                && v_before != 0.0
                && sign(x[1]) != sign(v_before)
            {
                x[1] = 0.0;
            }
        }
        let [y, v, pl, up, up_rate, f1, f2] = x;
        self.state = PlantState {
            position_m: y,
            velocity_m_s: v,
            load_pressure_pa: pl,
        };
        self.ext = ExtState {
            pilot_v: up,
            pilot_rate_v_s: up_rate,
            lvdt_m: f1,
            lvdt_rate_m_s: f2,
        };
    }

    fn integrate(&mut self, t0_s: f64, len_s: f64, u_v: f64) {
        // The 1e-9 shave keeps 1e-4 / 5e-6 = 20.000000000000004 at 20 steps, not 21.
        let n = ((len_s / self.cfg.max_step_s) * (1.0 - 1e-9))
            .ceil()
            .max(1.0) as u64;
        let h = len_s / n as f64;
        let mut x = [
            self.state.position_m,
            self.state.velocity_m_s,
            self.state.load_pressure_pa,
        ];
        // Everything constant over the segment is evaluated once, and each disturbance once
        // per distinct time (3 a step: t, t + h/2, t + h) without a libm `sin` (see
        // `SegmentSine`): the sines were ~55 % of a step's instructions.
        let rhs = SegmentRhs::new(&self.cfg.params, u_v);
        let d = &self.cfg.disturbance;
        let force = SegmentSine::new(d.force_amplitude_n, d.force_freq_rad_s, t0_s, len_s);
        let flow = SegmentSine::new(
            d.flow_amplitude_mm3_s * M3_PER_MM3,
            d.flow_freq_rad_s,
            t0_s,
            len_s,
        );
        for i in 0..n {
            let t = t0_s + i as f64 * h;
            let (t_mid, t_end) = (t + 0.5 * h, t + h);
            let (f0, q0) = (force.at(t), flow.at(t));
            let (f_mid, q_mid) = (force.at(t_mid), flow.at(t_mid));
            let (f_end, q_end) = (force.at(t_end), flow.at(t_end));
            let k1 = rhs.eval(&x, f0, q0);
            let k2 = rhs.eval(&axpy(&x, 0.5 * h, &k1), f_mid, q_mid);
            let k3 = rhs.eval(&axpy(&x, 0.5 * h, &k2), f_mid, q_mid);
            let k4 = rhs.eval(&axpy(&x, h, &k3), f_end, q_end);
            for j in 0..3 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        self.state = PlantState {
            position_m: x[0],
            velocity_m_s: x[1],
            load_pressure_pa: x[2],
        };
    }

    /// Right-hand side of Eq. 1-3 for state [y, v, P_L] and pilot voltage u.
    fn derivative(&self, t_s: f64, x: &[f64; 3], u_v: f64) -> [f64; 3] {
        let p = &self.cfg.params;
        let d = &self.cfg.disturbance;
        let [y, v, pl] = *x;
        let acc =
            (p.area_m2 * pl - p.spring_n_m * y - p.damping_n_s_m * v + d.force_n(t_s)) / p.mass_kg;
        let dpl = p.hydraulic_capacitance_inv()
            * (p.load_flow_m3_s(pl, u_v) - p.area_m2 * v + d.flow_m3_s(t_s));
        [v, acc, dpl]
    }
}

/// Eq. 1-3 for one integration segment: the parameters and the pilot voltage (constant over
/// the segment) combined once, the disturbances passed in. [`ValvePlant::derivative`] is the
/// definition; this is the same algebra regrouped so that the step's dependency chain through
/// the root is short (the RK4 step is bound by the latency of that chain, not by its
/// instruction count): 1/m and 4 beta_e k_t u / V_t precomputed, the root's term added last.
/// Equal to the definition to rounding (test `segment_rhs_matches_the_derivative`).
struct SegmentRhs {
    area_m2: f64,
    spring_n_m: f64,
    damping_n_s_m: f64,
    /// 1 / m.
    inv_mass: f64,
    /// 4 beta_e / V_t.
    capacitance_inv: f64,
    /// 4 beta_e / V_t k_t u: P_L' per sqrt(Pa) of metering drop.
    pressure_gain: f64,
    /// P_s - P_r.
    supply_drop_pa: f64,
    /// sign(u).
    sign_u: f64,
}

impl SegmentRhs {
    fn new(p: &ValveParams, pilot_v: f64) -> Self {
        Self {
            area_m2: p.area_m2,
            spring_n_m: p.spring_n_m,
            damping_n_s_m: p.damping_n_s_m,
            inv_mass: 1.0 / p.mass_kg,
            capacitance_inv: p.hydraulic_capacitance_inv(),
            pressure_gain: p.hydraulic_capacitance_inv() * p.flow_gain * pilot_v,
            supply_drop_pa: p.supply_pa - p.return_pa,
            sign_u: sign(pilot_v),
        }
    }

    /// [y', v', P_L'] for state [y, v, P_L], force d1 (N) and flow d2 (m^3/s).
    #[inline(always)]
    fn eval(&self, x: &[f64; 3], force_n: f64, flow_m3_s: f64) -> [f64; 3] {
        let [y, v, pl] = *x;
        // Eq. 1 and Eq. 2-3 (`ValveParams::load_flow_m3_s`, `metering_drop_pa`).
        let acc = (self.area_m2 * pl + (force_n - self.spring_n_m * y - self.damping_n_s_m * v))
            * self.inv_mass;
        let drop_pa = (self.supply_drop_pa - self.sign_u * pl).max(0.0);
        let dpl = self.pressure_gain * drop_pa.sqrt()
            + self.capacitance_inv * (flow_m3_s - self.area_m2 * v);
        [v, acc, dpl]
    }
}

/// a sin(w t) for t in one integration segment [t0, t0 + len]: sin and cos of w t0 once, then
/// sin(w t0 + b) = sin(w t0) cos b + cos(w t0) sin b with b = w (t - t0) from Taylor
/// polynomials, exact to the last bits for |b| <= 1/64 (the truncation is < 1e-21 of b; the
/// paper's d2 at 1 kHz has |b| <= 3.2e-3). Each time is evaluated independently (no recurrence,
/// nothing accumulates). Longer or faster segments call libm's `sin` at each time.
struct SegmentSine {
    amplitude: f64,
    freq_rad_s: f64,
    t0_s: f64,
    sin0: f64,
    cos0: f64,
    mode: SineMode,
}

#[derive(Clone, Copy, PartialEq)]
enum SineMode {
    Zero,
    Polynomial,
    Libm,
}

impl SegmentSine {
    /// Largest |w (t - t0)| the polynomials are used for, rad.
    const MAX_POLY_ANGLE_RAD: f64 = 1.0 / 64.0;

    fn new(amplitude: f64, freq_rad_s: f64, t0_s: f64, len_s: f64) -> Self {
        let mode = if amplitude == 0.0 || freq_rad_s == 0.0 {
            SineMode::Zero
        } else if (freq_rad_s * len_s).abs() <= Self::MAX_POLY_ANGLE_RAD {
            SineMode::Polynomial
        } else {
            SineMode::Libm
        };
        let (sin0, cos0) = if mode == SineMode::Polynomial {
            (freq_rad_s * t0_s).sin_cos()
        } else {
            (0.0, 1.0)
        };
        Self {
            amplitude,
            freq_rad_s,
            t0_s,
            sin0,
            cos0,
            mode,
        }
    }

    #[inline(always)]
    fn at(&self, t_s: f64) -> f64 {
        match self.mode {
            SineMode::Zero => 0.0,
            SineMode::Libm => self.amplitude * (self.freq_rad_s * t_s).sin(),
            SineMode::Polynomial => {
                let b = self.freq_rad_s * (t_s - self.t0_s);
                let b2 = b * b;
                // Horner forms of b - b^3/3! + b^5/5! - b^7/7! and 1 - b^2/2! + ... + b^8/8!;
                // multiplications by the reciprocals (a division is 4x the throughput cost).
                const S: [f64; 3] = [1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0];
                const C: [f64; 4] = [0.5, 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0];
                let sin_b = b * (1.0 - b2 * S[0] * (1.0 - b2 * S[1] * (1.0 - b2 * S[2])));
                let cos_b =
                    1.0 - b2 * C[0] * (1.0 - b2 * C[1] * (1.0 - b2 * C[2] * (1.0 - b2 * C[3])));
                self.amplitude * (self.sin0 * cos_b + self.cos0 * sin_b)
            }
        }
    }
}

fn axpy(x: &[f64; 3], a: f64, y: &[f64; 3]) -> [f64; 3] {
    [x[0] + a * y[0], x[1] + a * y[1], x[2] + a * y[2]]
}

fn axpy7(x: &[f64; 7], a: f64, y: &[f64; 7]) -> [f64; 7] {
    std::array::from_fn(|j| x[j] + a * y[j])
}

#[cfg(test)]
mod tests;
