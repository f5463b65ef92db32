#!/usr/bin/env python3
"""An independent decoder of `.sssf` files: the Python package in python/
(written from docs/format.md alone), as a command.

    python3 tools/sssf_decode.py MODEL.sssf OUT.npy

Reads the container (checking the magic, versions, every checksum, every
offset and length, as the document orders), then evaluates the model of
any method (tucker, peers, nmf) for every row into a float32 array of shape
(H, W, KH, KW, C), saved with numpy. It follows the document's evaluation
order, so its output equals `sssfactor decode`'s bit for bit; tests/format.rs
checks that. Needs numpy, zstandard and xxhash (PyPI); imports the
package from the repository's python/ (installed or not).
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python"))

import numpy as np  # noqa: E402

import sssfactor  # noqa: E402


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    try:
        rd = sssfactor.open(sys.argv[1]).decode()
    except sssfactor.FormatError as e:  # it names the file
        sys.exit(f"error: {e}")
    np.save(sys.argv[2], rd)


if __name__ == "__main__":
    main()
