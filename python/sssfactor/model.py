"""A factored model: its sections as the float values they stand for
(version 2's integer codes dequantized), and its evaluation, following
docs/format.md's order of operations so that every value equals
`sssfactor decode`'s bit for bit."""

import numpy as np

from .container import PREDICTORS, FormatError, unpredict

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
    refined = q.get("refined_rows", 0)
    if refined:
        grids["row_exp"] = (H, W, 1)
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
    # each row's steps: the file's times 2^-e_r (exact)
    if refined:
        e = codes["row_exp"].reshape(-1)
        if np.any(e < 0) or np.any(e > 255):
            raise FormatError("section row_exp: a step exponent outside 0..=255")
        if int(np.count_nonzero(e)) != refined:
            raise FormatError("section row_exp: the count of refined rows disagrees with the header")
    else:
        e = np.zeros(H * W, np.int64)
    f_step = np.ldexp(float(q["f_step"]), -e.astype(np.int32))
    beta_step = np.ldexp(float(q["beta_step"]), -e.astype(np.int32))
    g = s["g"]
    fq = codes["f"].reshape(H * W, T).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (fq * f_step[:, None]) / (m[:, None] * g[None, :])
        bq = codes["beta"].reshape(H * W, C * (P + 1)).astype(np.float64)
        beta = (bq * beta_step[:, None]) / m[:, None]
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


def tucker_rows(header, s, rows):
    """Rd of the given rows (indices iy * W + ix) of a tucker model, as a
    float32 array (len(rows), KH * KW, C)."""
    H, W, KH, KW, C = header["shape"]
    T, P = header["T"], header["P"]
    N, K = H * W, KH * KW
    rows = np.asarray(rows, np.int64)
    n = len(rows)
    row_max = s["row_max"].astype(np.float64)[rows]
    shift = s["row_shift"].reshape(N, 2).astype(np.int64)[rows]
    f = s["f"].reshape(N, T).astype(np.float64)[rows]
    g = s["g"]
    h = s["h"].reshape(T, K).astype(np.float64)
    beta = s["beta"].reshape(N, C, P + 1).astype(np.float64)[rows]
    dy, dx = np.meshgrid(np.arange(KH), np.arange(KW), indexing="ij")
    dy, dx = dy.reshape(-1), dx.reshape(-1)
    sy, sx = shift[:, :1], shift[:, 1:]
    # 1. the aligned index of every (row, offset in window order)
    if header["shift"] == "2d":
        a = ((dy - sy) % KH) * KW + (dx - sx) % KW
    else:
        a = (dy * KW + dx - (sy * KW + sx)) % K
    # 2. x = sum_j (g_j f_rj) h_ja in f64, j in order, zero terms skipped
    x = np.zeros((n, K))
    for j in range(T):
        coef = g[j] * f[:, j]
        term = coef[:, None] * h[j][a]
        x = np.where(coef[:, None] != 0.0, x + term, x)
    # 3. Chebyshev on [0, 1]; Rd = sum_p phi_p (beta m) in f64
    out = np.zeros((n, K, C))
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
        iy, ix = np.divmod(rows, W)
        oy = iy[:, None] + dy[None, :] - KH // 2
        ox = ix[:, None] + dx[None, :] - KW // 2
        on = (oy >= 0) & (oy < H) & (ox >= 0) & (ox < W)
        xo = np.where(on, oy * W + ox, 0)
        e = np.zeros((n, K, C))
        for t in range(S):
            e = e + u[xo, t][:, :, None] * v[t][None, :, :]
        out = np.where(on[:, :, None], (out.astype(np.float64) + e).astype(np.float32), out)
    return out


def nmf_rows(header, s, rows):
    """Rd of the given rows of a peers or nmf model, float32 (len(rows),
    KH * KW, C)."""
    H, W, KH, KW, C = header["shape"]
    K, N, D = header["T"], H * W, KH * KW
    rows = np.asarray(rows, np.int64)
    w = s["w"].reshape(C, N, K).astype(np.float64)[:, rows]
    h = s["h"].reshape(C, K, D).astype(np.float64)
    scale = s["scale"].reshape(C, D).astype(np.float64)
    out = np.zeros((C, len(rows), D))
    for k in range(K):
        out += w[:, :, k : k + 1] * h[:, k : k + 1, :]
    out *= scale[:, None, :]
    return out.astype(np.float32).transpose(1, 2, 0)
