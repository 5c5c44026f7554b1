//! Bar and line charts as SVG strings, drawn with `plotters`' SVG backend (no fonts loaded:
//! text stays `<text>` elements the browser renders).

use plotters::coord::Shift;
use plotters::prelude::*;

/// Strategy (series) colours, in order; further series reuse them.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

/// The colour of series `i`.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Why a chart could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The plotting backend failed.
    #[error("drawing {chart}: {problem}")]
    Draw {
        /// The chart's title.
        chart: String,
        /// The backend's message.
        problem: String,
    },
    /// A value to draw is NaN or infinite.
    #[error("drawing {chart}: value {value} of series {series} is not finite")]
    NotFinite {
        /// The chart's title.
        chart: String,
        /// The series.
        series: String,
        /// The value.
        value: f64,
    },
}

/// A bar chart: one group of bars per x label, one bar per series in each group (side by
/// side, or stacked).
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    /// Caption.
    pub title: String,
    /// The x axis' description.
    pub x_label: String,
    /// The y axis' description.
    pub y_label: String,
    /// The x labels, one per group.
    pub groups: Vec<String>,
    /// The series' names (the legend).
    pub series: Vec<String>,
    /// `values[series][group]`.
    pub values: Vec<Vec<f64>>,
    /// Stack the series instead of placing them side by side.
    pub stacked: bool,
    /// Per group, a limit drawn as a black line (a budget); the part of a bar of series
    /// [`limited`](Self::limited) above it is drawn red (an overshoot). Empty: none.
    pub limits: Vec<Option<f64>>,
    /// The series the limits apply to (`None`: every series).
    pub limited: Option<usize>,
    /// Fixed series colours (by index into [`PALETTE`]); empty: series `i` gets colour `i`.
    pub colours: Vec<usize>,
}

/// Chart size in pixels (a bar chart grows wider to fit its labels).
pub const SIZE: (u32, u32) = (560, 330);

fn draw_err(chart: &str) -> impl Fn(DrawingAreaErrorKind<std::io::Error>) -> PlotError + '_ {
    move |e| PlotError::Draw { chart: chart.to_owned(), problem: e.to_string() }
}

fn check(chart: &str, series: &[String], values: &[Vec<f64>]) -> Result<(), PlotError> {
    for (s, vs) in series.iter().zip(values) {
        if let Some(&value) = vs.iter().find(|v| !v.is_finite()) {
            return Err(PlotError::NotFinite { chart: chart.into(), series: s.clone(), value });
        }
    }
    Ok(())
}

/// The bar chart as an SVG document.
pub fn bars_svg(b: &Bars) -> Result<String, PlotError> {
    check(&b.title, &b.series, &b.values)?;
    // Wide enough for every group's label side by side (about 5.5 px a character at 10 px).
    let longest = b.groups.iter().map(|g| g.chars().count()).max().unwrap_or(0) as u32;
    let width = SIZE.0.max(80 + b.groups.len() as u32 * (longest * 11 / 2 + 12));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, SIZE.1)).into_drawing_area();
        draw_bars(&root, b).map_err(draw_err(&b.title))?;
        root.present().map_err(draw_err(&b.title))?;
    }
    Ok(svg)
}

fn draw_bars(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    b: &Bars,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    root.fill(&WHITE)?;
    let n = b.groups.len().max(1);
    let ns = b.series.len().max(1);
    let top = |g: usize| -> f64 {
        let vals = b.values.iter().map(|v| v.get(g).copied().unwrap_or(0.0));
        let bar = if b.stacked { vals.sum() } else { vals.fold(0.0, f64::max) };
        bar.max(b.limits.get(g).copied().flatten().unwrap_or(0.0))
    };
    let y_max = (0..n).map(top).fold(0.0, f64::max);
    let y_max = if y_max > 0.0 { y_max * 1.3 } else { 1.0 }; // headroom for the legend
    let mut chart = ChartBuilder::on(root)
        .caption(&b.title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(48)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..n as f64, 0f64..y_max)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc(&b.y_label)
        .x_desc(&b.x_label)
        .label_style(("sans-serif", 11))
        .draw()?;
    let label_font = ("sans-serif", 10).into_font();
    chart.draw_series(b.groups.iter().enumerate().map(|(g, label)| {
        let width = label.chars().count() as i32 * 11 / 2;
        EmptyElement::at((g as f64 + 0.5, 0.0))
            + Text::new(label.clone(), (-width / 2, 6), label_font.clone())
    }))?;
    let red = RGBColor(214, 39, 40);
    for (s, name) in b.series.iter().enumerate() {
        let c = colour(b.colours.get(s).copied().unwrap_or(s));
        let mut rects = Vec::new();
        for g in 0..b.groups.len() {
            let v = b.values[s].get(g).copied().unwrap_or(0.0);
            let (x0, x1, y0) = if b.stacked {
                let below: f64 = (0..s).map(|k| b.values[k].get(g).copied().unwrap_or(0.0)).sum();
                (g as f64 + 0.15, g as f64 + 0.85, below)
            } else {
                let w = 0.8 / ns as f64;
                (g as f64 + 0.1 + s as f64 * w, g as f64 + 0.1 + (s as f64 + 0.9) * w, 0.0)
            };
            let y1 = y0 + v;
            let limit = b.limits.get(g).copied().flatten().filter(|_| b.limited.is_none_or(|l| l == s));
            match limit {
                Some(limit) if y1 > limit => {
                    rects.push(Rectangle::new([(x0, y0), (x1, limit.max(y0))], c.filled()));
                    rects.push(Rectangle::new([(x0, limit.max(y0)), (x1, y1)], red.filled()));
                }
                _ => rects.push(Rectangle::new([(x0, y0), (x1, y1)], c.filled())),
            }
        }
        chart
            .draw_series(rects)?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], c.filled()));
    }
    if b.limits.iter().any(Option::is_some) {
        let lines = b.limits.iter().enumerate().filter_map(|(g, l)| {
            l.map(|l| {
                PathElement::new(vec![(g as f64 + 0.05, l), (g as f64 + 0.95, l)], BLACK.stroke_width(2))
            })
        });
        chart
            .draw_series(lines)?
            .label("budget (red: overshoot)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 11))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    Ok(())
}

/// A line chart: one line with points per series.
#[derive(Debug, Clone, PartialEq)]
pub struct Lines {
    /// Caption.
    pub title: String,
    /// The x axis' description.
    pub x_label: String,
    /// The y axis' description.
    pub y_label: String,
    /// The series' names (the legend).
    pub series: Vec<String>,
    /// `points[series]`: (x, y) in x order.
    pub points: Vec<Vec<(f64, f64)>>,
}

/// The line chart as an SVG document.
pub fn lines_svg(l: &Lines) -> Result<String, PlotError> {
    let flat: Vec<Vec<f64>> =
        l.points.iter().map(|p| p.iter().flat_map(|&(x, y)| [x, y]).collect()).collect();
    check(&l.title, &l.series, &flat)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw_lines(&root, l).map_err(draw_err(&l.title))?;
        root.present().map_err(draw_err(&l.title))?;
    }
    Ok(svg)
}

fn draw_lines(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    l: &Lines,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    root.fill(&WHITE)?;
    let all = || l.points.iter().flatten();
    let (x0, x1) = all().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (x0, x1) = if x0 < x1 { (x0, x1) } else { (x0.min(0.0) - 1.0, x1.max(0.0) + 1.0) };
    let pad = if y1 > y0 { 0.08 * (y1 - y0) } else { 1.0 };
    let mut chart = ChartBuilder::on(root)
        .caption(&l.title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    chart.configure_mesh().y_desc(&l.y_label).x_desc(&l.x_label).label_style(("sans-serif", 11)).draw()?;
    for (s, name) in l.series.iter().enumerate() {
        let c = colour(s);
        chart
            .draw_series(LineSeries::new(l.points[s].iter().copied(), c.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 12, y)], c.stroke_width(2)));
        chart.draw_series(l.points[s].iter().map(|&p| Circle::new(p, 3, c.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 11))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bars() -> Bars {
        Bars {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            groups: vec!["a".into(), "b".into(), "c".into()],
            series: vec!["s1".into(), "s2".into()],
            values: vec![vec![1.0, 2.0, 3.0], vec![0.5, 0.0, 4.0]],
            stacked: false,
            limits: vec![],
            limited: None,
            colours: vec![],
        }
    }

    fn fill_count(svg: &str, c: RGBColor) -> usize {
        svg.matches(&format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2)).count()
    }

    #[test]
    fn one_rectangle_per_bar_in_its_series_colour() {
        let svg = bars_svg(&bars()).unwrap();
        // 3 bars + 1 legend swatch per series.
        assert_eq!(fill_count(&svg, colour(0)), 4, "{svg}");
        assert_eq!(fill_count(&svg, colour(1)), 4);
        for label in ["a", "b", "c", "s1", "s2"] {
            assert!(svg.contains(&format!(">\n{label}\n</text>")), "{label}");
        }
    }

    #[test]
    fn a_bar_over_its_limit_is_split_and_the_excess_drawn_red() {
        let b = Bars { limits: vec![None, Some(1.5), Some(10.0)], ..bars() };
        let svg = bars_svg(&b).unwrap();
        // Only s1's bar in group b (2.0 > 1.5) overshoots: one extra rectangle, red.
        assert_eq!(fill_count(&svg, RGBColor(214, 39, 40)), 1);
        assert_eq!(fill_count(&svg, colour(0)), 4);
        // Limited to series 2 (s2: 0.0 in group b), nothing is over.
        let svg = bars_svg(&Bars { limited: Some(1), ..b }).unwrap();
        assert_eq!(fill_count(&svg, RGBColor(214, 39, 40)), 0);
    }

    #[test]
    fn nan_is_refused() {
        let mut b = bars();
        b.values[1][2] = f64::NAN;
        assert!(matches!(bars_svg(&b), Err(PlotError::NotFinite { series, .. }) if series == "s2"));
    }
}
