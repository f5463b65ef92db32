#!/usr/bin/env bash
# The figures of docs/rendering.md: a chessboard and a veined marble, each
# rendered from its dataset (the reference), from a Tucker file and from
# Peers and NMF files of about the same size, under the example spot light,
# with the difference images and the numbers.
#
#   cargo build --release && bash tools/render_figures.sh [OUT_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/sssfactor"
out=${1:-$root/docs/img/rendering}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"
"$bin" render --example > "$work/spot.toml"
echo "| material | method | params | file bytes | data RMSE | render RMSE | render PSNR dB | max abs err | rows evaluated | render s |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for preset in chessboard8 veined-marble; do
  data="$work/$preset.npy"
  "$bin" simulate "$preset" -o "$data" --grid 128 --kernel 21 -q
  ref=$("$bin" render "$work/spot.toml" --material "$data" -o "$work/$preset-ref.exr" --json --force)
  white=$(echo "$ref" | python3 -c "import json,sys; print(json.load(sys.stdin)['peak'])")
  "$bin" render "$work/spot.toml" --material "$data" -o "$work/$preset-ref.exr" \
    --png "$out/$preset-reference.png" --white "$white" --force -q > /dev/null
  for spec in "tucker:-T 15 -P 4" "peers:-T 8" "nmf:-T 8"; do
    method=${spec%%:*}
    args=${spec#*:}
    model="$work/$preset-$method.sssf"
    # shellcheck disable=SC2086
    c=$("$bin" compress "$data" -o "$model" --method "$method" $args --json -q --no-checkpoint 2>/dev/null ||
        "$bin" compress "$data" -o "$model" --method "$method" $args --json -q)
    r=$("$bin" render "$work/spot.toml" --material "$model" -o "$work/$preset-$method.exr" \
      --png "$out/$preset-$method.png" --white "$white" --json --force)
    cmp=$("$bin" compare "$work/$preset-ref.exr" "$work/$preset-$method.exr" --json \
      --diff "$out/$preset-$method-diff_x5.png" --scale 5 --force)
    python3 - "$preset" "$method" "$args" "$c" "$r" "$cmp" <<'PY'
import json, sys
preset, method, args, c, r, cmp = sys.argv[1], sys.argv[2], sys.argv[3], *map(json.loads, sys.argv[4:])
print(f"| {preset} | {method} | {args} | {c['factored_bytes']} | {c['rmse']:.3e} | {cmp['rmse']:.3e} | "
      f"{cmp['psnr']:.2f} | {cmp['max_abs_err']:.3e} | {r['rows_evaluated']} of {r['rows_total']} | {r['seconds']:.3f} |")
PY
  done
done
