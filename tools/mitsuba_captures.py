#!/usr/bin/env python3
"""Capture folders path-traced by Mitsuba 3: what an acquisition rig would
leave behind for a heterogeneous slab, made by an outside renderer.

    python3 tools/mitsuba_captures.py OUT_DIR [--material chessboard4|veined-marble]
        [--lights 32] [--kernel 15] [--spp 2048] [--seed 1]

Writes OUT_DIR/capture.json and one float EXR per light (input spec,
section 1), ready for `sssfactor compress OUT_DIR --kernel K` or
`sssfactor convert`.

The scene, in units of one pixel: a slab [0, W] x [0, H] x [-12, 0] with an
index-matched boundary (Mitsuba's `null` BSDF) holding a `heterogeneous`
medium whose albedo and sigma_t come from per-pixel grids (constant in
depth, isotropic phase); for each light a point light 0.25 px above the
surface over the light's pixel centre (its irradiance on the surface falls
to half 0.2 px from the centre); an orthographic camera looking straight
down, one pixel per film pixel; `volpath` with unlimited depth. (Mitsuba
3.9's disk and rectangle emitters lit this slab unevenly in our trials: a
light 0.5 px inside the right edge gave half what one inside the left edge
gave; a point light gave the same to 0.5% from both edges.) Only the K x K window around
the light is rendered (a film crop; sssfactor reads nothing else), the rest
of the image is 0.

Materials (sigma_t per pixel, single-scattering albedo R G B):

- chessboard4: a 4 x 4 chessboard of A (sigma_t 1.0, albedo 0.95 0.85 0.70)
  and B (sigma_t 1.6, albedo 0.80 0.92 0.97): mean free paths of one pixel
  and less, borders sharp at the exit point;
- veined-marble: a marble (sigma_t 1.0, albedo 0.97 0.93 0.88, banded by
  +-0.015 in albedo along turbulent stripes) crossed by thin dark veins
  (sigma_t 2.0, albedo 0.60 0.45 0.40) about 1.5 px wide.

Needs `pip install mitsuba numpy`. Deterministic for a given --seed (each
light's render is seeded with its index) and --material-seed (the veins).

    python3 tools/mitsuba_captures.py NOISE_DIR --material M --seed 2 --first 64 --noise-of OUT_DIR

renders only the first 64 lights again with another seed (no capture.json)
and prints the Monte Carlo noise of OUT_DIR's capture: the RMSE of the two
renders' difference over the windows, divided by sqrt 2 (the noise of one).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

DEPTH = 12.0
LIGHT_HEIGHT = 0.25


def chessboard(n, cells=4):
    ys, xs = np.mgrid[0:n, 0:n]
    b = ((ys * cells // n) + (xs * cells // n)) % 2 == 1
    sigma = np.where(b, 1.6, 1.0)
    albedo = np.where(b[..., None], [0.80, 0.92, 0.97], [0.95, 0.85, 0.70])
    return sigma, albedo


def veined_marble(n, seed):
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:n, 0:n].astype(np.float64) + 0.5

    def turbulence(octaves=4):
        t = np.zeros_like(xs)
        for o in range(octaves):
            f = 2.0 ** o / n
            for _ in range(3):
                a, b = rng.normal(size=2)
                t += np.sin(2 * np.pi * f * (a * xs + b * ys) + rng.uniform(0, 2 * np.pi)) / 2 ** o
        return t

    bands = np.sin(2 * np.pi * (xs * 0.8 + ys * 0.6) / (0.45 * n) + 1.8 * turbulence())
    veins = np.abs(np.sin(2 * np.pi * (xs * 0.3 - ys * 0.95) / (0.6 * n) + 1.2 * turbulence()))
    vein = veins < 0.75 / (0.6 * n / math.pi)  # about 1.5 px wide
    base = np.array([0.97, 0.93, 0.88])[None, None, :] + 0.015 * bands[..., None]
    albedo = np.where(vein[..., None], [0.60, 0.45, 0.40], base)
    sigma = np.where(vein, 2.0, 1.0)
    return sigma, albedo


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--material", choices=["chessboard4", "veined-marble"], default="chessboard4")
    ap.add_argument("--lights", type=int, default=32, help="N: an N x N light grid, one per pixel")
    ap.add_argument("--kernel", type=int, default=15, help="the window rendered around each light")
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=1, help="the renders' seed")
    ap.add_argument("--material-seed", type=int, default=1, help="the veined marble's pattern")
    ap.add_argument("--variant", default="scalar_rgb")
    ap.add_argument("--first", type=int, help="render only the first N lights (no capture.json)")
    ap.add_argument("--noise-of", metavar="DIR", help="with --first: the noise of DIR's capture")
    a = ap.parse_args()

    import mitsuba as mi

    mi.set_variant(a.variant)
    T = mi.ScalarTransform4f
    n, k = a.lights, a.kernel
    if a.material == "chessboard4":
        sigma, albedo = chessboard(n)
    else:
        sigma, albedo = veined_marble(n, a.material_seed)
    # grids are [z, y, x, channel]; the volume's unit cube maps onto the slab
    sigma_grid = mi.VolumeGrid(sigma[None, :, :, None].astype(np.float32))
    albedo_grid = mi.VolumeGrid(albedo[None, :, :, :].astype(np.float32))
    volume = T().translate([0, 0, -DEPTH]).scale([n, n, DEPTH])
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": -1},
        "sensor": {
            "type": "orthographic",
            "to_world": T().look_at(origin=[n / 2, n / 2, 5], target=[n / 2, n / 2, 0], up=[0, 1, 0])
            @ T().scale([n / 2, n / 2, 1]),
            "film": {"type": "hdrfilm", "width": n, "height": n, "rfilter": {"type": "box"},
                     "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": a.spp},
        },
        "slab": {
            "type": "cube",
            "to_world": T().translate([n / 2, n / 2, -DEPTH / 2]).scale([n / 2, n / 2, DEPTH / 2]),
            "bsdf": {"type": "null"},
            "interior": {
                "type": "heterogeneous",
                "albedo": {"type": "gridvolume", "grid": albedo_grid, "to_world": volume,
                           "filter_type": "nearest"},
                "sigma_t": {"type": "gridvolume", "grid": sigma_grid, "to_world": volume,
                            "filter_type": "nearest"},
                "phase": {"type": "isotropic"},
            },
        },
        "light": {"type": "point", "position": [0.5, 0.5, LIGHT_HEIGHT],
                  "intensity": {"type": "rgb", "value": [1.0, 1.0, 1.0]}},
    })
    params = mi.traverse(scene)

    os.makedirs(a.out, exist_ok=True)
    images = []
    start = time.time()
    h = k // 2
    count = n * n if a.first is None else min(a.first, n * n)
    sq, entries = 0.0, 0
    for iy in range(n):
        for ix in range(n):
            index = iy * n + ix
            if index >= count:
                break
            # the light at pixel centre (ix, iy) of the capture's coordinates
            params["light.position"] = mi.ScalarPoint3f(ix + 0.5, iy + 0.5, LIGHT_HEIGHT)
            # film rows run from world y = n down; the crop is the window
            x0 = min(max(ix - h, 0), n - k)
            y0 = min(max(iy - h, 0), n - k)
            params["sensor.film.crop_offset"] = mi.ScalarPoint2u(x0, n - k - y0)
            params["sensor.film.crop_size"] = mi.ScalarVector2u(k, k)
            params.update()
            crop = np.array(mi.render(scene, seed=a.seed * 1_000_003 + index))[:, :, :3]
            image = np.zeros((n, n, 3), np.float32)
            image[y0:y0 + k, x0:x0 + k] = np.flipud(crop)
            name = f"img_{index:05d}.exr"
            mi.Bitmap(image, mi.Bitmap.PixelFormat.RGB).write(os.path.join(a.out, name))
            if a.noise_of:
                other = np.array(mi.Bitmap(os.path.join(a.noise_of, name)))[:, :, :3]
                diff = (image - other)[y0:y0 + k, x0:x0 + k]
                sq += float((diff.astype(np.float64) ** 2).sum())
                entries += diff.size
            images.append({"file": name, "index": [ix, iy], "light": [float(ix), float(iy)]})
            if index % 64 == 63:
                done = index + 1
                left = (time.time() - start) / done * (n * n - done)
                print(f"{done}/{n * n} lights, {left:.0f} s left", flush=True)
    if a.first is not None:
        if a.noise_of:
            print(f"noise of {a.noise_of} over {count} windows: RMSE {math.sqrt(sq / entries / 2):.4e}")
        return
    manifest = {
        "format": "sss-capture", "version": 1, "width": n, "height": n,
        "channels": ["R", "G", "B"], "lights": {"width": n, "height": n}, "images": images,
        "renderer": f"Mitsuba {mi.__version__} {a.variant}, volpath, {a.spp} spp",
        "material": a.material, "seed": a.seed, "material_seed": a.material_seed,
    }
    with open(os.path.join(a.out, "capture.json"), "w") as fh:
        json.dump(manifest, fh, indent=1)
    print(f"wrote {a.out}: {n * n} images in {time.time() - start:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
