"""A version-2 section's integer codes from its stored residuals
(docs/format.md, "Codes and residuals"), vectorized with numpy.

Arithmetic is on int64 and wraps as the Rust reader's does, so a forged
file's codes are the Rust reader's too and both refuse the same ones.
`none`, `left` and `lorenzo` are prefix sums; `med` (the median edge
detector) is not linear, so it is decoded along anti-diagonals: every cell
of diagonal i + j = k depends only on diagonals k - 1 and k - 2, so one
numpy step decodes a whole diagonal, rows + cols - 1 steps in all (a grid
of one row or one column is a prefix sum: the median is then the one
neighbour there is).
"""

import numpy as np

from .errors import FormatError

PREDICTORS = ("none", "left", "lorenzo", "med")


def unzigzag(z):
    """Signed values of zigzag-coded unsigned residuals (any width), as
    int64, wrapping like the Rust reader's: z >> 1 for even z, its
    complement for odd."""
    v = (z >> z.dtype.type(1)).astype(np.int64)
    np.invert(v, out=v, where=(z & z.dtype.type(1)).astype(bool))
    return v


def decode(path, name, residuals, predictor, rows, cols, elems):
    """The codes (int64, flat, code order) of a grid of rows x cols cells
    of elems codes each."""
    if predictor >= len(PREDICTORS):
        raise FormatError(path, f"section '{name}' has unknown predictor {predictor}")
    kind = PREDICTORS[predictor]
    r = unzigzag(residuals).reshape(rows, cols, elems)
    if kind == "med" and rows > 1 and cols > 1:
        return _med(r.reshape(rows * cols, elems), rows, cols, elems).reshape(-1)
    if kind == "none":
        q = r
    elif kind == "left":  # a, or b in the first column
        q = np.cumsum(r, axis=1)
        q += np.cumsum(r[:, :1, :], axis=0) - r[:, :1, :]
    elif kind == "lorenzo":  # a + b - c: the residuals are a 2-D difference
        q = np.cumsum(np.cumsum(r, axis=0), axis=1)
    else:  # med of one row or one column: the one neighbour there is
        q = np.cumsum(r, axis=1 if rows == 1 else 0)
    return q.reshape(-1)


def _med(r, rows, cols, elems):
    """The median edge detector's codes from the cells' residuals r
    (rows * cols x elems, int64), in place, one anti-diagonal per step.

    Decoded codes are also kept diagonal by diagonal, each diagonal with a
    zero slot before and after it: cell (i, j) of diagonal k = i + j at
    base[k] + 1 + i - first[k]. Its neighbours a = (i, j-1) and b =
    (i-1, j) are then on diagonal k-1 and c = (i-1, j-1) on k-2, each one
    contiguous run of slots whose ends fall on the zero slots exactly where
    the grid has no such neighbour (two empty diagonals come first). Cell
    (i, k-i) is cell i * (cols - 1) + k of the grid, so each diagonal's
    residuals are read, and its codes written, as one strided slice of
    whole cells. The median is a + b - c clamped between a and b."""
    count = rows + cols - 1
    k = np.arange(count)
    first = np.maximum(0, k - cols + 1)
    length = np.minimum(k, rows - 1) - first + 1
    first = np.concatenate(([0, 0], first)).tolist()
    length = np.concatenate(([0, 0], length))
    base = np.concatenate(([0], np.cumsum(length + 2)[:-1])).tolist()
    q = np.zeros((base[-1] + int(length[-1]) + 2, elems), np.int64)
    length = length.tolist()
    # a cell's codes as one element, so a diagonal is a 1-D strided slice
    cells_of = r.view(np.dtype((np.void, 8 * elems))).reshape(-1)
    step = cols - 1
    for k in range(2, count + 2):
        n, at = length[k], base[k] + 1
        cells = slice(first[k] * step + k - 2, (first[k] + n - 1) * step + k - 1, step)
        pa = base[k - 1] + 1 + first[k] - first[k - 1]
        pc = base[k - 2] + first[k] - first[k - 2]
        a, b, c = q[pa : pa + n], q[pa - 1 : pa - 1 + n], q[pc : pc + n]
        here = q[at : at + n]
        np.add(a, b, out=here)
        here -= c
        np.clip(here, np.minimum(a, b), np.maximum(a, b), out=here)
        here += cells_of[cells].copy().view(np.int64).reshape(n, elems)
        cells_of[cells] = here.view(cells_of.dtype).reshape(-1)
    return r.reshape(rows, cols, elems)
