#!/usr/bin/env python3
"""What quantizing costs, measured from decoded arrays (docs/guarantees.md).

For each dataset and option set, compresses twice with the same options,
quantized (the default) and with `--quantize off`, decodes both with the
Python package (an independent decoder) and reports:

- added: MSE(quantized) / MSE(f32 file) - 1, against the data: the figure
  the budget promises (at most 2%);
- row ratio: the mean over rows of the quantized file's relative RMSE over
  the f32 file's (per-row protection), and the largest;
- the bytes of both files and what the header says.

Usage: tools/guarantees.py [--bin target/release/sssfactor] [--out DIR]
         [--presets] [--hard] [--methods] [--captures NPY ...]

Without a selection it runs --presets --hard --methods. Scratch files go to
--out (default: a temporary folder, removed after).
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

import sssfactor


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return r


def hard_cases(out):
    """The issue's hard cases, generated here (seeded)."""
    rng = np.random.default_rng(32)
    cases = {}
    base = os.path.join(out, "g12.npy")
    run([BIN, "generate", "-o", base, "--grid", "12", "--kernel", "7", "-q", "--force"])
    rd = np.load(base).astype(np.float64)
    for scale in (10, 50, 200):
        p = os.path.join(out, f"few{scale}.npy")
        np.save(p, (np.round(2 * rd * scale) / 2).astype(np.float32))
        cases[f"few-valued x{scale}"] = (p, ["-T", "15", "-P", "12"])
    s = 10.0 ** rng.uniform(-30, 30, size=rd.shape[:2])
    p = os.path.join(out, "wide.npy")
    np.save(p, (rd * s[:, :, None, None, None] / rd.max()).astype(np.float32))
    cases["rows 1e-30..1e30"] = (p, [])
    for c in ("1e-35", "1e-38"):
        p = os.path.join(out, f"const{c}.npy")
        np.save(p, np.full((4, 4, 3, 3, 3), float(c), np.float32))
        cases[f"constant {c}"] = (p, [])
    return cases


def measure(name, data, opts, out):
    q, u = os.path.join(out, "q.sssf"), os.path.join(out, "u.sssf")
    run([BIN, "compress", data, "-o", q, "--force", "-q", *opts])
    run([BIN, "compress", data, "-o", u, "--force", "-q", "--quantize", "off", *opts])
    x = np.load(data).astype(np.float64)
    n = x.shape[0] * x.shape[1]
    xr = x.reshape(n, -1)
    mq, mu = sssfactor.open(q), sssfactor.open(u)
    dq = mq.decode().astype(np.float64).reshape(n, -1)
    du = mu.decode().astype(np.float64).reshape(n, -1)
    eq, eu = ((dq - xr) ** 2).sum(1), ((du - xr) ** 2).sum(1)
    added = eq.sum() / eu.sum() - 1 if eu.sum() > 0 else (0.0 if eq.sum() == 0 else float("inf"))
    norm = np.maximum((xr**2).sum(1), 1e-300)
    rq, ru = np.sqrt(eq / norm), np.sqrt(eu / norm)
    keep = ru > 0
    ratio = rq[keep].mean() / ru[keep].mean() if keep.any() else 1.0
    worst = (rq[keep] / ru[keep]).max() if keep.any() else 1.0
    qh = mq.header.get("quantization") or {}
    print(
        f"| {name} | {' '.join(opts) or 'defaults'} | {os.path.getsize(q)} | {os.path.getsize(u)} "
        f"| {'f32' if not qh else format(qh.get('added_mse_fraction', float('nan')) * 100, '+.2f') + '%'} "
        f"| {added * 100:+.2f}% | {ratio:.3f} | {worst:.2f} | {qh.get('refined_rows', 0)} |",
        flush=True,
    )
    return added


def main():
    global BIN
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default="target/release/sssfactor")
    ap.add_argument("--out")
    ap.add_argument("--presets", action="store_true")
    ap.add_argument("--hard", action="store_true")
    ap.add_argument("--methods", action="store_true")
    ap.add_argument("--captures", nargs="*", default=[])
    a = ap.parse_args()
    BIN = a.bin
    if not (a.presets or a.hard or a.methods or a.captures):
        a.presets = a.hard = a.methods = True
    tmp = None if a.out else tempfile.TemporaryDirectory()
    out = a.out or tmp.name
    os.makedirs(out, exist_ok=True)
    print("| data | options | bytes | f32 bytes | header added | decoded added | mean row ratio | worst row | refined rows |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    worst = 0.0
    presets = ("chessboard4", "marble", "veined-marble")
    if a.presets or a.methods:
        for p in presets:
            path = os.path.join(out, f"{p}.npy")
            if not os.path.exists(path):
                run([BIN, "simulate", p, "-o", path, "-q"])
    if a.presets:
        for p in presets:
            for opts in (["-T", "15", "-P", "4"], ["-T", "8", "-P", "3"], ["-T", "15", "-P", "7"],
                         ["-T", "8", "-P", "3", "--exit-terms", "8"], ["-T", "4", "-P", "2", "--exit-terms", "8"]):
                worst = max(worst, measure(p, os.path.join(out, f"{p}.npy"), opts, out))
    if a.methods:
        for m in ("peers", "nmf"):
            worst = max(worst, measure("chessboard4", os.path.join(out, "chessboard4.npy"), ["--method", m, "-T", "4"], out))
    if a.hard:
        for name, (path, opts) in hard_cases(out).items():
            worst = max(worst, measure(name, path, opts, out))
    for cap in a.captures:
        for opts in (["-T", "15", "-P", "7"], ["-T", "8", "-P", "2", "--exit-terms", "8"]):
            worst = max(worst, measure(os.path.basename(cap), cap, opts, out))
    print(f"\nlargest decoded added MSE: {worst * 100:+.2f}%")


if __name__ == "__main__":
    main()
