"""Parameter validation with messages that name the parameter and its allowed range."""

from __future__ import annotations

import math


def _fail(name: str, value, allowed: str):
    raise ValueError(f"{name} must be {allowed}; got {value!r}")


def finite(name: str, value) -> float:
    """A finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        _fail(name, value, "a finite real number")
    if not math.isfinite(v):
        _fail(name, value, "a finite real number")
    return v


def in_range(name: str, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False) -> float:
    """A finite number in [lo, hi], with either end optionally open."""
    v = finite(name, value)
    low_bad = v <= lo if lo_open else v < lo
    high_bad = v >= hi if hi_open else v > hi
    if low_bad or high_bad:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        _fail(name, value, f"in {left}{lo}, {hi}{right}")
    return v


def positive(name: str, value) -> float:
    """A finite number > 0."""
    return in_range(name, value, 0.0, lo_open=True)


def integer(name: str, value, lo: int = 1, hi: int | None = None) -> int:
    """An integer in [lo, hi]."""
    try:
        ok = not isinstance(value, bool) and float(value).is_integer()
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        _fail(name, value, f"an integer >= {lo}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        _fail(name, value, f"an integer in [{lo}, {hi if hi is not None else 'inf'}]")
    return v


def choice(name: str, value, options) -> str:
    """One of a fixed set of strings."""
    if value not in options:
        _fail(name, value, f"one of {tuple(options)}")
    return value


def with_defaults(defaults: dict, values: dict) -> dict:
    """``values`` completed by ``defaults``; unknown names raise ValueError listing the allowed."""
    unknown = set(values) - set(defaults)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}; allowed: {sorted(defaults)}")
    return {**defaults, **values}
