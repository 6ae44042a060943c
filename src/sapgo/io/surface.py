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


def load_surface_points(path: str | Path, unit: str = "m", sigma: Sequence[float] | None = None
                        ) -> tuple[list[str], np.ndarray, np.ndarray, str]:
    """Read ``point, X, Y, Z, sX, sY, sZ [, rXY, rXZ, rYZ]``; returns SI arrays."""
    f = length_factor(unit, where="--units")
    if sigma is not None and not all(math.isfinite(v) and v > 0 for v in sigma):
        raise InputError(f"expected three σ > 0, got {list(sigma)}", field="--sigma")
    t = read_table(path, required=("point", "X", "Y", "Z"))
    ids = t.ids("point")
    xyz = t.numbers(("X", "Y", "Z")) * f
    cov = t.covariances(("sX", "sY", "sZ"), ("rXY", "rXZ", "rYZ"), list(sigma) if sigma else None, scale=f)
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
