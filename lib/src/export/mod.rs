//! What a renderer that cannot evaluate a non-local Rd(xi, xo) can use:
//! per-point parameters of a standard diffusion profile, fitted to every
//! light point's row ([`profile`]), as maps over the light grid, and scenes
//! for pbrt-v4, Mitsuba 3 and Blender Cycles that use them ([`scenes`]).
//!
//! Each point and channel gets the dipole (the simulator's profile) nearest
//! its row: the total diffuse reflectance that dipole gives over the whole
//! plane (`reflectance`, what renderers call the subsurface colour), its
//! mean free path 1/σt' and reduced albedo, and the relative error of the
//! fit — what a per-point homogeneous profile cannot represent (veins and
//! borders show there).

mod files;
pub mod profile;
pub mod scenes;

pub use files::{Scenes, names, write};

use rayon::prelude::*;

use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use crate::progress::Progress;

/// The fitted parameters of every point and channel, each H × W × C
/// (channels interleaved, rows in order).
#[derive(Clone, Debug)]
pub struct Maps {
    pub height: usize,
    pub width: usize,
    pub channels: usize,
    /// Total diffuse reflectance of the fitted profile.
    pub reflectance: Vec<f32>,
    /// Mean free path 1/σt', in pixels.
    pub mfp: Vec<f32>,
    /// Diffusion length 1/σtr, in pixels.
    pub diffusion_length: Vec<f32>,
    /// Reduced (single-scattering) albedo σs'/σt'.
    pub albedo: Vec<f32>,
    /// ‖fit − row‖ / ‖row‖ over the window.
    pub fit_error: Vec<f32>,
}

/// Rows fitted per block (each fit is independent; blocks keep the reads
/// large and the memory small).
const BLOCK_ROWS: usize = 256;

/// Bytes [`fit_maps`] keeps resident for `shape`: every point's fit, the
/// five maps made from them, and a block of rows.
pub fn resident_bytes(shape: &Shape) -> u64 {
    let entries = shape.h * shape.w * shape.c;
    let fits = entries * std::mem::size_of::<profile::Fit>() as u64;
    let maps = entries * 5 * 4;
    fits + maps + (BLOCK_ROWS * shape.row_len()) as u64 * 4
}

/// Refuses a fit of `shape` whose [`resident_bytes`], with `held` bytes
/// already resident (a model being read), would not fit `mem_budget`.
pub fn check_budget(shape: &Shape, held: u64, mem_budget: u64) -> Result<()> {
    let needed = held + resident_bytes(shape);
    if needed > mem_budget {
        return Err(Error::Budget {
            budget: mem_budget,
            needed,
            what: "the per-point fits and maps of the export".into(),
        });
    }
    Ok(())
}

/// Fits every row of `source`, its values multiplied by `scale` (what one
/// unit is as a fraction of the light's power per pixel), for material of
/// index `eta`, within `mem_budget` bytes with `held` already resident.
pub fn fit_maps(
    source: &dyn RowSource,
    eta: f64,
    scale: f64,
    (held, mem_budget): (u64, u64),
    progress: &dyn Progress,
) -> Result<Maps> {
    let shape = source.shape();
    check_budget(&shape, held, mem_budget)?;
    let (h, w, kh, kw, c) = (
        shape.h as usize,
        shape.w as usize,
        shape.kh as usize,
        shape.kw as usize,
        shape.c as usize,
    );
    let window = profile::Window::new(kh, kw, eta);
    let n = h * w;
    let len = shape.row_len();
    let mut fits = vec![profile::Fit::default(); n * c];
    progress.stage("fitting profiles");
    progress.start(n as u64, 0);
    let mut buf = vec![0f32; BLOCK_ROWS * len];
    for first in (0..n).step_by(BLOCK_ROWS) {
        let rows = BLOCK_ROWS.min(n - first);
        source.read_rows(first, &mut buf[..rows * len])?;
        fits[first * c..(first + rows) * c]
            .par_chunks_mut(c)
            .enumerate()
            .for_each(|(i, out)| {
                let (iy, ix) = shape.row_coords(first + i);
                let (iy, ix) = (iy as i64, ix as i64);
                let valid: Vec<bool> = (0..kh * kw)
                    .map(|d| {
                        let oy = iy + (d / kw) as i64 - (kh / 2) as i64;
                        let ox = ix + (d % kw) as i64 - (kw / 2) as i64;
                        (0..h as i64).contains(&oy) && (0..w as i64).contains(&ox)
                    })
                    .collect();
                let row = &buf[i * len..(i + 1) * len];
                for (ch, fit) in out.iter_mut().enumerate() {
                    // a profile is never negative: a negative value (noise
                    // in a capture, a quantized model's rounding in the
                    // dim tails) says no light, and would pull the fit
                    // towards a flat profile
                    let values: Vec<f64> = (0..kh * kw)
                        .map(|d| (row[d * c + ch] as f64 * scale).max(0.0))
                        .collect();
                    *fit = window.fit(&values, &valid);
                }
            });
        progress.advance(rows as u64);
    }
    let map = |f: &dyn Fn(&profile::Fit) -> f64| fits.iter().map(|x| f(x) as f32).collect();
    Ok(Maps {
        height: h,
        width: w,
        channels: c,
        reflectance: map(&|f| f.reflectance),
        mfp: map(&|f| f.mfp()),
        diffusion_length: map(&|f| f.diffusion_length()),
        albedo: map(&|f| f.albedo),
        fit_error: map(&|f| f.relative_error),
    })
}
