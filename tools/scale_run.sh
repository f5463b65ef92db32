#!/usr/bin/env bash
# Larger than RAM: synthesize a dataset bigger than this machine's memory,
# compress it under a 2 GiB budget, and report wall time, passes, peak memory
# and throughput (issue 11). Usage: tools/scale_run.sh [DIR] [GRID] [KERNEL]
# Defaults: /tmp/sssfactor-scale, 1664 (2.77 M rows), 31: a 32.0 GB file.
set -euo pipefail
dir=${1:-/tmp/sssfactor-scale}
grid=${2:-1664}
kernel=${3:-31}
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/sssfactor"
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
mkdir -p "$dir"
data="$dir/scale-$grid-$kernel.npy"
echo "machine: $(nproc) cores, $(free -g | awk '/Mem:/ {print $2}') GiB RAM"
if [ ! -f "$data" ]; then
  /usr/bin/time -f "generate: %e s" "$bin" generate -o "$data" --grid "$grid" --kernel "$kernel" --layout veins -q
fi
ls -l "$data"
python3 "$root/tools/peak_rss.py" "$bin" compress "$data" -o "$dir/scale.sssf" -T 15 -P 4 \
  --mem-budget 2G --force --json -q > "$dir/compress.json" 2> "$dir/peak.json"
cat "$dir/peak.json"
python3 - "$dir/compress.json" "$data" <<'PY'
import json, os, sys
j = json.load(open(sys.argv[1])); size = os.path.getsize(sys.argv[2])
print(json.dumps({k: j[k] for k in ("solver", "passes", "seconds", "solver_seconds", "fit_seconds",
                                     "bytes_read", "rmse", "compression_ratio", "factored_bytes")}, indent=1))
print(f"end-to-end: {size / j['seconds'] / 1e9:.3f} GB/s of input; {j['bytes_read'] / j['seconds'] / 1e9:.3f} GB/s read")
PY
