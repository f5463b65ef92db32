//! A stage's state as a record: small values as JSON, large arrays as raw
//! sections of the `.sssf` container (codec 0), so a checkpoint costs one
//! sequential write and every f64 comes back with the same bits.
//!
//! JSON numbers round-trip exactly (serde_json's `float_roundtrip`), but
//! JSON has no NaN or infinity: a value that may be non-finite goes in an
//! array.

use std::borrow::Cow;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::container::{ElemType, RawSection};
use crate::error::{Error, Result};

/// Which stage of a run a checkpoint's record belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// A solver's passes (the solver a tucker run resolved to).
    Rank1,
    Gram,
    Krylov,
    Subspace,
    /// The fitting pass of a tucker run, after its factorization.
    Fit,
    /// The HALS iterations of a baseline (peers, nmf).
    Hals,
    /// The steps of a target search completed so far, each one's result
    /// (a fitted file) kept (`checkpoint::journal`).
    Search,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Rank1 => "rank1",
            Stage::Gram => "gram",
            Stage::Krylov => "krylov",
            Stage::Subspace => "subspace",
            Stage::Fit => "fit",
            Stage::Hals => "hals",
            Stage::Search => "search",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An array of a record, borrowed while saving, owned once loaded.
#[derive(Clone, Debug, PartialEq)]
pub enum Array<'a> {
    F64(Cow<'a, [f64]>),
    F32(Cow<'a, [f32]>),
    U32(Cow<'a, [u32]>),
    /// Bytes as they are (a search step's file).
    U8(Cow<'a, [u8]>),
}

impl Array<'_> {
    fn elem(&self) -> ElemType {
        match self {
            Array::F64(_) => ElemType::F64,
            Array::F32(_) => ElemType::F32,
            Array::U32(_) => ElemType::U32,
            Array::U8(_) => ElemType::U8,
        }
    }

    pub fn byte_len(&self) -> u64 {
        let n = match self {
            Array::F64(v) => v.len(),
            Array::F32(v) => v.len(),
            Array::U32(v) => v.len(),
            Array::U8(v) => v.len(),
        };
        (n * self.elem().size()) as u64
    }

    /// Hands the little-endian bytes to `sink` in pieces of 64 KiB.
    fn feed(&self, sink: &mut dyn FnMut(&[u8]) -> std::io::Result<()>) -> std::io::Result<()> {
        fn pieces<T: Copy, const N: usize>(
            values: &[T],
            bytes: impl Fn(T) -> [u8; N],
            sink: &mut dyn FnMut(&[u8]) -> std::io::Result<()>,
        ) -> std::io::Result<()> {
            let mut buf = Vec::with_capacity(64 * 1024);
            for chunk in values.chunks(64 * 1024 / N) {
                buf.clear();
                chunk.iter().for_each(|&x| buf.extend_from_slice(&bytes(x)));
                sink(&buf)?;
            }
            Ok(())
        }
        match self {
            Array::F64(v) => pieces(v, f64::to_le_bytes, sink),
            Array::F32(v) => pieces(v, f32::to_le_bytes, sink),
            Array::U32(v) => pieces(v, u32::to_le_bytes, sink),
            Array::U8(v) => v.chunks(64 * 1024).try_for_each(sink),
        }
    }

    fn from_le_bytes(elem: ElemType, raw: &[u8]) -> Array<'static> {
        match elem {
            ElemType::F64 => Array::F64(
                raw.chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                    .collect(),
            ),
            ElemType::F32 => Array::F32(
                raw.chunks_exact(4)
                    .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
                    .collect(),
            ),
            ElemType::U32 => Array::U32(
                raw.chunks_exact(4)
                    .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
                    .collect(),
            ),
            ElemType::U8 => Array::U8(raw.to_vec().into()),
            ElemType::U16 | ElemType::U64 => {
                unreachable!("refused when the checkpoint is read")
            }
        }
    }
}

/// One stage's state: which stage, its small values, its arrays.
#[derive(Clone, Debug, PartialEq)]
pub struct Record<'a> {
    pub stage: Stage,
    pub meta: Value,
    pub arrays: Vec<(&'static str, Array<'a>)>,
}

/// The arrays of a loaded record, taken one by one by name, each checked
/// against the length the stage expects: a checkpoint's own header cannot
/// make a stage index out of bounds.
pub struct Loaded {
    path: std::path::PathBuf,
    pub stage: Stage,
    pub meta: Value,
    arrays: Vec<(String, Array<'static>)>,
}

impl Record<'_> {
    /// The arrays as raw sections, converted to bytes a piece at a time.
    pub(super) fn sections(&self) -> Vec<RawSection<'_>> {
        self.arrays
            .iter()
            .map(|(name, a)| RawSection {
                name,
                elem: a.elem(),
                raw_len: a.byte_len(),
                feed: Box::new(move |sink| a.feed(sink)),
            })
            .collect()
    }
}

impl Loaded {
    pub(super) fn new(
        path: &Path,
        stage: Stage,
        meta: Value,
        sections: Vec<(String, ElemType, Vec<u8>)>,
    ) -> Self {
        Loaded {
            path: path.to_path_buf(),
            stage,
            meta,
            arrays: sections
                .into_iter()
                .map(|(name, elem, raw)| (name, Array::from_le_bytes(elem, &raw)))
                .collect(),
        }
    }

    /// An error about this checkpoint.
    pub fn invalid(&self, reason: impl Into<String>) -> Error {
        Error::Checkpoint {
            path: self.path.clone(),
            reason: reason.into(),
        }
    }

    fn take(&mut self, name: &str) -> Result<Array<'static>> {
        let i = self
            .arrays
            .iter()
            .position(|(n, _)| n == name)
            .ok_or_else(|| {
                self.invalid(format!("stage '{}' lacks section '{name}'", self.stage))
            })?;
        Ok(self.arrays.swap_remove(i).1)
    }

    fn check_len(&self, name: &str, got: usize, want: usize) -> Result<()> {
        if got == want {
            Ok(())
        } else {
            Err(self.invalid(format!(
                "section '{name}' holds {got} values, the run needs {want}"
            )))
        }
    }

    /// Section `name`, of the type `pick` accepts (`kind` names it), with
    /// `len` values.
    fn typed<T: Clone>(
        &mut self,
        name: &str,
        len: usize,
        kind: &str,
        pick: impl FnOnce(Array<'static>) -> Option<Vec<T>>,
    ) -> Result<Vec<T>> {
        let values = pick(self.take(name)?)
            .ok_or_else(|| self.invalid(format!("section '{name}' is not {kind}")))?;
        self.check_len(name, values.len(), len)?;
        Ok(values)
    }

    /// Refuses a non-finite value: no run saves one (its state would have
    /// failed before), so it is a damaged or forged checkpoint, named here
    /// rather than minutes later by a linear-algebra routine.
    fn finite<T: Copy + Into<f64>>(&self, name: &str, values: &[T]) -> Result<()> {
        match values.iter().position(|&v| !v.into().is_finite()) {
            Some(i) => Err(self.invalid(format!(
                "section '{name}' holds a non-finite value at element {i}"
            ))),
            None => Ok(()),
        }
    }

    pub fn f64s(&mut self, name: &str, len: usize) -> Result<Vec<f64>> {
        let values = self.typed(name, len, "f64", |a| match a {
            Array::F64(v) => Some(v.into_owned()),
            _ => None,
        })?;
        self.finite(name, &values)?;
        Ok(values)
    }

    /// [`Loaded::f64s`] of a section whose infinities are meaningful (a
    /// running maximum starts at -inf); NaN is still refused.
    pub fn f64s_or_infinite(&mut self, name: &str, len: usize) -> Result<Vec<f64>> {
        let values = self.typed(name, len, "f64", |a| match a {
            Array::F64(v) => Some(v.into_owned()),
            _ => None,
        })?;
        if let Some(i) = values.iter().position(|v| v.is_nan()) {
            return Err(self.invalid(format!("section '{name}' holds NaN at element {i}")));
        }
        Ok(values)
    }

    pub fn f32s(&mut self, name: &str, len: usize) -> Result<Vec<f32>> {
        let values = self.typed(name, len, "f32", |a| match a {
            Array::F32(v) => Some(v.into_owned()),
            _ => None,
        })?;
        self.finite(name, &values)?;
        Ok(values)
    }

    pub fn u32s(&mut self, name: &str, len: usize) -> Result<Vec<u32>> {
        self.typed(name, len, "u32", |a| match a {
            Array::U32(v) => Some(v.into_owned()),
            _ => None,
        })
    }

    /// Section `name` as bytes, `len` of them.
    pub fn bytes(&mut self, name: &str, len: usize) -> Result<Vec<u8>> {
        self.typed(name, len, "bytes", |a| match a {
            Array::U8(v) => Some(v.into_owned()),
            _ => None,
        })
    }

    /// A value of `meta`, deserialized.
    pub fn meta<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T> {
        let v = self
            .meta
            .get(key)
            .ok_or_else(|| self.invalid(format!("stage '{}' lacks '{key}'", self.stage)))?;
        T::deserialize(v).map_err(|e| self.invalid(format!("'{key}': {e}")))
    }

    /// `meta[key]` as a pass number no later than `passes` (the passes the
    /// checkpoint says are done).
    pub fn pass_no_later_than(&self, key: &str, passes: usize) -> Result<usize> {
        let p: usize = self.meta(key)?;
        if p > passes {
            return Err(self.invalid(format!(
                "'{key}' = {p} is later than the {passes} passes done"
            )));
        }
        Ok(p)
    }

    /// `meta[key]` as a row index at most `rows` and a multiple of `chunk`
    /// (a block end of some pass).
    pub fn row(&self, key: &str, rows: usize, chunk: usize) -> Result<usize> {
        let r: usize = self.meta(key)?;
        if r > rows || (!r.is_multiple_of(chunk) && r != rows) {
            return Err(self.invalid(format!(
                "'{key}' = {r} is not a block end of a pass over {rows} rows"
            )));
        }
        Ok(r)
    }
}
