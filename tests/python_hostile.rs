//! The Python package against hostile files (docs/robustness.md, "The
//! Python reader"): about a hundred forged, damaged and foreign inputs of
//! every class (header types, the JSON parser's limits, section tables,
//! values no writer makes, version-2 codes and steps, sizes claimed, files
//! that are not files). For each one, `sssfactor.open(...).decode()` refuses
//! it exactly when `sssfactor decode` does, always with
//! `sssfactor.FormatError` whose message starts with the file's path, never
//! another exception; a file both read decodes to the same bits; and no
//! run of the package grows past 300 MiB or runs past the tests' patience.
//! Fails, not skips, where python3 lacks numpy, zstandard or xxhash.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::cli::{ok, run, s};
use common::forge::{Container, Raw};
use common::hostile::{MOST, measured, measured_command};
use serde_json::{Value, json};

/// Opens and decodes argv[1] with the package; prints what happened as
/// JSON, comparing the decoded bits with argv[2] (the command line's
/// decode) where that exists.
const PROBE: &str = r#"
import json, os, sys
import numpy as np
import sssfactor
path, theirs = sys.argv[1], sys.argv[2]
try:
    d = sssfactor.open(path).decode()
except sssfactor.FormatError as e:
    print(json.dumps({"refused": str(e), "path": e.path}))
else:
    same = os.path.exists(theirs) and np.array_equal(
        np.load(theirs).view(np.uint32), d.view(np.uint32))
    print(json.dumps({"opened": True, "same": bool(same)}))
"#;

/// Element sizes by the section table's type code.
const SIZE: [usize; 7] = [0, 4, 8, 4, 1, 2, 8];

fn section<'a>(c: &'a mut Container, name: &str) -> &'a mut common::forge::Section {
    c.sections
        .iter_mut()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no section {name}"))
}

/// Sets element `i` of an f32 section.
fn set_f32(c: &mut Container, name: &str, i: usize, v: f32) {
    c.section_mut(name)[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
}

fn set_f64(c: &mut Container, name: &str, i: usize, v: f64) {
    c.section_mut(name)[8 * i..8 * i + 8].copy_from_slice(&v.to_le_bytes());
}

/// Replaces a version-2 section's codes: stored as u64 residuals under
/// the `none` predictor, so each code is exactly as given.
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

/// The model's header JSON edited by `edit`.
fn header(c: &mut Container, edit: &dyn Fn(&mut Value)) {
    edit(&mut c.header);
}

/// A forge: a base model's container changed, then built (sections zstd).
type Edit = Box<dyn Fn(&mut Container)>;
/// A forge working on a built file's bytes.
type Bytes = Box<dyn Fn(&Container) -> Vec<u8>>;

fn edit(f: impl Fn(&mut Container) + 'static) -> Edit {
    Box::new(f)
}

fn bytes(f: impl Fn(&Container) -> Vec<u8> + 'static) -> Bytes {
    Box::new(f)
}

/// The header's JSON text with `from` replaced by `to` (text no JSON value
/// holds), built into a file.
fn text(from: &'static str, to: String) -> Bytes {
    bytes(move |c| {
        let json = serde_json::to_string(&c.header).unwrap();
        assert!(json.contains(from), "{from} not in the header");
        c.build_with_header(json.replacen(from, &to, 1).as_bytes(), false)
    })
}

/// Forged files for a model of every kind: (name, base, forge).
fn header_cases() -> Vec<(&'static str, &'static str, Edit)> {
    vec![
        (
            "t-float",
            "v2t",
            edit(|c| header(c, &|h| h["T"] = json!(3.0))),
        ),
        (
            "t-negative",
            "v2t",
            edit(|c| header(c, &|h| h["T"] = json!(-4))),
        ),
        (
            "t-huge",
            "v1t",
            edit(|c| header(c, &|h| h["T"] = json!(2_000_000))),
        ),
        (
            "p-float",
            "v1t",
            edit(|c| header(c, &|h| h["P"] = json!(2.0))),
        ),
        (
            "p-string",
            "v1t",
            edit(|c| header(c, &|h| h["P"] = json!("2"))),
        ),
        (
            "shape-float",
            "v1t",
            edit(|c| header(c, &|h| h["shape"][0] = json!(10.0))),
        ),
        (
            "shape-bool",
            "v2t",
            edit(|c| header(c, &|h| h["shape"][4] = json!(true))),
        ),
        (
            "shape-four",
            "v1t",
            edit(|c| header(c, &|h| h["shape"] = json!([10, 10, 7, 7]))),
        ),
        (
            "h-zero",
            "v2t",
            edit(|c| header(c, &|h| h["shape"][0] = json!(0))),
        ),
        (
            "h-negative",
            "v1t",
            edit(|c| header(c, &|h| h["shape"][0] = json!(-1))),
        ),
        (
            "kernel-even",
            "v1t",
            edit(|c| header(c, &|h| h["shape"][2] = json!(6))),
        ),
        (
            "shift-unknown",
            "v1t",
            edit(|c| header(c, &|h| h["shift"] = json!("3d"))),
        ),
        (
            "shift-linear",
            "v1t",
            edit(|c| header(c, &|h| h["shift"] = json!("linear"))),
        ),
        (
            "method-unknown",
            "v1t",
            edit(|c| header(c, &|h| h["method"] = json!("svd"))),
        ),
        (
            "method-nmf",
            "v1t",
            edit(|c| header(c, &|h| h["method"] = json!("nmf"))),
        ),
        (
            "basis-unknown",
            "v2t",
            edit(|c| header(c, &|h| h["basis"] = json!("legendre"))),
        ),
        (
            "format-other",
            "v1t",
            edit(|c| header(c, &|h| h["format"] = json!("zzz"))),
        ),
        (
            "checkpoint",
            "v1t",
            edit(|c| header(c, &|h| h["format"] = json!("sssf-checkpoint"))),
        ),
        ("header-array", "v1t", edit(|c| c.header = json!([1, 2]))),
        ("header-string", "v2n", edit(|c| c.header = json!("sssf"))),
        (
            "exit-many",
            "v1t",
            edit(|c| header(c, &|h| h["exit_terms"] = json!(100_000))),
        ),
        (
            "exit-none",
            "v1t",
            edit(|c| header(c, &|h| _ = h.as_object_mut().unwrap().remove("exit_terms"))),
        ),
        (
            "exit-on-nmf",
            "v1n",
            edit(|c| header(c, &|h| h["exit_terms"] = json!(1))),
        ),
        (
            "no-quantization",
            "v2t",
            edit(|c| {
                header(c, &|h| {
                    _ = h.as_object_mut().unwrap().remove("quantization")
                })
            }),
        ),
        ("major-1-quantized", "v2t", edit(|c| c.major = 1)),
        ("major-2-plain", "v1t", edit(|c| c.major = 2)),
        ("major-3", "v1t", edit(|c| c.major = 3)),
        (
            "fit-string",
            "v1t",
            edit(|c| header(c, &|h| h["fit"]["rmse"] = json!("abc"))),
        ),
        (
            "fit-null",
            "v1t",
            edit(|c| header(c, &|h| h["fit"]["rmse"] = Value::Null)),
        ),
        (
            "fit-missing",
            "v2t",
            edit(|c| header(c, &|h| _ = h["fit"].as_object_mut().unwrap().remove("psnr"))),
        ),
        (
            "zero-rows-negative",
            "v1t",
            edit(|c| header(c, &|h| h["fit"]["zero_rows"] = json!(-1))),
        ),
        (
            "solver-missing",
            "v1t",
            edit(|c| header(c, &|h| _ = h.as_object_mut().unwrap().remove("solver"))),
        ),
        (
            "solver-terms",
            "v1t",
            edit(|c| header(c, &|h| h["solver"]["terms"] = json!([{}]))),
        ),
        (
            "created-by-number",
            "v2n",
            edit(|c| header(c, &|h| h["created_by"] = json!(5))),
        ),
        (
            "input-number",
            "v1t",
            edit(|c| header(c, &|h| h["input"] = json!(3))),
        ),
        (
            "input-null",
            "v1t",
            edit(|c| header(c, &|h| h["input"] = Value::Null)),
        ),
        (
            "nmf-array",
            "v1n",
            edit(|c| header(c, &|h| h["nmf"] = json!([]))),
        ),
        (
            "unknown-key",
            "v2t",
            edit(|c| header(c, &|h| h["zz"] = json!({"a": [1, 2.5, null]}))),
        ),
        (
            "limited-by-other",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["limited_by"] = json!("zz"))),
        ),
        (
            "attempts-float",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["attempts"] = json!(1.5))),
        ),
        (
            "f-step-zero",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["f_step"] = json!(0.0))),
        ),
        (
            "beta-step-negative",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["beta_step"] = json!(-1.0))),
        ),
        (
            "f-step-missing",
            "v2t",
            edit(|c| {
                header(c, &|h| {
                    _ = h["quantization"].as_object_mut().unwrap().remove("f_step")
                })
            }),
        ),
        (
            "f-step-huge",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["f_step"] = json!(1e300))),
        ),
        (
            "beta-step-large",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["beta_step"] = json!(1e30))),
        ),
        (
            "exit-u-step-large",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["exit_u_step"] = json!(1e20))),
        ),
        (
            "exit-u-step-zero",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["exit_u_step"] = json!(0.0))),
        ),
        (
            "h-steps-short",
            "v2t",
            edit(|c| {
                header(c, &|h| {
                    _ = h["quantization"]["h_steps"].as_array_mut().unwrap().pop()
                })
            }),
        ),
        (
            "exit-v-steps-long",
            "v2t",
            edit(|c| {
                header(c, &|h| {
                    h["quantization"]["exit_v_steps"]
                        .as_array_mut()
                        .unwrap()
                        .push(json!(1.0))
                })
            }),
        ),
        (
            "row-max-bits",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["row_max_bits"] = json!(9))),
        ),
        (
            "w-steps-short",
            "v2n",
            edit(|c| {
                header(c, &|h| {
                    _ = h["quantization"]["w_steps"].as_array_mut().unwrap().pop()
                })
            }),
        ),
        (
            "w-step-huge",
            "v2n",
            edit(|c| header(c, &|h| h["quantization"]["w_steps"][0] = json!(1e38))),
        ),
        (
            "h-step-zero-nmf",
            "v2n",
            edit(|c| header(c, &|h| h["quantization"]["h_steps"][0] = json!(0.0))),
        ),
        (
            "refined-rows-wrong",
            "v2t",
            edit(|c| header(c, &|h| h["quantization"]["refined_rows"] = json!(3))),
        ),
    ]
}

fn text_cases() -> Vec<(&'static str, &'static str, Bytes)> {
    // an unknown key whose value nests `n` arrays deep (the object itself
    // is the first level)
    let nested = |n: usize| format!("{{\"zz\":{}{},", "[".repeat(n - 1), "]".repeat(n - 1));
    vec![
        (
            "not-utf8",
            "v1t",
            bytes(|c| c.build_with_header(b"{\"format\":\"\xff\"}", false)),
        ),
        (
            "not-json",
            "v1t",
            bytes(|c| c.build_with_header(b"{", false)),
        ),
        (
            "empty-header",
            "v2t",
            bytes(|c| c.build_with_header(b"", false)),
        ),
        ("trailing-json", "v1t", text("{", "{}{".to_string())),
        ("nested-64", "v1t", text("{", nested(64))),
        ("nested-65", "v1t", text("{", nested(65))),
        (
            "nested-in-known",
            "v1t",
            text(
                "\"fit\":{",
                format!("\"fit\":{{\"zz\":{}{},", "[".repeat(62), "]".repeat(62)),
            ),
        ),
        ("nested-deep", "v2t", text("{", nested(100_000))),
        (
            "nan-literal",
            "v2t",
            text("\"f_step\":", "\"f_step\":NaN,\"x\":".to_string()),
        ),
        (
            "infinity-literal",
            "v1t",
            text("\"passes\":", "\"zz\":Infinity,\"passes\":".to_string()),
        ),
        (
            "number-overflow",
            "v2t",
            text("\"f_step\":", "\"f_step\":1e400,\"x\":".to_string()),
        ),
        (
            "long-integer",
            "v1t",
            text("{", format!("{{\"zz\":{},", "9".repeat(400))),
        ),
        (
            "very-long-integer",
            "v1t",
            text("{", format!("{{\"zz\":{},", "9".repeat(5000))),
        ),
        (
            "unknown-overflow",
            "v2t",
            text("{", "{\"zz\":[1e400,-1e999],".to_string()),
        ),
        (
            "rmse-integer-300",
            "v1t",
            text("\"rmse\":", format!("\"rmse\":{},\"zz\":", "9".repeat(300))),
        ),
        (
            "rmse-integer-400",
            "v1t",
            text("\"rmse\":", format!("\"rmse\":{},\"zz\":", "9".repeat(400))),
        ),
        (
            "passes-minus-zero",
            "v1t",
            text("\"passes\":", "\"passes\":-0,\"zz\":".to_string()),
        ),
        (
            "passes-exponent",
            "v1t",
            text("\"passes\":", "\"passes\":1e2,\"zz\":".to_string()),
        ),
        (
            "passes-u64-max",
            "v1t",
            text(
                "\"passes\":",
                "\"passes\":18446744073709551615,\"zz\":".to_string(),
            ),
        ),
        (
            "passes-past-u64",
            "v1t",
            text(
                "\"passes\":",
                "\"passes\":18446744073709551616,\"zz\":".to_string(),
            ),
        ),
        ("byte-order-mark", "v1t", text("{", "\u{feff}{".to_string())),
        (
            "surrogate-known",
            "v1t",
            text(
                "\"created_by\":",
                "\"created_by\":\"\\udc00\",\"zz\":".to_string(),
            ),
        ),
        (
            "surrogate-key",
            "v2t",
            text("{", "{\"\\ud800\":1,".to_string()),
        ),
        (
            "surrogate-nested-key",
            "v2t",
            text("{", "{\"zz\":{\"\\ud800x\":1},".to_string()),
        ),
        ("duplicate-known", "v1t", text("{", "{\"T\":1,".to_string())),
        (
            "duplicate-unknown",
            "v1t",
            text("{", "{\"zz\":1,\"zz\":2,".to_string()),
        ),
        (
            "lone-surrogate",
            "v1t",
            text("{", "{\"zz\":\"\\ud800\",".to_string()),
        ),
        (
            "surrogate-pair",
            "v1t",
            text("{", "{\"zz\":\"\\ud83d\\ude00\",".to_string()),
        ),
        (
            "control-in-string",
            "v1t",
            text("{", "{\"zz\":\"a\u{1}b\",".to_string()),
        ),
    ]
}

fn section_cases() -> Vec<(&'static str, &'static str, Edit)> {
    vec![
        ("g-nan", "v1t", edit(|c| set_f64(c, "g", 0, f64::NAN))),
        ("g-negative", "v2t", edit(|c| set_f64(c, "g", 0, -1.0))),
        (
            "g-infinite",
            "v1t",
            edit(|c| set_f64(c, "g", 1, f64::INFINITY)),
        ),
        ("f-nan", "v1t", edit(|c| set_f32(c, "f", 0, f32::NAN))),
        ("f-large", "v1t", edit(|c| set_f32(c, "f", 0, 1e30))),
        (
            "beta-infinite",
            "v1t",
            edit(|c| set_f32(c, "beta", 1, f32::INFINITY)),
        ),
        (
            "row-max-negative",
            "v1t",
            edit(|c| set_f32(c, "row_max", 0, -1.0)),
        ),
        (
            "row-max-nan",
            "v1t",
            edit(|c| set_f32(c, "row_max", 3, f32::NAN)),
        ),
        ("h-nan", "v1t", edit(|c| set_f32(c, "h", 0, f32::NAN))),
        (
            "shift-outside",
            "v1t",
            edit(|c| c.section_mut("row_shift")[..4].copy_from_slice(&7u32.to_le_bytes())),
        ),
        (
            "exit-u-nan",
            "v1t",
            edit(|c| set_f32(c, "exit_u", 0, f32::NAN)),
        ),
        (
            "exit-v-infinite",
            "v1t",
            edit(|c| set_f32(c, "exit_v", 2, f32::INFINITY)),
        ),
        ("w-negative", "v1n", edit(|c| set_f32(c, "w", 0, -1.0))),
        ("h-nan-nmf", "v1n", edit(|c| set_f32(c, "h", 4, f32::NAN))),
        ("scale-zero", "v1n", edit(|c| set_f32(c, "scale", 0, 0.0))),
        (
            "scale-negative",
            "v2n",
            edit(|c| set_f32(c, "scale", 1, -2.0)),
        ),
        ("predictor-7", "v2t", edit(|c| section(c, "f").filter = 7)),
        (
            "f-code-huge",
            "v2t",
            edit(|c| set_codes(c, "f", &|q| q[0] = 1 << 31)),
        ),
        (
            "f-code-limit",
            "v2t",
            edit(|c| set_codes(c, "f", &|q| q[0] = 1 << 30)),
        ),
        (
            "h-code-negative-huge",
            "v2t",
            edit(|c| set_codes(c, "h", &|q| q[1] = -(1 << 40))),
        ),
        (
            "beta-sums-huge",
            "v2t",
            edit(|c| {
                set_codes(c, "beta", &|q| {
                    // channel differences whose sums leave ±2^30
                    for v in q.iter_mut() {
                        *v = 1 << 29;
                    }
                })
            }),
        ),
        (
            "exit-u-code-huge",
            "v2t",
            edit(|c| set_codes(c, "exit_u", &|q| q[2] = 1 << 33)),
        ),
        (
            "row-max-code-inf",
            "v2t",
            edit(|c| set_codes(c, "row_max", &|q| q.fill(0xFF00))),
        ),
        (
            "row-max-code-negative",
            "v2t",
            edit(|c| set_codes(c, "row_max", &|q| q[0] = -1)),
        ),
        (
            "row-max-zero",
            "v2t",
            edit(|c| set_codes(c, "row_max", &|q| q.fill(0))),
        ),
        (
            "shift-code-outside",
            "v2t",
            edit(|c| set_codes(c, "row_shift", &|q| q[1] = 7)),
        ),
        (
            "shift-code-negative",
            "v2t",
            edit(|c| set_codes(c, "row_shift", &|q| q[0] = -1)),
        ),
        (
            "residual-wraps",
            "v2t",
            edit(|c| set_codes(c, "f", &|q| q[0] = i64::MIN)),
        ),
        (
            "w-code-negative",
            "v2n",
            edit(|c| set_codes(c, "w", &|q| q[0] = -1)),
        ),
        (
            "w-code-huge",
            "v2n",
            edit(|c| set_codes(c, "w", &|q| q[3] = (1 << 30) + 1)),
        ),
        (
            "row-exp-256",
            "v2t",
            edit(|c| with_row_exp(c, 1, &|q| q[0] = 256)),
        ),
        (
            "row-exp-count",
            "v2t",
            edit(|c| with_row_exp(c, 2, &|q| q[0] = 1)),
        ),
        (
            "row-exp-negative",
            "v2t",
            edit(|c| with_row_exp(c, 1, &|q| q[0] = -1)),
        ),
        (
            "row-exp-fine",
            "v2t",
            edit(|c| {
                with_row_exp(c, 2, &|q| {
                    q[0] = 3;
                    q[5] = 255;
                })
            }),
        ),
        (
            "duplicate-section",
            "v1t",
            edit(|c| {
                let first = c.sections.remove(0);
                let copy = common::forge::Section {
                    name: first.name.clone(),
                    elem: first.elem,
                    filter: 0,
                    raw: clone_raw(&first.raw),
                };
                c.sections.insert(0, first);
                c.sections.insert(1, copy);
            }),
        ),
        ("misordered", "v2t", edit(|c| c.sections.swap(0, 1))),
        (
            "renamed",
            "v1t",
            edit(|c| section(c, "beta").name = "betb".into()),
        ),
        ("missing-section", "v2n", edit(|c| _ = c.sections.remove(1))),
        (
            "extra-section",
            "v1t",
            edit(|c| {
                let raw = clone_raw(&c.sections[0].raw);
                c.sections.push(common::forge::Section {
                    name: "zz".into(),
                    elem: 1,
                    filter: 0,
                    raw,
                });
            }),
        ),
        ("element-f64", "v1t", edit(|c| section(c, "f").elem = 2)),
        (
            "element-float-code",
            "v2t",
            edit(|c| section(c, "f").elem = 1),
        ),
        ("element-unknown", "v1t", edit(|c| section(c, "f").elem = 9)),
        (
            "zstd-bomb",
            "v1t",
            edit(|c| section(c, "beta").raw = Raw::Zeros(1 << 31)),
        ),
        (
            "overlong-frame",
            "v2t",
            edit(|c| {
                let sec = section(c, "f");
                let Raw::Bytes(b) = &sec.raw else {
                    unreachable!()
                };
                let claimed = b.len();
                let mut more = b.clone();
                more.resize(claimed + (64 << 20), 0);
                sec.raw = Raw::Overlong {
                    bytes: more,
                    claimed,
                };
            }),
        ),
    ]
}

fn clone_raw(raw: &Raw) -> Raw {
    match raw {
        Raw::Bytes(b) => Raw::Bytes(b.clone()),
        _ => unreachable!(),
    }
}

/// Gives a version-2 tucker file a `row_exp` section (after beta), its
/// header `refined_rows` = `count`.
fn with_row_exp(c: &mut Container, count: u64, codes: &dyn Fn(&mut Vec<i64>)) {
    if !c.sections.iter().any(|s| s.name == "row_exp") {
        let at = c.sections.iter().position(|s| s.name == "beta").unwrap() + 1;
        let rows = (c.header["shape"][0].as_u64().unwrap() * c.header["shape"][1].as_u64().unwrap())
            as usize;
        c.sections.insert(
            at,
            common::forge::Section {
                name: "row_exp".into(),
                elem: 4,
                filter: 0,
                raw: Raw::Bytes(vec![0; rows]),
            },
        );
    }
    c.header["quantization"]["refined_rows"] = json!(count);
    set_codes(c, "row_exp", codes);
}

fn byte_cases() -> Vec<(&'static str, &'static str, Bytes)> {
    vec![
        (
            "trailing-bytes",
            "v1t",
            bytes(|c| [c.build(false), vec![0]].concat()),
        ),
        (
            "truncated",
            "v2t",
            bytes(|c| {
                let b = c.build(false);
                b[..b.len() - 9].to_vec()
            }),
        ),
        (
            "magic",
            "v1t",
            bytes(|c| {
                let mut b = c.build(false);
                b[1] = b'X';
                b
            }),
        ),
        (
            "header-checksum",
            "v2t",
            bytes(|c| {
                let mut b = c.build(false);
                b[40] ^= 1;
                b
            }),
        ),
        (
            "payload-checksum",
            "v1n",
            bytes(|c| {
                let mut b = c.build(false);
                let n = b.len();
                b[n - 2] ^= 0x10;
                b
            }),
        ),
        (
            "preamble-only",
            "v1t",
            bytes(|c| c.build(false)[..32].to_vec()),
        ),
        ("short", "v1t", bytes(|c| c.build(false)[..10].to_vec())),
        ("raw-codec", "v2t", bytes(|c| c.build(true))),
        ("codec-7", "v1t", bytes(|c| codec_of(c.build(false), 7))),
        (
            "sections-many",
            "v1t",
            bytes(|c| count_of(c.build(false), 65)),
        ),
        (
            "claims-8000x8000",
            "v1t",
            bytes(|c| claiming(c, 8000, 8000)),
        ),
        (
            "claims-2x3000000",
            "v2t",
            bytes(|c| claiming(c, 2, 3_000_000)),
        ),
    ]
}

/// A container's bytes with the first section's codec byte set to `codec`
/// (and the header checksum made right again).
fn codec_of(mut b: Vec<u8>, codec: u8) -> Vec<u8> {
    let header_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    b[32 + header_len + 17] = codec;
    rechecksum(b)
}

fn count_of(mut b: Vec<u8>, count: u32) -> Vec<u8> {
    b[16..20].copy_from_slice(&count.to_le_bytes());
    rechecksum(b)
}

fn rechecksum(mut b: Vec<u8>) -> Vec<u8> {
    let header_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let count = u32::from_le_bytes(b[16..20].try_into().unwrap()) as usize;
    let end = (32 + header_len + 64 * count).min(b.len());
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(&b[..24]);
    h.update(&b[32..end]);
    b[24..32].copy_from_slice(&h.digest().to_le_bytes());
    b
}

/// The model claiming h x w light points, its per-row sections zeros.
fn claiming(c: &Container, h: u64, w: u64) -> Vec<u8> {
    let mut c = Container {
        major: c.major,
        header: c.header.clone(),
        sections: c
            .sections
            .iter()
            .map(|s| common::forge::Section {
                name: s.name.clone(),
                elem: s.elem,
                filter: s.filter,
                raw: clone_raw(&s.raw),
            })
            .collect(),
    };
    let old = c.header["shape"][0].as_u64().unwrap() * c.header["shape"][1].as_u64().unwrap();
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

/// Runs the package's probe on `path`; (what it printed, its peak bytes).
fn probe(path: &Path, theirs: &Path) -> (Value, u64) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let m = measured_command(
        Command::new("python3")
            .arg("-c")
            .arg(PROBE)
            .arg(path)
            .arg(theirs)
            .env("PYTHONPATH", &repo),
    );
    assert_eq!(
        m.code,
        Some(0),
        "{}: the package raised something other than FormatError:\n{}",
        path.display(),
        m.stderr
    );
    let said: Value = serde_json::from_str(&m.stdout)
        .unwrap_or_else(|e| panic!("{}: {e}: {}", path.display(), m.stdout));
    (said, m.peak_bytes)
}

#[test]
fn the_package_refuses_exactly_what_the_command_line_refuses() {
    common::require_python_decoder();
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| tmp.path().join(name);
    common::cli::simulate("veined-marble", &s(&p("d.npy")), 10, 7);
    let bases: [(&str, &[&str]); 4] = [
        (
            "v1t",
            &[
                "-T",
                "3",
                "-P",
                "2",
                "--exit-terms",
                "3",
                "--quantize",
                "off",
            ],
        ),
        ("v2t", &["-T", "3", "-P", "2", "--exit-terms", "3"]),
        ("v1n", &["--method", "nmf", "-T", "2", "--quantize", "off"]),
        ("v2n", &["--method", "peers", "-T", "2"]),
    ];
    let mut files: Vec<(String, PathBuf)> = Vec::new();
    let mut base = std::collections::HashMap::new();
    for (name, opts) in bases {
        let model = p(&format!("{name}.sssf"));
        let mut args = vec![
            "compress".to_string(),
            s(&p("d.npy")),
            "-o".into(),
            s(&model),
            "-q".into(),
        ];
        args.extend(opts.iter().map(|o| o.to_string()));
        ok(&run(&args.iter().map(String::as_str).collect::<Vec<_>>()));
        base.insert(name, Container::parse(&std::fs::read(&model).unwrap()));
        files.push((name.to_string(), model));
    }
    let mut write = |name: &str, b: Vec<u8>| {
        let path = p(&format!("{name}.sssf"));
        std::fs::write(&path, b).unwrap();
        files.push((name.to_string(), path));
    };
    for (name, from, forge) in header_cases().into_iter().chain(section_cases()) {
        let mut c = Container::parse(&base[from].build(false));
        forge(&mut c);
        write(name, c.build(false));
    }
    for (name, from, forge) in text_cases().into_iter().chain(byte_cases()) {
        write(name, forge(&base[from]));
    }
    // what is not a regular file, or not there
    let fifo = p("fifo.sssf");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    std::fs::create_dir(p("folder.sssf")).unwrap();
    std::fs::write(p("empty.sssf"), b"").unwrap();
    for (name, path) in [
        ("fifo", fifo),
        ("folder", p("folder.sssf")),
        ("empty", p("empty.sssf")),
        ("missing", p("missing.sssf")),
        ("dev-zero", PathBuf::from("/dev/zero")),
        ("dev-urandom", PathBuf::from("/dev/urandom")),
        ("dataset", p("d.npy")),
    ] {
        files.push((name.to_string(), path));
    }
    let (mut opened, mut refused) = (Vec::new(), Vec::new());
    for (name, path) in &files {
        let theirs = p(&format!("{name}.decoded.npy"));
        let cli = measured(&["decode", &s(path), "-o", &s(&theirs), "-q"]);
        assert!(
            matches!(cli.code, Some(0 | 1)),
            "{name}: sssfactor decode: {:?} {}",
            cli.code,
            cli.stderr
        );
        assert!(!cli.stderr.contains("panicked"), "{name}: {}", cli.stderr);
        let (said, peak) = probe(path, &theirs);
        assert!(
            peak < MOST,
            "{name}: the package peaked at {} MiB",
            peak >> 20
        );
        match (cli.code, said.get("refused")) {
            (Some(0), None) => {
                assert_eq!(
                    said["same"], true,
                    "{name}: decoded to other bits than the command line's"
                );
                opened.push(name.as_str());
            }
            (Some(1), Some(why)) => {
                let why = why.as_str().unwrap();
                assert!(
                    why.starts_with(&s(path)),
                    "{name}: the message does not name the file: {why}"
                );
                assert_eq!(said["path"], json!(s(path)), "{name}");
                refused.push(name.as_str());
            }
            (code, _) => panic!(
                "{name}: sssfactor decode exits {code:?} ({}), the package says {said}",
                cli.stderr.trim()
            ),
        }
    }
    eprintln!(
        "read by both: {opened:?}\nrefused by both: {} files",
        refused.len()
    );
    // the suite reaches both outcomes, and most files are refused
    assert!(
        opened.len() >= 8 && refused.len() >= 90,
        "{} opened, {} refused",
        opened.len(),
        refused.len()
    );
}
