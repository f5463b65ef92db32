"""A/B wall, user and system seconds of sssfactor binaries' `compress`,
interleaved, with an optional idle before each run.

    python3 tools/ab_rusage.py ROUNDS IDLE_SECONDS DATA.npy -- BIN_A BIN_B ... -- [compress options]

Prints, per binary, the medians of wall, user and system CPU seconds (the
child's rusage) and of the `stages` of `compress --json` (solve, fit,
exit_basis, exit_measure), and every run's wall time. IDLE_SECONDS before
each run lets the virtual machine hand freed memory back to its host, so
the run touches fresh memory as a first command after a pause does
(docs/benchmarks.md, "Fresh memory"); 0 runs them back to back. Outputs go
beside DATA.npy as ab_0.sssf, ab_1.sssf, ...
"""
import json, os, resource, statistics, subprocess, sys, time

STAGES = ["solve", "fit", "exit_basis", "exit_measure"]


def run(binary, data, out, opts):
    """(wall, user, sys, stages) of one compress."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([binary, "compress", data, "-o", out, "--force", "-q", "--json"] + opts,
                          capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    stages = json.loads(done.stdout).get("stages", {})
    return wall, after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime, stages


def main():
    args = sys.argv[1:]
    if len(args) < 5 or args.count("--") < 2:
        sys.exit(__doc__)
    rounds, idle, data = int(args[0]), float(args[1]), args[2]
    first = args.index("--")
    second = args.index("--", first + 1)
    binaries, opts = args[first + 1:second], args[second + 1:]
    where = os.path.dirname(os.path.abspath(data))
    runs = {b: [] for b in binaries}
    for _ in range(rounds):
        for i, b in enumerate(binaries):
            time.sleep(idle)
            runs[b].append(run(b, data, os.path.join(where, f"ab_{i}.sssf"), opts))
    for b, rs in runs.items():
        med = lambda f: statistics.median(f(r) for r in rs)
        stages = " ".join(f"{s} {med(lambda r: r[3].get(s, 0.0)):.2f}" for s in STAGES)
        print(f"{os.path.basename(b)}: wall {med(lambda r: r[0]):.2f} user {med(lambda r: r[1]):.2f} "
              f"sys {med(lambda r: r[2]):.2f} | {stages} | walls {[round(r[0], 2) for r in rs]}")


if __name__ == "__main__":
    main()
