"""The JSON header, checked before anything is allocated from it, and the
sections it implies (docs/format.md, "Header" and "Sections"): the same
rules as the Rust reader's (`lib/src/model/codec.rs`), so that both refuse
the same files."""

import math

from . import schema
from .errors import FormatError

# element type codes of the section table, by name
F32, F64, U32, U8, U16, U64 = 1, 2, 3, 4, 5, 6
SIZE = {F32: 4, F64: 8, U32: 4, U8: 1, U16: 2, U64: 8}
RESIDUALS = (U8, U16, U32, U64)

METHODS = ("tucker", "peers", "nmf")
SHIFTS = ("2d", "linear")
MAX_TERMS, MAX_DEGREE = 100_000, 64
ROW_MAX_BITS = 8
# the most bytes the sections of any header may imply (the Rust reader's)
MAX_MODEL_BYTES = 1 << 38


def parse(path, text):
    """The header object of a file's JSON bytes, typed as the Rust reader
    types it (`schema`)."""
    try:
        header = schema.loads(text)
    except UnicodeDecodeError as e:
        raise FormatError(path, f"header is not UTF-8 (byte {e.start})") from None
    except RecursionError:
        raise FormatError(path, "header: JSON nested too deeply") from None
    except ValueError as e:  # json.JSONDecodeError and schema.SchemaError are ones
        raise FormatError(path, f"header: {e}") from None
    if isinstance(header, dict) and header.get("format") == "sssf-checkpoint":
        raise FormatError(
            path,
            "a checkpoint of an interrupted compression, not a model: continue it with "
            "`sssfactor compress ... --resume`, or see which run it is with `sssfactor inspect`",
        )
    try:
        schema.check(header)
    except schema.SchemaError as e:
        raise FormatError(path, f"header: {e}") from None
    return header


def validate(path, h, major):
    """Checks a typed header as the Rust reader does (docs/format.md) and
    returns its shape, (H, W, KH, KW, C)."""

    def bad(reason):
        raise FormatError(path, reason)

    if h["format"] != "sssf":
        bad(f"header format is {h['format'][:40]!r}, not 'sssf'")
    tucker = h["method"] == "tucker"
    if tucker and h["basis"] != "chebyshev01":
        bad(f"polynomial basis {h['basis'][:40]!r} is unknown")
    H, W, KH, KW, C = h["shape"]
    if 0 in h["shape"]:
        bad("every dimension must be at least 1")
    if KH % 2 == 0 or KW % 2 == 0:
        bad(f"kernel {KH}x{KW} must have odd sides (the centre is xo = xi)")
    if KH * KW * C > 1 << 31:
        bad("one row (KH*KW*C values) is larger than 2^31 values")
    if H * W > 1 << 40:
        bad("more than 2^40 rows")
    T, P = h["T"], h["P"]
    if T > MAX_TERMS or P > MAX_DEGREE:
        bad(f"T = {T} or P = {P} is out of range")
    K = KH * KW
    S = h.get("exit_terms", 0)
    if S > K * C or (S > 0 and not tucker):
        bad(f"{S} exit terms: at most K x C = {K * C}, and for the tucker method only")
    if len(h["solver"]["terms"]) > T:
        bad("more term reports than terms")
    q = h.get("quantization")
    if (major == 2) != (q is not None):
        has = "has" if q is not None else "has no"
        bad(f"format version {major}, but the header {has} quantization (version {2 if q else 1})")
    if q is not None:
        _quantization(bad, q, tucker, T, C, S)
    N = H * W
    if tucker:
        total = N * (T + 3 + C * (P + 1)) * 4 + T * K * 4
    else:
        total = C * (N * T + T * K + K) * 4
    if total > MAX_MODEL_BYTES:
        bad(f"the header's shape {h['shape']} would need {total} bytes of sections")
    c = h.get("correction")
    if c is not None:
        _correction(bad, c, tucker, N, K * C)
    return tuple(h["shape"])


def _correction(bad, c, tucker, rows, row_len):
    """Checks the `correction` object as the Rust reader does."""
    eps, step = c["max_abs_error"], c["step"]
    if not _positive(eps):
        bad(f"correction: max_abs_error {eps} is not a positive finite number")
    if not (_positive(step) and step <= 2.0 * eps):
        bad(f"correction: step {step} is not a positive number of at most twice max_abs_error {eps}")
    if not tucker:
        bad("correction: a layer for the tucker method only")
    if c["block_rows"] == 0:
        bad("correction: blocks of 0 rows")
    if c["data_bytes"] > min(rows * row_len * 5 + 128 * rows, 1 << 38):
        bad(f"correction: {c['data_bytes']} bytes of frames for {rows} rows")


def _positive(s):
    return math.isfinite(s) and s > 0


def _quantization(bad, q, tucker, T, C, S):
    """Checks the `quantization` object: the steps a reader needs."""
    if not tucker:
        w, h = q.get("w_steps", []), q["h_steps"]
        if len(w) != C * T or len(h) != C * T:
            bad(f"{len(w)} w and {len(h)} h steps for C x K = {C * T}")
        if not all(_positive(s) for s in w + h):
            bad("a quantization step is not a positive finite number")
        return
    steps = [q.get("f_step", 0.0), q.get("beta_step", 0.0)] + q["h_steps"]
    if not all(_positive(s) for s in steps):
        bad("a quantization step is not a positive finite number")
    if len(q["h_steps"]) != T:
        bad(f"{len(q['h_steps'])} h steps for T = {T}")
    if q.get("row_max_bits", 0) != ROW_MAX_BITS:
        bad(f"row maxima of {q.get('row_max_bits', 0)} mantissa bits (this reader reads {ROW_MAX_BITS})")
    if S > 0:
        exit_steps = [q.get("exit_u_step", 0.0)] + q.get("exit_v_steps", [])
        if len(q.get("exit_v_steps", [])) != S:
            bad(f"{len(q.get('exit_v_steps', []))} exit_v steps for S = {S}")
        if not all(_positive(s) for s in exit_steps):
            bad("an exit-term quantization step is not a positive finite number")


def layout(h, shape):
    """[(name, element type or None for any residual type, elements)] of
    the sections a file of this header holds, in file order."""
    H, W, KH, KW, C = shape
    N, K, T, P = H * W, KH * KW, h["T"], h["P"]
    q = h.get("quantization")
    coded = None if q is not None else F32
    if h["method"] != "tucker":
        return [("w", coded, C * N * T), ("h", coded, C * T * K), ("scale", F32, C * K)]
    S = h.get("exit_terms", 0)
    out = [
        ("row_max", coded, N),
        ("row_shift", None if q is not None else U32, N * 2),
        ("f", coded, N * T),
        ("g", F64, T),
        ("h", coded, T * K),
        ("beta", coded, N * C * (P + 1)),
    ]
    if q is not None and q.get("refined_rows", 0) > 0:
        out.append(("row_exp", None, N))
    if S:
        out += [("exit_u", coded, N * S), ("exit_v", coded, S * K * C)]
    c = h.get("correction")
    if c is not None:
        blocks = -(-N // c["block_rows"])
        out += [("corr_index", U64, blocks), ("corr_data", U8, c["data_bytes"])]
    return out


def grid(h, shape, name):
    """(rows, cols, codes per cell) of a version-2 section's codes."""
    H, W, KH, KW, C = shape
    T, P, S = h["T"], h["P"], h.get("exit_terms", 0)
    if h["method"] != "tucker":
        return {"w": (C * H, W, T), "h": (C * T * KH, KW, 1)}[name]
    return {
        "row_max": (H, W, 1),
        "row_shift": (H, W, 2),
        "f": (H, W, T),
        "beta": (H, W, C * (P + 1)),
        "h": (T * KH, KW, 1),
        "row_exp": (H, W, 1),
        "exit_u": (H, W, S),
        "exit_v": (S * KH, KW, C),
    }[name]
