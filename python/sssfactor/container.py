"""The `.sssf` container (docs/format.md, "Container"): the preamble, the
JSON header, the section table, and each section verified and decoded
(zstd, byte shuffle, the codes' predictors) into a numpy array."""

import json
import struct

import numpy as np
import xxhash
import zstandard

MAGIC = b"\x89SSSF\r\n\x1a"
ELEM = {
    1: np.dtype("<f4"),
    2: np.dtype("<f8"),
    3: np.dtype("<u4"),
    4: np.dtype("u1"),
    5: np.dtype("<u2"),
    6: np.dtype("<u8"),
}
PREDICTORS = ("none", "left", "lorenzo", "med")


class FormatError(Exception):
    """A file that is not a valid `.sssf` file, with what is wrong."""


def read_container(data: bytes):
    """(header dict, {name: numpy array}, {name: filter byte}, major) of a
    verified container."""
    if len(data) < 32:
        raise FormatError(f"{len(data)} bytes: shorter than the 32-byte preamble")
    if data[:8] != MAGIC:
        raise FormatError("missing the magic")
    major, minor, header_len, count, _reserved, checksum = struct.unpack_from("<HHIIIQ", data, 8)
    if major not in (1, 2):
        raise FormatError(f"format version {major}.{minor}")
    if header_len > 16 << 20 or count > 64:
        raise FormatError("header or section table too large")
    table = 32 + header_len
    end_of_table = table + 64 * count
    if len(data) < end_of_table:
        raise FormatError("truncated header or table")
    h = xxhash.xxh3_64(data[:24])
    h.update(data[32:end_of_table])
    if h.intdigest() != checksum:
        raise FormatError("preamble checksum mismatch")
    header = json.loads(data[32:table].decode("utf-8"))
    sections, filters, expected_offset = {}, {}, end_of_table
    for i in range(count):
        e = data[table + 64 * i : table + 64 * (i + 1)]
        name = e[:16].rstrip(b"\0").decode("ascii")
        elem, codec, filters[name] = e[16], e[17], e[18]
        offset, stored_len, raw_len, raw_sum, stored_sum = struct.unpack_from("<QQQQQ", e, 24)
        if offset != expected_offset:
            raise FormatError(f"section {name} at {offset}, expected {expected_offset}")
        if offset + stored_len > len(data):
            raise FormatError(f"section {name} truncated")
        payload = data[offset : offset + stored_len]
        if xxhash.xxh3_64_intdigest(payload) != stored_sum:
            raise FormatError(f"section {name}: stored checksum mismatch")
        if elem not in ELEM:
            raise FormatError(f"section {name}: element type {elem}")
        size = ELEM[elem].itemsize
        if codec == 0:
            raw = payload
        elif codec in (1, 2):
            raw = zstandard.ZstdDecompressor().decompress(payload, max_output_size=raw_len)
            if codec == 2:  # undo the byte shuffle: shuffled[b*n + i] = raw[i*s + b]
                n = len(raw) // size
                raw = np.frombuffer(raw, np.uint8).reshape(size, n).T.tobytes()
        else:
            raise FormatError(f"section {name}: codec {codec}")
        if len(raw) != raw_len or xxhash.xxh3_64_intdigest(raw) != raw_sum:
            raise FormatError(f"section {name}: raw length or checksum mismatch")
        sections[name] = np.frombuffer(raw, ELEM[elem])
        expected_offset = offset + stored_len
    if expected_offset != len(data):
        raise FormatError("bytes after the last section")
    return header, sections, filters, major


def unpredict(residuals, predictor, rows, cols, elems):
    """The codes of a grid of rows x cols cells of elems codes, from their
    zigzag-coded residuals under the predictor."""
    z = residuals.astype(np.uint64)
    if np.any(z >= np.uint64(1 << 40)):
        raise FormatError("a residual beyond any code")
    z = z.astype(np.int64)
    r = ((z >> 1) ^ -(z & 1)).reshape(rows, cols, elems)
    if predictor == "none":
        q = r
    elif predictor == "left":  # a, or b in the first column
        q = np.cumsum(r, axis=1)
        q += np.cumsum(r[:, :1, :], axis=0) - r[:, :1, :]
    elif predictor == "lorenzo":  # a + b - c: the residuals are a 2-D difference
        q = np.cumsum(np.cumsum(r, axis=0), axis=1)
    elif predictor == "med":
        q = np.zeros_like(r)
        zero = np.zeros(elems, np.int64)
        for i in range(rows):
            for j in range(cols):
                a = q[i, j - 1] if j > 0 else zero
                b = q[i - 1, j] if i > 0 else zero
                c = q[i - 1, j - 1] if i > 0 and j > 0 else zero
                lo, hi = np.minimum(a, b), np.maximum(a, b)
                pred = np.where(c >= hi, lo, np.where(c <= lo, hi, a + b - c))
                q[i, j] = r[i, j] + pred
    else:
        raise FormatError(f"predictor {predictor}")
    return q.reshape(-1)
