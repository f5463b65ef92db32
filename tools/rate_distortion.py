#!/usr/bin/env python3
"""Rate-distortion fronts: sssfactor (every method, quantized and not)
against SZ3 (pysz) and ZFP (zfpy), on the same datasets.

    python3 tools/rate_distortion.py OUT_DIR [--big] [--datasets a,b,...]

For each dataset (the presets chessboard4, chessboard8, marble and
veined-marble, simulated here; with --big also a >= 1 GB `generate`
dataset, tucker only; a `--datasets` entry ending in .npy is that file,
named by its file name: captures converted with `sssfactor convert`, such
as those tools/mitsuba_captures.py renders), it runs

- sssfactor compress, the paper's model (`--exit-terms 0`), T in {1, 2,
  4, 8, 15, 25, 40} x P in {1, 2, 4} (the large dataset: T up to 15, P in
  {2, 4}), once with `--quantize off` (f32 sections, format 1: the files
  before quantization) and once with the default `--quantize auto`;
- sssfactor compress, tucker with exit terms (`--exit-terms S`, quantized):
  every (T, P) above with compress's default S = 8, and thirteen (T, P, S)
  from (4, 2, 4) to (40, 4, 64) (the large dataset: four);
- `compress --target-rmse` at every RMSE of SZ3's front where it
  compresses 20x or more (presets and files: the issue's acceptance);
- sssfactor compress --method nmf and --method peers, K in {1, 2, 4, 8, 16},
  quantized and not (presets only: HALS makes one pass per iteration);
- SZ3 per channel with an absolute error bound and ZFP per channel in
  fixed-accuracy mode, each on the 4-D array in the dataset's axis order
  (iy, ix, dy, dx) and offset-major (dy, dx, iy, ix), and SPERR (through
  hdf5plugin's filter, point-wise error) per channel on 3-D arrays in
  three layouts (tools/error_bounded.py), over a range of bounds (14; 8
  on the large dataset);

and records bytes, RMSE (sssfactor: the header's, measured by the fitting
pass; SZ3/ZFP: measured here after decompressing), compress and
decompress seconds. Ratios at matched RMSE are interpolated (log-log,
piecewise linear) along each front, only where both fronts reach: never
extrapolated. Writes OUT_DIR/rate_distortion.json, OUT_DIR/tables.md
(the tables docs/results.md quotes) and one log-log plot per dataset,
OUT_DIR/<dataset>-rd.png (needs matplotlib).

The tables compare against each outside compressor in its better layout
at each RMSE, and list SZ3's front where its compression ratio is at
least 20 with the best sssfactor file's bytes over SZ3's (issue 37).

Needs numpy, pysz, zfpy, h5py, hdf5plugin (and matplotlib for plots) from
PyPI and a release build of sssfactor (target/release/sssfactor).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import error_bounded  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")
PRESETS = ["chessboard4", "chessboard8", "marble", "veined-marble"]
TERMS = [1, 2, 4, 8, 15, 25, 40]
DEGREES = [1, 2, 4]
RANKS = [1, 2, 4, 8, 16]
EXIT = [(4, 2, 4), (8, 2, 8), (8, 4, 16), (15, 2, 8), (15, 4, 8), (15, 4, 16), (15, 4, 32),
        (25, 2, 16), (25, 4, 16), (25, 4, 32), (25, 4, 48), (40, 2, 32), (40, 4, 64)]
EXIT_BIG = [(4, 2, 4), (8, 4, 8), (15, 4, 8), (15, 4, 16)]


def run(args):
    out = subprocess.run([BIN, "-q", *args], check=True, capture_output=True, text=True)
    return out.stdout


def compress(npy, out, extra):
    start = time.perf_counter()
    summary = json.loads(
        run(["compress", npy, "-o", out, "--force", "--no-checkpoint", "--json", *extra])
    )
    seconds = time.perf_counter() - start
    start = time.perf_counter()
    run(["decode", out, "-o", out + ".decoded.npy", "--force"])
    decode_seconds = time.perf_counter() - start
    os.remove(out + ".decoded.npy")
    return {
        "bytes": os.path.getsize(out),
        "rmse": summary["rmse"],
        "compress_seconds": seconds,
        "decompress_seconds": decode_seconds,
    }


def sssfactor_points(name, npy, work, big):
    points = []
    # the large dataset: fewer files (each costs two passes over 1 GB)
    for t in TERMS[:5] if big else TERMS:
        for p in DEGREES[1:] if big else DEGREES:
            # the paper's model (compress adds 8 exit terms by default)
            for q in ["off", "auto"]:
                out = os.path.join(work, f"{name}-T{t}-P{p}-{q}.sssf")
                r = compress(npy, out, ["-T", str(t), "-P", str(p), "--quantize", q, "--exit-terms", "0"])
                family = "tucker" if q == "off" else "tucker-quantized"
                points.append({"family": family, "config": f"T={t} P={p}", **r})
                os.remove(out)
                print(f"  {family} T={t} P={p}: {r['bytes']} B, RMSE {r['rmse']:.4e}", flush=True)
    # every (T, P) with compress's default 8 exit terms too
    exits = list(EXIT_BIG if big else EXIT)
    for t in TERMS[:5] if big else TERMS:
        for p in DEGREES[1:] if big else DEGREES:
            if (t, p, 8) not in exits:
                exits.append((t, p, 8))
    for t, p, e in exits:
        out = os.path.join(work, f"{name}-T{t}-P{p}-S{e}.sssf")
        r = compress(npy, out, ["-T", str(t), "-P", str(p), "--exit-terms", str(e)])
        points.append({"family": "tucker-exit", "config": f"T={t} P={p} S={e}", **r})
        os.remove(out)
        print(f"  tucker-exit T={t} P={p} S={e}: {r['bytes']} B, RMSE {r['rmse']:.4e}", flush=True)
    if big:
        return points
    for method in ["nmf", "peers"]:
        for k in RANKS:
            for q in ["off", "auto"]:
                out = os.path.join(work, f"{name}-{method}-K{k}-{q}.sssf")
                r = compress(npy, out, ["--method", method, "-T", str(k), "--quantize", q])
                family = method if q == "off" else f"{method}-quantized"
                points.append({"family": family, "config": f"K={k}", **r})
                os.remove(out)
                print(f"  {family} K={k}: {r['bytes']} B, RMSE {r['rmse']:.4e}", flush=True)
    return points


def target_points(name, npy, work, points, original_bytes):
    """`compress --target-rmse` at every RMSE of SZ3's front (its better
    layout) where SZ3 compresses 20x or more: the file the issue's
    acceptance compares (family `target`); a target sssfactor cannot
    reach is recorded with bytes None."""
    sz3 = front([p for p in points if error_bounded.best_family(p["family"]) == "sz3"])
    out = []
    for p in sz3:
        if original_bytes / p["bytes"] < 20:
            continue
        rmse = float(f"{p['rmse']:.6e}")
        path = os.path.join(work, f"{name}-target.sssf")
        try:
            r = compress(npy, path, ["--target-rmse", f"{rmse:.6e}"])
        except subprocess.CalledProcessError:
            print(f"  target {rmse:.4e}: not reached", flush=True)
            out.append({"family": "target", "config": f"--target-rmse {rmse:.4e}", "target": rmse,
                        "bytes": None, "rmse": None, "compress_seconds": None, "decompress_seconds": None})
            continue
        os.remove(path)
        out.append({"family": "target", "config": f"--target-rmse {rmse:.4e}", "target": rmse, **r})
        print(f"  target {rmse:.4e}: {r['bytes']} B, RMSE {r['rmse']:.4e}, {r['compress_seconds']:.1f} s", flush=True)
    return out


def error_bounded_points(data, peak, big):
    """SZ3, ZFP and SPERR in every layout (tools/error_bounded.py)."""
    return error_bounded.points(data, peak, np.geomspace(2e-4, 5e-2, 8 if big else 14))


def front(points):
    """The Pareto front (fewest bytes for an RMSE), sorted by RMSE."""
    pts = sorted((p for p in points if p["bytes"] is not None), key=lambda p: (p["bytes"], p["rmse"]))
    best, out = math.inf, []
    for p in pts:
        if p["rmse"] < best:
            best = p["rmse"]
            out.append(p)
    return sorted(out, key=lambda p: p["rmse"])


def bytes_at(fr, rmse):
    """Bytes the front needs for `rmse`, interpolated in log-log between
    its points; None outside its range."""
    if not fr or rmse < fr[0]["rmse"] or rmse > fr[-1]["rmse"]:
        return None
    for a, b in zip(fr, fr[1:]):
        if a["rmse"] <= rmse <= b["rmse"]:
            if b["rmse"] == a["rmse"]:
                return min(a["bytes"], b["bytes"])
            w = (math.log(rmse) - math.log(a["rmse"])) / (math.log(b["rmse"]) - math.log(a["rmse"]))
            return math.exp((1 - w) * math.log(a["bytes"]) + w * math.log(b["bytes"]))
    return fr[-1]["bytes"]


def plot(name, points, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("  (no matplotlib: no plot)")
        return
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    styles = {
        "tucker": ("tab:blue", "o", "tucker, f32 sections (format 1)"),
        "tucker-quantized": ("tab:green", "s", "tucker, quantized (format 2)"),
        "tucker-exit": ("tab:purple", "D", "tucker + exit terms, quantized"),
        "nmf": ("tab:orange", "^", "nmf, f32"),
        "nmf-quantized": ("tab:brown", "^", "nmf, quantized"),
        "peers": ("tab:red", "v", "peers (Peers et al. 2006), f32"),
        "peers-quantized": ("tab:pink", "v", "peers, quantized"),
        "sz3": ("black", "x", "SZ3 (abs. bound, per channel), axis order"),
        "sz3-om": ("dimgray", "x", "SZ3, offset-major"),
        "zfp": ("tab:gray", "+", "ZFP (accuracy, per channel)"),
        "zfp-om": ("silver", "+", "ZFP, offset-major"),
        "sperr-windows": ("tab:olive", "1", "SPERR (point-wise), windows"),
        "sperr-offsets": ("tab:cyan", "1", "SPERR, light grid per offset"),
        "sperr-flat": ("gold", "1", "SPERR, (iy, ix, d)"),
    }
    for fam, (colour, marker, label) in styles.items():
        pts = [p for p in points if p["family"] == fam]
        if not pts:
            continue
        ax.scatter([p["bytes"] for p in pts], [p["rmse"] for p in pts], s=10, color=colour, marker=marker, alpha=0.35)
        fr = front(pts)
        ax.plot([p["bytes"] for p in fr], [p["rmse"] for p in fr], color=colour, marker=marker, ms=4, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("file bytes")
    ax.set_ylabel("RMSE")
    ax.set_title(f"{name}: bytes against RMSE (fronts; faint: every file)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def tables(results):
    lines = []
    for name, r in results.items():
        pts = r["points"]
        fams = {f: front([p for p in pts if p["family"] == f]) for f in sorted({p["family"] for p in pts})}
        # each outside compressor in its better layout, point by point
        outside = {}
        for c in ["sz3", "zfp", "sperr"]:
            members = [p for p in pts if error_bounded.best_family(p["family"]) == c]
            if members:
                outside[c] = front(members)
        ours = [p for p in pts if error_bounded.best_family(p["family"]) is None]
        best = front([p for p in ours if p["family"] not in ("tucker", "target")])
        targets = {round(p["target"], 12): p for p in pts if p["family"] == "target"}
        lines.append(f"### {name} ({r['shape']}, {r['bytes']} bytes of data)\n")
        lines.append("Bytes at matched RMSE, at each point of the f32 tucker front (the files before "
                     "quantization); SZ3, ZFP and SPERR each in its better layout:\n")
        cols = [c for c in ["tucker-quantized", "tucker-exit", "nmf", "nmf-quantized", "peers",
                            "peers-quantized"] if c in fams]
        heads = cols + [f"{c.upper()} (better layout)" for c in outside]
        lines.append("| RMSE | tucker f32 | " + " | ".join(heads) + " | f32 / best sssfactor | best sssfactor / SZ3 |")
        lines.append("|---|---|" + "---|" * len(heads) + "---|---|")
        for p in fams.get("tucker", []):
            rm = p["rmse"]
            cells = []
            for fr in [fams[c] for c in cols] + list(outside.values()):
                b = bytes_at(fr, rm)
                cells.append("–" if b is None else f"{b:,.0f}")
            b_best = bytes_at(best, rm)
            b_sz = bytes_at(outside.get("sz3", []), rm)
            ratio = "–" if b_best is None else f"{p['bytes'] / b_best:.2f}"
            vs_sz = "–" if b_best is None or b_sz is None else f"{b_best / b_sz:.2f}"
            lines.append(f"| {rm:.3e} | {p['bytes']:,} | " + " | ".join(cells) + f" | {ratio} | {vs_sz} |")
        lines.append("")
        lines.append("Along SZ3's front (its better layout at each point) where its compression ratio is "
                     "at least 20, the best sssfactor file interpolated at SZ3's RMSE (issue 37 asks for "
                     "at most 0.5):\n")
        lines.append("| RMSE | SZ3 layout | SZ3 bytes | SZ3 compression ratio | best sssfactor bytes | sssfactor / SZ3 | "
                     "`--target-rmse` file / SZ3 | ZFP / SZ3 | SPERR / SZ3 |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        worst = None
        for p in outside.get("sz3", []):
            cr = r["bytes"] / p["bytes"]
            if cr < 20:
                continue
            b_best = bytes_at(best, p["rmse"])
            rel = lambda c: bytes_at(outside.get(c, []), p["rmse"])  # noqa: E731
            cell = lambda b: "–" if b is None else f"{b / p['bytes']:.2f}"  # noqa: E731
            if b_best is not None:
                worst = max(worst or 0.0, b_best / p["bytes"])
            t = targets.get(round(float(f"{p['rmse']:.6e}"), 12))
            tcell = "–" if t is None else ("not reached" if t["bytes"] is None else cell(t["bytes"]))
            lines.append(
                f"| {p['rmse']:.3e} | {p['family']} | {p['bytes']:,} | {cr:.0f} | "
                f"{'–' if b_best is None else f'{b_best:,.0f}'} | {cell(b_best)} | {tcell} | "
                f"{cell(rel('zfp'))} | {cell(rel('sperr'))} |"
            )
        lines.append("")
        if worst is not None:
            lines.append(f"Worst sssfactor / SZ3 on that front: {worst:.2f}.\n")
        lines.append("Along the best sssfactor front (every file but f32 tucker), against SZ3:\n")
        lines.append("| RMSE | best sssfactor file | bytes | SZ3 bytes | SZ3 / best |")
        lines.append("|---|---|---|---|---|")
        for p in best:
            b_sz = bytes_at(outside.get("sz3", []), p["rmse"])
            ratio = "–" if b_sz is None else f"{b_sz / p['bytes']:.2f}"
            sz = "–" if b_sz is None else f"{b_sz:,.0f}"
            lines.append(
                f"| {p['rmse']:.3e} | {p['family']} {p['config']} | {p['bytes']:,} | {sz} | {ratio} |"
            )
        lines.append("")
        lines.append("Median seconds over each family's files (compress, decompress whole):\n")
        lines.append("| family | files | compress s | decompress s |")
        lines.append("|---|---|---|---|")
        for f in sorted({p["family"] for p in pts}):
            fp = [p for p in pts if p["family"] == f and p["bytes"] is not None]
            if not fp:
                continue
            c = float(np.median([p["compress_seconds"] for p in fp]))
            d = float(np.median([p["decompress_seconds"] for p in fp]))
            lines.append(f"| {f} | {len(fp)} | {c:.3f} | {d:.3f} |")
        lines.append("")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--big", action="store_true", help="also a >= 1 GB generate dataset")
    ap.add_argument("--datasets", default=",".join(PRESETS))
    ap.add_argument("--tables-from", metavar="JSON", help="only rewrite OUT/tables.md from a run's JSON")
    a = ap.parse_args()
    if a.tables_from:
        with open(a.tables_from) as fh:
            results = json.load(fh)
        with open(os.path.join(a.out, "tables.md"), "w") as fh:
            fh.write(tables(results))
        print(tables(results))
        return
    os.makedirs(a.out, exist_ok=True)
    work = os.path.join(a.out, "work")
    os.makedirs(work, exist_ok=True)
    results = {}
    names = [d for d in a.datasets.split(",") if d]
    if a.big:
        names.append("generate-1GB")
    for entry in names:
        # a preset's name, generate-1GB, or a dataset file of one's own
        given = entry.endswith(".npy")
        name = os.path.basename(entry)[:-4] if given else entry
        npy = entry if given else os.path.join(work, f"{name}.npy")
        if given:
            pass
        elif name == "generate-1GB":
            run(["generate", "-o", npy, "--grid", "448", "--kernel", "21", "--layout", "veins", "--force"])
        else:
            run(["simulate", name, "-o", npy, "--force"])
        data = np.load(npy, mmap_mode="r")
        print(f"{name}: shape {data.shape}", flush=True)
        big = name == "generate-1GB"
        points = sssfactor_points(name, npy, work, big)
        points += error_bounded_points(np.asarray(data), float(data.max()), big)
        if not big:
            points += target_points(name, npy, work, points, int(data.nbytes))
        results[name] = {"shape": list(data.shape), "bytes": int(data.nbytes), "points": points}
        plot(name, points, os.path.join(a.out, f"{name}-rd.png"))
        del data
        if not given:
            os.remove(npy)
        with open(os.path.join(a.out, "rate_distortion.json"), "w") as fh:
            json.dump(results, fh, indent=1)
    with open(os.path.join(a.out, "tables.md"), "w") as fh:
        fh.write(tables(results))
    print(tables(results))


if __name__ == "__main__":
    sys.exit(main())
