//! One interface over every factored representation: what `decode`, `eval`,
//! `inspect`, albedo and renderers ask of a model, whichever method made it.
//!
//! [`Representation`] is implemented by the paper's Tucker model
//! ([`Model`]), by the non-negative factorizations ([`NmfModel`]: Peers et
//! al. 2006, plain NMF), and by [`AnyModel`], which is what a `.sssf` file
//! opens as.

use std::path::Path;

use ndarray::{Array3, Array5};
use rayon::prelude::*;

use super::nmf::NmfModel;
use super::reconstruct::RowScratch;
use super::{Header, Model, SectionSize};
use crate::dataset::Shape;
use crate::error::{Error, Result};

/// A factored Rd model: rows reconstructed on demand.
pub trait Representation: Sync {
    /// Per-thread scratch for [`Representation::reconstruct_row`].
    type Scratch: Send;

    fn header(&self) -> &Header;
    fn resident_bytes(&self) -> u64;
    fn scratch(&self) -> Self::Scratch;
    /// Reconstructs row `row` (iy * W + ix) into `out` (`[dy][dx][c]`).
    fn reconstruct_row(&self, row: usize, scratch: &mut Self::Scratch, out: &mut [f32]);
    /// Reconstructs consecutive rows `first..` into `out`, one row after
    /// another: the bits of [`Representation::reconstruct_row`] on each
    /// (a model may share work between neighbouring rows).
    fn reconstruct_rows(&self, first: usize, scratch: &mut Self::Scratch, out: &mut [f32]) {
        let len = self.shape().row_len();
        for (i, row) in out.chunks_exact_mut(len).enumerate() {
            self.reconstruct_row(first + i, scratch, row);
        }
    }
    /// Stored bytes of each section (of a model read from a file).
    fn section_sizes(&self) -> &[SectionSize];
    /// Serializes the model (the bytes of its `.sssf` file).
    fn write_to(&self, w: &mut dyn std::io::Write) -> std::io::Result<()>;

    fn shape(&self) -> Shape {
        self.header().shape()
    }

    /// Albedo of every light point: Rd summed over the kernel window, per
    /// channel, as [H, W, C] (times the pixel area for physical units).
    fn albedo(&self) -> Array3<f32> {
        let s = self.shape();
        let c = s.channels();
        // into one array of N x C (not a vector a row: 16 M rows of a few
        // bytes each would cost more in allocations than the model)
        let mut sums = vec![0.0f32; s.rows() * c];
        sums.par_chunks_mut(c).enumerate().for_each_init(
            || (self.scratch(), vec![0.0f32; s.row_len()]),
            |(scratch, row), (r, out)| {
                self.reconstruct_row(r, scratch, row);
                let mut acc = vec![0.0f64; c];
                for px in row.chunks_exact(c) {
                    for (a, v) in acc.iter_mut().zip(px) {
                        *a += *v as f64;
                    }
                }
                for (o, a) in out.iter_mut().zip(acc) {
                    *o = a as f32;
                }
            },
        );
        Array3::from_shape_vec((s.h as usize, s.w as usize, c), sums).expect("albedo shape")
    }

    /// The decoded row of light (iy, ix) as [KH, KW, C].
    ///
    /// # Panics
    /// If (iy, ix) lies outside the light grid.
    fn decode_row(&self, iy: usize, ix: usize) -> Array3<f32> {
        let s = self.shape();
        assert!(
            (iy as u64) < s.h && (ix as u64) < s.w,
            "light ({iy}, {ix}) is outside the {}x{} light grid",
            s.h,
            s.w
        );
        let mut out = vec![0.0f32; s.row_len()];
        self.reconstruct_row(iy * s.w as usize + ix, &mut self.scratch(), &mut out);
        Array3::from_shape_vec((s.kh as usize, s.kw as usize, s.channels()), out)
            .expect("row shape")
    }

    /// Decodes everything into memory (small models only; `decode` streams).
    fn decode_all(&self) -> Array5<f32> {
        let s = self.shape();
        let mut data = vec![0.0f32; s.rows() * s.row_len()];
        data.par_chunks_mut(s.row_len()).enumerate().for_each_init(
            || self.scratch(),
            |scratch, (r, out)| self.reconstruct_row(r, scratch, out),
        );
        let dims = (
            s.h as usize,
            s.w as usize,
            s.kh as usize,
            s.kw as usize,
            s.channels(),
        );
        Array5::from_shape_vec(dims, data).expect("dataset shape")
    }

    /// The size of the model's `.sssf` file, without writing it.
    fn encoded_len(&self) -> std::io::Result<u64> {
        struct Count(u64);
        impl std::io::Write for Count {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                self.0 += buf.len() as u64;
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let mut count = Count(0);
        self.write_to(&mut count)?;
        Ok(count.0)
    }

    /// Writes the model to `path` atomically.
    fn save(&self, path: &Path, overwrite: bool) -> Result<()> {
        crate::output::write_atomic(path, overwrite, |w| {
            self.write_to(w).map_err(|e| Error::io(path, e))
        })
    }
}

impl Representation for Model {
    type Scratch = RowScratch;
    fn header(&self) -> &Header {
        &self.header
    }
    fn resident_bytes(&self) -> u64 {
        Model::resident_bytes(self)
    }
    fn scratch(&self) -> RowScratch {
        Model::scratch(self)
    }
    fn reconstruct_row(&self, row: usize, scratch: &mut RowScratch, out: &mut [f32]) {
        Model::reconstruct_row(self, row, scratch, out)
    }
    fn reconstruct_rows(&self, first: usize, scratch: &mut RowScratch, out: &mut [f32]) {
        Model::reconstruct_rows(self, first, scratch, out)
    }
    fn section_sizes(&self) -> &[SectionSize] {
        &self.section_sizes
    }
    fn write_to(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        Model::write_to(self, w)
    }
}

impl Representation for NmfModel {
    type Scratch = Vec<f64>;
    fn header(&self) -> &Header {
        &self.header
    }
    fn resident_bytes(&self) -> u64 {
        NmfModel::resident_bytes(self)
    }
    fn scratch(&self) -> Vec<f64> {
        vec![0.0; self.shape().offsets()]
    }
    fn reconstruct_row(&self, row: usize, scratch: &mut Vec<f64>, out: &mut [f32]) {
        NmfModel::reconstruct_row(self, row, scratch, out)
    }
    fn section_sizes(&self) -> &[SectionSize] {
        &self.section_sizes
    }
    fn write_to(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        let header_json = serde_json::to_vec(&self.header).expect("headers serialize");
        crate::container::write_container(w, self.major(), &header_json, self.sections())
    }
    /// O(K) per row: the window sums of the terms are precomputed.
    fn albedo(&self) -> Array3<f32> {
        let s = self.shape();
        let c = s.channels();
        let mut out = vec![0.0f32; s.rows() * c];
        out.par_chunks_mut(c)
            .enumerate()
            .for_each(|(r, o)| self.albedo_row(r, o));
        Array3::from_shape_vec((s.h as usize, s.w as usize, c), out).expect("albedo shape")
    }
}

/// A model of any method, as a `.sssf` file opens.
#[derive(Clone, Debug)]
// Both variants are several hundred bytes of vectors' headers; boxing one
// would add an indirection to every query for nothing.
#[allow(clippy::large_enum_variant)]
pub enum AnyModel {
    Tucker(Model),
    Nmf(NmfModel),
}

/// Scratch of an [`AnyModel`].
pub enum AnyScratch {
    Tucker(RowScratch),
    Nmf(Vec<f64>),
}

impl AnyModel {
    /// The header, to amend before the model is written (what the run that
    /// made it did: passes, times).
    pub fn header_mut(&mut self) -> &mut Header {
        match self {
            AnyModel::Tucker(m) => &mut m.header,
            AnyModel::Nmf(m) => &mut m.header,
        }
    }

    /// Reads and verifies a `.sssf` file of any method.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_within(path, u64::MAX)
    }

    /// [`AnyModel::open`] refused, before a section is decompressed, when
    /// the file and its decoded sections (held twice while the model is
    /// built from them) would not fit `budget` bytes: a 40 KB file may
    /// claim gigabytes of zero sections.
    pub fn open_within(path: &Path, budget: u64) -> Result<Self> {
        let bytes = crate::input::read(path, budget, "a .sssf model within the memory budget")?;
        Self::decode(path, &bytes, budget)
    }

    /// Verifies and decodes the bytes of a `.sssf` file; `path` names it in
    /// errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        Self::decode(path, bytes, u64::MAX)
    }

    /// The model of a file's bytes, whose opening must fit `budget`.
    fn decode(path: &Path, bytes: &[u8], budget: u64) -> Result<Self> {
        let (header, sections, sizes) = super::read_file_within(path, bytes, budget)?;
        let mut model = if header.method == super::Method::Tucker {
            AnyModel::Tucker(Model::from_sections(path, header, sections)?)
        } else {
            AnyModel::Nmf(NmfModel::from_sections(path, header, sections)?)
        };
        match &mut model {
            AnyModel::Tucker(m) => m.section_sizes = sizes,
            AnyModel::Nmf(m) => m.section_sizes = sizes,
        }
        Ok(model)
    }

    /// The method that made it: `tucker`, `peers` or `nmf`.
    pub fn method(&self) -> super::Method {
        self.header().method
    }
}

impl From<Model> for AnyModel {
    fn from(m: Model) -> Self {
        AnyModel::Tucker(m)
    }
}

impl From<NmfModel> for AnyModel {
    fn from(m: NmfModel) -> Self {
        AnyModel::Nmf(m)
    }
}

impl Representation for AnyModel {
    type Scratch = AnyScratch;
    fn header(&self) -> &Header {
        match self {
            AnyModel::Tucker(m) => &m.header,
            AnyModel::Nmf(m) => &m.header,
        }
    }
    fn resident_bytes(&self) -> u64 {
        match self {
            AnyModel::Tucker(m) => m.resident_bytes(),
            AnyModel::Nmf(m) => m.resident_bytes(),
        }
    }
    fn scratch(&self) -> AnyScratch {
        match self {
            AnyModel::Tucker(m) => AnyScratch::Tucker(m.scratch()),
            AnyModel::Nmf(m) => AnyScratch::Nmf(Representation::scratch(m)),
        }
    }
    fn reconstruct_row(&self, row: usize, scratch: &mut AnyScratch, out: &mut [f32]) {
        match (self, scratch) {
            (AnyModel::Tucker(m), AnyScratch::Tucker(s)) => m.reconstruct_row(row, s, out),
            (AnyModel::Nmf(m), AnyScratch::Nmf(s)) => m.reconstruct_row(row, s, out),
            _ => unreachable!("scratch of another model"),
        }
    }
    fn reconstruct_rows(&self, first: usize, scratch: &mut AnyScratch, out: &mut [f32]) {
        match (self, scratch) {
            (AnyModel::Tucker(m), AnyScratch::Tucker(s)) => m.reconstruct_rows(first, s, out),
            (AnyModel::Nmf(m), AnyScratch::Nmf(s)) => {
                Representation::reconstruct_rows(m, first, s, out)
            }
            _ => unreachable!("scratch of another model"),
        }
    }
    fn section_sizes(&self) -> &[SectionSize] {
        match self {
            AnyModel::Tucker(m) => &m.section_sizes,
            AnyModel::Nmf(m) => &m.section_sizes,
        }
    }
    fn write_to(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        match self {
            AnyModel::Tucker(m) => m.write_to(w),
            AnyModel::Nmf(m) => Representation::write_to(m, w),
        }
    }
    fn albedo(&self) -> Array3<f32> {
        match self {
            AnyModel::Tucker(m) => Representation::albedo(m),
            AnyModel::Nmf(m) => Representation::albedo(m),
        }
    }
}

/// The queries every representation answers, also as the Tucker model's
/// own methods (no trait import needed to call them).
impl Model {
    /// Writes the model to `path` atomically (as [`Representation::save`]).
    pub fn save(&self, path: &Path, overwrite: bool) -> Result<()> {
        Representation::save(self, path, overwrite)
    }

    /// The decoded row of light (iy, ix) as an array [KH, KW, C].
    ///
    /// # Panics
    /// If (iy, ix) lies outside the light grid.
    pub fn decode_row(&self, iy: usize, ix: usize) -> Array3<f32> {
        Representation::decode_row(self, iy, ix)
    }

    /// Albedo of every light point: the sum of Rd over the kernel window,
    /// per channel, as [H, W, C] (multiply by the pixel area for physical units).
    pub fn albedo(&self) -> Array3<f32> {
        Representation::albedo(self)
    }

    /// Decodes everything into memory (small models only; `decode` streams).
    pub fn decode_all(&self) -> Array5<f32> {
        Representation::decode_all(self)
    }
}
