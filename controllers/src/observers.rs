//! The two extended state observers in continuous time: the cascaded LESO of Eq. 10 (C1) and the
//! standard fourth-order LESO (C2). Both estimate x2 = y', x3 = y'' and x4 = D of Eq. 9.

use crate::gains::{CascadedLesoGains, StandardLesoGains};
use crate::model::NominalModel;
use crate::ContinuousObserver;
use nalgebra::{DMatrix, DVector};

/// Eq. 10 with g_i(e) = l_i e: three cascaded first-order stages.
///
/// x̂2 = (l1/eps)(y - zeta1), x̂3 = (l2/eps)(x̂2 - zeta2), x̂4 = (l3/eps)(x̂3 - zeta3),
/// zeta1' = x̂2, zeta2' = x̂3, zeta3' = x̂4 + h u + h1(x̂2) - (B/m) x̂3.
/// The outputs are linear in (zeta, y), so the whole observer is linear with the inputs y and h u.
pub fn cascaded(model: &NominalModel, gains: &CascadedLesoGains) -> ContinuousObserver {
    let g1 = gains.l[0] / gains.epsilon_s;
    let g2 = gains.l[1] / gains.epsilon_s;
    let g3 = gains.l[2] / gains.epsilon_s;
    #[rustfmt::skip]
    let c = DMatrix::from_row_slice(3, 3, &[
        -g1,           0.0,      0.0,
        -g1 * g2,      -g2,      0.0,
        -g1 * g2 * g3, -g2 * g3, -g3,
    ]);
    let d_y = DVector::from_row_slice(&[g1, g1 * g2, g1 * g2 * g3]);
    let mut a = c.clone();
    let mut b_y = d_y.clone();
    // zeta3' = x̂4 - h1_coeff x̂2 - (B/m) x̂3 + h u.
    for j in 0..3 {
        a[(2, j)] = c[(2, j)] - model.h1_coeff * c[(0, j)] - model.damping_per_mass * c[(1, j)];
    }
    b_y[2] = d_y[2] - model.h1_coeff * d_y[0] - model.damping_per_mass * d_y[1];
    ContinuousObserver {
        a,
        b_y,
        b_u: DVector::from_row_slice(&[0.0, 0.0, 1.0]),
        c,
        d_y,
        scale: DVector::from_row_slice(&[1.0, g1, g1 * g2]),
        model_a: model.state_matrix(),
        position_c: DVector::zeros(3),
        position_d_y: 1.0,
    }
}

/// The standard fourth-order LESO with the same model knowledge as the cascaded one:
/// z1' = z2 + b1 e, z2' = z3 + b2 e, z3' = z4 + b3 e + h u + h1(z2) - (B/m) z3, z4' = b4 e
/// (e = y - z1), with the textbook bandwidth parametrisation b = [4w, 6w^2, 4w^3, w^4].
///
/// Those gains put the four poles at -omega only for the bare integrator chain. With Table 2's
/// hydraulic stiffness in the third channel (h1 coefficient 5.3e7 1/s^2, about 6 w^2) the
/// estimation error's poles move to about -9190, -1520 +- 8930j and -107 rad/s: the slow one is
/// why C2 tracks worse than C1, whose cascade is triangular and keeps its stage poles at
/// -l_i/eps whatever the model terms. Two alternatives were measured and rejected (README,
/// reproduction notes): gains re-placed at -omega for this model (closed loop stable when linear,
/// but the velocity/acceleration estimates become so sensitive to a changing D that the loop
/// diverges under the paper's d2), and the model-free LESO of ADRC, whose linearised closed loop
/// with the law of Eq. 35 has the hydraulic mode unstable (+9 +- 7320j rad/s).
pub fn standard(model: &NominalModel, gains: &StandardLesoGains) -> ContinuousObserver {
    let w = gains.omega_rad_s;
    let beta = [4.0 * w, 6.0 * w * w, 4.0 * w.powi(3), w.powi(4)];
    let (a1, cb) = (model.h1_coeff, model.damping_per_mass);
    #[rustfmt::skip]
    let a = DMatrix::from_row_slice(4, 4, &[
        -beta[0], 1.0, 0.0, 0.0,
        -beta[1], 0.0, 1.0, 0.0,
        -beta[2], -a1, -cb, 1.0,
        -beta[3], 0.0, 0.0, 0.0,
    ]);
    #[rustfmt::skip]
    let c = DMatrix::from_row_slice(3, 4, &[
        0.0, 1.0, 0.0, 0.0,
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
    ]);
    ContinuousObserver {
        a,
        b_y: DVector::from_row_slice(&beta),
        b_u: DVector::from_row_slice(&[0.0, 0.0, 1.0, 0.0]),
        c,
        d_y: DVector::zeros(3),
        scale: DVector::from_row_slice(&[1.0, w, w * w, w.powi(3)]),
        model_a: model.state_matrix(),
        position_c: DVector::from_row_slice(&[1.0, 0.0, 0.0, 0.0]),
        position_d_y: 0.0,
    }
}
