//! The position references of the paper's four test cases (Section 4), each with analytic
//! velocity, acceleration and jerk, as the backstepping law of Eq. 27-35 needs them.
//!
//! Interpretations (also in docs/reproduction.md):
//! - Case 2, "a triangular wave with a cycle of 5 s and a stroke of 0-6 mm": starts at 0 rising.
//!   A sharp triangle has an infinite acceleration at its corners, so each corner is rounded by
//!   blending the velocity across a window of width w (default 20 ms) with the C3 polynomial
//!   step S(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7; this is the triangle convolved with S'(t/w)/w.
//!   Outside the windows the reference *is* the triangle; inside, it departs from it by at most
//!   [`CORNER_DEVIATION_PER_WIDTH`] * |dv| * w (6.6 um = 0.11 % of the stroke at w = 20 ms).
//! - Case 4, printed "0 for t < 10; 0.06t for 10 <= t < 10.1; 0.006 - 3.24e-8 t for
//!   10.1 <= t < 50": 0.06 t would be 0.6 m at t = 10, so the ramp is 0.06 (t - 10), i.e. 0 to 6 mm
//!   in 0.1 s. The hold is taken as 0.006 - 3.24e-8 (t - 10.1): a drift of 32 nm/s (1.3 um over
//!   40 s, below 0.1 um per 3 s, the bus resolution), kept because it is printed, shifted to
//!   10.1 s so that it does not add a 0.33 um jump at the corner. Both corners are rounded as in
//!   case 2.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::blend::rounded_ramp;
use crate::sample::RefSample;

/// Case 1 (Section 4): x1d = A (1 - exp(-a t^3)) atan(b sin(w t)).
pub const CASE1_AMPLITUDE_M: f64 = 0.03;
pub const CASE1_RISE_PER_S3: f64 = 0.01;
pub const CASE1_INNER_GAIN: f64 = 0.2;
// The paper writes 3.14 and 1.57, not pi and pi/2: keep its numbers.
#[allow(clippy::approx_constant)]
pub const CASE1_FREQ_RAD_S: f64 = 3.14;
/// Case 2 (Section 4): triangle of period 5 s over 0-6 mm.
pub const CASE2_PERIOD_S: f64 = 5.0;
pub const CASE2_STROKE_M: f64 = 0.006;
/// Case 3 (Section 4): x1d = 0.006 sin(1.57 t).
pub const CASE3_AMPLITUDE_M: f64 = 0.006;
#[allow(clippy::approx_constant)]
pub const CASE3_FREQ_RAD_S: f64 = 1.57;
/// Case 4 (Section 4, typo fixed as in the module doc): ramp from `CASE4_START_S` to
/// `CASE4_END_S` up to `CASE4_STROKE_M`, then a drift of `CASE4_DRIFT_M_S`.
pub const CASE4_START_S: f64 = 10.0;
pub const CASE4_END_S: f64 = 10.1;
pub const CASE4_STROKE_M: f64 = 0.006;
pub const CASE4_DRIFT_M_S: f64 = -3.24e-8;
/// Default width of the window that rounds a corner of cases 2 and 4, s. Small against the
/// 2.5 s ramps of case 2 and the 0.1 s ramp of case 4, large against the 1 ms control period
/// at the slowest bench rate. Peak acceleration 2.19 |dv| / w, peak jerk 7.5 |dv| / w^2
/// (case 4: 6.6 m/s^2 and 1.1e3 m/s^3).
pub const DEFAULT_CORNER_WIDTH_S: f64 = 0.02;
/// Largest departure of a rounded corner from the sharp one, per unit velocity change and
/// window width: integral of S over [0, 1/2] = 35/512.
pub const CORNER_DEVIATION_PER_WIDTH: f64 = 35.0 / 512.0;

/// One of the paper's four test cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum Case {
    One = 1,
    Two = 2,
    Three = 3,
    Four = 4,
}

impl Case {
    pub const ALL: [Case; 4] = [Case::One, Case::Two, Case::Three, Case::Four];

    pub fn number(self) -> u8 {
        self as u8
    }

    /// Simulated duration, s. Cases 1-3: 10 s (two periods of the case 2 triangle, 2.5 of the
    /// case 3 sine, and case 1's envelope is fully open after 6 s); the paper's figures do not
    /// give their time axes. Case 4: 50 s, the end of the formula's last piece. (After 10.1 s
    /// case 4 is regulation against the 2 s-periodic d2: a 20 s run gives the same max and
    /// disturbance errors and an RMS within 0.03 points, for 40 % of the time.)
    pub fn default_duration_s(self) -> f64 {
        match self {
            Case::One | Case::Two | Case::Three => 10.0,
            Case::Four => 50.0,
        }
    }
}

impl From<Case> for u8 {
    fn from(c: Case) -> u8 {
        c.number()
    }
}

/// A case number outside 1-4.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no test case `{0}`: the paper has cases 1, 2, 3 and 4")]
pub struct UnknownCase(pub String);

impl TryFrom<u8> for Case {
    type Error = UnknownCase;
    fn try_from(n: u8) -> Result<Self, Self::Error> {
        match n {
            1 => Ok(Case::One),
            2 => Ok(Case::Two),
            3 => Ok(Case::Three),
            4 => Ok(Case::Four),
            other => Err(UnknownCase(other.to_string())),
        }
    }
}

impl FromStr for Case {
    type Err = UnknownCase;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.trim()
            .parse::<u8>()
            .map_err(|_| UnknownCase(s.to_owned()))
            .and_then(Case::try_from)
    }
}

impl fmt::Display for Case {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.number())
    }
}

/// A reference trajectory: a case and the rounding of its corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    case: Case,
    corner_width_s: f64,
}

/// A corner width that cannot round the case's corners.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("corner width {width_s} s must be > 0 and < {limit_s} s (the shortest ramp of the case)")]
pub struct BadCornerWidth {
    pub width_s: f64,
    pub limit_s: f64,
}

impl Reference {
    /// The paper's case with the default corner rounding.
    pub fn new(case: Case) -> Self {
        Self {
            case,
            corner_width_s: DEFAULT_CORNER_WIDTH_S,
        }
    }

    /// A case with another corner width (cases 2 and 4; ignored by the smooth cases 1 and 3).
    pub fn with_corner_width(case: Case, corner_width_s: f64) -> Result<Self, BadCornerWidth> {
        let limit_s = match case {
            Case::Four => CASE4_END_S - CASE4_START_S,
            _ => CASE2_PERIOD_S / 2.0,
        };
        if !(corner_width_s.is_finite() && corner_width_s > 0.0 && corner_width_s < limit_s) {
            return Err(BadCornerWidth {
                width_s: corner_width_s,
                limit_s,
            });
        }
        Ok(Self {
            case,
            corner_width_s,
        })
    }

    pub fn case(&self) -> Case {
        self.case
    }

    pub fn corner_width_s(&self) -> f64 {
        self.corner_width_s
    }

    /// The reference and its first three derivatives at t. Allocates nothing.
    pub fn sample(&self, t_s: f64) -> RefSample {
        let [position_m, vel_m_s, acc_m_s2, jerk_m_s3] = match self.case {
            Case::One => case1(t_s),
            Case::Two => triangle(t_s, self.corner_width_s),
            Case::Three => {
                let (a, w) = (CASE3_AMPLITUDE_M, CASE3_FREQ_RAD_S);
                let (s, c) = (w * t_s).sin_cos();
                [a * s, a * w * c, -a * w * w * s, -a * w * w * w * c]
            }
            Case::Four => case4(t_s, self.corner_width_s),
        };
        RefSample {
            t_s,
            position_m,
            vel_m_s,
            acc_m_s2,
            jerk_m_s3,
        }
    }
}

/// Case 1 by the product rule on f(t) = 1 - exp(-a t^3) and g(t) = atan(b sin(w t)), g by Faa
/// di Bruno's formula with atan' = 1/(1+s^2), atan'' = -2s/(1+s^2)^2, atan''' = (6s^2-2)/(1+s^2)^3.
fn case1(t: f64) -> [f64; 4] {
    let (amp, a, b, w) = (
        CASE1_AMPLITUDE_M,
        CASE1_RISE_PER_S3,
        CASE1_INNER_GAIN,
        CASE1_FREQ_RAD_S,
    );
    let e = (-a * t * t * t).exp();
    let t3 = t * t * t;
    let f0 = 1.0 - e;
    let f1 = 3.0 * a * t * t * e;
    let f2 = (6.0 * a * t - 9.0 * a * a * t3 * t) * e;
    let f3 = (6.0 * a - 54.0 * a * a * t3 + 27.0 * a * a * a * t3 * t3) * e;

    let (sin, cos) = (w * t).sin_cos();
    let s0 = b * sin;
    let s1 = b * w * cos;
    let s2 = -b * w * w * sin;
    let s3 = -b * w * w * w * cos;
    let q = 1.0 + s0 * s0;
    let h1 = 1.0 / q;
    let h2 = -2.0 * s0 / (q * q);
    let h3 = (6.0 * s0 * s0 - 2.0) / (q * q * q);
    let g0 = s0.atan();
    let g1 = h1 * s1;
    let g2 = h2 * s1 * s1 + h1 * s2;
    let g3 = h3 * s1 * s1 * s1 + 3.0 * h2 * s1 * s2 + h1 * s3;

    [
        amp * f0 * g0,
        amp * (f1 * g0 + f0 * g1),
        amp * (f2 * g0 + 2.0 * f1 * g1 + f0 * g2),
        amp * (f3 * g0 + 3.0 * f2 * g1 + 3.0 * f1 * g2 + f0 * g3),
    ]
}

/// The 0-6 mm triangle of period 5 s, rising from 0 at t = 0, corners rounded over `w`.
fn triangle(t: f64, w: f64) -> [f64; 4] {
    let half = CASE2_PERIOD_S / 2.0;
    let slope = CASE2_STROKE_M / half;
    let phase = t.rem_euclid(CASE2_PERIOD_S);
    let (mut pos, mut vel) = if phase < half {
        (slope * phase, slope)
    } else {
        (CASE2_STROKE_M - slope * (phase - half), -slope)
    };
    let (mut acc, mut jerk) = (0.0, 0.0);
    // Nearest corner: even multiples of half a period are minima (slope -v to +v), odd maxima.
    let n = (t / half).round();
    let tau = t - n * half;
    if tau.abs() < w / 2.0 {
        let dv = if (n as i64).rem_euclid(2) == 0 {
            2.0 * slope
        } else {
            -2.0 * slope
        };
        let r = rounded_ramp(tau, w);
        let sharp_pos = tau.max(0.0);
        let sharp_vel = if tau >= 0.0 { 1.0 } else { 0.0 };
        pos += dv * (r[0] - sharp_pos);
        vel += dv * (r[1] - sharp_vel);
        acc += dv * r[2];
        jerk += dv * r[3];
    }
    [pos, vel, acc, jerk]
}

/// Case 4: a sum of rounded ramps, starting at rest at 0.
fn case4(t: f64, w: f64) -> [f64; 4] {
    let ramp_m_s = CASE4_STROKE_M / (CASE4_END_S - CASE4_START_S);
    let corners = [
        (CASE4_START_S, ramp_m_s),
        (CASE4_END_S, CASE4_DRIFT_M_S - ramp_m_s),
    ];
    let mut out = [0.0; 4];
    for (t_c, dv) in corners {
        let r = rounded_ramp(t - t_c, w);
        for i in 0..4 {
            out[i] += dv * r[i];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of each derivative against the next, at many points, including
    /// inside every corner window of the first 20 s.
    fn check_derivatives(reference: &Reference, times: &[f64]) {
        let h = 1e-6;
        let peak = |f: fn(&RefSample) -> f64| {
            times
                .iter()
                .map(|&t| f(&reference.sample(t)).abs())
                .fold(0.0, f64::max)
        };
        let peaks = [
            peak(|s| s.vel_m_s),
            peak(|s| s.acc_m_s2),
            peak(|s| s.jerk_m_s3),
        ];
        for &t in times {
            let s = reference.sample(t);
            let p = reference.sample(t + h);
            let m = reference.sample(t - h);
            let d = |a: f64, b: f64| (a - b) / (2.0 * h);
            let pairs = [
                ("vel", d(p.position_m, m.position_m), s.vel_m_s),
                ("acc", d(p.vel_m_s, m.vel_m_s), s.acc_m_s2),
                ("jerk", d(p.acc_m_s2, m.acc_m_s2), s.jerk_m_s3),
            ];
            for ((name, fd, exact), peak) in pairs.into_iter().zip(peaks) {
                // h^2 truncation is relative to the signal's peak (at a window edge the local
                // value is ~0 while its higher derivatives are not); a wrong formula is off by
                // the order of the signal itself.
                assert!(peak > 0.0);
                assert!(
                    (fd - exact).abs() < 1e-5 * peak + 1e-5 * exact.abs(),
                    "case {} t={t}: {name} fd {fd} vs analytic {exact}",
                    reference.case()
                );
            }
        }
    }

    fn times_with_corners(corners: &[f64], w: f64) -> Vec<f64> {
        let mut times: Vec<f64> = (0..400).map(|i| 0.0513 * i as f64 + 0.003).collect();
        for &c in corners {
            for j in -9..=9 {
                times.push(c + j as f64 * w / 19.0 + 1.3e-5);
            }
        }
        times
    }

    #[test]
    fn case_1_and_3_derivatives_match_finite_differences() {
        check_derivatives(&Reference::new(Case::One), &times_with_corners(&[], 0.0));
        check_derivatives(&Reference::new(Case::Three), &times_with_corners(&[], 0.0));
    }

    #[test]
    fn case_2_derivatives_match_finite_differences_in_and_out_of_corners() {
        let r = Reference::new(Case::Two);
        let corners: Vec<f64> = (1..8).map(|i| i as f64 * 2.5).collect();
        check_derivatives(&r, &times_with_corners(&corners, r.corner_width_s()));
    }

    #[test]
    fn case_4_derivatives_match_finite_differences_in_and_out_of_corners() {
        let r = Reference::new(Case::Four);
        let times = times_with_corners(&[CASE4_START_S, CASE4_END_S], r.corner_width_s());
        check_derivatives(&r, &times);
    }

    #[test]
    fn case_2_is_the_triangle_outside_its_corners_and_near_it_inside() {
        let r = Reference::new(Case::Two);
        let w = r.corner_width_s();
        let slope = CASE2_STROKE_M / 2.5;
        let ideal = |t: f64| {
            let ph = t.rem_euclid(5.0);
            if ph < 2.5 {
                slope * ph
            } else {
                CASE2_STROKE_M - slope * (ph - 2.5)
            }
        };
        let mut max_dev: f64 = 0.0;
        for i in 0..200_000 {
            let t = i as f64 * 1e-4;
            let dev = (r.sample(t).position_m - ideal(t)).abs();
            let n = (t / 2.5).round();
            if (t - n * 2.5).abs() >= w / 2.0 {
                assert!(dev < 1e-15, "t={t}: off the triangle by {dev}");
            }
            max_dev = max_dev.max(dev);
        }
        let bound = CORNER_DEVIATION_PER_WIDTH * 2.0 * slope * w;
        assert!(max_dev <= bound * (1.0 + 1e-9), "{max_dev} > {bound}");
        assert!(max_dev > 0.99 * bound, "the bound is reached at the corner");
        // Starts at rest (the plant does).
        assert_eq!(r.sample(0.0).vel_m_s, 0.0);
    }

    #[test]
    fn case_4_ramps_6_mm_in_100_ms_and_holds() {
        let r = Reference::new(Case::Four);
        assert_eq!(r.sample(9.0).position_m, 0.0);
        assert!((r.sample(10.05).position_m - 0.003).abs() < 1e-12);
        assert!((r.sample(10.05).vel_m_s - 0.06).abs() < 1e-12);
        let hold = r.sample(30.0);
        assert!((hold.position_m - (0.006 + CASE4_DRIFT_M_S * (30.0 - 10.1))).abs() < 1e-12);
        assert_eq!(hold.acc_m_s2, 0.0);
    }

    #[test]
    fn case_parses_from_text_and_toml_and_rejects_others() {
        assert_eq!("3".parse::<Case>().unwrap(), Case::Three);
        assert!("5".parse::<Case>().is_err());
        assert!("x".parse::<Case>().unwrap_err().to_string().contains("`x`"));
        #[derive(Deserialize)]
        struct W {
            case: Case,
        }
        assert_eq!(toml::from_str::<W>("case = 4").unwrap().case, Case::Four);
        assert!(toml::from_str::<W>("case = 0").is_err());
        assert!(Reference::with_corner_width(Case::Four, 0.2).is_err());
    }
}
