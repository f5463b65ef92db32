#!/usr/bin/env python3
"""Per-pass throughput of `sssfactor compress` on a generated dataset >= 1 GB,
beside `cat FILE > /dev/null` on the same file, warm and cold.

Usage: tools/bench_pass.py [--dir DIR] [--grid 320] [--kernel 31] [--repeats 3]

Runs (each `--repeats` times, medians reported), with the file in page cache
(warm) and after posix_fadvise(DONTNEED) dropped it (cold):
  * cat FILE > /dev/null;
  * sssfactor compress -T 1 with 1 and with 1 + N power iterations (2 and
    N + 2 passes: iterations plus the colour-fit pass). The difference over N
    is the time of one solver pass; the rest of the short run is the fit pass.
Prints a Markdown table for docs/benchmarks.md and the raw JSON.
"""
import argparse, json, os, statistics, subprocess, sys, time

from benchlib import BIN, build, dataset, drop_cache, warm

def timed(cmd, stdout=subprocess.PIPE):
    t = time.perf_counter()
    out = subprocess.run(cmd, check=True, stdout=stdout, text=True)
    return time.perf_counter() - t, out.stdout

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="/tmp/sssfactor-bench")
    ap.add_argument("--grid", type=int, default=320)
    ap.add_argument("--kernel", type=int, default=31)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=8)
    a = ap.parse_args()
    build()
    data = dataset(a.dir, a.grid, a.kernel)
    size = os.path.getsize(data)
    out = os.path.join(a.dir, "bench.sssf")
    def compress(iterations):
        return [BIN, "compress", data, "-o", out, "-T", "1", "-P", "4", "--max-iterations", str(iterations),
                "--tolerance", "1e-15", "--force", "--json", "-q"]
    lo, hi = 1, 1 + a.iterations
    results = {"file_bytes": size, "cpus": os.cpu_count(), "solver_passes_differenced": hi - lo}
    for cache in ("warm", "cold"):
        cats, short, long = [], [], []
        for _ in range(a.repeats):
            for runs, it in ((short, lo), (long, hi)):
                if cache == "cold":
                    drop_cache(data)
                else:
                    warm(data)
                secs, js = timed(compress(it))
                runs.append(secs)
            if cache == "cold":
                drop_cache(data)
            with open(os.devnull, "wb") as null:
                cats.append(timed(["cat", data], stdout=null)[0])
        cat = statistics.median(cats)
        t_lo, t_hi = statistics.median(short), statistics.median(long)
        per_pass = (t_hi - t_lo) / (hi - lo)
        results[cache] = {
            "cat_seconds": cat,
            "cat_gb_s": size / cat / 1e9,
            f"compress_{lo + 1}_passes_seconds": t_lo,
            f"compress_{hi + 1}_passes_seconds": t_hi,
            "solver_pass_seconds": per_pass,
            "solver_pass_gb_s": size / per_pass / 1e9,
            "fit_pass_seconds": t_lo - per_pass,
            "solver_pass_over_cat": per_pass / cat,
            "all": {"cat": cats, "short": short, "long": long},
        }
    print(json.dumps(results, indent=2))
    print()
    print("| cache | `cat` s (GB/s) | solver pass s (GB/s) | solver pass / cat | colour-fit pass s | "
          f"compress, {lo + 1} passes s | compress, {hi + 1} passes s |")
    print("|---|---|---|---|---|---|---|")
    for cache in ("warm", "cold"):
        r = results[cache]
        print(f"| {cache} | {r['cat_seconds']:.3f} ({r['cat_gb_s']:.2f}) | {r['solver_pass_seconds']:.3f} "
              f"({r['solver_pass_gb_s']:.2f}) | {r['solver_pass_over_cat']:.2f} | {r['fit_pass_seconds']:.2f} | "
              f"{r[f'compress_{lo + 1}_passes_seconds']:.2f} | {r[f'compress_{hi + 1}_passes_seconds']:.2f} |")

if __name__ == "__main__":
    main()
