#!/usr/bin/env bash
# The screenshots of README.md and docs/cli.md: the reports of `demo` and of
# a `sweep` of veined-marble, opened in headless Chromium (Debian's
# `chromium`) as a person's browser opens them.
#
#   cargo build --release && bash tools/report_screenshot.sh [OUT_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/sssfactor"
out=${1:-$root/docs/img/report}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"
shot() { # PAGE PNG HEIGHT
  chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --no-first-run \
    --user-data-dir="$work/profile" --window-size="1280,$3" --screenshot="$2" \
    "file://$1" 2>/dev/null
}
# relative names, so the pages show the commands as a user types them
cd "$work"
"$bin" demo -o demo -q > /dev/null
shot "$work/demo/report.html" "$out/demo.png" 1500
"$bin" simulate veined-marble -o veined-marble.npy --grid 64 --kernel 15 -q
"$bin" sweep veined-marble.npy -T 1,2,4,8,15 -P 1,2,4 -o sweep -q > /dev/null
shot "$work/sweep/report.html" "$out/sweep.png" 3200
ls -l "$out"
