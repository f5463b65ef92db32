//! Hostile correction layers (docs/format.md, "The correction layer"),
//! built from `v2c`, a quantized tucker file with exit terms and a
//! correction layer, every checksum right: a bound or step no writer
//! makes, blocks that do not cover the frames, frames that are not zstd,
//! decompress to more than their block, or hold a width or predictor no
//! reader knows, and a layer on a method that has none.

use std::collections::HashMap;

use super::forge::Container;
use super::forgeries::edit_header;

/// (name, JSON pointer, new value as JSON text).
const HEADER_EDITS: &[(&str, &str, &str)] = &[
    ("corr-step-over", "/correction/step", "1.0"),
    ("corr-step-zero", "/correction/step", "0.0"),
    ("corr-eps-negative", "/correction/max_abs_error", "-1e-4"),
    ("corr-eps-missing", "/correction/max_abs_error", "-"),
    ("corr-block-zero", "/correction/block_rows", "0"),
    ("corr-block-other", "/correction/block_rows", "7"),
    ("corr-bytes-more", "/correction/data_bytes", "1000000"),
    (
        "corr-bytes-huge",
        "/correction/data_bytes",
        "18446744073709551615",
    ),
    ("corr-bytes-float", "/correction/data_bytes", "10.5"),
];

/// A frame of `raw` bytes (a width byte, a predictor byte, the planes).
fn frame(raw: &[u8]) -> Vec<u8> {
    zstd::bulk::compress(raw, 3).unwrap()
}

/// `c`'s correction layer replaced by `frames`, one per block, the index
/// and the header's byte count made to match.
fn with_frames(c: &mut Container, frames: &[Vec<u8>]) {
    let index: Vec<u8> = frames
        .iter()
        .flat_map(|f| (f.len() as u64).to_le_bytes())
        .collect();
    let data: Vec<u8> = frames.concat();
    c.header["correction"]["data_bytes"] = data.len().into();
    *c.section_mut("corr_index") = index;
    *c.section_mut("corr_data") = data;
}

/// Every correction forgery: (name, bytes).
pub fn all(bases: &HashMap<&str, Container>) -> Vec<(String, Vec<u8>)> {
    let base = &bases["v2c"];
    let blocks = base.header["correction"]["block_rows"].as_u64().unwrap();
    let s: Vec<u64> = (0..5)
        .map(|i| base.header["shape"][i].as_u64().unwrap())
        .collect();
    let rows = s[0] * s[1];
    assert!(blocks >= rows, "the base has one block");
    let values = (rows * s[2] * s[3] * s[4]) as usize;
    let mut out = Vec::new();
    let mut forge = |name: &str, edit: &dyn Fn(&mut Container)| {
        let mut c = base.clone();
        edit(&mut c);
        out.push((name.to_string(), c.build(false)));
    };
    for &(name, pointer, value) in HEADER_EDITS {
        forge(name, &|c| edit_header(c, pointer, value));
    }
    let planes = |width: u8, pred: u8, len: usize| {
        let mut raw = vec![width, pred];
        raw.resize(2 + len, 0);
        raw
    };
    forge("corr-garbage", &|c| {
        let n = c.section_mut("corr_data").len();
        *c.section_mut("corr_data") = (0..n).map(|i| (i * 37 + 11) as u8).collect();
    });
    forge("corr-index-past", &|c| {
        let mut index = c.section_mut("corr_index").clone();
        let n = u64::from_le_bytes(index[..8].try_into().unwrap()) + 1;
        index[..8].copy_from_slice(&n.to_le_bytes());
        *c.section_mut("corr_index") = index;
    });
    forge("corr-bomb", &|c| {
        with_frames(c, &[frame(&vec![0u8; 64 << 20])])
    });
    forge("corr-short", &|c| {
        with_frames(c, &[frame(&planes(1, 0, values - 1))])
    });
    forge("corr-width-3", &|c| {
        with_frames(c, &[frame(&planes(3, 0, 3 * values))])
    });
    forge("corr-predictor-9", &|c| {
        with_frames(c, &[frame(&planes(1, 9, values))])
    });
    forge("corr-code-huge", &|c| {
        let mut raw = planes(4, 0, 4 * values);
        raw[2 + 3 * values] = 0xFF; // the first code's top byte: beyond ±2^30
        with_frames(c, &[frame(&raw)])
    });
    forge("corr-not-zstd", &|c| with_frames(c, &[vec![1, 2, 3, 4, 5]]));
    // a layer whose codes are all legal: opened by both, the same bits
    forge("corr-valid-left", &|c| {
        let mut raw = planes(1, 1, values);
        raw[2 + values / 2] = 3;
        with_frames(c, &[frame(&raw)])
    });
    // the layouts (the width byte's high nibble): an unknown one, a sparse
    // frame with a code fewer than its bitmap marks, and legal frames of
    // both offset-major layouts, read the same by both
    forge("corr-layout-3", &|c| {
        with_frames(c, &[frame(&planes(0x31, 0, values))])
    });
    let bitmap = |marked: &[usize]| {
        let mut bits = vec![0u8; values.div_ceil(8)];
        for &j in marked {
            bits[j / 8] |= 1 << (j % 8);
        }
        bits
    };
    forge("corr-sparse-short", &|c| {
        let mut raw = vec![0x21, 0];
        raw.extend(bitmap(&[1, 5, values - 1]));
        raw.extend([4, 6]);
        with_frames(c, &[frame(&raw)])
    });
    forge("corr-valid-sparse", &|c| {
        let mut raw = vec![0x21, 1];
        raw.extend(bitmap(&[0, 7, values / 2, values - 1]));
        raw.extend([3, 4, 5, 6]);
        with_frames(c, &[frame(&raw)])
    });
    forge("corr-valid-offsets", &|c| {
        let mut raw = planes(0x11, 2, values);
        raw[2 + values / 3] = 5;
        with_frames(c, &[frame(&raw)])
    });
    // a layer on the nmf method (which has none)
    let mut c = bases["v2n"].clone();
    c.header["correction"] = base.header["correction"].clone();
    c.sections.extend(
        base.sections
            .iter()
            .filter(|s| s.name.starts_with("corr_"))
            .cloned(),
    );
    out.push(("corr-on-peers".into(), c.build(false)));
    out
}
