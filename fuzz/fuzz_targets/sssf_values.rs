//! Section values no writer makes, behind valid checksums: the fuzzer's
//! bytes overwrite values of a small model's sections (any bit pattern:
//! NaN, infinities, negatives, shifts outside the window), the file is
//! written by the library's own writer, and the reader must refuse it by
//! name or open a model whose every section is finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssfactor::model::{AnyModel, Model};

fn model() -> &'static Model {
    static MODEL: std::sync::OnceLock<Model> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| {
        let data = sssfactor::synth::Synthetic::new(
            (6, 5),
            (5, 5),
            3,
            sssfactor::synth::Pattern::Chessboard(2),
        );
        let opts = sssfactor::pipeline::CompressOptions {
            terms: 3,
            degree: 2,
            quantize: None,
            ..Default::default()
        };
        sssfactor::pipeline::compress(&data, &opts, &sssfactor::progress::Quiet)
            .expect("the seed model compresses")
            .0
    })
}

fuzz_target!(|data: &[u8]| {
    let m = model();
    let mut parts = m.parts();
    // edits of 6 bytes: section, index, 4 bytes of value
    for e in data.chunks_exact(6) {
        let bits = u32::from_le_bytes([e[2], e[3], e[4], e[5]]);
        let i = e[1] as usize;
        let set = |v: &mut [f32]| {
            let n = v.len();
            v[i % n] = f32::from_bits(bits);
        };
        match e[0] % 6 {
            0 => set(&mut parts.row_max),
            1 => set(&mut parts.f),
            2 => {
                let n = parts.g.len();
                parts.g[i % n] = f32::from_bits(bits) as f64
            }
            3 => set(&mut parts.h),
            4 => set(&mut parts.beta),
            _ => {
                let n = parts.row_shift.len();
                parts.row_shift[i % n][(bits & 1) as usize] = bits >> 1
            }
        }
    }
    let Ok(forged) = Model::from_parts(m.header.clone(), parts) else {
        return;
    };
    let mut bytes = Vec::new();
    forged.write_to(&mut bytes).expect("written to memory");
    if let Ok(AnyModel::Tucker(read)) =
        AnyModel::from_bytes(std::path::Path::new("forged.sssf"), &bytes)
    {
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        assert!(finite(&read.row_max) && finite(&read.f) && finite(&read.h));
        assert!(finite(&read.beta) && read.g.iter().all(|g| g.is_finite() && *g >= 0.0));
        let s = read.shape();
        let mut scratch = read.scratch();
        let mut row = vec![0.0f32; s.row_len()];
        for r in 0..s.rows() {
            read.reconstruct_row(r, &mut scratch, &mut row);
        }
    }
});
