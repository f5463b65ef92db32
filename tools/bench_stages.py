"""Compress against SZ3 on one large dataset, stage by stage (issue 34).

Generates (once) the 720 MB benchmark dataset (256 x 256 lights, 31 x 31
window, RGB, veins layout), compresses it with the default options (T 15,
P 2, 8 exit terms) and with the paper's model (-P 4 --exit-terms 0), finds
for each file the SZ3 absolute error bound that gives the same RMSE
(bisection, per channel 4-D arrays, in the dataset's axis order and
offset-major), then times REPEATS interleaved rounds of the runs
(sssfactor default, sssfactor's paper model, SZ3 at each matched
bound) and prints medians, ratios, the per-stage breakdown from
`compress --json` (`stages`) in microseconds per row and GB/s, and the
machine's limits: two warm reads of the file (`cat`) and the solver's and
the colour fit's flops at the f64 GEMM rate numpy reaches here.

    python3 tools/bench_stages.py [--dir /tmp/bench] [--repeats 3] [--json out.json]

Needs numpy and pysz from PyPI and a release build (built here).
"""
import argparse, json, math, os, statistics, subprocess, sys, time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib

import numpy as np


def compress(npy, out, extra):
    start = time.perf_counter()
    run = subprocess.run([benchlib.BIN, "compress", npy, "-o", out, "--force", "--json", "-q"] + extra,
                         check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    return wall, json.loads(run.stdout)


def sz3(data, bound, offset_major):
    """(compress seconds, bytes, RMSE) of SZ3 at an absolute bound, per channel."""
    import pysz
    seconds, nbytes, sse = 0.0, 0, 0.0
    for c in range(data.shape[-1]):
        x = data[..., c]
        if offset_major:
            x = np.transpose(x, (2, 3, 0, 1))
        x = np.ascontiguousarray(x)
        cfg = pysz.szConfig(x.shape)
        cfg.errorBoundMode = pysz.szErrorBoundMode.ABS
        cfg.absErrorBound = bound
        start = time.perf_counter()
        comp, _ = pysz.sz.compress(x, cfg)
        seconds += time.perf_counter() - start
        nbytes += comp.nbytes
        y, _ = pysz.sz.decompress(comp, np.float32, x.shape)
        sse += float(((y.astype(np.float64) - x) ** 2).sum())
    return seconds, nbytes, math.sqrt(sse / data.size)


def matched_bound(data, rmse, offset_major):
    """The SZ3 bound whose RMSE is within 2% of `rmse` (log bisection)."""
    lo, hi = rmse * 0.5, rmse * 8.0
    best = None
    for _ in range(12):
        mid = math.sqrt(lo * hi)
        _, nbytes, got = sz3(data, mid, offset_major)
        best = (mid, nbytes, got)
        if abs(got / rmse - 1) < 0.02:
            break
        lo, hi = (mid, hi) if got < rmse else (lo, mid)
    return best


def gemm_rate():
    """f64 GFLOP/s numpy's matmul reaches here (median of 5, 2000^2)."""
    a = np.random.default_rng(1).standard_normal((2000, 2000))
    times = []
    for _ in range(5):
        start = time.perf_counter()
        a @ a
        times.append(time.perf_counter() - start)
    return 2 * 2000 ** 3 / statistics.median(times) / 1e9


def cat_seconds(path):
    times = []
    for _ in range(3):
        start = time.perf_counter()
        subprocess.run(["cat", path], stdout=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="/tmp/sssfactor-bench")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args()
    benchlib.build()
    npy = benchlib.dataset(args.dir, 256, 31)
    size = os.path.getsize(npy)
    benchlib.warm(npy)
    data = np.load(npy)
    out = os.path.join(args.dir, "bench.sssf")
    configs = {"default (T 15, P 2, S 8)": [],
               "paper's model (T 15, P 4, S 0)": ["-P", "4", "--exit-terms", "0"]}
    first = {name: compress(npy, out, extra)[1] for name, extra in configs.items()}
    bounds = {}
    for name, summary in first.items():
        for order in ["axis order", "offset-major"]:
            b, nbytes, got = matched_bound(data, summary["rmse"], order == "offset-major")
            bounds[(name, order)] = b
            print(f"SZ3 {order} for {name} (RMSE {summary['rmse']:.4e}): bound {b:.4g}, "
                  f"{nbytes} B, RMSE {got:.4e}", flush=True)
    runs = {}
    for _ in range(args.repeats):
        for name, extra in configs.items():
            wall, summary = compress(npy, out, extra)
            runs.setdefault(name, []).append((wall, summary))
            for order in ["axis order", "offset-major"]:
                t, _, _ = sz3(data, bounds[(name, order)], order == "offset-major")
                runs.setdefault(f"SZ3 {order} ({name})", []).append((t, None))
    med = {k: statistics.median(w for w, _ in v) for k, v in runs.items()}
    rows = data.shape[0] * data.shape[1]
    print(f"\n{size / 1e6:.0f} MB, {rows} rows, medians of {args.repeats} interleaved runs\n")
    print("| run | seconds | GB/s | against SZ3 (axis order) | against SZ3 (offset-major) |")
    print("|---|---|---|---|---|")
    for name in configs:
        a, o = med[f"SZ3 axis order ({name})"], med[f"SZ3 offset-major ({name})"]
        print(f"| sssfactor {name} | {med[name]:.2f} | {size / med[name] / 1e9:.2f} | "
              f"{med[name] / a:.2f}x ({a:.2f} s) | {med[name] / o:.2f}x ({o:.2f} s) |")
    print("\nStages (the median run's `stages`; thread-seconds for read and align):\n")
    print("| stage | " + " | ".join(configs) + " |")
    print("|---|" + "---|" * len(configs))
    medians = {}
    for name in configs:
        ordered = sorted(runs[name], key=lambda r: r[0])
        medians[name] = ordered[len(ordered) // 2][1]
    keys = ["read_thread_seconds", "align_thread_seconds", "stalled_seconds", "solve", "choose_steps",
            "fit", "exit_basis", "exit_projection", "exit_measure", "write"]
    for k in keys:
        cells = []
        for name in configs:
            v = medians[name]["stages"][k]
            cells.append("-" if v < 1e-3 else f"{v:.3f} s, {v / rows * 1e6:.1f} us/row, {size / v / 1e9:.2f} GB/s")
        print(f"| {k} | " + " | ".join(cells) + " |")
    print("| passes | " + " | ".join(str(medians[n]["passes"]) for n in configs) + " |")
    print("| of which the exit stage's | " + " | ".join(str(medians[n]["stages"].get("exit_passes", 0)) for n in configs) + " |")
    gemm = gemm_rate()
    cat = cat_seconds(npy)
    summary = medians[next(iter(configs))]
    k = 31 * 31
    l = summary["T"] + 10  # the block: T plus the default oversampling
    # krylov's terms share its products: each reports their number
    products = summary["terms"][0]["iterations"]
    solver_flops = products * 4 * rows * k * l
    print(f"\nLimits: two warm reads (cat) {2 * cat:.3f} s ({size / cat / 1e9:.1f} GB/s); "
          f"numpy f64 GEMM {gemm:.1f} GFLOP/s; the krylov solver's {products} products "
          f"({solver_flops / 1e9:.1f} GFLOP) at that rate {solver_flops / gemm / 1e9:.2f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"medians": med, "stages": {n: medians[n]["stages"] for n in configs},
                       "bounds": {f"{a} / {b}": v for (a, b), v in bounds.items()},
                       "cat_seconds": cat, "gemm_gflops": gemm}, f, indent=1)


if __name__ == "__main__":
    main()
