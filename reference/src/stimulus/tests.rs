use super::*;

const STROKE_M: f64 = 6e-3;

fn limits(rate_hz: f64) -> Limits {
    Limits {
        stroke_m: STROKE_M,
        rate_hz,
    }
}

fn step(amplitude_m: f64, offset_m: f64) -> StimulusSpec {
    StimulusSpec::Step(StepSpec::new(amplitude_m, offset_m))
}

fn dwells(amplitude_m: f64, frequencies_hz: Vec<f64>) -> StimulusSpec {
    StimulusSpec::SineDwells(DwellSpec::new(amplitude_m, 1e-3, frequencies_hz))
}

fn every_kind() -> Vec<StimulusSpec> {
    let csv = std::env::temp_dir().join(format!("stimulus-kinds-{}.csv", std::process::id()));
    std::fs::write(
        &csv,
        "time_s,position_m\n0.2,0\n0.5,1e-3\n0.51,-1e-3\n1.0,0\n",
    )
    .unwrap();
    vec![
        step(3e-4, -1e-3),
        dwells(3e-4, vec![2.0, 30.0, 200.0]),
        StimulusSpec::Chirp(ChirpStimulusSpec {
            amplitude_m: 2e-4,
            offset_m: 0.0,
            f_start_hz: 1.0,
            f_end_hz: 100.0,
            duration_s: 2.0,
            rest_s: 0.5,
            fade_s: 0.1,
        }),
        StimulusSpec::Triangle(TriangleSpec {
            amplitude_m: 2e-3,
            offset_m: 5e-4,
            period_s: 2.0,
            cycles: 2,
            corner_s: 0.02,
        }),
        StimulusSpec::Reversals(ReversalSpec {
            offset_m: 1e-3,
            amplitudes_m: vec![1e-6, 1e-5, 1e-4],
            hold_s: 0.1,
            transition_s: 0.005,
        }),
        StimulusSpec::Csv(CsvSpec {
            path: csv,
            corner_s: 0.02,
        }),
    ]
}

#[test]
fn every_kind_starts_at_rest_at_the_centre_and_has_consistent_derivatives() {
    for spec in every_kind() {
        let s = spec.build(&limits(10_000.0)).unwrap();
        assert_eq!(s.kind(), spec.kind());
        let r0 = s.sample(0.0);
        assert_eq!(
            [r0.position_m, r0.vel_m_s, r0.acc_m_s2, r0.jerk_m_s3],
            [0.0; 4],
            "{}",
            s.kind()
        );
        let n = 20_000;
        let times: Vec<f64> = (0..n)
            .map(|i| s.duration_s() * (i as f64 + 0.31) / n as f64)
            .collect();
        let peak = |f: fn(&RefSample) -> f64| {
            times
                .iter()
                .map(|&t| f(&s.sample(t)).abs())
                .fold(0.0, f64::max)
        };
        let peaks = [
            peak(|r| r.vel_m_s),
            peak(|r| r.acc_m_s2),
            peak(|r| r.jerk_m_s3),
        ];
        let h = 1e-7;
        for &t in &times {
            let (p, m, c) = (s.sample(t + h), s.sample(t - h), s.sample(t));
            let d = |a: f64, b: f64| (a - b) / (2.0 * h);
            let pairs = [
                (d(p.position_m, m.position_m), c.vel_m_s),
                (d(p.vel_m_s, m.vel_m_s), c.acc_m_s2),
                (d(p.acc_m_s2, m.acc_m_s2), c.jerk_m_s3),
            ];
            for (i, (fd, exact)) in pairs.into_iter().enumerate() {
                assert!(
                    (fd - exact).abs() < 1e-4 * peaks[i] + 1e-6 * exact.abs(),
                    "{} t={t}: derivative {} fd {fd} vs {exact}",
                    s.kind(),
                    i + 1
                );
            }
        }
        // it ends at rest at its offset
        let end = s.sample(s.duration_s());
        assert!(
            (end.position_m - s.offset_m()).abs() < 1e-12 && end.vel_m_s.abs() < 1e-12,
            "{}: {end:?}",
            s.kind()
        );
    }
}

#[test]
fn a_step_holds_its_levels_and_rises_as_the_blend_does() {
    let s = step(3e-4, -1e-3).build(&limits(1000.0)).unwrap();
    let up = s.measure_from_s() + default_step_rest_s();
    let w = default_transition_s();
    let hold = default_step_hold_s();
    assert!((s.sample(up - 1e-3).position_m + 1e-3).abs() < 1e-15);
    assert!((s.sample(up + w + 0.5 * hold).position_m - (-1e-3 + 3e-4)).abs() < 1e-15);
    assert!((s.sample(s.duration_s() - 0.01).position_m + 1e-3).abs() < 1e-15);
    // the 10-90 % rise of the reference itself
    let at = |frac: f64| {
        let (mut lo, mut hi) = (up, up + w);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if s.sample(mid).position_m < -1e-3 + frac * 3e-4 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let rise = at(0.9) - at(0.1);
    assert!((rise - step_rise_time_s(w)).abs() < 1e-9, "{rise}");
    assert!((step_rise_time_s(1.0) - STEP_RISE_PER_WIDTH).abs() < 1e-4);
}

#[test]
fn dwells_list_what_the_analysis_fits_and_are_pure_sines_there() {
    let s = dwells(3e-4, vec![2.0, 30.0, 200.0])
        .build(&limits(10_000.0))
        .unwrap();
    let d = s.dwells();
    assert_eq!(d.len(), 3);
    assert_eq!(d[0].start_s, s.measure_from_s());
    for (i, dw) in d.iter().enumerate() {
        let period = 1.0 / dw.frequency_hz;
        assert!(f64::from(dw.settling_cycles) * period >= default_settle_s());
        assert!(dw.cycles >= default_min_fit_cycles());
        assert!(f64::from(dw.cycles) * period >= default_fit_s() - 1e-12);
        // the fitted periods are exactly offset + a sin(w (t - start))
        let fit_from = dw.start_s + f64::from(dw.settling_cycles) * period;
        let fit_to = fit_from + f64::from(dw.cycles) * period;
        for k in 0..200 {
            let t = fit_from + (fit_to - fit_from) * (k as f64 + 0.5) / 200.0;
            let want =
                1e-3 + 3e-4 * (std::f64::consts::TAU * dw.frequency_hz * (t - dw.start_s)).sin();
            assert!((s.sample(t).position_m - want).abs() < 1e-15, "dwell {i}");
        }
        if let Some(next) = d.get(i + 1) {
            assert!(next.start_s >= fit_to, "dwell {i} overlaps the next");
        }
    }
}

#[test]
fn limits_are_refused_naming_the_field_and_the_limit() {
    let e = step(6.5e-3, 0.0)
        .build(&limits(1000.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("amplitude_m") && e.contains("beyond the stroke") && e.contains("0.006 m"),
        "{e}"
    );
    let e = step(4e-3, -3e-3)
        .build(&limits(1000.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("|offset_m| + |amplitude_m| = 0.007"), "{e}");
    let e = dwells(1e-4, vec![10.0, 150.0])
        .build(&limits(1000.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("frequencies_hz[1]")
            && e.contains("above 100 Hz")
            && e.contains("0.2 of its Nyquist"),
        "{e}"
    );
    let e = dwells(1e-4, vec![10.0, 10.0])
        .build(&limits(1000.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("listed twice"), "{e}");
    let mut short = step(1e-4, 0.0);
    if let StimulusSpec::Step(s) = &mut short {
        s.transition_s = 0.001;
    }
    let e = short.build(&limits(1000.0)).unwrap_err().to_string();
    assert!(
        e.contains("transition_s") && e.contains("2 periods at 1000 Hz"),
        "{e}"
    );
    // the same blend is fine at 10 kHz
    short.build(&limits(10_000.0)).unwrap();
    let e = StimulusSpec::Reversals(ReversalSpec {
        offset_m: 5.99e-3,
        amplitudes_m: vec![1e-6, 1e-4],
        hold_s: 0.1,
        transition_s: 0.005,
    })
    .build(&limits(1000.0))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("amplitudes_m[1]") && e.contains("beyond the stroke"),
        "{e}"
    );
    let e = StimulusSpec::Chirp(ChirpStimulusSpec {
        amplitude_m: 1e-4,
        offset_m: 0.0,
        f_start_hz: 50.0,
        f_end_hz: 10.0,
        duration_s: 2.0,
        rest_s: 1.0,
        fade_s: 0.1,
    })
    .build(&limits(1000.0))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("f_end_hz") && e.contains("above f_start_hz"),
        "{e}"
    );
    let e = dwells(1e-4, vec![1e-4])
        .build(&limits(1000.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("3600"), "{e}");
}

#[test]
fn specs_read_from_toml_with_defaults_and_refuse_unknown_fields() {
    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct W {
        stimulus: StimulusSpec,
    }
    let w: W = toml::from_str("[stimulus]\nkind = \"step\"\namplitude_m = 3e-4\n").unwrap();
    assert_eq!(w.stimulus, step(3e-4, 0.0));
    let w: W = toml::from_str(
        "[stimulus]\nkind = \"sine_dwells\"\namplitude_m = 1e-4\nfrequencies_hz = [1, 10]\n",
    )
    .unwrap();
    assert_eq!(w.stimulus.kind(), "sine_dwells");
    let e = toml::from_str::<W>("[stimulus]\nkind = \"step\"\namplitude_m = 3e-4\nhold = 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("hold"), "{e}");
    let e = toml::from_str::<W>("[stimulus]\nkind = \"ramp\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("ramp"), "{e}");
    // JSON (the core's command line) round-trips exactly
    for spec in every_kind() {
        let json = serde_json::to_string(&spec).unwrap();
        assert_eq!(serde_json::from_str::<StimulusSpec>(&json).unwrap(), spec);
    }
}

#[test]
fn log_spacing_includes_both_ends() {
    let f = log_spaced(1.0, 1000.0, 4);
    assert_eq!(f.len(), 13);
    assert_eq!(f[0], 1.0);
    assert!((f[12] - 1000.0).abs() < 1e-9);
    assert!((f[4] - 10.0).abs() < 1e-9);
    assert!(log_spaced(10.0, 1.0, 4).is_empty());
}

/// What the blend costs a loop without feedforward: a first-order lag of tau = 1/67 s (C3's
/// closed loop at Table 2) rises tau ln 9 = 32.8 ms after an ideal step; after the blended
/// one of the default 5 ms it rises by less than 0.2 ms more.
#[test]
fn smoothing_cost() {
    let tau = 1.0 / 67.0;
    let w = default_transition_s();
    let dt: f64 = 1e-6;
    let a = (-dt / tau).exp();
    let rise = |blended: bool| {
        let (mut y, mut t) = (0.0, 0.0);
        let (mut t10, mut t90) = (None, None);
        while t < 0.3 {
            let r = if blended {
                crate::blend::step((t + 0.5 * dt) / w)[0]
            } else {
                1.0
            };
            let y_next = a * y + (1.0 - a) * r;
            for (level, at) in [(0.1, &mut t10), (0.9, &mut t90)] {
                if at.is_none() && y_next >= level {
                    *at = Some(t + dt * (level - y) / (y_next - y));
                }
            }
            y = y_next;
            t += dt;
        }
        t90.unwrap() - t10.unwrap()
    };
    let ideal = rise(false);
    assert!((ideal - tau * 9f64.ln()).abs() < 1e-5, "{ideal}");
    let cost = rise(true) - ideal;
    assert!(cost > 0.0 && cost < 2e-4, "{cost}");
}
