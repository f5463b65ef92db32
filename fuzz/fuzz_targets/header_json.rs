//! A model's header JSON on arbitrary bytes, sealed in a container with a
//! valid checksum (so the reader's JSON rules, not its checksums, are what
//! the bytes reach): docs/format.md's limits (64 deep, no lone surrogate)
//! and serde's types; an error naming the file, never a panic or a stack
//! overflow, whatever the nesting.
#![no_main]

use libfuzzer_sys::fuzz_target;

/// A container of `header` and no sections, every checksum right.
fn sealed(header: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(b"\x89SSSF\r\n\x1a");
    out.extend_from_slice(&1u16.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(&out);
    h.update(header);
    out.extend_from_slice(&h.digest().to_le_bytes());
    out.extend_from_slice(header);
    out
}

fuzz_target!(|data: &[u8]| {
    if data.len() > 1 << 20 {
        return;
    }
    let path = std::path::Path::new("fuzz.sssf");
    match sssfactor::model::header_from_bytes(path, &sealed(data)) {
        // no sections: a header that passed every check still lacks them
        Ok((h, sizes)) => assert!(sizes.is_empty() && h.format == "sssf"),
        Err(e) => assert!(e.to_string().starts_with("fuzz.sssf: "), "{e}"),
    }
});
