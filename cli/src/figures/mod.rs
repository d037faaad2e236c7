//! The one plotting stack of the CLI (plotters' SVG backend drawing into a String): line panels
//! in the style of the paper's Figures 3-10 and histograms, for the HTML report and the SVG
//! files of `spoolbench sim --plots`; every series min/max-decimated so that peaks survive.

pub mod characterise;
pub mod decimate;

use std::ops::Range;

use plotters::coord::Shift;
use plotters::prelude::*;

/// Size of one panel, px (the page scales it down to its width).
pub const PANEL_PX: (u32, u32) = (1100, 380);
/// Most points one plotted series may have (min/max decimation keeps its peaks).
pub const MAX_POINTS: usize = 2000;
const FONT: &str = "sans-serif";

pub const REFERENCE: RGBColor = RGBColor(0, 0, 0);
pub const MEASURED: RGBColor = RGBColor(0xd6, 0x27, 0x28);
pub const ESTIMATE: RGBColor = RGBColor(0x1f, 0x77, 0xb4);
pub const OTHER: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);

/// A figure could not be drawn (plotters' error, as text: its type is backend-generic).
#[derive(Debug, thiserror::Error)]
#[error("cannot draw the figure \"{figure}\": {problem}")]
pub struct FigureError {
    pub figure: String,
    pub problem: String,
}

/// One line of a panel, already in display units.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub colour: RGBColor,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series decimated to [`MAX_POINTS`].
    pub fn new(label: &str, colour: RGBColor, points: &[(f64, f64)]) -> Self {
        Self {
            label: label.to_owned(),
            colour,
            points: decimate::min_max(points, MAX_POINTS),
        }
    }
}

/// The finite range of `values` widened by 5 %, never empty.
pub fn padded(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let magnitude = lo.abs().max(hi.abs());
    // A constant series gets a 5 % band around it, not a microscopic axis.
    let pad = if hi - lo > magnitude * 1e-9 {
        (hi - lo) * 0.05
    } else {
        magnitude * 0.05 + 1e-12
    };
    (lo - pad)..(hi + pad)
}

fn plot_err<E: std::fmt::Debug>(figure: &str) -> impl Fn(E) -> FigureError + '_ {
    move |e| FigureError {
        figure: figure.to_owned(),
        problem: format!("{e:?}"),
    }
}

/// A time-series panel: `series` against t (s), as an SVG document string; both axes span the
/// data.
pub fn line_panel(title: &str, y_desc: &str, series: &[Series]) -> Result<String, FigureError> {
    let panel = Panel {
        x: padded(series.iter().flat_map(|s| s.points.iter().map(|p| p.0))),
        y: padded(series.iter().flat_map(|s| s.points.iter().map(|p| p.1))),
        title: title.to_owned(),
        y_desc: y_desc.to_owned(),
        series: series.to_vec(),
    };
    stacked_panels(PANEL_PX, &[panel])
}

/// One panel of a figure with its axes chosen by the caller (a time window, a y range that
/// leaves out an unstable run).
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub y_desc: String,
    pub x: Range<f64>,
    pub y: Range<f64>,
    pub series: Vec<Series>,
}

/// `panels` stacked top to bottom in one SVG document of `size_px`, each an equal share.
pub fn stacked_panels(size_px: (u32, u32), panels: &[Panel]) -> Result<String, FigureError> {
    let title = panels.first().map_or("", |p| p.title.as_str());
    let err = plot_err(title);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size_px).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, p) in areas.iter().zip(panels) {
            draw_lines(
                area,
                &p.title,
                &p.y_desc,
                p.x.clone(),
                p.y.clone(),
                &p.series,
            )
            .map_err(plot_err(&p.title))?;
        }
        root.present().map_err(&err)?;
    }
    Ok(svg)
}

fn draw_lines(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    title: &str,
    y_desc: &str,
    x: Range<f64>,
    y: Range<f64>,
    series: &[Series],
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .draw()?;
    for s in series {
        let c = s.colour;
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(1)))?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

/// One bar of a histogram: `[lower, upper)` in display units and its count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    pub lower: f64,
    pub upper: f64,
    pub count: u64,
}

/// A histogram as SVG, on a logarithmic x axis when it spans more than a decade (the core's
/// buckets are log-spaced).
pub fn histogram(title: &str, x_desc: &str, bars: &[Bar]) -> Result<String, FigureError> {
    let err = plot_err(title);
    let bars: Vec<Bar> = bars
        .iter()
        .copied()
        .filter(|b| b.count > 0 && b.upper > b.lower && b.upper.is_finite())
        .map(|b| Bar {
            // The log axis has no zero: the first linear bucket starts just above it.
            lower: b.lower.max(b.upper * 0.5),
            ..b
        })
        .collect();
    let lo = bars.iter().map(|b| b.lower).fold(f64::INFINITY, f64::min);
    let hi = bars.iter().map(|b| b.upper).fold(0.0, f64::max);
    let (x, ymax) = if lo.is_finite() && hi > lo {
        (
            lo * 0.8..hi * 1.25,
            bars.iter().map(|b| b.count).max().unwrap_or(1),
        )
    } else {
        (1.0..10.0, 1)
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PANEL_PX).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let y = 0u64..ymax + ymax / 10 + 1;
        // A log axis only gets labels at powers of ten: within one decade, stay linear.
        if x.end / x.start > 20.0 {
            let chart = ChartBuilder::on(&root)
                .caption(title, (FONT, 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(x.log_scale(), y)
                .map_err(&err)?;
            draw_bars(chart, &format!("{x_desc}, log scale"), &bars).map_err(&err)?;
        } else {
            let chart = ChartBuilder::on(&root)
                .caption(title, (FONT, 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(x, y)
                .map_err(&err)?;
            draw_bars(chart, x_desc, &bars).map_err(&err)?;
        }
        root.present().map_err(&err)?;
    }
    Ok(svg)
}

fn draw_bars<X>(
    mut chart: ChartContext<
        '_,
        SVGBackend<'_>,
        Cartesian2d<X, plotters::coord::types::RangedCoordu64>,
    >,
    x_desc: &str,
    bars: &[Bar],
) -> Result<(), DrawingAreaErrorKind<std::io::Error>>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("cycles")
        .draw()?;
    chart.draw_series(
        bars.iter()
            .map(|b| Rectangle::new([(b.lower, 0), (b.upper, b.count)], ESTIMATE.filled())),
    )?;
    Ok(())
}
