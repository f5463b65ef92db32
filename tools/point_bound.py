"""`compress --max-abs-error` against the error-bounded compressors at the
same point-wise bound (issue 37): for each dataset and each bound eps
(relative to the data's peak), the bytes of sssfactor's file (the run's
own choice of model beneath the layer, and the default model kept, -T 15
-P 2 --exit-terms 8) against SZ3 and ZFP in the dataset's axis order and
offset-major, and SPERR in three 3-D layouts (tools/error_bounded.py);
every file's largest error measured here on its decoded values.

    python3 tools/point_bound.py OUT [--datasets chessboard8,marble,...]
        [--bounds 1e-2,3e-3,...] [--no-sperr] [--sssfactor PATH]

Writes OUT/point-bound.json and OUT/point-bound.md (the table of
docs/results.md). A preset's name is simulated into OUT; any other name is
a .npy dataset of one's own.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import error_bounded  # noqa: E402

PRESETS = ("chessboard4", "chessboard8", "marble", "veined-marble")
MODELS = {"chosen": [], "default-model": ["-T", "15", "-P", "2", "--exit-terms", "8"]}


def sssfactor(exe, data, out, eps, extra):
    """Bytes, largest error, RMSE, seconds and the layer's figures of
    `compress --max-abs-error eps` (with `extra` options)."""
    model = os.path.join(out, "pb.sssf")
    decoded = os.path.join(out, "pb.npy")
    start = time.perf_counter()
    res = subprocess.run(
        [exe, "compress", data, "-o", model, "--force", "-q", "--json", "--max-abs-error", repr(eps)] + extra,
        check=True,
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - start
    summary = json.loads(res.stdout)
    subprocess.run([exe, "decode", model, "-o", decoded, "--force", "-q"], check=True, capture_output=True)
    x = np.load(data, mmap_mode="r")
    d = np.load(decoded, mmap_mode="r")
    worst, sse = 0.0, 0.0
    for i in range(x.shape[0]):  # a light-grid row at a time
        e = d[i].astype(np.float64) - x[i]
        worst = max(worst, float(np.abs(e).max()))
        sse += float((e**2).sum())
    size = os.path.getsize(model)
    os.remove(decoded)
    c = summary["correction"]
    return {
        "bytes": size,
        "max_abs_err": worst,
        "rmse": math.sqrt(sse / x.size),
        "seconds": seconds,
        "layer_bytes": c["data_bytes"],
        "predictors": c["predictors"],
        "model": f"T {summary['T']} P {summary['P']} S {summary['exit_terms']}",
    }


def compare(data, peak, eps, sperr):
    """The outside compressors at bound eps: {family: (bytes, max error)}."""
    out = {}
    for family, (compressor, how) in error_bounded.FAMILIES.items():
        if compressor == "sperr" and not sperr:
            continue
        # ZFP's tolerance is looser than the error it lands at; halve it
        # until the bound holds (at most six times)
        bound = eps * (8.0 if compressor == "zfp" else 1.0)
        for _ in range(7):
            nbytes, worst = 0, 0.0
            for c in range(data.shape[-1]):
                x = error_bounded.layout(np.asarray(data[..., c], dtype=np.float32), how)
                size, y, _, _ = error_bounded.RUN[compressor](x, bound)
                nbytes += size
                worst = max(worst, float(np.abs(y.astype(np.float64) - x).max()))
            if worst <= eps or compressor != "zfp":
                break
            bound *= 0.5
        out[family] = {"bytes": nbytes, "max_abs_err": worst, "bound": bound}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--datasets", default=",".join(PRESETS))
    ap.add_argument("--bounds", default="1e-2,3e-3,1e-3,3e-4,1e-4,3e-5")
    ap.add_argument("--no-sperr", action="store_true")
    ap.add_argument("--sssfactor", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "sssfactor"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rows = []
    for name in a.datasets.split(","):
        data = name
        if name in PRESETS:
            data = os.path.join(a.out, f"{name}.npy")
            subprocess.run([a.sssfactor, "simulate", name, "-o", data, "--force", "-q"], check=True)
        x = np.load(data, mmap_mode="r")
        peak = float(np.abs(x).max())
        for rel in [float(b) for b in a.bounds.split(",")]:
            eps = rel * peak
            ours = {m: sssfactor(a.sssfactor, data, a.out, eps, extra) for m, extra in MODELS.items()}
            theirs = compare(np.asarray(x), peak, eps, not a.no_sperr)
            row = {"dataset": name, "relative_bound": rel, "bound": eps, "sssfactor": ours, "others": theirs}
            rows.append(row)
            best = min(ours.values(), key=lambda r: r["bytes"])
            sz3 = min(theirs["sz3"]["bytes"], theirs["sz3-om"]["bytes"])
            print(f"{name} eps {eps:.3g}: sssfactor {best['bytes']} (max {best['max_abs_err']:.3g}), SZ3 {sz3}: {best['bytes'] / sz3:.2f}x", flush=True)
        if name in PRESETS:
            os.remove(data)
    with open(os.path.join(a.out, "point-bound.json"), "w") as f:
        json.dump(rows, f, indent=1)
    with open(os.path.join(a.out, "point-bound.md"), "w") as f:
        f.write(table(rows))


def table(rows):
    """The markdown table: each bound's files against SZ3's better layout."""
    lines = [
        "| dataset | bound (of peak) | sssfactor (the model chosen) / with the default model kept | predictors (model, left, lorenzo, average) | SZ3 (better layout) | sssfactor / SZ3 | ZFP / SZ3 | SPERR / SZ3 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        o, t = r["sssfactor"], r["others"]
        best = min(o.values(), key=lambda v: v["bytes"])
        sz3 = min(t["sz3"]["bytes"], t["sz3-om"]["bytes"])
        zfp = min(t["zfp"]["bytes"], t["zfp-om"]["bytes"])
        sperr = [v["bytes"] for k, v in t.items() if k.startswith("sperr")]
        lines.append(
            f"| {r['dataset']} | {r['bound']:.3g} ({r['relative_bound']:g}) | "
            f"{o['chosen']['bytes']} / {o['default-model']['bytes']} | {best['predictors']} | {sz3} | "
            f"{best['bytes'] / sz3:.2f} | {zfp / sz3:.2f} | "
            + (f"{min(sperr) / sz3:.2f}" if sperr else "-")
            + " |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
