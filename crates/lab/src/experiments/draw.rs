//! PNG figures with plotters' bitmap backend: grids of line panels with legends, error bands
//! and point markers. Every figure of `uavirs plot` and `uavirs experiment` is a [`Figure`].
//!
//! Text needs a font. plotters' default `ttf` feature asks fontconfig for a sans-serif face
//! (DejaVu Sans on this machine). On a machine without any font we still write the PNG, only
//! without text (see [`text_available`]) and warn, rather than fail the whole experiment.

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use plotters::style::{FontFamily, FontStyle};
use std::path::Path;
use std::sync::OnceLock;

/// One curve of a panel.
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// Error band as (x, low, high), drawn translucent under the line.
    pub band: Vec<(f64, f64, f64)>,
    pub style: Mark,
    /// Index into the palette; the same index means the same colour in every panel.
    pub color: usize,
    /// A light, thin line (raw data under a smoothed curve).
    pub faint: bool,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Mark {
    #[default]
    Line,
    LineAndDots,
    Dots,
    /// Large crosses (fixed objects: the IRS, start points).
    Crosses,
}

/// One chart: axes, their descriptions (with units), and curves.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Where the legend goes; `None` for no legend.
    pub legend: Option<Corner>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corner {
    UpperLeft,
    UpperRight,
    LowerLeft,
    LowerRight,
}

/// A grid of panels written to one PNG.
#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub rows: usize,
    pub cols: usize,
    /// Pixels per panel.
    pub panel_size: (u32, u32),
    pub panels: Vec<Panel>,
}

/// Tableau 10: distinguishable, and the first six (one per algorithm) print well in grey.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Whether a sans-serif font can be loaded (checked once per process).
pub fn text_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        let ok = FontDesc::new(FontFamily::SansSerif, 12.0, FontStyle::Normal)
            .box_size("Ag")
            .is_ok();
        if !ok {
            tracing::warn!("no sans-serif font found: figures are drawn without text");
        }
        ok
    })
}

fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

impl Figure {
    /// Draw into `path` (PNG).
    pub fn save(&self, path: &Path) -> Result<()> {
        if self.panels.len() > self.rows * self.cols {
            return Err(anyhow!(
                "{} panels do not fit a {}x{} grid",
                self.panels.len(),
                self.rows,
                self.cols
            ));
        }
        let text = text_available();
        let title_h = if text && !self.title.is_empty() {
            40
        } else {
            0
        };
        let size = (
            self.panel_size.0 * self.cols as u32,
            self.panel_size.1 * self.rows as u32 + title_h,
        );
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let body = if title_h > 0 {
            let (top, body) = root.split_vertically(title_h);
            top.titled(&self.title, ("sans-serif", 24))
                .map_err(plot_err)?;
            body
        } else {
            root.clone()
        };
        let areas = body.split_evenly((self.rows, self.cols));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            draw_panel(panel, area, text)?;
        }
        root.present().map_err(plot_err)?;
        Ok(())
    }
}

/// Axis range of all points and bands, padded by 5 % (and widened if degenerate).
fn bounds(panel: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = xs;
    let grow = |r: &mut (f64, f64), v: f64| {
        if v.is_finite() {
            r.0 = r.0.min(v);
            r.1 = r.1.max(v);
        }
    };
    for s in &panel.series {
        for &(x, y) in &s.points {
            grow(&mut xs, x);
            grow(&mut ys, y);
        }
        for &(x, lo, hi) in &s.band {
            grow(&mut xs, x);
            grow(&mut ys, lo);
            grow(&mut ys, hi);
        }
    }
    if !xs.0.is_finite() {
        return None;
    }
    Some((pad(xs), pad(ys)))
}

fn pad((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    if span <= f64::EPSILON * lo.abs().max(1.0) {
        let d = (lo.abs() * 0.05).max(1e-3);
        return (lo - d, hi + d);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

fn draw_panel(
    panel: &Panel,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    text: bool,
) -> Result<()> {
    let ((x0, x1), (y0, y1)) = bounds(panel).unwrap_or(((0.0, 1.0), (0.0, 1.0)));
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if text {
        builder
            .caption(&panel.title, ("sans-serif", 18))
            .x_label_area_size(45)
            .y_label_area_size(75);
    }
    let mut chart = builder
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    let mut mesh = chart.configure_mesh();
    mesh.light_line_style(WHITE.mix(0.0));
    if text {
        mesh.x_desc(&panel.x_desc)
            .y_desc(&panel.y_desc)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .y_label_formatter(&|v| short_number(*v))
            .x_label_formatter(&|v| short_number(*v));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(plot_err)?;
    for s in &panel.series {
        draw_series(&mut chart, s, text)?;
    }
    if let (true, Some(corner)) = (text, panel.legend) {
        chart
            .configure_series_labels()
            .position(match corner {
                Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
                Corner::UpperRight => SeriesLabelPosition::UpperRight,
                Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
                Corner::LowerRight => SeriesLabelPosition::LowerRight,
            })
            .label_font(("sans-serif", 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(plot_err)?;
    }
    Ok(())
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_series<'a>(chart: &mut Chart<'a, 'a>, s: &Series, text: bool) -> Result<()> {
    let c = color(s.color);
    if s.band.len() >= 2 {
        let mut outline: Vec<(f64, f64)> = s.band.iter().map(|&(x, lo, _)| (x, lo)).collect();
        outline.extend(s.band.iter().rev().map(|&(x, _, hi)| (x, hi)));
        chart
            .draw_series(std::iter::once(Polygon::new(outline, c.mix(0.18).filled())))
            .map_err(plot_err)?;
    } else if s.style == Mark::Dots {
        // A band over one x has no area: draw dots' spreads as error bars.
        chart
            .draw_series(
                s.band.iter().map(|&(x, lo, hi)| {
                    PathElement::new(vec![(x, lo), (x, hi)], c.stroke_width(2))
                }),
            )
            .map_err(plot_err)?;
    }
    let line = if s.faint {
        c.mix(0.3).stroke_width(1)
    } else {
        c.stroke_width(2)
    };
    if s.style == Mark::LineAndDots {
        chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(plot_err)?;
    }
    let anno = match s.style {
        // One path per segment: plotters joins a thick polyline with unlimited miters, so a
        // sharp reversal (a UAV turning back) would draw a long spike far off the data.
        Mark::Line | Mark::LineAndDots => chart
            .draw_series(
                s.points
                    .windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], line)),
            )
            .map_err(plot_err)?,
        Mark::Dots => chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(plot_err)?,
        Mark::Crosses => chart
            .draw_series(
                s.points
                    .iter()
                    .map(|&p| Cross::new(p, 7, c.stroke_width(3))),
            )
            .map_err(plot_err)?,
    };
    if text && !s.name.is_empty() {
        let style = s.style;
        let legend_line = line;
        anno.label(&s.name).legend(move |(x, y)| match style {
            Mark::Dots => Circle::new((x + 10, y), 4, c.filled()).into_dyn(),
            Mark::Crosses => Cross::new((x + 10, y), 6, c.stroke_width(3)).into_dyn(),
            _ => PathElement::new(vec![(x, y), (x + 20, y)], legend_line).into_dyn(),
        });
    }
    Ok(())
}

/// Axis tick text: plain for ordinary magnitudes, engineering notation otherwise.
pub fn short_number(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-2..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else if a >= 0.1 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// True when `bytes` start with the PNG signature (what the tests check).
pub fn is_png(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> Figure {
        let curve: Vec<(f64, f64)> = (0..50)
            .map(|i| (f64::from(i), f64::from(i).sqrt()))
            .collect();
        let band = curve.iter().map(|&(x, y)| (x, y - 0.5, y + 0.5)).collect();
        Figure {
            title: "demo".into(),
            rows: 1,
            cols: 2,
            panel_size: (320, 240),
            panels: vec![
                Panel {
                    title: "a".into(),
                    x_desc: "episode".into(),
                    y_desc: "reward".into(),
                    series: vec![Series {
                        name: "hmca".into(),
                        points: curve,
                        band,
                        ..Default::default()
                    }],
                    legend: Some(Corner::LowerRight),
                },
                Panel {
                    title: "b (constant)".into(),
                    series: vec![Series {
                        name: "irs".into(),
                        points: vec![(110.0, 50.0)],
                        style: Mark::Crosses,
                        ..Default::default()
                    }],
                    legend: Some(Corner::UpperLeft),
                    ..Default::default()
                },
            ],
        }
    }

    #[test]
    fn writes_a_png_with_text_on_this_machine() {
        let dir = std::env::temp_dir().join(format!("uavirs-draw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("demo.png");
        demo().save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(is_png(&bytes));
        assert!(bytes.len() > 2000, "{} bytes", bytes.len());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn too_many_panels_is_an_error_not_a_panic() {
        let mut f = demo();
        f.cols = 1;
        assert!(f.save(Path::new("/nonexistent/x.png")).is_err());
    }

    #[test]
    fn short_numbers() {
        assert_eq!(short_number(0.0), "0");
        assert_eq!(short_number(2.5e6), "2.5e6");
        assert_eq!(short_number(-12.34), "-12.3");
        assert_eq!(short_number(0.25), "0.25");
        assert_eq!(short_number(50.0), "50");
        assert_eq!(short_number(0.025), "0.025");
    }
}
