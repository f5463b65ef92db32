#!/usr/bin/env python3
"""Spot renders of `compress --max-bytes B` files against SZ3 at the same
bytes (issue 37: "at least as good as SZ3's at the same bytes, for B from
10 KB up").

    python3 tools/max_bytes_renders.py OUT_DIR [--datasets marble,veined-marble,...]
        [--bytes 10K,20K,40K,80K,160K,320K] [--sssfactor BIN]

For each dataset (a preset's name, simulated here, or a .npy file of one's
own such as a converted Mitsuba capture) and each size B: sssfactor's file
from `compress --max-bytes B`, and SZ3's decoded array at the largest
absolute bound whose bytes stay within B (bisection on the bound, per
channel, in the dataset's axis order and offset-major: the better render
of the two kept). Each is rendered under `render --example`'s spot scene
and compared with the data's render (PSNR against the data render's peak,
as `eval` reports). Writes OUT_DIR/max_bytes_renders.json and
OUT_DIR/max_bytes_renders.md. Needs numpy, pysz and the OpenEXR bindings.
"""
import argparse
import json
import os
import sys

import numpy as np

from exit_figures import psnr, read_exr, run


def sizes(text):
    out = []
    for s in text.split(","):
        mult = {"K": 1000, "M": 1000_000}.get(s[-1].upper(), 1)
        out.append(int(float(s[:-1] if mult > 1 else s) * mult))
    return out


def layout(data, om):
    """One channel's 4-D array in the dataset's order or offset-major."""
    return np.ascontiguousarray(np.transpose(data, (2, 3, 0, 1)) if om else data)


def sz3(data, bound, om):
    """SZ3 per channel: (bytes, the decoded array in the dataset's order)."""
    import pysz

    out = np.empty_like(data)
    total = 0
    for c in range(data.shape[-1]):
        x = layout(data[..., c], om)
        cfg = pysz.szConfig(x.shape)
        cfg.errorBoundMode = pysz.szErrorBoundMode.ABS
        cfg.absErrorBound = bound
        comp, _ = pysz.sz.compress(x, cfg)
        y, _ = pysz.sz.decompress(comp, np.float32, x.shape)
        out[..., c] = np.transpose(y, (2, 3, 0, 1)) if om else y
        total += comp.nbytes
    return total, out


def sz3_within(data, limit, om):
    """SZ3's file of at most `limit` bytes at the tightest bound found
    (bisection in log scale), or None where even the loosest is larger."""
    peak = float(np.abs(data).max())
    lo, hi = peak * 1e-7, peak
    best = None
    for _ in range(22):
        mid = float(np.sqrt(lo * hi))
        size, y = sz3(data, mid, om)
        if size <= limit:
            if best is None or mid < best[2]:
                best = (size, y, mid)
            hi = mid
        else:
            lo = mid
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--datasets", default="chessboard4,chessboard8,marble,veined-marble")
    ap.add_argument("--bytes", default="10K,20K,40K,80K,160K,320K")
    ap.add_argument("--sssfactor", default="target/release/sssfactor")
    a = ap.parse_args()
    binary = os.path.abspath(a.sssfactor)
    os.makedirs(a.out, exist_ok=True)
    scene = os.path.join(a.out, "spot.toml")
    with open(scene, "w") as f:
        f.write(run(binary, "render", "--example"))
    results = {}
    for entry in a.datasets.split(","):
        given = entry.endswith(".npy")
        name = os.path.basename(entry)[:-4] if given else entry
        folder = os.path.join(a.out, name)
        os.makedirs(folder, exist_ok=True)
        npy = entry if given else os.path.join(folder, "data.npy")
        if not given:
            run(binary, "simulate", entry, "-o", npy, "--force")
        data = np.load(npy)

        def rendered(material, stem):
            exr = os.path.join(folder, stem + ".exr")
            run(binary, "render", scene, "--material", material, "-o", exr, "--force")
            return read_exr(exr)

        reference = rendered(npy, "data")
        rows = []
        for limit in sizes(a.bytes):
            sssf = os.path.join(folder, f"max-{limit}.sssf")
            s = json.loads(run(binary, "compress", npy, "-o", sssf, "--max-bytes", str(limit),
                               "--force", "--json"))
            ours = {
                "bytes": os.path.getsize(sssf),
                "rmse": s["rmse"],
                "method": s["method"],
                "T": s.get("T"), "P": s.get("P"), "S": s.get("exit_terms"),
                "corrected": s.get("correction") is not None,
                "spot_psnr": psnr(reference, rendered(sssf, f"max-{limit}")),
            }
            best = None
            for om in (False, True):
                found = sz3_within(data, limit, om)
                if found is None:
                    continue
                size, y, bound = found
                dec = os.path.join(folder, "sz3.npy")
                np.save(dec, y)
                row = {
                    "layout": "offset-major" if om else "axis order",
                    "bytes": size,
                    "bound": bound,
                    "rmse": float(np.sqrt(np.mean((y.astype(np.float64) - data) ** 2))),
                    "spot_psnr": psnr(reference, rendered(dec, "sz3")),
                }
                if best is None or row["spot_psnr"] > best["spot_psnr"]:
                    best = row
            rows.append({"limit": limit, "sssfactor": ours, "sz3": best})
            sz = f"{best['bytes']} B {best['spot_psnr']:.2f} dB ({best['layout']})" if best else "none"
            print(f"{name} {limit}: sssfactor {ours['bytes']} B {ours['spot_psnr']:.2f} dB, SZ3 {sz}",
                  flush=True)
        results[name] = rows
    with open(os.path.join(a.out, "max_bytes_renders.json"), "w") as f:
        json.dump(results, f, indent=1)
    with open(os.path.join(a.out, "max_bytes_renders.md"), "w") as f:
        for name, rows in results.items():
            f.write(f"### {name}\n\n| B | sssfactor file | bytes | RMSE | spot dB | SZ3 bytes "
                    "(layout) | SZ3 RMSE | SZ3 spot dB | sssfactor − SZ3 dB |\n"
                    "|---|---|---|---|---|---|---|---|---|\n")
            for r in rows:
                o, z = r["sssfactor"], r["sz3"]
                what = (f"{o['method']} T {o['T']} P {o['P']} S {o['S']}"
                        + (" + layer" if o["corrected"] else ""))
                zs = (f"{z['bytes']:,} ({z['layout']}) | {z['rmse']:.3e} | {z['spot_psnr']:.2f} | "
                      f"{o['spot_psnr'] - z['spot_psnr']:+.2f}") if z else "– | – | – | –"
                f.write(f"| {r['limit']:,} | {what} | {o['bytes']:,} | {o['rmse']:.3e} | "
                        f"{o['spot_psnr']:.2f} | {zs} |\n")
            f.write("\n")


if __name__ == "__main__":
    sys.exit(main())
