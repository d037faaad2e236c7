//! The pieces a stimulus is the sum of, each sampled with its analytic derivatives and
//! allocation-free: blended level changes ([`Move`]), a polyline with rounded corners
//! ([`Polyline`]), faded sine dwells ([`DwellSegment`]) and a faded linear chirp ([`ChirpSegment`]).

use std::f64::consts::TAU;

use crate::blend::{rounded_ramp, timed_step};

/// [position, velocity, acceleration, jerk].
pub type Derivs = [f64; 4];

fn add(a: &mut Derivs, b: Derivs) {
    for i in 0..4 {
        a[i] += b[i];
    }
}

/// A change of level from `from_m` to `to_m` blended with S over [start_s, start_s + width_s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    pub start_s: f64,
    pub width_s: f64,
    pub from_m: f64,
    pub to_m: f64,
}

/// The level a sequence of non-overlapping moves (sorted by start) gives at t; 0 before the
/// first.
pub fn sample_moves(moves: &[Move], t: f64) -> Derivs {
    let i = moves.partition_point(|m| m.start_s <= t);
    let Some(m) = i.checked_sub(1).map(|i| moves[i]) else {
        return [moves.first().map_or(0.0, |m| m.from_m), 0.0, 0.0, 0.0];
    };
    let d = m.to_m - m.from_m;
    let s = timed_step(t - m.start_s, m.width_s);
    [m.from_m + d * s[0], d * s[1], d * s[2], d * s[3]]
}

/// The straight lines through (t_i, p_i), held flat before the first point and after the
/// last, convolved with the blend kernel S'(t/w)/w: every corner (the first and last points
/// included) is rounded over a window of width w centred on it, and nothing else changes.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    t_s: Vec<f64>,
    p_m: Vec<f64>,
    /// Slope of segment i, from point i to point i + 1.
    slope: Vec<f64>,
    /// Velocity change at point i.
    corner_dv: Vec<f64>,
    width_s: f64,
}

impl Polyline {
    /// `t_s` strictly increasing, at least two points, the same length as `p_m` (the callers
    /// check; this is not for untrusted input).
    pub fn new(t_s: Vec<f64>, p_m: Vec<f64>, width_s: f64) -> Self {
        debug_assert!(t_s.len() >= 2 && t_s.len() == p_m.len());
        let slope: Vec<f64> = t_s
            .windows(2)
            .zip(p_m.windows(2))
            .map(|(t, p)| (p[1] - p[0]) / (t[1] - t[0]))
            .collect();
        let n = t_s.len();
        let corner_dv = (0..n)
            .map(|i| {
                let after = slope.get(i).copied().unwrap_or(0.0);
                let before = i.checked_sub(1).map_or(0.0, |j| slope[j]);
                after - before
            })
            .collect();
        Self {
            t_s,
            p_m,
            slope,
            corner_dv,
            width_s,
        }
    }

    pub fn points(&self) -> usize {
        self.t_s.len()
    }

    pub fn end_s(&self) -> f64 {
        self.t_s[self.t_s.len() - 1]
    }

    pub fn sample(&self, t: f64) -> Derivs {
        let (ts, n) = (&self.t_s, self.t_s.len());
        let (pos, vel) = if t < ts[0] {
            (self.p_m[0], 0.0)
        } else if t >= ts[n - 1] {
            (self.p_m[n - 1], 0.0)
        } else {
            let i = ts.partition_point(|&x| x <= t) - 1;
            (self.p_m[i] + self.slope[i] * (t - ts[i]), self.slope[i])
        };
        let mut out = [pos, vel, 0.0, 0.0];
        let half = 0.5 * self.width_s;
        let lo = ts.partition_point(|&x| x < t - half);
        let hi = ts.partition_point(|&x| x <= t + half);
        for (j, &t_j) in ts.iter().enumerate().take(hi).skip(lo) {
            let tau = t - t_j;
            let r = rounded_ramp(tau, self.width_s);
            let (sharp_p, sharp_v) = if tau >= 0.0 { (tau, 1.0) } else { (0.0, 0.0) };
            let dv = self.corner_dv[j];
            add(
                &mut out,
                [
                    dv * (r[0] - sharp_p),
                    dv * (r[1] - sharp_v),
                    dv * r[2],
                    dv * r[3],
                ],
            );
        }
        out
    }
}

/// An envelope rising from 0 to 1 over `fade_in_s`, 1 until `fade_out_at_s`, falling back to 0
/// at `end_s` (times from the segment's start), each fade the blend S.
fn envelope(tau: f64, fade_in_s: f64, fade_out_at_s: f64, end_s: f64) -> Derivs {
    if tau < fade_in_s {
        timed_step(tau, fade_in_s)
    } else if tau > fade_out_at_s {
        let e = timed_step(end_s - tau, end_s - fade_out_at_s);
        [e[0], -e[1], e[2], -e[3]]
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// The product rule to the third derivative: (e s), (e s)', (e s)'', (e s)'''.
fn product(e: Derivs, s: Derivs) -> Derivs {
    [
        e[0] * s[0],
        e[1] * s[0] + e[0] * s[1],
        e[2] * s[0] + 2.0 * e[1] * s[1] + e[0] * s[2],
        e[3] * s[0] + 3.0 * e[2] * s[1] + 3.0 * e[1] * s[2] + e[0] * s[3],
    ]
}

/// One sine dwell: amplitude a, frequency f, from `start_s`: a E(tau) sin(2 pi f tau), the
/// envelope E fading in over `fade_in_s`, whole at full amplitude until `fade_out_at_s`, fading
/// out until `end_s` (times from the start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DwellSegment {
    pub start_s: f64,
    pub frequency_hz: f64,
    pub amplitude_m: f64,
    pub fade_in_s: f64,
    pub fade_out_at_s: f64,
    pub end_s: f64,
}

impl DwellSegment {
    fn sample(&self, t: f64) -> Derivs {
        let tau = t - self.start_s;
        if !(0.0..self.end_s).contains(&tau) {
            return [0.0; 4];
        }
        let w = TAU * self.frequency_hz;
        let (sin, cos) = (w * tau).sin_cos();
        let s = [sin, w * cos, -w * w * sin, -w * w * w * cos];
        let e = envelope(tau, self.fade_in_s, self.fade_out_at_s, self.end_s);
        product(e, s).map(|x| self.amplitude_m * x)
    }
}

/// The dwells (contiguous, sorted by start) at t.
pub fn sample_dwells(dwells: &[DwellSegment], t: f64) -> Derivs {
    let i = dwells.partition_point(|d| d.start_s <= t);
    match i.checked_sub(1) {
        Some(i) => dwells[i].sample(t),
        None => [0.0; 4],
    }
}

/// A linear chirp from `f_start_hz` to `f_end_hz` over `duration_s` from `start_s`, faded in
/// and out over `fade_s` at its ends: a E(tau) sin(2 pi (f0 tau + (f1 - f0) tau^2 / 2D)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChirpSegment {
    pub start_s: f64,
    pub duration_s: f64,
    pub f_start_hz: f64,
    pub f_end_hz: f64,
    pub amplitude_m: f64,
    pub fade_s: f64,
}

impl ChirpSegment {
    pub fn sample(&self, t: f64) -> Derivs {
        let tau = t - self.start_s;
        if !(0.0..self.duration_s).contains(&tau) {
            return [0.0; 4];
        }
        let sweep_hz_s = (self.f_end_hz - self.f_start_hz) / self.duration_s;
        let phase = TAU * (self.f_start_hz * tau + 0.5 * sweep_hz_s * tau * tau);
        let p1 = TAU * (self.f_start_hz + sweep_hz_s * tau);
        let p2 = TAU * sweep_hz_s;
        let (sin, cos) = phase.sin_cos();
        // d^n/dtau^n sin(phase(tau)) with phase''' = 0
        let s = [
            sin,
            cos * p1,
            -sin * p1 * p1 + cos * p2,
            -cos * p1 * p1 * p1 - 3.0 * sin * p1 * p2,
        ];
        let e = envelope(
            tau,
            self.fade_s,
            self.duration_s - self.fade_s,
            self.duration_s,
        );
        product(e, s).map(|x| self.amplitude_m * x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of each derivative against the next, relative to the peaks.
    fn check(f: impl Fn(f64) -> Derivs, times: &[f64]) {
        let h = 1e-7;
        let peak = |d: usize| times.iter().map(|&t| f(t)[d].abs()).fold(0.0, f64::max);
        let peaks = [peak(1), peak(2), peak(3)];
        for &t in times {
            let (p, m, s) = (f(t + h), f(t - h), f(t));
            for d in 0..3 {
                let fd = (p[d] - m[d]) / (2.0 * h);
                assert!(
                    (fd - s[d + 1]).abs() < 1e-4 * peaks[d] + 1e-6 * s[d + 1].abs(),
                    "t={t} d={d}: fd {fd} vs {}",
                    s[d + 1]
                );
            }
        }
    }

    fn grid(from: f64, to: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| from + (to - from) * (i as f64 + 0.37) / n as f64)
            .collect()
    }

    #[test]
    fn every_piece_has_consistent_derivatives() {
        let moves = [
            Move {
                start_s: 0.1,
                width_s: 0.01,
                from_m: 0.0,
                to_m: 1e-3,
            },
            Move {
                start_s: 0.3,
                width_s: 0.02,
                from_m: 1e-3,
                to_m: -2e-3,
            },
        ];
        check(|t| sample_moves(&moves, t), &grid(0.0, 0.5, 3000));
        // corners closer than the window: the roundings overlap and still add up
        let poly = Polyline::new(
            vec![0.05, 0.06, 0.2, 0.21, 0.4],
            vec![0.0, 1e-4, 2e-3, -1e-3, 0.0],
            0.02,
        );
        check(|t| poly.sample(t), &grid(0.0, 0.5, 4000));
        let dwell = [
            DwellSegment {
                start_s: 0.0,
                frequency_hz: 10.0,
                amplitude_m: 1e-3,
                fade_in_s: 0.05,
                fade_out_at_s: 0.3,
                end_s: 0.35,
            },
            DwellSegment {
                start_s: 0.35,
                frequency_hz: 40.0,
                amplitude_m: 1e-3,
                fade_in_s: 0.025,
                fade_out_at_s: 0.4,
                end_s: 0.425,
            },
        ];
        check(|t| sample_dwells(&dwell, t), &grid(0.0, 0.8, 5000));
        let chirp = ChirpSegment {
            start_s: 0.1,
            duration_s: 1.0,
            f_start_hz: 1.0,
            f_end_hz: 30.0,
            amplitude_m: 1e-3,
            fade_s: 0.1,
        };
        check(|t| chirp.sample(t), &grid(0.0, 1.2, 5000));
    }

    #[test]
    fn a_polyline_is_its_lines_outside_the_corner_windows() {
        let poly = Polyline::new(vec![1.0, 2.0, 3.0], vec![0.0, 1e-3, 0.0], 0.02);
        for (t, want) in [(0.5, 0.0), (1.5, 0.5e-3), (2.5, 0.5e-3), (4.0, 0.0)] {
            assert!((poly.sample(t)[0] - want).abs() < 1e-15, "t={t}");
        }
        // the rounding departs by at most 35/512 |dv| w (the cases' bound)
        let dev = (poly.sample(2.0)[0] - 1e-3).abs();
        let bound = crate::CORNER_DEVIATION_PER_WIDTH * 2e-3 * 0.02;
        assert!((dev - bound).abs() < 1e-15, "{dev} vs {bound}");
    }

    #[test]
    fn a_dwell_is_a_pure_sine_between_its_fades_and_zero_outside() {
        let d = DwellSegment {
            start_s: 1.0,
            frequency_hz: 5.0,
            amplitude_m: 2e-3,
            fade_in_s: 0.05,
            fade_out_at_s: 0.6,
            end_s: 0.65,
        };
        for t in grid(1.05, 1.6, 100) {
            let want = 2e-3 * (TAU * 5.0 * (t - 1.0)).sin();
            assert!((d.sample(t)[0] - want).abs() < 1e-15);
        }
        assert_eq!(d.sample(0.99), [0.0; 4]);
        assert_eq!(d.sample(1.650_001), [0.0; 4]);
    }
}
