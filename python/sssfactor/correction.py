"""The correction layer (docs/format.md, "The correction layer"): blocks
of rows, each one zstd frame of codes, predicted from the model or from
the block's own decoded rows, so that every decoded value lies within the
header's `max_abs_error` of the data. Every block is decoded once when the
file is opened (a forged one is refused there), then again as rows ask."""

import numpy as np
import zstandard

from .errors import FormatError

CODE_LIMIT = 1 << 30
MODEL, LEFT, LORENZO, AVERAGE = 0, 1, 2, 3
# how a frame orders its codes (the width byte's high nibble)
ROWS, OFFSETS, SPARSE = 0, 1, 2


class Correction:
    def __init__(self, path, header, shape, index_raw, data):
        H, W, KH, KW, C = shape
        c = header["correction"]
        self.path = path
        self.rows, self.row_len, self.width = H * W, KH * KW * C, W
        self.step = float(c["step"])
        self.block_rows = int(c["block_rows"])
        lengths = np.asarray(index_raw, "<u8").tolist()
        starts = [0]
        for b, n in enumerate(lengths):
            end = starts[-1] + int(n)
            if end > len(data):
                raise FormatError(path, f"section 'corr_index': block {b} ends past corr_data's {len(data)} bytes")
            starts.append(end)
        if starts[-1] != len(data):
            raise FormatError(path, f"section 'corr_index' covers {starts[-1]} bytes of corr_data's {len(data)}")
        self.starts, self.data = starts, data
        self._cached = None
        for b in range(len(lengths)):
            self._codes(b)

    def _span(self, b):
        first = b * self.block_rows
        return first, min(self.block_rows, self.rows - first)

    def _codes(self, b):
        """(predictor, int64 codes of block b, rows x row_len)."""
        first, rows = self._span(b)
        n = rows * self.row_len
        frame = bytes(self.data[self.starts[b] : self.starts[b + 1]])
        where = f"section 'corr_data', block {b}"
        if not frame:
            return MODEL, np.zeros((rows, self.row_len), np.int64)
        most = 2 + 4 * n + (n + 7) // 8
        try:
            raw = zstandard.ZstdDecompressor().decompress(frame, max_output_size=most)
        except zstandard.ZstdError as e:
            raise FormatError(self.path, f"{where}: not a zstd frame of at most {most} bytes ({e})") from None
        head = raw[0] if raw else 0
        width, layout = head & 0x0F, head >> 4
        if layout not in (ROWS, OFFSETS, SPARSE):
            raise FormatError(self.path, f"{where}: unknown layout {layout}")
        if width not in (1, 2, 4) or len(raw) < 2:
            raise FormatError(self.path, f"{where}: {len(raw)} bytes of width {width}, not 1, 2 or 4")
        pred = raw[1]
        if pred > AVERAGE:
            raise FormatError(self.path, f"{where}: unknown predictor {pred}")
        body = np.frombuffer(raw, np.uint8, offset=2)
        count, mask = n, None
        if layout == SPARSE:
            nbits = (n + 7) // 8
            if len(body) < nbits:
                raise FormatError(self.path, f"{where}: {len(raw)} bytes, fewer than a bitmap of {n} codes")
            bits = np.unpackbits(body[:nbits], bitorder="little")
            if bits[n:].any():
                raise FormatError(self.path, f"{where}: the bitmap marks codes past the block's {n}")
            mask = bits[:n].astype(bool)
            count, body = int(mask.sum()), body[nbits:]
        if len(body) != count * width:
            raise FormatError(self.path, f"{where}: {len(raw)} bytes of width {width}, not {count} codes after the header")
        planes = body.reshape(width, count).astype(np.uint32)
        z = np.zeros(count, np.uint32)
        for byte in range(width):
            z |= planes[byte] << np.uint32(8 * byte)
        values = (z >> 1).astype(np.int64) ^ -(z & 1).astype(np.int64)
        if np.abs(values).max(initial=0) > CODE_LIMIT:
            raise FormatError(self.path, f"{where}: a code beyond ±2^30")
        if mask is not None:
            q = np.zeros(n, np.int64)
            q[mask] = values
        else:
            q = values
        if layout != ROWS:
            # offset-major: value k of every row, rows in order
            q = q.reshape(self.row_len, rows).T
        return pred, q.reshape(rows, self.row_len)

    def _block(self, b, model_row):
        """("codes", int64 codes) or ("values", float32 decoded values) of
        block b; model_row(r) is the model's float32 row r."""
        if self._cached is not None and self._cached[0] == b:
            return self._cached[1]
        pred, q = self._codes(b)
        if pred == MODEL:
            out = ("codes", q)
        else:
            first, rows = self._span(b)
            W, step = self.width, self.step
            dec = np.zeros((rows, self.row_len), np.float32)
            for i in range(rows):
                left = i >= 1 and (first + i) % W > 0
                up = i >= W
                if not left and not up:
                    p = model_row(first + i).astype(np.float64)
                elif pred == LORENZO and left and i > W:
                    p = (dec[i - W].astype(np.float64) + dec[i - 1]) - dec[i - W - 1]
                elif pred == AVERAGE and left and up:
                    p = (dec[i - W].astype(np.float64) + dec[i - 1]) * 0.5
                else:
                    p = dec[i - 1 if left else i - W].astype(np.float64)
                dec[i] = (p + q[i] * step).astype(np.float32)
            out = ("values", dec)
        self._cached = (b, out)
        return out

    def apply(self, rows, out, model_row):
        """Corrects out (n, K, C: the model's values of `rows`, an index
        array or a slice) in place."""
        if isinstance(rows, slice):
            rows = np.arange(rows.start, rows.stop)
        flat = out.reshape(len(rows), self.row_len)
        blocks = rows // self.block_rows
        for b in np.unique(blocks):
            at = np.flatnonzero(blocks == b)
            kind, v = self._block(int(b), model_row)
            i = rows[at] - int(b) * self.block_rows
            if kind == "codes":
                q = v[i]
                corrected = (flat[at].astype(np.float64) + q * self.step).astype(np.float32)
                flat[at] = np.where(q != 0, corrected, flat[at])
            else:
                flat[at] = v[i]
