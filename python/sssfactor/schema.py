"""The header's JSON, typed as the Rust reader types it (its serde structs
in lib/src/model/header.rs, lib/src/solve/factors.rs and
lib/src/dataset/mod.rs), so that a header one reader refuses the other
refuses too: every known key of the right JSON type (whole numbers in
range for integers, no float where an integer is meant, no bool for a
number, a number f64 holds where one is meant), required keys present, a
known key not given twice; unknown keys are skipped whatever their value.
Beyond the JSON grammar (no NaN or Infinity literal), docs/format.md's two
limits hold for every part of the header, known or not: nesting at most
64 deep, and no lone surrogate in a string.
"""

import json
import math
import re

import numpy as np

U64_MAX = (1 << 64) - 1
# the deepest a header may nest (docs/format.md; the Rust reader's
# MAX_JSON_DEPTH), checked before parsing so the parser never recurses more
MAX_DEPTH = 64
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)

# a type: "str", "bool", "u32", "u64", "f64", "f64|null" (null reads as NaN),
# ("opt", T) (null or absent: None), ("list", T), ("enum", names),
# ("array", T, n), or a struct {key: (T, required)}
TERM = {
    "iterations": ("u64", True),
    "converged": ("bool", True),
    "sigma": ("f64", True),
    "last_change": ("f64", True),
}
SOLVER = {
    "name": ("str", True),
    "tolerance": ("f64", True),
    "max_iterations": ("u64", True),
    "seed": ("u64", True),
    "passes": ("u64", True),
    "effective_terms": ("u64", True),
    "frobenius_norm": ("f64", True),
    "terms": (("list", TERM), True),
}
FINGERPRINT = {
    "bytes": ("u64", True),
    "header_xxh3": ("str", True),
    "sample_xxh3": ("str", True),
}
FIT = {
    "rmse": ("f64|null", True),
    "psnr": ("f64|null", True),
    "relative_rmse": ("f64|null", True),
    "max_abs_err": ("f64|null", True),
    "data_max": ("f64|null", True),
    "data_rms": ("f64|null", True),
    "zero_rows": ("u64", True),
}
NMF = {
    "weight_exponent": ("f64", True),
    "profile_bins": ("u64", True),
    "iterations": ("u64", True),
    "converged": ("bool", True),
    "tolerance": ("f64", True),
    "max_iterations": ("u64", True),
    "seed": ("u64", True),
    "loss_history": (("list", "f64"), True),
}
UNQUANTIZED = {
    "rmse": ("f64|null", True),
    "psnr": ("f64|null", True),
    "relative_rmse": ("f64|null", True),
}
QUANTIZATION = {
    "budget": ("f64", True),
    "f_step": ("f64", False),
    "beta_step": ("f64", False),
    "h_steps": (("list", "f64"), True),
    "row_max_bits": ("u32", False),
    "w_steps": (("list", "f64"), False),
    "exit_u_step": ("f64", False),
    "exit_v_steps": (("list", "f64"), False),
    "exit_added_mse_fraction": ("f64|null", False),
    "unquantized": (UNQUANTIZED, True),
    "tucker_added_mse_fraction": (("opt", "f64"), False),
    "added_mse_fraction": ("f64|null", True),
    "limited_by": (("enum", ("budget", "precision")), True),
    "attempts": ("u64", True),
    "sample_rows": ("u64", True),
    "refined_rows": ("u64", False),
    "unmet_rows": ("u64", False),
    "rounds": ("u64", False),
}
CORRECTION = {
    "max_abs_error": ("f64", True),
    "step": ("f64", True),
    "block_rows": ("u64", True),
    "data_bytes": ("u64", True),
    "nonzero": ("u64", True),
    "max_code": ("u64", True),
    "model_fit": (FIT, True),
}
HEADER = {
    "format": ("str", True),
    "method": (("enum", ("tucker", "peers", "nmf")), True),
    "shape": (("array", "u64", 5), True),
    "T": ("u64", True),
    "P": ("u64", True),
    "shift": (("enum", ("2d", "linear")), True),
    "basis": ("str", True),
    "solver": (SOLVER, True),
    "passes": ("u64", True),
    "input": (("opt", FINGERPRINT), False),
    "fit": (FIT, True),
    "created_by": ("str", True),
    "nmf": (("opt", NMF), False),
    "quantization": (("opt", QUANTIZATION), False),
    "exit_terms": ("u64", False),
    "correction": (("opt", CORRECTION), False),
}


class SchemaError(ValueError):
    """Where a header breaks the schema, and how."""


class _Object(dict):
    """A JSON object that remembers which keys it was given twice."""

    __slots__ = ("twice",)


def _pairs(pairs):
    obj = _Object()
    obj.twice = set()
    for key, value in pairs:
        if key in obj:
            obj.twice.add(key)
        obj[key] = value
    return obj


class OutOfRange:
    """A number f64 cannot hold: refused where a known key reads it, as
    serde_json does, and ignored under an unknown key."""

    __slots__ = ("text",)

    def __init__(self, text):
        self.text = text[:20] + ("..." if len(text) > 20 else "")


def _float(text):
    value = float(text)
    return value if math.isfinite(value) else OutOfRange(text)


def _int(text):
    """serde_json's reading of an integer literal: a whole number within
    i64 or u64, else (and "-0") a float."""
    if len(text) <= 20 and text != "-0":
        value = int(text)
        if -(1 << 63) <= value <= U64_MAX:
            return value
    return _float(text)


def _constant(name):
    raise SchemaError(f"{name} is not JSON")


def loads(raw):
    """The JSON value of the UTF-8 bytes `raw` as the Rust reader reads it
    (a ValueError where it refuses it)."""
    if depth(raw) > MAX_DEPTH:
        raise SchemaError(f"JSON nested more than {MAX_DEPTH} deep")
    text = raw.decode("utf-8")
    value = json.loads(
        text, object_pairs_hook=_pairs, parse_float=_float, parse_int=_int, parse_constant=_constant
    )
    _limits(value)
    return value


def depth(raw):
    """How deep the JSON bytes nest, outside strings."""
    b = np.frombuffer(_STRING.sub(b"", raw), np.uint8)
    step = np.isin(b, (ord("["), ord("{"))).astype(np.int64) - np.isin(b, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def _limits(value):
    """docs/format.md's limit on every string, known key or not: Unicode
    text (no lone surrogate)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, str):
            _scalar_values(v)
        elif isinstance(v, (dict, list)):
            items = v.items() if isinstance(v, dict) else enumerate(v)
            for k, x in items:
                if isinstance(k, str):
                    _scalar_values(k)
                stack.append(x)


def _scalar_values(s):
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        raise SchemaError("a string holds a lone surrogate") from None


def check(value, kind=None, where="header"):
    """Raises SchemaError where `value` is not of `kind` (default: the
    header's own)."""
    kind = HEADER if kind is None else kind

    def bad(what):
        raise SchemaError(f"{where}: {what}")

    if isinstance(kind, dict):
        if not isinstance(value, dict):
            bad(f"a JSON {_name(value)}, expected an object")
        twice = getattr(value, "twice", set()) & kind.keys()
        if twice:
            bad(f"duplicate field {sorted(twice)[0]!r}")
        for key, (sub, required) in kind.items():
            if key not in value:
                if required and not (isinstance(sub, tuple) and sub[0] == "opt"):
                    bad(f"missing field {key!r}")
                continue
            check(value[key], sub, f"{where}.{key}" if where != "header" else key)
        return
    if isinstance(kind, tuple):
        tag = kind[0]
        if tag == "opt":
            if value is not None:
                check(value, kind[1], where)
        elif tag == "list":
            if not isinstance(value, list):
                bad(f"a JSON {_name(value)}, expected an array")
            for i, v in enumerate(value):
                check(v, kind[1], f"{where}[{i}]")
        elif tag == "array":
            if not isinstance(value, list) or len(value) != kind[2]:
                bad(f"expected an array of {kind[2]}")
            for i, v in enumerate(value):
                check(v, kind[1], f"{where}[{i}]")
        elif tag == "enum":
            if not isinstance(value, str) or value not in kind[1]:
                bad(f"{_show(value)} is not one of {', '.join(kind[1])}")
        return
    if kind == "str":
        if not isinstance(value, str):
            bad(f"{_show(value)} is not a string")
    elif kind == "bool":
        if not isinstance(value, bool):
            bad(f"{_show(value)} is not true or false")
    elif kind in ("u32", "u64"):
        top = (1 << 32) - 1 if kind == "u32" else U64_MAX
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
            bad(f"{_show(value)} is not a whole number in 0..={top}")
    elif kind in ("f64", "f64|null"):
        if value is None and kind == "f64|null":
            return
        if isinstance(value, OutOfRange):
            bad(f"number {value.text} is out of range")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad(f"{_show(value)} is not a number")


def _name(value):
    return {dict: "object", list: "array", str: "string", bool: "bool", type(None): "null"}.get(
        type(value) if not isinstance(value, dict) else dict, "number"
    )


def _show(value):
    if isinstance(value, OutOfRange):
        return value.text
    text = json.dumps(value, default=str) if not isinstance(value, dict) else "an object"
    return text if len(text) <= 40 else text[:37] + "..."
