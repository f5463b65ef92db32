//! The exit terms' basis before the fitting pass (issue 34): the rows
//! around the sample's exit points fitted by the fitting pass's own row
//! code, unquantized, from the solver's factors; their error vectors, v,
//! and the gain that v predicts.
//!
//! Chosen this early, the basis tells the first fitting round what share
//! of the quantization budget the Tucker terms may take: the exit terms'
//! gain (the error they leave over the Tucker terms' error) is, for the
//! sample's exit points, exactly 1 - ||A V||^2 / ||A||^2 (A the points'
//! error vectors, V orthonormal: each point's least-squares u removes its
//! projection onto V). No exit term reaches an offset whose exit point is
//! off the grid, so the gain of the whole is that share of the error,
//! measured on an evenly spread sample of rows, plus the rest times the
//! patches' gain (on the veined benchmark dataset the patches alone said
//! under 0.05, the file measured 0.22). A first round that guessed the
//! gain (0.5) missed
//! the budget on the veined benchmark dataset (gain 0.22) and paid a
//! second fitting round, basis and projection. The sample reads the same
//! rows as the basis did after the fit, so the basis costs no more than
//! before; the factors decide it, so a resumed run chooses the same one.

use faer::MatRef;
use rayon::prelude::*;

use super::basis::{Sample, basis};
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::pipeline::CompressOptions;
use crate::pipeline::fit_pass::RowWork;
use crate::preprocess::Aligner;
use crate::solve::Factors;

/// The basis a compression's exit terms use, and what it predicts.
#[derive(Clone, Debug)]
pub struct EarlyBasis {
    /// v, kc x S row-major (offset-channel i's S values at i·S).
    pub v: Vec<f64>,
    /// The sample's error with exit terms over its error without them.
    pub gain: f64,
    /// The same with only the first s + 1 of v's columns, for every s
    /// (v's columns are orthonormal, so each adds its own captured
    /// energy; the last is `gain`, up to the order of its sums).
    pub gains: Vec<f64>,
    /// Exit points in the sample.
    pub sample_points: usize,
}

/// The basis of `opts.exit_terms` exit terms for the Tucker model that
/// `factors` and the fitting pass make of `source`; None without exit
/// terms. A budget that cannot hold the sample beside the model being
/// built is refused, as the exit stage refuses it.
pub fn early_basis(
    source: &dyn RowSource,
    factors: &Factors,
    opts: &CompressOptions,
) -> Result<Option<EarlyBasis>> {
    let shape = source.shape();
    let (k, c, kc) = (
        shape.offsets(),
        shape.channels(),
        shape.offsets() * shape.channels(),
    );
    let terms = opts.exit_terms.min(kc);
    if terms == 0 {
        return Ok(None);
    }
    let patches = Sample::patches(&shape);
    let points: usize = patches.iter().map(|p| p.2 * p.3).sum();
    let needed = opts.model_bytes(&shape) + (points * kc * 8) as u64 + crate::budget::BASELINE;
    if opts.mem_budget < needed {
        return Err(Error::Budget {
            budget: opts.mem_budget,
            needed,
            what: format!(
                "the model and the exit terms' basis sample ({points} exit points of {kc} values)"
            ),
        });
    }
    let work = RowWork::new(factors, k);
    let aligner = Aligner::new(&shape, opts.shift);
    let pass = crate::pipeline::fit_rows::FitPass {
        keep_recon: true,
        ..work.pass(factors, aligner, (k, c, factors.terms), opts)
    };
    let len = shape.row_len();
    let sample = Sample::from_rows(source, &patches, &|first, raw, recon| {
        // the block's rows in pieces, fitted in parallel (each row's fit
        // is its own: the same for any split)
        let rows = raw.len() / len;
        let pieces: Vec<(usize, usize)> = (0..rows)
            .step_by(PIECE)
            .map(|r| (r, (r + PIECE).min(rows)))
            .collect();
        let fitted: Result<Vec<Vec<f32>>> = pieces
            .par_iter()
            .map(|&(a, b)| {
                let at: Vec<usize> = (first + a..first + b).collect();
                Ok(pass.fit_raw(source, &at, &raw[a * len..b * len])?.recon)
            })
            .collect();
        for ((a, b), rows) in pieces.iter().zip(fitted?) {
            recon[a * len..b * len].copy_from_slice(&rows);
        }
        Ok(())
    })?;
    let v = basis(&sample.vectors, terms)?;
    let total = sample.vectors.squared_norm_l2();
    let av = super::basis::times(&sample.vectors, MatRef::from_row_major_slice(&v, kc, terms));
    let off = off_grid_share(source, &pass)?;
    let gain_of = |captured: f64| {
        let on_grid_gain = if total > 0.0 {
            (1.0 - captured / total).clamp(0.0, 1.0)
        } else {
            1.0
        };
        off + (1.0 - off) * on_grid_gain
    };
    let mut captured = 0.0;
    let gains: Vec<f64> = (0..terms)
        .map(|s| {
            captured += av.col(s).squared_norm_l2();
            gain_of(captured)
        })
        .collect();
    Ok(Some(EarlyBasis {
        v,
        gain: gain_of(av.squared_norm_l2()),
        gains,
        sample_points: sample.vectors.nrows(),
    }))
}

/// Rows of a light row fitted together.
const PIECE: usize = 16;

/// Rows the off-grid share is measured on at most.
const SPREAD_ROWS: usize = 2048;

/// The share of the Tucker model's squared error (as `pass` fits rows)
/// at offsets whose exit point lies off the grid, on an evenly spread
/// sample of rows.
fn off_grid_share(
    source: &dyn RowSource,
    pass: &crate::pipeline::fit_rows::FitPass<'_>,
) -> Result<f64> {
    let shape = source.shape();
    let (h, w) = (shape.h as i64, shape.w as i64);
    let (kh, kw, c) = (shape.kh as i64, shape.kw as i64, shape.channels());
    let len = shape.row_len();
    let rows = crate::pipeline::quantize::spread_rows(shape.rows(), SPREAD_ROWS);
    let sums: Result<Vec<(f64, f64)>> = rows
        .par_chunks(PIECE)
        .map(|piece| {
            let (raw, fitted) = pass.fit_read(source, piece)?;
            let recon = fitted.recon;
            let (mut off, mut on) = (0.0f64, 0.0f64);
            for (i, &row) in piece.iter().enumerate() {
                let (iy, ix) = ((row / w as usize) as i64, (row % w as usize) as i64);
                for dy in 0..kh {
                    for dx in 0..kw {
                        let (oy, ox) = (iy + dy - kh / 2, ix + dx - kw / 2);
                        let d = (dy * kw + dx) as usize;
                        let at = i * len + d * c;
                        let e: f64 = (0..c)
                            .map(|ch| (raw[at + ch] as f64 - recon[at + ch] as f64).powi(2))
                            .sum();
                        if (0..h).contains(&oy) && (0..w).contains(&ox) {
                            on += e;
                        } else {
                            off += e;
                        }
                    }
                }
            }
            Ok((off, on))
        })
        .collect();
    let (off, on) = sums?
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    Ok(if off + on > 0.0 {
        off / (off + on)
    } else {
        0.0
    })
}
