"""Renders side by side for docs/results.md (issue 19): the data, the
paper's model, the model with exit terms and SZ3's decoded array at about
the exit-term file's bytes, each under `sssfactor render --example`'s spot,
with their difference from the data's render.

    python3 tools/exit_figures.py OUT_DIR [--presets veined-marble,chessboard4]
        [--tps 15,4,16 ...] [--sssfactor BIN]

(a --presets entry ending in .npy is that dataset, e.g. a capture that
tools/mitsuba_captures.py rendered and `sssfactor convert` made a dataset)

Writes OUT_DIR/<preset>-renders.png and OUT_DIR/exit_figures.json (bytes,
dataset RMSE and spot PSNR of each). Needs numpy, pysz, matplotlib and the
OpenEXR bindings (PyPI).
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np


def run(binary, *args):
    return subprocess.run([binary, "-q", *args], check=True, capture_output=True, text=True).stdout


def read_exr(path):
    import OpenEXR

    with OpenEXR.File(path) as f:
        return f.channels()["RGB"].pixels.astype(np.float64)


def sz3(data, bound):
    """SZ3 per channel with an absolute bound: (bytes, decoded array)."""
    import pysz

    out = np.empty_like(data)
    total = 0
    for c in range(data.shape[-1]):
        x = np.ascontiguousarray(data[..., c])
        cfg = pysz.szConfig(x.shape)
        cfg.errorBoundMode = pysz.szErrorBoundMode.ABS
        cfg.absErrorBound = bound
        comp, _ = pysz.sz.compress(x, cfg)
        y, _ = pysz.sz.decompress(comp, np.float32, x.shape)
        out[..., c] = y
        total += comp.nbytes
    return total, out


def sz3_at_bytes(data, target):
    """SZ3's decoded array whose size is nearest `target` bytes (bisection
    on the bound, in log scale)."""
    peak = float(data.max())
    lo, hi = peak * 1e-6, peak * 0.5
    best = None
    for _ in range(24):
        mid = float(np.sqrt(lo * hi))
        size, y = sz3(data, mid)
        if best is None or abs(size - target) < abs(best[0] - target):
            best = (size, y, mid)
        if size > target:
            lo = mid
        else:
            hi = mid
    return best


def psnr(ref, x):
    rmse = np.sqrt(np.mean((ref - x) ** 2))
    return float(20 * np.log10(ref.max() / rmse))


def figure(preset, folder, entries, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference = entries[0]["render"]
    white = reference.max()
    fig, axes = plt.subplots(2, len(entries), figsize=(3.2 * len(entries), 6.6), dpi=120)
    worst = max(np.abs(e["render"] - reference).max() for e in entries[1:])
    for i, e in enumerate(entries):
        img = np.clip(e["render"] / white, 0, 1) ** (1 / 2.2)
        ax = axes[0, i]
        ax.imshow(img, interpolation="nearest")
        ax.set_title(f"{e['name']}\n{e['subtitle']}", fontsize=8)
        ax.axis("off")
        ax = axes[1, i]
        if i == 0:
            ax.axis("off")
            ax.text(0.5, 0.5, "difference from the data's render\n(|error| per pixel, max over "
                    f"channels;\nscale 0 .. {worst:.3g}, the largest shown)", ha="center",
                    va="center", fontsize=8, transform=ax.transAxes)
            continue
        diff = np.abs(e["render"] - reference).max(-1)
        im = ax.imshow(diff, cmap="magma", vmin=0, vmax=worst, interpolation="nearest")
        ax.set_title(f"max {diff.max():.3g}", fontsize=8)
        ax.axis("off")
    bar = fig.add_axes([0.92, 0.1, 0.012, 0.33])
    fig.colorbar(im, cax=bar, label="|render − data's render|")
    fig.suptitle(f"{preset}: spot renders at matched bytes", fontsize=10)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--presets", default="veined-marble,chessboard4")
    ap.add_argument("--tps", nargs="+", default=["15,4,16"], help="T,P,S of the exit-term file")
    ap.add_argument("--sssfactor", default="target/release/sssfactor")
    a = ap.parse_args()
    binary = a.sssfactor
    os.makedirs(a.out, exist_ok=True)
    scene = os.path.join(a.out, "spot.toml")
    with open(scene, "w") as f:
        f.write(run(binary, "render", "--example"))
    results = {}
    for entry in a.presets.split(","):
        # a preset's name, or a dataset file of one's own (a converted capture)
        given = entry.endswith(".npy")
        preset = os.path.basename(entry)[:-4] if given else entry
        folder = os.path.join(a.out, preset)
        os.makedirs(folder, exist_ok=True)
        npy = entry if given else os.path.join(folder, "data.npy")
        if not given:
            run(binary, "simulate", preset, "-o", npy, "--force")
        data = np.load(npy)

        def rendered(material, name):
            exr = os.path.join(folder, name + ".exr")
            run(binary, "render", scene, "--material", material, "-o", exr, "--force")
            return read_exr(exr)

        entries = [{"name": "data", "subtitle": f"{data.nbytes:,} bytes (f32)", "render": rendered(npy, "data")}]
        for tp in a.tps:
            t, p, s = tp.split(",")
            files = [("paper's model", f"T{t}P{p}", ["-T", t, "-P", p]),
                     ("with exit terms", f"T{t}P{p}S{s}", ["-T", t, "-P", p, "--exit-terms", s])]
            for name, stem, opts in files:
                sssf = os.path.join(folder, stem + ".sssf")
                summary = json.loads(run(binary, "compress", npy, "-o", sssf, "--force", "--json", *opts))
                r = rendered(sssf, stem)
                label = f"T={t} P={p}" + (f" S={s}" if "exit" in name else "")
                entries.append({
                    "name": f"{name}, {label}",
                    "bytes": summary["factored_bytes"],
                    "rmse": summary["rmse"],
                    "render": r,
                })
            size, decoded, bound = sz3_at_bytes(data, entries[-1]["bytes"])
            dec = os.path.join(folder, "sz3.npy")
            np.save(dec, decoded)
            entries.append({
                "name": "SZ3 (abs. bound, per channel)",
                "bytes": size,
                "rmse": float(np.sqrt(np.mean((decoded.astype(np.float64) - data) ** 2))),
                "render": rendered(dec, "sz3"),
                "bound": bound,
            })
        reference = entries[0]["render"]
        for e in entries[1:]:
            e["spot_psnr"] = psnr(reference, e["render"])
            e["subtitle"] = f"{e['bytes']:,} B, RMSE {e['rmse']:.2e}, spot {e['spot_psnr']:.1f} dB"
        figure(preset, folder, entries, os.path.join(a.out, f"{preset}-renders.png"))
        results[preset] = [{k: v for k, v in e.items() if k != "render"} for e in entries]
        for e in results[preset]:
            print(preset, e["name"], e["subtitle"], flush=True)
    with open(os.path.join(a.out, "exit_figures.json"), "w") as f:
        json.dump(results, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
