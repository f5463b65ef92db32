#!/usr/bin/env python3
"""Target runs against a plain compress, and against another build.

Runs `compress --target-*` at a few targets on the benchmark dataset
(`generate --grid 256 --kernel 31 --layout veins`, 720 MB), interleaved
with the same runs of a reference build (`--reference`, e.g. an earlier
commit built into its own target directory) and with a plain `compress`,
`--reps` times, and prints per target the median seconds, the ratio to
the plain compress's median, the exit-term fits, and the file (T, P, S,
bytes) of each build, so that a change to the search shows both what it
costs and whether it chose the same file.

Usage: tools/bench_targets.py [--bin target/release/sssfactor]
                              [--reference OTHER_BIN] [--data D.npy]
                              [--reps 3] [--method tucker]

Without --data it generates the benchmark into a temporary folder (and
removes it).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

TARGETS = [
    ["--target-rmse", "1e-3"],
    ["--target-rmse", "2.5e-4"],
    ["--target-rmse", "1.5e-4"],
    ["--target-psnr", "50"],
    ["--target-psnr", "53"],
]


def run(cmd):
    start = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {out.stderr}")
    return out.stdout, seconds


def target(bin_, data, out, args, method):
    cmd = [bin_, "compress", data, "-o", out, "--json", "-q", "--force"] + args
    if method:
        cmd += ["--method", method]
    stdout, seconds = run(cmd)
    j = json.loads(stdout)
    return {
        "seconds": seconds,
        "fits": j.get("exit_term_fits", 0),
        "file": (j.get("method"), j.get("T"), j.get("P"), j.get("exit_terms"),
                 j["factored_bytes"]),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/release/sssfactor")
    ap.add_argument("--reference", help="another build's binary, run interleaved")
    ap.add_argument("--data")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--method", default="tucker", help="'' for every method")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = a.data or os.path.join(tmp, "bench.npy")
        if not a.data:
            run([a.bin, "generate", "--grid", "256", "--kernel", "31", "--layout",
                 "veins", "-o", data, "-q"])
        out = os.path.join(tmp, "out.sssf")
        builds = [("this", a.bin)] + ([("reference", a.reference)] if a.reference else [])
        runs = {(b, i): [] for b, _ in builds for i in range(len(TARGETS))}
        plain = []
        for rep in range(a.reps):
            for i, args in enumerate(TARGETS):
                for name, bin_ in builds:
                    runs[(name, i)].append(target(bin_, data, out, args, a.method))
            _, seconds = run([a.bin, "compress", data, "-o", out, "-q", "--force"])
            plain.append(seconds)
            print(f"rep {rep + 1}/{a.reps} done", file=sys.stderr)
        base = statistics.median(plain)
        print(f"plain compress: median {base:.2f} s of {a.reps}")
        print("| target | build | median s | × plain | exit fits | file (method, T, P, S, bytes) |")
        print("|---|---|---|---|---|---|")
        for i, args in enumerate(TARGETS):
            for name, _ in builds:
                r = runs[(name, i)]
                med = statistics.median(x["seconds"] for x in r)
                files = {x["file"] for x in r}
                print(f"| `{' '.join(args)}` | {name} | {med:.2f} | {med / base:.1f} | "
                      f"{r[0]['fits']} | {', '.join(map(str, sorted(files)))} |")


if __name__ == "__main__":
    main()
