//! The crate's one `unsafe` module: read-only memory maps and page advice.
//!
//! # Safety argument
//!
//! * **Mapping.** `Mmap::map` is unsafe because another process could
//!   truncate or rewrite the file while it is mapped; reading a truncated page
//!   raises SIGBUS and a rewrite changes bytes we have already validated.
//!   sssfactor maps only its *inputs*, never writes through the mapping, and
//!   documents (docs/architecture.md) that an input must not be modified while
//!   a command reads it, the same contract as ripgrep's and git's mmap use.
//! * **Dropping pages.** `MADV_DONTNEED` on a private or anonymous mapping
//!   would discard data, so memmap2 marks it unsafe. Our mapping is a
//!   read-only *shared* file mapping: the kernel drops the pages from our
//!   resident set and re-reads them from the file if they are touched again,
//!   so every byte keeps its value and slices borrowed from the map stay
//!   valid. It changes residency, never contents.

#![allow(unsafe_code)]

use memmap2::{Advice, Mmap, UncheckedAdvice};

pub(super) struct MappedFile {
    map: Mmap,
}

impl MappedFile {
    pub(super) fn map(file: &std::fs::File) -> std::io::Result<Self> {
        // SAFETY: see the module documentation: inputs are not modified while read.
        let map = unsafe { Mmap::map(file)? };
        Ok(MappedFile { map })
    }

    pub(super) fn bytes(&self) -> &[u8] {
        &self.map
    }

    pub(super) fn advise_sequential(&self) {
        // Advice is a hint; failure only costs speed.
        let _ = self.map.advise(Advice::Sequential);
    }

    fn clamp(&self, start: usize, len: usize) -> Option<(usize, usize)> {
        let end = start.saturating_add(len).min(self.map.len());
        (start < end).then_some((start, end - start))
    }

    /// Asks the kernel to read `start .. start + len` ahead.
    pub(super) fn will_need(&self, start: usize, len: usize) {
        if let Some((s, l)) = self.clamp(start, len) {
            let _ = self.map.advise_range(Advice::WillNeed, s, l);
        }
    }

    /// Drops the pages of `start .. start + len` from the resident set.
    pub(super) fn release(&self, start: usize, len: usize) {
        if let Some((s, l)) = self.clamp(start, len) {
            // SAFETY: a read-only shared file mapping; DONTNEED changes
            // residency only (module documentation).
            let _ = unsafe {
                self.map
                    .unchecked_advise_range(UncheckedAdvice::DontNeed, s, l)
            };
        }
    }
}
