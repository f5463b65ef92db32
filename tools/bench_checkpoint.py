#!/usr/bin/env python3
"""Issue 5's benchmark: what checkpointing costs, against --no-checkpoint in the
same run (warm page cache, runs interleaved, medians of --repeats).

Usage: tools/bench_checkpoint.py [--dir DIR] [--repeats 5]

Cases:
  * gram (the default solver) on the 1.18 GB benchmark dataset (320x320 lights,
    31x31 window, RGB), T = 15, P = 4: --no-checkpoint, the default interval
    (30 s), --checkpoint-every 1, and --checkpoint-every 0 (after every 8 MiB
    block: the worst case, about 290 checkpoints);
  * gram on the 4.04 GB dataset (592x592, 31x31): none, default, every 1 s
    (the fitting pass's state, written at each checkpoint, grows with N);
  * rank1 (many passes, the largest state: F in f64) on a 128x128, 21x21
    dataset, --max-iterations 40: --no-checkpoint, default, every 1 s.
For each: median wall seconds, overhead against --no-checkpoint, checkpoints
written, seconds spent writing them (as the program reports) and the cost of
one. The files are compared: every variant must write identical bytes.
Prints JSON and a Markdown table for docs/benchmarks.md.
"""
import argparse, hashlib, json, statistics, subprocess, sys, time

from benchlib import BIN, build, dataset, warm

def run(cmd):
    t = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}")
    return time.perf_counter() - t, json.loads(p.stdout)

def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()

def case(name, data, extra, variants, repeats, out):
    warm(data)
    times = {v: [] for v, _ in variants}
    info, digests = {}, {}
    for _ in range(repeats):
        for v, flags in variants:
            cmd = [BIN, "compress", data, "-o", out, "--force", "--json", "-q"] + extra + flags
            secs, j = run(cmd)
            times[v].append(secs)
            info[v] = j
            digests[v] = digest(out)
    base = statistics.median(times["none"])
    rows = []
    for v, _ in variants:
        med = statistics.median(times[v])
        j = info[v]
        n = j.get("checkpoints_written", 0)
        rows.append({"case": name, "variant": v, "median_seconds": med, "all": times[v],
                     "overhead": med / base - 1, "checkpoints": n,
                     "checkpoint_seconds": j.get("checkpoint_seconds", 0.0),
                     "seconds_per_checkpoint": j.get("checkpoint_seconds", 0.0) / n if n else None,
                     "passes": j["passes"], "solver": j["solver"]})
    if len(set(digests.values())) != 1:
        sys.exit(f"{name}: variants wrote different files: {digests}")
    return rows

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="/tmp/sssfactor-bench")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    build()
    out = f"{a.dir}/checkpoint.sssf"
    rows = []
    big = dataset(a.dir, 320, 31)
    rows += case("gram, 1.18 GB", big, ["-T", "15", "-P", "4"],
                 [("none", ["--no-checkpoint"]), ("default (30 s)", []),
                  ("every 1 s", ["--checkpoint-every", "1"]),
                  ("every block", ["--checkpoint-every", "0"])], a.repeats, out)
    huge = dataset(a.dir, 592, 31)
    rows += case("gram, 4.04 GB", huge, ["-T", "15", "-P", "4"],
                 [("none", ["--no-checkpoint"]), ("default (30 s)", []),
                  ("every 1 s", ["--checkpoint-every", "1"])], max(1, a.repeats - 2), out)
    small = dataset(a.dir, 128, 21)
    rows += case("rank1, 87 MB", small,
                 ["-T", "15", "-P", "4", "--solver", "rank1", "--max-iterations", "40"],
                 [("none", ["--no-checkpoint"]), ("default (30 s)", []),
                  ("every 1 s", ["--checkpoint-every", "1"])], a.repeats, out)
    print(json.dumps(rows, indent=1))
    print("\n| case | checkpoints | median s | overhead | checkpoints written | s per checkpoint |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        per = f"{r['seconds_per_checkpoint']:.4f}" if r["seconds_per_checkpoint"] else "–"
        print(f"| {r['case']} | {r['variant']} | {r['median_seconds']:.2f} | "
              f"{100 * r['overhead']:+.1f}% | {r['checkpoints']} | {per} |")

if __name__ == "__main__":
    main()
