#!/usr/bin/env python3
"""Do two sssfactor binaries write the same things? Every command, fixed inputs.

    python3 tools/same_outputs.py OLD_BINARY NEW_BINARY [--keep DIR]

Runs the same command lines (every subcommand, every method and solver, the
target modes, capture folders, render/compare/albedo, sweeps, errors) with
each binary in its own scratch folder, then compares what each wrote:
files byte for byte, stdout and stderr as text, exit status exactly.

Timings are not reproducible, so the old binary runs every command twice,
and these are excused, nothing else:
- JSON (on stdout, or a .json/.md/.csv file): keys whose values differ
  between the old binary's two runs, and keys named for times (second,
  throughput, per_sec), are dropped; the rest is compared as parsed values;
- text: numbers are masked on lines that hold a time ("s", "seconds",
  "/s", "ms") and on every line of a text whose two old runs differ, as is
  the "seconds" mark of a front over times;
- plots whose file name holds "seconds" are listed as unchecked.
Prints one line per difference and exits 1 if there is any; exits 0 when
the new binary's outputs are the old one's.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

# Each entry: (name, argv after the binary). Paths are relative to the
# scratch folder, which is the working directory of every command.
HELP = ["", "compress", "convert", "decode", "eval", "inspect", "demo", "sweep", "compare-methods",
        "render", "compare", "albedo", "simulate", "generate"]

COMMANDS = [(f"help-{c or 'main'}", [c, "--help"] if c else ["--help"]) for c in HELP] + [
    ("simulate-list", ["simulate", "--list"]),
    ("simulate-print", ["simulate", "--print", "marble"]),
    ("simulate-npy", ["simulate", "chessboard4", "-o", "chess.npy", "--grid", "16", "--kernel", "9", "--json"]),
    ("simulate-veins", ["simulate", "veined-marble", "-o", "veins.npy", "--grid", "20", "--kernel", "11", "-q"]),
    ("simulate-capture", ["simulate", "chessboard4", "-o", "cap", "--grid", "8", "--kernel", "15", "--json"]),
    ("generate", ["generate", "-o", "gen.npy", "--grid", "12x10", "--kernel", "7", "--layout", "veins"]),
    ("generate-chess", ["generate", "-o", "gen8.npy", "--grid", "16", "--kernel", "5", "--layout", "chessboard8", "--channels", "2"]),
    ("convert", ["convert", "cap", "-o", "cap.npy", "--kernel", "7", "--json"]),
    ("convert-human", ["convert", "cap", "-o", "cap2.npy", "--kernel", "5x7"]),
    ("compress", ["compress", "chess.npy", "-o", "t.sssf", "--json"]),
    ("compress-human", ["compress", "chess.npy", "-o", "t-h.sssf", "-T", "6", "-P", "2"]),
    ("compress-gram", ["compress", "chess.npy", "-o", "gram.sssf", "--solver", "gram", "-T", "8", "--json"]),
    ("compress-krylov", ["compress", "veins.npy", "-o", "krylov.sssf", "--solver", "krylov", "-T", "8", "--json"]),
    ("compress-subspace", ["compress", "veins.npy", "-o", "sub.sssf", "--solver", "subspace", "-T", "5", "--json"]),
    ("compress-rank1", ["compress", "chess.npy", "-o", "r1.sssf", "--solver", "rank1", "-T", "3", "-P", "2", "--json"]),
    ("compress-linear", ["compress", "chess.npy", "-o", "lin.sssf", "--shift", "linear", "-T", "4", "--json"]),
    ("compress-peers", ["compress", "chess.npy", "-o", "peers.sssf", "--method", "peers", "-T", "3", "--json"]),
    ("compress-nmf", ["compress", "chess.npy", "-o", "nmf.sssf", "--method", "nmf", "-T", "3"]),
    ("compress-nmf-json", ["compress", "veins.npy", "-o", "nmf2.sssf", "--method", "nmf", "-T", "2", "--peers-weight", "profile", "--json"]),
    ("compress-target-rmse", ["compress", "chess.npy", "-o", "target.sssf", "--target-rmse", "2e-3", "-T", "8", "-P", "3", "--json"]),
    ("compress-target-psnr", ["compress", "veins.npy", "-o", "target-psnr.sssf", "--target-psnr", "40", "-T", "6", "-P", "2"]),
    ("compress-max-bytes", ["compress", "chess.npy", "-o", "maxb.sssf", "--max-bytes", "20K", "-T", "8", "-P", "3", "--json"]),
    ("compress-target-nmf", ["compress", "chess.npy", "-o", "target-nmf.sssf", "--method", "nmf", "--target-rmse", "5e-3", "-T", "4", "--json"]),
    ("compress-target-f32", ["compress", "chess.npy", "-o", "target-f32.sssf", "--target-rmse", "2e-3", "-T", "6", "-P", "2", "--quantize", "off", "--json"]),
    ("compress-target-exit", ["compress", "veins.npy", "-o", "target-exit.sssf", "--target-psnr", "46", "-T", "6", "-P", "2", "--json"]),
    ("compress-target-size", ["compress", "veins.npy", "-o", "target-size.sssf", "--max-bytes", "12K", "-T", "8", "-P", "2", "--report", "target-size.html"]),
    ("compress-target-noexit", ["compress", "veins.npy", "-o", "target-noexit.sssf", "--max-bytes", "12K", "-T", "8", "-P", "2", "--exit-terms", "0", "--json"]),
    ("err-target-noexit", ["compress", "veins.npy", "-o", "x.sssf", "--target-psnr", "46", "-T", "6", "-P", "2", "--exit-terms", "0"]),
    ("compress-capture", ["compress", "cap", "-o", "capf.sssf", "--kernel", "7", "-T", "4", "--json"]),
    ("compress-capture-keep", ["compress", "cap", "-o", "capk.sssf", "--kernel", "7", "-T", "4", "--keep-dataset", "capk.npy"]),
    ("compress-nonfinite", ["compress", "bad.npy", "-o", "nf.sssf", "-T", "2", "--nonfinite", "zero", "--json"]),
    ("compress-budget", ["compress", "veins.npy", "-o", "budget.sssf", "--mem-budget", "20M", "-T", "4", "--json"]),
    ("compress-threads", ["compress", "veins.npy", "-o", "thr.sssf", "--threads", "1", "-T", "4", "--solver", "gram"]),
    ("decode", ["decode", "t.sssf", "-o", "t-dec.npy", "--json"]),
    ("decode-peers", ["decode", "peers.sssf", "-o", "peers-dec.npy"]),
    ("eval", ["eval", "t.sssf", "--against", "chess.npy", "--json"]),
    ("eval-human", ["eval", "nmf.sssf", "--against", "chess.npy"]),
    ("inspect", ["inspect", "t.sssf", "--json"]),
    ("inspect-human", ["inspect", "gram.sssf"]),
    ("inspect-nmf", ["inspect", "peers.sssf"]),
    ("inspect-nmf-json", ["inspect", "nmf.sssf", "--json"]),
    ("albedo", ["albedo", "t.sssf", "-o", "albedo.exr", "--json"]),
    ("albedo-npy", ["albedo", "chess.npy", "-o", "albedo-data.exr"]),
    ("render-example", ["render", "--example"]),
    ("render-data", ["render", "spot.toml", "--material", "chess.npy", "-o", "ref.exr", "--png", "ref.png", "--irradiance", "irr.exr", "--json"]),
    ("render-model", ["render", "spot.toml", "--material", "t.sssf", "-o", "test.exr", "--png", "test.png", "--white", "0.05"]),
    ("render-nmf", ["render", "spot.toml", "--material", "nmf.sssf", "-o", "nmf.exr", "--json"]),
    ("compare", ["compare", "ref.exr", "test.exr", "--diff", "diff.png", "--json"]),
    ("compare-human", ["compare", "ref.exr", "nmf.exr", "--diff", "diff2.png", "--scale", "20"]),
    ("compare-fail", ["compare", "ref.exr", "nmf.exr", "--fail-above", "1e-12"]),
    ("sweep", ["sweep", "chess.npy", "-o", "sweep", "-T", "1,2,4,8", "-P", "0,1,3", "--json", "--keep-models"]),
    ("sweep-human", ["sweep", "veins.npy", "-o", "sweep2", "-T", "1,3", "-P", "1,2"]),
    ("compare-methods", ["compare-methods", "chess.npy", "-o", "cmp", "-T", "1,2,4", "-P", "1,2", "--ranks", "1,2", "--repeats", "1", "--json"]),
    ("demo", ["demo", "-o", "demo"]),
    # errors: status, message and that nothing is written
    ("err-missing", ["compress", "nothere.npy", "-o", "x.sssf"]),
    ("err-exists", ["compress", "chess.npy", "-o", "t.sssf"]),
    ("err-kernel", ["compress", "chess.npy", "-o", "x.sssf", "--kernel", "5"]),
    ("err-budget", ["compress", "chess.npy", "-o", "x.sssf", "--mem-budget", "12Q"]),
    ("err-tiny-budget", ["compress", "chess.npy", "-o", "x.sssf", "--mem-budget", "1K"]),
    ("err-grid", ["generate", "-o", "x.npy", "--grid", "3y4"]),
    ("err-layout", ["generate", "-o", "x.npy", "--layout", "stripes"]),
    ("err-nonfinite", ["compress", "bad.npy", "-o", "x.sssf"]),
    ("err-capture-as-data", ["eval", "t.sssf", "--against", "cap"]),
    ("err-not-sssf", ["inspect", "chess.npy"]),
    ("err-target-method", ["compress", "chess.npy", "-o", "x.sssf", "--method", "nmf", "--target-rmse", "1e-3"]),
    ("err-unreachable", ["compress", "chess.npy", "-o", "x.sssf", "--target-rmse", "1e-12", "-T", "2", "-P", "1"]),
    ("err-threads", ["--threads", "0", "inspect", "t.sssf"]),
    ("err-usage", ["compress", "chess.npy"]),
    ("err-scene", ["simulate", "nosuchpreset", "-o", "x.npy"]),
    ("err-resume-none", ["compress", "chess.npy", "-o", "fresh.sssf", "-T", "2", "--resume"]),
]


def write_bad_npy(path: Path):
    """A small float32 dataset (H, W, KH, KW, C) = (3, 3, 3, 3, 1) with one NaN."""
    import struct
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 3, 3, 3, 1), }"
    header += " " * (64 - 10 - len(header) - 1) + "\n"
    values = [1.0 / (1 + (i % 9)) for i in range(81)]
    values[40] = float("nan")
    with open(path, "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
        f.write(struct.pack("<81f", *values))


def run_all(binary: str, folder: Path):
    """Runs every command in `folder`; returns {name: (status, stdout, stderr)}."""
    folder.mkdir(parents=True)
    write_bad_npy(folder / "bad.npy")
    env = dict(os.environ, NO_COLOR="1")
    results = {}
    for name, args in COMMANDS:
        p = subprocess.run([binary, *args], cwd=folder, capture_output=True, text=True, env=env, timeout=600)
        results[name] = (p.returncode, p.stdout, p.stderr)
        if name == "render-example":
            (folder / "spot.toml").write_text(p.stdout)
    return results


def files_of(folder: Path):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def as_json(text):
    try:
        return json.loads(text)
    except (ValueError, TypeError):
        return None


def timing_keys(a, b, path=""):
    """Paths of the JSON values that differ between two runs of one binary."""
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        return set().union(*[timing_keys(a[k], b[k], f"{path}/{k}") for k in a]) if a else set()
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return set().union(*[timing_keys(x, y, f"{path}/[]") for x, y in zip(a, b)]) if a else set()
    return set() if a == b else {path}


def drop(value, keys, path=""):
    if isinstance(value, dict):
        return {k: drop(v, keys, f"{path}/{k}") for k, v in value.items() if f"{path}/{k}" not in keys}
    if isinstance(value, list):
        return [drop(v, keys, f"{path}/[]") for v in value]
    return value


NUMBER = re.compile(r"\d+(\.\d+)?(e[-+]?\d+)?")
# a line holding a time (or a rate) has its numbers masked
TIMING_TEXT = re.compile(r"\d s\b|\ds\b|seconds|/s\b|\bms\b|µs")
# JSON keys that are times or depend on them, whatever the two runs did
TIMING_KEY = re.compile(r"second|throughput|per_sec|gb_s|mb_s")


# an HTML page's embedded plot of times (its file twin is unchecked too)
TIME_PLOT = re.compile(r'data:image/png;base64,[A-Za-z0-9+/=]*(?=" alt="[^"]*seconds)')


def masked(text):
    """Numbers masked, embedded plots of times dropped, and the 'seconds'
    mark of a front over times."""
    text = TIME_PLOT.sub("data:image/png;base64,", text)
    return NUMBER.sub("#", re.sub(r"(,\s*)?\bseconds\b", "", text))


def named_timing_keys(value, path=""):
    if isinstance(value, dict):
        found = {f"{path}/{k}" for k in value if TIMING_KEY.search(k)}
        return found.union(*[named_timing_keys(v, f"{path}/{k}") for k, v in value.items()])
    if isinstance(value, list):
        return set().union(*[named_timing_keys(v, f"{path}/[]") for v in value])
    return set()


def compare_text(label, old1, old2, new):
    """JSON equal outside its timing keys; text equal line by line, with the
    numbers masked on lines that hold a time, and on every line of a text
    whose two old runs differ (its numbers are checked through the JSON of
    the same command)."""
    if new == old1:
        return []
    j1, j2, jn = as_json(old1), as_json(old2), as_json(new)
    if j1 is not None and j2 is not None:
        keys = timing_keys(j1, j2) | named_timing_keys(j1)
        if jn is None or drop(j1, keys) != drop(jn, keys):
            return [f"{label}: JSON differs outside the timing keys {sorted(keys)}"]
        return []
    l1, ln = old1.splitlines(), new.splitlines()
    if len(l1) != len(ln):
        return [f"{label}: {len(ln)} lines, was {len(l1)}"]
    varies = old1 != old2
    out = []
    for i, (a, n) in enumerate(zip(l1, ln)):
        loose = varies or TIMING_TEXT.search(a) or TIMING_TEXT.search(n)
        if not (n == a or (loose and masked(n) == masked(a))):
            out.append(f"{label}: line {i + 1}: {n!r}, was {a!r}")
    return out


def main():
    args = sys.argv[1:]
    keep = None
    if "--keep" in args:
        i = args.index("--keep")
        keep = Path(args[i + 1])
        del args[i : i + 2]
    if len(args) != 2:
        sys.exit(__doc__)
    old, new = (str(Path(a).resolve()) for a in args)
    root = keep or Path(tempfile.mkdtemp(prefix="same-outputs-"))
    if root.exists():
        shutil.rmtree(root)
    runs = {}
    # both binaries under one name (help and reports print the program's name)
    for label, binary in [("old", old), ("new", new)]:
        (root / f"bin-{label}").mkdir(parents=True)
        shutil.copy2(binary, root / f"bin-{label}" / "sssfactor")
    old, new = (str(root / f"bin-{label}" / "sssfactor") for label in ("old", "new"))
    for label, binary in [("old1", old), ("old2", old), ("new", new)]:
        print(f"running {len(COMMANDS)} commands with {label}: {binary}", flush=True)
        runs[label] = (run_all(binary, root / label), files_of(root / label))
    (r1, f1), (r2, f2), (rn, fn) = runs["old1"], runs["old2"], runs["new"]
    problems, unchecked = [], []
    for name, _ in COMMANDS:
        s1, o1, e1 = r1[name]
        s2, o2, e2 = r2[name]
        sn, on, en = rn[name]
        if s1 != s2:
            unchecked.append(f"{name}: exit status varies between runs ({s1}, {s2})")
        elif sn != s1:
            problems.append(f"{name}: exit status {sn}, was {s1}")
        problems += compare_text(f"{name} stdout", o1, o2, on)
        problems += compare_text(f"{name} stderr", e1, e2, en)
    for path in sorted(set(f1) | set(fn)):
        if path not in fn:
            problems.append(f"{path}: not written")
        elif path not in f1:
            problems.append(f"{path}: new file")
        elif f1[path] != fn[path]:
            if "seconds" in path and not path.endswith(".json"):
                unchecked.append(f"{path}: a plot of times")
            elif path in f2 and (f1[path] != f2[path] or path.endswith((".json", ".md", ".csv"))):
                text = [f1[path], f2[path], fn[path]]
                try:
                    problems += compare_text(path, *(t.decode() for t in text))
                except UnicodeDecodeError:
                    unchecked.append(f"{path}: binary, varies between runs")
            else:
                problems.append(f"{path}: bytes differ")
    checked = len(fn) - len([u for u in unchecked if "binary" in u or "plot" in u])
    print(f"{len(COMMANDS)} commands, {len(fn)} files ({checked} compared exactly or with timings masked)")
    for u in unchecked:
        print(f"unchecked: {u}")
    for p in problems:
        print(f"DIFFERENT: {p}")
    if not keep:
        shutil.rmtree(root)
    print("same outputs" if not problems else f"{len(problems)} differences")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
