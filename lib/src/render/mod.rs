//! Rendering a material under lights, as the paper's figures do: the flat
//! sample seen orthographically from straight above, one image pixel per
//! light-grid point, outgoing radiance
//!
//!   Lo(xo) = Fo * sum over xi of E(xi) Rd(xi, xo) dA  (+ a highlight),
//!
//! with E the irradiance of the scene's lights (times the entry Fresnel
//! transmittance when the scene declares `[fresnel]`). Only lit points are
//! visited, so a narrow spot costs in proportion to its footprint. The same
//! code renders any [`Material`]: a factored file of any method, or an Rd
//! dataset read straight from its `.npy` (the reference).

pub mod image;
pub mod measure;
pub mod scene;

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

use crate::dataset::{NpyDataset, RowSource, Shape};
use crate::error::{Error, Result};
use crate::model::{AnyModel, Representation};
pub use scene::{Light, RenderScene};

/// What can be rendered: a model, or a dataset (streamed from its file).
/// (One is made per command, so the size of the model variant is no cost.)
#[allow(clippy::large_enum_variant)]
pub enum Material {
    Model(AnyModel),
    Data(NpyDataset),
}

impl Material {
    /// A `.npy` path opens as a dataset, anything else as a model.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_within(path, u64::MAX)
    }

    /// [`Material::open`], a model refused if it would not fit `budget`
    /// (see [`AnyModel::open_within`]; a dataset is streamed).
    pub fn open_within(path: &Path, budget: u64) -> Result<Self> {
        let npy = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
        Ok(if npy {
            Material::Data(NpyDataset::open(path)?)
        } else {
            Material::Model(AnyModel::open_within(path, budget)?)
        })
    }

    pub fn shape(&self) -> Shape {
        match self {
            Material::Model(m) => m.shape(),
            Material::Data(d) => d.shape(),
        }
    }

    /// Rows `first..first + out.len() / row_len`, reconstructed or read.
    fn rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        match self {
            Material::Model(m) => {
                let len = m.shape().row_len();
                let mut scratch = m.scratch();
                for (i, row) in out.chunks_exact_mut(len).enumerate() {
                    m.reconstruct_row(first + i, &mut scratch, row);
                }
                Ok(())
            }
            Material::Data(d) => d.read_rows(first, out),
        }
    }

    /// Albedo of every point, [H * W * C] (window sums of Rd).
    pub fn albedo(&self) -> Result<Vec<f32>> {
        match self {
            Material::Model(m) => Ok(m.albedo().into_raw_vec_and_offset().0),
            Material::Data(d) => {
                let s = d.shape();
                let (len, c) = (s.row_len(), s.channels());
                let chunks: Vec<usize> = (0..s.rows()).step_by(256).collect();
                let parts: Vec<Vec<f32>> = chunks
                    .par_iter()
                    .map(|&first| {
                        let n = 256.min(s.rows() - first);
                        let mut buf = vec![0.0f32; n * len];
                        d.read_rows(first, &mut buf)?;
                        Ok(buf
                            .chunks_exact(len)
                            .flat_map(|row| {
                                (0..c).map(move |ch| {
                                    row.iter()
                                        .skip(ch)
                                        .step_by(c)
                                        .map(|&v| v as f64)
                                        .sum::<f64>() as f32
                                })
                            })
                            .collect())
                    })
                    .collect::<Result<_>>()?;
                Ok(parts.concat())
            }
        }
    }
}

/// A rendered image and how it was made.
pub struct Rendered {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    /// Linear radiance, `[y][x][c]`.
    pub pixels: Vec<f32>,
    /// The irradiance used, `[y][x][c]`.
    pub irradiance: Vec<f32>,
    /// Light points with any irradiance: the rows read or reconstructed.
    pub rows_evaluated: usize,
    pub seconds: f64,
}

/// Schlick's reflectance at cos(theta) for relative index `eta`.
fn schlick(eta: f64, cos: f64) -> f64 {
    let r0 = ((eta - 1.0) / (eta + 1.0)).powi(2);
    r0 + (1.0 - r0) * (1.0 - cos.clamp(0.0, 1.0)).powi(5)
}

fn normalized(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

/// A pattern image, sampled bilinearly in [0, 1]^2 (stretched over the
/// sample).
struct Pattern {
    w: usize,
    h: usize,
    values: Vec<f64>,
}

impl Pattern {
    fn at(&self, u: f64, v: f64) -> f64 {
        let x = (u * self.w as f64 - 0.5).clamp(0.0, (self.w - 1) as f64);
        let y = (v * self.h as f64 - 0.5).clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let p = |x: usize, y: usize| self.values[y * self.w + x];
        (p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx) * (1.0 - fy)
            + (p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx) * fy
    }
}

/// Irradiance of one light at surface point (x, y) (sample units), and the
/// cosine of its incidence (for Fresnel and the highlight's half vector:
/// the unit direction towards the light).
fn light_at(
    light: &Light,
    pattern: Option<&Pattern>,
    x: f64,
    y: f64,
    aspect: f64,
) -> ([f64; 3], [f64; 3]) {
    match light {
        Light::Spot {
            position,
            direction,
            cone_angle_deg,
            falloff_deg,
            intensity,
        } => {
            let to = [position[0] - x, position[1] - y, position[2]];
            let r2 = to[0] * to[0] + to[1] * to[1] + to[2] * to[2];
            let l = normalized(to);
            let d = normalized(*direction);
            let cos_axis = -(l[0] * d[0] + l[1] * d[1] + l[2] * d[2]);
            let angle = cos_axis.clamp(-1.0, 1.0).acos().to_degrees();
            let inner = cone_angle_deg - falloff_deg;
            let spot = if angle <= inner {
                1.0
            } else if angle >= *cone_angle_deg {
                0.0
            } else {
                let t = (cone_angle_deg - angle) / falloff_deg;
                t * t * (3.0 - 2.0 * t)
            };
            let e = spot * l[2].max(0.0) / r2;
            (intensity.map(|i| i * e), l)
        }
        Light::Point {
            position,
            intensity,
        } => {
            let to = [position[0] - x, position[1] - y, position[2]];
            let r2 = to[0] * to[0] + to[1] * to[1] + to[2] * to[2];
            let l = normalized(to);
            (intensity.map(|i| i * l[2].max(0.0) / r2), l)
        }
        Light::Directional {
            direction,
            intensity,
        } => {
            let d = normalized(*direction);
            let l = [-d[0], -d[1], -d[2]];
            (intensity.map(|i| i * l[2].max(0.0)), l)
        }
        Light::Pattern { intensity, .. } => {
            let p = pattern.expect("patterns are loaded").at(x, y / aspect);
            (intensity.map(|i| i * p.max(0.0)), [0.0, 0.0, 1.0])
        }
    }
}

/// The irradiance map E (`[iy][ix][c]`, f64) and the highlight, averaged
/// over the scene's supersamples of each cell.
fn irradiance(scene: &RenderScene, shape: &Shape) -> Result<(Vec<f64>, Vec<f64>)> {
    let (h, w, c) = (shape.h as usize, shape.w as usize, shape.channels());
    let aspect = h as f64 / w as f64;
    let patterns: Vec<Option<Pattern>> = scene
        .lights
        .iter()
        .map(|l| match l {
            Light::Pattern { image, .. } => {
                let (pw, ph, values) =
                    crate::simulate::layout::read_map(image).map_err(|reason| Error::Scene {
                        path: image.clone(),
                        reason,
                    })?;
                if pw == 0 || ph == 0 {
                    return Err(Error::Scene {
                        path: image.clone(),
                        reason: "the pattern image is empty".into(),
                    });
                }
                Ok(Some(Pattern {
                    w: pw,
                    h: ph,
                    values,
                }))
            }
            _ => Ok(None),
        })
        .collect::<Result<_>>()?;
    let s = scene.image.supersample;
    let samples = (s * s) as f64;
    let cells: Vec<(Vec<f64>, Vec<f64>)> = (0..h * w)
        .into_par_iter()
        .map(|cell| {
            let (iy, ix) = (cell / w, cell % w);
            let mut e = vec![0.0f64; c];
            let mut spec = vec![0.0f64; c];
            for sy in 0..s {
                for sx in 0..s {
                    let x = (ix as f64 + (sx as f64 + 0.5) / s as f64) / w as f64;
                    let y = (iy as f64 + (sy as f64 + 0.5) / s as f64) / w as f64;
                    for (light, pattern) in scene.lights.iter().zip(&patterns) {
                        let (el, l) = light_at(light, pattern.as_ref(), x, y, aspect);
                        let ft = scene
                            .fresnel
                            .as_ref()
                            .map_or(1.0, |f| 1.0 - schlick(f.eta, l[2]));
                        let hl = scene.specular.as_ref().map_or(0.0, |sp| {
                            let hv = normalized([l[0], l[1], l[2] + 1.0]);
                            sp.strength * hv[2].max(0.0).powf(sp.exponent)
                        });
                        for ch in 0..c {
                            let v = el[ch.min(2)];
                            e[ch] += v * ft / samples;
                            spec[ch] += v * hl / samples;
                        }
                    }
                }
            }
            (e, spec)
        })
        .collect();
    let mut e = Vec::with_capacity(h * w * c);
    let mut spec = Vec::with_capacity(h * w * c);
    for (a, b) in cells {
        e.extend(a);
        spec.extend(b);
    }
    Ok((e, spec))
}

/// Lit rows per work unit: consecutive rows share image rows, so each unit
/// adds into a band of the image, and units are added in order
/// (deterministic for any thread count).
const UNIT_ROWS: usize = 128;

/// Renders `material` under `scene`.
pub fn render(material: &Material, scene: &RenderScene) -> Result<Rendered> {
    render_rows(
        &material.shape(),
        &|first, out| material.rows(first, out),
        scene,
    )
}

/// Renders a model (of any method) under `scene`.
pub fn render_model<M: Representation>(model: &M, scene: &RenderScene) -> Result<Rendered> {
    let len = model.shape().row_len();
    let rows = |first: usize, out: &mut [f32]| {
        let mut scratch = model.scratch();
        for (i, row) in out.chunks_exact_mut(len).enumerate() {
            model.reconstruct_row(first + i, &mut scratch, row);
        }
        Ok(())
    };
    render_rows(&model.shape(), &rows, scene)
}

/// Renders a dataset, reading its lit rows from `data`.
pub fn render_source(data: &dyn RowSource, scene: &RenderScene) -> Result<Rendered> {
    render_rows(
        &data.shape(),
        &|first, out| data.read_rows(first, out),
        scene,
    )
}

/// Units of lit rows rendered at once per thread: their bands are added
/// into the image before the next group starts, so the bands held stay a
/// few per thread however much of the sample is lit.
const UNITS_PER_THREAD: usize = 4;

/// Rows `first..first + out.len() / row_len` of what is being rendered.
type Rows<'a> = dyn Fn(usize, &mut [f32]) -> Result<()> + Sync + 'a;

/// Renders the material whose rows `rows` gives (of `shape`) under `scene`.
fn render_rows(shape: &Shape, rows: &Rows<'_>, scene: &RenderScene) -> Result<Rendered> {
    let start = Instant::now();
    let (h, w, c) = (shape.h as usize, shape.w as usize, shape.channels());
    let (kh, kw) = (shape.kh as usize, shape.kw as usize);
    let (e, spec) = irradiance(scene, shape)?;
    let lit: Vec<usize> = (0..h * w)
        .filter(|&r| e[r * c..(r + 1) * c].iter().any(|&v| v > 0.0))
        .collect();
    let area = scene.image.cell_area;
    // runs of consecutive lit rows, cut into units
    let mut units: Vec<(usize, usize)> = Vec::new();
    for &r in &lit {
        match units.last_mut() {
            Some((first, n)) if *first + *n == r && *n < UNIT_ROWS => *n += 1,
            _ => units.push((r, 1)),
        }
    }
    let len = shape.row_len();
    let band = |&(first, n): &(usize, usize)| -> Result<(usize, Vec<f64>)> {
        let mut block = vec![0.0f32; n * len];
        rows(first, &mut block)?;
        let (y0, y1) = (first / w, (first + n - 1) / w);
        let top = y0.saturating_sub(kh / 2);
        let bottom = (y1 + kh / 2).min(h - 1);
        let mut band = vec![0.0f64; (bottom - top + 1) * w * c];
        for (i, row) in block.chunks_exact(len).enumerate() {
            let r = first + i;
            let (iy, ix) = (r / w, r % w);
            let er = &e[r * c..(r + 1) * c];
            for dy in 0..kh {
                let oy = iy as i64 + dy as i64 - (kh / 2) as i64;
                if oy < 0 || oy >= h as i64 {
                    continue;
                }
                for dx in 0..kw {
                    let ox = ix as i64 + dx as i64 - (kw / 2) as i64;
                    if ox < 0 || ox >= w as i64 {
                        continue;
                    }
                    let src = &row[(dy * kw + dx) * c..][..c];
                    let dst = ((oy as usize - top) * w + ox as usize) * c;
                    for ch in 0..c {
                        band[dst + ch] += er[ch] * src[ch] as f64 * area;
                    }
                }
            }
        }
        Ok((top, band))
    };
    // bands added in unit order (deterministic for any thread count), a
    // group of units at a time
    let mut lo = vec![0.0f64; h * w * c];
    let group = UNITS_PER_THREAD * rayon::current_num_threads().max(1);
    for units in units.chunks(group) {
        let bands: Vec<(usize, Vec<f64>)> = units.par_iter().map(band).collect::<Result<_>>()?;
        for (top, band) in bands {
            let at = top * w * c;
            lo[at..at + band.len()]
                .iter_mut()
                .zip(&band)
                .for_each(|(a, b)| *a += b);
        }
    }
    let exit = scene
        .fresnel
        .as_ref()
        .map_or(1.0, |f| 1.0 - schlick(f.eta, 1.0));
    let pixels: Vec<f32> = lo
        .iter()
        .zip(&spec)
        .map(|(l, s)| (l * exit + s) as f32)
        .collect();
    // a value no image holds comes of the scene's numbers (unless the
    // material is forged): every render, and every measure of one, refuses
    let irradiance: Vec<f32> = e.iter().map(|&v| v as f32).collect();
    if let Some(i) = pixels
        .iter()
        .chain(&irradiance)
        .position(|v| !v.is_finite())
    {
        let at = (i % pixels.len()) / c.max(1);
        return Err(Error::Scene {
            path: scene.source.clone(),
            reason: format!(
                "renders a non-finite value at pixel ({}, {}): its light intensities times \
                 image.cell_area times the material's values leave float32; lower them",
                at % w,
                at / w
            ),
        });
    }
    Ok(Rendered {
        width: w,
        height: h,
        channels: c,
        pixels,
        irradiance,
        rows_evaluated: lit.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}
