"""From a file's decoded sections to the f32 arrays its model evaluates:
version 2's codes dequantized (docs/format.md, "From codes to values"),
and every value checked as the Rust reader checks it (finite; row maxima,
g, w and h not negative; scale positive; shifts inside the window), each
refusal naming the section and element."""

import numpy as np

from . import codes as codec
from . import header as hdr
from .errors import FormatError

CODE_LIMIT = 1 << 30
ROW_EXP_LIMIT = 255
# the first row-maximum code whose f32 is not finite: 0x7F800000 >> 15
INFINITE_ROW_MAX = 0x7F800000 >> (23 - hdr.ROW_MAX_BITS)


def _first(mask):
    return int(np.flatnonzero(mask)[0])


def _refuse_where(path, name, values, bad, what):
    """Refuses the first element of `values` where `bad` holds."""
    if bad.any():
        i = _first(bad)
        raise FormatError(path, f"section '{name}' holds {what} ({values.reshape(-1)[i]}) at element {i}")


def _finite(path, name, values):
    _refuse_where(path, name, values, ~np.isfinite(values), "a non-finite value")


def _within(path, name, codes, lo, hi, what):
    bad = (codes < lo) | (codes > hi)
    if bad.any():
        i = _first(bad)
        raise FormatError(path, f"section '{name}': code {i} is {codes[i]}, {what}")


def values(path, header, shape, sections, filters):
    """{name: f32 (f64 for g) array} the model evaluates."""
    tucker = header["method"] == "tucker"
    # overflow to infinity is refused by the checks, not warned about
    with np.errstate(all="ignore"):
        if header.get("quantization") is None:
            out = dict(sections)
        elif tucker:
            out = _tucker_v2(path, header, shape, sections, filters)
        else:
            out = _nmf_v2(path, header, shape, sections, filters)
        _check(path, header, shape, out)
    return out


def _check(path, header, shape, s):
    """The value checks of docs/format.md, on any version's arrays."""
    H, W, KH, KW, C = shape
    if header["method"] != "tucker":
        for name in ("w", "h"):
            v = s[name]
            _refuse_where(path, name, v, ~(np.isfinite(v) & (v >= 0)), "a negative or non-finite value")
        v = s["scale"]
        _refuse_where(path, "scale", v, ~(np.isfinite(v) & (v > 0)), "a non-positive or non-finite value")
        return
    m = s["row_max"]
    _finite(path, "row_max", m)
    _refuse_where(path, "row_max", m, m < 0, "a negative row maximum")
    _finite(path, "f", s["f"])
    g = s["g"]
    _refuse_where(path, "g", g, ~(np.isfinite(g) & (g >= 0)), "a negative or non-finite term weight")
    for name in ("h", "beta", "exit_u", "exit_v"):
        if name in s:
            _finite(path, name, s[name])
    shifts = s["row_shift"].reshape(-1, 2)
    bad = (shifts[:, 0] >= KH) | (shifts[:, 1] >= KW)
    if bad.any():
        raise FormatError(path, f"row {_first(bad)} has a shift outside the {KH}x{KW} kernel")


def _codes(path, header, shape, sections, filters, name):
    rows, cols, elems = hdr.grid(header, shape, name)
    return codec.decode(path, name, sections[name], filters[name], rows, cols, elems)


def _tucker_v2(path, header, shape, s, filters):
    """The f32 arrays a version-2 tucker file's codes stand for."""
    H, W, KH, KW, C = shape
    N, K, T, P = H * W, KH * KW, header["T"], header["P"]
    S = header.get("exit_terms", 0)
    q = header["quantization"]
    refined = q.get("refined_rows", 0)

    def coded(name):
        return _codes(path, header, shape, s, filters, name)

    if refined:
        e = coded("row_exp")
        bad = (e < 0) | (e > ROW_EXP_LIMIT)
        if bad.any():
            i = _first(bad)
            raise FormatError(path, f"row {i}'s step exponent is {e[i]}, not in 0..={ROW_EXP_LIMIT}")
        count = int(np.count_nonzero(e))
        if count != refined:
            raise FormatError(path, f"{count} rows have a step exponent, the header says {refined}")
    else:
        e = np.zeros(N, np.int64)
    m_code = coded("row_max")
    bad = (m_code < 0) | (m_code >= INFINITE_ROW_MAX)
    if bad.any():
        i = _first(bad)
        raise FormatError(path, f"row {i}'s maximum has code {m_code[i]}, not that of a finite f32")
    m32 = (m_code.astype(np.uint32) << np.uint32(23 - hdr.ROW_MAX_BITS)).view(np.float32)
    del m_code
    shifts = coded("row_shift").reshape(N, 2)
    bad = (shifts[:, 0] < 0) | (shifts[:, 0] >= KH) | (shifts[:, 1] < 0) | (shifts[:, 1] >= KW)
    if bad.any():
        raise FormatError(path, f"row {_first(bad)} has a shift outside the {KH}x{KW} kernel")
    out = {"row_max": m32, "row_shift": shifts.astype(np.uint32).reshape(-1), "g": s["g"]}
    del shifts
    if S:
        u = coded("exit_u")
        _within(path, "exit_u", u, -CODE_LIMIT, CODE_LIMIT, "beyond ±2^30")
        v = coded("exit_v")
        _within(path, "exit_v", v, -CODE_LIMIT, CODE_LIMIT, "beyond ±2^30")
        out["exit_u"] = (u * float(q["exit_u_step"])).astype(np.float32)
        v_steps = np.asarray(q["exit_v_steps"], np.float64)
        out["exit_v"] = (v.reshape(S, -1) * v_steps[:, None]).astype(np.float32).reshape(-1)
        del u, v
    e = -e.astype(np.int32)
    g = s["g"]
    fq = coded("f").reshape(N, T)
    _within(path, "f", fq.reshape(-1), -CODE_LIMIT, CODE_LIMIT, "beyond ±2^30")
    f_step = np.ldexp(float(q["f_step"]), e)
    f = np.empty((N, T), np.float32)
    for rows in _blocks(N, T):
        # f = (q s_f,r) / (m g): 0 for a zero row or a zero term
        m = m32[rows].astype(np.float64)[:, None]
        v = fq[rows] * f_step[rows][:, None]
        v /= m * g[None, :]
        v[(m == 0.0) | (g == 0.0)[None, :]] = 0.0
        f[rows] = v
    out["f"] = f.reshape(-1)
    del fq, f_step
    hq = coded("h")
    _within(path, "h", hq, -CODE_LIMIT, CODE_LIMIT, "beyond ±2^30")
    steps = np.repeat(np.asarray(q["h_steps"], np.float64), K)
    out["h"] = (hq * steps).astype(np.float32)
    del hq, steps
    # beta: channels after the first were stored as differences from the previous
    bq = coded("beta").reshape(N, C, P + 1)
    np.cumsum(bq, axis=1, out=bq)
    bq = bq.reshape(N, C * (P + 1))
    _within(path, "beta", bq.reshape(-1), -CODE_LIMIT, CODE_LIMIT, "beyond ±2^30")
    beta_step = np.ldexp(float(q["beta_step"]), e)
    beta = np.empty(bq.shape, np.float32)
    for rows in _blocks(N, C * (P + 1)):
        # beta = (q s_b,r) / m: 0 for a zero row
        m = m32[rows].astype(np.float64)[:, None]
        v = bq[rows] * beta_step[rows][:, None]
        v /= m
        v[(m == 0.0)[:, 0]] = 0.0
        beta[rows] = v
    out["beta"] = beta.reshape(-1)
    return out


def _blocks(n, per_row, work=1 << 19):
    """Slices of n rows of per_row values, about `work` values each: the
    f64 temporaries of dequantizing stay a few MiB."""
    step = max(1, work // max(1, per_row))
    for first in range(0, n, step):
        yield slice(first, min(first + step, n))


def _nmf_v2(path, header, shape, s, filters):
    """The f32 arrays a version-2 peers/nmf file's codes stand for."""
    H, W, KH, KW, C = shape
    K, N, D = header["T"], H * W, KH * KW
    q = header["quantization"]
    out = {"scale": s["scale"]}
    for name, lead, per in (("w", N, K), ("h", K, D)):
        codes = _codes(path, header, shape, s, filters, name)
        _within(path, name, codes, 0, CODE_LIMIT, "not in 0..=2^30 (values are non-negative)")
        # the step of (channel, term)
        key = "w_steps" if name == "w" else "h_steps"
        steps = np.asarray(q[key], np.float64).reshape(C, 1, K) if name == "w" else (
            np.asarray(q[key], np.float64).reshape(C, K, 1)
        )
        v = (codes.reshape(C, lead, per).astype(np.float64) * steps).astype(np.float32)
        out[name] = v.reshape(-1)
    return out
