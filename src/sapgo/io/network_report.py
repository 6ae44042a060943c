"""Report of a geodetic network adjustment (``sapgo network``): σ0 and its
test, adjusted coordinates ± σ with error ellipses, Wong's validity test."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from .. import __version__
from ..lsq import LeastSquaresResult
from ..statistics import variance_factor_test
from .krumm import ANGLE_UNITS, LENGTH_UNITS, KrummNetwork
from .report import verdict_lines


def error_ellipses(cov2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Semi-axes and orientation of 2×2 covariances (x east, y north).

    Returns
    -------
    a, b : ndarray, shape (n,)
        Semi-major and semi-minor axes (1σ) [m].
    bearing : ndarray, shape (n,)
        Bearing of the major axis, clockwise from north, in [0, π) [rad].
    """
    w, V = np.linalg.eigh(cov2)
    a, b = np.sqrt(np.maximum(w[:, 1], 0.0)), np.sqrt(np.maximum(w[:, 0], 0.0))
    major = V[:, :, 1]
    bearing = np.mod(np.arctan2(major[:, 0], major[:, 1]), np.pi)
    return a, b, bearing


def network_weak_geometry(res: LeastSquaresResult) -> list[str]:
    """Weak directions of a network (a point on a line of sight, a hinge), in words."""
    from ..bundle import weak_geometry
    # The engine's verdict judges the condition number itself.
    return weak_geometry(res, stations=None, points="points", condition_limit=np.inf)


def network_summary(net: KrummNetwork, res: LeastSquaresResult, geometry: list[str] | None = None) -> dict[str, Any]:
    """Everything the report shows; lengths in metres, angles in degrees.
    ``geometry``: weak directions in words (default: found by
    :func:`sapgo.bundle.weak_geometry`)."""
    if geometry is None:
        geometry = network_weak_geometry(res)
    ps = res.problem.parameter_sets["points"]
    sd = res.std("points")
    cov = res.block_covariances("points")
    comps = ps.components
    points = []
    horiz = [comps.index("x"), comps.index("y")] if "x" in comps else None
    if horiz:
        a, b, brg = error_ellipses(cov[:, horiz][:, :, horiz])
    for i, pid in enumerate(ps.ids):
        entry = {"point": pid, "fixed": [c for c, f in zip(comps, ps.fixed[i]) if f]}
        for k, c in enumerate(comps):
            entry[c] = float(res.values["points"][i, k])
            entry["s" + c] = float(sd[i, k])
        if horiz:
            entry.update({"ellipse_a": float(a[i]), "ellipse_b": float(b[i]),
                          "ellipse_bearing_deg": float(np.degrees(brg[i]))})
        points.append(entry)
    vt = variance_factor_test(res.sigma0, res.sigma0_apriori, res.redundancy)
    # σ0 back in the unit the file declared it in.
    f = {**ANGLE_UNITS, **LENGTH_UNITS}.get(net.sigma0_unit or "", 1.0)
    flagged = res.validity()
    return {"sapgo_version": __version__, "command": "network", "file": net.path, "project": net.project,
            "dimension": net.dimension, "status": res.status, "message": res.message,
            "converged": res.converged, "stop": res.stop,
            "sigma0_apriori": res.sigma0_apriori / f, "sigma0_computed": res.sigma0 / f,
            "sigma0_unit": net.sigma0_unit, "redundancy": res.redundancy,
            "n_observations": res.n_observations, "n_unknowns": res.n_unknowns,
            "datum": "inner constraints (minimum trace)" if res.problem.datum is not None else "fixed components",
            "sigma0_test": None if vt is None else vt.as_dict(),
            "verdict": res.verdict(geometry=geometry).as_dict(),
            "validity": {"reliable": bool(not flagged.any()) and res.converged,
                         "summary": res.validity_summary(),
                         "flagged": [res.labels[i] for i in np.flatnonzero(flagged)]},
            "iterations": [{"iteration": it.number, "sigma0": it.sigma0 / f,
                            "max_correction_ratio": None if it.corrections is None else it.max_correction_ratio}
                           for it in res.history],
            "points": points, "warnings": list(res.warnings)}


def network_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — geodetic network adjustment\n")
    if summary["project"]:
        w(summary["project"].strip() + "\n")
    w(f"file: {summary['file']}; {summary['dimension']}-D; datum: {summary['datum']}; "
      "standard errors a posteriori (scaled by the computed σ0)\n\n")
    w(verdict_lines(summary))
    unit = f" {summary['sigma0_unit']}" if summary["sigma0_unit"] else ""
    w(f"\n  σ0 a priori {summary['sigma0_apriori']:.6g}{unit}, computed {summary['sigma0_computed']:.6g}{unit}; "
      f"redundancy {summary['redundancy']} ({summary['n_observations']} observations, "
      f"{summary['n_unknowns']} unknowns)\n")
    w(f"  {summary['status'].replace('_', ' ')}: {summary['message']}\n\n")
    comps = [c for c in ("x", "y", "z", "H") if c in summary["points"][0]]
    head = "".join(f"{c:>14}{'σ' + c + ' [mm]':>11}" for c in comps)
    ell = "ellipse" in "".join(summary["points"][0])
    w(f"  {'point':>8}{head}" + (f"{'a [mm]':>9}{'b [mm]':>9}{'bearing':>9}" if ell else "") + "\n")
    for p in summary["points"]:
        cells = "".join(f"{p[c]:14.4f}" + (f"{'fixed':>11}" if c in p["fixed"] else f"{1e3 * p['s' + c]:11.2f}")
                        for c in comps)
        extra = (f"{1e3 * p['ellipse_a']:9.2f}{1e3 * p['ellipse_b']:9.2f}{p['ellipse_bearing_deg']:8.1f}°"
                 if ell else "")
        w(f"  {p['point']:>8}{cells}{extra}\n")
    w("\n  coordinates x east, y north, z/H up [m]; error ellipses 1σ, bearing of the major axis from north\n")
    return out.getvalue()
