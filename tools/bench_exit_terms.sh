#!/usr/bin/env bash
# Compress time with exit terms against the paper's model (issue 19), and
# eval/decode of the S = 16 file, rounds interleaved; prints "label wall
# user sys" seconds per run (GNU time). Medians go in docs/benchmarks.md.
#
#   cargo build --release
#   target/release/sssfactor generate -o g448.npy --grid 448 --kernel 21 --layout veins
#   bash tools/bench_exit_terms.sh g448.npy [OLD_BINARY] [ROUNDS]
#
# With OLD_BINARY (a build of another commit) its S = 16 compress, eval and
# decode run in the same rounds, and its files are compared with cmp.
set -euo pipefail
if [ $# -lt 1 ]; then
    sed -n 2,11p "$0"
    exit 2
fi
data=$1
old=${2:-}
rounds=${3:-3}
new="$(dirname "$0")/../target/release/sssfactor"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
t() { local label=$1; shift; /usr/bin/time -f "$label %e %U %S" "$@" 2>&1 >/dev/null | tail -1; }
for _ in $(seq "$rounds"); do
  for s in 0 8 16 32; do
    t "S=$s" "$new" compress "$data" -o "$out/s$s.sssf" -T 15 -P 4 --exit-terms "$s" --force
  done
  t eval-new "$new" eval "$out/s16.sssf" --against "$data"
  t decode-new "$new" decode "$out/s16.sssf" -o "$out/d.npy" --force
  if [ -n "$old" ]; then
    t old-S=16 "$old" compress "$data" -o "$out/o16.sssf" -T 15 -P 4 --exit-terms 16 --force
    t eval-old "$old" eval "$out/s16.sssf" --against "$data"
    t decode-old "$old" decode "$out/s16.sssf" -o "$out/d2.npy" --force
    cmp "$out/s16.sssf" "$out/o16.sssf" && echo "the two binaries' S = 16 files: identical"
    cmp "$out/d.npy" "$out/d2.npy" && echo "their decodes: identical"
  fi
done
