//! Comparing representations as the paper does: points of (bytes, RMSE,
//! times) per method, RMSE at matched size, size and times at matched RMSE,
//! and a chart of RMSE against bytes.
//!
//! Matching interpolates along each method's Pareto front (RMSE against
//! bytes) linearly in log-log coordinates, between the two front points that
//! bracket the size or RMSE asked for; outside a method's range there is no
//! value (never an extrapolation).

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use super::sweep_report::pareto;
use crate::model::Representation;
use crate::plot::{Chart, Series};

/// One model of one method (the keys of `compare-methods --json`).
#[derive(Clone, Debug, Serialize)]
pub struct MethodPoint {
    pub method: String,
    /// `{"T", "P"}` for tucker, `{"K", "weight_exponent"}` for peers and nmf.
    pub params: serde_json::Value,
    /// A short label, e.g. `T=8 P=2` or `K=4`.
    pub label: String,
    pub bytes: u64,
    pub rmse: f64,
    pub psnr: f64,
    pub relative_rmse: f64,
    /// PSNR (dB) of the model's render under the built-in `spot` scene
    /// against the data's (as `eval` reports it).
    pub spot_psnr: f64,
    pub compress_seconds: f64,
    /// Reconstructing every entry in memory (no writing).
    pub decode_seconds: f64,
    /// The albedo of every light point (the paper's Table 2 measures this).
    pub albedo_seconds: f64,
    pub passes: usize,
}

/// Median of `repeats` timings of `f`.
fn median_seconds(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Seconds to compute the model's albedo (median of `repeats`).
pub fn albedo_seconds<M: Representation>(model: &M, repeats: usize) -> f64 {
    median_seconds(repeats, || {
        std::hint::black_box(model.albedo());
    })
}

/// Seconds to reconstruct every row once, in parallel, into scratch
/// (median of `repeats`).
pub fn decode_seconds<M: Representation>(model: &M, repeats: usize) -> f64 {
    let s = model.shape();
    median_seconds(repeats, || {
        let total: f64 = (0..s.rows())
            .into_par_iter()
            .map_init(
                || (model.scratch(), vec![0.0f32; s.row_len()]),
                |(scratch, row), r| {
                    model.reconstruct_row(r, scratch, row);
                    row[0] as f64
                },
            )
            .sum();
        std::hint::black_box(total);
    })
}

/// Indices of `points` of `method` on its front of RMSE against bytes, by
/// increasing bytes.
fn front(points: &[MethodPoint], method: &str) -> Vec<usize> {
    let idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].method == method)
        .collect();
    let on = pareto(
        &idx.iter()
            .map(|&i| (points[i].bytes as f64, points[i].rmse))
            .collect::<Vec<_>>(),
    );
    let mut f: Vec<usize> = idx
        .into_iter()
        .zip(on)
        .filter(|(_, on)| *on)
        .map(|(i, _)| i)
        .collect();
    f.sort_by_key(|&i| points[i].bytes);
    f.dedup_by_key(|i| points[*i].bytes);
    f
}

/// Six values spread evenly (in log) over the range of `value` that the
/// first method's front shares with the others' (the union of theirs):
/// where each method's row of a matched table can have a value.
pub fn common_levels(
    points: &[MethodPoint],
    methods: &[String],
    value: impl Fn(&MethodPoint) -> f64,
) -> Vec<f64> {
    let range = |m: &String| {
        front(points, m)
            .iter()
            .map(|&i| value(&points[i]))
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)))
    };
    let (a0, b0) = range(&methods[0]);
    let (mut a1, mut b1) = (f64::INFINITY, 0.0f64);
    for m in &methods[1..] {
        let (a, b) = range(m);
        a1 = a1.min(a);
        b1 = b1.max(b);
    }
    if methods.len() == 1 {
        (a1, b1) = (a0, b0);
    }
    let (lo, hi) = (a0.max(a1), b0.min(b1));
    if !(lo > 0.0 && hi >= lo) {
        return Vec::new();
    }
    if hi == lo {
        return vec![lo];
    }
    // the ends exactly (exp(ln x) need not be x, and the ends are front points)
    let n = 6;
    (0..n)
        .map(|i| match i {
            0 => lo,
            _ if i == n - 1 => hi,
            _ => (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp(),
        })
        .collect()
}

/// Log-log interpolation of y at x along (x, y) pairs sorted by x; None
/// outside their range.
fn interpolate(pairs: &[(f64, f64)], x: f64) -> Option<f64> {
    let pos = |v: f64| v > 0.0 && v.is_finite();
    if !pos(x) {
        return None;
    }
    for w in pairs.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        let (lo, hi) = (x0.min(x1), x0.max(x1));
        if x >= lo && x <= hi && pos(x0) && pos(x1) && pos(y0) && pos(y1) {
            if x1 == x0 {
                return Some(y0);
            }
            let t = (x.ln() - x0.ln()) / (x1.ln() - x0.ln());
            return Some((y0.ln() + t * (y1.ln() - y0.ln())).exp());
        }
    }
    pairs.iter().find(|p| p.0 == x).map(|p| p.1)
}

/// One row of a matched table: the value asked for, and each method's
/// interpolated values (None outside its range).
#[derive(Clone, Debug, Serialize)]
pub struct MatchedRow {
    pub at: f64,
    pub methods: Vec<MatchedValue>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MatchedValue {
    pub method: String,
    pub rmse: Option<f64>,
    pub bytes: Option<f64>,
    pub compress_seconds: Option<f64>,
    pub albedo_seconds: Option<f64>,
}

/// RMSE of each method at each size of `sizes`.
pub fn at_sizes(points: &[MethodPoint], methods: &[String], sizes: &[f64]) -> Vec<MatchedRow> {
    sizes
        .iter()
        .map(|&b| MatchedRow {
            at: b,
            methods: methods
                .iter()
                .map(|m| {
                    let f = front(points, m);
                    let along = |y: &dyn Fn(&MethodPoint) -> f64| {
                        let pairs: Vec<(f64, f64)> = f
                            .iter()
                            .map(|&i| (points[i].bytes as f64, y(&points[i])))
                            .collect();
                        interpolate(&pairs, b)
                    };
                    MatchedValue {
                        method: m.clone(),
                        rmse: along(&|p| p.rmse),
                        bytes: Some(b),
                        compress_seconds: along(&|p| p.compress_seconds),
                        albedo_seconds: along(&|p| p.albedo_seconds),
                    }
                })
                .collect(),
        })
        .collect()
}

/// Size and times of each method at each RMSE of `levels`.
pub fn at_rmse(points: &[MethodPoint], methods: &[String], levels: &[f64]) -> Vec<MatchedRow> {
    levels
        .iter()
        .map(|&e| MatchedRow {
            at: e,
            methods: methods
                .iter()
                .map(|m| {
                    // along the front RMSE falls as bytes grow: interpolate
                    // in RMSE, reversed so that it increases
                    let mut f = front(points, m);
                    f.reverse();
                    let along = |y: &dyn Fn(&MethodPoint) -> f64| {
                        let pairs: Vec<(f64, f64)> =
                            f.iter().map(|&i| (points[i].rmse, y(&points[i]))).collect();
                        interpolate(&pairs, e)
                    };
                    MatchedValue {
                        method: m.clone(),
                        rmse: Some(e),
                        bytes: along(&|p| p.bytes as f64),
                        compress_seconds: along(&|p| p.compress_seconds),
                        albedo_seconds: along(&|p| p.albedo_seconds),
                    }
                })
                .collect(),
        })
        .collect()
}

fn cell(v: Option<f64>, fmt: impl Fn(f64) -> String) -> String {
    v.map(fmt).unwrap_or_else(|| "–".into())
}

/// A table of text cells: a title, a header row, rows.
#[derive(Clone, Debug)]
pub struct Table {
    pub title: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Said under the table when it has no rows.
    pub empty: &'static str,
}

impl Table {
    /// As Markdown, under a level-3 heading.
    pub fn markdown(&self) -> String {
        let mut out = format!("### {}\n\n|", self.title);
        for h in &self.header {
            out.push_str(&format!(" {h} |"));
        }
        out.push_str("\n|");
        out.push_str(&"---|".repeat(self.header.len()));
        out.push('\n');
        for row in &self.rows {
            out.push('|');
            for c in row {
                out.push_str(&format!(" {c} |"));
            }
            out.push('\n');
        }
        if self.rows.is_empty() {
            out.push_str(&format!("\n({})\n", self.empty));
        }
        out
    }

    /// As plain text for a terminal: the title, then columns padded to
    /// their widest cell, two spaces apart.
    pub fn aligned(&self) -> String {
        let width = |i: usize| {
            std::iter::once(&self.header)
                .chain(&self.rows)
                .filter_map(|r| r.get(i))
                .map(|c| c.chars().count())
                .max()
                .unwrap_or(0)
        };
        let widths: Vec<usize> = (0..self.header.len()).map(width).collect();
        let line = |r: &[String]| {
            let cells: Vec<String> = r
                .iter()
                .zip(&widths)
                .map(|(c, &w)| format!("{c:<w$}"))
                .collect();
            format!("{}\n", cells.join("  ").trim_end())
        };
        let mut out = format!("{}\n", self.title);
        out.push_str(&line(&self.header));
        for row in &self.rows {
            out.push_str(&line(row));
        }
        if self.rows.is_empty() {
            out.push_str(&format!("({})\n", self.empty));
        }
        out
    }
}

/// The two matched tables: RMSE at matched size (with each method's RMSE
/// relative to the first), and size and times at matched RMSE (with each
/// method's bytes relative to the first).
pub fn tables(sizes: &[MatchedRow], levels: &[MatchedRow], methods: &[String]) -> [Table; 2] {
    let first = &methods[0];
    let mut header = vec!["bytes".to_string()];
    header.extend(methods.iter().map(|m| format!("{m} RMSE")));
    header.extend(methods[1..].iter().map(|m| format!("{m} / {first}")));
    let rows = sizes
        .iter()
        .map(|row| {
            let mut r = vec![format!("{:.0}", row.at)];
            r.extend(
                row.methods
                    .iter()
                    .map(|v| cell(v.rmse, |x| format!("{x:.3e}"))),
            );
            let base = row.methods[0].rmse;
            r.extend(
                row.methods[1..]
                    .iter()
                    .map(|v| cell(base.zip(v.rmse).map(|(b, x)| x / b), |x| format!("{x:.2}"))),
            );
            r
        })
        .collect();
    let by_size = Table {
        title: "RMSE at matched size".into(),
        header,
        rows,
        empty: "the methods' fronts share no range of sizes",
    };
    let mut header = vec!["RMSE".to_string()];
    for m in methods {
        header.extend([
            format!("{m} bytes"),
            format!("{m} compress s"),
            format!("{m} albedo s"),
        ]);
    }
    header.extend(methods[1..].iter().map(|m| format!("{m} / {first} bytes")));
    let rows = levels
        .iter()
        .map(|row| {
            let mut r = vec![format!("{:.3e}", row.at)];
            for v in &row.methods {
                r.extend([
                    cell(v.bytes, |x| format!("{x:.0}")),
                    cell(v.compress_seconds, |x| format!("{x:.3}")),
                    cell(v.albedo_seconds, |x| format!("{x:.4}")),
                ]);
            }
            let base = row.methods[0].bytes;
            r.extend(
                row.methods[1..]
                    .iter()
                    .map(|v| cell(base.zip(v.bytes).map(|(b, x)| x / b), |x| format!("{x:.2}"))),
            );
            r
        })
        .collect();
    let by_rmse = Table {
        title: "Size and times at matched RMSE".into(),
        header,
        rows,
        empty: "the methods' fronts share no range of RMSE",
    };
    [by_size, by_rmse]
}

/// The two matched tables narrow enough for a terminal: one column per
/// method, RMSE at matched size and bytes at matched RMSE, each method
/// after the first with its ratio to the first in brackets (the times are
/// in [`tables`]).
pub fn narrow_tables(
    sizes: &[MatchedRow],
    levels: &[MatchedRow],
    methods: &[String],
) -> [Table; 2] {
    let first = &methods[0];
    let rows = |matched: &[MatchedRow],
                at: &dyn Fn(f64) -> String,
                value: &dyn Fn(&MatchedValue) -> Option<f64>,
                show: &dyn Fn(f64) -> String| {
        matched
            .iter()
            .map(|row| {
                let base = value(&row.methods[0]);
                let mut r = vec![at(row.at)];
                r.extend(
                    row.methods
                        .iter()
                        .enumerate()
                        .map(|(i, v)| match (value(v), base) {
                            (Some(x), Some(b)) if i > 0 => format!("{} ({:.2})", show(x), x / b),
                            (x, _) => cell(x, show),
                        }),
                );
                r
            })
            .collect::<Vec<_>>()
    };
    let header = |at: &str| {
        let mut h = vec![at.to_string()];
        h.extend(methods.iter().cloned());
        h
    };
    let bytes = |x: f64| crate::budget::human(x.round() as u64);
    let rmse = |x: f64| format!("{x:.3e}");
    [
        Table {
            title: format!("RMSE at matched size (in brackets: against {first})"),
            header: header("bytes"),
            rows: rows(sizes, &bytes, &|v| v.rmse, &rmse),
            empty: "the methods' fronts share no range of sizes",
        },
        Table {
            title: format!("Bytes at matched RMSE (in brackets: against {first})"),
            header: header("RMSE"),
            rows: rows(levels, &rmse, &|v| v.bytes, &bytes),
            empty: "the methods' fronts share no range of RMSE",
        },
    ]
}

/// Each method's points in a line: how many (and how many on its front),
/// its range of sizes, its lowest RMSE and its best spot render.
pub fn methods_table(points: &[MethodPoint], methods: &[String]) -> Table {
    let rows = methods
        .iter()
        .map(|m| {
            let mine: Vec<&MethodPoint> = points.iter().filter(|p| &p.method == m).collect();
            let bytes = |pick: fn(u64, u64) -> u64| {
                mine.iter()
                    .map(|p| p.bytes)
                    .reduce(pick)
                    .map(crate::budget::human)
            };
            let rmse = mine.iter().map(|p| p.rmse).reduce(f64::min);
            let spot = mine.iter().map(|p| p.spot_psnr).reduce(f64::max);
            vec![
                m.clone(),
                format!("{} ({} on the front)", mine.len(), front(points, m).len()),
                bytes(u64::min).unwrap_or_else(|| "–".into()),
                bytes(u64::max).unwrap_or_else(|| "–".into()),
                cell(rmse, |x| format!("{x:.3e}")),
                cell(spot, |x| format!("{x:.2}")),
            ]
        })
        .collect();
    Table {
        title: "Methods".into(),
        header: [
            "method",
            "points",
            "smallest",
            "largest",
            "lowest RMSE",
            "best spot dB",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        empty: "no method was fitted",
    }
}

/// The two tables of [`tables`] as Markdown.
pub fn markdown(sizes: &[MatchedRow], levels: &[MatchedRow], methods: &[String]) -> String {
    let [a, b] = tables(sizes, levels, methods);
    format!("{}\n{}", a.markdown(), b.markdown())
}

/// RMSE against bytes: each method's front, its points labelled.
pub fn chart(points: &[MethodPoint], methods: &[String], title: &str) -> Chart {
    Chart {
        title: format!("{title}: RMSE against file size"),
        x_label: "file size".into(),
        y_label: "RMSE".into(),
        log_x: true,
        log_y: true,
        x_unit: crate::plot::Unit::Bytes,
        series: methods
            .iter()
            .map(|m| Series {
                name: format!("{m} (front)"),
                points: front(points, m)
                    .iter()
                    .map(|&i| (points[i].bytes as f64, points[i].rmse))
                    .collect(),
                labels: front(points, m)
                    .iter()
                    .map(|&i| format!(" {}", points[i].label))
                    .collect(),
                ..Default::default()
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_log_log_and_never_extrapolates() {
        let pairs = [(10.0, 1.0), (1000.0, 0.01)];
        // halfway in log x is halfway in log y
        assert!((interpolate(&pairs, 100.0).unwrap() - 0.1).abs() < 1e-12);
        assert_eq!(interpolate(&pairs, 10.0), Some(1.0));
        assert_eq!(interpolate(&pairs, 5.0), None);
        assert_eq!(interpolate(&pairs, 2000.0), None);
    }
}
