"""Medians of tools/compress_time.sh's runs: per (T, P), the median wall and
CPU seconds of the old binary, of --quantize off and of --quantize auto,
and their ratios.

    python3 tools/compress_time_medians.py runs.txt
"""
import collections
import statistics
import sys


def main(path):
    runs = collections.defaultdict(list)
    for line in open(path):
        fields = line.split()
        if len(fields) != 5:
            continue
        config, variant, wall, user, system = fields
        runs[(config, variant)].append((float(wall), float(user) + float(system)))
    for config in sorted({c for c, _ in runs}):
        med = {}
        for v in ("old", "off", "auto"):
            times = runs[(config, v)]
            med[v] = (statistics.median(w for w, _ in times),
                      statistics.median(c for _, c in times))
        cells = " ".join(f"{v}: wall {w:.2f} cpu {c:.2f}" for v, (w, c) in med.items())
        print(f"{config} {cells} | auto/old wall {med['auto'][0] / med['old'][0]:.2f} "
              f"cpu {med['auto'][1] / med['old'][1]:.2f} | auto/off cpu "
              f"{med['auto'][1] / med['off'][1]:.2f} | off/old cpu {med['off'][1] / med['old'][1]:.2f}")


if __name__ == "__main__":
    main(sys.argv[1])
