//! `sssfactor simulate`: Rd datasets and raw capture folders of
//! heterogeneous translucent samples with known truth, from a scene (TOML,
//! or a built-in preset).
//!
//! For each light, the response is rendered over a rectangle of surface
//! pixels xo (a `.npy` row's window, or a capture's whole image). Effects,
//! in order, each computed only if the scene declares it:
//!
//! 1. `light_jitter`: the light lands off its nominal pixel by a seeded
//!    sub-pixel offset (recorded in `capture.json`);
//! 2. `diffusion`: Rd(xi, xo) = sqrt(Rd_m(xi)(r) Rd_m(xo)(r)) x pitch^2, the
//!    geometric mean of the dipole profiles ([`dipole`]) of the entry and
//!    exit points' materials at r = |xo - xi| (a product of local profiles:
//!    exactly the dipole when the material is uniform; docs/simulate.md);
//! 3. `veins`: times the light the path keeps crossing each vein;
//! 4. `blur`: the camera's Gaussian point spread (zero past the sample);
//! 5. `noise`: photon shot noise and read noise, seeded per light and pixel.
//!
//! Without jitter the profiles are tabulated per material and offset once.
//! Every value depends only on its light and pixel, so a `.npy` row equals
//! the crop of the capture image of the same light, bit for bit.

pub mod capture_out;
pub mod dipole;
pub mod layout;
pub mod scene;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;

pub use scene::Scene;

use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use dipole::Medium;
use layout::{VeinSides, material_map, mix};

/// The built-in scenes: (name, TOML).
pub const PRESETS: [(&str, &str); 5] = [
    ("homogeneous", include_str!("presets/homogeneous.toml")),
    ("chessboard4", include_str!("presets/chessboard4.toml")),
    ("chessboard8", include_str!("presets/chessboard8.toml")),
    ("marble", include_str!("presets/marble.toml")),
    ("veined-marble", include_str!("presets/veined-marble.toml")),
];

/// The TOML of a preset.
pub fn preset(name: &str) -> Option<&'static str> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The effects, in the order they apply.
pub const EFFECTS: [&str; 5] = ["light_jitter", "diffusion", "veins", "blur", "noise"];

/// Where one light lands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// The pixel it rounds to (y, x): the window's centre, the entry material.
    pub pixel: (usize, usize),
    /// Its position (y, x) in pixel coordinates, pixel centres at integers.
    pub pos: (f64, f64),
}

/// A rectangle of pixels: first row and column (may lie outside the
/// sample), height and width.
#[derive(Clone, Copy, Debug)]
struct Rect {
    y0: i64,
    x0: i64,
    h: usize,
    w: usize,
}

/// A scene, ready to render.
pub struct Simulation {
    shape: Shape,
    grid: (usize, usize),
    lights: (usize, usize),
    pitch: f64,
    name: String,
    map: Vec<u16>,
    media: Vec<Vec<Medium>>,
    /// sqrt(pitch^2 Rd(r)) per material, for offsets |dy| <= ry, |dx| <= rx.
    table: Vec<Vec<f64>>,
    table_radius: (usize, usize),
    veins: Option<VeinSides>,
    jitter: Option<scene::LightJitter>,
    /// The normalized Gaussian, taps -radius..=radius.
    blur: Option<Vec<f64>>,
    noise: Option<scene::Noise>,
    nanos: [AtomicU64; 5],
}

/// One standard normal from the stream `z` (Box-Muller: the cosine half).
fn gauss_one(z: u64) -> f64 {
    gauss_two(z).0
}

/// Two independent standard normals from the stream `z` (Box-Muller).
fn gauss_two(z: u64) -> (f64, f64) {
    let a = mix(z);
    let b = mix(a);
    let u1 = ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    let r = (-2.0 * u1.ln()).sqrt();
    let (sin, cos) = (2.0 * std::f64::consts::PI * u2).sin_cos();
    (r * cos, r * sin)
}

impl Simulation {
    /// Prepares `scene` (`name` for messages).
    pub fn new(scene: &Scene, name: &str) -> Result<Self> {
        if scene.effects.diffusion.is_none() {
            return Err(Error::Scene {
                path: name.into(),
                reason: "key 'effects.diffusion' is missing: without the subsurface transport \
                         there is no light to measure (add [effects.diffusion])"
                    .into(),
            });
        }
        let [h, w] = *scene.sample.grid.get_ref();
        let [lh, lw] = scene
            .sample
            .lights
            .as_ref()
            .map_or([h, w], |l| *l.get_ref());
        let (kh, kw) = scene.sample.kernel.get_ref().dims();
        let c = scene.channels();
        let pitch = *scene.sample.pixel_pitch_mm.get_ref();
        let media: Vec<(String, Vec<Medium>)> = scene.media();
        let names: Vec<String> = media.iter().map(|(n, _)| n.clone()).collect();
        let blur = scene.effects.blur.as_ref().map(|b| {
            let sigma = b.get_ref().sigma_px;
            let radius = (3.0 * sigma).ceil() as i64;
            let taps: Vec<f64> = (-radius..=radius)
                .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
                .collect();
            let sum: f64 = taps.iter().sum();
            taps.into_iter().map(|t| t / sum).collect::<Vec<f64>>()
        });
        let margin = blur.as_ref().map_or(0, |t| t.len() / 2);
        let table_radius = (kh / 2 + margin, kw / 2 + margin);
        let (ry, rx) = table_radius;
        let table = media
            .iter()
            .map(|(_, channels)| {
                let mut t = Vec::with_capacity((2 * ry + 1) * (2 * rx + 1) * c);
                for dy in -(ry as i64)..=ry as i64 {
                    for dx in -(rx as i64)..=rx as i64 {
                        let r = ((dy * dy + dx * dx) as f64).sqrt() * pitch;
                        for m in channels {
                            t.push((m.rd(r) * pitch * pitch).sqrt());
                        }
                    }
                }
                t
            })
            .collect();
        Ok(Simulation {
            shape: Shape::new(lh, lw, kh, kw, c),
            grid: (h, w),
            lights: (lh, lw),
            pitch,
            name: format!("<simulated {name}>"),
            map: material_map(
                scene.layout.get_ref(),
                &names,
                (h, w),
                pitch,
                &scene.base_dir,
            )?,
            media: media.into_iter().map(|(_, m)| m).collect(),
            table,
            table_radius,
            veins: scene
                .effects
                .veins
                .as_ref()
                .map(|v| VeinSides::new(v.get_ref(), (h, w), pitch)),
            jitter: scene.effects.light_jitter.as_ref().map(|j| *j.get_ref()),
            blur,
            noise: scene.effects.noise.as_ref().map(|n| *n.get_ref()),
            nanos: Default::default(),
        })
    }

    /// The surface grid (height, width) in pixels.
    pub fn grid(&self) -> (usize, usize) {
        self.grid
    }

    /// The light grid (height, width).
    pub fn light_grid(&self) -> (usize, usize) {
        self.lights
    }

    pub fn pitch(&self) -> f64 {
        self.pitch
    }

    /// The effects this scene applies, in order.
    pub fn effects_applied(&self) -> Vec<&'static str> {
        let declared = [
            self.jitter.is_some(),
            true,
            self.veins.is_some(),
            self.blur.is_some(),
            self.noise.is_some(),
        ];
        EFFECTS
            .iter()
            .zip(declared)
            .filter(|(_, d)| *d)
            .map(|(e, _)| *e)
            .collect()
    }

    /// Seconds of (summed thread) time each applied effect took.
    pub fn effect_seconds(&self) -> Vec<(&'static str, f64)> {
        self.effects_applied()
            .into_iter()
            .map(|e| {
                let i = EFFECTS.iter().position(|x| *x == e).expect("known effect");
                (e, self.nanos[i].load(Ordering::Relaxed) as f64 * 1e-9)
            })
            .collect()
    }

    fn timed<T>(&self, effect: usize, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.nanos[effect].fetch_add(start.elapsed().as_nanos() as u64, Ordering::Relaxed);
        out
    }

    /// Where light `index` (row-major in the light grid) lands.
    pub fn light(&self, index: usize) -> Light {
        let (lh, lw) = self.lights;
        let (h, w) = self.grid;
        let (iy, ix) = (index / lw, index % lw);
        let nominal = |i: usize, n: usize, l: usize| (i as f64 + 0.5) * (n as f64 / l as f64) - 0.5;
        let (mut y, mut x) = (nominal(iy, h, lh), nominal(ix, w, lw));
        let centre = |v: f64, n: usize| (v.round_ties_even().max(0.0) as usize).min(n - 1);
        let pixel = (centre(y, h), centre(x, w));
        if let Some(j) = &self.jitter {
            self.timed(0, || {
                let z = mix(j.seed ^ mix(index as u64 ^ 0x11));
                let d = |k: u64| (j.sigma_px * gauss_one(z ^ k)).clamp(-0.49, 0.49);
                // stays within half a pixel of the pixel it was centred on
                y = pixel.0 as f64 + (y - pixel.0 as f64 + d(1)).clamp(-0.49, 0.49);
                x = pixel.1 as f64 + (x - pixel.1 as f64 + d(2)).clamp(-0.49, 0.49);
            });
        }
        Light { pixel, pos: (y, x) }
    }

    /// Renders light `index`, landed at `light`, over `rect` (values,
    /// channels interleaved).
    fn render(&self, index: usize, light: Light, rect: Rect, out: &mut [f32]) {
        let c = self.shape.c as usize;
        let (h, w) = (self.grid.0 as i64, self.grid.1 as i64);
        let margin = self.blur.as_ref().map_or(0, |t| t.len() / 2) as i64;
        // the rectangle rendered before blurring
        let big = Rect {
            y0: rect.y0 - margin,
            x0: rect.x0 - margin,
            h: rect.h + 2 * margin as usize,
            w: rect.w + 2 * margin as usize,
        };
        let mut v = vec![0.0f64; big.h * big.w * c];
        let (ey, ex) = (light.pixel.0 as i64, light.pixel.1 as i64);
        let entry = (ey * w + ex) as usize;
        let on_grid = light.pos == (ey as f64, ex as f64);
        let (ry, rx) = (self.table_radius.0 as i64, self.table_radius.1 as i64);
        let mi = self.map[entry] as usize;
        self.timed(1, || {
            for by in 0..big.h {
                let y = big.y0 + by as i64;
                if !(0..h).contains(&y) {
                    continue;
                }
                for bx in 0..big.w {
                    let x = big.x0 + bx as i64;
                    if !(0..w).contains(&x) {
                        continue;
                    }
                    let mo = self.map[(y * w + x) as usize] as usize;
                    let px = &mut v[(by * big.w + bx) * c..][..c];
                    let (dy, dx) = (y - ey, x - ex);
                    if on_grid && dy.abs() <= ry && dx.abs() <= rx {
                        let o = (((dy + ry) * (2 * rx + 1) + dx + rx) as usize) * c;
                        let (a, b) = (&self.table[mi][o..o + c], &self.table[mo][o..o + c]);
                        for ch in 0..c {
                            px[ch] = a[ch] * b[ch];
                        }
                    } else {
                        let r = (y as f64 - light.pos.0).hypot(x as f64 - light.pos.1) * self.pitch;
                        let area = self.pitch * self.pitch;
                        for ch in 0..c {
                            let (a, b) = (self.media[mi][ch].rd(r), self.media[mo][ch].rd(r));
                            px[ch] = (a * b).sqrt() * area;
                        }
                    }
                }
            }
        });
        if let Some(veins) = &self.veins {
            self.timed(2, || {
                for by in 0..big.h {
                    let y = big.y0 + by as i64;
                    for bx in 0..big.w {
                        let x = big.x0 + bx as i64;
                        if (0..h).contains(&y) && (0..w).contains(&x) {
                            let t = veins.transmission(entry, (y * w + x) as usize);
                            v[(by * big.w + bx) * c..][..c]
                                .iter_mut()
                                .for_each(|p| *p *= t);
                        }
                    }
                }
            });
        }
        let v = match &self.blur {
            None => v,
            Some(taps) => self.timed(3, || blur(&v, big.h, big.w, c, taps)),
        };
        // `v` now covers `rect` exactly; pixels past the sample hold 0 (the
        // blur spreads light there, but no camera pixel sees it)
        for (i, (o, x)) in out.chunks_exact_mut(c).zip(v.chunks_exact(c)).enumerate() {
            let (y, xx) = (rect.y0 + (i / rect.w) as i64, rect.x0 + (i % rect.w) as i64);
            if (0..h).contains(&y) && (0..w).contains(&xx) {
                o.iter_mut().zip(x).for_each(|(o, x)| *o = *x as f32);
            } else {
                o.fill(0.0);
            }
        }
        if let Some(noise) = &self.noise {
            self.timed(4, || {
                for ry_ in 0..rect.h {
                    let y = rect.y0 + ry_ as i64;
                    for rx_ in 0..rect.w {
                        let x = rect.x0 + rx_ as i64;
                        if !((0..h).contains(&y) && (0..w).contains(&x)) {
                            continue;
                        }
                        // one stream per (light, pixel, channel): the same
                        // value in a window and in the whole image
                        let pixel = (y * w + x) as u64;
                        let base = mix(noise.seed ^ mix(index as u64 ^ mix(pixel)));
                        let px = &mut out[(ry_ * rect.w + rx_) * c..][..c];
                        // two channels per Box-Muller draw
                        for (k, pair) in px.chunks_mut(2).enumerate() {
                            let (g0, g1) = gauss_two(base ^ k as u64);
                            for (p, g) in pair.iter_mut().zip([g0, g1]) {
                                let val = *p as f64;
                                let var = val.max(0.0) / noise.photons + noise.read * noise.read;
                                *p = (val + var.sqrt() * g) as f32;
                            }
                        }
                    }
                }
            });
        }
    }

    /// The whole image of light `index`: (height, width, channels).
    pub fn image(&self, index: usize, out: &mut [f32]) {
        let (h, w) = self.grid;
        self.render(index, self.light(index), Rect { y0: 0, x0: 0, h, w }, out);
    }
}

/// Separable Gaussian blur of an (h, w, c) image, keeping its inner part
/// (the taps' radius trimmed on every side).
fn blur(v: &[f64], h: usize, w: usize, c: usize, taps: &[f64]) -> Vec<f64> {
    let r = taps.len() / 2;
    let (ow, oh) = (w - 2 * r, h - 2 * r);
    let mut across = vec![0.0f64; h * ow * c];
    for y in 0..h {
        for x in 0..ow {
            for ch in 0..c {
                let mut s = 0.0;
                for (t, tap) in taps.iter().enumerate() {
                    s += tap * v[(y * w + x + t) * c + ch];
                }
                across[(y * ow + x) * c + ch] = s;
            }
        }
    }
    let mut out = vec![0.0f64; oh * ow * c];
    for y in 0..oh {
        for x in 0..ow {
            for ch in 0..c {
                let mut s = 0.0;
                for (t, tap) in taps.iter().enumerate() {
                    s += tap * across[((y + t) * ow + x) * c + ch];
                }
                out[(y * ow + x) * c + ch] = s;
            }
        }
    }
    out
}

impl RowSource for Simulation {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        self.name.clone()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let len = self.shape.row_len();
        let (kh, kw) = (self.shape.kh as usize, self.shape.kw as usize);
        out.par_chunks_mut(len).enumerate().for_each(|(i, row)| {
            let light = self.light(first + i);
            let rect = Rect {
                y0: light.pixel.0 as i64 - (kh / 2) as i64,
                x0: light.pixel.1 as i64 - (kw / 2) as i64,
                h: kh,
                w: kw,
            };
            self.render(first + i, light, rect, row);
        });
        Ok(())
    }
}

/// Reads a scene: a TOML file, or the name of a preset.
pub fn load(scene: &str) -> Result<(Scene, String)> {
    if let Some(text) = preset(scene) {
        return Ok((Scene::parse(Path::new(scene), text)?, scene.to_string()));
    }
    let path = Path::new(scene);
    if !path.exists() {
        return Err(Error::Scene {
            path: path.into(),
            reason: format!(
                "neither a file nor a preset (presets: {})",
                PRESETS.map(|(n, _)| n).join(", ")
            ),
        });
    }
    let text = crate::input::read_to_string(path, crate::input::SCENE_LIMIT, "a scene (TOML)")?;
    Ok((Scene::parse(path, &text)?, scene.to_string()))
}
