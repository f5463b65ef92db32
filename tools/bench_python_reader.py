"""The Python package's open and decode against `sssfactor decode` (issue 33).

Generates (once) a 2048 x 2048-light dataset (3 x 3 window, RGB, veins
layout), compresses it with `-T 2 -P 1` (a few KB of median-predicted
codes for 4 million rows), then times REPEATS interleaved rounds of
`sssfactor decode` (to a .npy in the page cache) and of a fresh python3
that opens the file and decodes it whole, checking the two decoded arrays
bit for bit; prints medians, their ratio and each side's peak memory (the
package's before it maps the command line's array to compare).

    python3 tools/bench_python_reader.py [--dir /tmp/bench] [--repeats 3]

Needs numpy, zstandard and xxhash and a release build (built here).
"""
import argparse, json, os, statistics, subprocess, sys, time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib

PROBE = """
import json, resource, sys, time
import numpy as np
import sssfactor
start = time.perf_counter()
m = sssfactor.open(sys.argv[1])
opened = time.perf_counter()
d = m.decode()
done = time.perf_counter()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # before the check maps the reference
same = bool(np.array_equal(np.load(sys.argv[2], mmap_mode="r").view(np.uint32), d.view(np.uint32)))
print(json.dumps({"open": opened - start, "decode": done - opened, "same": same, "peak": peak}))
"""


def timed(cmd, env=None):
    """(wall seconds, peak RSS bytes, stdout) of one child process."""
    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, env=env, text=True)
    out = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if status != 0:
        sys.exit(f"{cmd[0]} failed ({status})")
    return wall, usage.ru_maxrss * 1024, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="/tmp/bench")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    benchlib.build()
    data = benchlib.dataset(args.dir, 2048, 3)
    model = os.path.join(args.dir, "bench-2048-3-T2P1.sssf")
    decoded = os.path.join(args.dir, "bench-2048-3-T2P1.npy")
    subprocess.run([benchlib.BIN, "compress", data, "-o", model, "-T", "2", "-P", "1", "--force", "-q"], check=True)
    env = dict(os.environ, PYTHONPATH=os.path.join(benchlib.ROOT, "python"))
    cli, py, py_open, py_decode, peaks = [], [], [], [], {"cli": 0, "python": 0}
    for _ in range(args.repeats):
        wall, peak, _ = timed([benchlib.BIN, "decode", model, "-o", decoded, "--force", "-q"])
        cli.append(wall)
        peaks["cli"] = max(peaks["cli"], peak)
        wall, _, out = timed([sys.executable, "-c", PROBE, model, decoded], env)
        said = json.loads(out)
        peak = said["peak"]
        if not said["same"]:
            sys.exit("the package decoded other bits than sssfactor decode")
        py.append(wall)
        py_open.append(said["open"])
        py_decode.append(said["decode"])
        peaks["python"] = max(peaks["python"], peak)
    med = statistics.median
    print(f"model: {os.path.getsize(model)} bytes, 2048 x 2048 lights, 3 x 3 window, RGB, -T 2 -P 1")
    print(f"sssfactor decode:           {med(cli):.2f} s (median of {args.repeats}), peak {peaks['cli'] >> 20} MiB")
    print(f"python open + decode:       {med(py):.2f} s (open {med(py_open):.2f} s, decode {med(py_decode):.2f} s, "
          f"the rest importing numpy), peak {peaks['python'] >> 20} MiB")
    print(f"ratio python / command line: {med(py) / med(cli):.2f}")
    os.remove(decoded)


if __name__ == "__main__":
    main()
