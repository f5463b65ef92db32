#!/usr/bin/env python3
"""An independent dense f64 implementation of the paper's model in numpy, to
check sssfactor from outside.

Usage:
  tools/reference.py make OUT.npy [--grid 40] [--kernel 15] [--noise 1e-3] [--seed 1]
      writes a heterogeneous test dataset made here, not by sssfactor: random
      blobs of three materials with Gaussian-sum profiles, peak jitter and noise.
  tools/reference.py check DATA.npy DECODED.npy -T 15 -P 4 [--shift 2d|linear]
      computes the exact model (truncated SVD of the aligned mean, monomial
      least squares per row and channel) and prints, as JSON, the RMSE of the
      reference reconstruction, the RMSE of DECODED (sssfactor's output), and
      their ratio.
"""
import argparse, json, sys
import numpy as np

def make(a):
    rng = np.random.default_rng(a.seed)
    H = W = a.grid
    K = a.kernel
    c = K // 2
    # three materials: per-channel albedo and two Gaussian widths
    mats = [((0.9, 0.8, 0.7), (1.6, 1.2, 0.9), (4.0, 3.0, 2.2)),
            ((0.5, 0.3, 0.2), (0.8, 0.6, 0.5), (2.0, 1.5, 1.2)),
            ((0.7, 0.7, 0.8), (1.2, 1.2, 1.4), (3.0, 3.0, 3.5))]
    cy, cx = rng.uniform(0, H, 12), rng.uniform(0, W, 12)
    yy, xx = np.mgrid[0:H, 0:W]
    dist = (yy[..., None] - cy) ** 2 + (xx[..., None] - cx) ** 2
    label = np.argmin(dist, axis=-1) % 3
    dy, dx = np.mgrid[0:K, 0:K]
    rd = np.zeros((H, W, K, K, 3), np.float64)
    for iy in range(H):
        for ix in range(W):
            m = mats[label[iy, ix]]
            jy, jx = rng.integers(-1, 2, 2) * (rng.random() < 0.1)
            r2 = (dy - c - jy) ** 2 + (dx - c - jx) ** 2
            oy, ox = iy + dy - c, ix + dx - c
            inside = (oy >= 0) & (oy < H) & (ox >= 0) & (ox < W)
            for ch in range(3):
                prof = 0.7 * np.exp(-r2 / (2 * m[1][ch] ** 2)) + 0.3 * np.exp(-r2 / (2 * m[2][ch] ** 2))
                rd[iy, ix, :, :, ch] = m[0][ch] * prof * inside
    rd += rng.normal(0, a.noise, rd.shape)
    np.save(a.out, rd.astype(np.float32))

def align(rd, shift):
    H, W, KH, KW, C = rd.shape
    rows = rd.reshape(H * W, KH, KW, C).astype(np.float64)
    mean = rows.mean(axis=3)
    flat = mean.reshape(H * W, -1)
    arg = flat.argmax(axis=1)
    mx = flat[np.arange(H * W), arg].astype(np.float32).astype(np.float64)
    sy, sx = arg // KW, arg % KW
    idx = np.zeros((H * W, KH * KW), np.int64)
    for i in range(H * W):
        if shift == "2d":
            ay, ax = np.mgrid[0:KH, 0:KW]
            idx[i] = (((ay + sy[i]) % KH) * KW + (ax + sx[i]) % KW).ravel()
        else:
            idx[i] = (np.arange(KH * KW) + arg[i]) % (KH * KW)
    return rows.reshape(H * W, KH * KW, C), flat, mx, idx

def check(a):
    rd = np.load(a.data)
    dec = np.load(a.decoded)
    assert rd.shape == dec.shape, (rd.shape, dec.shape)
    rows, flat, mx, idx = align(rd, a.shift)
    n, k, C = rows.shape
    live = mx > 0
    A = np.zeros((n, k))
    A[live] = np.take_along_axis(flat[live], idx[live], axis=1) / mx[live, None]
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    T = min(a.T, len(S))
    X = (U[:, :T] * S[:T]) @ Vt[:T]
    out = np.zeros_like(rows)
    for i in np.nonzero(live)[0]:
        x = X[i]
        V = np.vander(x, a.P + 1, increasing=True)
        y = rows[i][idx[i]] / mx[i]  # aligned order, all channels
        beta, *_ = np.linalg.lstsq(V, y, rcond=None)
        rec = (V @ beta) * mx[i]
        out[i][idx[i]] = rec
    ref = np.sqrt(np.mean((out.reshape(rd.shape) - rd.astype(np.float64)) ** 2))
    ours = np.sqrt(np.mean((dec.astype(np.float64) - rd.astype(np.float64)) ** 2))
    print(json.dumps({"reference_rmse": ref, "decoded_rmse": ours, "ratio": ours / ref,
                      "T": a.T, "P": a.P, "shape": list(rd.shape)}))

def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make"); m.add_argument("out")
    m.add_argument("--grid", type=int, default=40); m.add_argument("--kernel", type=int, default=15)
    m.add_argument("--noise", type=float, default=1e-3); m.add_argument("--seed", type=int, default=1)
    c = sub.add_parser("check"); c.add_argument("data"); c.add_argument("decoded")
    c.add_argument("-T", type=int, default=15); c.add_argument("-P", type=int, default=4)
    c.add_argument("--shift", default="2d")
    a = ap.parse_args()
    make(a) if a.cmd == "make" else check(a)

if __name__ == "__main__":
    main()
