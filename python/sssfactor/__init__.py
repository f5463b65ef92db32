"""Read sssfactor's factored subsurface-scattering files (`.sssf`) from
Python, every method (tucker, peers, nmf) and format version (1.0 f32
sections, 2.0 quantized), written from the repository's docs/format.md.

    import sssfactor
    m = sssfactor.open("marble.sssf")
    m.shape                    # (H, W, KH, KW, C)
    m.rd((12, 20), (13, 22))   # Rd from xi = (iy, ix) to xo, per channel
    m.decode_row(12, 20)       # (KH, KW, C): everything lit from one point
    m.decode()                 # (H, W, KH, KW, C) float32, as `sssfactor decode`
    m.albedo()                 # (H, W, C): each point's window sum
    m.header["fit"]["rmse"]    # the JSON header; m.sections the arrays

Values equal `sssfactor decode`'s bit for bit. The reader refuses what the
command line refuses (docs/format.md's rules, every checksum, every value
finite), always with `sssfactor.FormatError`, whose message starts with
the file's path; and it is bounded: `open(path, max_memory=1 << 30)` (the
command line's default `--mem-budget`) refuses, before decompressing
anything, a file whose model would need more (`sssfactor.TooLarge`, a
FormatError), and `decode()` refuses an output larger than it. Decoding
works on blocks of rows that add at most about WORK_BYTES (96 MiB).
"""

import numpy as np

from . import container
from .errors import FormatError, TooLarge
from .correction import Correction
from .evaluate import Nmf, Tucker
from .values import values

__all__ = ["FormatError", "Model", "TooLarge", "open", "DEFAULT_MAX_MEMORY", "WORK_BYTES"]
__version__ = "0.2.0"

#: What `open` may hold unless told otherwise: the command line's default
#: `--mem-budget` (1 GiB).
DEFAULT_MAX_MEMORY = 1 << 30
#: What decoding adds beyond the model, at most: blocks of rows whose f64
#: values are about 8 MiB, with up to ten arrays of that size or of a
#: channel's share of it at once (the sums, the Chebyshev terms, the exit
#: terms).
WORK_BYTES = 96 << 20
_CHUNK_BYTES = 8 << 20
#: The largest magnitude a decoded value may have, as for a dataset: 2^120.
MAX_VALUE = np.float32(2.0**120)
# bytes per code of decoding a version-2 section beyond its values: its
# int64 codes and the median predictor's diagonals or the channel sums
# (measured: 16), with room
_CODE_WORK = 24
# bytes per row of the per-row arrays held while f and beta are decoded
_ROW_WORK = 16
# bytes per value of a correction block being decoded
_CORRECTION_WORK = 40
# numpy, blocks of rows and the like
_FIXED_WORK = 32 << 20


def _needed(file_bytes, header, shape, entries, major):
    """An upper bound of what opening needs beyond the interpreter: the
    file, its sections decompressed (the largest one twice while it is
    joined or unshuffled), and for version 2 the f32 values of every code
    and the transient work of decoding the largest section."""
    raw = sum(e.raw_len for e in entries)
    largest = max((e.raw_len for e in entries), default=0)
    need = file_bytes + raw + largest + _FIXED_WORK
    if major == 2:
        # the correction layer's sections hold frames, not codes
        codes = [e.raw_len // container.hdr.SIZE[e.elem] for e in entries if not e.name.startswith("corr_")]
        rows = shape[0] * shape[1]
        need += 4 * sum(codes) + _CODE_WORK * max(codes, default=0) + _ROW_WORK * rows
    c = header.get("correction")
    if c is not None:
        # one block decoded: its frame, int64 codes, its decoded values and
        # their f64 work, twice (the cached block and the one being read)
        block = min(c["block_rows"], shape[0] * shape[1]) * shape[2] * shape[3] * shape[4]
        need += 2 * block * _CORRECTION_WORK
    return need


class Model:
    """An opened `.sssf` file."""

    def __init__(self, path, header, shape, sections, stored, major, max_memory, correction=None):
        self.path = path
        #: The file's JSON header, as a dict.
        self.header = header
        #: The arrays the model evaluates, by section name (f32 values;
        #: a version-2 file's codes dequantized).
        self.sections = sections
        #: The sections as stored (version 2: the residuals of the codes).
        self.stored = stored
        #: The format's major version (1 or 2).
        self.version = major
        self.method = header["method"]
        self.shape = shape
        #: What `decode()` may return at most (`open`'s max_memory).
        self.max_memory = max_memory
        self._eval = (Tucker if self.method == "tucker" else Nmf)(header, sections)
        #: The correction layer (None where the header has no `correction`).
        self.correction = correction
    def __repr__(self):
        return f"<sssfactor.Model {self.method} {self.shape} from {self.path!r}>"

    def _check_point(self, iy, ix, what):
        H, W = self.shape[:2]
        if not (0 <= iy < H and 0 <= ix < W):
            raise IndexError(f"{what} ({iy}, {ix}) is outside the {H}x{W} grid")

    def decode_rows(self, rows):
        """Rd of rows `rows` (indices iy * W + ix): float32 (n, KH, KW, C)."""
        H, W, KH, KW, C = self.shape
        rows = np.asarray(rows, np.int64).reshape(-1)
        if rows.size and (rows.min() < 0 or rows.max() >= H * W):
            raise IndexError(f"a row outside 0..{H * W}")
        out = np.empty((rows.size, KH * KW, C), np.float32)
        self._evaluate(rows, out)
        return out.reshape(-1, KH, KW, C)

    def _evaluate(self, rows, out):
        """Evaluates rows (an index array or a slice) into out, refusing a
        value no dataset holds (non-finite, or beyond ±2^120: a forged
        file's steps can make one) as `sssfactor decode` does."""
        self._eval.rows(rows, out)
        if self.correction is not None:
            self.correction.apply(rows, out, self._model_row)
        flat = out.reshape(out.shape[0], -1)
        bad = ~(np.abs(flat) <= MAX_VALUE)
        if bad.any():
            at = int(np.flatnonzero(bad.any(axis=1))[0])
            row = (np.arange(rows.start, rows.stop) if isinstance(rows, slice) else rows)[at]
            H, W, KH, KW, C = self.shape
            i = int(np.flatnonzero(bad[at])[0])
            raise FormatError(
                self.path,
                f"computes {flat[at, i]} at light ({row // W}, {row % W}), offset {i // C} of its "
                f"window, channel {i % C}, beyond what a dataset holds (finite, within ±2^120)",
            )

    def _model_row(self, row):
        """The model's row `row` beneath the correction layer, float32."""
        H, W, KH, KW, C = self.shape
        out = np.empty((1, KH * KW, C), np.float32)
        self._eval.rows(np.array([row], np.int64), out)
        return out.reshape(-1)

    def decode_row(self, iy, ix):
        """Everything lit from xi = (iy, ix): float32 (KH, KW, C), the
        window centred on xi."""
        self._check_point(iy, ix, "xi")
        return self.decode_rows([iy * self.shape[1] + ix])[0]

    def rd(self, xi, xo):
        """Rd(xi, xo) per channel (float32, C values); 0 where xo lies
        outside xi's window."""
        H, W, KH, KW, C = self.shape
        (iy, ix), (oy, ox) = xi, xo
        self._check_point(iy, ix, "xi")
        dy, dx = oy - iy + KH // 2, ox - ix + KW // 2
        if not (0 <= dy < KH and 0 <= dx < KW):
            return np.zeros(C, np.float32)
        return self.decode_row(iy, ix)[dy, dx]

    def _chunks(self):
        """Slices of rows whose f64 work is about _CHUNK_BYTES."""
        H, W, KH, KW, C = self.shape
        step = max(1, _CHUNK_BYTES // (KH * KW * C * 8))
        for first in range(0, H * W, step):
            yield slice(first, min(first + step, H * W))

    def decode(self):
        """Every value: float32 (H, W, KH, KW, C), `sssfactor decode`'s.
        Refused (TooLarge) where that is more than `max_memory` bytes:
        decode blocks of rows with `decode_rows` instead."""
        H, W, KH, KW, C = self.shape
        size = H * W * KH * KW * C * 4
        if size > self.max_memory:
            raise TooLarge(
                self.path,
                f"decoded, it is {size} bytes, more than max_memory ({self.max_memory}): "
                "decode_rows() a block at a time, or open it with a larger max_memory",
            )
        out = np.empty((H * W, KH * KW, C), np.float32)
        for rows in self._chunks():
            self._evaluate(rows, out[rows])
        return out.reshape(H, W, KH, KW, C)

    def albedo(self):
        """Each point's total diffuse reflectance, the sum of its window:
        float32 (H, W, C), summed in f64."""
        H, W, KH, KW, C = self.shape
        out = np.empty((H * W, C), np.float64)
        for rows in self._chunks():
            block = np.empty((rows.stop - rows.start, KH * KW, C), np.float32)
            self._evaluate(rows, block)
            out[rows] = block.astype(np.float64).sum(axis=1)
        return out.astype(np.float32).reshape(H, W, C)


def open(path, max_memory=DEFAULT_MAX_MEMORY):
    """Opens a `.sssf` file, verifying every checksum and value. Raises
    FormatError (its message starts with `path`) for a file that is not a
    valid one, and TooLarge (a FormatError) for one whose model would need
    more than `max_memory` bytes, checked before anything is decompressed."""
    data = container.read_file(path, max_memory)
    header, shape, entries, major = container.read_table(path, data)
    needed = _needed(len(data), header, shape, entries, major)
    if needed > max_memory:
        raise TooLarge(
            path,
            f"its model needs about {needed} bytes to open, more than max_memory ({max_memory}); "
            "pass a larger max_memory if this file is trusted",
        )
    stored = container.decode_sections(path, data, entries)
    del data
    correction = None
    if header.get("correction") is not None:
        corr_data, corr_index = stored.pop("corr_data"), stored.pop("corr_index")
        correction = Correction(path, header, shape, corr_index, corr_data)
    filters = {e.name: e.filter for e in entries}
    sections = values(path, header, shape, stored, filters)
    return Model(path, header, shape, sections, stored, major, max_memory, correction)
