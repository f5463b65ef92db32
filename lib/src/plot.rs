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
    /// What the x values count, for their tick labels.
    pub x_unit: Unit,
    pub series: Vec<Series>,
}

/// What an axis's values count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Unit {
    /// Plain numbers.
    #[default]
    Plain,
    /// Bytes: ticks read 500 B, 20 KB, 1.5 MB (decimal units).
    Bytes,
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
        // the legend goes right of the plot, where it covers nothing
        let named: Vec<&Series> = self.series.iter().filter(|s| !s.name.is_empty()).collect();
        let legend_width = named
            .iter()
            .map(|s| text_width(root, &s.name, 14))
            .max()
            .map_or(0, |w| w + 44);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, 22))
            .margin(16)
            .margin_right(32 + legend_width)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(
                Axis::new(x0..x1, ticks(x0, x1, self.log_x)),
                Axis::new(y0..y1, ticks(y0, y1, self.log_y)),
            )
            .map_err(plot_error)?;
        let unit = self.x_unit;
        let fx = move |v: &f64| {
            let x = if self.log_x { 10f64.powf(*v) } else { *v };
            match unit {
                Unit::Plain => short(x),
                Unit::Bytes => bytes(x),
            }
        };
        let fy = |v: &f64| short(if self.log_y { 10f64.powf(*v) } else { *v });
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
        let mut styles = Vec::new();
        // labels placed so far, as pixel boxes: a label that would overprint
        // one (or leave the plot) moves to another side of its point, or is
        // left out
        let (px_range, py_range) = chart.plotting_area().get_pixel_range();
        let mut placed: Vec<[i32; 4]> = Vec::new();
        let mut labels: Vec<(String, (i32, i32))> = Vec::new();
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
            styles.push(style);
            let xy = pts.iter().map(|p| p.1);
            if s.scatter {
                chart.draw_series(xy.map(|p| Circle::new(p, 3, style.filled())))
            } else {
                chart
                    .draw_series(LineSeries::new(xy.clone(), style.stroke_width(2)))
                    .map_err(plot_error)?;
                chart.draw_series(xy.map(|p| Circle::new(p, 4, style.filled())))
            }
            .map_err(plot_error)?;
            for &(i, p) in pts.iter().filter(|_| !s.labels.is_empty()) {
                let text = s.labels[i].trim().to_string();
                let (w, h) = (text_width(root, &text, 13), 14);
                let (cx, cy) = chart.backend_coord(&p);
                let sides = [(6, -h - 4), (6, 4), (-w - 6, -h - 4), (-w - 6, 4)];
                let free = sides
                    .iter()
                    .map(|&(dx, dy)| [cx + dx, cy + dy, cx + dx + w, cy + dy + h])
                    .find(|b| {
                        b[0] >= px_range.start
                            && b[2] <= px_range.end
                            && b[1] >= py_range.start
                            && b[3] <= py_range.end
                            && !placed
                                .iter()
                                .any(|o| b[0] < o[2] && o[0] < b[2] && b[1] < o[3] && o[1] < b[3])
                    });
                if let Some(b) = free {
                    placed.push(b);
                    labels.push((text, (b[0], b[1])));
                }
            }
        }
        let font = (FAMILY, 13).into_font().color(&BLACK);
        for (text, at) in labels {
            root.draw(&Text::new(text, at, font.clone()))
                .map_err(plot_error)?;
        }
        // the legend: a swatch and the name of each named series
        let (lx, mut ly) = (px_range.end + 16, py_range.start + 8);
        for (s, style) in self.series.iter().zip(&styles) {
            if s.name.is_empty() {
                continue;
            }
            if s.scatter {
                root.draw(&Circle::new((lx + 9, ly + 7), 3, style.filled()))
            } else {
                root.draw(&PathElement::new(
                    vec![(lx, ly + 7), (lx + 18, ly + 7)],
                    style.stroke_width(3),
                ))
            }
            .map_err(plot_error)?;
            root.draw(&Text::new(
                s.name.clone(),
                (lx + 26, ly),
                (FAMILY, 14).into_font().color(&BLACK),
            ))
            .map_err(plot_error)?;
            ly += 22;
        }
        Ok(())
    }
}

/// The width in pixels of `text` at `size` (an estimate where the
/// backend cannot measure).
fn text_width<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, text: &str, size: u32) -> i32 {
    root.estimate_text_size(text, &TextStyle::from((FAMILY, size).into_font()))
        .map_or(
            text.chars().count() as i32 * size as i32 * 6 / 10,
            |(w, _)| w as i32,
        )
}

/// A byte count for a tick: 500 B, 20 KB, 1.5 MB, 2 GB (decimal units).
fn bytes(v: f64) -> String {
    let (scaled, unit) = if v >= 1e9 {
        (v / 1e9, "GB")
    } else if v >= 1e6 {
        (v / 1e6, "MB")
    } else if v >= 1e3 {
        (v / 1e3, "KB")
    } else {
        (v, "B")
    };
    format!("{} {unit}", short(scaled))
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
            if out.len() >= 3 && out.len() <= 12 {
                return out;
            }
            if mults.len() == 9 {
                if out.len() >= 3 {
                    return out;
                }
                // less than a decade between two of its integers: round
                // numbers of the values themselves
                return ticks(10f64.powf(lo), 10f64.powf(hi), false)
                    .into_iter()
                    .filter(|v| *v > 0.0)
                    .map(f64::log10)
                    .collect();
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
            x_unit: Unit::Plain,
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
        // narrower than 1 to 2: round values, at least three
        assert_eq!(
            labels(4.1e-4, 4.9e-4),
            ["4.2e-4", "4.4e-4", "4.6e-4", "4.8e-4"]
        );
        assert_eq!(bytes(2e4), "20 KB");
        assert_eq!(bytes(1.5e6), "1.5 MB");
        assert_eq!(bytes(500.0), "500 B");
    }
}
