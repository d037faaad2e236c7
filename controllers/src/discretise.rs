//! Exact discretisation of a linear observer for a sampled loop with an actuation delay.
//!
//! The observer ẋ = A x + b_y y + b_u (h u), x̂ = C x + d_y y is advanced over each sampling
//! interval [t_{k-1}, t_k] *after* y_k has been sampled, with y taken as the straight line between
//! y_{k-1} and y_k (first-order hold, ramp-invariant) and the input h u piecewise constant:
//! the older command until t_{k-1} + delay, the newer one after. The outputs at t_k then use y_k
//! through the direct feedthrough.
//!
//! Why the first-order hold: the cascaded observer's first stage is a high-gain differentiator
//! (x̂2 = (l1/eps)(y - zeta1), 9 krad/s). Holding y constant over a 1 ms interval makes
//! zeta1 catch up with y completely, so x̂2 becomes (l1/eps) * Δy, i.e. l1 T / eps = 9 times the
//! true velocity at 1 kHz, and the loop is unstable. With the ramp hold a ramp in y gives exactly
//! its slope at every rate, so the observer keeps its continuous-time meaning from 1 to 10 kHz.
//!
//! A cycle without a fresh sample ([`DiscreteObserver::predict`]) runs the time update alone:
//! the observer's estimate of the plant state [y, x2, x3, x4] is advanced by the nominal model
//! with the commands that really act over the interval, and the observer restarts from it.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// A continuous-time linear observer with N states, the scalar measurement y and the scalar input
/// h u, and three outputs (x2, x3, x4 hats).
#[derive(Debug, Clone)]
pub struct ContinuousObserver {
    pub a: DMatrix<f64>,
    pub b_y: DVector<f64>,
    pub b_u: DVector<f64>,
    /// 3 x N.
    pub c: DMatrix<f64>,
    /// Direct feedthrough of y into the three outputs.
    pub d_y: DVector<f64>,
    /// Diagonal state scaling used for the computation (states of very different magnitude make
    /// the matrix exponential inaccurate); any positive values are correct, good ones are faster.
    pub scale: DVector<f64>,
    /// The nominal plant on [x1, x2, x3, x4] the observer carries (input h u into x3'): its
    /// time update on a cycle without a measurement.
    pub model_a: nalgebra::Matrix4<f64>,
    /// The observer's position estimate y^ = `position_c` . state + `position_d_y` y (the
    /// cascade has none of its own: it is the measurement).
    pub position_c: DVector<f64>,
    pub position_d_y: f64,
}

/// The observer discretised for one period and one actuation delay. `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct DiscreteObserver<const N: usize> {
    phi: SMatrix<f64, N, N>,
    gamma_y0: SVector<f64, N>,
    gamma_y1: SVector<f64, N>,
    gamma_u_early: SVector<f64, N>,
    gamma_u_late: SVector<f64, N>,
    c: SMatrix<f64, 3, N>,
    d_y: SVector<f64, 3>,
    /// State in scaled coordinates.
    state: SVector<f64, N>,
    /// The state of an observer that has seen a spool at rest at 1 m for ever (scaled).
    rest_state_per_m: SVector<f64, N>,
    /// Start from `rest_state_per_m * y_0` instead of zero (a bumpless start).
    start_at_rest: bool,
    y_prev: f64,
    hu_older: f64,
    hu_newer: f64,
    started: bool,
    /// The plant-state estimate p = [y^, x2^, x3^, x4^] = `to_plant` state + `to_plant_y` y.
    to_plant: SMatrix<f64, 4, N>,
    to_plant_y: SVector<f64, 4>,
    /// A left inverse of `to_plant` on the rows that carry state.
    from_plant: SMatrix<f64, N, 4>,
    /// The nominal model over one period with the older command until the delay, the newer after.
    plant_phi: SMatrix<f64, 4, 4>,
    plant_gamma_early: SVector<f64, 4>,
    plant_gamma_late: SVector<f64, 4>,
}

/// exp([[A, b], [0, 0]] * tau): returns (e^{A tau}, ∫_0^tau e^{A s} ds b).
fn exp_with_input(a: &DMatrix<f64>, b: &DVector<f64>, tau: f64) -> (DMatrix<f64>, DVector<f64>) {
    let n = a.nrows();
    let mut m = DMatrix::zeros(n + 1, n + 1);
    m.view_mut((0, 0), (n, n)).copy_from(&(a * tau));
    m.view_mut((0, n), (n, 1)).copy_from(&(b * tau));
    let e = m.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, 1)).column(0).into_owned(),
    )
}

impl<const N: usize> DiscreteObserver<N> {
    /// Discretises `obs` for a period and an actuation delay (0 <= delay <= period).
    pub fn new(obs: &ContinuousObserver, period_s: f64, delay_s: f64) -> Self {
        assert!(
            obs.a.nrows() == N && obs.a.ncols() == N,
            "observer has {N} states"
        );
        assert!(period_s > 0.0 && (0.0..=period_s).contains(&delay_s));
        let s = DMatrix::from_diagonal(&obs.scale);
        let s_inv = DMatrix::from_diagonal(&obs.scale.map(|v| 1.0 / v));
        let a = &s_inv * &obs.a * &s;
        let b_y = &s_inv * &obs.b_y;
        let b_u = &s_inv * &obs.b_u;
        let c = &obs.c * &s;

        // First-order hold of y: the augmented system [x; w; r] with w' = r.
        let mut m = DMatrix::zeros(N + 2, N + 2);
        m.view_mut((0, 0), (N, N)).copy_from(&(&a * period_s));
        m.view_mut((0, N), (N, 1)).copy_from(&(&b_y * period_s));
        m[(N, N + 1)] = period_s;
        let e = m.exp();
        let phi = e.view((0, 0), (N, N)).into_owned();
        let gamma_y0 = e.view((0, N), (N, 1)).column(0).into_owned();
        let gamma_y1 = e.view((0, N + 1), (N, 1)).column(0).into_owned() / period_s;

        // The older command acts on [0, delay), then propagates freely to the period's end.
        let (_, int_early) = exp_with_input(&a, &b_u, delay_s);
        let (phi_rest, int_late) = exp_with_input(&a, &b_u, period_s - delay_s);
        let gamma_u_early = &phi_rest * int_early;
        // At rest the state is the equilibrium for a constant y and no input: -A^-1 b_y y.
        let rest = a
            .clone()
            .lu()
            .solve(&(-&b_y))
            .unwrap_or_else(|| DVector::zeros(N));

        // p = [y^; x^] in plant units: the position row, then the outputs.
        let mut to_plant = DMatrix::zeros(4, N);
        to_plant
            .row_mut(0)
            .copy_from(&(obs.position_c.transpose() * &s));
        to_plant.view_mut((1, 0), (3, N)).copy_from(&c);
        let mut to_plant_y = DVector::zeros(4);
        to_plant_y[0] = obs.position_d_y;
        to_plant_y.rows_mut(1, 3).copy_from(&obs.d_y);
        // Exactly N rows carry state (the cascade's position row is the measurement alone);
        // the others are met by the position itself.
        let rows: Vec<usize> = (0..4)
            .filter(|&i| to_plant.row(i).iter().any(|v| *v != 0.0))
            .collect();
        assert_eq!(
            rows.len(),
            N,
            "observer state not recoverable from its estimates"
        );
        let square = DMatrix::from_fn(N, N, |i, j| to_plant[(rows[i], j)]);
        let inverse = square
            .try_inverse()
            .expect("observer state not recoverable from its estimates");
        let mut from_plant = DMatrix::zeros(N, 4);
        for (i, &r) in rows.iter().enumerate() {
            from_plant.column_mut(r).copy_from(&inverse.column(i));
        }
        let model_a = DMatrix::from_iterator(4, 4, obs.model_a.iter().copied());
        let model_b = DVector::from_row_slice(&[0.0, 0.0, 1.0, 0.0]);
        let (plant_phi, _) = exp_with_input(&model_a, &model_b, period_s);
        let (_, plant_early) = exp_with_input(&model_a, &model_b, delay_s);
        let (plant_phi_rest, plant_late) = exp_with_input(&model_a, &model_b, period_s - delay_s);
        let plant_gamma_early = &plant_phi_rest * plant_early;

        Self {
            phi: SMatrix::from_iterator(phi.iter().copied()),
            gamma_y0: SVector::from_iterator(gamma_y0.iter().copied()),
            gamma_y1: SVector::from_iterator(gamma_y1.iter().copied()),
            gamma_u_early: SVector::from_iterator(gamma_u_early.iter().copied()),
            gamma_u_late: SVector::from_iterator(int_late.iter().copied()),
            c: SMatrix::from_iterator(c.iter().copied()),
            d_y: SVector::from_iterator(obs.d_y.iter().copied()),
            state: SVector::zeros(),
            rest_state_per_m: SVector::from_iterator(rest.iter().copied()),
            start_at_rest: false,
            y_prev: 0.0,
            hu_older: 0.0,
            hu_newer: 0.0,
            started: false,
            to_plant: SMatrix::from_iterator(to_plant.iter().copied()),
            to_plant_y: SVector::from_iterator(to_plant_y.iter().copied()),
            from_plant: SMatrix::from_iterator(from_plant.iter().copied()),
            plant_phi: SMatrix::from_iterator(plant_phi.iter().copied()),
            plant_gamma_early: SVector::from_iterator(plant_gamma_early.iter().copied()),
            plant_gamma_late: SVector::from_iterator(plant_late.iter().copied()),
        }
    }

    /// Starts from the state of a spool at rest at the first sample instead of from zero, so
    /// that a start away from zero does not make the high-gain stages peak.
    pub fn with_start_at_rest(mut self) -> Self {
        self.start_at_rest = true;
        self
    }

    /// Advances over the interval that ended with the sample `y_m` and returns the outputs at it.
    pub fn update(&mut self, y_m: f64) -> SVector<f64, 3> {
        if self.started {
            self.state = self.phi * self.state
                + self.gamma_y0 * self.y_prev
                + self.gamma_y1 * (y_m - self.y_prev)
                + self.gamma_u_early * self.hu_older
                + self.gamma_u_late * self.hu_newer;
        } else if self.start_at_rest {
            self.state = self.rest_state_per_m * y_m;
        }
        self.started = true;
        self.y_prev = y_m;
        self.c * self.state + self.d_y * y_m
    }

    /// Advances over an interval that ended without a fresh sample: the time update alone (the
    /// nominal model with the commands that acted, no measurement correction). Returns the
    /// predicted position and the outputs at the interval's end, or `None` before the first
    /// sample (there is nothing to predict from). The next sample's first-order hold starts
    /// from the predicted position.
    pub fn predict(&mut self) -> Option<(f64, SVector<f64, 3>)> {
        if !self.started {
            return None;
        }
        let p = self.to_plant * self.state + self.to_plant_y * self.y_prev;
        let p = self.plant_phi * p
            + self.plant_gamma_early * self.hu_older
            + self.plant_gamma_late * self.hu_newer;
        let y_m = p[0];
        self.state = self.from_plant * (p - self.to_plant_y * y_m);
        self.y_prev = y_m;
        Some((y_m, self.c * self.state + self.d_y * y_m))
    }

    /// Whether the observer has had its first sample.
    pub fn is_started(&self) -> bool {
        self.started
    }

    /// Records the input h u computed in this cycle (it acts from this cycle's t_k + delay).
    pub fn commit_input(&mut self, hu: f64) {
        self.hu_older = self.hu_newer;
        self.hu_newer = hu;
    }

    /// The input h u committed last (the command computed in the previous cycle).
    pub fn last_input(&self) -> f64 {
        self.hu_newer
    }

    /// The discrete transition matrix in scaled coordinates (for stability checks).
    pub fn transition(&self) -> SMatrix<f64, N, N> {
        self.phi
    }

    pub fn reset(&mut self) {
        self.state = SVector::zeros();
        self.y_prev = 0.0;
        self.hu_older = 0.0;
        self.hu_newer = 0.0;
        self.started = false;
    }
}
