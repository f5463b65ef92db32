//! Line and scatter charts as PNG and SVG (plotters), with the DejaVu Sans
//! font shipped in `assets/fonts` so that text renders the same on any
//! machine, fonts installed or not.
//!
//! Logarithmic axes are drawn by plotting log10 of the values on a linear
//! axis whose tick labels are the powers of ten: one drawing path for every
//! combination of scales.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Error, Result};

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the font is compiled in and known to parse (a test draws with it)
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// One named series: points joined by a line (or only marked, for a
/// scatter), optionally each labelled.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// Text beside each point (same length as `points`), or empty.
    pub labels: Vec<String>,
    /// Marks only, no line, drawn in grey behind the others.
    pub scatter: bool,
}

/// A chart: axes, their scales and the series.
#[derive(Clone, Debug, Default)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

/// Every chart's size in pixels (PNG) or user units (SVG).
pub const SIZE: (u32, u32) = (900, 600);

impl Chart {
    /// Writes `STEM.png` and `STEM.svg`.
    pub fn write(&self, stem: &Path, overwrite: bool) -> Result<()> {
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        let pixels = self.render_rgb()?;
        let encoded = encode_png(&pixels, SIZE).map_err(|e| Error::io(&png, e))?;
        crate::output::write_file_atomic(&png, overwrite, &encoded)?;
        crate::output::write_file_atomic(&svg, overwrite, self.render_svg()?.as_bytes())
    }

    /// The chart as RGB pixels (SIZE).
    pub fn render_rgb(&self) -> Result<Vec<u8>> {
        register_font();
        let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(plot_error)?;
        }
        Ok(buf)
    }

    /// The chart as an SVG document.
    pub fn render_svg(&self) -> Result<String> {
        register_font();
        let mut text = String::new();
        {
            let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(plot_error)?;
        }
        Ok(text)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(plot_error)?;
        let tx = |v: f64| if self.log_x { v.log10() } else { v };
        let ty = |v: f64| if self.log_y { v.log10() } else { v };
        let usable = |(x, y): &(f64, f64)| {
            x.is_finite() && y.is_finite() && (!self.log_x || *x > 0.0) && (!self.log_y || *y > 0.0)
        };
        let all: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().filter(|p| usable(p)))
            .map(|&(x, y)| (tx(x), ty(y)))
            .collect();
        let (x0, x1) = padded(all.iter().map(|p| p.0), self.log_x);
        let (y0, y1) = padded(all.iter().map(|p| p.1), self.log_y);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, 22))
            .margin(16)
            .margin_right(64)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(
                Axis::new(x0..x1, ticks(x0, x1, self.log_x)),
                Axis::new(y0..y1, ticks(y0, y1, self.log_y)),
            )
            .map_err(plot_error)?;
        let fmt = |log: bool| move |v: &f64| short(if log { 10f64.powf(*v) } else { *v });
        let (fx, fy) = (fmt(self.log_x), fmt(self.log_y));
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style((FAMILY, 14))
            .axis_desc_style((FAMILY, 16))
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(plot_error)?;
        let mut colour = 0;
        for s in &self.series {
            let pts: Vec<(usize, (f64, f64))> = s
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| usable(p))
                .map(|(i, &(x, y))| (i, (tx(x), ty(y))))
                .collect();
            let style: RGBColor = if s.scatter {
                RGBColor(170, 170, 170)
            } else {
                let c = PALETTE[colour % PALETTE.len()];
                colour += 1;
                c
            };
            let xy = pts.iter().map(|p| p.1);
            let drawn = if s.scatter {
                chart.draw_series(xy.map(|p| Circle::new(p, 3, style.filled())))
            } else {
                chart
                    .draw_series(LineSeries::new(xy.clone(), style.stroke_width(2)))
                    .map_err(plot_error)?;
                chart.draw_series(xy.map(|p| Circle::new(p, 4, style.filled())))
            }
            .map_err(plot_error)?;
            if !s.name.is_empty() {
                drawn.label(&s.name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], style.stroke_width(3))
                });
            }
            if !s.labels.is_empty() {
                // a label too close to the last one drawn would overprint it
                let (dx, dy) = ((x1 - x0) * 0.05, (y1 - y0) * 0.04);
                let mut last: Option<(f64, f64)> = None;
                let mut shown = Vec::new();
                for &(i, p) in &pts {
                    if last.is_none_or(|l| (p.0 - l.0).abs() > dx || (p.1 - l.1).abs() > dy) {
                        shown.push((i, p));
                        last = Some(p);
                    }
                }
                chart
                    .draw_series(shown.iter().map(|&(i, p)| {
                        Text::new(
                            s.labels[i].clone(),
                            p,
                            (FAMILY, 13).into_font().color(&BLACK),
                        )
                    }))
                    .map_err(plot_error)?;
            }
        }
        if self.series.iter().any(|s| !s.name.is_empty()) {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FAMILY, 14))
                .position(legend_corner(&all, (x0, x1), (y0, y1)))
                .draw()
                .map_err(plot_error)?;
        }
        Ok(())
    }
}

/// The corner of the plot with the fewest points, for the legend.
fn legend_corner(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let fx = |v: f64| (v - x.0) / (x.1 - x.0);
    let fy = |v: f64| (v - y.0) / (y.1 - y.0);
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::LowerLeft, false, false),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
    ];
    let crowd = |right: bool, upper: bool| {
        points
            .iter()
            .filter(|&&(px, py)| {
                let (u, v) = (fx(px), fy(py));
                (if right { u > 0.6 } else { u < 0.4 }) && (if upper { v > 0.6 } else { v < 0.4 })
            })
            .count()
    };
    corners
        .into_iter()
        .min_by_key(|&(_, r, u)| crowd(r, u))
        .map(|(pos, _, _)| pos)
        .expect("four corners")
}

/// A linear axis with the tick positions given (plotters' own decorator
/// for that leaves the axis without a label formatter).
struct Axis {
    inner: plotters::coord::types::RangedCoordf64,
    ticks: Vec<f64>,
}

impl Axis {
    fn new(range: std::ops::Range<f64>, ticks: Vec<f64>) -> Self {
        Axis {
            inner: range.into(),
            ticks,
        }
    }
}

impl Ranged for Axis {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }
    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, _hint: H) -> Vec<f64> {
        self.ticks.clone()
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// Distinguishable colours (Okabe-Ito, then a few more).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// A tick label, to three significant digits: plain for moderate values,
/// exponent form far from 1.
fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let exp = v.abs().log10().floor() as i32;
    if !(-3..5).contains(&exp) {
        let m = format!("{:.2}", v / 10f64.powi(exp));
        let m = m.trim_end_matches('0').trim_end_matches('.');
        return format!("{m}e{exp}");
    }
    let decimals = (2 - exp).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Tick positions between `lo` and `hi` (log10 values for a log axis): for
/// a log axis 1, 2, 5 times the powers of ten (every integer multiple when
/// the range spans less than a decade), otherwise multiples of a 1-2-5 step
/// giving about six ticks.
fn ticks(lo: f64, hi: f64, log: bool) -> Vec<f64> {
    if log {
        for mults in [
            &[1.0][..],
            &[1.0, 2.0, 5.0],
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
        ] {
            let mut out = Vec::new();
            for e in (lo.floor() as i32 - 1)..=(hi.ceil() as i32) {
                for m in mults {
                    let v = (m * 10f64.powi(e)).log10();
                    if v >= lo && v <= hi {
                        out.push(v);
                    }
                }
            }
            if out.len() >= 3 && out.len() <= 12 || mults.len() == 9 {
                return out;
            }
        }
        unreachable!("the last multiples return")
    } else {
        let raw = (hi - lo) / 6.0;
        if raw.is_nan() || raw <= 0.0 {
            return vec![lo];
        }
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * mag)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * mag);
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        (first..=last).map(|i| i as f64 * step).collect()
    }
}

/// The axis range covering `values`, with a margin (in log10 units for a
/// log axis).
fn padded(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        span * 0.06
    } else if log {
        0.5
    } else {
        lo.abs().max(1.0) * 0.1
    };
    (lo - pad, hi + pad)
}

fn plot_error<E: std::error::Error + Send + Sync + 'static>(e: E) -> Error {
    Error::Plot(e.to_string())
}

/// Encodes RGB pixels as a PNG.
pub fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(std::io::Error::other)?;
    writer
        .write_image_data(rgb)
        .map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart() -> Chart {
        Chart {
            title: "RMSE against T".into(),
            x_label: "T (terms)".into(),
            y_label: "RMSE".into(),
            log_x: true,
            log_y: true,
            series: vec![
                Series {
                    name: "P = 2".into(),
                    points: vec![(1.0, 1e-2), (2.0, 4e-3), (4.0, 1e-3), (8.0, 5e-4)],
                    labels: vec!["a".into(), "b".into(), "c".into(), "d".into()],
                    scatter: false,
                },
                Series {
                    points: vec![(1.0, 2e-2), (3.0, 0.0)],
                    scatter: true,
                    ..Default::default()
                },
            ],
        }
    }

    #[test]
    fn charts_draw_text_and_lines() {
        let rgb = chart().render_rgb().unwrap();
        // something besides white and grey was drawn: lines and glyphs
        let coloured = rgb
            .chunks_exact(3)
            .filter(|p| !(p[0] == p[1] && p[1] == p[2]))
            .count();
        assert!(coloured > 500, "{coloured} coloured pixels");
        let dark = rgb
            .chunks_exact(3)
            .filter(|p| p[0] < 60 && p[1] < 60 && p[2] < 60)
            .count();
        assert!(dark > 500, "{dark} dark pixels (axis labels)");
        let svg = chart().render_svg().unwrap();
        assert!(svg.starts_with("<svg"));
        for text in ["T (terms)", "RMSE", "P = 2", "RMSE against T"] {
            assert!(svg.contains(text), "{text} missing from the SVG");
        }
        let encoded = encode_png(&rgb, SIZE).unwrap();
        assert_eq!(&encoded[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn ticks_are_round_numbers() {
        let labels = |lo: f64, hi: f64| -> Vec<String> {
            ticks(lo.log10(), hi.log10(), true)
                .iter()
                .map(|v| short(10f64.powf(*v)))
                .collect()
        };
        assert_eq!(labels(4.0, 6e5), ["10", "100", "1000", "10000", "1e5"]);
        assert_eq!(labels(3e-4, 4e-3), ["5e-4", "0.001", "0.002"]);
        assert_eq!(
            labels(2e4, 8e4),
            [
                "20000", "30000", "40000", "50000", "60000", "70000", "80000"
            ]
        );
        assert_eq!(short(2.5e5), "2.5e5");
        assert_eq!(short(1.0e-4), "1e-4");
        assert_eq!(short(0.0042), "0.0042");
        assert_eq!(short(37.64), "37.6");
        let lin = ticks(0.0, 7.0, false);
        assert_eq!(lin, vec![0.0, 2.0, 4.0, 6.0]);
    }
}
