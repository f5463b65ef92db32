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

Values equal `sssfactor decode`'s bit for bit. A damaged or foreign file
raises `sssfactor.FormatError` naming what is wrong.
"""

import builtins

import numpy as np

from .container import FormatError, read_container
from .model import dequantize_nmf, dequantize_tucker, nmf_rows, tucker_rows

__all__ = ["FormatError", "Model", "open"]
__version__ = "0.1.0"

# rows decoded at once by decode() and albedo(): about 64 MiB of f64 work
_CHUNK_BYTES = 64 << 20


class Model:
    """An opened `.sssf` file."""

    def __init__(self, path, header, sections, stored, major):
        self.path = path
        #: The file's JSON header, as a dict.
        self.header = header
        #: The arrays the model evaluates, by section name (f32 values;
        #: a version-2 file's codes dequantized).
        self.sections = sections
        #: The sections as stored (version 2: the integer codes).
        self.stored = stored
        #: The format's major version (1 or 2).
        self.version = major
        self.method = header["method"]
        self.shape = tuple(int(v) for v in header["shape"])
        self._rows = tucker_rows if self.method == "tucker" else nmf_rows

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
        return self._rows(self.header, self.sections, rows).reshape(-1, KH, KW, C)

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
        H, W, KH, KW, C = self.shape
        step = max(1, _CHUNK_BYTES // (KH * KW * C * 8 * 3))
        for first in range(0, H * W, step):
            yield np.arange(first, min(first + step, H * W))

    def decode(self):
        """Every value: float32 (H, W, KH, KW, C), `sssfactor decode`'s."""
        H, W, KH, KW, C = self.shape
        out = np.empty((H * W, KH, KW, C), np.float32)
        for rows in self._chunks():
            out[rows] = self.decode_rows(rows)
        return out.reshape(H, W, KH, KW, C)

    def albedo(self):
        """Each point's total diffuse reflectance, the sum of its window:
        float32 (H, W, C), summed in f64."""
        H, W, KH, KW, C = self.shape
        out = np.empty((H * W, C), np.float64)
        for rows in self._chunks():
            out[rows] = self.decode_rows(rows).astype(np.float64).sum(axis=(1, 2))
        return out.astype(np.float32).reshape(H, W, C)


def open(path):
    """Opens a `.sssf` file, verifying every checksum; raises FormatError
    for a file that is not a valid one."""
    with builtins.open(path, "rb") as fh:
        data = fh.read()
    header, stored, filters, major = read_container(data)
    if header.get("format") != "sssf":
        kind = header.get("format")
        raise FormatError(f"{path}: a '{kind}' file, not an sssf model")
    method = header.get("method")
    if method not in ("tucker", "peers", "nmf"):
        raise FormatError(f"{path}: method {method!r}")
    if (major == 2) != ("quantization" in header):
        raise FormatError(f"{path}: version {major} with the header's quantization {'quantization' in header}")
    try:
        sections = dict(stored)
        if major == 2:
            deq = dequantize_tucker if method == "tucker" else dequantize_nmf
            sections = deq(header, stored, filters)
        model = Model(path, header, sections, stored, major)
        # every section the evaluation reads has its declared length
        model.decode_rows([0])
    except (KeyError, ValueError) as e:
        raise FormatError(f"{path}: {type(e).__name__}: {e}") from None
    return model
