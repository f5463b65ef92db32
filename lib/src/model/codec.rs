//! The `.sssf` file codec of every method: the sections a header implies,
//! reading and verifying a file's header and section table before anything
//! is allocated from it, the sections' stored sizes, and the header's own
//! checks (docs/format.md).

use std::path::Path;

use super::header::{Header, Method};
use super::sections::SectionSize;
use super::{nmf, quantized};
use crate::container::{self as file, ElemType, ReadSection};
use crate::error::{Error, Result};

/// Names, element types and lengths (in elements) of the sections.
pub(super) fn section_layout(h: &Header) -> Vec<(&'static str, ElemType, u64)> {
    let s = h.shape();
    let n = s.rows() as u64;
    let t = h.terms as u64;
    let k = s.offsets() as u64;
    let np = h.degree as u64 + 1;
    vec![
        ("row_max", ElemType::F32, n),
        ("row_shift", ElemType::U32, n * 2),
        ("f", ElemType::F32, n * t),
        ("g", ElemType::F64, t),
        ("h", ElemType::F32, t * k),
        ("beta", ElemType::F32, n * s.c * np),
        ("row_exp", ElemType::U32, n),
        ("exit_u", ElemType::F32, n * h.exit_terms as u64),
        ("exit_v", ElemType::F32, h.exit_terms as u64 * k * s.c),
    ]
    .into_iter()
    .filter(|(name, _, _)| h.exit_terms > 0 || !name.starts_with("exit_"))
    .filter(|(name, _, _)| {
        *name != "row_exp" || h.quantization.as_ref().is_some_and(|q| q.refined_rows > 0)
    })
    .collect()
}

/// Whether section `name` of a Tucker file with header `h` holds an
/// entry per row (its bytes grow with the rows: lengths a multiple of them
/// in the file's layout), not one for the whole file.
pub fn per_row_section(h: &Header, name: &str) -> bool {
    quantized::per_row_values(h, name).is_some()
}

/// The sections a file of `h`'s method holds.
pub(super) fn layout_of(h: &Header) -> Vec<(&'static str, ElemType, u64)> {
    let mut layout = if h.method == Method::Tucker {
        section_layout(h)
    } else {
        nmf::section_layout(h)
    };
    layout.extend(correction_layout(h));
    layout
}

/// The correction layer's sections, last in a file whose header has
/// `correction`: each block's frame length, and the frames.
fn correction_layout(h: &Header) -> Vec<(&'static str, ElemType, u64)> {
    match &h.correction {
        None => Vec::new(),
        Some(c) => {
            let blocks = super::Correction::block_count(h.shape().rows(), c.block_rows as usize);
            vec![
                ("corr_index", ElemType::U64, blocks as u64),
                ("corr_data", ElemType::U8, c.data_bytes),
            ]
        }
    }
}

/// What opening a file holds beyond its own bytes, at most, from its
/// verified table: its sections decompressed, and the model built from
/// them. Version 1: each section as its f32 (or f64) values once more.
/// Version 2: each code's value and the code itself kept (4 + 4 bytes),
/// and, while the largest section is decoded, its codes as i64 and i32
/// (12 bytes a code). For a 2048 x 2048-light `-T 2 -P 1` file of 5 KB
/// that is 768 MB, 732 MiB (the measured peak of opening it: under 594 MB).
pub(crate) fn opening_bytes(header: &Header, table: &file::Table) -> u64 {
    let raw = table.raw_bytes();
    if header.quantization.is_none() {
        return raw.saturating_mul(2);
    }
    // the correction layer's sections hold frames, not codes: their raw
    // bytes are counted above, a block decoded at a time beside them
    let codes = |e: &file::TableEntry| match e.elem {
        _ if e.name.starts_with("corr_") => 0,
        ElemType::F32 | ElemType::F64 => 0,
        other => e.raw_len / other.size() as u64,
    };
    let all: u64 = table.entries.iter().map(codes).sum();
    let largest = table.entries.iter().map(codes).max().unwrap_or(0);
    raw.saturating_add(all.saturating_mul(8))
        .saturating_add(largest.saturating_mul(12))
}

/// Reads and verifies any `.sssf` file: its header and table
/// ([`read_table`]), then its sections, in layout order, with their stored
/// sizes; refused from the table's lengths ([`opening_bytes`]), before
/// anything is decompressed, if opening it with its own bytes would need
/// more than `budget`.
pub(crate) fn read_file_within(
    path: &Path,
    bytes: &[u8],
    budget: u64,
) -> Result<(Header, Vec<ReadSection>, Vec<SectionSize>)> {
    let (header, table) = read_table(path, bytes)?;
    let opening = opening_bytes(&header, &table);
    let needed = (bytes.len() as u64).saturating_add(opening);
    if needed > budget {
        return Err(Error::Budget {
            budget,
            needed,
            what: format!(
                "{}: its sections decode to {} and, opened, it holds up to {}",
                path.display(),
                crate::budget::human(table.raw_bytes()),
                crate::budget::human(opening)
            ),
        });
    }
    let sections = file::decode_sections(path, bytes, &table, u64::MAX)?;
    let sizes = section_sizes(&header, &table);
    Ok((header, sections, sizes))
}

/// Reads and verifies any `.sssf` file's header and section table (see
/// [`file::Table`]): the header checked before anything is allocated from
/// it, the sections' names and lengths against it, nothing decompressed.
fn read_table(path: &Path, bytes: &[u8]) -> Result<(Header, file::Table)> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    // the header is parsed and checked once, when the first section needs it
    let parsed = std::cell::OnceCell::new();
    let expected =
        |major: u16, json: &[u8], name: &str, elem: ElemType| -> std::result::Result<u64, String> {
            let header: &std::result::Result<Header, String> = parsed.get_or_init(|| {
                let header: Header = parse_header(json)?;
                validate_header(&header)?;
                check_version(major, &header)?;
                Ok(header)
            });
            let header = header.as_ref().map_err(|e| e.clone())?;
            let in_section = |r: String| format!("section '{name}': {r}");
            let corr = correction_layout(header);
            if header.quantization.is_some() && !corr.iter().any(|(n, _, _)| *n == name) {
                return quantized::expected_len(header, name, elem).map_err(in_section);
            }
            let (_, want, len) = layout_of(header)
                .into_iter()
                .find(|(n, _, _)| *n == name)
                .ok_or_else(|| in_section("unknown section".to_string()))?;
            if elem != want {
                return Err(in_section(format!(
                    "element type {elem:?}, expected {want:?}"
                )));
            }
            Ok(len.saturating_mul(elem.size() as u64))
        };
    let table = file::read_table(
        path,
        bytes,
        &[file::MAJOR, file::MAJOR_QUANTIZED],
        &expected,
    )?;
    let header: Header = match parsed.into_inner() {
        Some(Ok(header)) => header,
        // no section asked for it (a file with no sections): parse here
        _ => {
            let header: Header = parse_header(&table.header_json).map_err(&bad)?;
            validate_header(&header).map_err(&bad)?;
            check_version(table.major, &header).map_err(&bad)?;
            header
        }
    };
    let names: Vec<&str> = table.entries.iter().map(|s| s.name.as_str()).collect();
    let want: Vec<&str> = layout_of(&header).iter().map(|l| l.0).collect();
    if names != want {
        return Err(bad(format!("sections {names:?}, expected {want:?}")));
    }
    Ok((header, table))
}

/// The header of a `.sssf` file of any method and its sections' sizes,
/// verified as far as that needs (the header and table checksums, every
/// section's bounds, declared length and stored checksum) without
/// decompressing a section: what `inspect` shows, whatever size the
/// header claims.
pub fn read_header(path: &Path) -> Result<(Header, Vec<SectionSize>)> {
    let bytes = crate::input::read(path, u64::MAX, "a .sssf model")?;
    header_from_bytes(path, &bytes)
}

/// [`read_header`] of a file's bytes; `path` names it in errors.
pub fn header_from_bytes(path: &Path, bytes: &[u8]) -> Result<(Header, Vec<SectionSize>)> {
    let (header, table) = read_table(path, bytes)?;
    let sizes = section_sizes(&header, &table);
    Ok((header, sizes))
}

fn section_sizes(header: &Header, table: &file::Table) -> Vec<SectionSize> {
    table
        .entries
        .iter()
        .map(|s| SectionSize {
            name: s.name.clone(),
            stored_bytes: s.stored_len,
            raw_bytes: s.raw_len,
            element: s.elem.name(),
            predictor: match (&header.quantization, s.elem) {
                (Some(_), ElemType::U8 | ElemType::U16 | ElemType::U32 | ElemType::U64) => {
                    crate::quant::Predictor::ALL.get(s.filter as usize).copied()
                }
                _ => None,
            },
        })
        .collect()
}

/// The deepest a header's JSON may nest (objects and arrays, the header
/// itself the first level; writers nest 4 deep). serde_json limits the
/// nesting of the keys it reads but not of unknown keys it skips, and a
/// reader in another language may recurse: docs/format.md fixes one limit.
pub const MAX_JSON_DEPTH: usize = 64;

/// docs/format.md's limits on a header's JSON beyond the grammar, which
/// serde_json enforces only for the keys it reads: nesting at most
/// [`MAX_JSON_DEPTH`] deep, and no `\u` escape of a lone surrogate (every
/// string, skipped or not, is Unicode text).
fn json_limits(json: &[u8]) -> std::result::Result<(), String> {
    let hex = |at: usize| -> Option<u32> {
        let digits = std::str::from_utf8(json.get(at..at + 4)?).ok()?;
        u32::from_str_radix(digits, 16).ok()
    };
    let (mut depth, mut in_string) = (0usize, false);
    let mut i = 0;
    while i < json.len() {
        let b = json[i];
        i += 1;
        if in_string {
            match b {
                b'"' => in_string = false,
                b'\\' if json.get(i) == Some(&b'u') => {
                    let code = hex(i + 1);
                    i += 5;
                    if let Some(high @ 0xD800..=0xDBFF) = code {
                        let pair = json.get(i..i + 2) == Some(&b"\\u"[..])
                            && matches!(hex(i + 2), Some(0xDC00..=0xDFFF));
                        if !pair {
                            return Err(format!(
                                "header: a lone surrogate \\u{high:04x} in a string"
                            ));
                        }
                        i += 6;
                    } else if let Some(low @ 0xDC00..=0xDFFF) = code {
                        return Err(format!("header: a lone surrogate \\u{low:04x} in a string"));
                    }
                }
                b'\\' => i += 1,
                _ => {}
            }
            continue;
        }
        match b {
            b'"' => in_string = true,
            b'[' | b'{' => {
                depth += 1;
                if depth > MAX_JSON_DEPTH {
                    return Err(format!(
                        "header: JSON nested more than {MAX_JSON_DEPTH} deep"
                    ));
                }
            }
            b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    Ok(())
}

/// A model's header from its JSON; a checkpoint's (the same container)
/// is named as one.
fn parse_header(json: &[u8]) -> std::result::Result<Header, String> {
    json_limits(json)?;
    serde_json::from_slice(json).map_err(|e| {
        let format = serde_json::from_slice::<serde_json::Value>(json)
            .ok()
            .and_then(|v| v["format"].as_str().map(str::to_string));
        if format.as_deref() == Some(crate::checkpoint::FORMAT) {
            "a checkpoint of an interrupted compression, not a model: continue it with \
             `compress ... --resume`, or see which run it is with `inspect`"
                .to_string()
        } else {
            format!("header: {e}")
        }
    })
}

/// A file's major version must be the one its header implies: 2 for a
/// quantized model (codes), 1 for f32 sections.
fn check_version(major: u16, h: &Header) -> std::result::Result<(), String> {
    let want = if h.quantization.is_some() {
        file::MAJOR_QUANTIZED
    } else {
        file::MAJOR
    };
    if major != want {
        return Err(format!(
            "format version {major}, but the header {} quantization (version {want})",
            if h.quantization.is_some() {
                "has"
            } else {
                "has no"
            }
        ));
    }
    Ok(())
}

/// A correction layer's header record: a positive finite bound, a step
/// within twice it (what keeps every value within the bound), blocks of at
/// least one row, and no more frame bytes than any writer makes.
fn validate_correction(h: &Header, c: &super::CorrectionInfo) -> std::result::Result<(), String> {
    let eps = c.max_abs_error;
    if !(eps.is_finite() && eps > 0.0) {
        return Err(format!(
            "correction: max_abs_error {eps} is not a positive finite number"
        ));
    }
    if !(c.step.is_finite() && c.step > 0.0 && c.step <= 2.0 * eps) {
        return Err(format!(
            "correction: step {} is not a positive number of at most twice max_abs_error {eps}",
            c.step
        ));
    }
    if h.method != Method::Tucker {
        return Err("correction: a layer for the tucker method only".into());
    }
    if c.block_rows == 0 {
        return Err("correction: blocks of 0 rows".into());
    }
    // a frame holds at most 1 + 4 bytes a code; zstd never expands that much
    let most = (h.shape().rows() as u128 * h.shape().row_len() as u128 * 5)
        .saturating_add(128 * h.shape().rows() as u128);
    if c.data_bytes as u128 > most || c.data_bytes > 1u64 << 38 {
        return Err(format!(
            "correction: {} bytes of frames for {} rows",
            c.data_bytes,
            h.shape().rows()
        ));
    }
    Ok(())
}

/// Checks a header read from a file before anything is allocated from it.
fn validate_header(h: &Header) -> std::result::Result<(), String> {
    if h.format != "sssf" {
        return Err(format!("header format is '{}', not 'sssf'", h.format));
    }
    // an unknown method is refused when the header is parsed
    let tucker = h.method == Method::Tucker;
    if tucker && h.basis != "chebyshev01" {
        return Err(format!("polynomial basis '{}' is unknown", h.basis));
    }
    h.shape().validate()?;
    if h.terms > 100_000 || h.degree > 64 {
        return Err(format!(
            "T = {} or P = {} is out of range",
            h.terms, h.degree
        ));
    }
    let kc = h.shape().offsets() as u64 * h.shape().c;
    if h.exit_terms as u64 > kc || (h.exit_terms > 0 && !tucker) {
        return Err(format!(
            "{} exit terms: at most K x C = {kc}, and for the tucker method only",
            h.exit_terms
        ));
    }
    if h.solver.terms.len() > h.terms {
        return Err("more term reports than terms".into());
    }
    if let Some(c) = &h.correction {
        validate_correction(h, c)?;
    }
    if let Some(q) = &h.quantization {
        let step_ok = |s: f64| s.is_finite() && s > 0.0;
        if !tucker {
            let ck = h.shape().channels() * h.terms;
            if q.w_steps.len() != ck || q.h_steps.len() != ck {
                return Err(format!(
                    "{} w and {} h steps for C x K = {ck}",
                    q.w_steps.len(),
                    q.h_steps.len()
                ));
            }
            if !q.w_steps.iter().chain(&q.h_steps).all(|&s| step_ok(s)) {
                return Err("a quantization step is not a positive finite number".into());
            }
        } else if !step_ok(q.f_step)
            || !step_ok(q.beta_step)
            || !q.h_steps.iter().all(|&s| step_ok(s))
        {
            return Err("a quantization step is not a positive finite number".into());
        } else if q.h_steps.len() != h.terms {
            return Err(format!("{} h steps for T = {}", q.h_steps.len(), h.terms));
        } else if q.row_max_bits != crate::quant::ROW_MAX_BITS {
            return Err(format!(
                "row maxima of {} mantissa bits (this build reads {})",
                q.row_max_bits,
                crate::quant::ROW_MAX_BITS
            ));
        } else if h.exit_terms > 0 {
            if q.exit_v_steps.len() != h.exit_terms {
                return Err(format!(
                    "{} exit_v steps for S = {}",
                    q.exit_v_steps.len(),
                    h.exit_terms
                ));
            }
            let exit_steps = std::iter::once(&q.exit_u_step).chain(&q.exit_v_steps);
            if !exit_steps.copied().all(step_ok) {
                return Err(
                    "an exit-term quantization step is not a positive finite number".into(),
                );
            }
        }
    }
    let s = h.shape();
    let n = s.rows() as u128;
    let (t, c, kd) = (h.terms as u128, s.c as u128, s.offsets() as u128);
    let total = if tucker {
        n * (t + 3 + c * (h.degree as u128 + 1)) * 4 + t * kd * 4
    } else {
        c * (n * t + t * kd + kd) * 4
    };
    if total > 1u128 << 38 {
        return Err(format!(
            "the header's shape {s} would need {total} bytes of sections"
        ));
    }
    Ok(())
}
