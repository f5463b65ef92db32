//! Containers (`.sssf` files and checkpoints) taken apart and rebuilt with
//! every checksum right, written from docs/format.md: what a hostile
//! writer can make, so that the reader's semantic checks, not its
//! checksums, are what a test reaches.

use std::io::{Read, Write};

use serde_json::Value;

/// A section: its table fields and its decoded bytes (or, for a section of
/// zeros too large to hold, only its length).
#[derive(Clone)]
pub struct Section {
    pub name: String,
    pub elem: u8,
    pub filter: u8,
    pub raw: Raw,
}

#[derive(Clone)]
pub enum Raw {
    Bytes(Vec<u8>),
    /// `n` zero bytes, compressed as they stream: a few KB on disk for
    /// gigabytes claimed.
    Zeros(u64),
    /// A frame holding these bytes whose table entry claims only the first
    /// `claimed` of them (raw length and checksum of those): a section
    /// that decompresses to more than it says.
    Overlong {
        bytes: Vec<u8>,
        claimed: usize,
    },
}

#[derive(Clone)]
pub struct Container {
    pub major: u16,
    pub header: Value,
    pub sections: Vec<Section>,
}

fn le64(b: &[u8]) -> u64 {
    u64::from_le_bytes(b[..8].try_into().unwrap())
}

impl Container {
    /// Takes a valid container apart (its sections decompressed and
    /// unshuffled).
    pub fn parse(bytes: &[u8]) -> Self {
        let major = u16::from_le_bytes([bytes[8], bytes[9]]);
        let header_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let count = u32::from_le_bytes(bytes[16..20].try_into().unwrap()) as usize;
        let header = serde_json::from_slice(&bytes[32..32 + header_len]).unwrap();
        let table = 32 + header_len;
        let sections = (0..count)
            .map(|i| {
                let e = &bytes[table + 64 * i..table + 64 * (i + 1)];
                let name_end = e[..16].iter().position(|&b| b == 0).unwrap_or(16);
                let (offset, stored) = (le64(&e[24..]) as usize, le64(&e[32..]) as usize);
                let data = &bytes[offset..offset + stored];
                let size = [0, 4, 8, 4, 1, 2, 8][e[16] as usize];
                let raw = match e[17] {
                    0 => data.to_vec(),
                    1 => unzstd(data),
                    2 => unshuffle(&unzstd(data), size),
                    other => panic!("codec {other}"),
                };
                Section {
                    name: String::from_utf8(e[..name_end].to_vec()).unwrap(),
                    elem: e[16],
                    filter: e[18],
                    raw: Raw::Bytes(raw),
                }
            })
            .collect();
        Container {
            major,
            header,
            sections,
        }
    }

    pub fn section_mut(&mut self, name: &str) -> &mut Vec<u8> {
        let s = self
            .sections
            .iter_mut()
            .find(|s| s.name == name)
            .unwrap_or_else(|| panic!("no section {name}"));
        match &mut s.raw {
            Raw::Bytes(b) => b,
            _ => panic!("{name} is not plain bytes"),
        }
    }

    /// The container's bytes: sections stored raw (codec 0) when `raw`,
    /// else zstd (codec 1); every checksum computed.
    pub fn build(&self, raw: bool) -> Vec<u8> {
        self.build_with_header(&serde_json::to_vec(&self.header).unwrap(), raw)
    }

    /// [`Container::build`] with `header` as the header's bytes, whatever
    /// they are (text no JSON value holds: NaN, deep nesting, not UTF-8).
    pub fn build_with_header(&self, header: &[u8], raw: bool) -> Vec<u8> {
        let header = header.to_vec();
        let mut payloads = Vec::new();
        let mut entries = Vec::new();
        for s in &self.sections {
            let (stored, raw_len, raw_sum, codec) = match &s.raw {
                Raw::Bytes(b) if raw => (b.clone(), b.len() as u64, xxh3(b), 0u8),
                Raw::Bytes(b) => (zstd_of(b), b.len() as u64, xxh3(b), 1u8),
                Raw::Zeros(n) => {
                    let (stored, sum) = zstd_zeros(*n);
                    (stored, *n, sum, 1u8)
                }
                Raw::Overlong { bytes, claimed } => (
                    zstd_of(bytes),
                    *claimed as u64,
                    xxh3(&bytes[..*claimed]),
                    1u8,
                ),
            };
            entries.push((
                s,
                codec,
                stored.len() as u64,
                raw_len,
                raw_sum,
                xxh3(&stored),
            ));
            payloads.push(stored);
        }
        let mut offset = (32 + header.len() + 64 * entries.len()) as u64;
        let mut table = Vec::new();
        for (s, codec, stored_len, raw_len, raw_sum, stored_sum) in entries {
            let mut name = [0u8; 16];
            name[..s.name.len()].copy_from_slice(s.name.as_bytes());
            table.extend_from_slice(&name);
            table.extend_from_slice(&[s.elem, codec, s.filter, 0, 0, 0, 0, 0]);
            for v in [offset, stored_len, raw_len, raw_sum, stored_sum] {
                table.extend_from_slice(&v.to_le_bytes());
            }
            offset += stored_len;
        }
        let mut out = Vec::new();
        out.extend_from_slice(b"\x89SSSF\r\n\x1a");
        out.extend_from_slice(&self.major.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&(self.sections.len() as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        h.update(&out);
        h.update(&header);
        h.update(&table);
        out.extend_from_slice(&h.digest().to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(&table);
        for p in payloads {
            out.extend_from_slice(&p);
        }
        out
    }
}

/// A container's bytes whose preamble fields or table were edited,
/// resealed: the preamble checksum made valid again, so that the reader's
/// later checks are what refuse them.
pub fn resealed(mut b: Vec<u8>) -> Vec<u8> {
    let header_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let count = u32::from_le_bytes(b[16..20].try_into().unwrap()) as usize;
    let end = (32 + header_len + 64 * count).min(b.len());
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    h.update(&b[..24]);
    h.update(&b[32..end]);
    b[24..32].copy_from_slice(&h.digest().to_le_bytes());
    b
}

fn xxh3(b: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(b)
}

fn unzstd(b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    zstd::stream::read::Decoder::new(b)
        .unwrap()
        .read_to_end(&mut out)
        .unwrap();
    out
}

fn zstd_of(b: &[u8]) -> Vec<u8> {
    zstd::stream::encode_all(b, 3).unwrap()
}

/// `n` zeros compressed, and their checksum, streamed a MiB at a time.
fn zstd_zeros(n: u64) -> (Vec<u8>, u64) {
    let chunk = vec![0u8; 1 << 20];
    let mut enc = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    let mut left = n;
    while left > 0 {
        let k = left.min(chunk.len() as u64) as usize;
        enc.write_all(&chunk[..k]).unwrap();
        h.update(&chunk[..k]);
        left -= k as u64;
    }
    (enc.finish().unwrap(), h.digest())
}

fn unshuffle(data: &[u8], size: usize) -> Vec<u8> {
    let n = data.len() / size;
    let mut out = vec![0u8; data.len()];
    for b in 0..size {
        for i in 0..n {
            out[i * size + b] = data[b * n + i];
        }
    }
    out
}
