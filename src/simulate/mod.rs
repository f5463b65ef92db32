//! `sssfactor simulate`: Rd datasets of heterogeneous translucent samples
//! with known truth, from a scene (TOML, or a built-in preset).
//!
//! Light enters at surface pixel xi and leaves at xo. Effects, in order,
//! each computed only if the scene declares it:
//!
//! 1. `diffusion`: Rd(xi, xo) = sqrt(Rd_m(xi)(r) Rd_m(xo)(r)) x pitch^2, the
//!    geometric mean of the dipole profiles ([`dipole`]) of the entry and
//!    exit points' materials at r = |xo - xi| (a product of local profiles:
//!    exactly the dipole when the material is uniform; see docs/simulate.md);
//! 2. `veins`: times the light the path keeps crossing each vein;
//! 3. `noise`: photon shot noise and read noise, seeded per row.
//!
//! The profiles depend on r only, so they are tabulated per material and
//! window offset once; a row is then a product of table entries. Rows are
//! computed in parallel and written a block at a time ([`RowSource`]).

pub mod dipole;
mod layout;
pub mod scene;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;

pub use scene::Scene;

use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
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

/// A scene, ready to produce rows.
pub struct Simulation {
    shape: Shape,
    name: String,
    map: Vec<u16>,
    /// Per material: sqrt(pitch^2 Rd(r)) for each offset and channel.
    roots: Vec<Vec<f64>>,
    veins: Option<VeinSides>,
    noise: Option<scene::Noise>,
    /// Nanoseconds spent in each effect (summed over threads).
    nanos: [AtomicU64; 3],
}

/// The effects, in the order they apply.
pub const EFFECTS: [&str; 3] = ["diffusion", "veins", "noise"];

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
        let (kh, kw) = scene.sample.kernel.get_ref().dims();
        let c = scene.channels();
        let pitch = *scene.sample.pixel_pitch_mm.get_ref();
        let shape = Shape::new(h, w, kh, kw, c);
        let media = scene.media();
        let names: Vec<String> = media.iter().map(|(n, _)| n.clone()).collect();
        let roots = media
            .iter()
            .map(|(_, channels)| {
                let mut t = Vec::with_capacity(kh * kw * c);
                for dy in 0..kh {
                    for dx in 0..kw {
                        let ry = (dy as f64 - (kh / 2) as f64) * pitch;
                        let rx = (dx as f64 - (kw / 2) as f64) * pitch;
                        let r = (rx * rx + ry * ry).sqrt();
                        for m in channels {
                            t.push((m.rd(r) * pitch * pitch).sqrt());
                        }
                    }
                }
                t
            })
            .collect();
        Ok(Simulation {
            shape,
            name: format!("<simulated {name}>"),
            map: material_map(scene.layout.get_ref(), &names, (h, w), pitch),
            roots,
            veins: scene
                .effects
                .veins
                .as_ref()
                .map(|v| VeinSides::new(v.get_ref(), (h, w), pitch)),
            noise: scene.effects.noise.as_ref().map(|n| *n.get_ref()),
            nanos: Default::default(),
        })
    }

    /// The effects this scene applies, in order.
    pub fn effects_applied(&self) -> Vec<&'static str> {
        let declared = [true, self.veins.is_some(), self.noise.is_some()];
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

    fn timed(&self, effect: usize, f: impl FnOnce()) {
        let start = Instant::now();
        f();
        self.nanos[effect].fetch_add(start.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    fn row(&self, row: usize, out: &mut [f32]) {
        let s = &self.shape;
        let (h, w) = (s.h as i64, s.w as i64);
        let (kh, kw, c) = (s.kh as i64, s.kw as i64, s.c as usize);
        let (iy, ix) = ((row as i64) / w, (row as i64) % w);
        let mi = &self.roots[self.map[row] as usize];
        // each offset's exit pixel, or None past the sample's edge
        let exit = |o: usize| {
            let (dy, dx) = (o as i64 / kw, o as i64 % kw);
            let (y, x) = (iy + dy - kh / 2, ix + dx - kw / 2);
            ((0..h).contains(&y) && (0..w).contains(&x)).then(|| (y * w + x) as usize)
        };
        self.timed(0, || {
            for (o, px) in out.chunks_exact_mut(c).enumerate() {
                match exit(o) {
                    Some(p) => {
                        let mo = &self.roots[self.map[p] as usize];
                        for ch in 0..c {
                            px[ch] = (mi[o * c + ch] * mo[o * c + ch]) as f32;
                        }
                    }
                    None => px.fill(0.0),
                }
            }
        });
        if let Some(veins) = &self.veins {
            self.timed(1, || {
                for (o, px) in out.chunks_exact_mut(c).enumerate() {
                    if let Some(p) = exit(o) {
                        let t = veins.transmission(row, p);
                        px.iter_mut().for_each(|v| *v = (*v as f64 * t) as f32);
                    }
                }
            });
        }
        if let Some(noise) = &self.noise {
            self.timed(2, || {
                // one generator per row: the same values whatever the threads
                let mut state = mix(noise.seed ^ mix(row as u64));
                let mut gauss = move || {
                    state = mix(state);
                    let u1 = ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
                    state = mix(state);
                    let u2 = (state >> 11) as f64 / (1u64 << 53) as f64;
                    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
                };
                for v in out.iter_mut() {
                    let x = *v as f64;
                    let sd = (x.max(0.0) / noise.photons + noise.read * noise.read).sqrt();
                    *v = (x + sd * gauss()) as f32;
                }
            });
        }
    }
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
        out.par_chunks_mut(len)
            .enumerate()
            .for_each(|(i, row)| self.row(first + i, row));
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
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    Ok((Scene::parse(path, &text)?, scene.to_string()))
}
