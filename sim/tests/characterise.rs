//! The offline characterisation: what a test asks of the stimuli, runs in parallel giving the
//! serial result, and a run that ended early giving the figures of what was measured.

use controllers::ControllerKind;
use sim::characterise::{
    analyse, offline_loop, plan_jobs, run_job, run_jobs, Figures, Test, TestSpec, Trace,
};

fn spec(test: Test, amplitudes_pct: &[f64]) -> TestSpec {
    TestSpec {
        amplitudes_pct: amplitudes_pct.to_vec(),
        ..TestSpec::new(test)
    }
}

#[test]
fn parallel_runs_give_the_serial_results() {
    let loops = [
        offline_loop(ControllerKind::C3, 2000.0, 1.0),
        offline_loop(ControllerKind::C1Qs, 2000.0, 1.0),
    ];
    let tests = [
        spec(Test::StepResponse, &[5.0, 25.0]),
        TestSpec {
            frequencies_hz: Some(vec![2.0, 20.0, 150.0]),
            ..spec(Test::FrequencyResponse, &[5.0])
        },
    ];
    let jobs = plan_jobs(&loops, &tests).unwrap();
    assert_eq!(jobs.len(), 6);
    let json = |threads| {
        let rows: Vec<_> = run_jobs(&jobs, threads)
            .into_iter()
            .map(Result::unwrap)
            .collect();
        serde_json::to_string(&rows).unwrap()
    };
    let serial = json(1);
    assert_eq!(json(3), serial);
    // in job order: loops outermost, then tests, then amplitudes
    let rows: serde_json::Value = serde_json::from_str(&serial).unwrap();
    let order: Vec<(String, String, f64)> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["controller"].as_str().unwrap().to_owned(),
                r["test"].as_str().unwrap().to_owned(),
                r["amplitude_pct"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(order[0], ("C3".into(), "step_response".into(), 5.0));
    assert_eq!(order[1], ("C3".into(), "step_response".into(), 25.0));
    assert_eq!(order[2], ("C3".into(), "frequency_response".into(), 5.0));
    assert_eq!(order[5].0, "C1-qs");
    // the stable keys are there
    for key in [
        "rise_time_s",
        "overshoot_pct",
        "settling_time_s",
        "steps",
        "unmeasured",
    ] {
        assert!(rows[0].get(key).is_some(), "{key}");
    }
    for key in ["bandwidth_3db_hz", "phase_90_hz", "points", "incomplete"] {
        assert!(rows[2].get(key).is_some(), "{key}");
    }
    for key in ["frequency_hz", "gain_db", "phase_deg"] {
        assert!(rows[2]["points"][0].get(key).is_some(), "{key}");
    }
}

/// A run cut at `fraction` of its cycles and marked as ended early (what the bench hands the
/// analysis when the core went to its safe state).
fn cut(trace: &Trace, fraction: f64) -> Trace {
    let n = (trace.reference_m.len() as f64 * fraction) as usize;
    Trace {
        reference_m: trace.reference_m[..n].to_vec(),
        position_m: trace.position_m[..n].to_vec(),
        ended_early: true,
        ..trace.clone()
    }
}

#[test]
fn a_run_that_ended_early_gives_the_figures_of_what_was_measured_marked_incomplete() {
    let lp = offline_loop(ControllerKind::C3, 1000.0, 1.0);
    // dwells: cut inside the second of three
    let fr = TestSpec {
        frequencies_hz: Some(vec![5.0, 10.0, 20.0]),
        ..spec(Test::FrequencyResponse, &[5.0])
    };
    let job = plan_jobs(std::slice::from_ref(&lp), &[fr])
        .unwrap()
        .remove(0);
    let full = run_job(&job).unwrap();
    let dwells = job.run.built.dwells();
    let cut_at_s = dwells[1].start_s + (f64::from(dwells[1].settling_cycles) + 1.5) / 10.0;
    let fraction = cut_at_s / job.run.built.duration_s();
    let early = analyse(
        job.test,
        &job.run.built,
        &cut(&full.trace, fraction),
        lp.nominal_params.stroke_m,
    )
    .unwrap();
    let (Figures::Frequency(all), Figures::Frequency(part)) = (&full.figures, &early) else {
        panic!("dwell reports")
    };
    assert!(!all.coverage.incomplete && part.coverage.incomplete);
    // the first dwell was measured whole: the same figures
    assert_eq!(part.points[0].gain_db, all.points[0].gain_db);
    assert!(!part.points[0].incomplete);
    // the second over the one whole period it had
    assert!(part.points[1].incomplete && part.points[1].cycles_fitted == 1);
    assert!((part.points[1].gain_db.unwrap() - all.points[1].gain_db.unwrap()).abs() < 0.05);
    // the third not at all, with the reason
    assert!(part.points[2].gain_db.is_none());
    let why = part.points[2].unmeasured["gain_db"].to_string();
    assert!(why.contains("measured until"), "{why}");
    assert_eq!(early.figure("incomplete"), Some(Ok(1.0)));

    // a step run cut during the second step's plateau: the first step is whole
    let job = plan_jobs(
        std::slice::from_ref(&lp),
        &[spec(Test::StepResponse, &[5.0])],
    )
    .unwrap()
    .remove(0);
    let full = run_job(&job).unwrap();
    let early = analyse(
        job.test,
        &job.run.built,
        &cut(&full.trace, 0.8),
        lp.nominal_params.stroke_m,
    )
    .unwrap();
    let (Figures::Step(all), Figures::Step(part)) = (&full.figures, &early) else {
        panic!("step reports")
    };
    assert_eq!(all.steps.len(), 2);
    assert_eq!(part.steps.len(), 2);
    assert!(part.coverage.incomplete && !all.coverage.incomplete);
    assert!(!part.steps[0].incomplete && part.steps[1].incomplete);
    assert_eq!(part.steps[0].rise_time_s, all.steps[0].rise_time_s);
    assert_eq!(part.steps[1].rise_time_s, all.steps[1].rise_time_s);
}

#[test]
fn amplitudes_beyond_the_stroke_and_frequencies_beyond_the_rate_are_refused_naming_the_limit() {
    let lp = offline_loop(ControllerKind::C3, 1000.0, 1.0);
    let too_big = TestSpec {
        offset_pct: 20.0,
        ..spec(Test::StepResponse, &[5.0, 90.0])
    };
    let e = plan_jobs(std::slice::from_ref(&lp), &[too_big])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("amplitude 90 %") && e.contains("110 % of the stroke") && e.contains("0.006 m"),
        "{e}"
    );
    assert!(e.contains("step C3 at 1000 Hz, delay 1"), "{e}");
    let too_fast = TestSpec {
        frequencies_hz: Some(vec![10.0, 120.0]),
        ..spec(Test::FrequencyResponse, &[5.0])
    };
    let e = plan_jobs(&[lp], &[too_fast]).unwrap_err().to_string();
    assert!(
        e.contains("frequencies_hz[1]") && e.contains("above 100 Hz") && e.contains("Nyquist"),
        "{e}"
    );
}

#[test]
fn the_threshold_is_one_run_of_growing_reversals_and_hysteresis_a_slow_triangle() {
    let lp = offline_loop(ControllerKind::C3, 1000.0, 1.0);
    let jobs = plan_jobs(
        &[lp],
        &[
            spec(Test::Threshold, &[0.002, 0.01, 0.05]),
            spec(Test::Hysteresis, &[50.0]),
        ],
    )
    .unwrap();
    assert_eq!(jobs.len(), 2);
    assert_eq!(jobs[0].run.amplitude_pct, None);
    assert_eq!(jobs[1].run.amplitude_pct, Some(50.0));
    let t = run_job(&jobs[0]).unwrap();
    let Figures::Threshold(r) = &t.figures else {
        panic!("a threshold report")
    };
    // two reversals per amplitude, each of exactly that amplitude
    assert_eq!(r.reversals.len(), 6);
    for (i, v) in r.reversals.iter().enumerate() {
        let want = [0.002, 0.01, 0.05][i / 2] / 100.0 * 6e-3;
        assert!(
            (v.amplitude_m - want).abs() < 1e-12,
            "{i}: {}",
            v.amplitude_m
        );
    }
    assert!(t.figures.figure("threshold_pct").is_some());
    assert!(t.figures.figure("bandwidth_3db_hz").is_none());
}
