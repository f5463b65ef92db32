//! Where each material is, and where the veins run: per-pixel maps computed
//! once per scene, so that a row costs table lookups only.

use std::path::Path;

use super::scene::{Layout, Veins};
use crate::error::{Error, Result};

pub use crate::rng::{mix, unit};

/// Smooth value noise in about [-1, 1], summed over four octaves.
fn turbulence(x: f64, y: f64, seed: u64) -> f64 {
    let lattice = |ix: i64, iy: i64, octave: u64| {
        let h = mix(seed ^ mix(ix as u64 ^ mix(iy as u64 ^ (octave << 56))));
        (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let mut total = 0.0;
    let mut amplitude = 0.5;
    let mut frequency = 1.0;
    for octave in 0..4u64 {
        let (fx, fy) = (x * frequency, y * frequency);
        let (x0, y0) = (fx.floor(), fy.floor());
        let (tx, ty) = (smooth(fx - x0), smooth(fy - y0));
        let (i, j) = (x0 as i64, y0 as i64);
        let top = lattice(i, j, octave) * (1.0 - tx) + lattice(i + 1, j, octave) * tx;
        let bottom = lattice(i, j + 1, octave) * (1.0 - tx) + lattice(i + 1, j + 1, octave) * tx;
        total += amplitude * (top * (1.0 - ty) + bottom * ty);
        amplitude *= 0.5;
        frequency *= 2.0;
    }
    total
}

/// The most samples an image map (a layout's, a pattern light's) may
/// decode to: 64 MiB (a 4096 x 4096 single-channel float EXR, an 8-bit
/// RGBA PNG of 4096 x 4096). Its first channel is then held as f64, at
/// most 16 Mi values (128 MiB): a map of 16777216 x 16 pixels in a
/// 261 KB PNG took 2.47 GB under the 256 MiB limit of capture images.
pub const MAX_MAP_BYTES: u64 = 64 << 20;
/// The most pixels an image map may have.
pub const MAX_MAP_PIXELS: u64 = 1 << 24;

/// The first channel of an image map, in [0, 1]: (width, height, values).
pub fn read_map(path: &Path) -> std::result::Result<(usize, usize, Vec<f64>), String> {
    let is_exr = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    if is_exr {
        let layer =
            crate::capture::read_first_layer(path, crate::capture::Expect::AtMost(MAX_MAP_BYTES))?;
        let first = layer
            .channel_data
            .list
            .first()
            .ok_or("the image has no channel")?;
        let values = first.sample_data.values_as_f32().map(f64::from).collect();
        return Ok((layer.size.width(), layer.size.height(), values));
    }
    let file = crate::input::open(path).map_err(|e| e.to_string())?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("unreadable PNG: {e}"))?;
    // the header's size is a claim: checked before the buffer is made
    let size = reader
        .output_buffer_size()
        .filter(|&n| {
            let info = reader.info();
            n as u64 <= MAX_MAP_BYTES && info.width as u64 * info.height as u64 <= MAX_MAP_PIXELS
        })
        .ok_or_else(|| {
            let info = reader.info();
            format!(
                "the PNG claims {} x {} pixels, more than an image map may hold \
                 ({MAX_MAP_PIXELS} pixels, {} of samples)",
                info.width,
                info.height,
                crate::budget::human(MAX_MAP_BYTES)
            )
        })?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("unreadable PNG: {e}"))?;
    let samples = info.color_type.samples();
    let (w, h) = (info.width as usize, info.height as usize);
    let values = (0..w * h)
        .map(|p| {
            let (y, x) = (p / w, p % w);
            buf[y * info.line_size + x * samples] as f64 / 255.0
        })
        .collect();
    Ok((w, h, values))
}

/// The material index (into `names`, the scene's materials in name order)
/// of every pixel, row-major. `base` is the folder image maps are read from.
pub fn material_map(
    layout: &Layout,
    names: &[String],
    grid: (usize, usize),
    pitch: f64,
    base: &Path,
) -> Result<Vec<u16>> {
    let (h, w) = grid;
    let index = |name: &str| {
        names
            .iter()
            .position(|n| n == name)
            .expect("the scene checked every name") as u16
    };
    Ok(match layout {
        Layout::Uniform { material } => vec![index(material); h * w],
        Layout::Image { path, materials } => {
            let file = base.join(path);
            let bad = |reason: String| Error::Scene {
                path: file.clone(),
                reason: format!("layout.path: {reason}"),
            };
            let (iw, ih, values) = read_map(&file).map_err(bad)?;
            if (ih, iw) != (h, w) {
                return Err(bad(format!(
                    "the map is {iw} x {ih} pixels, the grid is {w} x {h}"
                )));
            }
            let n = materials.len();
            let ids: Vec<u16> = materials.iter().map(|m| index(m)).collect();
            values
                .iter()
                .map(|&v| {
                    let v = if v.is_finite() {
                        v.clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    ids[((v * n as f64) as usize).min(n - 1)]
                })
                .collect()
        }
        Layout::Chessboard { materials, cells } => {
            let (a, b) = (index(&materials[0]), index(&materials[1]));
            (0..h * w)
                .map(|p| {
                    let (y, x) = (p / w, p % w);
                    let (cy, cx) = (y * cells / h, x * cells / w);
                    if (cy + cx) % 2 == 0 { a } else { b }
                })
                .collect()
        }
        Layout::Marble {
            materials,
            period_mm,
            turbulence: amount,
            fraction,
            seed,
        } => {
            let (a, b) = (index(&materials[0]), index(&materials[1]));
            // bands across a seeded direction, distorted by turbulence
            let angle = unit(*seed ^ 0xA11CE) * std::f64::consts::PI;
            let (dx, dy) = (angle.cos(), angle.sin());
            (0..h * w)
                .map(|p| {
                    let (y, x) = ((p / w) as f64 * pitch, (p % w) as f64 * pitch);
                    let t = (x * dx + y * dy) / period_mm
                        + amount * turbulence(x / period_mm, y / period_mm, *seed);
                    if t - t.floor() < *fraction { b } else { a }
                })
                .collect()
        }
    })
}

/// For each vein, each pixel's side of it, from 0 to 1 (a ramp across the
/// vein's width, widened by its smoothness): a path from xi to xo crosses
/// vein j by |side_j(xi) - side_j(xo)| and keeps 1 - strength times that.
pub struct VeinSides {
    pub strength: f64,
    /// `count` maps of `h * w` values.
    pub sides: Vec<Vec<f32>>,
}

impl VeinSides {
    pub fn new(v: &Veins, grid: (usize, usize), pitch: f64) -> Self {
        let (h, w) = grid;
        let (size_y, size_x) = (h as f64 * pitch, w as f64 * pitch);
        let sides = (0..v.count as u64)
            .map(|j| {
                let s = v.seed ^ mix(j + 1);
                let angle = unit(s ^ 1) * std::f64::consts::PI;
                let (nx, ny) = (angle.cos(), angle.sin());
                let (px, py) = (unit(s ^ 2) * size_x, unit(s ^ 3) * size_y);
                let wobble = v.width_mm * 2.0 * unit(s ^ 4);
                let wavelength = (size_x.max(size_y) * (0.3 + unit(s ^ 5))).max(1e-9);
                let ramp = v.width_mm * (1.0 + v.smoothness);
                (0..h * w)
                    .map(|p| {
                        let (y, x) = ((p / w) as f64 * pitch, (p % w) as f64 * pitch);
                        let (rx, ry) = (x - px, y - py);
                        let along = -ny * rx + nx * ry;
                        let across = nx * rx
                            + ny * ry
                            + wobble * (2.0 * std::f64::consts::PI * along / wavelength).sin();
                        let t = (across / ramp + 0.5).clamp(0.0, 1.0);
                        let t = if v.smoothness > 0.0 {
                            t * t * (3.0 - 2.0 * t)
                        } else {
                            t
                        };
                        t as f32
                    })
                    .collect()
            })
            .collect();
        VeinSides {
            strength: v.strength,
            sides,
        }
    }

    /// The fraction of light kept on the path between pixels `a` and `b`.
    pub fn transmission(&self, a: usize, b: usize) -> f64 {
        self.sides.iter().fold(1.0, |t, side| {
            t * (1.0 - self.strength * (side[a] - side[b]).abs() as f64)
        })
    }
}
