#!/usr/bin/env bash
# A/B timing of two sssfactor binaries on one dataset: runs them interleaved
# (A, B, A, B, ...) so that the shared machine's drift hits both alike,
# prints the median solver, fitting-pass and total seconds of each (from
# `compress --json`), their ratio, and whether the two outputs are
# byte-identical.
#
#   tools/ab_compress.sh OLD_BIN NEW_BIN DATA.npy [REPEATS] [-- compress options]
#
# Default options: -T 15 -P 4. Outputs go to a temporary folder.
set -euo pipefail
if [ $# -lt 3 ]; then
    sed -n 2,10p "$0"
    exit 2
fi
a=$1 b=$2 data=$3
shift 3
repeats=5
if [ $# -gt 0 ] && [ "$1" != "--" ]; then
    repeats=$1
    shift
fi
[ "${1:-}" = "--" ] && shift
opts=("$@")
[ ${#opts[@]} -eq 0 ] && opts=(-T 15 -P 4)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for i in $(seq "$repeats"); do
    for side in a b; do
        bin=$a
        [ $side = b ] && bin=$b
        "$bin" compress "$data" -o "$tmp/$side.sssf" "${opts[@]}" --force -q --json \
            > "$tmp/$side.$i.json"
    done
done
python3 - "$tmp" "$repeats" <<'EOF'
import json, statistics, sys
tmp, n = sys.argv[1], int(sys.argv[2])
med = {}
for side in "ab":
    runs = [json.load(open(f"{tmp}/{side}.{i}.json")) for i in range(1, n + 1)]
    med[side] = {k: statistics.median(r[k] for r in runs)
                 for k in ("solver_seconds", "fit_seconds", "seconds")}
    gb = runs[0]["original_bytes"] / 1e9
    m = med[side]
    print(f"{side}: solver {m['solver_seconds']:.3f} s, fitting pass {m['fit_seconds']:.3f} s, "
          f"total {m['seconds']:.3f} s ({gb / m['seconds']:.3f} GB/s of input), "
          f"rmse {runs[0]['rmse']:.9e}, medians of {n}")
for k in ("solver_seconds", "fit_seconds", "seconds"):
    print(f"b/a {k}: {med['b'][k] / med['a'][k]:.3f}")
EOF
if cmp -s "$tmp/a.sssf" "$tmp/b.sssf"; then
    echo "outputs: byte-identical"
else
    echo "outputs: differ"
fi
