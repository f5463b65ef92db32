#!/usr/bin/env python3
"""Renders `sssfactor export`'s Mitsuba 3 scenes and compares them with
sssfactor's own render of the data, for docs/rendering.md.

For each preset (chessboard4, veined-marble; 48 x 48 points, 15 x 15
window, 0.5 mm pixels): simulate it, compress it (the default T, P), render
the data and the file under the built-in spot scene, export the file, and
render the export's scene.xml with Mitsuba 3 (scalar_rgb, volpath) and,
where `blender` is on the PATH (Debian's), its scene.py with Cycles. The
renderers' light units differ (sssfactor's spot is in sample units), so the
Mitsuba image is scaled by the one factor that best fits it to the data's
render (least squares) before RMSE and PSNR are taken; its orientation is
the one of the four flips that fits best on 4 x 4 block means (the
registration). Writes PNGs
into docs/img/export/ and prints a Markdown table.

    cargo build --release
    python3 -m venv /tmp/mi && /tmp/mi/bin/pip install mitsuba numpy
    /tmp/mi/bin/python tools/render_exports.py [--spp 256]
        [--captures mitsuba-chessboard4.npy:0.5,mitsuba-chessboard4.npy:1]

`--captures NPY:SCALE,...` measures Rd datasets made elsewhere (those of
`tools/mitsuba_captures.py`, converted) the same way, in pixel units with an
index-matched boundary (`--pixel-size 1 --eta 1`), exported with `--scale
SCALE`; it prints their rows and writes no PNGs.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import mitsuba as mi

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")


def run(args):
    subprocess.run([BIN, *args], check=True, stdout=subprocess.DEVNULL)


def exr(path):
    return np.array(mi.Bitmap(path))[..., :3].astype(np.float64)


def psnr(ref, img):
    rmse = float(np.sqrt(np.mean((img - ref) ** 2)))
    return rmse, 20 * np.log10(ref.max() / rmse) if rmse > 0 else float("inf")


def register(img, ref):
    """`img` scaled by the least-squares factor onto `ref` and flipped the
    way of the four that fits best on 4 x 4 block means (robust to noise)."""

    def blocks(x):
        h, w = x.shape[:2]
        return x.reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3))

    best = None
    for flip in ((), (0,), (1,), (0, 1)):
        cand = np.flip(img, flip) if flip else img
        k = float((cand * ref).sum() / max((cand * cand).sum(), 1e-30))
        fit = float(np.mean((blocks(k * cand) - blocks(ref)) ** 2))
        # a flip must fit clearly better (a symmetric image ties)
        if best is None or fit < 0.99 * best[0]:
            best = (fit, k * cand, flip)
    return best[1], best[2]


def png(path, img, white, scale=11):
    """sRGB PNG, white at `white`, each pixel a scale x scale block (as
    sssfactor's own PNGs of a 48 x 48 grid)."""
    big = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    mi.Bitmap(np.clip(big / white, 0, 1).astype(np.float32)).convert(
        mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True
    ).write(path)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "img", "export"))
    p.add_argument("--captures", help="NPY:SCALE,... datasets made elsewhere, in pixel units")
    p.add_argument("--skip-presets", action="store_true", help="only the --captures")
    a = p.parse_args()
    mi.set_variant("scalar_rgb")
    os.makedirs(a.out, exist_ok=True)
    print("| material | render | RMSE | PSNR dB | seconds |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="sssf-export-") as tmp:
        spot = os.path.join(tmp, "spot.toml")
        with open(spot, "w") as f:
            subprocess.run([BIN, "render", "--example"], check=True, stdout=f)
        for preset in () if a.skip_presets else ("chessboard4", "veined-marble"):
            data = os.path.join(tmp, f"{preset}.npy")
            run(["simulate", preset, "-o", data, "--grid", "48", "--kernel", "15", "-q"])
            measure(a, tmp, spot, preset, data, ["--pixel-size", "0.5"], pngs=True)
        for i, item in enumerate(x for x in (a.captures or "").split(",") if x):
            path, scale = item.rsplit(":", 1)
            label = f"{os.path.basename(path)} --scale {scale}"
            export = ["--pixel-size", "1", "--eta", "1", "--scale", scale]
            measure(a, tmp, spot, label, path, export, pngs=False, name=f"capture{i}")


def measure(a, tmp, spot, label, data, export_args, pngs, name=None):
    """Compresses `data`, renders it and the file under the spot scene,
    exports the file and renders the export with Mitsuba 3 (and Cycles);
    prints the rows of `label`."""
    preset = name or label
    model = os.path.join(tmp, f"{preset}.sssf")
    run(["compress", data, "-o", model, "-q"])
    for kind, material in (("data", data), ("sssf", model)):
        run(["render", spot, "--material", material, "-o", os.path.join(tmp, f"{preset}-{kind}.exr"), "-q"])
    out = os.path.join(tmp, f"{preset}-export")
    run(["export", model, "-o", out, *export_args, "-q"])
    ref, own = exr(os.path.join(tmp, f"{preset}-data.exr")), exr(os.path.join(tmp, f"{preset}-sssf.exr"))
    start = time.time()
    img = np.array(mi.render(mi.load_file(os.path.join(out, "scene.xml")), spp=a.spp))[..., :3]
    seconds = time.time() - start
    scaled, flip = register(img, ref)
    rmse_mi, db_mi = psnr(ref, scaled)
    rmse_own, db_own = psnr(ref, own)
    renders = [("Mitsuba 3", "mitsuba", scaled, flip, rmse_mi, db_mi, seconds)]
    if shutil.which("blender"):
        start = time.time()
        subprocess.run(["blender", "-b", "-P", os.path.join(out, "scene.py")],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        b_seconds = time.time() - start
        img_b = exr(os.path.join(out, "cycles.exr"))
        b_scaled, b_flip = register(img_b, ref)
        renders.append(("Blender Cycles", "cycles", b_scaled, b_flip, *psnr(ref, b_scaled), b_seconds))
    print(f"| {label} | sssfactor, the .sssf file | {rmse_own:.3e} | {db_own:.2f} | |")
    for title, _, _, fl, rmse, db, secs in renders:
        print(f"| {label} | {title}, the export (flip {fl}) | {rmse:.3e} | {db:.2f} | {secs:.1f} |")
    if not pngs:
        return
    white = ref.max()
    for kind, im in (("data", ref), ("sssf", own)):
        png(os.path.join(a.out, f"{preset}-{kind}.png"), im, white)
    for _, kind, im, *_ in renders:
        png(os.path.join(a.out, f"{preset}-{kind}.png"), im, white)
    for kind in ("mfp.png", "fit_error.png"):
        with open(os.path.join(out, kind), "rb") as src, open(
            os.path.join(a.out, f"{preset}-{kind}"), "wb"
        ) as dst:
            dst.write(src.read())

if __name__ == "__main__":
    sys.exit(main())
