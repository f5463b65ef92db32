//! What a sweep shows: its Pareto fronts, `sweep.csv`, and the charts.

use std::time::Instant;

use super::sweep::{Sweep, SweepPoint};
use crate::checkpoint::journal::Journal;
use crate::dataset::RowSource;
use crate::error::{Error, Result};
use crate::model::{Model, Representation};
use crate::plot::{Chart, Series, Unit};
use crate::progress::Progress;
use crate::render::image::FloatImage;
use crate::render::measure::Reference;

/// For each (cost, error) point: whether no other point is at least as good
/// in both and better in one (the Pareto front of error against cost).
pub fn pareto(points: &[(f64, f64)]) -> Vec<bool> {
    points
        .iter()
        .map(|&(c, e)| {
            !points
                .iter()
                .any(|&(c2, e2)| c2 <= c && e2 <= e && (c2 < c || e2 < e))
        })
        .collect()
}

/// A swept point with its place on the two fronts.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RankedPoint {
    #[serde(flatten)]
    pub point: SweepPoint,
    /// On the front of RMSE against file bytes.
    pub pareto_bytes: bool,
    /// On the front of RMSE against compression seconds.
    pub pareto_seconds: bool,
}

impl RankedPoint {
    /// The fronts the point is on, as a table says it: "bytes, seconds",
    /// "bytes", "seconds" or "".
    pub fn fronts(&self) -> &'static str {
        match (self.pareto_bytes, self.pareto_seconds) {
            (true, true) => "bytes, seconds",
            (true, false) => "bytes",
            (false, true) => "seconds",
            _ => "",
        }
    }
}

/// The points with their fronts.
pub fn rank(points: Vec<SweepPoint>) -> Vec<RankedPoint> {
    let by_bytes = pareto(
        &points
            .iter()
            .map(|p| (p.bytes as f64, p.rmse))
            .collect::<Vec<_>>(),
    );
    let by_seconds = pareto(
        &points
            .iter()
            .map(|p| (p.compress_seconds, p.rmse))
            .collect::<Vec<_>>(),
    );
    points
        .into_iter()
        .zip(by_bytes.into_iter().zip(by_seconds))
        .map(|(point, (pareto_bytes, pareto_seconds))| RankedPoint {
            point,
            pareto_bytes,
            pareto_seconds,
        })
        .collect()
}

/// The columns of `sweep.csv`, in order.
pub const CSV_COLUMNS: &str = "T,P,rmse,psnr,relative_rmse,max_abs_err,bytes,compression_ratio,\
compress_seconds,decode_seconds,pareto_bytes,pareto_seconds,spot_psnr";

/// `sweep.csv`: a header row, then one row per point (numbers in full
/// precision, so that the file round-trips).
pub fn csv(points: &[RankedPoint]) -> String {
    let mut out = String::from(CSV_COLUMNS);
    out.push('\n');
    for r in points {
        let p = &r.point;
        out.push_str(&format!(
            "{},{},{:e},{},{:e},{:e},{},{},{},{},{},{},{}\n",
            p.terms,
            p.degree,
            p.rmse,
            p.psnr,
            p.relative_rmse,
            p.max_abs_err,
            p.bytes,
            p.compression_ratio,
            p.compress_seconds,
            p.decode_seconds,
            r.pareto_bytes as u8,
            r.pareto_seconds as u8,
            p.spot_psnr.map_or(String::new(), |v| v.to_string())
        ));
    }
    out
}

/// Distinct values of `key`, sorted.
fn distinct(points: &[RankedPoint], key: impl Fn(&SweepPoint) -> usize) -> Vec<usize> {
    let mut v: Vec<usize> = points.iter().map(|r| key(&r.point)).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// One series per value of `group`, x and y from the point, in x order.
fn grouped(
    points: &[RankedPoint],
    group: impl Fn(&SweepPoint) -> usize,
    name: &str,
    xy: impl Fn(&SweepPoint) -> (f64, f64),
) -> Vec<Series> {
    distinct(points, &group)
        .into_iter()
        .map(|g| {
            let mut pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|r| group(&r.point) == g)
                .map(|r| xy(&r.point))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            Series {
                name: format!("{name} = {g}"),
                points: pts,
                ..Default::default()
            }
        })
        .collect()
}

/// Every point in grey, and the front through them, each front point
/// labelled with its (T, P).
fn front(
    points: &[RankedPoint],
    on: impl Fn(&RankedPoint) -> bool,
    x: impl Fn(&SweepPoint) -> f64,
) -> Vec<Series> {
    let all = Series {
        name: "all (T, P)".into(),
        points: points.iter().map(|r| (x(&r.point), r.point.rmse)).collect(),
        scatter: true,
        ..Default::default()
    };
    let mut best: Vec<&RankedPoint> = points.iter().filter(|r| on(r)).collect();
    best.sort_by(|a, b| x(&a.point).total_cmp(&x(&b.point)));
    let front = Series {
        name: "Pareto front".into(),
        points: best.iter().map(|r| (x(&r.point), r.point.rmse)).collect(),
        labels: best
            .iter()
            .map(|r| format!("  T={} P={}", r.point.terms, r.point.degree))
            .collect(),
        scatter: false,
    };
    vec![all, front]
}

/// The sweep's charts, by file stem: RMSE against T (per P), compression
/// ratio against T (per P), RMSE against P (per T), and the Pareto fronts
/// of RMSE against bytes and against compression seconds.
/// With `quantized` points (quantized candidates of the front), their
/// front is a third series of the bytes chart.
pub fn charts(
    points: &[RankedPoint],
    quantized: &[RankedPoint],
    title: &str,
) -> Vec<(&'static str, Chart)> {
    let mut by_bytes = front(points, |r| r.pareto_bytes, |p| p.bytes as f64);
    if !quantized.is_empty() {
        let mut q = front(quantized, |r| r.pareto_bytes, |p| p.bytes as f64).remove(1);
        q.name = "Pareto front, quantized".into();
        by_bytes.push(q);
    }
    let t = |p: &SweepPoint| p.terms;
    let pdeg = |p: &SweepPoint| p.degree;
    vec![
        (
            "rmse_vs_T",
            Chart {
                title: format!("{title}: RMSE against T"),
                x_label: "T (terms)".into(),
                y_label: "RMSE".into(),
                log_x: true,
                log_y: true,
                x_unit: Unit::Plain,
                series: grouped(points, pdeg, "P", |p| (p.terms as f64, p.rmse)),
            },
        ),
        (
            "ratio_vs_T",
            Chart {
                title: format!("{title}: compression ratio against T"),
                x_label: "T (terms)".into(),
                y_label: "compression ratio (float32 data / file)".into(),
                log_x: true,
                log_y: true,
                x_unit: Unit::Plain,
                series: grouped(points, pdeg, "P", |p| (p.terms as f64, p.compression_ratio)),
            },
        ),
        (
            "rmse_vs_P",
            Chart {
                title: format!("{title}: RMSE against P"),
                x_label: "P (polynomial degree)".into(),
                y_label: "RMSE".into(),
                log_x: false,
                log_y: true,
                x_unit: Unit::Plain,
                series: grouped(points, t, "T", |p| (p.degree as f64, p.rmse)),
            },
        ),
        (
            "pareto_bytes",
            Chart {
                title: format!("{title}: RMSE against file size"),
                x_label: "file size".into(),
                y_label: "RMSE".into(),
                log_x: true,
                log_y: true,
                x_unit: Unit::Bytes,
                series: by_bytes,
            },
        ),
        (
            "pareto_seconds",
            Chart {
                title: format!("{title}: RMSE against compression time (modelled)"),
                x_label: "compress seconds (modelled from the sweep's pass)".into(),
                y_label: "RMSE".into(),
                log_x: true,
                log_y: true,
                x_unit: Unit::Plain,
                series: front(points, |r| r.pareto_seconds, |p| p.compress_seconds),
            },
        ),
    ]
}

/// A sweep's quantized front: its points ranked, and each one's render
/// (the f32 candidate's index, the image).
#[derive(Default)]
pub struct QuantizedFront {
    pub points: Vec<RankedPoint>,
    pub renders: Vec<(usize, FloatImage)>,
}

/// The quantized files of a sweep's size front: each f32 candidate on it
/// (`points[i].pareto_bytes`) quantized within `budget` (one fitting pass
/// each, which measures it), ranked, with its render under `reference`'s
/// scene. `keep` sees each quantized model (to
/// save it). A point's compress time is its candidate's modelled one plus
/// its quantized fitting pass as measured. Each fit is a step of
/// `journal` (read back on resume).
#[allow(clippy::too_many_arguments)]
pub fn quantized_front(
    sw: &Sweep,
    points: &[RankedPoint],
    data: &dyn RowSource,
    (mem_budget, budget): (u64, f64),
    reference: &Reference,
    progress: &dyn Progress,
    journal: &Journal,
    keep: &mut dyn FnMut(usize, &Model) -> Result<()>,
) -> Result<QuantizedFront> {
    let front: Vec<usize> = (0..sw.len()).filter(|&i| points[i].pareto_bytes).collect();
    let mut q = Vec::with_capacity(front.len());
    let mut renders = Vec::with_capacity(front.len());
    for &i in &front {
        let start = Instant::now();
        let (t, p) = sw.params(i);
        let key = format!("T = {t}, P = {p} quantized within {budget}");
        let (model, _) = super::replay::tucker(journal, &key, sw.original_bytes, || {
            Ok((sw.quantized(i, data, mem_budget, budget, progress)?, 1))
        })?;
        let bytes = model.encoded_len().map_err(|e| Error::io(sw.spill(), e))?;
        keep(i, &model)?;
        let fit = &model.header.fit;
        let f32_point = &points[i].point;
        let (error, image) = reference.render(&model)?;
        q.push(SweepPoint {
            rmse: fit.rmse,
            psnr: fit.psnr,
            relative_rmse: fit.relative_rmse,
            max_abs_err: fit.max_abs_err,
            bytes,
            compression_ratio: sw.original_bytes as f64 / bytes.max(1) as f64,
            compress_seconds: f32_point.compress_seconds + start.elapsed().as_secs_f64(),
            spot_psnr: Some(error.psnr),
            ..f32_point.clone()
        });
        renders.push((i, image));
    }
    Ok(QuantizedFront {
        points: rank(q),
        renders,
    })
}

/// A sweep's table in a results page: every candidate, the numbers of
/// sweep.json.
pub fn html_table(page: &mut crate::report::Page, id: &str, points: &[RankedPoint]) {
    let header = [
        "T",
        "P",
        "bytes",
        "ratio",
        "RMSE",
        "PSNR dB",
        "spot dB",
        "compress s (modelled)",
        "decode s (modelled)",
        "front",
    ];
    let rows: Vec<Vec<String>> = points
        .iter()
        .map(|r| {
            let p = &r.point;
            vec![
                p.terms.to_string(),
                p.degree.to_string(),
                p.bytes.to_string(),
                format!("{:.1}", p.compression_ratio),
                format!("{:.4e}", p.rmse),
                format!("{:.2}", p.psnr),
                p.spot_psnr.map_or("-".into(), |v| format!("{v:.2}")),
                format!("{:.3}", p.compress_seconds),
                format!("{:.3}", p.decode_seconds),
                r.fronts().into(),
            ]
        })
        .collect();
    page.table(id, &header, &rows);
}

/// Which of a sweep's points to render: the bytes front's smallest, middle
/// and largest file (fewer when the front is shorter), by index.
pub fn front_to_render(points: &[RankedPoint]) -> Vec<usize> {
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].pareto_bytes)
        .collect();
    front.sort_by_key(|&i| points[i].point.bytes);
    let mut picked: Vec<usize> = match front.len() {
        0 => vec![],
        n => vec![front[0], front[n / 2], front[n - 1]],
    };
    picked.dedup();
    picked
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_keeps_exactly_the_undominated() {
        let pts = [
            (1.0, 5.0),
            (2.0, 3.0),
            (2.0, 4.0),
            (3.0, 3.0),
            (4.0, 1.0),
            (1.0, 5.0),
        ];
        // (2,4) is dominated by (2,3); (3,3) by (2,3); duplicates both stay
        assert_eq!(pareto(&pts), vec![true, true, false, false, true, true]);
    }
}
