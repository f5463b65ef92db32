#!/usr/bin/env python3
"""Where a quantized file's bytes go: each section's stored bytes (and the
header's) for a grid of (T, P, S) on simulated presets, so that the small
files' cost (issue 37: below ~20 KB the factored model is 0.76-0.86x SZ3)
can be read section by section.

    cargo build --release
    python3 tools/section_bytes.py [--grid 32] [--kernel 15] [--json OUT.json]

Prints one Markdown table per preset: bytes per section, and each
section's share of the file, smallest files first.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")
MODELS = [(1, 1, 0), (2, 1, 0), (2, 2, 0), (4, 2, 0), (8, 2, 0), (15, 2, 0), (4, 2, 8), (15, 2, 8)]


def run(*args):
    out = subprocess.run([BIN, *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(args)}: {out.stderr}")
    return out.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=32)
    ap.add_argument("--kernel", type=int, default=15)
    ap.add_argument("--presets", default="chessboard4,veined-marble,marble")
    ap.add_argument("--json", help="write every file's sections here")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in a.presets.split(","):
            data = os.path.join(tmp, f"{preset}.npy")
            run("simulate", preset, "-o", data, "--grid", str(a.grid), "--kernel", str(a.kernel), "-q")
            for t, p, s in MODELS:
                out = os.path.join(tmp, "m.sssf")
                c = json.loads(run("compress", data, "-o", out, "-T", str(t), "-P", str(p),
                                   "--exit-terms", str(s), "--force", "--json", "-q"))
                info = json.loads(run("inspect", out, "--json"))
                sections = {x["name"]: x["stored_bytes"] for x in info["sections"]}
                total = info["file_bytes"]
                header = total - sum(sections.values())
                rows.append({"preset": preset, "T": t, "P": p, "S": s, "bytes": total,
                             "rmse": c["rmse"], "header_and_table": header, "sections": sections})
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"grid": a.grid, "kernel": a.kernel, "files": rows}, f, indent=1)
    names = []
    for r in rows:
        for n in r["sections"]:
            if n not in names:
                names.append(n)
    for preset in a.presets.split(","):
        print(f"\n### {preset}, {a.grid}² lights, {a.kernel}×{a.kernel} window\n")
        print("| T | P | S | bytes | RMSE | header | " + " | ".join(names) + " |")
        print("|---" * (6 + len(names)) + "|")
        for r in sorted((r for r in rows if r["preset"] == preset), key=lambda r: r["bytes"]):
            cells = []
            for n in names:
                b = r["sections"].get(n)
                cells.append("–" if b is None else f"{b} ({100 * b / r['bytes']:.0f}%)")
            print(f"| {r['T']} | {r['P']} | {r['S']} | {r['bytes']} | {r['rmse']:.2e} | "
                  f"{r['header_and_table']} ({100 * r['header_and_table'] / r['bytes']:.0f}%) | "
                  + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
