//! Pictures as SVG (plotters' SVG backend: no system libraries, text left to the viewer's
//! fonts): a survey's errors along the line and its estimates in plan view, a calibration's
//! residual against heading before and after the fit, and the paper's figures beside ours
//! (`magtensor reproduce --plots DIR`).
//!
//! A figure is panels of series; each panel has its axes labelled with units, a legend, and a
//! logarithmic y axis where the values span decades. Non-finite points (a sample without an
//! estimate) and, on a log axis, points ≤ 0 are left out.

use plotters::coord::Shift;
use plotters::prelude::*;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    Line,
    Dashed,
    Dotted,
    Points,
    /// Large crosses: a true source.
    Cross,
    /// Lines through the points, broken where a point is not finite: several paths (survey
    /// lines, error ellipses) as one series.
    Paths,
}

/// One series of a panel: a legend label, its points (x, y) and how it is drawn.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    /// Index into the palette.
    pub color: usize,
    /// Text beside each point (none when empty): a target's id.
    pub labels: Vec<String>,
}

impl Series {
    pub fn new(
        label: impl Into<String>,
        points: Vec<(f64, f64)>,
        style: Style,
        color: usize,
    ) -> Self {
        Self {
            label: label.into(),
            points,
            style,
            color,
            labels: Vec::new(),
        }
    }

    /// The same, with `labels[i]` written beside point `i`.
    pub fn labelled(mut self, labels: Vec<String>) -> Self {
        self.labels = labels;
        self
    }

    /// A horizontal reference line at `y` across `x0..x1` (a bound a paper states).
    pub fn level(label: impl Into<String>, y: f64, x0: f64, x1: f64, color: usize) -> Self {
        Self::new(label, vec![(x0, y), (x1, y)], Style::Dashed, color)
    }
}

/// One panel: a title, axis labels with units, a log or linear y axis, its series.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    /// Same metres per pixel on both axes (a plan view).
    pub equal_aspect: bool,
    pub series: Vec<Series>,
}

impl Panel {
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y: false,
            equal_aspect: false,
            series: Vec::new(),
        }
    }

    pub fn log(mut self) -> Self {
        self.log_y = true;
        self
    }

    pub fn plan(mut self) -> Self {
        self.equal_aspect = true;
        self
    }

    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
}

/// Superscript digits of an exponent: 5 → "⁵", −1 → "⁻¹".
fn superscript(e: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut out = String::new();
    if e < 0 {
        out.push('⁻');
    }
    for d in e.unsigned_abs().to_string().bytes() {
        out.push(DIGITS[usize::from(d - b'0')]);
    }
    out
}

/// `x` with at most `decimals` decimals, trailing zeros (and a trailing point) dropped.
fn trimmed(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// `v` as m×10ⁿ with a mantissa of up to four significant figures ("8.5×10⁵"), or 10ⁿ when
/// the mantissa is 1.
fn scientific(v: f64) -> String {
    let mut e = v.abs().log10().floor() as i32;
    let mut m = v / 10f64.powi(e);
    // 9.9996 rounds to 10: one decade up.
    if trimmed(m.abs(), 3) == "10" {
        e += 1;
        m /= 10.0;
    }
    match trimmed(m, 3).as_str() {
        "1" => format!("10{}", superscript(e)),
        "-1" => format!("-10{}", superscript(e)),
        m => format!("{m}×10{}", superscript(e)),
    }
}

/// A tick label of a linear axis: plain from 0.001 to 9999 (four significant figures, no
/// trailing zeros: "0.25", "1200"), otherwise m×10ⁿ ("8.5×10⁵").
pub fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { v.to_string() };
    }
    let e = v.abs().log10().floor() as i32;
    if (-3..4).contains(&e) {
        trimmed(v, usize::try_from(3 - e).unwrap_or(0))
    } else {
        scientific(v)
    }
}

/// A tick label of a logarithmic axis: powers of ten ("10⁻¹", "2×10⁻²").
pub fn log_tick_label(v: f64) -> String {
    if v > 0.0 && v.is_finite() {
        scientific(v)
    } else {
        v.to_string()
    }
}

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("drawing the picture failed: {0}")]
pub struct PlotError(String);

fn err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError(format!("{e:?}"))
}

/// Blue, orange, green, red, purple, brown, black, grey.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(0, 0, 0),
    RGBColor(127, 127, 127),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Width and height of one panel of a figure of several columns, pixels.
pub const PANEL_W: u32 = 560;
pub const PANEL_H: u32 = 380;

/// A figure of `panels` in `cols` columns under `title`, as an SVG document.
pub fn figure(title: &str, panels: &[Panel], cols: usize) -> Result<String, PlotError> {
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    // A figure of one column is wider: its title holds the numbers.
    let panel_w = if cols == 1 { 900 } else { PANEL_W };
    let (w, h) = (panel_w * cols as u32, PANEL_H * rows as u32 + 40);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(title, ("sans-serif", 22).into_font().color(&BLACK))
            .map_err(err)?;
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            draw_panel(panel, area)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The finite points of a panel (positive y on a log axis).
fn usable(panel: &Panel) -> impl Iterator<Item = (f64, f64)> + '_ {
    panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(move |(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0))
}

/// The axis ranges: the data's, padded; a log axis to whole-ish decades.
fn ranges(panel: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in usable(panel) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !(x0 <= x1 && y0 <= y1) {
        return None;
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a {
            (b - a) * 0.05
        } else {
            a.abs().max(1.0) * 0.05
        };
        (a - d, b + d)
    };
    let (x0, x1) = pad(x0, x1);
    // Headroom above the data for the legend: its rows (about 17 px each, and a margin) of the
    // plotting area's height, at least a third of it, so that no label covers a curve.
    let legend = (17.0 * panel.series.len() as f64 + 16.0) / f64::from(PANEL_H - 110);
    let headroom = legend.clamp(1.0 / 3.0, 0.75);
    let grow = headroom / (1.0 - headroom);
    let (y0, y1) = if panel.log_y {
        let (lo, hi) = (y0 / 2.0, y1 * 2.0);
        (lo, hi * (hi / lo).powf(grow))
    } else {
        let (lo, hi) = pad(y0, y1);
        (lo, hi + (hi - lo) * grow)
    };
    if panel.equal_aspect {
        // Widen the shorter extent so that a metre is as long on both axes.
        let aspect = f64::from(PANEL_W - 90) / f64::from(PANEL_H - 90);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (mut wx, mut wy) = (x1 - x0, y1 - y0);
        if wx / wy < aspect {
            wx = wy * aspect;
        } else {
            wy = wx / aspect;
        }
        return Some((
            (cx - wx / 2.0, cx + wx / 2.0),
            (cy - wy / 2.0, cy + wy / 2.0),
        ));
    }
    Some(((x0, x1), (y0, y1)))
}

fn draw_panel(panel: &Panel, area: &DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError> {
    // A log axis over less than about a decade and a half reads worse than a linear one.
    let linear;
    let panel = match usable(panel)
        .map(|p| p.1)
        .fold(None, |acc: Option<(f64, f64)>, y| {
            Some(acc.map_or((y, y), |(lo, hi)| (lo.min(y), hi.max(y))))
        }) {
        Some((lo, hi)) if panel.log_y && hi / lo < 30.0 => {
            linear = Panel {
                log_y: false,
                ..panel.clone()
            };
            &linear
        }
        _ => panel,
    };
    let Some(((x0, x1), (y0, y1))) = ranges(panel) else {
        area.draw(&Text::new(
            format!("{}: no data to draw", panel.title),
            (20, 40),
            ("sans-serif", 16),
        ))
        .map_err(err)?;
        return Ok(());
    };
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    if panel.log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(&panel.x_label)
            .y_desc(&panel.y_label)
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| log_tick_label(*v))
            .draw()
            .map_err(err)?;
        draw_series(&mut chart, panel)?;
        legend(&mut chart)
    } else {
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(&panel.x_label)
            .y_desc(&panel.y_label)
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()
            .map_err(err)?;
        draw_series(&mut chart, panel)?;
        legend(&mut chart)
    }
}

fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(err)
}

fn draw_series<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    panel: &Panel,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for s in &panel.series {
        let c = color(s.color);
        let shown =
            |(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0);
        for (p, text) in s.points.iter().zip(&s.labels) {
            if shown(p) {
                // Beside the marker, not under it.
                let label = EmptyElement::at(*p)
                    + Text::new(
                        text.clone(),
                        (10, -16),
                        ("sans-serif", 13).into_font().color(&c),
                    );
                chart.draw_series(std::iter::once(label)).map_err(err)?;
            }
        }
        if s.style == Style::Paths {
            let mut first = true;
            for path in s.points.split(|p| !shown(p)).filter(|p| p.len() > 1) {
                let anno = chart
                    .draw_series(LineSeries::new(path.iter().copied(), c.stroke_width(1)))
                    .map_err(err)?;
                if first {
                    anno.label(&s.label).legend(
                        move |(x, y)| -> DynElement<'static, SVGBackend<'a>, (i32, i32)> {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                                .into_dyn()
                        },
                    );
                    first = false;
                }
            }
            continue;
        }
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let line = c.stroke_width(2);
        let anno = match s.style {
            Style::Line => chart.draw_series(LineSeries::new(pts, line)).map_err(err)?,
            Style::Dashed => chart
                .draw_series(DashedLineSeries::new(pts, 8, 5, line))
                .map_err(err)?,
            Style::Dotted => chart
                .draw_series(DashedLineSeries::new(pts, 2, 4, line))
                .map_err(err)?,
            Style::Points => chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, c.filled())))
                .map_err(err)?,
            Style::Cross => chart
                .draw_series(pts.into_iter().map(|p| Cross::new(p, 9, c.stroke_width(3))))
                .map_err(err)?,
            Style::Paths => continue,
        };
        let style = s.style;
        anno.label(&s.label).legend(
            move |(x, y)| -> DynElement<'static, SVGBackend<'a>, (i32, i32)> {
                match style {
                    Style::Points => Circle::new((x + 10, y), 3, c.filled()).into_dyn(),
                    Style::Cross => Cross::new((x + 10, y), 6, c.stroke_width(2)).into_dyn(),
                    _ => PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)).into_dyn(),
                }
            },
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_read_as_numbers_are_written() {
        for (v, want) in [
            (0.0, "0"),
            (850000.0, "8.5×10⁵"),
            (1e6, "10⁶"),
            (-2.5e-5, "-2.5×10⁻⁵"),
            (0.25, "0.25"),
            (1200.0, "1200"),
            (0.30000000000000004, "0.3"),
            (-40.0, "-40"),
            (9.99996e5, "10⁶"),
        ] {
            assert_eq!(tick_label(v), want, "{v}");
        }
        for (v, want) in [
            (0.1, "10⁻¹"),
            (0.02, "2×10⁻²"),
            (1.0, "10⁰"),
            (3e4, "3×10⁴"),
        ] {
            assert_eq!(log_tick_label(v), want, "{v}");
        }
    }

    /// A panel's legend sits in headroom above its data: the top of the axis leaves at least the
    /// legend's share of the height free, on a linear and on a log axis.
    #[test]
    fn the_legend_has_room_above_the_data() {
        let mut panel = Panel::new("t", "x", "y");
        for i in 0..6 {
            panel = panel.with(Series::new(
                format!("s{i}"),
                vec![(0.0, 1.0), (1.0, 2.0)],
                Style::Line,
                i,
            ));
        }
        let share = (17.0 * 6.0 + 16.0) / f64::from(PANEL_H - 110);
        let ((_, _), (y0, y1)) = ranges(&panel).unwrap();
        assert!((y1 - 2.0) / (y1 - y0) >= share - 1e-9, "{y0}..{y1}");
        let ((_, _), (l0, l1)) = ranges(&panel.clone().log()).unwrap();
        let free = (l1.log10() - 2f64.log10()) / (l1.log10() - l0.log10());
        assert!(free >= share - 1e-9, "{l0}..{l1}");
    }
}
