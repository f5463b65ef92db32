//! The factored model: what a `.sssf` file holds, and what a renderer asks of
//! it (Rd for a pair of points, a decoded row, the albedo of every point).

mod codec;
pub mod correction;
pub mod exit;
mod header;
pub mod nmf;
mod quantized;
pub mod reconstruct;
mod representation;
mod rows;
mod sections;

use std::path::Path;

pub(crate) use codec::read_file_within;
use codec::section_layout;
pub use codec::{header_from_bytes, per_row_section, read_header};
pub use correction::Correction;
use correction::{correction_of, correction_sections};
pub use header::{
    Accuracy, CorrectionInfo, FileSize, FitStats, Header, LimitedBy, Method, NmfInfo, Quantization,
    Unquantized, f64_or_null, psnr,
};
pub use nmf::NmfModel;
use reconstruct::{RowScratch, Terms};
pub use representation::{AnyModel, AnyScratch, Representation};
pub use sections::{Parts, SectionSize};

use crate::container::{self as file, ElemType, ReadSection, Section};
use crate::dataset::Shape;
use crate::error::{Error, Result};
use crate::preprocess::{Aligner, RowAlign};
use crate::quant::Codes;
pub use exit::ExitTerms;

/// A factored Rd model held in memory.
#[derive(Clone, Debug)]
pub struct Model {
    pub header: Header,
    /// Per row: maximum of the channel mean (0 = zero row).
    pub row_max: Vec<f32>,
    /// Per row: (sy, sx) of the maximum.
    pub row_shift: Vec<[u32; 2]>,
    /// rows x T.
    pub f: Vec<f32>,
    /// T.
    pub g: Vec<f64>,
    /// T x offsets.
    pub h: Vec<f32>,
    /// rows x C x (P+1), Chebyshev coefficients on [0, 1].
    pub beta: Vec<f32>,
    /// The codes the values above stand for, in a quantized model (one
    /// whose header has `quantization`).
    pub codes: Option<Codes>,
    /// The exit terms, when the header has `exit_terms`.
    pub exit: Option<ExitTerms>,
    /// The correction layer, when the header has `correction`.
    pub correction: Option<Correction>,
    terms: Terms,
    aligner: Aligner,
    /// Stored bytes of each section, for `inspect`.
    pub section_sizes: Vec<SectionSize>,
}

/// `v`'s little-endian bytes, as an f32 section holds them.
pub(crate) fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Row shifts' little-endian bytes, as the `row_shift` section holds them.
pub(crate) fn shift_bytes(v: &[[u32; 2]]) -> Vec<u8> {
    v.iter()
        .flat_map(|s| s.iter().flat_map(|x| x.to_le_bytes()))
        .collect()
}

impl Model {
    /// Assembles a model from its header and arrays, checking that their
    /// lengths are the header's (and that a quantized header comes with
    /// codes of the same lengths).
    pub fn from_parts(header: Header, parts: Parts) -> Result<Self> {
        let Parts {
            row_max,
            row_shift,
            f,
            g,
            h,
            beta,
            codes,
            exit_u,
            exit_v,
        } = parts;
        let mismatch = |left: String, right: &str| Error::Mismatch {
            what: "quantized model",
            left,
            right: right.into(),
        };
        match (&header.quantization, &codes) {
            (Some(q), Some(c)) => {
                if q.h_steps.len() != header.terms {
                    return Err(mismatch(
                        format!("{} h steps", q.h_steps.len()),
                        "one per term",
                    ));
                }
                let lens = [
                    c.row_max.len(),
                    c.f.len(),
                    c.h.len(),
                    c.beta.len(),
                    c.exit_u.len(),
                    c.exit_v.len(),
                ];
                let want = [
                    row_max.len(),
                    f.len(),
                    h.len(),
                    beta.len(),
                    exit_u.len(),
                    exit_v.len(),
                ];
                if lens != want {
                    return Err(mismatch(
                        format!("codes of lengths {lens:?}"),
                        "the lengths of row_max, f, h, beta, exit_u and exit_v",
                    ));
                }
            }
            (None, None) => {}
            (Some(_), None) => return Err(mismatch("no codes".into(), "a quantized header")),
            (None, Some(_)) => {
                return Err(mismatch("codes".into(), "a header without quantization"));
            }
        }
        let layout = section_layout(&header);
        let lens = [
            row_max.len() as u64,
            row_shift.len() as u64 * 2,
            f.len() as u64,
            g.len() as u64,
            h.len() as u64,
            beta.len() as u64,
        ];
        for ((name, _, want), got) in layout.iter().zip(lens) {
            if *want != got {
                return Err(Error::Mismatch {
                    what: "model section length",
                    left: format!("{name}: {got} values"),
                    right: format!("{want} from the header"),
                });
            }
        }
        let shape = header.shape();
        let exit = match header.exit_terms {
            0 if exit_u.is_empty() && exit_v.is_empty() => None,
            terms => Some(
                ExitTerms::new(&shape, terms, exit_u, exit_v).ok_or_else(|| Error::Mismatch {
                    what: "model exit terms",
                    left: "exit_u and exit_v".into(),
                    right: format!("N x S and S x K x C values for S = {terms}"),
                })?,
            ),
        };
        let terms = Terms::new(header.terms, shape.offsets(), &h, &g);
        let aligner = Aligner::new(&shape, header.shift);
        Ok(Model {
            header,
            row_max,
            row_shift,
            f,
            g,
            h,
            beta,
            codes,
            exit,
            correction: None,
            terms,
            aligner,
            section_sizes: Vec::new(),
        })
    }

    pub fn shape(&self) -> Shape {
        self.header.shape()
    }

    /// A copy of the model's arrays (to build an edited model with
    /// [`Model::from_parts`]).
    pub fn parts(&self) -> Parts {
        Parts {
            row_max: self.row_max.clone(),
            row_shift: self.row_shift.clone(),
            f: self.f.clone(),
            g: self.g.clone(),
            h: self.h.clone(),
            beta: self.beta.clone(),
            codes: self.codes.clone(),
            exit_u: self.exit.as_ref().map_or_else(Vec::new, |e| e.u.clone()),
            exit_v: self.exit.as_ref().map_or_else(Vec::new, |e| e.v.clone()),
        }
    }

    /// Bytes the model occupies in memory (for memory budgets).
    pub fn resident_bytes(&self) -> u64 {
        let n = self.row_max.len() as u64;
        n * 12
            + (self.f.len() + self.beta.len()) as u64 * 4
            + self.h.len() as u64 * 12
            + self.g.len() as u64 * 16
            + self.codes.as_ref().map_or(0, Codes::resident_bytes)
            + self.exit.as_ref().map_or(0, ExitTerms::resident_bytes)
            + self
                .correction
                .as_ref()
                .map_or(0, Correction::resident_bytes)
    }

    /// The model with a correction layer (`info` its header's record of it).
    pub fn with_correction(mut self, layer: Correction, info: CorrectionInfo) -> Model {
        self.header.correction = Some(info);
        self.correction = Some(layer);
        self
    }

    /// The correction layer's sections (they come last).
    fn correction_sections(&self) -> Vec<Section<'_>> {
        match &self.correction {
            None => Vec::new(),
            Some(c) => correction_sections(c),
        }
    }

    /// The exit terms' sections, as f32 (version 1; a version-2 file
    /// codes them).
    fn exit_sections(&self) -> Vec<Section<'_>> {
        match &self.exit {
            None => Vec::new(),
            Some(e) => vec![
                Section {
                    name: "exit_u",
                    elem: ElemType::F32,
                    filter: 0,
                    precoded: false,
                    raw: Box::new(|| f32_bytes(&e.u)),
                },
                Section {
                    name: "exit_v",
                    elem: ElemType::F32,
                    filter: 0,
                    precoded: false,
                    raw: Box::new(|| f32_bytes(&e.v)),
                },
            ],
        }
    }

    /// Serializes the model (the bytes of its `.sssf` file) to `w`.
    pub fn write_to(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        let header_json = serde_json::to_vec(&self.header).expect("headers serialize");
        if let Some(codes) = &self.codes {
            let mut sections = quantized::sections(&self.header, &self.g, codes, &self.row_shift);
            sections.extend(self.correction_sections());
            return file::write_container(w, file::MAJOR_QUANTIZED, &header_json, sections);
        }
        let mut sections = vec![
            Section {
                name: "row_max",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(|| f32_bytes(&self.row_max)),
            },
            Section {
                name: "row_shift",
                elem: ElemType::U32,
                filter: 0,
                precoded: false,
                raw: Box::new(|| shift_bytes(&self.row_shift)),
            },
            Section {
                name: "f",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(|| f32_bytes(&self.f)),
            },
            Section {
                name: "g",
                elem: ElemType::F64,
                filter: 0,
                precoded: false,
                raw: Box::new(|| self.g.iter().flat_map(|x| x.to_le_bytes()).collect()),
            },
            Section {
                name: "h",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(|| f32_bytes(&self.h)),
            },
            Section {
                name: "beta",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(|| f32_bytes(&self.beta)),
            },
        ];
        sections.extend(self.exit_sections());
        sections.extend(self.correction_sections());
        file::write_container(w, file::MAJOR, &header_json, sections)
    }

    /// Reads and verifies a `.sssf` file.
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = crate::input::read(path, u64::MAX, "a .sssf model")?;
        Self::from_bytes(path, &bytes)
    }

    /// Verifies and decodes the bytes of a `.sssf` file of the Tucker
    /// method; `path` names it in errors ([`AnyModel::from_bytes`] reads any
    /// method).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let (header, sections, sizes) = read_file_within(path, bytes, u64::MAX)?;
        if header.method != Method::Tucker {
            return Err(Error::Format {
                path: path.into(),
                reason: format!(
                    "a '{}' model, not the Tucker model (open it as an AnyModel)",
                    header.method
                ),
            });
        }
        let mut model = Model::from_sections(path, header, sections)?;
        model.section_sizes = sizes;
        Ok(model)
    }

    /// Decodes a Tucker file's sections (in layout order): f32 values, or
    /// the codes of a quantized file.
    pub(crate) fn from_sections(
        path: &Path,
        header: Header,
        sections: Vec<ReadSection>,
    ) -> Result<Self> {
        let model = Self::sections_to_model(path, header, sections)?;
        model.check_values(path)?;
        Ok(model)
    }

    /// Refuses values no writer makes (docs/format.md): a non-finite value
    /// in any section, a negative row maximum or g. One pass over the
    /// sections at open, so a forged file is an error naming its section,
    /// not NaN renders with exit status 0.
    fn check_values(&self, path: &Path) -> Result<()> {
        let bad = |name: &str, i: usize, v: f64, what: &str| Error::Format {
            path: path.into(),
            reason: format!("section '{name}' holds {what} ({v}) at element {i}"),
        };
        let finite = |name: &str, values: &[f32]| -> Result<()> {
            match values.iter().position(|v| !v.is_finite()) {
                Some(i) => Err(bad(name, i, values[i] as f64, "a non-finite value")),
                None => Ok(()),
            }
        };
        finite("row_max", &self.row_max)?;
        if let Some(i) = self.row_max.iter().position(|&v| v < 0.0) {
            return Err(bad(
                "row_max",
                i,
                self.row_max[i] as f64,
                "a negative row maximum",
            ));
        }
        finite("f", &self.f)?;
        if let Some(i) = self.g.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(bad(
                "g",
                i,
                self.g[i],
                "a negative or non-finite term weight",
            ));
        }
        finite("h", &self.h)?;
        finite("beta", &self.beta)?;
        if let Some(e) = &self.exit {
            finite("exit_u", &e.u)?;
            finite("exit_v", &e.v)?;
        }
        Ok(())
    }

    /// The model of a file's sections, before [`Model::check_values`].
    fn sections_to_model(path: &Path, header: Header, sections: Vec<ReadSection>) -> Result<Self> {
        let mut sections = sections;
        let layer = correction_of(path, &header, &mut sections)?;
        let model = Self::model_sections(path, header, sections)?;
        Ok(Model {
            correction: layer,
            ..model
        })
    }

    /// The model of a file's sections less the correction layer's.
    fn model_sections(path: &Path, header: Header, sections: Vec<ReadSection>) -> Result<Self> {
        if let Some(q) = &header.quantization {
            let parts = quantized::decode(path, &header, q, sections)?;
            return Model::from_parts(header, parts);
        }
        let mut sections = sections;
        let as_f32 = |b: Vec<u8>| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
                .collect()
        };
        // the exit terms' sections come last (their count checked)
        let (exit_u, exit_v) = if header.exit_terms > 0 {
            let v = sections.pop().expect("section count checked");
            let u = sections.pop().expect("section count checked");
            (as_f32(u.raw), as_f32(v.raw))
        } else {
            (Vec::new(), Vec::new())
        };
        let bad = |reason: String| Error::Format {
            path: path.into(),
            reason,
        };
        let mut it = sections.into_iter().map(|s| s.raw);
        let mut next = || it.next().expect("section count checked");
        let row_max = as_f32(next());
        let row_shift: Vec<[u32; 2]> = next()
            .chunks_exact(8)
            .map(|c| {
                [
                    u32::from_le_bytes(c[..4].try_into().expect("4")),
                    u32::from_le_bytes(c[4..].try_into().expect("4")),
                ]
            })
            .collect();
        let f = as_f32(next());
        let g: Vec<f64> = next()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
            .collect();
        let h = as_f32(next());
        let beta = as_f32(next());
        let shape = header.shape();
        if let Some(i) = row_shift
            .iter()
            .position(|s| s[0] as u64 >= shape.kh || s[1] as u64 >= shape.kw)
        {
            return Err(bad(format!(
                "row {i} has a shift outside the {}x{} kernel",
                shape.kh, shape.kw
            )));
        }
        Model::from_parts(
            header,
            Parts {
                row_max,
                row_shift,
                f,
                g,
                h,
                beta,
                codes: None,
                exit_u,
                exit_v,
            },
        )
    }

    fn row_align(&self, row: usize) -> RowAlign {
        RowAlign {
            max: self.row_max[row],
            shift: self.row_shift[row],
        }
    }

    /// Scratch for [`Model::reconstruct_row`].
    pub fn scratch(&self) -> RowScratch {
        RowScratch::new(self.shape().offsets(), self.header.degree)
    }

    /// Rd(xi, xo) for channel `c`, with xi = (iy, ix) a light-grid point and
    /// xo = (oy, ox) in the same grid; 0 outside the kernel window, outside
    /// the light grid or beyond the channels. Equal, bit for bit, to the
    /// corresponding value of [`Model::reconstruct_row`].
    pub fn rd(&self, xi: (usize, usize), xo: (i64, i64), c: usize) -> f32 {
        let s = self.shape();
        let (kh, kw) = (s.kh as i64, s.kw as i64);
        let dy = xo.0 - xi.0 as i64 + kh / 2;
        let dx = xo.1 - xi.1 as i64 + kw / 2;
        let outside = dy < 0 || dx < 0 || dy >= kh || dx >= kw;
        if outside || c >= s.channels() || xi.0 as u64 >= s.h || xi.1 as u64 >= s.w {
            return 0.0;
        }
        let row = xi.0 * s.w as usize + xi.1;
        let align = self.row_align(row);
        let at = (dy * kw + dx) as usize * s.channels() + c;
        let exit = |paper: f32| {
            let with_exit = match &self.exit {
                Some(e) => (paper as f64 + e.value(row, dy as usize, dx as usize, c)) as f32,
                None => paper,
            };
            match &self.correction {
                Some(layer) => layer.value(row, at, with_exit, &|r, o| self.model_row(r, o)),
                None => with_exit,
            }
        };
        if align.is_zero() {
            return exit(0.0);
        }
        let aligned = self
            .aligner
            .aligned_index(align.shift, (dy * kw + dx) as usize);
        let t = self.header.terms;
        let np = self.header.degree + 1;
        let x = self.terms.mean_at(&self.f[row * t..(row + 1) * t], aligned);
        let beta = &self.beta[(row * s.channels() + c) * np..][..np];
        // P <= 64 (checked when the file is read): no allocation per query
        let mut phi = [0.0f64; 65];
        crate::fit::poly::basis(x, &mut phi[..np]);
        let scale = align.max as f64;
        let mut y = 0.0f64;
        for (p, b) in phi.iter().zip(beta) {
            y += p * (*b as f64 * scale);
        }
        exit(y as f32)
    }
}
