#!/usr/bin/env bash
# The tables and plots of docs/results.md: compare-methods on the
# chessboard4, chessboard8 and marble presets (their default sizes), and the
# peers loss weightings side by side at K = 8.
#
#   cargo build --release && bash tools/compare_presets.sh [OUT_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/sssfactor"
out=${1:-$root/docs/img/results}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"
for preset in chessboard4 chessboard8 marble; do
  "$bin" simulate "$preset" -o "$work/$preset.npy" -q
  "$bin" compare-methods "$work/$preset.npy" -o "$work/$preset" -q > /dev/null
  cp "$work/$preset/rmse_vs_bytes.png" "$out/$preset-rmse_vs_bytes.png"
  cp "$work/$preset/compare.json" "$out/$preset-compare.json"
  echo
  cat "$work/$preset/tables.md"
done
echo
echo "### peers loss weighting, K = 8 per channel"
echo
echo "| preset | weight | RMSE | bytes | HALS iterations |"
echo "|---|---|---|---|---|"
for preset in chessboard4 chessboard8 marble; do
  for w in none profile profile2; do
    "$bin" compress "$work/$preset.npy" -o "$work/w.sssf" --method peers --peers-weight "$w" \
      -T 8 --force -q --json |
      python3 -c "import json,sys; d=json.load(sys.stdin); print(f\"| $preset | $w | {d['rmse']:.3e} | {d['factored_bytes']} | {d['iterations']} |\")"
  done
done
