//! A user trajectory from a CSV file: one `time_s,position_m` point per line, read and checked
//! line by line; every refusal names the file and the line.
//!
//! Accepted: blank lines and lines starting with `#` anywhere; one header line before the first
//! point (its first field not a number, e.g. `time_s,position_m`); fields separated by a comma,
//! spaces around them ignored. Times in s, strictly increasing, from 0 on; positions in m,
//! within the valve's stroke. The run starts with the spool at the centre, so a file whose first
//! point is at t = 0 must start at 0 m; one that starts later is reached by a straight line from
//! (0 s, 0 m).

use std::path::Path;

use super::StimulusError;

/// Largest file read, bytes (a 1 kHz trajectory of an hour is ~90 MB; 64 MiB bounds the
/// memory a mistyped path to a huge file can take).
pub const MAX_FILE_BYTES: u64 = 64 << 20;
/// Most points kept.
pub const MAX_POINTS: usize = 4_000_000;

/// The points of a trajectory file: times and positions, (0, 0) prepended when the file starts
/// after t = 0.
pub fn load(
    path: &Path,
    stroke_m: f64,
    max_end_s: f64,
) -> Result<(Vec<f64>, Vec<f64>), StimulusError> {
    let file_err = |problem: String| StimulusError::File {
        path: path.to_owned(),
        problem,
    };
    let meta = std::fs::metadata(path).map_err(|e| file_err(format!("cannot read it: {e}")))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(file_err(format!(
            "{} bytes is more than the {MAX_FILE_BYTES} a trajectory file may have",
            meta.len()
        )));
    }
    let text =
        std::fs::read_to_string(path).map_err(|e| file_err(format!("cannot read it: {e}")))?;
    parse(&text, path, stroke_m, max_end_s)
}

/// [`load`] on text already read; `path` names it in errors.
pub fn parse(
    text: &str,
    path: &Path,
    stroke_m: f64,
    max_end_s: f64,
) -> Result<(Vec<f64>, Vec<f64>), StimulusError> {
    let at = |line: usize, problem: String| StimulusError::Csv {
        path: path.to_owned(),
        line,
        problem,
    };
    let (mut t_s, mut p_m) = (Vec::new(), Vec::new());
    let mut header_seen = false;
    let mut last_line = 0;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = content.split(',').map(str::trim).collect();
        let first_is_number = fields[0].parse::<f64>().is_ok();
        if !first_is_number && t_s.is_empty() && !header_seen {
            header_seen = true;
            if fields.len() != 2 {
                return Err(at(
                    line,
                    format!(
                        "the header has {} fields; a trajectory has two columns, time_s and position_m",
                        fields.len()
                    ),
                ));
            }
            continue;
        }
        if fields.len() != 2 {
            return Err(at(
                line,
                format!(
                    "{} fields; expected two, time_s and position_m, separated by a comma",
                    fields.len()
                ),
            ));
        }
        let number = |k: usize, name: &str| -> Result<f64, StimulusError> {
            let v: f64 = fields[k].parse().map_err(|_| {
                at(
                    line,
                    format!("{name} {:?} is not a number", shorten(fields[k])),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(at(line, format!("{name} {v} is not finite")))
            }
        };
        let t = number(0, "time_s")?;
        let p = number(1, "position_m")?;
        if t < 0.0 {
            return Err(at(
                line,
                format!("time_s {t} is negative: time runs from 0"),
            ));
        }
        if t > max_end_s {
            return Err(at(
                line,
                format!("time_s {t} is past the longest run, {max_end_s} s"),
            ));
        }
        if let Some(&prev) = t_s.last() {
            if t <= prev {
                return Err(at(
                    line,
                    format!(
                        "time_s {t} is not after the previous point's {prev} (line {last_line}): \
                         times must increase"
                    ),
                ));
            }
        } else if t == 0.0 && p != 0.0 {
            return Err(at(
                line,
                format!(
                    "the first point is at t = 0 with position_m {p}: the spool starts at the \
                     centre, so the trajectory must start at 0 m (or later than t = 0)"
                ),
            ));
        }
        if p.abs() > stroke_m {
            return Err(at(
                line,
                format!(
                    "position_m {p} is beyond the stroke: |position| must be at most {stroke_m} m \
                     (the valve's stroke_m)"
                ),
            ));
        }
        if t_s.len() == MAX_POINTS {
            return Err(at(
                line,
                format!("more than {MAX_POINTS} points, the most a trajectory may have"),
            ));
        }
        t_s.push(t);
        p_m.push(p);
        last_line = line;
    }
    match t_s.first() {
        None => {
            return Err(StimulusError::File {
                path: path.to_owned(),
                problem: "it has no points (lines of time_s,position_m)".to_owned(),
            })
        }
        Some(&t0) if t0 > 0.0 => {
            t_s.insert(0, 0.0);
            p_m.insert(0, 0.0);
        }
        Some(_) => {}
    }
    if t_s.len() < 2 {
        return Err(StimulusError::File {
            path: path.to_owned(),
            problem: "it has one point at t = 0: a trajectory needs a second one".to_owned(),
        });
    }
    Ok((t_s, p_m))
}

/// A field as quoted in an error: at most 40 characters.
fn shorten(s: &str) -> String {
    let mut out: String = s.chars().take(40).collect();
    if out.len() < s.len() {
        out.push_str("...");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_ok(text: &str) -> (Vec<f64>, Vec<f64>) {
        parse(text, Path::new("t.csv"), 6e-3, 3600.0).unwrap()
    }

    fn parse_err(text: &str) -> String {
        parse(text, Path::new("t.csv"), 6e-3, 3600.0)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn reads_points_with_a_header_comments_and_blank_lines() {
        let (t, p) =
            parse_ok("# a trajectory\ntime_s, position_m\n\n0,0\n0.5, 1e-3\n# mid\n1.0,-2e-3\n");
        assert_eq!(t, [0.0, 0.5, 1.0]);
        assert_eq!(p, [0.0, 1e-3, -2e-3]);
        // a file starting later is reached from (0, 0)
        let (t, p) = parse_ok("0.2,1e-3\n0.4,0\n");
        assert_eq!((t[0], p[0], t[1], p[1]), (0.0, 0.0, 0.2, 1e-3));
    }

    #[test]
    fn every_refusal_names_the_file_and_line() {
        for (text, line, needle) in [
            ("0,0\n0.1\n", 2, "1 fields"),
            ("0,0\n0.1,abc\n", 2, "\"abc\" is not a number"),
            ("0,0\n0.1,inf\n", 2, "not finite"),
            (
                "0,0\n0.2,0\n0.1,0\n",
                3,
                "not after the previous point's 0.2 (line 2)",
            ),
            ("0,0\n# x\n0.1,0.007\n", 3, "beyond the stroke"),
            ("-0.1,0\n", 1, "negative"),
            ("0,1e-3\n", 1, "must start at 0 m"),
            ("t,p\nx,y\n", 2, "\"x\" is not a number"),
            ("a,b,c\n", 1, "header has 3 fields"),
            ("0,0\n4000,0\n", 2, "past the longest run"),
        ] {
            let e = parse_err(text);
            assert!(e.contains(&format!("t.csv, line {line}:")), "{text:?}: {e}");
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        assert!(parse_err("# nothing\n").contains("no points"));
        assert!(parse_err("0,0\n").contains("second one"));
        let long = format!("0,0\n1,{}\n", "9".repeat(100) + "x");
        assert!(parse_err(&long).contains("...\" is not a number"));
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = load(Path::new("/nonexistent/x.csv"), 6e-3, 10.0).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.csv"), "{e}");
    }
}
