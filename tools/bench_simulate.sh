#!/usr/bin/env bash
# Issue 3's benchmark: simulated entries per second for a 4.04 GB dataset
# (592 x 592 lights, 31 x 31 window, RGB), per preset, with peak RSS.
# Usage: tools/bench_simulate.sh [DIR]   (needs 4 GB free in DIR, default /tmp)
set -euo pipefail
dir=${1:-/tmp}
cd "$(dirname "$0")/.."
cargo build --release --quiet
for preset in homogeneous veined-marble; do
  /usr/bin/time -f "$preset: %e s wall, %M KB peak RSS" \
    target/release/sssfactor simulate "$preset" -o "$dir/bench-sim.npy" \
    --grid 592 --kernel 31 --force --json -q |
    python3 -c 'import json,sys; j=json.load(sys.stdin); print(json.dumps({k: j[k] for k in ("scene","shape","entries","seconds","entries_per_second","effects_applied","effect_seconds")}))'
  rm -f "$dir/bench-sim.npy"
done
