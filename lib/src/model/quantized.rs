//! A model's sections in a quantized file (format version 2), for the
//! Tucker model and for `peers`/`nmf`: the codes of each section,
//! predicted on the light grid and zigzag-coded
//! ([`crate::quant::predict`]), and the values a reader computes from them
//! ([`crate::quant::dequant`]). docs/format.md states both byte by byte.

use std::path::Path;

use super::header::{Header, Method, Quantization};
use super::sections::Parts;
use crate::container::{ElemType, ReadSection, Section};
use crate::error::{Error, Result};
use crate::quant::predict::{self, Grid, Predictor};
use crate::quant::{CODE_LIMIT, Codes, NmfCodes, dequant};

/// The grid each coded section's codes lie on, by name. Tucker: per-row
/// sections on the H x W light grid, `h` on (T·KH) x KW (each term's
/// aligned window), `g` (f64 values, not codes) on none. peers/nmf: `w` on
/// (C·H) x W with K codes a cell (each channel's light grid), `h` on
/// (C·K·KH) x KW (each channel's and term's window), `scale` (f32 values)
/// on none.
fn grid(h: &Header, name: &str) -> Option<Grid> {
    let s = h.shape();
    let (rows, cols) = (s.h as usize, s.w as usize);
    let per_row = |elems| Some(Grid { rows, cols, elems });
    if h.method != Method::Tucker {
        let c = s.channels();
        return match name {
            "w" => Some(Grid {
                rows: c * rows,
                cols,
                elems: h.terms,
            }),
            "h" => Some(Grid {
                rows: c * h.terms * s.kh as usize,
                cols: s.kw as usize,
                elems: 1,
            }),
            _ => None,
        };
    }
    if let Some(values) = per_row_values(h, name) {
        return per_row(values);
    }
    match name {
        "h" => Some(Grid {
            rows: h.terms * s.kh as usize,
            cols: s.kw as usize,
            elems: 1,
        }),
        "exit_v" => Some(Grid {
            rows: h.exit_terms * s.kh as usize,
            cols: s.kw as usize,
            elems: s.channels(),
        }),
        _ => None,
    }
}

/// The values each row holds in Tucker section `name` of a file with
/// header `h`, where the section holds an entry per row (the one list of
/// them: the codes' grid and `codec::per_row_section` read it); None for
/// a section of the whole file.
pub(super) fn per_row_values(h: &Header, name: &str) -> Option<usize> {
    match name {
        "row_max" | "row_exp" => Some(1),
        "row_shift" => Some(2),
        "f" => Some(h.terms),
        "beta" => Some(h.shape().channels() * (h.degree + 1)),
        "exit_u" => Some(h.exit_terms),
        _ => None,
    }
}

/// The byte length section `name` must have in a version-2 file, for its
/// element type `elem`.
pub(super) fn expected_len(
    h: &Header,
    name: &str,
    elem: ElemType,
) -> std::result::Result<u64, String> {
    let tucker = h.method == Method::Tucker;
    let s = h.shape();
    match (name, grid(h, name)) {
        ("g", _) if tucker && elem == ElemType::F64 => Ok(h.terms as u64 * 8),
        ("g", _) if tucker => Err(format!("element type {elem:?}, expected F64")),
        ("scale", _) if !tucker && elem == ElemType::F32 => Ok(s.c * s.offsets() as u64 * 4),
        ("scale", _) if !tucker => Err(format!("element type {elem:?}, expected F32")),
        (_, Some(g)) if matches!(elem, ElemType::F32 | ElemType::F64) => Err(format!(
            "element type {elem:?}: a quantized section holds integers ({})",
            g.len()
        )),
        (_, Some(g)) => Ok(g.len() as u64 * elem.size() as u64),
        _ => Err("unknown section".into()),
    }
}

fn predictor_byte(p: Predictor) -> u8 {
    Predictor::ALL.iter().position(|&q| q == p).expect("listed") as u8
}

/// The sections of a quantized model, coded.
pub(super) fn sections<'a>(
    h: &Header,
    g: &'a [f64],
    codes: &'a Codes,
    shifts: &[[u32; 2]],
) -> Vec<Section<'a>> {
    let coded = |name: &'static str, values: Vec<i64>| {
        let (p, elem, bytes) = predict::encode(&values, grid(h, name).expect("a coded section"));
        Section {
            name,
            elem,
            filter: predictor_byte(p),
            precoded: false,
            raw: Box::new(move || bytes),
        }
    };
    let wide = |v: &[i32]| v.iter().map(|&q| q as i64).collect::<Vec<i64>>();
    vec![
        coded("row_max", codes.row_max.iter().map(|&q| q as i64).collect()),
        coded(
            "row_shift",
            shifts.iter().flatten().map(|&s| s as i64).collect(),
        ),
        coded("f", wide(&codes.f)),
        Section {
            name: "g",
            elem: ElemType::F64,
            filter: 0,
            precoded: false,
            raw: Box::new(move || g.iter().flat_map(|x| x.to_le_bytes()).collect()),
        },
        coded("h", wide(&codes.h)),
        coded(
            "beta",
            channel_differences(&codes.beta, h.shape().channels(), h.degree + 1),
        ),
    ]
    .into_iter()
    .chain(
        h.quantization
            .as_ref()
            .is_some_and(|q| q.refined_rows > 0)
            .then(|| coded("row_exp", codes.row_exp.iter().map(|&e| e as i64).collect())),
    )
    .chain(
        (h.exit_terms > 0)
            .then(|| {
                [
                    coded("exit_u", wide(&codes.exit_u)),
                    coded("exit_v", wide(&codes.exit_v)),
                ]
            })
            .into_iter()
            .flatten(),
    )
    .collect()
}

/// beta's codes with each channel after the first replaced by its
/// difference from the channel before (colours of a material move
/// together: measured, 8–11% fewer bytes of beta on the presets).
fn channel_differences(codes: &[i32], channels: usize, np: usize) -> Vec<i64> {
    let mut out: Vec<i64> = codes.iter().map(|&q| q as i64).collect();
    for row in out.chunks_exact_mut((channels * np).max(1)) {
        for c in (1..channels).rev() {
            for p in 0..np {
                row[c * np + p] -= row[(c - 1) * np + p];
            }
        }
    }
    out
}

/// The inverse of [`channel_differences`].
fn channel_sums(mut codes: Vec<i64>, channels: usize, np: usize) -> Vec<i64> {
    for row in codes.chunks_exact_mut((channels * np).max(1)) {
        for c in 1..channels {
            for p in 0..np {
                row[c * np + p] = row[c * np + p].wrapping_add(row[(c - 1) * np + p]);
            }
        }
    }
    codes
}

/// The model's arrays from the sections of a version-2 file (in layout
/// order: row_max, row_shift, f, g, h, beta), every code checked.
pub(super) fn decode(
    path: &Path,
    header: &Header,
    q: &Quantization,
    sections: Vec<ReadSection>,
) -> Result<Parts> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    let codes_of = |s: &ReadSection| -> Result<Vec<i64>> {
        let p = *Predictor::ALL.get(s.filter as usize).ok_or_else(|| {
            bad(format!(
                "section '{}' has unknown predictor {}",
                s.name, s.filter
            ))
        })?;
        Ok(predict::decode(
            &s.raw,
            s.elem,
            p,
            grid(header, &s.name).expect("a coded section"),
        ))
    };
    let mut sections = sections;
    let refined = q.refined_rows > 0;
    let want = 6 + refined as usize + 2 * (header.exit_terms > 0) as usize;
    if sections.len() != want {
        return Err(bad(format!(
            "a version-2 Tucker file has 6 sections, 1 more with refined rows and 2 with \
             exit terms: this one has {}",
            sections.len()
        )));
    }
    let exit = if header.exit_terms > 0 {
        let v = sections.pop().expect("counted");
        let u = sections.pop().expect("counted");
        Some((u, v))
    } else {
        None
    };
    let row_exp = if refined {
        let e = codes_of(&sections.pop().expect("counted"))?;
        if let Some(i) = e
            .iter()
            .position(|&e| !(0..=crate::quant::ROW_EXP_LIMIT as i64).contains(&e))
        {
            return Err(bad(format!(
                "row {i}'s step exponent is {}, not in 0..={}",
                e[i],
                crate::quant::ROW_EXP_LIMIT
            )));
        }
        let e: Vec<u32> = e.into_iter().map(|e| e as u32).collect();
        let count = e.iter().filter(|&&e| e > 0).count() as u64;
        if count != q.refined_rows {
            return Err(bad(format!(
                "{count} rows have a step exponent, the header says {}",
                q.refined_rows
            )));
        }
        e
    } else {
        Vec::new()
    };
    let [row_max, row_shift, f, g, h, beta]: [ReadSection; 6] = sections
        .try_into()
        .map_err(|_| bad("a version-2 Tucker file has 6 sections (8 with exit terms)".into()))?;
    let as_i32 = |name: &str, v: Vec<i64>| -> Result<Vec<i32>> {
        v.iter()
            .position(|q| !(-CODE_LIMIT..=CODE_LIMIT).contains(q))
            .map_or(Ok(()), |i| {
                Err(bad(format!(
                    "section '{name}': code {i} is {}, beyond ±2^30",
                    v[i]
                )))
            })?;
        Ok(v.into_iter().map(|q| q as i32).collect())
    };
    let max_codes = codes_of(&row_max)?;
    let infinite = f32::INFINITY.to_bits() >> (23 - crate::quant::ROW_MAX_BITS);
    if let Some(i) = max_codes
        .iter()
        .position(|&c| c < 0 || c >= infinite as i64)
    {
        return Err(bad(format!(
            "row {i}'s maximum has code {}, not that of a finite f32",
            max_codes[i]
        )));
    }
    let max_codes: Vec<u32> = max_codes.into_iter().map(|c| c as u32).collect();
    let s = header.shape();
    let shifts = codes_of(&row_shift)?;
    if let Some(i) = shifts
        .chunks_exact(2)
        .position(|p| !(0..s.kh as i64).contains(&p[0]) || !(0..s.kw as i64).contains(&p[1]))
    {
        return Err(bad(format!(
            "row {i} has a shift outside the {}x{} kernel",
            s.kh, s.kw
        )));
    }
    let g: Vec<f64> = g
        .raw
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
        .collect();
    let (exit_u, exit_v) = match &exit {
        Some((u, v)) => (
            as_i32("exit_u", codes_of(u)?)?,
            as_i32("exit_v", codes_of(v)?)?,
        ),
        None => (Vec::new(), Vec::new()),
    };
    if header.exit_terms > 0 && q.exit_v_steps.len() != header.exit_terms {
        return Err(bad(format!(
            "{} exit_v steps for S = {}",
            q.exit_v_steps.len(),
            header.exit_terms
        )));
    }
    let codes = Codes {
        row_max: max_codes,
        f: as_i32("f", codes_of(&f)?)?,
        h: as_i32("h", codes_of(&h)?)?,
        beta: as_i32(
            "beta",
            channel_sums(codes_of(&beta)?, s.channels(), header.degree + 1),
        )?,
        exit_u,
        exit_v,
        row_exp,
    };
    let mut parts = values(header, q, &g, &codes);
    parts.row_shift = shifts
        .chunks_exact(2)
        .map(|p| [p[0] as u32, p[1] as u32])
        .collect();
    parts.g = g;
    parts.codes = Some(codes);
    Ok(parts)
}

/// The values a quantized model's codes stand for (docs/format.md), with
/// `g` as given; shifts are left empty.
fn values(header: &Header, q: &Quantization, g: &[f64], codes: &Codes) -> Parts {
    let t = header.terms;
    let s = header.shape();
    let per_row = s.channels() * (header.degree + 1);
    let row_max: Vec<f32> = codes
        .row_max
        .iter()
        .map(|&c| dequant::row_max_value(c))
        .collect();
    // each row's steps: the file's, or finer by its exponent
    let exponent = |r: usize| codes.row_exp.get(r).copied().unwrap_or(0);
    let f = codes
        .f
        .chunks_exact(t.max(1))
        .zip(&row_max)
        .enumerate()
        .flat_map(|(r, (row, &m))| {
            let step = dequant::refined(q.f_step, exponent(r));
            row.iter()
                .zip(g)
                .map(move |(&c, &gj)| dequant::f_value(c, step, m, gj))
        })
        .collect();
    let k = s.offsets();
    let h = codes
        .h
        .iter()
        .enumerate()
        .map(|(i, &c)| dequant::h_value(c, q.h_steps[i / k]))
        .collect();
    let beta = codes
        .beta
        .chunks_exact(per_row.max(1))
        .zip(&row_max)
        .enumerate()
        .flat_map(|(r, (row, &m))| {
            let step = dequant::refined(q.beta_step, exponent(r));
            row.iter().map(move |&c| dequant::beta_value(c, step, m))
        })
        .collect();
    let exit_u = codes
        .exit_u
        .iter()
        .map(|&c| dequant::h_value(c, q.exit_u_step))
        .collect();
    let per_term = k * s.channels();
    let exit_v = codes
        .exit_v
        .iter()
        .enumerate()
        .map(|(i, &c)| dequant::h_value(c, q.exit_v_steps[i / per_term]))
        .collect();
    Parts {
        row_max,
        row_shift: Vec::new(),
        f,
        g: Vec::new(),
        h,
        beta,
        codes: None,
        exit_u,
        exit_v,
    }
}

/// The sections of a quantized `peers`/`nmf` model: w's and h's codes,
/// and scale as f32.
pub(super) fn nmf_sections<'a>(h: &Header, codes: &NmfCodes, scale: &'a [f32]) -> Vec<Section<'a>> {
    let coded = |name: &'static str, values: &[i32]| {
        let wide: Vec<i64> = values.iter().map(|&q| q as i64).collect();
        let (p, elem, bytes) = predict::encode(&wide, grid(h, name).expect("a coded section"));
        Section {
            name,
            elem,
            filter: predictor_byte(p),
            precoded: false,
            raw: Box::new(move || bytes),
        }
    };
    vec![
        coded("w", &codes.w),
        coded("h", &codes.h),
        Section {
            name: "scale",
            elem: ElemType::F32,
            filter: 0,
            precoded: false,
            raw: Box::new(move || scale.iter().flat_map(|x| x.to_le_bytes()).collect()),
        },
    ]
}

/// The scale and the codes of w and h, from the sections of a version-2
/// `peers`/`nmf` file (w, h, scale).
pub(super) fn decode_nmf(
    path: &Path,
    header: &Header,
    sections: Vec<ReadSection>,
) -> Result<(Vec<f32>, NmfCodes)> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    let [w, h, scale]: [ReadSection; 3] = sections
        .try_into()
        .map_err(|_| bad("a version-2 peers/nmf file has 3 sections".into()))?;
    let codes_of = |s: &ReadSection| -> Result<Vec<i32>> {
        let p = *Predictor::ALL.get(s.filter as usize).ok_or_else(|| {
            bad(format!(
                "section '{}' has unknown predictor {}",
                s.name, s.filter
            ))
        })?;
        let v = predict::decode(&s.raw, s.elem, p, grid(header, &s.name).expect("coded"));
        if let Some(i) = v.iter().position(|&q| !(0..=CODE_LIMIT).contains(&q)) {
            return Err(bad(format!(
                "section '{}': code {i} is {}, not in 0..=2^30 (values are non-negative)",
                s.name, v[i]
            )));
        }
        Ok(v.into_iter().map(|q| q as i32).collect())
    };
    let codes = NmfCodes {
        w: codes_of(&w)?,
        h: codes_of(&h)?,
    };
    let scale = scale
        .raw
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
        .collect();
    Ok((scale, codes))
}

/// w and h from their codes: q · step of the value's channel and term.
pub(crate) fn nmf_values(
    header: &Header,
    q: &Quantization,
    codes: &NmfCodes,
) -> (Vec<f32>, Vec<f32>) {
    let s = header.shape();
    let (n, k, kd) = (s.rows(), header.terms, s.offsets());
    let w = codes
        .w
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let (ch, j) = (i / (n * k), i % k);
            dequant::h_value(c, q.w_steps[ch * k + j])
        })
        .collect();
    (w, dequant::h_values(&codes.h, &q.h_steps, kd))
}
