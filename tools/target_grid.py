#!/usr/bin/env python3
"""The target modes against a grid of files built one by one.

Builds every (T, P, S) of a small grid with `compress`, measures each
file's RMSE (compress's summary, measured on the data) and its spot
render's PSNR (`eval --render spot`), then runs `compress --target-rmse`,
`--target-render-psnr` and `--max-bytes` at targets the grid's own files
meet, and prints, per target, the grid's best file and the target's file:
for an error target the bytes (smaller is better), for a size the RMSE.

Usage: tools/target_grid.py [--bin target/release/sssfactor] [--data D.npy]
                            [--out DIR] [--method tucker]

Without --data it simulates veined-marble 64² (window 21), as
docs/guarantees.md measures it.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

GRID_T = ["4", "8", "15", "25"]
GRID_P = ["2", "4"]
GRID_S = ["0", "8", "16"]


def run(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {out.stderr}")
    return out.stdout


def compress(bin_, data, out, args):
    j = json.loads(run([bin_, "compress", data, "-o", out, "--json", "-q", "--force"] + args))
    return j


def spot(bin_, data, file):
    j = json.loads(run([bin_, "eval", file, "--against", data, "--render", "spot", "--json", "-q"]))
    return j["renders"][0]["psnr"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default="target/release/sssfactor")
    ap.add_argument("--data")
    ap.add_argument("--out")
    ap.add_argument("--method", default="tucker")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="target-grid-")
    out = a.out or tmp
    os.makedirs(out, exist_ok=True)
    data = a.data
    if data is None:
        data = os.path.join(tmp, "vm.npy")
        run([a.bin, "simulate", "veined-marble", "-o", data, "--grid", "64", "--kernel", "21", "-q"])
    g = os.path.join(tmp, "g.sssf")
    grid = []
    for t in GRID_T:
        for p in GRID_P:
            for s in GRID_S:
                j = compress(a.bin, data, g, ["-T", t, "-P", p, "--exit-terms", s])
                grid.append(
                    {
                        "T": int(t),
                        "P": int(p),
                        "S": int(s),
                        "bytes": j["factored_bytes"],
                        "rmse": j["rmse"],
                        "spot_psnr": spot(a.bin, data, g),
                    }
                )
    name = lambda x: f"T {x['T']}, P {x['P']}, S {x['S']}"
    rows = []

    def target(option, value, key):
        f = os.path.join(tmp, "t.sssf")
        start = time.time()
        args = [option, value] + (["--method", a.method] if a.method else [])
        j = compress(a.bin, data, f, args)
        seconds = time.time() - start
        got = {
            "T": j["T"],
            "P": j["P"],
            "S": j["exit_terms"],
            "bytes": j["factored_bytes"],
            "rmse": j["rmse"],
            "spot_psnr": spot(a.bin, data, f),
            "passes": j["passes"],
            "seconds": seconds,
        }
        if key == "bytes":
            limit = int(value)
            best = min((x for x in grid if x["bytes"] <= limit), key=lambda x: x["rmse"])
            ratio = got["rmse"] / best["rmse"]
        else:
            goal = float(value)
            meets = (lambda x: x["rmse"] <= goal) if key == "rmse" else (lambda x: x["spot_psnr"] >= goal)
            best = min((x for x in grid if meets(x)), key=lambda x: x["bytes"])
            ratio = got["bytes"] / best["bytes"]
            assert meets(got), f"{option} {value}: not met: {got}"
        rows.append({"target": f"{option} {value}", "grid": best, "file": got, "ratio": ratio})

    at = lambda t, p, s: next(x for x in grid if (x["T"], x["P"], x["S"]) == (t, p, s))
    for t, p, s in [(15, 2, 8), (25, 2, 8), (25, 2, 16), (8, 4, 0)]:
        target("--target-rmse", f"{at(t, p, s)['rmse'] * 1.001:.5e}", "rmse")
    for t, p, s in [(4, 2, 8), (8, 2, 16), (15, 2, 16), (25, 4, 16)]:
        target("--target-render-psnr", f"{at(t, p, s)['spot_psnr'] - 0.01:.3f}", "render")
    for t, p, s in [(4, 2, 8), (15, 2, 8), (25, 2, 8)]:
        target("--max-bytes", str(int(at(t, p, s)["bytes"] * 1.02)), "bytes")

    print("| target | grid's best | the target's file | ratio | passes, s |")
    print("|---|---|---|---|---|")
    for r in rows:
        g, f = r["grid"], r["file"]
        if r["target"].startswith("--max-bytes"):
            cell = lambda x: f"RMSE {x['rmse']:.3e} ({name(x)})"
        elif r["target"].startswith("--target-render"):
            cell = lambda x: f"{x['bytes'] / 1000:.1f} KB, {x['spot_psnr']:.2f} dB ({name(x)})"
        else:
            cell = lambda x: f"{x['bytes'] / 1000:.1f} KB ({name(x)})"
        print(f"| `{r['target']}` | {cell(g)} | {cell(f)} | {r['ratio']:.3f} | {f['passes']}, {f['seconds']:.1f} |")
    with open(os.path.join(out, "target_grid.json"), "w") as fh:
        json.dump({"grid": grid, "targets": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
