//! Building each kind of stimulus from its spec: the field checks and the moves, dwells, chirp
//! window and polyline that [`Stimulus::sample`] then evaluates.

use super::*;

/// Field checks, each naming the field and the rule.
pub(super) struct Check<'a> {
    pub(super) limits: &'a Limits,
}

impl Check<'_> {
    pub(super) fn fail<T>(field: &str, value: f64, rule: String) -> Result<T, StimulusError> {
        Err(StimulusError::Field {
            field: field.to_owned(),
            value,
            rule,
        })
    }

    pub(super) fn positive(&self, field: &str, v: f64) -> Result<f64, StimulusError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Self::fail(field, v, "must be finite and > 0".into())
        }
    }

    pub(super) fn non_negative(&self, field: &str, v: f64) -> Result<f64, StimulusError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Self::fail(field, v, "must be finite and >= 0".into())
        }
    }

    /// |offset| + |amplitude| within the stroke.
    pub(super) fn within_stroke(
        &self,
        field: &str,
        amplitude_m: f64,
        offset_m: f64,
    ) -> Result<(), StimulusError> {
        if !offset_m.is_finite() {
            return Self::fail("offset_m", offset_m, "must be finite".into());
        }
        if !amplitude_m.is_finite() {
            return Self::fail(field, amplitude_m, "must be finite".into());
        }
        let reach = offset_m.abs() + amplitude_m.abs();
        if reach > self.limits.stroke_m * (1.0 + 1e-12) {
            return Self::fail(
                field,
                amplitude_m,
                format!(
                    "|offset_m| + |{field}| = {reach} m is beyond the stroke: at most {} m (the \
                     valve's stroke_m) either side of the centre",
                    self.limits.stroke_m
                ),
            );
        }
        Ok(())
    }

    pub(super) fn frequency(&self, field: &str, f: f64) -> Result<f64, StimulusError> {
        self.positive(field, f)?;
        let max = self.limits.max_frequency_hz();
        if f > max {
            return Self::fail(
                field,
                f,
                format!(
                    "above {max} Hz, the highest frequency the loop's {} Hz carries ({} of its \
                     Nyquist frequency: ten samples per period)",
                    self.limits.rate_hz, MAX_FREQUENCY_FRACTION_OF_NYQUIST
                ),
            );
        }
        Ok(f)
    }

    pub(super) fn blend(&self, field: &str, w: f64) -> Result<f64, StimulusError> {
        self.positive(field, w)?;
        let min = self.limits.min_blend_s();
        if w < min * (1.0 - 1e-12) {
            return Self::fail(
                field,
                w,
                format!(
                    "shorter than {min} s, {MIN_BLEND_PERIODS} periods at {} Hz: the loop would \
                     not see the blend",
                    self.limits.rate_hz
                ),
            );
        }
        Ok(w)
    }

    pub(super) fn items(&self, field: &str, n: usize) -> Result<(), StimulusError> {
        if n == 0 || n > MAX_ITEMS {
            return Self::fail(
                field,
                n as f64,
                format!("must list 1 to {MAX_ITEMS} values"),
            );
        }
        Ok(())
    }
}

/// The lead rest and, for an offset, the move to it: (moves, time the stimulus proper starts).
fn lead_and_approach(offset_m: f64) -> (Vec<Move>, f64) {
    if offset_m == 0.0 {
        return (Vec::new(), LEAD_S);
    }
    let approach = Move {
        start_s: LEAD_S,
        width_s: APPROACH_S,
        from_m: 0.0,
        to_m: offset_m,
    };
    (vec![approach], LEAD_S + APPROACH_S + APPROACH_REST_S)
}

pub(super) fn build_step(c: &Check, s: &StepSpec) -> Result<Stimulus, StimulusError> {
    c.within_stroke("amplitude_m", s.amplitude_m, s.offset_m)?;
    if s.amplitude_m == 0.0 {
        return Check::fail("amplitude_m", 0.0, "must not be 0".into());
    }
    let w = c.blend("transition_s", s.transition_s)?;
    c.positive("hold_s", s.hold_s)?;
    if s.hold_s <= w {
        return Check::fail(
            "hold_s",
            s.hold_s,
            format!("must be longer than transition_s ({w} s): a step needs a plateau"),
        );
    }
    c.positive("rest_s", s.rest_s)?;
    let (mut moves, start) = lead_and_approach(s.offset_m);
    let (lo, hi) = (s.offset_m, s.offset_m + s.amplitude_m);
    let up_s = start + s.rest_s;
    let down_s = up_s + w + s.hold_s;
    moves.push(Move {
        start_s: up_s,
        width_s: w,
        from_m: lo,
        to_m: hi,
    });
    moves.push(Move {
        start_s: down_s,
        width_s: w,
        from_m: hi,
        to_m: lo,
    });
    let mut out = Stimulus::new("step", s.offset_m, start, down_s + w + s.hold_s);
    out.moves = moves;
    Ok(out)
}

pub(super) fn build_dwells(c: &Check, s: &DwellSpec) -> Result<Stimulus, StimulusError> {
    c.within_stroke("amplitude_m", s.amplitude_m, s.offset_m)?;
    c.positive("amplitude_m", s.amplitude_m)?;
    c.items("frequencies_hz", s.frequencies_hz.len())?;
    c.non_negative("settle_s", s.settle_s)?;
    c.positive("fit_s", s.fit_s)?;
    if s.min_fit_cycles == 0 {
        return Check::fail("min_fit_cycles", 0.0, "must be at least 1".into());
    }
    c.positive("fade_s", s.fade_s)?;
    let (moves, mut t) = lead_and_approach(s.offset_m);
    let mut out = Stimulus::new("sine_dwells", s.offset_m, t, 0.0);
    for (i, &f) in s.frequencies_hz.iter().enumerate() {
        let field = format!("frequencies_hz[{i}]");
        c.frequency(&field, f)?;
        if s.frequencies_hz[..i].contains(&f) {
            return Check::fail(&field, f, "is listed twice".into());
        }
        let period_s = 1.0 / f;
        let fade_s = s.fade_s.min(period_s);
        c.blend("fade_s", fade_s)?;
        let settling_cycles = ((s.settle_s * f).ceil() as u32).max(1);
        let cycles = ((s.fit_s * f).ceil() as u32).max(s.min_fit_cycles);
        let fade_out_at_s = f64::from(settling_cycles + cycles) * period_s;
        let end_s = fade_out_at_s + fade_s;
        if t + end_s > MAX_DURATION_S {
            return Check::fail(
                &field,
                f,
                format!("the dwells up to this one last longer than {MAX_DURATION_S} s"),
            );
        }
        out.dwell_segments.push(DwellSegment {
            start_s: t,
            frequency_hz: f,
            amplitude_m: s.amplitude_m,
            fade_in_s: fade_s,
            fade_out_at_s,
            end_s,
        });
        out.dwells.push(Dwell {
            frequency_hz: f,
            start_s: t,
            settling_cycles,
            cycles,
        });
        t += end_s;
    }
    // a rest after the last fade, for the loop to come back
    out.duration_s = t + LEAD_S;
    out.moves = moves;
    Ok(out)
}

pub(super) fn build_chirp(c: &Check, s: &ChirpStimulusSpec) -> Result<Stimulus, StimulusError> {
    c.within_stroke("amplitude_m", s.amplitude_m, s.offset_m)?;
    c.positive("amplitude_m", s.amplitude_m)?;
    c.frequency("f_start_hz", s.f_start_hz)?;
    c.frequency("f_end_hz", s.f_end_hz)?;
    if s.f_end_hz <= s.f_start_hz {
        return Check::fail(
            "f_end_hz",
            s.f_end_hz,
            format!("must be above f_start_hz ({} Hz)", s.f_start_hz),
        );
    }
    c.positive("duration_s", s.duration_s)?;
    c.non_negative("rest_s", s.rest_s)?;
    c.blend("fade_s", s.fade_s)?;
    if s.fade_s > 0.25 * s.duration_s {
        return Check::fail(
            "fade_s",
            s.fade_s,
            format!(
                "must be at most a quarter of duration_s ({} s)",
                s.duration_s
            ),
        );
    }
    let (moves, start) = lead_and_approach(s.offset_m);
    let chirp_at = start + s.rest_s;
    let mut out = Stimulus::new(
        "chirp",
        s.offset_m,
        start,
        chirp_at + s.duration_s + s.rest_s,
    );
    out.moves = moves;
    out.chirp = Some(ChirpSegment {
        start_s: chirp_at,
        duration_s: s.duration_s,
        f_start_hz: s.f_start_hz,
        f_end_hz: s.f_end_hz,
        amplitude_m: s.amplitude_m,
        fade_s: s.fade_s,
    });
    Ok(out)
}

pub(super) fn build_triangle(c: &Check, s: &TriangleSpec) -> Result<Stimulus, StimulusError> {
    c.within_stroke("amplitude_m", s.amplitude_m, s.offset_m)?;
    c.positive("amplitude_m", s.amplitude_m)?;
    c.positive("period_s", s.period_s)?;
    if s.cycles == 0 || s.cycles as usize > MAX_ITEMS {
        return Check::fail(
            "cycles",
            f64::from(s.cycles),
            format!("must be 1 to {MAX_ITEMS}"),
        );
    }
    let w = c.blend("corner_s", s.corner_s)?;
    if w >= 0.25 * s.period_s {
        return Check::fail(
            "corner_s",
            w,
            format!(
                "must be shorter than a quarter of period_s ({} s)",
                s.period_s
            ),
        );
    }
    let (moves, start) = lead_and_approach(s.offset_m);
    let (q, a) = (0.25 * s.period_s, s.amplitude_m);
    let mut t_s = vec![start, start + q];
    let mut p_m = vec![0.0, a];
    for _ in 0..s.cycles {
        let t = t_s[t_s.len() - 1];
        t_s.extend([t + 2.0 * q, t + 4.0 * q]);
        p_m.extend([-a, a]);
    }
    let end = t_s[t_s.len() - 1] + q;
    t_s.push(end);
    p_m.push(0.0);
    let mut out = Stimulus::new("triangle", s.offset_m, start, end + w + LEAD_S);
    out.moves = moves;
    out.polyline = Some(Polyline::new(t_s, p_m, w));
    Ok(out)
}

pub(super) fn build_reversals(c: &Check, s: &ReversalSpec) -> Result<Stimulus, StimulusError> {
    c.items("amplitudes_m", s.amplitudes_m.len())?;
    let w = c.blend("transition_s", s.transition_s)?;
    c.positive("hold_s", s.hold_s)?;
    if s.hold_s <= w {
        return Check::fail(
            "hold_s",
            s.hold_s,
            format!("must be longer than transition_s ({w} s): each level needs a dwell"),
        );
    }
    let (mut moves, start) = lead_and_approach(s.offset_m);
    let mut t = start + s.hold_s;
    let mut level = s.offset_m;
    for (i, &a) in s.amplitudes_m.iter().enumerate() {
        let field = format!("amplitudes_m[{i}]");
        c.positive(&field, a)?;
        c.within_stroke(&field, a, s.offset_m)?;
        for to in [s.offset_m + a, s.offset_m, s.offset_m - a, s.offset_m] {
            moves.push(Move {
                start_s: t,
                width_s: w,
                from_m: level,
                to_m: to,
            });
            level = to;
            t += w + s.hold_s;
        }
    }
    let mut out = Stimulus::new("reversals", s.offset_m, start, t);
    out.moves = moves;
    Ok(out)
}

pub(super) fn build_csv(c: &Check, s: &CsvSpec) -> Result<Stimulus, StimulusError> {
    let w = c.blend("corner_s", s.corner_s)?;
    let (t_s, p_m) = csv::load(&s.path, c.limits.stroke_m, MAX_DURATION_S)?;
    let end = t_s[t_s.len() - 1];
    let mut out = Stimulus::new("csv", 0.0, 0.0, end + 0.5 * w);
    out.polyline = Some(Polyline::new(t_s, p_m, w));
    Ok(out)
}
