#!/usr/bin/env python3
"""The code's shape, as docs/architecture.md promises it.

    python3 tools/code_shape.py

Checks that no Rust source file (lib/src, src, tests) is over 600 lines,
and that the binary (src/) is at most 20% of the Rust lines of lib/src and
src together. Prints the largest files and the share; exits 1 if either
promise is broken.
"""

import sys
from pathlib import Path

MAX_LINES = 600
MAX_BINARY_SHARE = 0.20


def lines(path):
    return len(path.read_text().splitlines())


def main():
    files = {p: lines(p) for root in ("lib/src", "src", "tests") for p in Path(root).rglob("*.rs")}
    broken = False
    for p, n in sorted(files.items(), key=lambda kv: -kv[1])[:5]:
        print(f"{n:6} {p}")
    for p, n in files.items():
        if n > MAX_LINES:
            print(f"{p}: {n} lines, over {MAX_LINES}")
            broken = True
    binary = sum(n for p, n in files.items() if p.parts[0] == "src")
    library = sum(n for p, n in files.items() if p.parts[0] == "lib")
    share = binary / max(binary + library, 1)
    print(f"src/ {binary} lines, lib/src {library}: the binary is {share:.1%} (at most {MAX_BINARY_SHARE:.0%})")
    broken |= share > MAX_BINARY_SHARE
    sys.exit(1 if broken else 0)


if __name__ == "__main__":
    main()
