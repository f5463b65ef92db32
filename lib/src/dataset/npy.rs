//! The `.npy` header: parsing what numpy writes, refusing everything else
//! with a reason, and writing headers for the datasets we produce.
//!
//! Parsing is written by hand rather than taken from a crate because we need
//! three things the crates do not give together: the exact byte offset of the
//! data (to memory-map it), float16 input, and a refusal *before any
//! allocation* of shapes that overflow or exceed the file.

use super::shape::{Layout, Shape};

/// Element types accepted in a dataset; all are read as `f32`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F16,
    F32,
    F64,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F16 => 2,
            DType::F32 => 4,
            DType::F64 => 8,
        }
    }
    pub fn descr(self) -> &'static str {
        match self {
            DType::F16 => "<f2",
            DType::F32 => "<f4",
            DType::F64 => "<f8",
        }
    }
}

/// What the header of an Rd dataset says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NpyHeader {
    pub dtype: DType,
    pub shape: Shape,
    /// Byte offset of the first element.
    pub data_offset: usize,
}

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// numpy itself never writes a header longer than this; anything larger is hostile.
const MAX_HEADER_LEN: usize = 1 << 20;

/// Parse the header at the start of `bytes` (which may be the whole file or
/// only its beginning) for a file of `file_len` bytes. Errors are reasons,
/// to be wrapped with the file name by the caller.
pub fn parse_header(bytes: &[u8], file_len: u64, layout: Layout) -> Result<NpyHeader, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("missing the \\x93NUMPY magic (not a .npy file)".into());
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len_bytes, utf8) = match major {
        1 => (2usize, false),
        2 => (4, false),
        3 => (4, true),
        _ => {
            return Err(format!(
                "format version {major}.{minor} is not supported (1.0, 2.0, 3.0 are)"
            ));
        }
    };
    let prefix = 8 + len_bytes;
    if bytes.len() < prefix {
        return Err("file ends inside the header length".into());
    }
    let header_len = if len_bytes == 2 {
        u16::from_le_bytes([bytes[8], bytes[9]]) as usize
    } else {
        u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize
    };
    if header_len > MAX_HEADER_LEN {
        return Err(format!(
            "header claims {header_len} bytes, more than any numpy header"
        ));
    }
    let data_offset = prefix + header_len;
    if bytes.len() < data_offset {
        return Err(format!(
            "file ends inside the header ({} of {data_offset} bytes present)",
            bytes.len()
        ));
    }
    let text = &bytes[prefix..data_offset];
    let text = if utf8 {
        std::str::from_utf8(text).map_err(|_| "header is not UTF-8".to_string())?
    } else {
        if !text.is_ascii() {
            return Err("header is not ASCII".into());
        }
        std::str::from_utf8(text).expect("ASCII is UTF-8")
    };
    let dict = parse_dict(text)?;
    let descr = dict.descr.ok_or("header has no 'descr' key")?;
    let fortran = dict
        .fortran_order
        .ok_or("header has no 'fortran_order' key")?;
    let dims = dict.shape.ok_or("header has no 'shape' key")?;
    let dtype = match descr.as_str() {
        "<f4" => DType::F32,
        "<f8" => DType::F64,
        "<f2" => DType::F16,
        ">f4" | ">f8" | ">f2" => {
            return Err(format!(
                "dtype '{descr}' is big-endian; only little-endian is supported"
            ));
        }
        other => {
            return Err(format!(
                "dtype '{other}' is not supported (use '<f4'; '<f8' and '<f2' are converted)"
            ));
        }
    };
    if fortran {
        return Err("array is in Fortran order; C order is required".into());
    }
    if dims.len() != 5 {
        return Err(format!(
            "shape {} has {} dimensions; an Rd dataset has 5 (H, W, KH, KW, C)",
            fmt_dims(&dims),
            dims.len()
        ));
    }
    let shape = Shape {
        h: dims[0],
        w: dims[1],
        kh: dims[2],
        kw: dims[3],
        c: dims[4],
    };
    match layout {
        Layout::Offset => shape.validate(),
        Layout::Full => shape.validate_full(),
    }
    .map_err(|e| format!("shape {}: {e}", fmt_dims(&dims)))?;
    let data_bytes = shape
        .element_count()
        .and_then(|n| n.checked_mul(dtype.size() as u64))
        .ok_or_else(|| format!("shape {} overflows", fmt_dims(&dims)))?;
    let expected = data_bytes
        .checked_add(data_offset as u64)
        .ok_or_else(|| format!("shape {} overflows", fmt_dims(&dims)))?;
    if expected != file_len {
        return Err(format!(
            "shape {} of {} needs {expected} bytes but the file has {file_len}{}",
            fmt_dims(&dims),
            descr,
            if file_len < expected {
                " (truncated?)"
            } else {
                " (trailing bytes)"
            }
        ));
    }
    Ok(NpyHeader {
        dtype,
        shape,
        data_offset,
    })
}

fn fmt_dims(dims: &[u64]) -> String {
    let inner: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("({})", inner.join(", "))
}

#[derive(Default)]
struct Dict {
    descr: Option<String>,
    fortran_order: Option<bool>,
    shape: Option<Vec<u64>>,
}

/// A cursor over the Python literal numpy writes: `{'descr': '<f4',
/// 'fortran_order': False, 'shape': (2, 3), }` padded with spaces.
struct Cursor<'a> {
    s: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn skip_ws(&mut self) {
        while self.pos < self.s.len() && (self.s[self.pos] as char).is_ascii_whitespace() {
            self.pos += 1;
        }
    }
    fn peek(&mut self) -> Option<u8> {
        self.skip_ws();
        self.s.get(self.pos).copied()
    }
    fn expect(&mut self, c: u8) -> Result<(), String> {
        match self.peek() {
            Some(x) if x == c => {
                self.pos += 1;
                Ok(())
            }
            Some(x) => Err(format!(
                "header: expected '{}' at byte {}, found '{}'",
                c as char, self.pos, x as char
            )),
            None => Err(format!("header: expected '{}', found the end", c as char)),
        }
    }
    fn string(&mut self) -> Result<String, String> {
        let quote = match self.peek() {
            Some(q @ (b'\'' | b'"')) => q,
            _ => {
                return Err(format!(
                    "header: expected a quoted string at byte {}",
                    self.pos
                ));
            }
        };
        self.pos += 1;
        let start = self.pos;
        while self.pos < self.s.len() && self.s[self.pos] != quote {
            self.pos += 1;
        }
        if self.pos >= self.s.len() {
            return Err("header: unterminated string".into());
        }
        let out = String::from_utf8_lossy(&self.s[start..self.pos]).into_owned();
        self.pos += 1;
        Ok(out)
    }
    fn word(&mut self) -> &str {
        self.skip_ws();
        let start = self.pos;
        while self.pos < self.s.len()
            && (self.s[self.pos].is_ascii_alphanumeric() || self.s[self.pos] == b'_')
        {
            self.pos += 1;
        }
        std::str::from_utf8(&self.s[start..self.pos]).unwrap_or("")
    }
    /// What stands at the cursor, for a message about a value that is not
    /// a word: up to the next delimiter, at most 24 characters, or "the end".
    fn token(&mut self) -> String {
        self.skip_ws();
        let rest = &self.s[self.pos..];
        let end = rest
            .iter()
            .position(|&b| matches!(b, b',' | b')' | b'}') || b.is_ascii_whitespace())
            .unwrap_or(rest.len())
            .clamp(rest.len().min(1), 24);
        if rest.is_empty() {
            "the end".into()
        } else {
            format!("'{}'", String::from_utf8_lossy(&rest[..end]))
        }
    }
    fn tuple(&mut self) -> Result<Vec<u64>, String> {
        self.expect(b'(')?;
        let mut dims = Vec::new();
        loop {
            if self.peek() == Some(b')') {
                self.pos += 1;
                return Ok(dims);
            }
            let at = self.pos;
            let w = self.word().to_string();
            let w = w.strip_suffix('L').unwrap_or(&w);
            let d: u64 = w.parse().map_err(|_| {
                let shown = if w.is_empty() {
                    self.token()
                } else {
                    format!("'{w}'")
                };
                format!("header: shape entry {shown} at byte {at} is not a non-negative integer")
            })?;
            if dims.len() >= 32 {
                return Err("header: shape has more than 32 dimensions".into());
            }
            dims.push(d);
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b')') => {}
                _ => {
                    return Err(format!(
                        "header: malformed shape tuple at byte {}",
                        self.pos
                    ));
                }
            }
        }
    }
}

fn parse_dict(text: &str) -> Result<Dict, String> {
    let mut cur = Cursor {
        s: text.as_bytes(),
        pos: 0,
    };
    let mut dict = Dict::default();
    cur.expect(b'{')?;
    loop {
        if cur.peek() == Some(b'}') {
            cur.pos += 1;
            break;
        }
        let key = cur.string()?;
        cur.expect(b':')?;
        match key.as_str() {
            "descr" => dict.descr = Some(cur.string()?),
            "fortran_order" => {
                let at = cur.pos;
                dict.fortran_order = Some(match cur.word() {
                    "True" => true,
                    "False" => false,
                    other => {
                        let shown = if other.is_empty() {
                            cur.pos = at;
                            cur.token()
                        } else {
                            format!("'{other}'")
                        };
                        return Err(format!("header: fortran_order is {shown}, not True/False"));
                    }
                })
            }
            "shape" => dict.shape = Some(cur.tuple()?),
            other => return Err(format!("header: unexpected key '{other}'")),
        }
        match cur.peek() {
            Some(b',') => cur.pos += 1,
            Some(b'}') => {}
            _ => return Err(format!("header: expected ',' or '}}' at byte {}", cur.pos)),
        }
    }
    if cur.peek().is_some() {
        return Err(format!(
            "header: unexpected text after the dictionary at byte {}",
            cur.pos
        ));
    }
    Ok(dict)
}

/// The header bytes (magic through padding) of a C-ordered little-endian
/// float32 array of `shape`, padded so the data starts on a 64-byte boundary.
pub fn write_header_f32(shape: &Shape) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {}, {}, {}), }}",
        shape.h, shape.w, shape.kh, shape.kw, shape.c
    );
    // Version 1.0 holds headers up to 65535 bytes; ours are always far shorter.
    let unpadded = 10 + dict.len() + 1;
    let total = unpadded.div_ceil(64) * 64;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&((total - 10) as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(total - 1, b' ');
    out.push(b'\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_for(shape: &Shape) -> (Vec<u8>, u64) {
        let h = write_header_f32(shape);
        let len = h.len() as u64 + shape.element_count().unwrap() * 4;
        (h, len)
    }

    #[test]
    fn written_headers_parse_back() {
        let shape = Shape {
            h: 3,
            w: 5,
            kh: 7,
            kw: 9,
            c: 3,
        };
        let (h, len) = file_for(&shape);
        assert_eq!(h.len() % 64, 0);
        let parsed = parse_header(&h, len, Layout::Offset).unwrap();
        assert_eq!(parsed.shape, shape);
        assert_eq!(parsed.dtype, DType::F32);
        assert_eq!(parsed.data_offset, h.len());
    }

    #[test]
    fn refuses_wrong_size_and_big_endian() {
        let shape = Shape {
            h: 2,
            w: 2,
            kh: 3,
            kw: 3,
            c: 1,
        };
        let (h, len) = file_for(&shape);
        let err = parse_header(&h, len - 1, Layout::Offset).unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        let mut be = h.clone();
        let at = be.windows(3).position(|w| w == b"<f4").unwrap();
        be[at] = b'>';
        let err = parse_header(&be, len, Layout::Offset).unwrap_err();
        assert!(err.contains("big-endian"), "{err}");
    }

    #[test]
    fn refuses_overflowing_shape_before_allocating() {
        let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (1048576, 1048576, 46339, 46339, 1), }\n";
        let mut h = b"\x93NUMPY\x01\x00".to_vec();
        h.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        h.extend_from_slice(dict.as_bytes());
        let err = parse_header(&h, h.len() as u64, Layout::Offset).unwrap_err();
        assert!(err.contains("overflow"), "{err}");
    }
}
