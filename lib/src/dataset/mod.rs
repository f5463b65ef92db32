//! Rd datasets: the shape of one, and sources that yield its rows.
//!
//! A *row* is everything measured for one illuminated point xi = (iy, ix):
//! `KH * KW * C` values in `[dy][dx][c]` order. A [`RowSource`] copies any run
//! of consecutive rows into a caller's `f32` buffer; the streaming driver in
//! [`crate::stream`] turns that into bounded row blocks. Sources:
//! [`NpyDataset`] (a memory-mapped `.npy`, any size) and [`MemoryDataset`]
//! (an array already in memory, for tests and synthetic data). Both must give
//! bit-identical results, and a test checks that they do.

mod content;
mod full;
mod mapped;
pub mod npy;
mod ranges;
mod sanitize;
mod shape;

pub use content::{ContentRead, ReadDigest};
pub use full::FullWindow;
pub use ranges::RowRanges;
pub use sanitize::ZeroNonFinite;
pub use shape::{Layout, Shape};

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, Setting};
pub use npy::DType;

/// What identifies an input's content: its size as a `.npy` file, a hash of
/// its header and a hash of a sample of its data. An in-memory dataset has
/// the fingerprint of the `.npy` file it would be saved as, so the two give
/// identical model files.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    pub bytes: u64,
    /// xxh3-64 of the `.npy` header bytes.
    pub header_xxh3: String,
    /// xxh3-64 of 64 evenly spaced 4 KiB pieces of the data.
    pub sample_xxh3: String,
}

impl Fingerprint {
    /// The fingerprint of a `.npy` file with `header` bytes followed by
    /// `data_len` data bytes, `piece(start, len)` giving data bytes.
    fn compute(header: &[u8], data_len: usize, piece: &dyn Fn(usize, usize) -> Vec<u8>) -> Self {
        const PIECES: usize = 64;
        const PIECE: usize = 4096;
        let mut sampler = xxhash_rust::xxh3::Xxh3::new();
        if data_len <= PIECES * PIECE {
            sampler.update(&piece(0, data_len));
        } else {
            let stride = (data_len - PIECE) / (PIECES - 1);
            for i in 0..PIECES {
                sampler.update(&piece(i * stride, PIECE));
            }
        }
        Fingerprint {
            bytes: (header.len() + data_len) as u64,
            header_xxh3: format!("{:016x}", xxhash_rust::xxh3::xxh3_64(header)),
            sample_xxh3: format!("{:016x}", sampler.digest()),
        }
    }
}

/// A source of dataset rows. Implementations must be deterministic: the same
/// rows always give the same values.
pub trait RowSource: Sync {
    fn shape(&self) -> Shape;
    /// A name for messages: the file path, or a description.
    fn name(&self) -> String;
    /// Copies rows `first .. first + out.len() / row_len` into `out` as f32.
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()>;
    /// Hint: rows `first .. first + count` will be read soon.
    fn will_need(&self, _first: usize, _count: usize) {}
    /// Hint: rows `first .. first + count` have been consumed.
    fn done_with(&self, _first: usize, _count: usize) {}
    fn fingerprint(&self) -> Option<Fingerprint> {
        None
    }
    /// The digest of what has been read in order from the first row, for
    /// a source whose content can be checked on resume (a `.npy` file).
    fn read_digest(&self) -> Option<std::sync::Arc<ReadDigest>> {
        None
    }
    /// The bytes of the first `rows` rows as stored, for such a source.
    fn rows_bytes(&self, _rows: usize) -> Option<&[u8]> {
        None
    }
}

/// A dataset held in memory (row-major, the `.npy` element order).
pub struct MemoryDataset {
    shape: Shape,
    data: Vec<f32>,
}

impl std::fmt::Debug for MemoryDataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MemoryDataset {}", self.shape)
    }
}

impl MemoryDataset {
    pub fn new(shape: Shape, data: Vec<f32>) -> Result<Self> {
        shape.validate().map_err(|reason| Error::Option {
            option: Setting::Caller("shape"),
            reason,
        })?;
        if shape.element_count() != Some(data.len() as u64) {
            return Err(Error::Mismatch {
                what: "in-memory dataset",
                left: format!("{} values", data.len()),
                right: format!("shape {shape}"),
            });
        }
        Ok(MemoryDataset { shape, data })
    }
    pub fn data(&self) -> &[f32] {
        &self.data
    }
}

impl RowSource for MemoryDataset {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        "<in-memory dataset>".into()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let start = first * self.shape.row_len();
        out.copy_from_slice(&self.data[start..start + out.len()]);
        Ok(())
    }
    fn fingerprint(&self) -> Option<Fingerprint> {
        let header = npy::write_header_f32(&self.shape);
        let piece = |start: usize, len: usize| -> Vec<u8> {
            let (first, last) = (start / 4, (start + len).div_ceil(4));
            let bytes: Vec<u8> = self.data[first..last]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            bytes[start - first * 4..start - first * 4 + len].to_vec()
        };
        Some(Fingerprint::compute(&header, self.data.len() * 4, &piece))
    }
}

/// A `.npy` Rd dataset, memory-mapped and read row block by row block.
pub struct NpyDataset {
    path: PathBuf,
    map: mapped::MappedFile,
    /// The same file, for reads of whole blocks (`read_rows`).
    file: std::fs::File,
    header: npy::NpyHeader,
    /// What has been read in order ([`RowSource::read_digest`]).
    digest: std::sync::Arc<ReadDigest>,
}

/// The largest magnitude a dataset value may have: 2^120, 2^8 below
/// float32's largest, so that a model's reconstruction (which may
/// overshoot the data) and its statistics never overflow float32.
pub const MAX_VALUE: f32 = f32::from_bits((127 + 120) << 23);

impl NpyDataset {
    /// Opens and validates `path`; nothing is read beyond the header.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_layout(path, Layout::Offset)
    }

    /// Opens `path` holding the given layout. A full-matrix file is usually
    /// wrapped in a [`FullWindow`] to be read as an offset dataset.
    pub fn open_layout(path: &Path, layout: Layout) -> Result<Self> {
        let file = crate::input::open(path)?;
        let meta = file.metadata().map_err(|e| Error::io(path, e))?;
        if meta.len() == 0 {
            return Err(Error::Npy {
                path: path.into(),
                reason: "the file is empty".into(),
            });
        }
        let map = mapped::MappedFile::map(&file).map_err(|e| Error::io(path, e))?;
        let header =
            npy::parse_header(map.bytes(), meta.len(), layout).map_err(|reason| Error::Npy {
                path: path.into(),
                reason,
            })?;
        map.advise_sequential();
        Ok(NpyDataset {
            path: path.into(),
            map,
            file,
            header,
            digest: Default::default(),
        })
    }
    pub fn dtype(&self) -> DType {
        self.header.dtype
    }
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Converts `out.len()` elements starting at byte `start` into `out`.
    /// Fails with the index and value of a finite value beyond
    /// ±[`MAX_VALUE`] (non-finite values are the aligner's, or
    /// `--nonfinite zero`'s, to handle).
    pub(crate) fn convert(
        &self,
        start: usize,
        out: &mut [f32],
    ) -> std::result::Result<(), (usize, f64)> {
        let size = self.header.dtype.size();
        let bytes = &self.map.bytes()[start..start + out.len() * size];
        match self.header.dtype {
            DType::F32 => {
                for (o, b) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                    *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                }
                in_range(out)?;
            }
            DType::F16 => {
                for (o, b) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                    *o = half::f16::from_bits(u16::from_le_bytes([b[0], b[1]])).to_f32();
                }
            }
            DType::F64 => {
                for (i, (o, b)) in out.iter_mut().zip(bytes.chunks_exact(8)).enumerate() {
                    let v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                    if v.is_finite() && v.abs() > MAX_VALUE as f64 {
                        return Err((i, v));
                    }
                    *o = v as f32;
                }
            }
        }
        Ok(())
    }

    pub(crate) fn out_of_range(
        &self,
        v: f64,
        row: (usize, usize),
        offset: (usize, usize),
        channel: usize,
    ) -> Error {
        // a float32 value as float32 prints it (3.4e38, not 3.3999999521443642e38)
        let shown = if (v as f32) as f64 == v {
            format!("{:e}", v as f32)
        } else {
            format!("{v:e}")
        };
        Error::BadValue {
            source_name: self.name(),
            what: format!(
                "value {shown} beyond ±{MAX_VALUE:e} (2^120), the largest the model's \
                 float32 values reconstruct without overflow (Rd is linear: scale the data down)"
            ),
            iy: row.0,
            ix: row.1,
            dy: offset.0,
            dx: offset.1,
            channel,
        }
    }

    pub(crate) fn data_offset(&self) -> usize {
        self.header.data_offset
    }

    pub(crate) fn release_bytes(&self, start: usize, len: usize) {
        self.map.release(start, len);
    }

    fn row_bytes(&self) -> usize {
        self.header.shape.row_len() * self.header.dtype.size()
    }
    fn row_range(&self, first: usize, count: usize) -> (usize, usize) {
        let rb = self.row_bytes();
        (self.header.data_offset + first * rb, count * rb)
    }
}

/// The index and value of the first finite value of `out` beyond
/// ±[`MAX_VALUE`], if any: one vectorized sweep (NaN is ignored by max),
/// the search only when it found something.
fn in_range(out: &[f32]) -> std::result::Result<(), (usize, f64)> {
    let largest = largest_magnitude(out);
    if largest > MAX_VALUE
        && let Some(i) = out
            .iter()
            .position(|v| v.is_finite() && v.abs() > MAX_VALUE)
    {
        return Err((i, out[i] as f64));
    }
    Ok(())
}

/// The largest |v| of `values` (NaN ignored), compiled for wide registers
/// where the CPU has them: it runs over every value of every pass.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn largest_magnitude(values: &[f32]) -> f32 {
    values.iter().fold(0f32, |m, v| m.max(v.abs()))
}

impl RowSource for NpyDataset {
    fn shape(&self) -> Shape {
        self.header.shape
    }
    fn name(&self) -> String {
        self.path.display().to_string()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let shape = self.header.shape;
        let row_len = shape.row_len();
        let (start, len) = self.row_range(first, out.len() / row_len);
        // float32 in the host's byte order: read as it is stored
        let direct = self.header.dtype == DType::F32 && cfg!(target_endian = "little");
        if direct {
            use std::os::unix::fs::FileExt;
            let bytes: &mut [u8] = bytemuck::cast_slice_mut(out);
            self.file
                .read_exact_at(bytes, start as u64)
                .map_err(|e| Error::io(&self.path, e))?;
            self.digest
                .read(first, out.len() / row_len, bytemuck::cast_slice(out));
        } else {
            self.digest.read(
                first,
                out.len() / row_len,
                &self.map.bytes()[start..start + len],
            );
        }
        let converted = if direct {
            in_range(out)
        } else {
            self.convert(start, out)
        };
        converted.map_err(|(i, v)| {
            let (iy, ix) = shape.row_coords(first + i / row_len);
            let d = (i % row_len) / shape.channels();
            self.out_of_range(
                v,
                (iy, ix),
                (d / shape.kw as usize, d % shape.kw as usize),
                i % shape.channels(),
            )
        })
    }
    fn will_need(&self, first: usize, count: usize) {
        let (start, len) = self.row_range(first, count);
        self.map.will_need(start, len);
    }
    fn done_with(&self, first: usize, count: usize) {
        let (start, len) = self.row_range(first, count);
        self.map.release(start, len);
    }
    fn read_digest(&self) -> Option<std::sync::Arc<ReadDigest>> {
        Some(self.digest.clone())
    }
    fn rows_bytes(&self, rows: usize) -> Option<&[u8]> {
        let (start, len) = self.row_range(0, rows.min(self.header.shape.rows()));
        Some(&self.map.bytes()[start..start + len])
    }
    fn fingerprint(&self) -> Option<Fingerprint> {
        let bytes = self.map.bytes();
        let (header, data) = bytes.split_at(self.header.data_offset);
        Some(Fingerprint::compute(header, data.len(), &|s, l| {
            data[s..s + l].to_vec()
        }))
    }
}
