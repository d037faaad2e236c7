//! The characterisation's figures, drawn like the rest of the stack's panels: a Bode plot (gain
//! and phase against a logarithmic frequency, one curve per amplitude), the step responses (%
//! of the step against the time from it) and the hysteresis loop (position against set-point,
//! and the gap between the branches).

use std::ops::Range;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{padded, FigureError, Series, ESTIMATE, MEASURED, OTHER, PANEL_PX, REFERENCE};

const FONT: &str = "sans-serif";

/// The colour of the i-th curve of a figure.
pub fn palette(i: usize) -> RGBColor {
    const MORE: [RGBColor; 3] = [
        RGBColor(0x94, 0x67, 0xbd),
        RGBColor(0xff, 0x7f, 0x0e),
        RGBColor(0x8c, 0x56, 0x4b),
    ];
    match i {
        0 => MEASURED,
        1 => ESTIMATE,
        2 => OTHER,
        n => MORE[(n - 3) % MORE.len()],
    }
}

/// The reference's colour, for figures that draw it.
pub const SET_POINT: RGBColor = REFERENCE;

/// One panel with its own axis labels, on a linear or a logarithmic x axis.
#[derive(Debug, Clone)]
pub struct XyPanel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub x: Range<f64>,
    pub y: Range<f64>,
    pub log_x: bool,
    pub series: Vec<Series>,
}

impl XyPanel {
    /// A panel whose axes span its data (a log x axis from the smallest positive x).
    pub fn fitted(
        title: &str,
        x_desc: &str,
        y_desc: &str,
        log_x: bool,
        series: Vec<Series>,
    ) -> Self {
        let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
        let x = if log_x {
            let (lo, hi) = xs
                .filter(|x| x.is_finite() && *x > 0.0)
                .fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
                    (lo.min(x), hi.max(x))
                });
            if lo.is_finite() && hi > lo {
                lo / 1.2..hi * 1.2
            } else {
                1.0..10.0
            }
        } else {
            padded(xs)
        };
        Self {
            title: title.to_owned(),
            x_desc: x_desc.to_owned(),
            y_desc: y_desc.to_owned(),
            x,
            y: padded(series.iter().flat_map(|s| s.points.iter().map(|p| p.1))),
            log_x,
            series,
        }
    }
}

/// `panels` stacked top to bottom in one SVG document of `size_px`.
pub fn xy_panels(size_px: (u32, u32), panels: &[XyPanel]) -> Result<String, FigureError> {
    let title = panels.first().map_or("", |p| p.title.as_str());
    let err = |e: DrawingAreaErrorKind<std::io::Error>| FigureError {
        figure: title.to_owned(),
        problem: format!("{e:?}"),
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size_px).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, p) in areas.iter().zip(panels) {
            draw(area, p).map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn draw(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    p: &XyPanel,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&p.title, (FONT, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80);
    if p.log_x {
        let mut chart = builder.build_cartesian_2d(p.x.clone().log_scale(), p.y.clone())?;
        chart
            .configure_mesh()
            .x_desc(p.x_desc.as_str())
            .y_desc(p.y_desc.as_str())
            .draw()?;
        for s in &p.series {
            let c = s.colour;
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart.draw_series(s.points.iter().map(|&pt| Circle::new(pt, 3, c.filled())))?;
        }
        legend(&mut chart)
    } else {
        let mut chart = builder.build_cartesian_2d(p.x.clone(), p.y.clone())?;
        chart
            .configure_mesh()
            .x_desc(p.x_desc.as_str())
            .y_desc(p.y_desc.as_str())
            .draw()?;
        for s in &p.series {
            let c = s.colour;
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(1)))?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        legend(&mut chart)
    }
}

fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>>
where
    X: Ranged,
    Y: Ranged,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
}

/// One curve of a Bode plot: its label and (frequency Hz, gain dB, phase deg) per point.
#[derive(Debug, Clone)]
pub struct BodeCurve {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// Gain above, phase below, one curve per amplitude, the -3 dB and -90 deg levels drawn.
pub fn bode(title: &str, curves: &[BodeCurve]) -> Result<String, FigureError> {
    let series = |pick: fn(&(f64, f64, f64)) -> f64| -> Vec<Series> {
        curves
            .iter()
            .enumerate()
            .map(|(i, c)| Series {
                label: c.label.clone(),
                colour: palette(i),
                points: c.points.iter().map(|p| (p.0, pick(p))).collect(),
            })
            .collect()
    };
    let mut gain = XyPanel::fitted(
        &format!("{title}: gain"),
        "f (Hz)",
        "gain (dB)",
        true,
        series(|p| p.1),
    );
    let mut phase = XyPanel::fitted(
        &format!("{title}: phase"),
        "f (Hz)",
        "phase (deg)",
        true,
        series(|p| p.2),
    );
    for (panel, level, label) in [(&mut gain, -3.0, "-3 dB"), (&mut phase, -90.0, "-90 deg")] {
        panel.y = panel.y.start.min(level - 1.0)..panel.y.end.max(level + 1.0);
        let (lo, hi) = (panel.x.start, panel.x.end);
        panel.series.push(Series {
            label: label.to_owned(),
            colour: SET_POINT,
            points: vec![(lo, level), (hi, level)],
        });
    }
    xy_panels((PANEL_PX.0, 2 * PANEL_PX.1), &[gain, phase])
}

/// The step responses, % of each step against the time from it (one curve per amplitude),
/// the set-point's blended step among them.
pub fn step_responses(
    title: &str,
    set_point: &Series,
    curves: &[Series],
) -> Result<String, FigureError> {
    let mut series = vec![set_point.clone()];
    series.extend(curves.iter().cloned());
    let panel = XyPanel::fitted(title, "t - t_step (s)", "% of the step", false, series);
    xy_panels(PANEL_PX, &[panel])
}

/// The loop (position against set-point, mm, rising and falling branches) above, the gap
/// between the branches (um) below.
pub fn hysteresis_loop(
    title: &str,
    branches: &[Series],
    gaps: &[Series],
) -> Result<String, FigureError> {
    let top = XyPanel::fitted(
        &format!("{title}: mean branches"),
        "set-point (mm)",
        "position (mm)",
        false,
        branches.to_vec(),
    );
    let bottom = XyPanel::fitted(
        &format!("{title}: falling - rising"),
        "set-point (mm)",
        "gap (um)",
        false,
        gaps.to_vec(),
    );
    xy_panels((PANEL_PX.0, 2 * PANEL_PX.1), &[top, bottom])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bode_plot_is_an_svg_with_both_panels_and_every_curve() {
        let curves = [
            BodeCurve {
                label: "5 %".into(),
                points: vec![(1.0, 0.0, -5.0), (10.0, -3.5, -60.0), (100.0, -20.0, -95.0)],
            },
            BodeCurve {
                label: "25 %".into(),
                points: vec![(1.0, 0.1, -4.0), (10.0, -4.0, -70.0)],
            },
        ];
        let svg = bode("C3 at 1 kHz", &curves).unwrap();
        assert!(svg.starts_with("<svg"));
        for needle in [
            "C3 at 1 kHz: gain",
            "C3 at 1 kHz: phase",
            "5 %",
            "25 %",
            "-3 dB",
            "-90 deg",
        ] {
            assert!(svg.contains(needle), "{needle}");
        }
        // no curve at all still draws (empty axes)
        assert!(bode("none", &[]).unwrap().contains("none: gain"));
    }
}
