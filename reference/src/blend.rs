//! The C3 polynomial blend every smoothed reference is made of: S(x) = 35x^4 - 84x^5 + 70x^6 -
//! 20x^7 rises from 0 to 1 on [0, 1] with its first three derivatives 0 at both ends, so a
//! position (a step) or a velocity (a rounded corner) blended with it keeps x1d''' finite.

/// Largest slope of S (at x = 1/2): a blended step of height h over w peaks at this h / w.
pub const PEAK_SLOPE: f64 = 140.0 / 64.0;

/// S and its first three derivatives in x, for x clamped to [0, 1].
#[inline]
pub fn step(x: f64) -> [f64; 4] {
    if x <= 0.0 {
        return [0.0; 4];
    }
    if x >= 1.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let x2 = x * x;
    let x3 = x2 * x;
    let x4 = x3 * x;
    [
        35.0 * x4 - 84.0 * x4 * x + 70.0 * x4 * x2 - 20.0 * x4 * x3,
        140.0 * x3 - 420.0 * x4 + 420.0 * x4 * x - 140.0 * x4 * x2,
        420.0 * x2 - 1680.0 * x3 + 2100.0 * x4 - 840.0 * x4 * x,
        840.0 * x - 5040.0 * x2 + 8400.0 * x3 - 4200.0 * x4,
    ]
}

/// A step from 0 to 1 over [0, w] in time: [position, velocity, acceleration, jerk] at tau.
#[inline]
pub fn timed_step(tau: f64, w: f64) -> [f64; 4] {
    let s = step(tau / w);
    [s[0], s[1] / w, s[2] / (w * w), s[3] / (w * w * w)]
}

/// A rounded corner of unit velocity change centred at tau = 0 over a window of width w:
/// [position, velocity, acceleration, jerk] of the smoothed ramp max(tau, 0) (the ramp
/// convolved with S'(t/w)/w).
#[inline]
pub fn rounded_ramp(tau: f64, w: f64) -> [f64; 4] {
    let x = tau / w + 0.5;
    if x <= 0.0 {
        return [0.0; 4];
    }
    if x >= 1.0 {
        return [tau, 1.0, 0.0, 0.0];
    }
    let x2 = x * x;
    let x3 = x2 * x;
    let x4 = x3 * x;
    // the antiderivative of S, which is 0 at x = 0 (the operations of the cases' first
    // version, kept so that their references stay bit for bit what they were)
    let integral = 7.0 * x4 * x - 14.0 * x4 * x2 + 10.0 * x4 * x3 - 2.5 * x4 * x4;
    let s = step(x);
    [w * integral, s[0], s[1] / w, s[2] / (w * w)]
}

/// Where S crosses `level` in (0, 1), by bisection (S is monotonic): the fraction of the
/// blend's width at which a blended step reaches `level` of its height.
pub fn crossing(level: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if step(mid)[0] < level {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences_and_vanish_at_the_ends() {
        let h = 1e-6;
        for i in 1..100 {
            let x = i as f64 / 100.0;
            let (p, m, s) = (step(x + h), step(x - h), step(x));
            for d in 0..3 {
                let fd = (p[d] - m[d]) / (2.0 * h);
                assert!(
                    (fd - s[d + 1]).abs() < 1e-5,
                    "x={x} d={d}: {fd} vs {}",
                    s[d + 1]
                );
            }
        }
        for x in [0.0, 1.0] {
            // the inner formula at the ends, not the clamped branch
            let e = step(x + if x == 0.0 { 1e-9 } else { -1e-9 });
            assert!(
                e[1].abs() < 1e-12 && e[2].abs() < 1e-9 && e[3].abs() < 1e-5,
                "{e:?}"
            );
        }
        assert!((step(0.5)[1] - PEAK_SLOPE).abs() < 1e-12);
        assert!((step(0.5)[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_crossings_are_symmetric() {
        let x10 = crossing(0.1);
        assert!((step(x10)[0] - 0.1).abs() < 1e-12);
        assert!((crossing(0.9) - (1.0 - x10)).abs() < 1e-12);
    }
}
