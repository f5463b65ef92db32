//! Shared test helpers: datasets with known structure, and an independent
//! dense f64 implementation of the paper's model to measure against.
#![allow(dead_code)]

pub mod cli;
pub mod correction_forgeries;
pub mod forge;
pub mod forgeries;
pub mod hostile;
pub mod skips;
pub mod sweeps;

use faer::Mat;
use sssfactor::dataset::{MemoryDataset, RowSource, Shape};
use sssfactor::model::Model;
use sssfactor::pipeline::{self, CompressOptions};

/// No progress reports, and the threads configured as the binary does
/// (sequential dense kernels), so library calls give the binary's bits.
pub fn hidden() -> sssfactor::progress::Quiet {
    sssfactor::threads::configure(None).expect("configuring dense kernels cannot fail");
    sssfactor::progress::Quiet
}

/// Deterministic pseudo-random numbers in [-1, 1).
pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Writes a `.npy` file with the given dtype descriptor, shape and raw
/// little-endian element bytes (for dtypes sssfactor itself never writes).
pub fn write_raw_npy(path: &std::path::Path, descr: &str, dims: [usize; 5], data: &[u8]) {
    write_raw_npy_version(path, 1, descr, dims, data)
}

/// [`write_raw_npy`] with a header of format version 1.0 (u16 length),
/// 2.0 (u32 length) or 3.0 (u32 length, UTF-8), as numpy writes them.
pub fn write_raw_npy_version(
    path: &std::path::Path,
    version: u8,
    descr: &str,
    dims: [usize; 5],
    data: &[u8],
) {
    let dict = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, {}, {}, {}, {}), }}",
        dims[0], dims[1], dims[2], dims[3], dims[4]
    );
    let len_bytes = if version == 1 { 2 } else { 4 };
    let mut bytes = vec![0x93, b'N', b'U', b'M', b'P', b'Y', version, 0];
    let pad = (64 - (8 + len_bytes + dict.len() + 1) % 64) % 64;
    let header_len = dict.len() + pad + 1;
    if version == 1 {
        bytes.extend_from_slice(&(header_len as u16).to_le_bytes());
    } else {
        bytes.extend_from_slice(&(header_len as u32).to_le_bytes());
    }
    bytes.extend_from_slice(dict.as_bytes());
    bytes.extend(std::iter::repeat_n(b' ', pad));
    bytes.push(b'\n');
    bytes.extend_from_slice(data);
    std::fs::write(path, bytes).unwrap();
}

/// The bytes of `model`'s file, as it is written.
pub fn file_bytes(model: &impl sssfactor::model::Representation) -> Vec<u8> {
    let mut out = Vec::new();
    model.write_to(&mut out).unwrap();
    out
}

/// Reads a whole source into memory.
pub fn read_all(src: &dyn RowSource) -> Vec<f32> {
    let s = src.shape();
    let mut v = vec![0.0f32; s.rows() * s.row_len()];
    src.read_rows(0, &mut v).unwrap();
    v
}

pub fn compress(src: &dyn RowSource, t: usize, p: usize) -> Model {
    let opts = CompressOptions {
        terms: t,
        degree: p,
        ..Default::default()
    };
    pipeline::compress(src, &opts, &hidden()).unwrap().0
}

/// RMSE between two equally long arrays, in f64.
pub fn rmse(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum();
    (s / a.len() as f64).sqrt()
}

/// A dataset whose aligned normalized mean is exactly rank `rank` and whose
/// channels are exact quadratics of the mean: the model with T >= rank and
/// P >= 2 represents it exactly.
pub fn low_rank_dataset(h: usize, w: usize, k: usize, rank: usize) -> MemoryDataset {
    let shape = Shape::new(h, w, k, k, 3);
    let mut rng = Rng(7);
    let c0 = (k / 2) as f64;
    // profiles peaked at the centre with value 1 there
    let profiles: Vec<Vec<f64>> = (0..rank)
        .map(|j| {
            let width = 0.8 + 1.7 * j as f64;
            (0..k * k)
                .map(|d| {
                    let (dy, dx) = ((d / k) as f64 - c0, (d % k) as f64 - c0);
                    (-(dy * dy + 0.7 * dx * dx) / (2.0 * width * width)).exp()
                })
                .collect()
        })
        .collect();
    let mut data = Vec::with_capacity(shape.rows() * shape.row_len());
    for _ in 0..h * w {
        let mut weights: Vec<f64> = (0..rank).map(|_| rng.next().abs() + 0.05).collect();
        let sum: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|x| *x /= sum);
        let scale = 0.2 + rng.next().abs();
        let alpha = 0.3 * rng.next();
        for d in 0..k * k {
            let m: f64 = (0..rank).map(|j| weights[j] * profiles[j][d]).sum();
            // channel mean = m; red and green deviate as +- alpha m^2
            let q = [m + alpha * m * m, m - alpha * m * m, m];
            data.extend(q.iter().map(|v| (scale * v) as f32));
        }
    }
    MemoryDataset::new(shape, data).unwrap()
}

/// The paper's model computed densely in f64, independently of the library:
/// 2-D shift of the maximum, exact truncated SVD (faer), per-row monomial
/// least squares by SVD. Returns the reconstruction in the input's layout.
pub fn reference_model(shape: &Shape, data: &[f32], t: usize, p: usize) -> Vec<f32> {
    let (n, kh, kw, c) = (
        shape.rows(),
        shape.kh as usize,
        shape.kw as usize,
        shape.channels(),
    );
    let k = kh * kw;
    let mut aligned = Mat::<f64>::zeros(n, k);
    let mut info = vec![(0.0f64, 0usize, 0usize); n];
    for i in 0..n {
        let row = &data[i * k * c..(i + 1) * k * c];
        let mean: Vec<f64> = (0..k)
            .map(|d| (0..c).map(|ch| row[d * c + ch] as f64).sum::<f64>() / c as f64)
            .collect();
        let mut best = 0;
        for d in 0..k {
            if mean[d] > mean[best] {
                best = d;
            }
        }
        let mx = mean[best] as f32 as f64;
        let (sy, sx) = (best / kw, best % kw);
        info[i] = (mx, sy, sx);
        if mx <= 0.0 {
            continue;
        }
        for ay in 0..kh {
            for ax in 0..kw {
                let (oy, ox) = ((ay + sy) % kh, (ax + sx) % kw);
                aligned[(i, ay * kw + ax)] = mean[oy * kw + ox] / mx;
            }
        }
    }
    let svd = aligned.thin_svd().unwrap();
    let r = t.min(k).min(n);
    let mut approx = Mat::<f64>::zeros(n, k);
    for j in 0..r {
        let s = svd.S().column_vector()[j];
        for i in 0..n {
            for d in 0..k {
                approx[(i, d)] += svd.U()[(i, j)] * s * svd.V()[(d, j)];
            }
        }
    }
    let mut out = vec![0.0f32; data.len()];
    for i in 0..n {
        let (mx, sy, sx) = info[i];
        if mx <= 0.0 {
            continue;
        }
        let row = &data[i * k * c..(i + 1) * k * c];
        let design = Mat::<f64>::from_fn(k, p + 1, |a, q| approx[(i, a)].powi(q as i32));
        let dsvd = design.thin_svd().unwrap();
        let smax = dsvd.S().column_vector()[0];
        for ch in 0..c {
            let y: Vec<f64> = (0..k)
                .map(|a| {
                    let (ay, ax) = (a / kw, a % kw);
                    let (oy, ox) = ((ay + sy) % kh, (ax + sx) % kw);
                    row[(oy * kw + ox) * c + ch] as f64 / mx
                })
                .collect();
            let mut beta = vec![0.0; p + 1];
            for j in 0..dsvd.S().column_vector().nrows() {
                let s = dsvd.S().column_vector()[j];
                if s <= smax * 1e-13 {
                    continue;
                }
                let uty: f64 = (0..k).map(|a| dsvd.U()[(a, j)] * y[a]).sum();
                for q in 0..=p {
                    beta[q] += dsvd.V()[(q, j)] * uty / s;
                }
            }
            for a in 0..k {
                let (ay, ax) = (a / kw, a % kw);
                let (oy, ox) = ((ay + sy) % kh, (ax + sx) % kw);
                let x = approx[(i, a)];
                let v: f64 = (0..=p).map(|q| beta[q] * x.powi(q as i32)).sum();
                out[i * k * c + (oy * kw + ox) * c + ch] = (v * mx) as f32;
            }
        }
    }
    out
}

/// Whether python3 has what the package in python/ needs (numpy,
/// zstandard, xxhash); says so visibly when not (the caller then skips,
/// it does not pass silently).
pub fn python_decoder_available() -> bool {
    let ok = on_path("python3").is_some()
        && cli::output(
            std::process::Command::new("python3").args(["-c", "import numpy, zstandard, xxhash"]),
        )
        .status
        .success();
    if !ok {
        eprintln!(
            "SKIPPED: python3 with numpy, zstandard and xxhash is not installed \
             (pip install ./python); .ci/run installs them"
        );
    }
    ok
}

/// Fails the test where python3 lacks what the package in python/ needs
/// (numpy, zstandard, xxhash): for tests that must run wherever the suite
/// runs (.ci/run installs them).
#[allow(dead_code)]
pub fn require_python_decoder() {
    assert!(
        python_decoder_available(),
        "python3 with numpy, zstandard and xxhash is required (pip install ./python)"
    );
}

/// The first file named `name` in a folder of the PATH.
pub fn on_path(name: &str) -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|p| p.is_file())
}

/// A PNG file's samples, samples per pixel, and (width, height).
pub fn read_png(path: &std::path::Path) -> (Vec<u8>, usize, (u32, u32)) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (buf, info.color_type.samples(), (info.width, info.height))
}
