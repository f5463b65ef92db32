"""A model's values: Rd of any rows, evaluated in docs/format.md's order
of operations (f64 sums in the stated order, starting from 0, one
rounding to f32), so that every value equals `sssfactor decode`'s bit for
bit. Rows are taken as an index array or, faster, a slice."""

import numpy as np

# the aligned-index table of every shift (int32) is kept where it is this
# small: 4 MiB, within the package's fixed work allowance
_TABLE_CELLS = 1 << 20


class Tucker:
    """Evaluates a tucker model's rows (docs/format.md, "Evaluating the
    model")."""

    def __init__(self, header, s):
        H, W, KH, KW, C = header["shape"]
        self.shape = (H, W, KH, KW, C)
        self.T, self.P, self.S = header["T"], header["P"], header.get("exit_terms", 0)
        self.s = s
        K = KH * KW
        self.h = s["h"].reshape(self.T, K).astype(np.float64)
        dy, dx = np.divmod(np.arange(K), KW)
        self.dy, self.dx = dy, dx
        self.linear = header["shift"] == "linear"
        self.table = None
        if K * K <= _TABLE_CELLS:  # the aligned index of every offset, per shift
            sy, sx = np.divmod(np.arange(K)[:, None], KW)
            self.table = self._align(sy, sx).astype(np.int32)

    def _align(self, sy, sx):
        """1. The aligned index of every offset (window order) for shifts
        (sy, sx) (column vectors)."""
        KH, KW = self.shape[2:4]
        if self.linear:
            return (self.dy * KW + self.dx - (sy * KW + sx)) % (KH * KW)
        return ((self.dy - sy) % KH) * KW + (self.dx - sx) % KW

    def rows(self, rows, out):
        """Writes Rd of `rows` into out, float32 (n, K, C)."""
        H, W, KH, KW, C = self.shape
        T, P, s = self.T, self.P, self.s
        N, K = H * W, KH * KW
        n = out.shape[0]
        m = s["row_max"][rows].astype(np.float64)
        shift = s["row_shift"].reshape(N, 2)[rows].astype(np.int64)
        if self.table is not None:
            a = self.table[shift[:, 0] * KW + shift[:, 1]]
        else:
            a = self._align(shift[:, :1], shift[:, 1:])
        # 2. x = sum_j (g_j f_rj) h_ja in f64, j in order, zero terms skipped
        f = s["f"].reshape(N, T)[rows].astype(np.float64)
        g = s["g"]
        x = np.zeros((n, K))
        term = np.empty((n, K))
        for j in range(T):
            coef = g[j] * f[:, j]
            np.multiply(coef[:, None], self.h[j][a], out=term)
            np.add(x, term, out=x, where=(coef != 0.0)[:, None])
        del a, f
        # 3. Chebyshev on [0, 1]; Rd_c = sum_p phi_p (beta_cp m) in f64
        beta = s["beta"].reshape(N, C, P + 1)[rows].astype(np.float64)
        bm = beta * m[:, None, None]
        acc = np.zeros((C, n, K))
        t = 2.0 * x - 1.0
        prev2, phi = None, np.ones_like(x)
        for p in range(P + 1):
            if p == 1:
                prev2, phi = phi, t
            elif p > 1:
                nxt = 2.0 * t * phi
                nxt -= prev2
                prev2, phi = phi, nxt
            for c in range(C):
                np.multiply(phi, bm[:, c, p][:, None], out=term)
                acc[c] += term
        acc[:, m == 0.0] = 0.0
        out[...] = acc.transpose(1, 2, 0)
        if self.S:
            self._exit_terms(rows, out)

    def _exit_terms(self, rows, out):
        """4. value = f32(value + sum_s u_s(xi + d) v_s(d, c)), the sum in
        f64 over s in order, where xi + d is on the grid."""
        H, W, KH, KW, C = self.shape
        N, K, S = H * W, KH * KW, self.S
        if isinstance(rows, slice):
            rows = np.arange(rows.start, rows.stop)
        u = self.s["exit_u"].reshape(N, S)
        v = self.s["exit_v"].reshape(S, K, C).astype(np.float64)
        iy, ix = np.divmod(rows, W)
        oy = iy[:, None] + self.dy[None, :] - KH // 2
        ox = ix[:, None] + self.dx[None, :] - KW // 2
        on = (oy >= 0) & (oy < H) & (ox >= 0) & (ox < W)
        xo = np.where(on, oy * W + ox, 0)
        e = np.zeros((len(rows), K, C))
        for t in range(S):
            e += u[xo, t][:, :, None] * v[t][None, :, :]
        summed = (out.astype(np.float64) + e).astype(np.float32)
        np.copyto(out, summed, where=on[:, :, None])


class Nmf:
    """Evaluates a peers or nmf model's rows (docs/format.md, "Other
    methods")."""

    def __init__(self, header, s):
        H, W, KH, KW, C = header["shape"]
        self.shape = (H, W, KH, KW, C)
        self.K = header["T"]
        D = KH * KW
        self.s = s
        self.h = s["h"].reshape(C, self.K, D).astype(np.float64)
        self.scale = s["scale"].reshape(C, D).astype(np.float64)

    def rows(self, rows, out):
        """Writes Rd of `rows` into out, float32 (n, D, C)."""
        H, W, KH, KW, C = self.shape
        K, N, D = self.K, H * W, KH * KW
        w = self.s["w"].reshape(C, N, K)[:, rows].astype(np.float64)
        acc = np.zeros((C, out.shape[0], D))
        for k in range(K):
            acc += w[:, :, k : k + 1] * self.h[:, k : k + 1, :]
        acc *= self.scale[:, None, :]
        out[...] = acc.transpose(1, 2, 0)
