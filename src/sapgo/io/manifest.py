"""Helpers shared by the TOML manifests of sapgo's projects: reading with
errors that name the file, line and key, and checked numbers, σ and units."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError


def read_toml(path: Path, top_keys: set[str]) -> dict:
    """Parse a manifest; unreadable files, bad TOML and unknown top-level keys are InputErrors."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read project: {exc.strerror}", file=str(path)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", file=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"\(at line (\d+), column \d+\)$", str(exc))
        raise InputError(f"not valid TOML: {exc}", file=str(path), line=int(at[1]) if at else None) from None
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


def number(value: Any, path: Path, where: str, positive: bool = False) -> float:
    """A finite number (and > 0 if ``positive``), or an InputError naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f"expected a number, got {value!r}", file=str(path), field=where)
    if positive and not value > 0:
        raise InputError(f"expected a number > 0, got {value!r}", file=str(path), field=where)
    return float(value)


def sigmas(value: Any, k: int, path: Path, where: str) -> list[float] | None:
    """A default σ: one number (for all k components) or a list of k; None if absent."""
    if value is None:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * k
    if not isinstance(value, list) or len(value) != k:
        raise InputError(f"expected one σ or a list of {k}, got {value!r}", file=str(path), field=where)
    return [number(v, path, where, positive=True) for v in value]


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
        if not isinstance(mi, int) or isinstance(mi, bool) or mi < 1:
            raise InputError(f"expected a positive integer, got {mi!r}", file=str(path),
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
