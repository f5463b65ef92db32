//! `--nonfinite zero`: a source that replaces NaN and infinite values by 0
//! and counts them, for captures where a few pixels are known to be dead.
//! Without it, a non-finite value is an error naming row, offset and channel
//! (see [`crate::preprocess`]).

use std::sync::atomic::{AtomicU64, Ordering};

use super::{Fingerprint, RowSource, Shape};
use crate::error::Result;

/// Wraps a source; every pass reads every value once, so
/// [`ZeroNonFinite::replaced_per_pass`] is the number of values replaced.
/// When not `enabled` it passes rows through untouched (and counts nothing),
/// so callers can wrap unconditionally.
pub struct ZeroNonFinite<'a> {
    inner: Box<dyn RowSource + 'a>,
    enabled: bool,
    replaced: AtomicU64,
    rows_read: AtomicU64,
}

impl<'a> ZeroNonFinite<'a> {
    pub fn new(inner: Box<dyn RowSource + 'a>, enabled: bool) -> Self {
        ZeroNonFinite {
            inner,
            enabled,
            replaced: AtomicU64::new(0),
            rows_read: AtomicU64::new(0),
        }
    }

    /// Values replaced in one full pass over the data.
    pub fn replaced_per_pass(&self) -> u64 {
        let passes =
            self.rows_read.load(Ordering::Relaxed) / self.inner.shape().rows().max(1) as u64;
        self.replaced.load(Ordering::Relaxed) / passes.max(1)
    }
}

impl RowSource for ZeroNonFinite<'_> {
    fn shape(&self) -> Shape {
        self.inner.shape()
    }
    fn name(&self) -> String {
        self.inner.name()
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        self.inner.read_rows(first, out)?;
        if !self.enabled {
            return Ok(());
        }
        let mut n = 0u64;
        for v in out.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
                n += 1;
            }
        }
        self.replaced.fetch_add(n, Ordering::Relaxed);
        self.rows_read.fetch_add(
            (out.len() / self.inner.shape().row_len()) as u64,
            Ordering::Relaxed,
        );
        Ok(())
    }
    fn will_need(&self, first: usize, count: usize) {
        self.inner.will_need(first, count)
    }
    fn done_with(&self, first: usize, count: usize) {
        self.inner.done_with(first, count)
    }
    fn fingerprint(&self) -> Option<Fingerprint> {
        self.inner.fingerprint()
    }
    fn read_digest(&self) -> Option<std::sync::Arc<super::ReadDigest>> {
        self.inner.read_digest()
    }
    fn rows_bytes(&self, rows: usize) -> Option<&[u8]> {
        self.inner.rows_bytes(rows)
    }
}
