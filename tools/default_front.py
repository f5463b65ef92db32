#!/usr/bin/env python3
"""Is compress's default on the size-error front?

For each preset (simulated at its default size) and each (T, P, S) given,
compresses the data, measures the file's spot render (`eval --render spot`),
then asks `compress --target-rmse` for the smallest file at that file's own
RMSE. A ratio (the target's bytes over the file's) of at least 0.95 says no
file the tool can build is 5% smaller and as accurate; the default must also
render veined-marble at 45 dB or more (issue 36).

Usage: tools/default_front.py [--bin target/release/sssfactor]
       [--presets veined-marble,chessboard4,marble] [--configs 15/2/8,15/4/0]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile


def run(bin_, *args):
    out = subprocess.run([bin_, *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(args)}: {out.stderr}")
    return out.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default="target/release/sssfactor")
    ap.add_argument("--presets", default="veined-marble,chessboard4,marble")
    ap.add_argument("--configs", default="15/2/8,15/4/0")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="default-front-")
    print("| preset | T, P, S | bytes | RMSE | spot dB | seconds | `--target-rmse` at its RMSE | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for preset in a.presets.split(","):
        data = os.path.join(tmp, f"{preset}.npy")
        run(a.bin, "simulate", preset, "-o", data, "-q")
        for config in a.configs.split(","):
            t, p, s = config.split("/")
            f = os.path.join(tmp, "f.sssf")
            j = json.loads(run(a.bin, "compress", data, "-o", f, "-T", t, "-P", p,
                               "--exit-terms", s, "--json", "-q", "--force"))
            e = json.loads(run(a.bin, "eval", f, "--against", data, "--render", "spot", "--json", "-q"))
            spot = e["renders"][0]["psnr"]
            g = os.path.join(tmp, "g.sssf")
            k = json.loads(run(a.bin, "compress", data, "-o", g, "--target-rmse", repr(j["rmse"]),
                               "--json", "-q", "--force"))
            ratio = k["factored_bytes"] / j["factored_bytes"]
            chose = f"T {k['T']}, P {k['P']}, S {k['exit_terms']} ({k['method']})"
            print(f"| {preset} | {t}, {p}, {s} | {j['factored_bytes']} | {j['rmse']:.3e} | {spot:.2f} | "
                  f"{j['seconds']:.2f} | {k['factored_bytes']} B: {chose} | {ratio:.3f} |", flush=True)
        os.remove(data)


if __name__ == "__main__":
    main()
