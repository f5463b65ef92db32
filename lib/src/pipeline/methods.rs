//! Every method fitted at every parameter given, each file measured as a
//! point: its bytes, its error, its spot render against the data's, and
//! what it costs to compress, decode and take the albedo of (what
//! `compare-methods` tabulates and [`super::compare`] matches).

use serde_json::json;

use super::compare::{self, MethodPoint};
use super::nmf_fit::{self, NmfOptions};
use super::{CompressOptions, compress};
use crate::dataset::{RowSource, Shape};
use crate::error::{Error, Result};
use crate::model::{Method, Representation};
use crate::progress::Progress;
use crate::render::image::FloatImage;
use crate::render::measure;

/// The method name of tucker's quantized files.
pub const QUANTIZED: &str = "tucker-quantized";

/// What to fit: each method of `methods` (tucker at every T of `terms`
/// with every P of `degrees`, quantized too where `quantize` gives a
/// budget; peers and nmf at every rank of `ranks`), with a baseline's
/// other options from `nmf`, timing decode and albedo `repeats` times.
#[derive(Clone, Debug)]
pub struct MethodGrid {
    pub methods: Vec<Method>,
    pub terms: Vec<usize>,
    pub degrees: Vec<usize>,
    pub ranks: Vec<usize>,
    pub quantize: Option<f64>,
    pub nmf: NmfOptions,
    pub mem_budget: u64,
    pub repeats: usize,
}

impl MethodGrid {
    /// The methods' names as the points and tables give them (tucker's
    /// quantized files, where asked, right after tucker).
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.methods.iter().map(|m| m.name().to_string()).collect();
        if let Some(i) = names.iter().position(|n| n == "tucker")
            && self.quantize.is_some()
        {
            names.insert(i + 1, QUANTIZED.to_string());
        }
        names
    }
}

/// Every method's fits at every parameter, each measured as a point, with
/// its render under `reference`'s scene.
pub fn fit_points(
    data: &dyn RowSource,
    grid: &MethodGrid,
    reference: &measure::Reference,
    progress: &dyn Progress,
) -> Result<(Vec<MethodPoint>, Vec<FloatImage>)> {
    let mut points = Vec::new();
    for &m in &grid.methods {
        match m {
            Method::Tucker => {
                for &t in &grid.terms {
                    for &p in &grid.degrees {
                        let opts = CompressOptions {
                            terms: t,
                            degree: p,
                            mem_budget: grid.mem_budget,
                            ..CompressOptions::default()
                        };
                        let quantized = grid.quantize.map(|b| CompressOptions {
                            quantize: Some(b),
                            ..opts.clone()
                        });
                        for (name, opts) in [("tucker", Some(opts)), (QUANTIZED, quantized)] {
                            let Some(opts) = opts else { continue };
                            let (model, stats) = compress(data, &opts, progress)?;
                            points.push(point(
                                &model,
                                (name, json!({"T": t, "P": p}), format!("T={t} P={p}")),
                                (stats.seconds, stats.passes),
                                grid.repeats,
                                reference,
                            )?);
                        }
                    }
                }
            }
            Method::Peers | Method::Nmf => {
                for &k in &grid.ranks {
                    let opts = NmfOptions {
                        method: if m == Method::Peers {
                            nmf_fit::Baseline::Peers
                        } else {
                            nmf_fit::Baseline::Nmf
                        },
                        rank: k,
                        ..grid.nmf.clone()
                    };
                    let (model, stats) = nmf_fit::fit(data, &opts, progress)?;
                    let exponent = model.header.nmf.as_ref().map(|n| n.weight_exponent);
                    let params = json!({"K": k, "weight_exponent": exponent,
                                        "iterations": stats.iterations, "converged": stats.converged});
                    points.push(point(
                        &model,
                        (m.name(), params, format!("K={k}")),
                        (stats.seconds, stats.passes),
                        grid.repeats,
                        reference,
                    )?);
                }
            }
        }
    }
    Ok(points.into_iter().unzip())
}

/// Bytes, error, render error and times of one model of (method, params,
/// label), compressed in (seconds, passes).
fn point<M: Representation>(
    model: &M,
    (method, params, label): (&str, serde_json::Value, String),
    (compress_seconds, passes): (f64, usize),
    repeats: usize,
    reference: &measure::Reference,
) -> Result<(MethodPoint, FloatImage)> {
    let fit = &model.header().fit;
    let (error, image) = reference.render(model)?;
    let point = MethodPoint {
        method: method.into(),
        params,
        label,
        bytes: model
            .encoded_len()
            .map_err(|e| Error::Plot(e.to_string()))?,
        rmse: fit.rmse,
        psnr: fit.psnr,
        relative_rmse: fit.relative_rmse,
        spot_psnr: error.psnr,
        compress_seconds,
        decode_seconds: compare::decode_seconds(model, repeats),
        albedo_seconds: compare::albedo_seconds(model, repeats),
        passes,
    };
    Ok((point, image))
}

/// The point each method is seen at, at about equal bytes: its most
/// accurate of at most the middle of `sizes` (its smallest when none is
/// that small), in the order of `methods`.
pub fn at_matched_size(points: &[MethodPoint], methods: &[String], sizes: &[f64]) -> Vec<usize> {
    let middle = sizes.get(sizes.len() / 2).copied().unwrap_or(f64::INFINITY);
    let mut shown = Vec::new();
    for m in methods {
        let mine: Vec<usize> = (0..points.len())
            .filter(|&i| &points[i].method == m)
            .collect();
        let within = mine
            .iter()
            .copied()
            .filter(|&i| points[i].bytes as f64 <= middle)
            .min_by(|&i, &j| points[i].rmse.total_cmp(&points[j].rmse));
        if let Some(i) = within.or_else(|| mine.iter().copied().min_by_key(|&i| points[i].bytes)) {
            shown.push(i);
        }
    }
    shown
}

/// The markdown table of every point, under a heading naming the dataset.
pub fn points_table(title: &str, shape: Shape, points: &[MethodPoint]) -> String {
    let mut tables = format!(
        "## {title}: {} ({} MB as float32)\n\n",
        shape,
        shape.f32_bytes() / 1_000_000
    );
    tables.push_str(
        "| method | params | bytes | RMSE | PSNR dB | spot dB | compress s | decode s | albedo s | passes |\n",
    );
    tables.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for p in points {
        tables.push_str(&format!(
            "| {} | {} | {} | {:.3e} | {:.2} | {:.2} | {:.3} | {:.4} | {:.4} | {} |\n",
            p.method,
            p.label,
            p.bytes,
            p.rmse,
            p.psnr,
            p.spot_psnr,
            p.compress_seconds,
            p.decode_seconds,
            p.albedo_seconds,
            p.passes
        ));
    }
    tables
}
