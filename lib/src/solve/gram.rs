//! The two-pass solver (`--solver gram`): the Gram matrix of the aligned rows
//! in one pass, its eigendecomposition, then the coefficients f_j(xi) in the
//! fitting pass.
//!
//! G = sum_i a_i a_i^T (K x K, f64, lower triangle, tile by tile: see
//! `solve::tiles`). Its top T eigenpairs (lambda_j, h_j) give exactly the
//! truncated SVD of R'' that converged rank-1 deflation reaches:
//! g_j = sqrt(lambda_j) and g_j f_j(xi) = a_i . h_j, computed per row in the
//! fitting pass. Eigenvalues below (RANK_FLOOR ||R''||_F)^2 are the rank
//! floor of [`super::rank1`]: those terms are zero.

use faer::{Mat, Side};

use std::borrow::Cow;

use serde_json::json;

use super::tiles::{TileBuffer, add_transpose_product};
use super::{AlignedOperator, Factors, SolverReport, TermReport};
use crate::checkpoint::{Array, Checkpointer, Loaded, Record};
use crate::error::{Error, Result};
use crate::stream::Step;

/// Bytes the solver keeps resident for `offsets` columns: G and the
/// eigendecomposition's matrices and workspace.
pub fn resident_bytes(offsets: usize) -> u64 {
    (offsets as u64).pow(2) * 8 * 4 + (super::tiles::TILE_ROWS * offsets * 8) as u64
}

/// Runs the solver for `terms` terms, checkpointing through `ckpt`, from
/// the state `resume` if given (a record of stage `gram`).
pub fn solve(
    op: &AlignedOperator<'_>,
    terms: usize,
    ckpt: &Checkpointer,
    resume: Option<Loaded>,
) -> Result<Factors> {
    let k = op.cols();
    let (first_pass, start_row, mut gram, mut tile) = match resume {
        None => (op.passes(), 0, vec![0.0f64; k * k], TileBuffer::new(k)),
        Some(mut r) => {
            let first_pass = r.pass_no_later_than("first_pass", op.passes())?;
            let next = r.row("next_row", op.rows(), op.chunk_rows())?;
            let pending: usize = r.meta("pending_rows")?;
            if pending > super::tiles::TILE_ROWS || pending > next {
                return Err(r.invalid(format!("{pending} pending rows cannot fill a tile")));
            }
            let gram = r.f64s("gram", k * k)?;
            let tile = TileBuffer::resume(k, &r.f64s("tile", pending * k)?);
            (first_pass, next, gram, tile)
        }
    };
    op.progress().stage("gram pass");
    op.pass_from(
        start_row,
        // zero rows are already all zeros in `aligned`
        |chunk| Ok(chunk.aligned),
        |step| match step {
            Step::Chunk(aligned) => {
                tile.push(&aligned, &mut |t| {
                    add_transpose_product(&mut gram, k, t, t, true)
                });
                Ok(())
            }
            Step::BlockEnd { next_row } => ckpt.unit(op.counts(), || Record {
                stage: crate::checkpoint::Stage::Gram,
                meta: json!({
                    "first_pass": first_pass,
                    "next_row": next_row,
                    "pending_rows": tile.pending().len() / k,
                }),
                arrays: vec![
                    ("gram", Array::F64(Cow::Borrowed(&gram))),
                    ("tile", Array::F64(Cow::Borrowed(tile.pending()))),
                ],
            }),
        },
    )?;
    tile.finish(&mut |t| add_transpose_product(&mut gram, k, t, t, true));
    let g_mat = Mat::<f64>::from_fn(k, k, |i, j| {
        if i >= j {
            gram[j * k + i]
        } else {
            gram[i * k + j]
        }
    });
    drop(gram);
    let trace: f64 = (0..k).map(|i| g_mat[(i, i)]).sum();
    let frob = trace.max(0.0).sqrt();
    op.progress().stage("eigendecomposition");
    let eig = g_mat
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| Error::Numeric {
            stage: "gram eigendecomposition",
            detail: format!("{e:?}"),
        })?;
    let values = eig.S().column_vector();
    let vectors = eig.U();
    // eigenvalues ascend: term j is the (j+1)-th largest
    let sigmas: Vec<f64> = (0..k).rev().map(|i| values[i].max(0.0).sqrt()).collect();
    let report = SolverReport {
        name: "gram".into(),
        passes: op.passes() - first_pass,
        frobenius_norm: frob,
        ..Default::default()
    };
    Ok(Factors::from_singular_pairs(
        terms,
        op.rows(),
        k,
        &sigmas,
        |j, d| vectors[(d, k - 1 - j)],
        |_| TermReport {
            converged: true,
            ..Default::default()
        },
        report,
    ))
}
