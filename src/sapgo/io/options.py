"""Checked types of command-line options: a bad value is argparse's one-line
error naming the option (exit 2), never a traceback or a silent default."""

from __future__ import annotations

import argparse
import math
from typing import Callable


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def finite_float(text: str) -> float:
    """A finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not > 0")
    return v


def float_range(low: float, high: float, *, name: str = "") -> Callable[[str], float]:
    """A finite number in [low, high]; ``name`` says what it is in the error."""
    def parse(text: str) -> float:
        v = _number(text)
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{text!r} is outside [{low:g}, {high:g}]"
                                             + (f" ({name})" if name else ""))
        return v
    parse.__name__ = "number"
    return parse


def int_range(low: int, high: int | None = None) -> Callable[[str], int]:
    """An integer in [low, high] (no upper bound if ``high`` is None)."""
    def parse(text: str) -> int:
        try:
            v = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text[:40]!r} is not an integer") from None
        if v < low or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"must be at least {low}, got {v}" if high is None
                                             else f"{v} is outside [{low}, {high}]")
        return v
    parse.__name__ = "integer"
    return parse


#: A random seed: NumPy's generators take non-negative integers.
seed = int_range(0, 2**63 - 1)
#: Counts such as --cases and --workers.
positive_int = int_range(1)
#: Monte Carlo cases: a million would run for days; more is a typo.
MAX_CASES = 1_000_000
case_count = int_range(1, MAX_CASES)
