//! Non-negative factored models: Peers et al. 2006 (`peers`: the data
//! divided by a homogeneous profile, the remainder factored) and plain NMF
//! of the data (`nmf`). Per channel c:
//!
//! Rd_c(xi, d) = scale_c(d) * sum_k w_c(xi, k) h_c(k, d),
//!
//! with w, h >= 0. For `peers`, scale is the profile (times the loss
//! weighting's rescaling, see `pipeline::nmf_fit`); for `nmf` it is 1.

use std::path::Path;

use super::header::Header;
use super::sections::SectionSize;
use crate::container::{ElemType, ReadSection, Section};
use crate::dataset::Shape;
use crate::error::{Error, Result};
use crate::quant::NmfCodes;

/// A `peers` or `nmf` model held in memory.
#[derive(Clone, Debug)]
pub struct NmfModel {
    pub header: Header,
    /// C x rows x K, channel-major.
    pub w: Vec<f32>,
    /// C x K x offsets.
    pub h: Vec<f32>,
    /// C x offsets.
    pub scale: Vec<f32>,
    /// Per channel and term: sum over d of scale(d) h(k, d), for albedo.
    term_sums: Vec<f64>,
    pub section_sizes: Vec<SectionSize>,
    /// The codes w and h stand for, in a quantized model (one whose header
    /// has `quantization`).
    pub codes: Option<NmfCodes>,
}

/// Names, types and lengths of the sections of a `peers` / `nmf` file.
pub fn section_layout(h: &Header) -> Vec<(&'static str, ElemType, u64)> {
    let s = h.shape();
    let (n, k, c) = (s.rows() as u64, h.terms as u64, s.c);
    let kd = s.offsets() as u64;
    vec![
        ("w", ElemType::F32, c * n * k),
        ("h", ElemType::F32, c * k * kd),
        ("scale", ElemType::F32, c * kd),
    ]
}

impl NmfModel {
    /// Assembles a model of f32 sections, checking the parts' lengths (a
    /// file's signs are checked when it is read); a quantized one is made
    /// [`NmfModel::from_codes`].
    pub fn from_parts(header: Header, w: Vec<f32>, h: Vec<f32>, scale: Vec<f32>) -> Result<Self> {
        if header.quantization.is_some() {
            return Err(Error::Mismatch {
                what: "model",
                left: "f32 sections".into(),
                right: "a quantized header (build it from its codes)".into(),
            });
        }
        Self::assemble(header, w, h, scale)
    }

    fn assemble(header: Header, w: Vec<f32>, h: Vec<f32>, scale: Vec<f32>) -> Result<Self> {
        for ((name, _, want), got) in
            section_layout(&header)
                .iter()
                .zip([w.len(), h.len(), scale.len()])
        {
            if *want != got as u64 {
                return Err(Error::Mismatch {
                    what: "model section length",
                    left: format!("{name}: {got} values"),
                    right: format!("{want} from the header"),
                });
            }
        }
        let shape = header.shape();
        let (k, kd, c) = (header.terms, shape.offsets(), shape.channels());
        let term_sums = (0..c)
            .flat_map(|ch| {
                let (h, scale) = (&h, &scale);
                (0..k).map(move |j| {
                    let hk = &h[(ch * k + j) * kd..][..kd];
                    let sk = &scale[ch * kd..][..kd];
                    hk.iter().zip(sk).map(|(a, b)| *a as f64 * *b as f64).sum()
                })
            })
            .collect();
        Ok(NmfModel {
            header,
            w,
            h,
            scale,
            term_sums,
            section_sizes: Vec::new(),
            codes: None,
        })
    }

    /// A quantized model from its codes (whose values follow from the
    /// header's steps, docs/format.md) and scale.
    pub fn from_codes(header: Header, codes: NmfCodes, scale: Vec<f32>) -> Result<Self> {
        let Some(q) = &header.quantization else {
            return Err(Error::Mismatch {
                what: "quantized model",
                left: "codes".into(),
                right: "a header without quantization".into(),
            });
        };
        let s = header.shape();
        let (ck, n, kd) = (s.channels() * header.terms, s.rows(), s.offsets());
        if q.w_steps.len() != ck || q.h_steps.len() != ck {
            return Err(Error::Mismatch {
                what: "quantized model",
                left: format!("{} w and {} h steps", q.w_steps.len(), q.h_steps.len()),
                right: format!("C x K = {ck} each"),
            });
        }
        if codes.w.len() != ck * n || codes.h.len() != ck * kd {
            return Err(Error::Mismatch {
                what: "quantized model",
                left: format!("codes of lengths {} and {}", codes.w.len(), codes.h.len()),
                right: format!("{} and {} from the header", ck * n, ck * kd),
            });
        }
        let (w, h) = super::quantized::nmf_values(&header, q, &codes);
        let mut model = Self::assemble(header, w, h, scale)?;
        model.codes = Some(codes);
        Ok(model)
    }

    pub fn shape(&self) -> Shape {
        self.header.shape()
    }

    pub fn resident_bytes(&self) -> u64 {
        (self.w.len() + self.h.len() + self.scale.len()) as u64 * 4
            + self.term_sums.len() as u64 * 8
            + self
                .codes
                .as_ref()
                .map_or(0, |c| (c.w.len() + c.h.len()) as u64 * 4)
    }

    /// The container's major version this model is written as.
    pub fn major(&self) -> u16 {
        match self.codes {
            Some(_) => crate::container::MAJOR_QUANTIZED,
            None => crate::container::MAJOR,
        }
    }

    /// The file's sections.
    pub fn sections(&self) -> Vec<Section<'_>> {
        if let Some(codes) = &self.codes {
            return super::quantized::nmf_sections(&self.header, codes, &self.scale);
        }
        let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        vec![
            Section {
                name: "w",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(move || bytes(&self.w)),
            },
            Section {
                name: "h",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(move || bytes(&self.h)),
            },
            Section {
                name: "scale",
                elem: ElemType::F32,
                filter: 0,
                precoded: false,
                raw: Box::new(move || bytes(&self.scale)),
            },
        ]
    }

    /// Decodes the sections read from `path` (in layout order): f32
    /// values, or the codes of a quantized file.
    pub(crate) fn from_sections(
        path: &Path,
        header: Header,
        sections: Vec<ReadSection>,
    ) -> Result<Self> {
        if header.quantization.is_some() {
            let (scale, codes) = super::quantized::decode_nmf(path, &header, sections)?;
            Self::check_scale(path, &scale)?;
            let model = NmfModel::from_codes(header, codes, scale)?;
            // finite codes times a forged step may still overflow f32
            Self::check_values(path, &model.w, &model.h, &model.scale)?;
            return Ok(model);
        }
        let sections: Vec<Vec<u8>> = sections.into_iter().map(|s| s.raw).collect();
        let as_f32 = |b: &Vec<u8>| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
                .collect()
        };
        let [w, h, scale] = [&sections[0], &sections[1], &sections[2]].map(as_f32);
        Self::check_values(path, &w, &h, &scale)?;
        NmfModel::from_parts(header, w, h, scale)
    }

    /// A read file's values: w, h >= 0 and scale > 0, all finite
    /// (docs/format.md).
    fn check_values(path: &Path, w: &[f32], h: &[f32], scale: &[f32]) -> Result<()> {
        // (section, values, what each must satisfy, what a violation is)
        type Check<'a> = (&'a str, &'a [f32], fn(f32) -> bool, &'a str);
        let checks: [Check; 3] = [
            (
                "w",
                w,
                |x| x.is_finite() && x >= 0.0,
                "a negative or non-finite",
            ),
            (
                "h",
                h,
                |x| x.is_finite() && x >= 0.0,
                "a negative or non-finite",
            ),
            (
                "scale",
                scale,
                |x| x.is_finite() && x > 0.0,
                "a non-positive or non-finite",
            ),
        ];
        for (name, values, fine, what) in checks {
            if let Some(i) = values.iter().position(|&x| !fine(x)) {
                return Err(Error::Format {
                    path: path.into(),
                    reason: format!("section {name} holds {what} value at index {i}"),
                });
            }
        }
        Ok(())
    }

    /// A read file's scale: positive and finite (docs/format.md).
    fn check_scale(path: &Path, scale: &[f32]) -> Result<()> {
        match scale.iter().position(|&x| !(x.is_finite() && x > 0.0)) {
            Some(i) => Err(Error::Format {
                path: path.into(),
                reason: format!(
                    "section scale holds a non-positive or non-finite value at index {i}"
                ),
            }),
            None => Ok(()),
        }
    }

    /// Reconstructs row `row` into `out` (`[dy][dx][c]`).
    pub fn reconstruct_row(&self, row: usize, acc: &mut [f64], out: &mut [f32]) {
        let s = self.shape();
        let (n, k, kd, c) = (s.rows(), self.header.terms, s.offsets(), s.channels());
        reconstruct(
            |ch| &self.w[(ch * n + row) * k..][..k],
            &self.h,
            &self.scale,
            (k, kd, c),
            acc,
            out,
        );
    }

    /// Albedo of one row, per channel: sum_k w(xi, k) sum_d scale(d) h(k, d),
    /// O(K) per row from the precomputed term sums.
    pub fn albedo_row(&self, row: usize, out: &mut [f32]) {
        let s = self.shape();
        let (n, k) = (s.rows(), self.header.terms);
        for (ch, o) in out.iter_mut().enumerate() {
            let w = &self.w[(ch * n + row) * k..][..k];
            let sums = &self.term_sums[ch * k..][..k];
            *o = w.iter().zip(sums).map(|(a, b)| *a as f64 * b).sum::<f64>() as f32;
        }
    }
}

/// One row from its coefficients (`w(ch)`: K values of channel ch), the
/// terms h (C x K x KD) and the scale (C x KD), into `out` (`[d][c]`): the
/// reconstruction of the file and of the fitting pass's error alike.
/// Compiled for wide registers where the CPU has them (the same
/// operations: the same bits).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn reconstruct<'a>(
    w: impl Fn(usize) -> &'a [f32],
    h: &[f32],
    scale: &[f32],
    (k, kd, c): (usize, usize, usize),
    acc: &mut [f64],
    out: &mut [f32],
) {
    for ch in 0..c {
        acc[..kd].fill(0.0);
        for (j, &wj) in w(ch).iter().enumerate() {
            if wj == 0.0 {
                continue;
            }
            let h = &h[(ch * k + j) * kd..][..kd];
            for (a, &hd) in acc[..kd].iter_mut().zip(h) {
                *a += wj as f64 * hd as f64;
            }
        }
        let scale = &scale[ch * kd..][..kd];
        for d in 0..kd {
            out[d * c + ch] = (acc[d] * scale[d] as f64) as f32;
        }
    }
}
