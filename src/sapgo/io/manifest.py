"""Helpers shared by the TOML manifests of sapgo's projects: reading with
errors that name the file, line and key, and checked numbers, σ and units."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .files import read_text_input
from .stopping import MAX_ITERATIONS


def read_toml(path: Path, top_keys: set[str]) -> dict:
    """Parse a manifest; unreadable files, bad TOML and unknown top-level keys are InputErrors."""
    text = read_text_input(path, "project")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"\(at line (\d+), column \d+\)$", str(exc))
        raise InputError(f"not valid TOML: {exc}", file=str(path), line=int(at[1]) if at else None) from None
    except ValueError as exc:
        # tomllib converts literals with int() and float(): an integer of more
        # than 4300 digits exceeds Python's conversion limit.
        raise InputError(f"not valid TOML: a value cannot be read ({str(exc)[:80]})", file=str(path)) from None
    except RecursionError:
        raise InputError("not valid TOML: arrays or tables nested too deeply", file=str(path)) from None
    unknown = set(doc) - top_keys
    if unknown:
        raise InputError(f"unknown key(s) {sorted(unknown)}; expected {sorted(top_keys)}", file=str(path))
    return doc


def section(doc: dict, name: str, path: Path, required: bool = True) -> dict:
    """A ``[name]`` table of the manifest (empty when optional and absent)."""
    sec = doc.get(name)
    if sec is None:
        if required:
            raise InputError(f"missing section [{name}]", file=str(path))
        return {}
    if not isinstance(sec, dict):
        raise InputError(f"[{name}] must be a table", file=str(path), field=name)
    return sec


def short(value: Any, limit: int = 60) -> str:
    """``repr`` of a manifest value cut to ``limit`` characters (a list of a
    million numbers, or an integer of 4000 digits, in an error message)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def number(value: Any, path: Path, where: str, positive: bool = False, sigma: bool = False) -> float:
    """A finite number (and > 0 if ``positive``), or an InputError naming the key.
    An integer too large for a float is not a number here. ``sigma``: a
    standard error, whose square (a variance, a weight) must also be a
    positive finite number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"expected a number, got {short(value)}", file=str(path), field=where)
    try:
        v = float(value)
    except OverflowError:
        v = float("inf")
    if not np.isfinite(v):
        raise InputError(f"expected a finite number, got {short(value)}", file=str(path), field=where)
    if (positive or sigma) and not v > 0:
        raise InputError(f"expected a number > 0, got {short(value)}", file=str(path), field=where)
    if sigma and not (np.isfinite(v * v) and v * v > 0):
        raise InputError(f"{v:g} is too small or too large for a standard error (its square is not a "
                         "positive finite number)", file=str(path), field=where)
    return v


def sigmas(value: Any, k: int, path: Path, where: str) -> list[float] | None:
    """A default σ: one number (for all k components) or a list of k; None if absent."""
    if value is None:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * k
    if not isinstance(value, list) or len(value) != k:
        raise InputError(f"expected one σ or a list of {k}, got {short(value)}", file=str(path), field=where)
    return [number(v, path, where, sigma=True) for v in value]


def check_keys(sec: dict, allowed: set[str], path: Path, name: str) -> None:
    """Unknown keys in ``[name]`` are errors, not silently ignored."""
    bad = set(sec) - allowed
    if bad:
        raise InputError(f"unknown key(s) {sorted(bad)} in [{name}]; expected {sorted(allowed)}",
                         file=str(path), field=name)


def unit(factor: Any, name: Any, path: Path, where: str) -> float:
    """SI factor of a declared unit, the error naming the manifest key."""
    try:
        return factor(name, where=where)
    except InputError as exc:
        raise InputError(exc.reason, file=str(path), field=where) from None


def adjustment_options(sec: dict, path: Path) -> dict[str, Any]:
    """The solver options of an ``[adjustment]`` section: ``scale``,
    ``max_iterations``, ``stop`` (``"corrections"`` or ``"wong1974"``),
    ``correction_tol``, ``sigma0_rtol``, ``method`` (those given), checked, as
    keyword arguments of the adjustment."""
    options: dict[str, Any] = {}
    if "stop" in sec:
        if sec["stop"] not in ("corrections", "wong1974"):
            raise InputError(f'expected "corrections" (every correction below correction_tol·σ) or "wong1974" '
                             f'(the seeds\' |Δm0| < sigma0_rtol·σ0), got {sec["stop"]!r}', file=str(path),
                             field="adjustment.stop")
        options["stop"] = sec["stop"]
    if "scale" in sec:
        if sec["scale"] not in ("a posteriori", "a priori"):
            raise InputError('expected "a posteriori" or "a priori"', file=str(path), field="adjustment.scale")
        options["scale"] = sec["scale"]
    if "max_iterations" in sec:
        mi = sec["max_iterations"]
        if not isinstance(mi, int) or isinstance(mi, bool) or not 1 <= mi <= MAX_ITERATIONS:
            raise InputError(f"expected an integer from 1 to {MAX_ITERATIONS}, got {short(mi)}", file=str(path),
                             field="adjustment.max_iterations")
        options["max_iterations"] = mi
    for key in ("sigma0_rtol", "correction_tol"):
        if key in sec:
            options[key] = number(sec[key], path, f"adjustment.{key}", positive=True)
    if "method" in sec:
        if sec["method"] not in ("gauss-newton", "levenberg-marquardt"):
            raise InputError('expected "gauss-newton" or "levenberg-marquardt"', file=str(path),
                             field="adjustment.method")
        options["method"] = sec["method"]
    return options
