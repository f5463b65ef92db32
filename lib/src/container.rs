//! The `.sssf` container: a preamble, a JSON header, a section table and
//! zstd-compressed sections, every byte covered by a checksum. The layout is
//! specified byte by byte in docs/format.md; this file is its only
//! implementation.

use std::io::Write;
use std::path::Path;

use xxhash_rust::xxh3::xxh3_64;

use crate::error::{Error, Result};

pub const MAGIC: [u8; 8] = *b"\x89SSSF\r\n\x1a";
/// The major version of plain-float files (and checkpoints)...
pub const MAJOR: u16 = 1;
/// ...and of files whose sections hold quantized integer codes.
pub const MAJOR_QUANTIZED: u16 = 2;
pub const MINOR: u16 = 0;
pub const PREAMBLE_LEN: usize = 32;
pub const ENTRY_LEN: usize = 64;
const MAX_HEADER_LEN: u32 = 16 << 20;
const MAX_SECTIONS: u32 = 64;

/// Element type of a section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElemType {
    F32 = 1,
    F64 = 2,
    U32 = 3,
    /// Unsigned integers of 1, 2 and 8 bytes: the zigzag-coded residuals
    /// of quantized sections, as narrow as their largest value allows.
    U8 = 4,
    U16 = 5,
    U64 = 6,
}

impl ElemType {
    pub fn size(self) -> usize {
        match self {
            ElemType::U8 => 1,
            ElemType::U16 => 2,
            ElemType::F32 | ElemType::U32 => 4,
            ElemType::F64 | ElemType::U64 => 8,
        }
    }
    /// The type's name: f32, f64, u8, u16, u32, u64.
    pub fn name(self) -> &'static str {
        match self {
            ElemType::F32 => "f32",
            ElemType::F64 => "f64",
            ElemType::U8 => "u8",
            ElemType::U16 => "u16",
            ElemType::U32 => "u32",
            ElemType::U64 => "u64",
        }
    }

    fn from_code(c: u8) -> Option<Self> {
        match c {
            1 => Some(ElemType::F32),
            2 => Some(ElemType::F64),
            3 => Some(ElemType::U32),
            4 => Some(ElemType::U8),
            5 => Some(ElemType::U16),
            6 => Some(ElemType::U64),
            _ => None,
        }
    }
}

/// How a section's bytes are stored: as they are (checkpoints, written
/// often and read once, skip compression)...
pub const CODEC_RAW: u8 = 0;
/// ...as one zstd frame...
pub const CODEC_ZSTD: u8 = 1;
/// ...or byte-shuffled (all first bytes of the elements, then all second bytes, ...)
/// before zstd: floats of similar magnitude share exponent bytes, which
/// compress far better once gathered.
pub const CODEC_SHUFFLE_ZSTD: u8 = 2;

/// A section's name, type and a producer of its little-endian raw bytes:
/// sections are produced, checksummed and compressed one at a time, so only
/// one section's raw bytes exist at once beside the model.
pub struct Section<'a> {
    pub name: &'static str,
    pub elem: ElemType,
    /// A byte the container stores for the format's reader and does not
    /// interpret (the predictor of a quantized section; 0 elsewhere).
    pub filter: u8,
    /// Bytes the format compressed itself (zstd frames): stored raw.
    pub precoded: bool,
    pub raw: Box<dyn FnOnce() -> Vec<u8> + 'a>,
}

impl Section<'_> {
    /// A writer's codec: raw where precoded, plain zstd for u32 and u8.
    fn codec(&self) -> u8 {
        if self.precoded {
            return CODEC_RAW;
        }
        match self.elem {
            ElemType::U32 | ElemType::U8 => CODEC_ZSTD,
            _ => CODEC_SHUFFLE_ZSTD,
        }
    }
}

/// A section's stored bytes: `raw` compressed as `codec` says.
fn stored(codec: u8, elem: ElemType, raw: &[u8]) -> std::io::Result<Vec<u8>> {
    match codec {
        CODEC_RAW => Ok(raw.to_vec()),
        CODEC_ZSTD => zstd::bulk::compress(raw, 9),
        _ => zstd::bulk::compress(&shuffle(raw, elem.size()), 9),
    }
}

/// The bytes a section of `elem` values whose little-endian bytes are
/// `raw` takes in a file that [`write_container`] writes (its table entry
/// aside).
pub fn stored_len(elem: ElemType, raw: &[u8]) -> std::io::Result<u64> {
    let section = Section {
        name: "",
        elem,
        filter: 0,
        precoded: false,
        raw: Box::new(Vec::new),
    };
    Ok(stored(section.codec(), elem, raw)?.len() as u64)
}

fn shuffle(raw: &[u8], size: usize) -> Vec<u8> {
    let n = raw.len() / size;
    let mut out = vec![0u8; raw.len()];
    for (i, e) in raw.chunks_exact(size).enumerate() {
        for (b, &byte) in e.iter().enumerate() {
            out[b * n + i] = byte;
        }
    }
    out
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

/// One table entry, as written.
struct Entry {
    name: &'static str,
    elem: ElemType,
    codec: u8,
    filter: u8,
    stored_len: u64,
    raw_len: u64,
    raw_sum: u64,
    stored_sum: u64,
}

/// The preamble, header and section table for `entries`, whose payloads
/// follow in order.
fn frame(major: u16, header_json: &[u8], entries: &[Entry]) -> Vec<u8> {
    let table_len = entries.len() * ENTRY_LEN;
    let mut offset = (PREAMBLE_LEN + header_json.len() + table_len) as u64;
    let mut table = Vec::with_capacity(table_len);
    for s in entries {
        let mut name = [0u8; 16];
        name[..s.name.len()].copy_from_slice(s.name.as_bytes());
        table.extend_from_slice(&name);
        table.push(s.elem as u8);
        table.push(s.codec);
        table.push(s.filter);
        table.extend_from_slice(&[0u8; 5]);
        table.extend_from_slice(&offset.to_le_bytes());
        table.extend_from_slice(&s.stored_len.to_le_bytes());
        table.extend_from_slice(&s.raw_len.to_le_bytes());
        table.extend_from_slice(&s.raw_sum.to_le_bytes());
        table.extend_from_slice(&s.stored_sum.to_le_bytes());
        offset += s.stored_len;
    }
    let mut out = Vec::with_capacity(PREAMBLE_LEN + header_json.len() + table_len);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&major.to_le_bytes());
    out.extend_from_slice(&MINOR.to_le_bytes());
    out.extend_from_slice(&(header_json.len() as u32).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u32).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    let mut hasher = xxhash_rust::xxh3::Xxh3::new();
    hasher.update(&out);
    hasher.update(header_json);
    hasher.update(&table);
    out.extend_from_slice(&hasher.digest().to_le_bytes());
    out.extend_from_slice(header_json);
    out.extend_from_slice(&table);
    out
}

/// Serializes a container of format version `major` to `w`, sections
/// compressed (plain zstd for u32 and u8, byte-shuffled zstd for the rest). Sections are compressed first, so
/// the table can hold their final offsets; a factored file is a few
/// percent of the data it models.
pub fn write_container(
    w: &mut dyn Write,
    major: u16,
    header_json: &[u8],
    sections: Vec<Section<'_>>,
) -> std::io::Result<()> {
    let mut entries = Vec::with_capacity(sections.len());
    let mut payloads = Vec::with_capacity(sections.len());
    for s in sections {
        let codec = s.codec();
        let raw = (s.raw)();
        let bytes = stored(codec, s.elem, &raw)?;
        entries.push(Entry {
            name: s.name,
            elem: s.elem,
            codec,
            filter: s.filter,
            stored_len: bytes.len() as u64,
            raw_len: raw.len() as u64,
            raw_sum: xxh3_64(&raw),
            stored_sum: xxh3_64(&bytes),
        });
        payloads.push(bytes);
    }
    w.write_all(&frame(major, header_json, &entries))?;
    for p in &payloads {
        w.write_all(p)?;
    }
    Ok(())
}

/// Feeds a section's little-endian bytes, in order, to a sink.
pub type Feed<'a> =
    Box<dyn Fn(&mut dyn FnMut(&[u8]) -> std::io::Result<()>) -> std::io::Result<()> + 'a>;

/// A section stored raw (codec 0), produced piece by piece.
pub struct RawSection<'a> {
    pub name: &'static str,
    pub elem: ElemType,
    pub raw_len: u64,
    /// Called twice: once to checksum, once to write.
    pub feed: Feed<'a>,
}

/// Serializes a container of raw sections to `w` without holding a copy of
/// any section: one pass over the sections' bytes computes the checksums
/// the table needs, a second writes them (checkpoints, whose state can be
/// as large as the model).
pub fn write_raw_container(
    w: &mut dyn Write,
    header_json: &[u8],
    sections: &[RawSection<'_>],
) -> std::io::Result<()> {
    let mut entries = Vec::with_capacity(sections.len());
    for s in sections {
        let mut hasher = xxhash_rust::xxh3::Xxh3::new();
        let mut len = 0u64;
        (s.feed)(&mut |bytes| {
            hasher.update(bytes);
            len += bytes.len() as u64;
            Ok(())
        })?;
        if len != s.raw_len {
            return Err(std::io::Error::other(format!(
                "section '{}' fed {len} bytes, {} declared",
                s.name, s.raw_len
            )));
        }
        let sum = hasher.digest();
        entries.push(Entry {
            name: s.name,
            elem: s.elem,
            codec: CODEC_RAW,
            filter: 0,
            stored_len: len,
            raw_len: len,
            raw_sum: sum,
            stored_sum: sum,
        });
    }
    w.write_all(&frame(MAJOR, header_json, &entries))?;
    for s in sections {
        (s.feed)(&mut |bytes| w.write_all(bytes))?;
    }
    Ok(())
}

/// A section as read: its name, element type, filter byte (see
/// [`Section::filter`]) and decoded bytes.
pub struct ReadSection {
    pub name: String,
    pub elem: ElemType,
    pub filter: u8,
    pub raw: Vec<u8>,
}

/// Given a container's major version, header JSON and a section's name and
/// element type, the byte length the section must have, or why it cannot.
pub type ExpectedLen<'a> =
    dyn Fn(u16, &[u8], &str, ElemType) -> std::result::Result<u64, String> + 'a;

/// A container's preamble, header and section table, verified (the
/// header checksum; every section's offset, bounds, declared length and
/// stored checksum), nothing decompressed: what header-only readers need,
/// and what tells a reader the memory the sections will take.
pub struct Table {
    pub major: u16,
    pub header_json: Vec<u8>,
    pub entries: Vec<TableEntry>,
}

/// One verified section table entry.
#[derive(Clone, Debug)]
pub struct TableEntry {
    pub name: String,
    pub elem: ElemType,
    pub codec: u8,
    pub filter: u8,
    pub offset: u64,
    pub stored_len: u64,
    pub raw_len: u64,
    raw_sum: u64,
}

impl Table {
    /// The bytes the sections decode to, together.
    pub fn raw_bytes(&self) -> u64 {
        self.entries
            .iter()
            .fold(0u64, |sum, e| sum.saturating_add(e.raw_len))
    }
}

/// Reads and verifies a container's table (see [`Table`]) for one of the
/// major versions `majors`. `expected_raw` gives the byte length a section
/// must have (from the header), so a hostile length is refused here,
/// before anything is allocated from it.
pub fn read_table(
    path: &Path,
    bytes: &[u8],
    majors: &[u16],
    expected_raw: &ExpectedLen<'_>,
) -> Result<Table> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    if bytes.len() < PREAMBLE_LEN {
        return Err(bad(format!(
            "file is {} bytes, shorter than the 32-byte preamble",
            bytes.len()
        )));
    }
    if bytes[..8] != MAGIC {
        return Err(bad("missing the \\x89SSSF magic (not an .sssf file)".into()));
    }
    let major = u16::from_le_bytes([bytes[8], bytes[9]]);
    let minor = u16::from_le_bytes([bytes[10], bytes[11]]);
    if !majors.contains(&major) {
        let known: Vec<String> = majors.iter().map(|m| format!("{m}.x")).collect();
        return Err(bad(format!(
            "format version {major}.{minor}; this build reads version {}",
            known.join(" and ")
        )));
    }
    let header_len = u32::from_le_bytes(bytes[12..16].try_into().expect("4"));
    let count = u32::from_le_bytes(bytes[16..20].try_into().expect("4"));
    if header_len > MAX_HEADER_LEN {
        return Err(bad(format!(
            "header length {header_len} exceeds {MAX_HEADER_LEN}"
        )));
    }
    if count > MAX_SECTIONS {
        return Err(bad(format!(
            "{count} sections exceed the limit of {MAX_SECTIONS}"
        )));
    }
    let table_start = PREAMBLE_LEN + header_len as usize;
    let table_end = table_start + count as usize * ENTRY_LEN;
    if bytes.len() < table_end {
        return Err(bad(format!(
            "truncated: header and section table need {table_end} bytes, the file has {}",
            bytes.len()
        )));
    }
    let mut hasher = xxhash_rust::xxh3::Xxh3::new();
    hasher.update(&bytes[..24]);
    hasher.update(&bytes[PREAMBLE_LEN..table_end]);
    let want = u64::from_le_bytes(bytes[24..32].try_into().expect("8"));
    if hasher.digest() != want {
        return Err(bad(
            "header checksum mismatch (the preamble, header or section table is corrupted)".into(),
        ));
    }
    let header_json = bytes[PREAMBLE_LEN..table_start].to_vec();
    let mut entries = Vec::with_capacity(count as usize);
    let mut expected_offset = table_end as u64;
    for i in 0..count as usize {
        let raw_entry = &bytes[table_start + i * ENTRY_LEN..][..ENTRY_LEN];
        let entry = read_entry(
            path,
            bytes,
            i,
            raw_entry,
            expected_offset,
            (major, &header_json),
            expected_raw,
        )?;
        expected_offset = entry.offset + entry.stored_len;
        entries.push(entry);
    }
    if expected_offset != bytes.len() as u64 {
        return Err(bad(format!(
            "{} unexpected bytes after the last section",
            bytes.len() as u64 - expected_offset
        )));
    }
    Ok(Table {
        major,
        header_json,
        entries,
    })
}

/// Section `i`'s table entry `e`, verified: its offset (the end of the
/// previous section), its bounds, its declared length against what the
/// header implies, and its stored checksum.
fn read_entry(
    path: &Path,
    bytes: &[u8],
    i: usize,
    e: &[u8],
    expected_offset: u64,
    (major, header_json): (u16, &[u8]),
    expected_raw: &ExpectedLen<'_>,
) -> Result<TableEntry> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    let name_end = e[..16].iter().position(|&b| b == 0).unwrap_or(16);
    let name = std::str::from_utf8(&e[..name_end])
        .map_err(|_| bad(format!("section {i} has a non-UTF-8 name")))?
        .to_string();
    let elem = ElemType::from_code(e[16]).ok_or_else(|| {
        bad(format!(
            "section '{name}' has unknown element type {}",
            e[16]
        ))
    })?;
    let codec = e[17];
    let le = |r: std::ops::Range<usize>| u64::from_le_bytes(e[r].try_into().expect("8"));
    let (offset, stored_len, raw_len) = (le(24..32), le(32..40), le(40..48));
    let (raw_sum, stored_sum) = (le(48..56), le(56..64));
    if offset != expected_offset {
        return Err(bad(format!(
            "section '{name}' starts at {offset}, expected {expected_offset}"
        )));
    }
    let end = offset
        .checked_add(stored_len)
        .filter(|&end| end <= bytes.len() as u64)
        .ok_or_else(|| {
            bad(format!(
                "truncated: section '{name}' needs bytes {offset}..{} but the file has {}",
                offset.saturating_add(stored_len),
                bytes.len()
            ))
        })?;
    let want_raw = expected_raw(major, header_json, &name, elem).map_err(&bad)?;
    if raw_len != want_raw {
        return Err(bad(format!(
            "section '{name}' holds {raw_len} bytes, the header's shape needs {want_raw}"
        )));
    }
    let data = &bytes[offset as usize..end as usize];
    if xxh3_64(data) != stored_sum {
        return Err(bad(format!(
            "section '{name}' is corrupted (stored checksum mismatch)"
        )));
    }
    if !matches!(codec, CODEC_RAW | CODEC_ZSTD | CODEC_SHUFFLE_ZSTD) {
        return Err(bad(format!("section '{name}' has unknown codec {codec}")));
    }
    if codec == CODEC_RAW && stored_len != raw_len {
        return Err(bad(format!(
            "section '{name}' is stored raw in {stored_len} bytes, expected {raw_len}"
        )));
    }
    Ok(TableEntry {
        name,
        elem,
        codec,
        filter: e[18],
        offset,
        stored_len,
        raw_len,
        raw_sum,
    })
}

/// The sections of a verified table, decompressed and checked, in table
/// order; refused before any decompression if they would decode to more
/// than `max_raw` bytes (a file of a few KB may declare gigabytes).
pub fn decode_sections(
    path: &Path,
    bytes: &[u8],
    table: &Table,
    max_raw: u64,
) -> Result<Vec<ReadSection>> {
    let raw = table.raw_bytes();
    if raw > max_raw {
        return Err(Error::Budget {
            budget: max_raw,
            needed: raw,
            what: format!(
                "{}: its sections decode to {}",
                path.display(),
                crate::budget::human(raw)
            ),
        });
    }
    table
        .entries
        .iter()
        .map(|e| decode_section(path, bytes, e))
        .collect()
}

/// A verified entry's section, decompressed and checked against its raw
/// checksum.
fn decode_section(path: &Path, bytes: &[u8], e: &TableEntry) -> Result<ReadSection> {
    let bad = |reason: String| Error::Format {
        path: path.into(),
        reason,
    };
    let name = &e.name;
    let data = &bytes[e.offset as usize..(e.offset + e.stored_len) as usize];
    let raw = match e.codec {
        CODEC_RAW => data.to_vec(),
        CODEC_ZSTD => {
            decompress(data, e.raw_len).map_err(|r| bad(format!("section '{name}' {r}")))?
        }
        _ => unshuffle(
            &decompress(data, e.raw_len).map_err(|r| bad(format!("section '{name}' {r}")))?,
            e.elem.size(),
        ),
    };
    if xxh3_64(&raw) != e.raw_sum {
        return Err(bad(format!(
            "section '{name}' is corrupted (checksum mismatch)"
        )));
    }
    Ok(ReadSection {
        name: name.clone(),
        elem: e.elem,
        filter: e.filter,
        raw,
    })
}

/// Decompresses one zstd frame that must hold exactly `raw_len` bytes.
/// Streamed, so memory grows with what the frame really holds, not with
/// what a (possibly hostile) table claims; one byte more than claimed is
/// read to notice an overlong section.
fn decompress(data: &[u8], raw_len: u64) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let mut decoded = Vec::new();
    let decoder = zstd::stream::read::Decoder::with_buffer(data)
        .map_err(|e| format!("does not decompress: {e}"))?;
    decoder
        .take(raw_len.saturating_add(1))
        .read_to_end(&mut decoded)
        .map_err(|e| format!("does not decompress: {e}"))?;
    if decoded.len() as u64 != raw_len {
        return Err(format!(
            "decompresses to {} bytes, expected {raw_len}",
            decoded.len()
        ));
    }
    Ok(decoded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffle_round_trips() {
        let raw: Vec<u8> = (0..48u8).collect();
        assert_eq!(unshuffle(&shuffle(&raw, 4), 4), raw);
        assert_eq!(unshuffle(&shuffle(&raw, 8), 8), raw);
    }
}
