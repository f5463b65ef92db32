"""The `.sssf` container (docs/format.md, "Container"): the file read with
a bound, the preamble, the JSON header, the section table checked against
the header before anything is decompressed, then each section
decompressed (with a bound), checksummed and unshuffled into a numpy array.
Every refusal is a FormatError naming the file."""

import os
import stat
import struct

import numpy as np
import xxhash
import zstandard

from . import header as hdr
from .errors import FormatError, TooLarge

MAGIC = b"\x89SSSF\r\n\x1a"
MAX_HEADER_LEN = 16 << 20
MAX_SECTIONS = 64
DTYPES = {
    hdr.F32: np.dtype("<f4"),
    hdr.F64: np.dtype("<f8"),
    hdr.U32: np.dtype("<u4"),
    hdr.U8: np.dtype("u1"),
    hdr.U16: np.dtype("<u2"),
    hdr.U64: np.dtype("<u8"),
}
TYPE_NAMES = {hdr.F32: "F32", hdr.F64: "F64", hdr.U32: "U32", hdr.U8: "U8", hdr.U16: "U16", hdr.U64: "U64"}


def read_file(path, limit):
    """The bytes of a regular file of at most `limit` bytes. A directory,
    device, FIFO or socket is refused by name before a byte is read (so
    /dev/zero cannot fill memory, nor a FIFO hang the open)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise FormatError(path, e.strerror or str(e)) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise FormatError(path, f"{kind} (a model is a regular .sssf file)")
        if st.st_size > limit:
            raise TooLarge(path, f"{st.st_size} bytes, more than max_memory ({limit} bytes)")
        # one buffer of the size the file has, read into; a byte more means
        # the file grew
        data = bytearray(st.st_size)
        view, got = memoryview(data), 0
        while got < st.st_size:
            n = os.readv(fd, [view[got:]])
            if n == 0:
                raise FormatError(path, f"shrank to {got} bytes while read")
            got += n
        if os.read(fd, 1):
            raise TooLarge(path, "grew while read")
        return data
    except OSError as e:
        raise FormatError(path, e.strerror or str(e)) from None
    finally:
        os.close(fd)


class Entry:
    """A section table entry, verified up to its stored checksum."""

    def __init__(self, name, elem, codec, filter, offset, stored_len, raw_len, raw_sum):
        self.name, self.elem, self.codec, self.filter = name, elem, codec, filter
        self.offset, self.stored_len, self.raw_len, self.raw_sum = offset, stored_len, raw_len, raw_sum


def read_table(path, data):
    """(header, shape, [Entry], major) of a container whose preamble,
    header and table are verified and whose sections have the names, types
    and lengths the header implies; nothing decompressed."""
    if len(data) < 32:
        raise FormatError(path, f"file is {len(data)} bytes, shorter than the 32-byte preamble")
    if data[:8] != MAGIC:
        raise FormatError(path, "missing the \\x89SSSF magic (not an .sssf file)")
    major, minor, header_len, count, _reserved, checksum = struct.unpack_from("<HHIIIQ", data, 8)
    if major not in (1, 2):
        raise FormatError(path, f"format version {major}.{minor}; this reader reads version 1.x and 2.x")
    if header_len > MAX_HEADER_LEN:
        raise FormatError(path, f"header length {header_len} exceeds {MAX_HEADER_LEN}")
    if count > MAX_SECTIONS:
        raise FormatError(path, f"{count} sections exceed the limit of {MAX_SECTIONS}")
    table = 32 + header_len
    end_of_table = table + 64 * count
    if len(data) < end_of_table:
        raise FormatError(
            path, f"truncated: header and section table need {end_of_table} bytes, the file has {len(data)}"
        )
    h = xxhash.xxh3_64(data[:24])
    h.update(data[32:end_of_table])
    if h.intdigest() != checksum:
        raise FormatError(path, "header checksum mismatch (the preamble, header or section table is corrupted)")
    header = hdr.parse(path, data[32:table])
    shape = hdr.validate(path, header, major)
    want = hdr.layout(header, shape)
    entries, expected_offset = [], end_of_table
    for i in range(count):
        e = data[table + 64 * i : table + 64 * (i + 1)]
        entry = _entry(path, data, i, e, expected_offset, want)
        entries.append(entry)
        expected_offset = entry.offset + entry.stored_len
    if expected_offset != len(data):
        raise FormatError(path, f"{len(data) - expected_offset} unexpected bytes after the last section")
    names = [e.name for e in entries]
    if names != [w[0] for w in want]:
        raise FormatError(path, f"sections {names}, expected {[w[0] for w in want]}")
    return header, shape, entries, major


def _entry(path, data, i, e, expected_offset, want):
    """Section i's table entry, checked in the Rust reader's order."""
    raw_name = e[:16].split(b"\0", 1)[0]
    try:
        name = raw_name.decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(path, f"section {i} has a non-UTF-8 name") from None
    elem, codec, filter_ = e[16], e[17], e[18]
    if elem not in DTYPES:
        raise FormatError(path, f"section {name!r} has unknown element type {elem}")
    offset, stored_len, raw_len, raw_sum, stored_sum = struct.unpack_from("<QQQQQ", e, 24)
    if offset != expected_offset:
        raise FormatError(path, f"section {name!r} starts at {offset}, expected {expected_offset}")
    if offset + stored_len > len(data):
        raise FormatError(
            path,
            f"truncated: section {name!r} needs bytes {offset}..{offset + stored_len} but the file has {len(data)}",
        )
    layout = {w[0]: w for w in want}
    if name not in layout:
        raise FormatError(path, f"section {name!r}: unknown section")
    _, want_elem, count = layout[name]
    if want_elem is None and elem not in hdr.RESIDUALS:
        raise FormatError(
            path, f"section {name!r}: element type {TYPE_NAMES[elem]}: a quantized section holds integers"
        )
    if want_elem is not None and elem != want_elem:
        raise FormatError(
            path, f"section {name!r}: element type {TYPE_NAMES[elem]}, expected {TYPE_NAMES[want_elem]}"
        )
    want_raw = count * hdr.SIZE[elem]
    if raw_len != want_raw:
        raise FormatError(path, f"section {name!r} holds {raw_len} bytes, the header's shape needs {want_raw}")
    if xxhash.xxh3_64_intdigest(data[offset : offset + stored_len]) != stored_sum:
        raise FormatError(path, f"section {name!r} is corrupted (stored checksum mismatch)")
    if codec not in (0, 1, 2):
        raise FormatError(path, f"section {name!r} has unknown codec {codec}")
    if codec == 0 and stored_len != raw_len:
        raise FormatError(path, f"section {name!r} is stored raw in {stored_len} bytes, expected {raw_len}")
    return Entry(name, elem, codec, filter_, offset, stored_len, raw_len, raw_sum)


def decode_sections(path, data, entries):
    """{name: numpy array} of the verified entries' sections."""
    out = {}
    for e in entries:
        payload = data[e.offset : e.offset + e.stored_len]
        raw = payload if e.codec == 0 else _decompress(path, e, payload)
        if e.codec == 2:  # undo the byte shuffle: shuffled[b*n + i] = raw[i*s + b]
            size = hdr.SIZE[e.elem]
            raw = np.frombuffer(raw, np.uint8).reshape(size, -1).T.tobytes()
        if xxhash.xxh3_64_intdigest(raw) != e.raw_sum:
            raise FormatError(path, f"section {e.name!r} is corrupted (checksum mismatch)")
        out[e.name] = np.frombuffer(raw, DTYPES[e.elem])
    return out


def _decompress(path, e, payload):
    """One section's zstd frames, which must hold exactly raw_len bytes:
    streamed, so memory follows what the frames really hold, never what
    their headers claim; one byte more is asked for to notice an overlong
    section."""
    try:
        reader = zstandard.ZstdDecompressor().stream_reader(payload, read_across_frames=True)
        parts, got = [], 0
        while got <= e.raw_len:
            part = reader.read(min(1 << 24, e.raw_len + 1 - got))
            if not part:
                break
            parts.append(part)
            got += len(part)
    except zstandard.ZstdError as err:
        raise FormatError(path, f"section {e.name!r} does not decompress: {err}") from None
    if got != e.raw_len:
        raise FormatError(path, f"section {e.name!r} decompresses to {got} bytes or more, expected {e.raw_len}")
    return b"".join(parts)
