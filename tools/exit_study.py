"""Which extension of the paper's model keeps structure that is sharp at
the exit point? A numpy study (issue 19) of candidates fitted on top of
sssfactor's decoded T, P model, each judged by dataset RMSE and by the PSNR
of a spot render against the same render of the data.

    python3 tools/exit_study.py OUT [--presets veined-marble,chessboard4,...]
                                    [--tp 15,4 25,4] [--sssfactor BIN]

Writes OUT/exit_study.json and prints one table per dataset. Needs numpy and
the OpenEXR bindings (`pip install OpenEXR`) to read the renders.

Candidates (M is the decoded paper model in entry coordinates (xi, d), R =
data − M its residual, xo = xi + d):

  exit map      M(xi, d) e_c(xo): one least-squares gain per exit point and
                channel.
  entry x exit  M a_c(xi) e_c(xo), alternating least squares (5 sweeps).
  exit profile  M(xi, d) sum_k e_kc(xo) |d|^k, k < K: a gain per exit point
                that varies with distance.
  exit residual R seen from the exit point, R_c(xo, d) for every entry
                xo − d, as a matrix (exit points x offsets) per channel,
                truncated SVD of rank S.
  exit joint    the same with the channels side by side (exit points x
                (offsets, channels)): one u(xo) per term for all channels.
  entry residual the residual's truncated SVD in the paper's own coordinates
                (rows xi), for comparison.
  exit + entry  exit residual and entry residual alternating (3 sweeps).

Two renders, as `sssfactor eval` measures them: `spot` (`sssfactor render
--example`'s scene: the irradiance E(xi) comes from rendering a material
whose window is a unit impulse) and `uniform` (E = 1 everywhere). render(xo)
= sum_xi E(xi) Rd(xi, xo) is computed here (checked against sssfactor's own
render of the data).
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np


def read_exr(path):
    import OpenEXR

    with OpenEXR.File(path) as f:
        channels = f.channels()
        if "RGB" in channels:
            return channels["RGB"].pixels.astype(np.float64)
        return np.stack([channels[c].pixels for c in "RGB"], -1).astype(np.float64)


class Geometry:
    """Index arrays between entry coordinates (yi, xi, dy, dx) and exit
    coordinates (yo, xo, dy, dx), with the pairs whose other end is on the
    grid."""

    def __init__(self, shape):
        h, w, kh, kw, _ = shape
        self.shape = shape
        ry, rx = kh // 2, kw // 2
        a = np.arange(h)[:, None, None, None]
        b = np.arange(w)[None, :, None, None]
        dy = np.arange(kh)[None, None, :, None]
        dx = np.arange(kw)[None, None, None, :]
        # entry (a, b) -> exit (a + dy - ry, b + dx - rx)
        yo, xo = a + dy - ry, b + dx - rx
        valid = (yo >= 0) & (yo < h) & (xo >= 0) & (xo < w)
        self.entry_to_exit = np.broadcast_arrays(np.clip(yo, 0, h - 1), np.clip(xo, 0, w - 1), valid)
        # exit (a, b) <- entry (a - dy + ry, b - dx + rx)
        yi, xi = a - dy + ry, b - dx + rx
        valid = (yi >= 0) & (yi < h) & (xi >= 0) & (xi < w)
        self.exit_from = np.broadcast_arrays(
            np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1), dy, dx, valid
        )

    def exit_sum(self, values):
        """Sum over entries of values per exit point: (H, W, C)."""
        h, w, _, _, c = self.shape
        yo, xo, valid = self.entry_to_exit
        out = np.zeros((h, w, c))
        np.add.at(out, (yo.ravel(), xo.ravel()), (values * valid[..., None]).reshape(-1, c))
        return out

    def at_exit(self, per_exit):
        """A per-exit-point map (H, W, C) seen from every (entry, offset)."""
        yo, xo, valid = self.entry_to_exit
        return per_exit[yo, xo] * valid[..., None]

    def to_exit(self, a):
        yi, xi, dy, dx, valid = self.exit_from
        return a[yi, xi, dy, dx] * valid[..., None]

    def to_entry(self, a):
        yi, xi, dy, dx, valid = self.exit_from
        out = np.zeros(self.shape)
        out[yi[valid], xi[valid], dy[valid], dx[valid]] = a[valid]
        return out


def render(rd, irradiance, geo):
    return geo.exit_sum(rd * irradiance[:, :, None, None, :])


def psnr(ref, x):
    rmse = np.sqrt(np.mean((ref - x) ** 2))
    return float(20 * np.log10(ref.max() / rmse))


def truncated(a, rank, joint):
    """Rank-`rank` SVD truncation of a (H, W, KH, KW, C) array as a matrix
    of H·W rows: per channel, or with the channels side by side."""
    h, w, kh, kw, c = a.shape
    if joint:
        u, s, vt = np.linalg.svd(a.reshape(h * w, kh * kw * c), full_matrices=False)
        return ((u[:, :rank] * s[:rank]) @ vt[:rank]).reshape(a.shape)
    out = np.zeros_like(a)
    for ch in range(c):
        u, s, vt = np.linalg.svd(a[..., ch].reshape(h * w, kh * kw), full_matrices=False)
        out[..., ch] = ((u[:, :rank] * s[:rank]) @ vt[:rank]).reshape(h, w, kh, kw)
    return out


def safe_ratio(num, den):
    return np.where(den > 0, num / np.maximum(den, 1e-300), 1.0)


def candidates(data, model, geo):
    """(name, values, extra parameters) of each candidate."""
    h, w, kh, kw, c = data.shape
    n, k = h * w, kh * kw
    e = safe_ratio(geo.exit_sum(model * data), geo.exit_sum(model * model))
    yield "paper model", model, 0
    yield "exit map", model * geo.at_exit(e), n * c
    a = np.ones((h, w, c))
    for _ in range(5):
        base = model * geo.at_exit(e)
        a = safe_ratio((base * data).sum((2, 3)), (base * base).sum((2, 3)))
        base = model * a[:, :, None, None, :]
        e = safe_ratio(geo.exit_sum(base * data), geo.exit_sum(base * base))
    yield "entry x exit maps", model * a[:, :, None, None, :] * geo.at_exit(e), 2 * n * c
    yy, xx = np.meshgrid(np.arange(kh) - kh // 2, np.arange(kw) - kw // 2, indexing="ij")
    radius = np.hypot(yy, xx) / max(kh // 2, 1)
    for terms in (2, 4):
        g = [radius**p for p in range(terms)]
        lhs = np.zeros((h, w, c, terms, terms))
        rhs = np.zeros((h, w, c, terms))
        for p in range(terms):
            rhs[..., p] = geo.exit_sum(model * data * g[p][None, None, :, :, None])
            for q in range(terms):
                lhs[..., p, q] = geo.exit_sum(model * model * (g[p] * g[q])[None, None, :, :, None])
        lhs += np.eye(terms) * (1e-12 * np.trace(lhs, axis1=-2, axis2=-1)[..., None, None] + 1e-300)
        gains = np.linalg.solve(lhs, rhs[..., None])[..., 0]
        profile = sum(geo.at_exit(gains[..., p]) * g[p][None, None, :, :, None] for p in range(terms))
        yield f"exit profile K={terms}", model * profile, terms * n * c
    residual = data - model
    exit_residual = geo.to_exit(residual)
    for rank in (4, 8, 16, 32):
        fit = geo.to_entry(truncated(exit_residual, rank, joint=False))
        yield f"exit residual S={rank}", model + fit, rank * (n + k) * c
        fit = geo.to_entry(truncated(exit_residual, rank, joint=True))
        yield f"exit joint S={rank}", model + fit, rank * (n + k * c)
    for rank in (4, 8, 16):
        yield f"entry residual S={rank}", model + truncated(residual, rank, joint=False), rank * (n + k) * c
    for rank in (4, 8):
        exit_fit = geo.to_entry(truncated(exit_residual, rank, joint=True))
        entry_fit = np.zeros_like(data)
        for _ in range(3):
            entry_fit = truncated(data - model - exit_fit, rank, joint=True)
            exit_fit = geo.to_entry(truncated(geo.to_exit(data - model - entry_fit), rank, joint=True))
        yield f"exit + entry joint S={rank}+{rank}", model + entry_fit + exit_fit, 2 * rank * (n + k * c)


def run(cmd):
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def study(binary, preset, tps, out):
    folder = os.path.join(out, preset)
    os.makedirs(folder, exist_ok=True)
    data_path = os.path.join(folder, "data.npy")
    run([binary, "simulate", preset, "-o", data_path, "-q", "--force"])
    data = np.load(data_path).astype(np.float64)
    h, w, kh, kw, c = data.shape
    geo = Geometry(data.shape)
    scene = os.path.join(folder, "spot.toml")
    with open(scene, "w") as f:
        f.write(subprocess.run([binary, "render", "--example"], check=True, capture_output=True, text=True).stdout)
    impulse = np.zeros(data.shape, np.float32)
    impulse[:, :, kh // 2, kw // 2, :] = 1
    impulse_path = os.path.join(folder, "impulse.npy")
    np.save(impulse_path, impulse)
    run([binary, "render", scene, "--material", impulse_path, "-o", os.path.join(folder, "E.exr"), "-q", "--force"])
    irradiance = read_exr(os.path.join(folder, "E.exr"))
    run([binary, "render", scene, "--material", data_path, "-o", os.path.join(folder, "data.exr"), "-q", "--force"])
    reference = render(data, irradiance, geo)
    check = np.abs(reference - read_exr(os.path.join(folder, "data.exr"))).max()
    assert check <= 1e-6 * reference.max(), f"{preset}: this render differs from sssfactor's by {check}"
    uniform = np.ones_like(irradiance)
    reference_uniform = render(data, uniform, geo)
    rows = []
    for t, p in tps:
        sssf = os.path.join(folder, f"T{t}P{p}.sssf")
        for quantize in ("off", "auto"):
            name = sssf if quantize == "off" else sssf.replace(".sssf", ".q.sssf")
            run([binary, "compress", data_path, "-o", name, "-T", str(t), "-P", str(p), "--quantize", quantize, "-q", "--force"])
        decoded = os.path.join(folder, f"T{t}P{p}.npy")
        run([binary, "decode", sssf, "-o", decoded, "-q", "--force"])
        model = np.load(decoded).astype(np.float64)
        base_bytes = {
            "f32": os.path.getsize(sssf),
            "quantized": os.path.getsize(sssf.replace(".sssf", ".q.sssf")),
        }
        for name, values, params in candidates(data, model, geo):
            row = {
                "T": t,
                "P": p,
                "candidate": name,
                "rmse": float(np.sqrt(np.mean((data - values) ** 2))),
                "render_psnr": psnr(reference, render(values, irradiance, geo)),
                "uniform_psnr": psnr(reference_uniform, render(values, uniform, geo)),
                "extra_params": int(params),
                "paper_file_bytes": base_bytes,
            }
            rows.append(row)
            print(
                f"{preset:14s} T={t:2d} P={p} {name:30s} RMSE {row['rmse']:.4e}  spot "
                f"{row['render_psnr']:6.2f} dB  uniform {row['uniform_psnr']:6.2f} dB  +{params} values",
                flush=True,
            )
    return {"shape": list(data.shape), "rows": rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--presets", default="veined-marble,chessboard4,chessboard8,marble")
    ap.add_argument("--tp", nargs="+", default=["15,4", "25,4"])
    ap.add_argument("--sssfactor", default="target/release/sssfactor")
    args = ap.parse_args()
    tps = [tuple(int(v) for v in tp.split(",")) for tp in args.tp]
    results = {}
    for preset in args.presets.split(","):
        results[preset] = study(args.sssfactor, preset, tps, args.out)
    with open(os.path.join(args.out, "exit_study.json"), "w") as f:
        json.dump(results, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
