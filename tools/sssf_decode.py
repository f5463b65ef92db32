#!/usr/bin/env python3
"""An independent decoder of `.sssf` files, written from docs/format.md alone.

    python3 tools/sssf_decode.py MODEL.sssf OUT.npy

Reads the container (checking the magic, versions, every checksum, every
offset and length, as the document orders), then evaluates the model of
any method (tucker, peers, nmf) for every row into a float32 array of shape
(H, W, KH, KW, C), saved with numpy. It follows the document's evaluation
order, so its output equals `sssfactor decode`'s bit for bit; tests/format.rs
checks that. Needs numpy, zstandard and xxhash (PyPI).
"""

import json
import struct
import sys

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
    pass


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


def dequantize_tucker(header, s, filters):
    """The f32 sections a version-2 (quantized) file's codes stand for."""
    H, W, KH, KW, C = header["shape"]
    T, P = header["T"], header["P"]
    q = header["quantization"]
    if q["row_max_bits"] != 8:
        raise FormatError("row maxima of other than 8 mantissa bits")
    grids = {
        "row_max": (H, W, 1),
        "row_shift": (H, W, 2),
        "f": (H, W, T),
        "beta": (H, W, C * (P + 1)),
        "h": (T * KH, KW, 1),
    }
    S = header.get("exit_terms", 0)
    if S:
        grids["exit_u"] = (H, W, S)
        grids["exit_v"] = (S * KH, KW, C)
    codes = {}
    for name, grid in grids.items():
        if filters[name] >= len(PREDICTORS):
            raise FormatError(f"section {name}: predictor {filters[name]}")
        codes[name] = unpredict(s[name], PREDICTORS[filters[name]], *grid)
    # beta: channels after the first were stored as differences from the previous
    codes["beta"] = np.cumsum(codes["beta"].reshape(H * W, C, P + 1), axis=1).reshape(-1)
    for name in ("f", "h", "beta", "exit_u", "exit_v"):
        if name in codes and np.any(np.abs(codes[name]) > 1 << 30):
            raise FormatError(f"section {name}: a code beyond 2^30")
    m_code = codes["row_max"]
    if np.any(m_code < 0) or np.any(m_code >= 0x7F800000 >> 15):
        raise FormatError("a row maximum's code is not a finite f32's")
    m = (m_code.astype(np.uint32) << np.uint32(15)).view(np.float32).astype(np.float64)
    g = s["g"]
    fq = codes["f"].reshape(H * W, T).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (fq * q["f_step"]) / (m[:, None] * g[None, :])
        bq = codes["beta"].reshape(H * W, C * (P + 1)).astype(np.float64)
        beta = (bq * q["beta_step"]) / m[:, None]
    f[(m[:, None] == 0.0) | (g[None, :] == 0.0)] = 0.0
    beta[m == 0.0] = 0.0
    steps = np.repeat(np.asarray(q["h_steps"], np.float64), KH * KW)
    h = codes["h"].astype(np.float64) * steps
    return {
        "row_max": m.astype(np.float32),
        "row_shift": codes["row_shift"],
        "f": f.astype(np.float32).reshape(-1),
        "g": g,
        "h": h.astype(np.float32),
        "beta": beta.astype(np.float32).reshape(-1),
        # exit terms: u = q_u * exit_u_step, v = q_v * exit_v_steps[s]
        **(
            {
                "exit_u": (codes["exit_u"].astype(np.float64) * q["exit_u_step"]).astype(np.float32),
                "exit_v": (
                    codes["exit_v"].reshape(S, -1).astype(np.float64)
                    * np.asarray(q["exit_v_steps"], np.float64)[:, None]
                ).astype(np.float32).reshape(-1),
            }
            if S
            else {}
        ),
    }


def dequantize_nmf(header, s, filters):
    """The f32 sections a version-2 peers/nmf file's codes stand for."""
    H, W, KH, KW, C = header["shape"]
    K, D = header["T"], KH * KW
    q = header["quantization"]
    out = {"scale": s["scale"]}
    grids = {"w": (C * H, W, K), "h": (C * K * KH, KW, 1)}
    for name, grid in grids.items():
        if filters[name] >= len(PREDICTORS):
            raise FormatError(f"section {name}: predictor {filters[name]}")
        codes = unpredict(s[name], PREDICTORS[filters[name]], *grid)
        if np.any(codes < 0) or np.any(codes > 1 << 30):
            raise FormatError(f"section {name}: a code outside 0..2^30")
        if name == "w":  # step of (channel, term): w is (C, N, K)
            steps = np.asarray(q["w_steps"], np.float64).reshape(C, 1, K)
            values = codes.reshape(C, H * W, K).astype(np.float64) * steps
        else:  # h is (C, K, D)
            steps = np.asarray(q["h_steps"], np.float64).reshape(C, K, 1)
            values = codes.reshape(C, K, D).astype(np.float64) * steps
        out[name] = values.astype(np.float32).reshape(-1)
    return out


def decode_tucker(header, s):
    H, W, KH, KW, C = header["shape"]
    T, P = header["T"], header["P"]
    N, K = H * W, KH * KW
    row_max = s["row_max"].astype(np.float64)
    shift = s["row_shift"].reshape(N, 2).astype(np.int64)
    f = s["f"].reshape(N, T).astype(np.float64)
    g = s["g"]
    h = s["h"].reshape(T, K).astype(np.float64)
    beta = s["beta"].reshape(N, C, P + 1).astype(np.float64)
    dy, dx = np.meshgrid(np.arange(KH), np.arange(KW), indexing="ij")
    dy, dx = dy.reshape(-1), dx.reshape(-1)
    sy, sx = shift[:, :1], shift[:, 1:]
    # 1. the aligned index of every (row, offset in window order)
    if header["shift"] == "2d":
        a = ((dy - sy) % KH) * KW + (dx - sx) % KW
    else:
        a = (dy * KW + dx - (sy * KW + sx)) % K
    # 2. x = sum_j (g_j f_rj) h_ja in f64, j in order, zero terms skipped
    x = np.zeros((N, K))
    for j in range(T):
        coef = g[j] * f[:, j]
        term = coef[:, None] * h[j][a]
        x = np.where(coef[:, None] != 0.0, x + term, x)
    # 3. Chebyshev on [0, 1]; Rd = sum_p phi_p (beta m) in f64
    out = np.zeros((N, K, C))
    prev2 = prev1 = None
    for p in range(P + 1):
        if p == 0:
            phi = np.ones_like(x)
        elif p == 1:
            phi = 2.0 * x - 1.0
        else:
            phi = 2.0 * (2.0 * x - 1.0) * prev1 - prev2
        b = beta[:, :, p] * row_max[:, None]
        out += phi[:, :, None] * b[:, None, :]
        prev2, prev1 = prev1, phi
    out[row_max == 0.0] = 0.0
    out = out.astype(np.float32)
    S = header.get("exit_terms", 0)
    if S:
        # 4. exit terms: value = f32(value + sum_s u_s(xi + d) v_s(d, c)),
        # the sum in f64 over s in order, where xi + d is on the grid
        u = s["exit_u"].reshape(N, S).astype(np.float64)
        v = s["exit_v"].reshape(S, K, C).astype(np.float64)
        iy, ix = np.divmod(np.arange(N), W)
        oy = iy[:, None] + dy[None, :] - KH // 2
        ox = ix[:, None] + dx[None, :] - KW // 2
        on = (oy >= 0) & (oy < H) & (ox >= 0) & (ox < W)
        xo = np.where(on, oy * W + ox, 0)
        e = np.zeros((N, K, C))
        for t in range(S):
            e = e + u[xo, t][:, :, None] * v[t][None, :, :]
        out = np.where(on[:, :, None], (out.astype(np.float64) + e).astype(np.float32), out)
    return out.reshape(H, W, KH, KW, C)


def decode_nmf(header, s):
    H, W, KH, KW, C = header["shape"]
    K, N, D = header["T"], H * W, KH * KW
    w = s["w"].reshape(C, N, K).astype(np.float64)
    h = s["h"].reshape(C, K, D).astype(np.float64)
    scale = s["scale"].reshape(C, D).astype(np.float64)
    out = np.zeros((C, N, D))
    for k in range(K):
        out += w[:, :, k : k + 1] * h[:, k : k + 1, :]
    out *= scale[:, None, :]
    return out.astype(np.float32).transpose(1, 2, 0).reshape(H, W, KH, KW, C)


def decode(path):
    with open(path, "rb") as fh:
        header, sections, filters, major = read_container(fh.read())
    if header.get("format") != "sssf":
        raise FormatError("not an sssf model")
    method = header["method"]
    if (major == 2) != ("quantization" in header):
        raise FormatError(f"version {major} with the header's quantization {'quantization' in header}")
    if major == 2:
        if method == "tucker":
            sections = dequantize_tucker(header, sections, filters)
        else:
            sections = dequantize_nmf(header, sections, filters)
    if method == "tucker":
        return decode_tucker(header, sections)
    if method in ("peers", "nmf"):
        return decode_nmf(header, sections)
    raise FormatError(f"method {method}")


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    try:
        rd = decode(sys.argv[1])
    except (FormatError, KeyError, ValueError, zstandard.ZstdError) as e:
        sys.exit(f"error: {sys.argv[1]}: {e}")
    np.save(sys.argv[2], rd)


if __name__ == "__main__":
    main()
