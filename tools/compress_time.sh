#!/usr/bin/env bash
# Compress time of quantized files against f32 ones and against an older
# binary: for each (T, P), runs OLD (its default, f32 before format 2),
# NEW --quantize off and NEW --quantize auto interleaved, REPEATS times,
# recording wall and CPU (user + system) seconds of each run, then prints
# the medians and their ratios. CPU time is the steadier figure on a shared
# machine; both are printed.
#
#   tools/compress_time.sh OLD_BIN NEW_BIN DATA.npy [REPEATS] [T,P ...] > runs.txt
#   python3 tools/compress_time_medians.py runs.txt
#
# Default configurations: 1,1 2,2 4,2 8,3 15,4; default REPEATS 3.
set -euo pipefail
if [ $# -lt 3 ]; then
    sed -n 2,12p "$0"
    exit 2
fi
old=$1 new=$2 data=$3
shift 3
repeats=${1:-3}
[ $# -gt 0 ] && shift
configs=("$@")
[ ${#configs[@]} -eq 0 ] && configs=(1,1 2,2 4,2 8,3 15,4)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for tp in "${configs[@]}"; do
    t=${tp%,*} p=${tp#*,}
    for _ in $(seq "$repeats"); do
        for v in old off auto; do
            if [ $v = old ]; then
                cmd=("$old" compress "$data" -o "$tmp/$v.sssf" -T "$t" -P "$p")
            else
                cmd=("$new" compress "$data" -o "$tmp/$v.sssf" -T "$t" -P "$p" --quantize $v)
            fi
            /usr/bin/time -f "%e %U %S" -o "$tmp/time" "${cmd[@]}" -q --force > /dev/null
            echo "T${t}P${p} $v $(cat "$tmp/time")"
        done
    done
done
