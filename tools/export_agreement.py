#!/usr/bin/env python3
"""How far a quantized file's export is from the f32 file's, per model.

For each model (T, P, S) of a list, compresses the dataset twice (quantized
and `--quantize off`), exports the data and both files (`export --for
maps`) and compares each file's `mfp.exr` with the data's own: the relative
difference |file - data| / data at the median, the 99th percentile and the
worst point, over all points and over the points whose dipole fits the
data's row within 30% (the data's `fit_error.exr`). The ratios quantized /
f32 are what docs/guarantees.md states (targets: 1.25 at the 99th
percentile, 1.5 at worst).

Needs numpy and OpenEXR (pip install numpy OpenEXR).

Usage: tools/export_agreement.py [--bin target/release/sssfactor]
                                 [--data D.npy] [--out results.json]

Without --data it simulates veined-marble 64² (window 21).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import OpenEXR

MODELS = [
    [],  # the default
    ["-T", "8", "-P", "2", "--exit-terms", "0"],
    ["-T", "4", "-P", "2"],
    ["-T", "15", "-P", "4", "--exit-terms", "0"],
    ["-T", "15", "-P", "7", "--exit-terms", "0"],
    ["-T", "25", "-P", "4", "--exit-terms", "16"],
]

FITS_WITHIN = 0.3


def run(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {out.stderr}")
    return out.stdout


def exr(path):
    with OpenEXR.File(path) as f:
        channels = f.channels()
        first = next(iter(channels.values()))
        return np.asarray(first.pixels, dtype=np.float64)


def export(bin_, material, folder):
    run([bin_, "export", material, "-o", folder, "--for", "maps", "-q"])
    return exr(os.path.join(folder, "mfp.exr"))


def figures(mfp, reference, fits):
    rel = np.abs(mfp - reference) / np.abs(reference)
    good = rel[fits]
    return {
        "median": float(np.median(rel)),
        "p99": float(np.percentile(rel, 99)),
        "worst": float(rel.max()),
        "p99_where_fit": float(np.percentile(good, 99)),
        "worst_where_fit": float(good.max()),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default="target/release/sssfactor")
    ap.add_argument("--data")
    ap.add_argument("--out")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = a.data
        if data is None:
            data = os.path.join(tmp, "vm.npy")
            run([a.bin, "simulate", "veined-marble", "-o", data, "-q"])
        ref_dir = os.path.join(tmp, "data")
        reference = export(a.bin, data, ref_dir)
        fit_error = exr(os.path.join(ref_dir, "fit_error.exr"))
        fits = np.broadcast_to(
            (fit_error if fit_error.ndim == 3 else fit_error[..., None]) < FITS_WITHIN,
            reference.shape,
        )
        rows = []
        for i, model in enumerate(MODELS):
            row = {"model": " ".join(model) or "(default)"}
            for kind, extra in [("quantized", []), ("f32", ["--quantize", "off"])]:
                f = os.path.join(tmp, f"{i}-{kind}.sssf")
                run([a.bin, "compress", data, "-o", f, "-q"] + model + extra)
                mfp = export(a.bin, f, os.path.join(tmp, f"{i}-{kind}"))
                row[kind] = figures(mfp, reference, fits)
                row[kind]["bytes"] = os.path.getsize(f)
            row["ratio_p99"] = row["quantized"]["p99"] / row["f32"]["p99"]
            row["ratio_worst"] = row["quantized"]["worst"] / row["f32"]["worst"]
            row["ratio_worst_where_fit"] = (
                row["quantized"]["worst_where_fit"] / row["f32"]["worst_where_fit"]
            )
            rows.append(row)
            print(
                f"{row['model']:<34} p99 {row['quantized']['p99']:.3f} / {row['f32']['p99']:.3f}"
                f" = {row['ratio_p99']:.2f}   worst {row['quantized']['worst']:.2f} /"
                f" {row['f32']['worst']:.2f} = {row['ratio_worst']:.2f}   where the dipole"
                f" fits: worst {row['ratio_worst_where_fit']:.2f}",
                flush=True,
            )
        share = float(fits.mean())
        print(f"points whose dipole fits the data within {FITS_WITHIN:.0%}: {share:.1%}")
        if a.out:
            with open(a.out, "w") as f:
                json.dump({"fits_within": FITS_WITHIN, "share_fitting": share, "models": rows},
                          f, indent=1)


if __name__ == "__main__":
    main()
