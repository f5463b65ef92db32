//! A catalogue of hostile `.sssf` files, each breaking one rule of
//! docs/format.md once (or keeping every rule in an odd way), built from
//! four valid models with every checksum right: what both readers must
//! agree on (tests/python_hostile.rs). Bases: `v1t` tucker with exit terms
//! and f32 sections, `v2t` the same quantized, `v1n` nmf, `v2n` peers
//! quantized.

use std::collections::HashMap;

use serde_json::{Value, json};

use super::forge::{Container, Raw, Section, resealed};

/// (name, base, JSON pointer, new value as JSON text; "-" removes the key).
const HEADER_EDITS: &[(&str, &str, &str, &str)] = &[
    ("t-float", "v2t", "/T", "3.0"),
    ("t-negative", "v2t", "/T", "-4"),
    ("t-huge", "v1t", "/T", "2000000"),
    ("p-float", "v1t", "/P", "2.0"),
    ("p-string", "v1t", "/P", "\"2\""),
    ("shape-float", "v1t", "/shape/0", "10.0"),
    ("shape-bool", "v2t", "/shape/4", "true"),
    ("shape-four", "v1t", "/shape", "[10, 10, 7, 7]"),
    ("h-zero", "v2t", "/shape/0", "0"),
    ("h-negative", "v1t", "/shape/0", "-1"),
    ("kernel-even", "v1t", "/shape/2", "6"),
    ("shift-unknown", "v1t", "/shift", "\"3d\""),
    ("shift-linear", "v1t", "/shift", "\"linear\""),
    ("method-unknown", "v1t", "/method", "\"svd\""),
    ("method-nmf", "v1t", "/method", "\"nmf\""),
    ("basis-unknown", "v2t", "/basis", "\"legendre\""),
    ("format-other", "v1t", "/format", "\"zzz\""),
    ("checkpoint", "v1t", "/format", "\"sssf-checkpoint\""),
    ("header-array", "v1t", "", "[1, 2]"),
    ("header-string", "v2n", "", "\"sssf\""),
    ("exit-many", "v1t", "/exit_terms", "100000"),
    ("exit-none", "v1t", "/exit_terms", "-"),
    ("exit-on-nmf", "v1n", "/exit_terms", "1"),
    ("no-quantization", "v2t", "/quantization", "-"),
    ("fit-string", "v1t", "/fit/rmse", "\"abc\""),
    ("fit-null", "v1t", "/fit/rmse", "null"),
    ("fit-missing", "v2t", "/fit/psnr", "-"),
    ("zero-rows-negative", "v1t", "/fit/zero_rows", "-1"),
    ("solver-missing", "v1t", "/solver", "-"),
    ("solver-terms", "v1t", "/solver/terms", "[{}]"),
    ("created-by-number", "v2n", "/created_by", "5"),
    ("input-number", "v1t", "/input", "3"),
    ("input-null", "v1t", "/input", "null"),
    ("nmf-array", "v1n", "/nmf", "[]"),
    ("unknown-key", "v2t", "/zz", "{\"a\": [1, 2.5, null]}"),
    (
        "limited-by-other",
        "v2t",
        "/quantization/limited_by",
        "\"zz\"",
    ),
    ("attempts-float", "v2t", "/quantization/attempts", "1.5"),
    ("f-step-zero", "v2t", "/quantization/f_step", "0.0"),
    (
        "beta-step-negative",
        "v2t",
        "/quantization/beta_step",
        "-1.0",
    ),
    ("f-step-missing", "v2t", "/quantization/f_step", "-"),
    ("f-step-huge", "v2t", "/quantization/f_step", "1e300"),
    ("beta-step-large", "v2t", "/quantization/beta_step", "1e30"),
    (
        "exit-u-step-large",
        "v2t",
        "/quantization/exit_u_step",
        "1e20",
    ),
    (
        "exit-u-step-zero",
        "v2t",
        "/quantization/exit_u_step",
        "0.0",
    ),
    ("h-steps-short", "v2t", "/quantization/h_steps/2", "-"),
    (
        "exit-v-steps-long",
        "v2t",
        "/quantization/exit_v_steps/3",
        "1.0",
    ),
    ("row-max-bits", "v2t", "/quantization/row_max_bits", "9"),
    ("w-steps-short", "v2n", "/quantization/w_steps/5", "-"),
    ("w-step-huge", "v2n", "/quantization/w_steps/0", "1e38"),
    ("h-step-zero-nmf", "v2n", "/quantization/h_steps/0", "0.0"),
    (
        "refined-rows-wrong",
        "v2t",
        "/quantization/refined_rows",
        "3",
    ),
];

/// (name, base, text of the header JSON replaced once, replacement): text
/// no JSON value holds. `{c:k}` in a replacement is the character c k
/// times (`{[:63}{]:63}` under a key of the header nests 64 deep).
const TEXT_EDITS: &[(&str, &str, &str, &str)] = &[
    ("trailing-json", "v1t", "{", "{}{"),
    ("nested-64", "v1t", "{", "{\"zz\":{[:63}{]:63},"),
    ("nested-65", "v1t", "{", "{\"zz\":{[:64}{]:64},"),
    (
        "nested-in-known",
        "v1t",
        "\"fit\":{",
        "\"fit\":{\"zz\":{[:62}{]:62},",
    ),
    ("nested-deep", "v2t", "{", "{\"zz\":{[:99999}{]:99999},"),
    ("nan-literal", "v2t", "\"f_step\":", "\"f_step\":NaN,\"x\":"),
    (
        "infinity-literal",
        "v1t",
        "\"passes\":",
        "\"zz\":Infinity,\"passes\":",
    ),
    (
        "number-overflow",
        "v2t",
        "\"f_step\":",
        "\"f_step\":1e400,\"x\":",
    ),
    ("long-integer", "v1t", "{", "{\"zz\":{9:400},"),
    ("very-long-integer", "v1t", "{", "{\"zz\":{9:5000},"),
    ("unknown-overflow", "v2t", "{", "{\"zz\":[1e400,-1e999],"),
    (
        "rmse-integer-300",
        "v1t",
        "\"rmse\":",
        "\"rmse\":{9:300},\"zz\":",
    ),
    (
        "rmse-integer-400",
        "v1t",
        "\"rmse\":",
        "\"rmse\":{9:400},\"zz\":",
    ),
    (
        "passes-minus-zero",
        "v1t",
        "\"passes\":",
        "\"passes\":-0,\"zz\":",
    ),
    (
        "passes-exponent",
        "v1t",
        "\"passes\":",
        "\"passes\":1e2,\"zz\":",
    ),
    (
        "passes-u64-max",
        "v1t",
        "\"passes\":",
        "\"passes\":18446744073709551615,\"zz\":",
    ),
    (
        "passes-past-u64",
        "v1t",
        "\"passes\":",
        "\"passes\":18446744073709551616,\"zz\":",
    ),
    ("byte-order-mark", "v1t", "{", "\u{feff}{"),
    (
        "surrogate-known",
        "v1t",
        "\"created_by\":",
        "\"created_by\":\"\\udc00\",\"zz\":",
    ),
    ("surrogate-key", "v2t", "{", "{\"\\ud800\":1,"),
    (
        "surrogate-nested-key",
        "v2t",
        "{",
        "{\"zz\":{\"\\ud800x\":1},",
    ),
    ("lone-surrogate", "v1t", "{", "{\"zz\":\"\\ud800\","),
    ("surrogate-pair", "v1t", "{", "{\"zz\":\"\\ud83d\\ude00\","),
    ("control-in-string", "v1t", "{", "{\"zz\":\"a\u{1}b\","),
    ("duplicate-known", "v1t", "{", "{\"T\":1,"),
    ("duplicate-unknown", "v1t", "{", "{\"zz\":1,\"zz\":2,"),
];

/// (name, base, section, element, value) of an f32 or f64 section.
const VALUE_EDITS: &[(&str, &str, &str, usize, f64)] = &[
    ("g-nan", "v1t", "g", 0, f64::NAN),
    ("g-negative", "v2t", "g", 0, -1.0),
    ("g-infinite", "v1t", "g", 1, f64::INFINITY),
    ("f-nan", "v1t", "f", 0, f64::NAN),
    ("f-large", "v1t", "f", 0, 1e30),
    ("beta-infinite", "v1t", "beta", 1, f64::INFINITY),
    ("row-max-negative", "v1t", "row_max", 0, -1.0),
    ("row-max-nan", "v1t", "row_max", 3, f64::NAN),
    ("h-nan", "v1t", "h", 0, f64::NAN),
    ("exit-u-nan", "v1t", "exit_u", 0, f64::NAN),
    ("exit-v-infinite", "v1t", "exit_v", 2, f64::INFINITY),
    ("w-negative", "v1n", "w", 0, -1.0),
    ("h-nan-nmf", "v1n", "h", 4, f64::NAN),
    ("scale-zero", "v1n", "scale", 0, 0.0),
    ("scale-negative", "v2n", "scale", 1, -2.0),
];

/// (name, base, section, code index or every code (usize::MAX), code) of
/// a version-2 section, stored under the `none` predictor.
const CODE_EDITS: &[(&str, &str, &str, usize, i64)] = &[
    ("f-code-huge", "v2t", "f", 0, 1 << 31),
    ("f-code-limit", "v2t", "f", 0, 1 << 30),
    ("h-code-negative-huge", "v2t", "h", 1, -(1 << 40)),
    ("beta-sums-huge", "v2t", "beta", usize::MAX, 1 << 29),
    ("exit-u-code-huge", "v2t", "exit_u", 2, 1 << 33),
    ("row-max-code-inf", "v2t", "row_max", usize::MAX, 0xFF00),
    ("row-max-code-negative", "v2t", "row_max", 0, -1),
    ("row-max-zero", "v2t", "row_max", usize::MAX, 0),
    ("shift-code-outside", "v2t", "row_shift", 1, 7),
    ("shift-code-negative", "v2t", "row_shift", 0, -1),
    ("residual-wraps", "v2t", "f", 0, i64::MIN),
    ("w-code-negative", "v2n", "w", 0, -1),
    ("w-code-huge", "v2n", "w", 3, (1 << 30) + 1),
];

/// (name, base, refined_rows the header claims, [(row, exponent)]) of a
/// `row_exp` section added to a version-2 tucker file.
type RowExpEdit = (&'static str, &'static str, u64, &'static [(usize, i64)]);
const ROW_EXP_EDITS: &[RowExpEdit] = &[
    ("row-exp-256", "v2t", 1, &[(0, 256)]),
    ("row-exp-count", "v2t", 2, &[(0, 1)]),
    ("row-exp-negative", "v2t", 1, &[(0, -1)]),
    ("row-exp-fine", "v2t", 2, &[(0, 3), (5, 255)]),
];

/// Element sizes by the section table's type code.
const SIZE: [usize; 7] = [0, 4, 8, 4, 1, 2, 8];

fn section<'a>(c: &'a mut Container, name: &str) -> &'a mut Section {
    let found = c.sections.iter_mut().find(|s| s.name == name);
    found.unwrap_or_else(|| panic!("no section {name}"))
}

/// Element `i` of an f32 (or, for g, f64) section set to `v`.
fn set_value(c: &mut Container, name: &str, i: usize, v: f64) {
    let wide = section(c, name).elem == 2;
    let b = c.section_mut(name);
    if wide {
        b[8 * i..8 * i + 8].copy_from_slice(&v.to_le_bytes());
    } else {
        b[4 * i..4 * i + 4].copy_from_slice(&(v as f32).to_le_bytes());
    }
}

/// A version-2 section's codes edited, stored as u64 residuals under the
/// `none` predictor, so each code is exactly as given.
fn set_codes(c: &mut Container, name: &str, edit: &dyn Fn(&mut Vec<i64>)) {
    let sec = section(c, name);
    let Raw::Bytes(b) = &sec.raw else {
        unreachable!()
    };
    let mut codes = vec![0i64; b.len() / SIZE[sec.elem as usize]];
    edit(&mut codes);
    let zigzag = |v: i64| ((v << 1) ^ (v >> 63)) as u64;
    sec.elem = 6;
    sec.filter = 0;
    sec.raw = Raw::Bytes(
        codes
            .iter()
            .flat_map(|&v| zigzag(v).to_le_bytes())
            .collect(),
    );
}

fn rows(c: &Container) -> usize {
    (c.header["shape"][0].as_u64().unwrap() * c.header["shape"][1].as_u64().unwrap()) as usize
}

/// The header edited at `pointer` ("" the whole header; "-" removes).
pub fn edit_header(c: &mut Container, pointer: &str, value: &str) {
    if value == "-" {
        let (parent, key) = pointer.rsplit_once('/').unwrap();
        match c.header.pointer_mut(parent).unwrap() {
            Value::Object(o) => _ = o.remove(key).unwrap(),
            Value::Array(a) => _ = a.remove(key.parse().unwrap()),
            other => panic!("{pointer}: {other}"),
        }
        return;
    }
    let value: Value = serde_json::from_str(value).unwrap();
    match c.header.pointer_mut(pointer) {
        Some(slot) => *slot = value,
        None => {
            // a new key, or one past the end of an array
            let (parent, key) = pointer.rsplit_once('/').unwrap();
            match c.header.pointer_mut(parent).unwrap() {
                Value::Object(o) => _ = o.insert(key.into(), value),
                Value::Array(a) => a.push(value),
                other => panic!("{pointer}: {other}"),
            }
        }
    }
}

/// A replacement's `{c:k}` expanded.
fn expand(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find('{') {
        let token = rest[at + 1..].split_once('}').and_then(|(t, after)| {
            let (c, k) = t.split_once(':')?;
            Some((c.chars().next()?, k.parse::<usize>().ok()?, after))
        });
        match token {
            Some((c, k, after)) if rest[at + 1..].chars().nth(1) == Some(':') => {
                out.push_str(&rest[..at]);
                out.extend(std::iter::repeat_n(c, k));
                rest = after;
            }
            _ => {
                out.push_str(&rest[..=at]);
                rest = &rest[at + 1..];
            }
        }
    }
    out + rest
}

/// Gives a version-2 tucker file a `row_exp` section (after beta) of these
/// exponents, its header claiming `count` refined rows.
fn with_row_exp(c: &mut Container, count: u64, exponents: &[(usize, i64)]) {
    if !c.sections.iter().any(|s| s.name == "row_exp") {
        let at = c.sections.iter().position(|s| s.name == "beta").unwrap() + 1;
        let raw = Raw::Bytes(vec![0; rows(c)]);
        let name = "row_exp".into();
        c.sections.insert(
            at,
            Section {
                name,
                elem: 4,
                filter: 0,
                raw,
            },
        );
    }
    c.header["quantization"]["refined_rows"] = json!(count);
    set_codes(c, "row_exp", &|q| {
        exponents.iter().for_each(|&(r, e)| q[r] = e)
    });
}

/// The model claiming h x w light points, its per-row sections zeros.
fn claiming(c: &Container, h: u64, w: u64) -> Vec<u8> {
    let mut c = c.clone();
    let old = rows(&c) as u64;
    c.header["shape"][0] = h.into();
    c.header["shape"][1] = w.into();
    for sec in &mut c.sections {
        let Raw::Bytes(b) = &sec.raw else {
            unreachable!()
        };
        let len = b.len() as u64;
        let per_row = !["g", "h", "exit_v"].contains(&sec.name.as_str());
        if per_row && len.is_multiple_of(old) {
            sec.raw = Raw::Zeros(len / old * h * w);
        }
    }
    c.build(false)
}

/// Forgeries of a table entry or of the whole file's bytes.
fn byte_forgeries(bases: &HashMap<&str, Container>) -> Vec<(String, Vec<u8>)> {
    let built = |base: &str| bases[base].build(false);
    let flipped = |base: &str, at: usize| {
        let mut b = built(base);
        let at = if at == usize::MAX { b.len() - 2 } else { at };
        b[at] ^= 0x10;
        b
    };
    let first_entry = |mut b: Vec<u8>, offset: usize, v: u8| {
        let header_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        b[32 + header_len + offset] = v;
        resealed(b)
    };
    let sections = |mut b: Vec<u8>, n: u32| {
        b[16..20].copy_from_slice(&n.to_le_bytes());
        resealed(b)
    };
    let mut f = bases["v2t"].clone();
    let sec = section(&mut f, "f");
    let Raw::Bytes(b) = &sec.raw else {
        unreachable!()
    };
    let (claimed, mut more) = (b.len(), b.clone());
    more.resize(claimed + (64 << 20), 0);
    sec.raw = Raw::Overlong {
        bytes: more,
        claimed,
    };
    let mut bomb = bases["v1t"].clone();
    section(&mut bomb, "beta").raw = Raw::Zeros(1 << 31);
    let mut bad_magic = built("v1t");
    bad_magic[1] = b'X';
    let truncated = built("v2t");
    vec![
        ("trailing-bytes", [built("v1t"), vec![0]].concat()),
        ("truncated", truncated[..truncated.len() - 9].to_vec()),
        ("magic", bad_magic),
        ("header-checksum", flipped("v2t", 40)),
        ("payload-checksum", flipped("v1n", usize::MAX)),
        ("preamble-only", built("v1t")[..32].to_vec()),
        ("short", built("v1t")[..10].to_vec()),
        ("raw-codec", bases["v2t"].build(true)),
        ("codec-7", first_entry(built("v1t"), 17, 7)),
        ("predictor-7-table", first_entry(built("v2t"), 18, 7)),
        ("element-unknown", first_entry(built("v1t"), 16, 9)),
        ("sections-many", sections(built("v1t"), 65)),
        ("overlong-frame", f.build(false)),
        ("zstd-bomb", bomb.build(false)),
        ("claims-8000x8000", claiming(&bases["v1t"], 8000, 8000)),
        ("claims-2x3000000", claiming(&bases["v2t"], 2, 3_000_000)),
    ]
    .into_iter()
    .map(|(n, b)| (n.to_string(), b))
    .collect()
}

/// Forgeries of the sections table's order and names.
fn table_forgeries(bases: &HashMap<&str, Container>) -> Vec<(String, Vec<u8>)> {
    let with = |base: &str, edit: &dyn Fn(&mut Container)| {
        let mut c = bases[base].clone();
        edit(&mut c);
        c.build(false)
    };
    vec![
        (
            "duplicate-section",
            with("v1t", &|c| c.sections.insert(1, c.sections[0].clone())),
        ),
        ("misordered", with("v2t", &|c| c.sections.swap(0, 1))),
        (
            "renamed",
            with("v1t", &|c| section(c, "beta").name = "betb".into()),
        ),
        (
            "missing-section",
            with("v2n", &|c| _ = c.sections.remove(1)),
        ),
        (
            "extra-section",
            with("v1t", &|c| {
                let mut extra = c.sections[0].clone();
                extra.name = "zz".into();
                c.sections.push(extra);
            }),
        ),
        ("element-f64", with("v1t", &|c| section(c, "f").elem = 2)),
        (
            "element-float-code",
            with("v2t", &|c| section(c, "f").elem = 1),
        ),
        ("predictor-7", with("v2t", &|c| section(c, "f").filter = 7)),
        ("major-1-quantized", with("v2t", &|c| c.major = 1)),
        ("major-2-plain", with("v1t", &|c| c.major = 2)),
        ("major-3", with("v1t", &|c| c.major = 3)),
        (
            "shift-outside",
            with("v1t", &|c| {
                c.section_mut("row_shift")[..4].copy_from_slice(&7u32.to_le_bytes())
            }),
        ),
        (
            "not-utf8",
            bases["v1t"].build_with_header(b"{\"format\":\"\xff\"}", false),
        ),
        ("not-json", bases["v1t"].build_with_header(b"{", false)),
        ("empty-header", bases["v2t"].build_with_header(b"", false)),
    ]
    .into_iter()
    .map(|(n, b)| (n.to_string(), b))
    .collect()
}

/// Every forgery of the catalogue: (name, bytes).
pub fn all(bases: &HashMap<&str, Container>) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut forge = |name: &str, base: &str, edit: &dyn Fn(&mut Container)| {
        let mut c = bases[base].clone();
        edit(&mut c);
        out.push((name.to_string(), c.build(false)));
    };
    for &(name, base, pointer, value) in HEADER_EDITS {
        forge(name, base, &|c| edit_header(c, pointer, value));
    }
    for &(name, base, sec, i, v) in VALUE_EDITS {
        forge(name, base, &|c| set_value(c, sec, i, v));
    }
    for &(name, base, sec, i, code) in CODE_EDITS {
        forge(name, base, &|c| {
            set_codes(c, sec, &|q| match i {
                usize::MAX => q.fill(code),
                i => q[i] = code,
            })
        });
    }
    for &(name, base, count, exponents) in ROW_EXP_EDITS {
        forge(name, base, &|c| with_row_exp(c, count, exponents));
    }
    for &(name, base, from, to) in TEXT_EDITS {
        let c = &bases[base];
        let json = serde_json::to_string(&c.header).unwrap();
        assert!(json.contains(from), "{name}: {from} not in the header");
        let text = json.replacen(from, &expand(to), 1);
        out.push((
            name.to_string(),
            c.build_with_header(text.as_bytes(), false),
        ));
    }
    out.extend(byte_forgeries(bases));
    out.extend(table_forgeries(bases));
    out
}
