"""Input and report of ``sapgo surface``."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import __version__
from ..errors import InputError
from ..geometry import format_dms, rad_to_arcsec
from ..threed import PARAMETERS, SurfaceOrientation
from .tables import read_table
from .units import length_factor


#: Largest coordinate magnitude [m] of a surface point (10⁷ km: beyond any
#: geodetic or planetary frame). Larger ones are typing errors, and their
#: squares in the normal equations would overflow.
MAX_COORDINATE = 1e10
#: Range of a point's σ [m]: from a picometre to the largest coordinate. Its
#: square (the weight's inverse) must be a normal, finite double.
SIGMA_RANGE = (1e-12, 1e10)


def load_surface_points(path: str | Path, unit: str = "m", sigma: Sequence[float] | None = None
                        ) -> tuple[list[str], np.ndarray, np.ndarray, str]:
    """Read ``point, X, Y, Z, sX, sY, sZ [, rXY, rXZ, rYZ]``; returns SI arrays.

    The file is read as an input (:func:`sapgo.io.tables.read_table`: a
    regular file of bounded size, never a FIFO or a device). Columns other
    than these are an error (a misspelt σ column would be ignored in favour
    of ``sigma``). Every coordinate must be finite and within
    ±:data:`MAX_COORDINATE` m, every σ (of the table or ``sigma``, the
    default for empty or missing σ columns, in ``unit``) within
    :data:`SIGMA_RANGE` m, every correlation in [−1, 1] with a positive
    definite covariance; a violation is an :class:`InputError` naming the
    line and field.
    """
    f = length_factor(unit, where="--units")
    lo, hi = SIGMA_RANGE
    if sigma is not None and not all(math.isfinite(v) and lo <= v * f <= hi for v in sigma):
        raise InputError(f"expected three σ > 0 within [{lo / f:g}, {hi / f:g}] {unit}, got {list(sigma)}",
                         field="--sigma")
    t = read_table(path, required=("point", "X", "Y", "Z"), optional=("sX", "sY", "sZ", "rXY", "rXZ", "rYZ"),
                   what="surface points table")
    ids = t.ids("point")
    raw = t.numbers(("X", "Y", "Z"))
    big = np.argwhere(np.abs(raw) * f > MAX_COORDINATE)
    if big.size:
        i, j = (int(k) for k in big[0])
        raise t.error(i, "XYZ"[j], f"{raw[i, j]:g} {unit} is beyond ±{MAX_COORDINATE / f:g} {unit}: not a "
                      "coordinate of a surface point")
    xyz = raw * f
    sig_cols = ("sX", "sY", "sZ")
    present = [c for c in sig_cols if t.has(c)]
    if present:
        s = t.numbers(present, default=[sigma[sig_cols.index(c)] for c in present] if sigma else None,
                      positive=True)
        bad = np.argwhere(~((s * f >= lo) & (s * f <= hi)))
        if bad.size:
            i, j = (int(k) for k in bad[0])
            raise t.error(i, present[j], f"{s[i, j]:g} {unit} is outside [{lo / f:g}, {hi / f:g}] {unit}: not a "
                          "meaningful standard error")
    cov = t.covariances(sig_cols, ("rXY", "rXZ", "rYZ"), list(sigma) if sigma else None, scale=f)
    return ids, xyz, cov, unit


def surface_summary(path: str | Path, unit: str, res: SurfaceOrientation) -> dict[str, Any]:
    f = length_factor(unit)
    out = {}
    for k, name in enumerate(PARAMETERS):
        if name in ("omega", "phi", "kappa"):
            out[name] = {"sigma": float(rad_to_arcsec(res.std[k])), "unit": "arcsec"}
        elif name == "scale":
            out[name] = {"sigma": float(res.std[k]), "unit": "1"}
        else:
            out[name] = {"sigma": float(res.std[k] / f), "unit": unit}
    return {"sapgo_version": __version__, "command": "surface", "points_file": str(path), "points": len(res.ids),
            "centroid": (res.centroid / f).tolist(), "unit": unit, "sigma": out,
            "tilt_sigma_max_arcsec": float(rad_to_arcsec(res.tilt_std_max))}


def surface_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    u = summary["unit"]
    w(f"sapgo {summary['sapgo_version']} — orientation uncertainty of the surface through "
      f"{summary['points']} points ({summary['points_file']})\n")
    c = summary["centroid"]
    w(f"surface frame: origin at the centroid ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) {u}, axes parallel to the "
      "ground axes; σ from the points' covariance (a priori)\n\n")
    for name, s in summary["sigma"].items():
        if s["unit"] == "arcsec":
            w(f"  σ {name:<6} {format_dms(np.radians(s['sigma'] / 3600), 1):>12}  ({s['sigma']:.2f}\")\n")
        elif name == "scale":
            w(f"  σ {name:<6} {s['sigma']:12.3g}\n")
        else:
            w(f"  σ {name:<6} {s['sigma']:12.4f} {u}\n")
    t = summary["tilt_sigma_max_arcsec"]
    w(f"\n  tilt of the surface normal, largest σ: {format_dms(np.radians(t / 3600), 1)} ({t:.2f}\")\n")
    return out.getvalue()
