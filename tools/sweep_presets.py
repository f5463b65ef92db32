#!/usr/bin/env python3
"""Sweeps of the simulator's presets, for docs/accuracy.md.

For each preset: simulate it (default --grid 128 --kernel 21), run
`sssfactor sweep` with the default T and P 0,1,2,4,7 (the grid of the
committed figures; the default P leaves 0 out), copy three of its plots into
docs/img/accuracy/, and check the sweep's modelled times against real runs:
`compress -T T -P P` and `decode` for a few points, timed here (medians of
--repeats runs). Prints Markdown tables (points on the bytes front, and
modelled against measured seconds).

    cargo build --release
    python3 tools/sweep_presets.py [--grid 128] [--kernel 21] [--repeats 3]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")
PRESETS = ["chessboard4", "chessboard8", "marble", "veined-marble"]
PLOTS = ["rmse_vs_T", "rmse_vs_P", "pareto_bytes"]
CHECKED = [(4, 2), (15, 4), (40, 7)]


def run(args):
    out = subprocess.run([BIN, *args, "-q"], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"sssfactor {' '.join(args)} failed:\n{out.stderr}")
    return out.stdout


def timed(args, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run(args)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="128")
    ap.add_argument("--kernel", default="21")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--img", default=os.path.join(ROOT, "docs", "img", "accuracy"))
    a = ap.parse_args()
    os.makedirs(a.img, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="sssf-sweeps-") as tmp:
        timing_rows = []
        for preset in PRESETS:
            data = os.path.join(tmp, f"{preset}.npy")
            run(["simulate", preset, "-o", data, "--grid", a.grid, "--kernel", a.kernel])
            out = os.path.join(tmp, preset)
            start = time.perf_counter()
            summary = json.loads(run(["sweep", data, "-P", "0,1,2,4,7", "-o", out, "--json"]))
            wall = time.perf_counter() - start
            for stem in PLOTS:
                shutil.copy(os.path.join(out, f"{stem}.png"),
                            os.path.join(a.img, f"{preset}-{stem}.png"))
            pts = summary["points"]
            print(f"\n### {preset} ({summary['shape']}, {summary['original_bytes'] / 1e6:.1f} MB)\n")
            print(f"sweep: {len(pts)} candidates, {summary['passes']} passes, "
                  f"{wall:.2f} s wall (solver {summary['solver_seconds']:.2f} s, "
                  f"sweep pass {summary['pass_seconds']:.2f} s, "
                  f"encoding {summary['encode_seconds']:.2f} s)\n")
            print("| T | P | RMSE | PSNR dB | bytes | ratio |")
            print("|---|---|---|---|---|---|")
            for p in sorted((p for p in pts if p["pareto_bytes"]), key=lambda p: p["bytes"]):
                print(f"| {p['T']} | {p['P']} | {p['rmse']:.3e} | {p['psnr']:.2f} | "
                      f"{p['bytes']} | {p['compression_ratio']:.1f} |")
            for t, pdeg in CHECKED:
                pt = next(p for p in pts if p["T"] == t and p["P"] == pdeg)
                model = os.path.join(tmp, f"{preset}-{t}-{pdeg}.sssf")
                args = ["compress", data, "-o", model, "-T", str(t), "-P", str(pdeg), "--force",
                        "--no-checkpoint"]
                measured = timed(args, a.repeats)
                ev = json.loads(run(["eval", model, "--against", data, "--json"]))
                dec = os.path.join(tmp, "decoded.npy")
                decoded = timed(["decode", model, "-o", dec, "--force"], a.repeats)
                timing_rows.append((preset, t, pdeg, pt["compress_seconds"], measured,
                                    pt["decode_seconds"], decoded,
                                    abs(pt["rmse"] - ev["rmse"]) / ev["rmse"]))
        # the simplest honest alternative, on the last preset: a compress and
        # an eval per candidate; and a target run against a plain compress
        grid_t, grid_p = [1, 2, 4, 8, 15, 25, 40], [0, 1, 2, 4, 7]
        start = time.perf_counter()
        for t in grid_t:
            for pdeg in grid_p:
                model = os.path.join(tmp, "naive.sssf")
                run(["compress", data, "-o", model, "-T", str(t), "-P", str(pdeg), "--force",
                     "--no-checkpoint"])
                run(["eval", model, "--against", data, "--json"])
        naive = time.perf_counter() - start
        swept = timed(["sweep", data, "-P", "0,1,2,4,7", "-o", out, "--force"], a.repeats)
        target = timed(["compress", data, "-o", os.path.join(tmp, "t.sssf"), "--force",
                        "--target-rmse", "4e-4"], a.repeats)
        plain = timed(["compress", data, "-o", os.path.join(tmp, "p.sssf"), "--force",
                       "--no-checkpoint"], a.repeats)
        print(f"\n{preset}: sweep of 35 candidates {swept:.2f} s (median of {a.repeats}); "
              f"35 x (compress + eval) {naive:.2f} s ({naive / swept:.1f}x the sweep); "
              f"compress --target-rmse 4e-4 {target:.2f} s; plain compress {plain:.2f} s")
        print("\n| preset | T | P | compress s (sweep) | compress s (run) | "
              "decode s (sweep, no writing) | decode s (run, writing) | RMSE rel. diff |")
        print("|---|---|---|---|---|---|---|---|")
        for r in timing_rows:
            print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.3f} | {r[4]:.3f} | {r[5]:.3f} | "
                  f"{r[6]:.3f} | {r[7]:.1e} |")


if __name__ == "__main__":
    main()
