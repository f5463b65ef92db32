//! A correction block's frame (docs/format.md, "A block's frame"): the
//! codes zigzagged, in the narrowest width that holds them, byte-shuffled,
//! in one of three layouts (row after row; offset-major; offset-major with
//! the zero codes left out behind a bitmap), one zstd frame; nothing at all
//! for a block of zeros over the model.

use crate::quant::predict::{unzigzag, zigzag};

/// The largest code magnitude a block holds: |code| · step stays within
/// the data's range long before, and a zigzagged code fits a u32.
pub const MAX_CODE: i64 = 1 << 30;

/// How a block predicts each value before its code corrects it
/// (docs/format.md): from the model, or from the block's own decoded rows
/// at the same offset and channel: the light to the left (ix − 1), above
/// (iy − 1), both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Predictor {
    /// The model's value.
    Model = 0,
    /// The row to the left, else the row above, else the model.
    Left = 1,
    /// left + above − above-left where all three are in the block (a block
    /// need not start a light-grid row); else as `Left`.
    Lorenzo = 2,
    /// (left + above) / 2 where both are in the block; else as `Left`.
    Average = 3,
}

impl Predictor {
    pub const ALL: [Predictor; 4] = [
        Predictor::Model,
        Predictor::Left,
        Predictor::Lorenzo,
        Predictor::Average,
    ];
}

/// The zstd level of a block. Measured on the marble preset's residuals at
/// ε = 3e-4 (blocks of 2^18 codes): level 9 305 KB in 0.08 s, 12 291 KB
/// in 0.35 s, 19 258 KB in 1.8 s; 9 keeps the pass near the speed of a
/// read.
const LEVEL: i32 = 9;

/// How a frame orders its codes (the width byte's high nibble). The
/// offset-major layouts put each offset's and channel's codes over the
/// block's lights side by side, where a model's errors repeat (SZ3
/// compresses these data 1.5-2x better in that order too); the sparse one
/// leaves the zero codes out behind a bitmap of the nonzero ones, which
/// most codes of a loose bound are. On path-traced captures at 1% to 0.1%
/// of the peak the frames took 12-30% fewer bytes than row after row,
/// on the marble preset 21-28%, on veined-marble's noise 2%.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Row after row, each row's values in `[dy][dx][c]` order.
    Rows = 0,
    /// Value k of every row (k = 0 .. row_len), rows in order.
    Offsets = 1,
    /// As `Offsets`, only the nonzero codes, after a bitmap of which are.
    Sparse = 2,
}

impl Layout {
    pub const ALL: [Layout; 3] = [Layout::Rows, Layout::Offsets, Layout::Sparse];
}

/// One block's frame: nothing for a block of zeros predicted by the model;
/// else a zstd frame of a width byte (w = 1, 2 or 4, the narrowest that
/// holds every zigzagged code, plus 16 × the layout), the predictor's byte,
/// and the codes (rows of `row_len` values) zigzagged, as w-byte
/// little-endian integers, byte-shuffled (all first bytes, then all second
/// bytes, ...), the sparse layout's after its bitmap. The layout is the one
/// whose frame is smallest at a zstd level-1 trial (`rows_trial`, the
/// row-after-row one's where the caller has it from [`trial_len`]); where
/// that is not row after row, the row-after-row frame is kept if it is no
/// larger at the final level (so no block is larger than before the
/// layouts).
pub fn encode_frame(
    pred: Predictor,
    codes: &[i32],
    row_len: usize,
    rows_trial: Option<usize>,
) -> Vec<u8> {
    let by_rows: Vec<u32> = codes.iter().map(|&q| zigzag(q as i64) as u32).collect();
    let top = by_rows.iter().copied().max().unwrap_or(0);
    if top == 0 && pred == Predictor::Model {
        return Vec::new();
    }
    let by_offsets = transposed(&by_rows, row_len);
    let raws = [
        content(pred, top, &by_rows, Layout::Rows),
        content(pred, top, &by_offsets, Layout::Offsets),
        content(pred, top, &by_offsets, Layout::Sparse),
    ];
    let trial = |l: usize| match (l, rows_trial) {
        (0, Some(known)) => known,
        _ => compress(&raws[l], 1).len(),
    };
    let best = (0..raws.len())
        .min_by_key(|&l| trial(l))
        .expect("three layouts");
    let frame = compress(&raws[best], LEVEL);
    if best == 0 {
        return frame;
    }
    let rows = compress(&raws[0], LEVEL);
    if rows.len() <= frame.len() {
        rows
    } else {
        frame
    }
}

/// The bytes of a row-after-row frame at zstd's level 1 (a trial: how
/// predictors are compared).
pub fn trial_len(pred: Predictor, codes: &[i32]) -> usize {
    let z: Vec<u32> = codes.iter().map(|&q| zigzag(q as i64) as u32).collect();
    let top = z.iter().copied().max().unwrap_or(0);
    if top == 0 && pred == Predictor::Model {
        return 0;
    }
    compress(&content(pred, top, &z, Layout::Rows), 1).len()
}

fn compress(raw: &[u8], level: i32) -> Vec<u8> {
    zstd::bulk::compress(raw, level).expect("zstd compresses into memory")
}

/// `z` (rows of `row_len`) value-major: value k of every row, rows in
/// order, for each k; by tiles, so that both sides stay in cache.
fn transposed(z: &[u32], row_len: usize) -> Vec<u32> {
    const TILE: usize = 32;
    let row_len = row_len.max(1);
    let rows = z.len() / row_len;
    let mut out = vec![0u32; z.len()];
    for i0 in (0..rows).step_by(TILE) {
        for k0 in (0..row_len).step_by(TILE) {
            for i in i0..(i0 + TILE).min(rows) {
                for k in k0..(k0 + TILE).min(row_len) {
                    out[k * rows + i] = z[i * row_len + k];
                }
            }
        }
    }
    out
}

/// A frame's content before zstd: the width and layout byte, the
/// predictor's, then `z` (the zigzagged codes in the layout's order; the
/// sparse layout's bitmap, then its nonzero ones), byte-shuffled.
fn content(pred: Predictor, top: u32, z: &[u32], layout: Layout) -> Vec<u8> {
    let width = match top {
        0..=0xFF => 1usize,
        0x100..=0xFFFF => 2,
        _ => 4,
    };
    let mut raw = Vec::with_capacity(2 + z.len() * width);
    raw.push(width as u8 | (layout as u8) << 4);
    raw.push(pred as u8);
    let sparse: Vec<u32>;
    let values = match layout {
        Layout::Sparse => {
            let mut bitmap = vec![0u8; z.len().div_ceil(8)];
            for (j, _) in z.iter().enumerate().filter(|(_, v)| **v != 0) {
                bitmap[j / 8] |= 1 << (j % 8);
            }
            raw.extend_from_slice(&bitmap);
            sparse = z.iter().copied().filter(|&v| v != 0).collect();
            &sparse[..]
        }
        _ => z,
    };
    for byte in 0..width {
        raw.extend(values.iter().map(|&v| (v >> (8 * byte)) as u8));
    }
    raw
}

/// A frame of one layout (the tests' way to reach each).
#[cfg(test)]
fn encode_at(
    pred: Predictor,
    codes: &[i32],
    row_len: usize,
    layout: Layout,
    level: i32,
) -> Vec<u8> {
    let z: Vec<u32> = codes.iter().map(|&q| zigzag(q as i64) as u32).collect();
    let top = z.iter().copied().max().unwrap_or(0);
    if top == 0 && pred == Predictor::Model {
        return Vec::new();
    }
    let ordered = match layout {
        Layout::Rows => z,
        _ => transposed(&z, row_len),
    };
    compress(&content(pred, top, &ordered, layout), level)
}

/// The predictor and `len` codes (rows of `row_len`) of a frame
/// [`encode_frame`] wrote, row after row; an error says what is wrong with
/// a forged one (its content is bounded by `len` before it is
/// decompressed).
pub fn decode_frame(
    frame: &[u8],
    len: usize,
    row_len: usize,
) -> std::result::Result<(Predictor, Vec<i32>), String> {
    if frame.is_empty() {
        return Ok((Predictor::Model, vec![0; len]));
    }
    let bitmap_len = len.div_ceil(8);
    let most = 2 + len * 4 + bitmap_len;
    let raw = zstd::bulk::decompress(frame, most)
        .map_err(|e| format!("not a zstd frame of at most {most} bytes ({e})"))?;
    let first = raw.first().copied().unwrap_or(0);
    let (width, layout) = ((first & 0x0F) as usize, first >> 4);
    let layout = *Layout::ALL
        .get(layout as usize)
        .ok_or_else(|| format!("unknown layout {layout} (width byte {first})"))?;
    if !matches!(width, 1 | 2 | 4) || raw.len() < 2 {
        return Err(format!(
            "{} bytes of width {width}, not 1, 2 or 4",
            raw.len()
        ));
    }
    let pred = *Predictor::ALL
        .get(raw[1] as usize)
        .ok_or_else(|| format!("unknown predictor {}", raw[1]))?;
    let (count, planes, bitmap) = match layout {
        Layout::Sparse => {
            let Some((bitmap, planes)) = raw[2..].split_at_checked(bitmap_len) else {
                return Err(format!(
                    "{} bytes, fewer than a bitmap of {len} codes",
                    raw.len()
                ));
            };
            if !len.is_multiple_of(8) && bitmap[bitmap_len - 1] >> (len % 8) != 0 {
                return Err(format!("the bitmap marks codes past the block's {len}"));
            }
            let count = bitmap.iter().map(|b| b.count_ones() as usize).sum();
            (count, planes, Some(bitmap))
        }
        _ => (len, &raw[2..], None),
    };
    if planes.len() != count * width {
        return Err(format!(
            "{} bytes of width {width}, not 2 + {} + {count} codes",
            raw.len(),
            raw.len() - 2 - planes.len()
        ));
    }
    let values = unshuffle(planes, count, width)?;
    // the codes in the layout's order, then row after row
    let ordered = match bitmap {
        Some(bitmap) => {
            let mut all = vec![0i32; len];
            let mut next = values.into_iter();
            for (j, v) in all.iter_mut().enumerate() {
                if bitmap[j / 8] >> (j % 8) & 1 == 1 {
                    *v = next.next().expect("as many codes as the bitmap marks");
                }
            }
            all
        }
        None => values,
    };
    Ok((
        pred,
        match layout {
            Layout::Rows => ordered,
            _ => {
                if row_len == 0 || !len.is_multiple_of(row_len) {
                    return Err(format!("{len} codes are not rows of {row_len}"));
                }
                let rows = len / row_len;
                let mut out = vec![0i32; len];
                for (k, column) in ordered.chunks_exact(rows.max(1)).enumerate() {
                    for (i, &q) in column.iter().enumerate() {
                        out[i * row_len + k] = q;
                    }
                }
                out
            }
        },
    ))
}

/// `count` codes of `width` bytes from their byte planes, unzigzagged.
fn unshuffle(planes: &[u8], count: usize, width: usize) -> std::result::Result<Vec<i32>, String> {
    // one loop per width, each byte plane read in order (the compiler
    // vectorizes them); only 4-byte codes can reach past MAX_CODE
    let un = |z: u32| unzigzag(z as u64) as i32;
    Ok(match width {
        1 => planes.iter().map(|&b| un(b as u32)).collect(),
        2 => {
            let (lo, hi) = planes.split_at(count);
            lo.iter()
                .zip(hi)
                .map(|(&l, &h)| un(l as u32 | (h as u32) << 8))
                .collect()
        }
        _ => {
            let (p0, rest) = planes.split_at(count);
            let (p1, rest) = rest.split_at(count);
            let (p2, p3) = rest.split_at(count);
            let mut out = Vec::with_capacity(count);
            for (i, (((&a, &b), &c), &d)) in p0.iter().zip(p1).zip(p2).zip(p3).enumerate() {
                let z = u32::from_le_bytes([a, b, c, d]);
                let q = unzigzag(z as u64);
                if q.abs() > MAX_CODE {
                    return Err(format!("code {q} at {i} is beyond ±2^30"));
                }
                out.push(q as i32);
            }
            out
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_at_every_width_and_layout() {
        let row_len = 8;
        for top in [0i32, 3, 127, 128, 300, 40_000, 1 << 30] {
            // a sparse block (most codes 0) and a dense one
            for every in [1usize, 13] {
                let codes: Vec<i32> = (0..1000)
                    .map(|i| match i % every == 0 {
                        false => 0,
                        true if i % 7 == 0 => -top,
                        true => ((i % 5) as i64 * top as i64 / 5) as i32,
                    })
                    .collect();
                for pred in [Predictor::Model, Predictor::Average] {
                    for layout in Layout::ALL {
                        let frame = encode_at(pred, &codes, row_len, layout, 3);
                        assert_eq!(frame.is_empty(), top == 0 && pred == Predictor::Model);
                        assert_eq!(
                            decode_frame(&frame, codes.len(), row_len).unwrap(),
                            (pred, codes.clone()),
                            "{top} {every} {layout:?}"
                        );
                        // a frame read as another length is refused, not misread
                        if !frame.is_empty() {
                            assert!(decode_frame(&frame, codes.len() - row_len, row_len).is_err());
                            assert!(decode_frame(&frame, codes.len() + row_len, row_len).is_err());
                        }
                    }
                    let chosen = encode_frame(pred, &codes, row_len, None);
                    assert_eq!(
                        decode_frame(&chosen, codes.len(), row_len).unwrap(),
                        (pred, codes.clone())
                    );
                }
            }
        }
    }

    #[test]
    fn the_smallest_layout_is_chosen() {
        // rows of one repeated code per offset: offset-major runs
        let row_len = 16;
        let codes: Vec<i32> = (0..4096)
            .map(|i| ((i % row_len) as i32 * 37) % 11 - 5)
            .collect();
        let chosen = encode_frame(Predictor::Model, &codes, row_len, None).len();
        let least = Layout::ALL
            .iter()
            .map(|&l| encode_at(Predictor::Model, &codes, row_len, l, LEVEL).len())
            .min()
            .unwrap();
        assert!(chosen <= least + least / 10, "{chosen} against {least}");
        // and never larger than row after row at the final level
        let rows = encode_at(Predictor::Model, &codes, row_len, Layout::Rows, LEVEL).len();
        assert!(chosen <= rows, "{chosen} against {rows} row after row");
    }
}
