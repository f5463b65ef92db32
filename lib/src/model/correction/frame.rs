//! A correction block's frame (docs/format.md, "A block's frame"): the
//! codes zigzagged, in the narrowest width that holds them, byte-shuffled,
//! one zstd frame; nothing at all for a block of zeros over the model.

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

/// One block's frame: nothing for a block of zeros predicted by the model;
/// else a zstd frame of a width byte w (1, 2 or 4: the narrowest that
/// holds every zigzagged code), the predictor's byte, and the zigzagged
/// codes as w-byte little-endian integers, byte-shuffled (all first bytes,
/// then all second bytes, ...).
pub fn encode_frame(pred: Predictor, codes: &[i32]) -> Vec<u8> {
    encode_at(pred, codes, LEVEL)
}

/// The bytes of [`encode_frame`]'s frame at zstd's level 1 (a trial: how
/// predictors are compared).
pub fn trial_len(pred: Predictor, codes: &[i32]) -> usize {
    encode_at(pred, codes, 1).len()
}

fn encode_at(pred: Predictor, codes: &[i32], level: i32) -> Vec<u8> {
    let z: Vec<u32> = codes.iter().map(|&q| zigzag(q as i64) as u32).collect();
    let top = z.iter().copied().max().unwrap_or(0);
    if top == 0 && pred == Predictor::Model {
        return Vec::new();
    }
    let width = match top {
        0..=0xFF => 1usize,
        0x100..=0xFFFF => 2,
        _ => 4,
    };
    let mut raw = Vec::with_capacity(2 + z.len() * width);
    raw.push(width as u8);
    raw.push(pred as u8);
    for byte in 0..width {
        raw.extend(z.iter().map(|&v| (v >> (8 * byte)) as u8));
    }
    zstd::bulk::compress(&raw, level).expect("zstd compresses into memory")
}

/// The predictor and `len` codes of a frame [`encode_frame`] wrote; an
/// error says what is wrong with a forged one (its content is bounded by
/// `len` before it is decompressed).
pub fn decode_frame(
    frame: &[u8],
    len: usize,
) -> std::result::Result<(Predictor, Vec<i32>), String> {
    if frame.is_empty() {
        return Ok((Predictor::Model, vec![0; len]));
    }
    let most = 2 + len * 4;
    let raw = zstd::bulk::decompress(frame, most)
        .map_err(|e| format!("not a zstd frame of at most {most} bytes ({e})"))?;
    let width = raw.first().copied().unwrap_or(0) as usize;
    if !matches!(width, 1 | 2 | 4) || raw.len() != 2 + len * width {
        return Err(format!(
            "{} bytes of width {width}, not 2 + {len} codes of width 1, 2 or 4",
            raw.len()
        ));
    }
    let pred = *Predictor::ALL
        .get(raw[1] as usize)
        .ok_or_else(|| format!("unknown predictor {}", raw[1]))?;
    let planes = &raw[2..];
    // one loop per width, each byte plane read in order (the compiler
    // vectorizes them); only 4-byte codes can reach past MAX_CODE
    let un = |z: u32| unzigzag(z as u64) as i32;
    let out: Vec<i32> = match width {
        1 => planes.iter().map(|&b| un(b as u32)).collect(),
        2 => {
            let (lo, hi) = planes.split_at(len);
            lo.iter()
                .zip(hi)
                .map(|(&l, &h)| un(l as u32 | (h as u32) << 8))
                .collect()
        }
        _ => {
            let (p0, rest) = planes.split_at(len);
            let (p1, rest) = rest.split_at(len);
            let (p2, p3) = rest.split_at(len);
            let mut out = Vec::with_capacity(len);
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
    };
    Ok((pred, out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_at_every_width() {
        for top in [0i32, 3, 127, 128, 300, 40_000, 1 << 30] {
            let codes: Vec<i32> = (0..1000)
                .map(|i| {
                    if i % 7 == 0 {
                        -top
                    } else {
                        ((i % 5) as i64 * top as i64 / 5) as i32
                    }
                })
                .collect();
            let frame = encode_frame(Predictor::Model, &codes);
            assert_eq!(frame.is_empty(), top == 0);
            assert_eq!(
                decode_frame(&frame, codes.len()).unwrap(),
                (Predictor::Model, codes.clone())
            );
            let frame = encode_frame(Predictor::Average, &codes);
            assert_eq!(
                decode_frame(&frame, codes.len()).unwrap(),
                (Predictor::Average, codes.clone())
            );
            // a frame read as another length is refused, not misread
            if top != 0 {
                assert!(decode_frame(&frame, codes.len() - 1).is_err());
                assert!(decode_frame(&frame, codes.len() + 1).is_err());
            }
        }
    }
}
