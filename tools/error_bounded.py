"""The error-bounded compressors a user would pick instead of sssfactor,
run as that user would run them (issue 37), for tools/rate_distortion.py.

- SZ3 (`pysz`), absolute error bound, per channel on the 4-D array, in the
  dataset's axis order (iy, ix, dy, dx) and offset-major (dy, dx, iy, ix):
  one image over the light grid per offset, which SZ3 compresses 1.5-2x
  better on path-traced captures;
- ZFP (`zfpy`), fixed-accuracy mode, per channel, in the same two orders;
- SPERR through `hdf5plugin`'s HDF5 filter, point-wise error mode, per
  channel on 3-D arrays (SPERR takes 2-D and 3-D), in three layouts:
  (iy*ix, dy, dx) the window per light, (dy*dx, iy, ix) the light grid per
  offset, and (iy, ix, dy*dx).

Each family is named by compressor and layout (`sz3`, `sz3-om`, `zfp`,
`zfp-om`, `sperr-windows`, `sperr-offsets`, `sperr-flat`); the tables
compare against each compressor's better layout (`best_family`).

Needs numpy, pysz, zfpy, h5py and hdf5plugin from PyPI.
"""

import math
import os
import tempfile
import time

import numpy as np

# every family: (compressor, layout of one channel's (H, W, KH, KW) array)
FAMILIES = {
    "sz3": ("sz3", "axis"),
    "sz3-om": ("sz3", "offset-major"),
    "zfp": ("zfp", "axis"),
    "zfp-om": ("zfp", "offset-major"),
    "sperr-windows": ("sperr", "windows"),
    "sperr-offsets": ("sperr", "offsets"),
    "sperr-flat": ("sperr", "flat"),
}


def best_family(family):
    """The compressor a family belongs to (its fronts are merged)."""
    return FAMILIES[family][0] if family in FAMILIES else None


def layout(x, how):
    """One channel's (H, W, KH, KW) array in `how`'s layout, contiguous."""
    h, w, kh, kw = x.shape
    if how == "axis":
        y = x
    elif how == "offset-major":
        y = np.transpose(x, (2, 3, 0, 1))
    elif how == "windows":
        y = x.reshape(h * w, kh, kw)
    elif how == "offsets":
        y = np.transpose(x, (2, 3, 0, 1)).reshape(kh * kw, h, w)
    elif how == "flat":
        y = x.reshape(h, w, kh * kw)
    else:
        raise ValueError(how)
    return np.ascontiguousarray(y)


def sz3(x, bound):
    import pysz

    cfg = pysz.szConfig(x.shape)
    cfg.errorBoundMode = pysz.szErrorBoundMode.ABS
    cfg.absErrorBound = bound
    start = time.perf_counter()
    comp, _ = pysz.sz.compress(x, cfg)
    tc = time.perf_counter() - start
    start = time.perf_counter()
    y, _ = pysz.sz.decompress(comp, np.float32, x.shape)
    return comp.nbytes, y, tc, time.perf_counter() - start


def zfp(x, bound):
    import zfpy

    start = time.perf_counter()
    comp = zfpy.compress_numpy(x, tolerance=bound)
    tc = time.perf_counter() - start
    start = time.perf_counter()
    y = zfpy.decompress_numpy(comp)
    return len(comp), y, tc, time.perf_counter() - start


def sperr(x, bound):
    """SPERR's bytes are the HDF5 dataset's storage (one chunk, the whole
    array): what the filter wrote, without HDF5's own headers."""
    import h5py
    import hdf5plugin

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "s.h5")
        start = time.perf_counter()
        with h5py.File(path, "w") as f:
            ds = f.create_dataset("x", data=x, chunks=x.shape, **hdf5plugin.Sperr(absolute=bound))
            size = ds.id.get_storage_size()
        tc = time.perf_counter() - start
        start = time.perf_counter()
        with h5py.File(path, "r") as f:
            y = f["x"][...]
        return size, y, tc, time.perf_counter() - start


RUN = {"sz3": sz3, "zfp": zfp, "sperr": sperr}


def points(data, peak, bounds):
    """Every family at every relative bound of `bounds` (x the data's
    peak): bytes, RMSE (measured here after decompressing), the largest
    error, and seconds."""
    out = []
    n = data.size
    for rel in bounds:
        eb = float(rel * peak)
        for family, (compressor, how) in FAMILIES.items():
            # ZFP's tolerance bounds the error far more loosely than it lands
            bound = eb * (8.0 if compressor == "zfp" else 1.0)
            nbytes, sse, worst, tc, td = 0, 0.0, 0.0, 0.0, 0.0
            for c in range(data.shape[-1]):
                x = layout(np.asarray(data[..., c], dtype=np.float32), how)
                size, y, a, b = RUN[compressor](x, bound)
                err = y.astype(np.float64) - x
                nbytes += size
                sse += float((err**2).sum())
                worst = max(worst, float(np.abs(err).max()))
                tc += a
                td += b
            out.append(
                {
                    "family": family,
                    "config": f"bound={bound:.3g}",
                    "bound": bound,
                    "bytes": nbytes,
                    "rmse": math.sqrt(sse / n),
                    "max_abs_err": worst,
                    "compress_seconds": tc,
                    "decompress_seconds": td,
                }
            )
            p = out[-1]
            print(f"  {family} bound {bound:.3g}: {nbytes} B, RMSE {p['rmse']:.4e}, max {worst:.3g}", flush=True)
    return out
