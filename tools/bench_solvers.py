#!/usr/bin/env python3
"""Issue 11's benchmark: --solver auto against --solver rank1 end to end on one
generated dataset of at least 4 GB (T = 15, P = 4), beside `cat FILE > /dev/null`.

Usage: tools/bench_solvers.py [--dir DIR] [--grid 592] [--kernel 31] [--repeats 3]
                              [--mem-budget 1G] [--solvers gram,krylov] [--skip-rank1]

Measures, in one run:
  * cat FILE > /dev/null, cold (page cache dropped with posix_fadvise), twice
    in a row each time: "two sequential reads";
  * compress --solver auto, cold and warm (median of --repeats), with peak
    RssAnon (tools/peak_rss.py's method: /proc sampling every 20 ms);
  * compress --solver S, warm (median of --repeats), for each S of --solvers
    (the same budget), so the solvers auto chooses between are compared;
  * compress --solver rank1, warm, once (it makes hundreds of passes).
Prints JSON and a Markdown table for docs/benchmarks.md.
"""
import argparse, json, os, statistics, subprocess, sys, time

from benchlib import BIN, build, dataset, drop_cache, warm

def run_measured(cmd):
    """Runs cmd, returns (seconds, stdout JSON, peak RssAnon MiB)."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    peak = 0
    import threading
    def sample():
        nonlocal peak
        while p.poll() is None:
            try:
                with open(f"/proc/{p.pid}/status") as f:
                    for line in f:
                        if line.startswith("RssAnon:"):
                            peak = max(peak, int(line.split()[1]))
            except OSError:
                pass
            time.sleep(0.02)
    th = threading.Thread(target=sample); th.start()
    out, _ = p.communicate(); th.join()
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}")
    return time.perf_counter() - t, json.loads(out), peak / 1024

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="/tmp/sssfactor-bench")
    ap.add_argument("--grid", type=int, default=592)
    ap.add_argument("--kernel", type=int, default=31)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mem-budget", default="1G")
    ap.add_argument("--solvers", default="gram,krylov")
    ap.add_argument("--skip-rank1", action="store_true")
    a = ap.parse_args()
    build()
    data = dataset(a.dir, a.grid, a.kernel)
    size = os.path.getsize(data)
    out = os.path.join(a.dir, "solvers.sssf")
    def compress(solver):
        return [BIN, "compress", data, "-o", out, "-T", "15", "-P", "4", "--solver", solver,
                "--mem-budget", a.mem_budget, "--force", "--json", "-q"]
    res = {"file_bytes": size, "grid": a.grid, "kernel": a.kernel, "mem_budget": a.mem_budget}
    cats = []
    for _ in range(a.repeats):
        drop_cache(data)
        t = time.perf_counter()
        for _ in range(2):
            drop_cache(data)
            warm(data)
        cats.append(time.perf_counter() - t)
    res["two_cold_cats_seconds"] = statistics.median(cats)
    for cache in ("cold", "warm"):
        runs = []
        for _ in range(a.repeats):
            drop_cache(data) if cache == "cold" else warm(data)
            runs.append(run_measured(compress("auto")))
        secs = statistics.median(r[0] for r in runs)
        j = runs[0][1]
        res[f"auto_{cache}"] = {"seconds": secs, "all": [r[0] for r in runs], "gb_s": size / secs / 1e9,
                                "passes": j["passes"], "solver": j["solver"], "rmse": j["rmse"],
                                "solver_seconds": j["solver_seconds"], "fit_seconds": j["fit_seconds"],
                                "peak_rss_anon_mib": max(r[2] for r in runs)}
    for solver in [x for x in a.solvers.split(",") if x]:
        runs = []
        for _ in range(a.repeats):
            warm(data)
            runs.append(run_measured(compress(solver)))
        j = runs[0][1]
        secs = statistics.median(r[0] for r in runs)
        res[f"{solver}_warm"] = {"seconds": secs, "all": [r[0] for r in runs], "gb_s": size / secs / 1e9,
                                 "passes": j["passes"], "solver": j["solver"], "rmse": j["rmse"],
                                 "solver_seconds": statistics.median(r[1]["solver_seconds"] for r in runs),
                                 "fit_seconds": statistics.median(r[1]["fit_seconds"] for r in runs),
                                 "peak_rss_anon_mib": max(r[2] for r in runs)}
    if not a.skip_rank1:
        warm(data)
        secs, j, peak = run_measured(compress("rank1"))
        res["rank1_warm"] = {"seconds": secs, "passes": j["passes"], "rmse": j["rmse"],
                             "gb_s": size / secs / 1e9, "peak_rss_anon_mib": peak,
                             "all_terms_converged": j["all_terms_converged"]}
    print(json.dumps(res, indent=2))
    aw, ac = res["auto_warm"], res["auto_cold"]
    print()
    print(f"| run | seconds | passes | GB/s | RMSE | peak RssAnon MiB |")
    print("|---|---|---|---|---|---|")
    print(f"| two cold `cat` | {res['two_cold_cats_seconds']:.1f} | 2 | {2 * size / res['two_cold_cats_seconds'] / 1e9:.2f} | | |")
    for name, r in (("auto, cold", ac), ("auto, warm", aw)):
        print(f"| {name} ({r['solver']}) | {r['seconds']:.1f} | {r['passes']} | {r['gb_s']:.2f} | {r['rmse']:.6e} | {r['peak_rss_anon_mib']:.0f} |")
    for solver in [x for x in a.solvers.split(",") if x]:
        r = res[f"{solver}_warm"]
        print(f"| --solver {solver}, warm | {r['seconds']:.1f} | {r['passes']} | {r['gb_s']:.2f} | {r['rmse']:.6e} | {r['peak_rss_anon_mib']:.0f} |")
    if "rank1_warm" in res:
        r = res["rank1_warm"]
        print(f"| rank1, warm | {r['seconds']:.1f} | {r['passes']} | {r['gb_s']:.3f} | {r['rmse']:.6e} | {r['peak_rss_anon_mib']:.0f} |")
        print(f"\nrank1 / auto (warm): {r['seconds'] / aw['seconds']:.1f}x; RMSE ratio {r['rmse'] / aw['rmse']:.4f}")
    print(f"auto cold / two cold cats: {ac['seconds'] / res['two_cold_cats_seconds']:.2f}")

if __name__ == "__main__":
    main()
