#!/usr/bin/env python3
"""Capture folders written and checked outside sssfactor (Python OpenEXR +
numpy: an independent implementation of the input spec, section 1).

  capture_tool.py make DIR [--lights 64x64] [--size 96x96] [--spacing 1.5]
                  [--half] [--compression zip] [--tiled] [--seed 1]
      writes DIR/capture.json and one EXR per light: a two-material sample
      (left and right halves scatter differently), each image an exponential
      falloff around a jittered light position.
  capture_tool.py check DIR DATASET.npy --kernel K
      crops every image independently (numpy, np.round: ties to even) and
      compares with DATASET.npy value for value; exits 1 on any difference.
  capture_tool.py bench DIR --kernel K [--repeats 3]
      times `sssfactor convert` (median of --repeats) against this script's
      own single-threaded read-and-crop of the same folder, in one run.

Needs `pip install OpenEXR numpy`.
"""
import argparse, json, os, statistics, subprocess, sys, time

import numpy as np
import OpenEXR

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")
COMPRESSIONS = {"none": OpenEXR.NO_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION,
                "zip": OpenEXR.ZIP_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION,
                "piz": OpenEXR.PIZ_COMPRESSION, "pxr24": OpenEXR.PXR24_COMPRESSION,
                "b44": OpenEXR.B44_COMPRESSION, "dwaa": OpenEXR.DWAA_COMPRESSION}

def pair(text):
    a, _, b = text.partition("x")
    return int(a), int(b or a)

def make(a):
    lw, lh = pair(a.lights)
    w, h = pair(a.size)
    rng = np.random.default_rng(a.seed)
    os.makedirs(a.dir, exist_ok=True)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    # mean free paths (pixels) per channel, for each half of the sample
    paths = {0: np.array([2.0, 1.2, 0.8]), 1: np.array([4.0, 2.5, 1.5])}
    albedo = {0: np.array([0.8, 0.6, 0.5]), 1: np.array([0.9, 0.85, 0.7])}
    images = []
    for iy in range(lh):
        for ix in range(lw):
            lx = (ix + 0.5) * a.spacing + rng.uniform(-0.3, 0.3)
            ly = (iy + 0.5) * a.spacing + rng.uniform(-0.3, 0.3)
            mat = 0 if lx < w / 2 else 1
            r = np.hypot(xs - lx, ys - ly)
            chans = {}
            for c, name in enumerate("RGB"):
                ell = paths[mat][c]
                v = albedo[mat][c] * np.exp(-r / ell) / (2 * np.pi * ell * ell)
                chans[name] = v.astype(np.float16 if a.half else np.float32)
            name = f"img_{iy * lw + ix:05d}.exr"
            header = {"compression": COMPRESSIONS[a.compression],
                      "type": OpenEXR.tiledimage if a.tiled else OpenEXR.scanlineimage}
            if a.tiled:
                tiles = OpenEXR.TileDescription()
                tiles.xSize, tiles.ySize = 32, 32
                header["tiles"] = tiles
            with OpenEXR.File(header, chans) as f:
                f.write(os.path.join(a.dir, name))
            images.append({"file": name, "index": [ix, iy], "light": [lx, ly]})
    manifest = {"format": "sss-capture", "version": 1, "width": w, "height": h,
                "channels": ["R", "G", "B"], "pixel_pitch_mm": 0.1,
                "lights": {"width": lw, "height": lh}, "images": images}
    with open(os.path.join(a.dir, "capture.json"), "w") as f:
        json.dump(manifest, f)
    print(f"wrote {len(images)} images of {w}x{h} to {a.dir}")

def crop_all(directory, k):
    """The dataset, cropped independently of sssfactor."""
    with open(os.path.join(directory, "capture.json")) as f:
        m = json.load(f)
    lw, lh = m["lights"]["width"], m["lights"]["height"]
    names = m["channels"]
    out = np.zeros((lh, lw, k, k, len(names)), np.float32)
    for img in m["images"]:
        ix, iy = img["index"]
        with OpenEXR.File(os.path.join(directory, img["file"]), separate_channels=True) as f:
            ch = f.channels()
            pix = np.stack([np.asarray(ch[n].pixels, np.float32) for n in names], axis=-1)
        cx, cy = (int(v) for v in np.round(img["light"]))
        h, w = pix.shape[:2]
        for dy in range(k):
            y = cy + dy - k // 2
            if not 0 <= y < h:
                continue
            x0 = cx - k // 2
            xa, xb = max(x0, 0), min(x0 + k, w)
            if xa < xb:
                out[iy, ix, dy, xa - x0:xb - x0] = pix[y, xa:xb]
    return out, len(m["images"])

def check(a):
    want, _ = crop_all(a.dir, a.kernel)
    got = np.load(a.dataset)
    if got.shape != want.shape:
        sys.exit(f"shape {got.shape}, independent crop {want.shape}")
    diff = int(np.count_nonzero(got != want))
    print(json.dumps({"values": int(want.size), "differing": diff,
                      "max_abs_diff": float(np.abs(got - want).max())}))
    sys.exit(1 if diff else 0)

def bench(a):
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    out = os.path.join(os.path.dirname(os.path.abspath(a.dir)), "bench-capture.npy")
    exr_bytes = sum(os.path.getsize(os.path.join(a.dir, f)) for f in os.listdir(a.dir))
    runs, summary = [], None
    for _ in range(a.repeats):
        subprocess.run(["cat"] + [os.path.join(a.dir, f) for f in os.listdir(a.dir)],
                       stdout=subprocess.DEVNULL, check=True)
        t = time.perf_counter()
        p = subprocess.run([BIN, "convert", a.dir, "-o", out, "--kernel", str(a.kernel),
                            "--force", "--json", "-q"], stdout=subprocess.PIPE, check=True)
        runs.append(time.perf_counter() - t)
        summary = json.loads(p.stdout)
    t = time.perf_counter()
    want, n = crop_all(a.dir, a.kernel)
    py = time.perf_counter() - t
    same = bool(np.array_equal(np.load(out), want))
    med = statistics.median(runs)
    print(json.dumps({"images": n, "exr_bytes": exr_bytes, "convert_seconds": runs,
                      "convert_median_seconds": med, "images_per_second": n / med,
                      "mb_per_second": exr_bytes / med / 1e6,
                      "python_openexr_numpy_seconds": py, "speedup": py / med,
                      "identical_to_independent_crop": same,
                      "sssfactor_summary": summary}, indent=1))

def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make"); m.add_argument("dir")
    m.add_argument("--lights", default="64x64"); m.add_argument("--size", default="96x96")
    m.add_argument("--spacing", type=float, default=1.5); m.add_argument("--half", action="store_true")
    m.add_argument("--compression", default="zip", choices=sorted(COMPRESSIONS))
    m.add_argument("--tiled", action="store_true"); m.add_argument("--seed", type=int, default=1)
    c = sub.add_parser("check"); c.add_argument("dir"); c.add_argument("dataset")
    c.add_argument("--kernel", type=int, required=True)
    b = sub.add_parser("bench"); b.add_argument("dir"); b.add_argument("--kernel", type=int, default=31)
    b.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    {"make": make, "check": check, "bench": bench}[a.cmd](a)

if __name__ == "__main__":
    main()
