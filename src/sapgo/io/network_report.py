"""Report of a geodetic network adjustment (``sapgo network``), in the order
of GNU Gama's gama-local text output:

1. the verdict ladder (sapgo's own first line: may the σ be trusted?);
2. general parameters — coordinates adjusted and fixed, observations by kind,
   observations, unknowns (by kind), conditions, datum defect and redundancy
   ``r = n − u + conditions + datum constraints``, σ0 a priori and m0,
   ``[pvv]``, the χ² test of m0/σ0 with its interval, the largest
   standardized residual with its critical value;
3. adjusted coordinates — approximate value, correction, adjusted value, σ;
   orientation unknowns (approximate, correction, adjusted, σ); the other
   unknowns (scale and additive constant of distances: approximate,
   adjusted, correction, σ, and the t-test of their null values); the
   restrictions, each with its value ``g(x̂)`` at the adjusted coordinates;
   for a network on a transverse Mercator grid (``[Ellipsoid]`` with
   ``[Coordinates,B…,L…]``, :attr:`KrummNetwork.projection`) the adjusted
   geographic coordinates follow the grid ones (see below);
4. mean errors and error ellipses — point error ``mp = √(σx² + σy²)``,
   ``mxy = mp/√2``, standard ellipse (a, b, bearing) and the confidence
   ellipse at the chosen probability (a', b' = k a, k b, with k stated); in
   3-D the error ellipsoids too;
5. relative error ellipses of every pair of points joined by an observation;
6. residuals — every observation: points, observed value in the file's unit,
   residual ``v = adjusted − observed`` and σ in the unit of the file's σ,
   standardized residual, redundancy number in %, minimal detectable bias,
   flag;
7. outliers and reliability — the outlier test, the reliability summary and,
   if asked for, the data-snooping sequence.

σ of coordinates and ellipses are a posteriori (``m0² N⁻¹``), so the
confidence factor is ``k = √(d F(d, r, p))`` (GNU Gama's with m0 a
posteriori); with zero redundancy they equal the a priori ones and
``k = √χ²_d(p)``. Lengths of coordinates in metres, their σ, corrections and
ellipses in millimetres, bearings in degrees from north (x east, y north).

A network given in latitude and longitude is adjusted on its grid (x east, y
north; the observations are taken as grid observations) and gets its results
back on the ellipsoid: B, L of every adjusted grid position by the inverse
projection (PROJ, through :meth:`KrummProjection.to_geographic`), printed in
the unit of the file's ``[Coordinates,B…,L…]`` header with as many decimals
as make one unit of the last digit at most :data:`GEOGRAPHIC_RESOLUTION`
(0.5 mm) on the ground — dms to 0.00001″, deg and gon to 1e-9; the shift from
the given B, L on the ground (north ΔB·M, east ΔL·N·cos B); and σ in true
north and east. The grid is conformal, so at a point it scales lengths by
the point scale factor k in every direction, and its north is turned from
true north by the meridian convergence γ (the true bearing of grid north,
clockwise; :func:`grid_factors`, from PROJ's ``get_factors``): the 2×2 grid
covariance is rotated by γ onto true north (grid bearing −γ) and east and
divided by k². Ellipse bearings stay grid bearings; the JSON adds true
bearings, grid bearing + γ.

The scale ``m`` and additive constant ``c`` of distances enter as
``m·ℓ + c·sign(ℓ) = f(x)`` (ℓ the reading, f(x) the geometry; see
:mod:`sapgo.observations.calibration`): the report shows the scale as
``(m − 1)·10⁶`` ppm — positive where the instrument reads short — and ``c`` in
mm, and tests each against its null value (m = 1, c = 0) with
``t = (estimate − null)/σ``, σ a posteriori, against Student's t with the
redundancy as degrees of freedom (two-sided, α = 0.05 unless asked otherwise).
"""

from __future__ import annotations

import bisect
import io
import math
import re
from typing import Any

import numpy as np
from scipy import stats

from .. import __version__
from ..errors import SapgoError
from ..lsq import LeastSquaresResult
from ..statistics import variance_factor_test
from ..statistics._ellipses import (
    confidence_ellipses,
    confidence_factor,
    connected_pairs,
    error_ellipses,
    error_ellipsoids,
    relative_covariances,
)
from ..statistics._reliability import reliability
from .krumm import ANGLE_UNITS, CALIBRATED_KINDS, GROUP_NAMES, LENGTH_UNITS, KrummNetwork
from .report import verdict_lines

__all__ = ["error_ellipses", "grid_factors", "network_summary", "network_text_report", "network_weak_geometry",
           "observation_units"]

#: Default confidence probability of the ellipses (GNU Gama's ``conf-pr``).
CONFIDENCE = 0.95
#: Default level of the t-test of the extra unknowns against their null values.
SIGNIFICANCE = 0.05
#: Unit of the coordinates (the Krumm reader converts them to metres).
COORDINATE_UNIT = "m"
_MM = 1e-3
_KIND_OF_GROUP = {v: k for k, v in GROUP_NAMES.items()}
_LINE = re.compile(r"\(line (\d+)\)\s*$")


def network_weak_geometry(res: LeastSquaresResult) -> list[str]:
    """Weak directions of a network (a point on a line of sight, a hinge), in words."""
    from ..bundle import weak_geometry
    # The engine's verdict judges the condition number itself.
    return weak_geometry(res, stations=None, points="points", condition_limit=np.inf)


# -- units of the file's sections ------------------------------------------------------

_ANGULAR_KINDS = {"direction", "angle", "azimuth", "vertical angle", "zenith angle", "position angle"}
_ANGULAR_SECTIONS = {"Directions", "Direction", "Angles", "Winkel", "Azimuth", "Azimuths", "GridBearings",
                     "VerticalAngles", "ZenithAngles"}


def _units_of_header(name: str, units: list[str]) -> tuple[str, str]:
    # The defaults of the Krumm reader: gon (dms: σ in seconds) and metres.
    if name in _ANGULAR_SECTIONS:
        unit = units[0] if units else "gon"
        sunit = units[1] if len(units) > 1 else ("s" if unit == "dms" else unit)
        return unit, sunit
    unit = units[0] if units else "m"
    return unit, units[1] if len(units) > 1 else unit


def _section_headers(net: KrummNetwork) -> list[tuple[int, str, list[str]]]:
    """``(line, name, units)`` of every section header of ``net.path``
    (``[Winkel,dms,s]`` → ``(7, "Winkel", ["dms", "s"])``); empty where the
    file cannot be read: the reader keeps the SI values, not the units."""
    headers: list[tuple[int, str, list[str]]] = []
    try:
        from .files import read_input, split_lines
        text = read_input(net.path, "network file").decode("utf-8").lstrip("\ufeff")
        for lineno, raw in enumerate(split_lines(text), start=1):
            cut = min([i for i in (raw.find("%"), raw.find("#")) if i >= 0], default=len(raw))
            line = raw[:cut].strip()
            if line.startswith("[") and line.endswith("]"):
                parts = [p.strip() for p in line[1:-1].split(",")]
                headers.append((lineno, parts[0], parts[1:]))
    except (SapgoError, OSError, UnicodeDecodeError):
        return []
    return headers


def observation_units(net: KrummNetwork) -> dict[int, tuple[str, str]]:
    """Unit of the value and of the σ of every observation line, as the
    file's section headers declare them (``[Winkel,dms,s]`` → ``("dms",
    "s")``; the reader's defaults otherwise: gon, m), by line number.

    The observations themselves are held in SI units; the headers are read
    again from ``net.path`` (an observation that carries ``unit`` and
    ``sigma_unit`` attributes is taken at its word). Lines whose file cannot be
    read get the defaults of their kind.
    """
    headers = _section_headers(net)
    starts = [h[0] for h in headers]
    out = {}
    for o in net.observations:
        given = (getattr(o, "unit", None), getattr(o, "sigma_unit", None))
        if given[0] and given[1]:
            out[o.line] = (str(given[0]), str(given[1]))
            continue
        k = bisect.bisect_right(starts, o.line) - 1
        if k >= 0:
            out[o.line] = _units_of_header(headers[k][1], headers[k][2])
        else:
            out[o.line] = ("gon", "gon") if o.kind in _ANGULAR_KINDS else ("m", "m")
    return out


def _factor(unit: str) -> float:
    if unit == "dms":
        return ANGLE_UNITS["deg"]
    return {**LENGTH_UNITS, **ANGLE_UNITS}.get(unit, 1.0)


def _dms(value_deg: float, decimals: int) -> str:
    sign = "-" if value_deg < 0 else ""
    s_total = round(abs(value_deg) * 3600.0, decimals)
    d, rest = divmod(s_total, 3600.0)
    m, s = divmod(rest, 60.0)
    return f"{sign}{int(d)}°{int(m):02d}'{s:0{3 + decimals if decimals else 2}.{decimals}f}\""


def _decimals(sigma: np.ndarray, extra: int = 0) -> int:
    """Decimals that show the smallest σ to three significant digits."""
    s = sigma[np.isfinite(sigma) & (sigma > 0)]
    if not s.size:
        return 4
    return int(np.clip(2 - math.floor(math.log10(float(s.min()))) + extra, 0, 8))


# -- the summary -------------------------------------------------------------------------

def _observations_of_rows(net: KrummNetwork, res: LeastSquaresResult) -> list:
    """The :class:`KrummObservation` of every scalar observation of the
    problem (None where none is found), in the engine's order: a scalar group's
    member by the line in its id, a correlated cluster's component by the
    cluster's line and the component's position in it."""
    by_line = {o.line: o for o in net.observations}
    clusters = {c.line: c for c in getattr(net, "clusters", [])}
    out = []
    for g in res.problem.groups:
        n, m = g.observed.shape
        for gid in g.ids:
            hit = _LINE.search(str(gid))
            line = int(hit.group(1)) if hit else None
            if m == 1:
                out.append(by_line.get(line))
                continue
            c = clusters.get(line)
            out.extend(net.observations[c.members[j]] if c is not None and j < len(c.members) else None
                       for j in range(m))
    return out


def _observation_rows(net: KrummNetwork, res: LeastSquaresResult, ot, rel) -> list[dict[str, Any]]:
    """One row per scalar observation, in the engine's order, values in the file's units."""
    units = observation_units(net)
    problem = res.problem
    found = _observations_of_rows(net, res)
    observed = np.concatenate([g.observed.ravel() for g in problem.groups]) if problem.groups else np.zeros(0)
    sigma = np.concatenate([np.sqrt(np.diagonal(g.covariance, axis1=1, axis2=2)).ravel()
                            for g in problem.groups]) if problem.groups else np.zeros(0)
    i_max = ot.argmax
    rows = []
    for i in range(ot.residual.size):
        o = found[i] if i < len(found) else None
        kind = o.kind if o is not None else _KIND_OF_GROUP.get(str(ot.group[i]), str(ot.group[i]))
        vu, su = units.get(o.line, ("", "")) if o is not None else ("", "")
        fv, fs = _factor(vu) if vu else 1.0, _factor(su) if su else 1.0
        flags = []
        if ot.flagged[i]:
            flags.append("*")
        if i_max is not None and i == i_max:
            flags.append("max")
        if not ot.testable[i]:
            flags.append("n/t")
        elif ot.redundancy_number[i] < 0.05:
            flags.append("weak")
        rows.append({
            "i": i + 1, "group": str(ot.group[i]), "kind": kind, "id": str(ot.id[i]),
            "component": str(ot.component[i]), "points": list(o.points) if o is not None else [],
            "line": o.line if o is not None else None,
            "value_unit": "deg" if vu == "dms" else vu, "value_format": "dms" if vu == "dms" else "decimal",
            "sigma_unit": su,
            "observed": float(observed[i] / fv), "adjusted": float((observed[i] + ot.residual[i]) / fv),
            "residual": float(ot.residual[i] / fs), "sigma": float(sigma[i] / fs),
            "sigma_residual": float(ot.sigma_residual[i] / fs),
            "statistic": float(ot.statistic[i]) if ot.testable[i] else None,
            "redundancy_percent": float(100.0 * ot.redundancy_number[i]),
            "mdb": float(rel.mdb[i] / fs) if rel.testable[i] else None,
            "testable": bool(ot.testable[i]), "flagged": bool(ot.flagged[i]), "flags": flags})
    return rows


def _coordinate_counts(ps) -> dict[str, dict[str, int]]:
    comps = list(ps.components)
    hz = [comps.index(c) for c in ("x", "y") if c in comps]
    vt = [comps.index(c) for c in ("z", "H") if c in comps]
    out = {}
    for what, mask in (("adjusted", ~ps.fixed), ("fixed", ps.fixed)):
        has_xy = mask[:, hz].all(axis=1) if hz else np.zeros(len(ps.ids), bool)
        has_z = mask[:, vt].all(axis=1) if vt else np.zeros(len(ps.ids), bool)
        out[what] = {"xyz": int(np.sum(has_xy & has_z)), "xy": int(np.sum(has_xy & ~has_z)),
                     "z": int(np.sum(has_z & ~has_xy))}
    return out


# -- the other unknowns, the restrictions, the counts ---------------------------------

#: Null value, symbol and display unit (with its factor from SI) of each extra unknown.
_EXTRA = {"scale": (1.0, "m", "ppm", 1e6), "additive constant": (0.0, "c", "mm", 1e3)}
_EXTRA_CONVENTION = {
    "scale": "(m − 1)·10⁶ ppm in m·ℓ + c·sign(ℓ) = f(x): positive where the instrument reads short",
    "additive constant": "c [mm] in m·ℓ + c·sign(ℓ) = f(x): added to the reading (to its magnitude)"}


def _counted(kinds: dict[str, int]) -> str:
    """``{"distance": 21}`` → ``"21 distances"``."""
    return ", ".join(f"{n} {GROUP_NAMES.get(k, k) if n != 1 else k}" for k, n in kinds.items()) or "nothing"


def _student_test(estimate: float, null: float, sigma: float, dof: int, alpha: float) -> dict[str, Any] | None:
    """Two-sided t-test of ``estimate = null`` with σ a posteriori and ``dof``
    degrees of freedom; None where it cannot be made (no redundancy, σ 0)."""
    if dof <= 0 or not (np.isfinite(sigma) and sigma > 0):
        return None
    t = (estimate - null) / sigma
    crit = float(stats.t.ppf(1.0 - alpha / 2.0, dof))
    return {"statistic": float(t), "dof": int(dof), "p_value": float(2.0 * stats.t.sf(abs(t), dof)),
            "alpha": float(alpha), "critical_value": crit, "significant": bool(abs(t) > crit),
            "distribution": "Student t", "sigma": "a posteriori"}


def _extra_unknowns(net: KrummNetwork, res: LeastSquaresResult, alpha: float) -> list[dict[str, Any]]:
    """The blocks of the ``"calibration"`` set (scale, additive constant):
    values in SI and in the report's units (ppm of m − 1, mm), the
    observations they act on, and the t-test of their null values."""
    problem = res.problem
    if "calibration" not in problem.parameter_sets:
        return []
    ps = problem.parameter_sets["calibration"]
    sd = res.std("calibration")[:, 0]
    sd0 = res.std("calibration", "a priori")[:, 0]
    given = {e.name: e for e in net.extra_unknowns}
    cov = res.covariance_of([("calibration", k) for k in range(len(ps.ids))])
    out = []
    for k, name in enumerate(ps.ids):
        null, symbol, unit, factor = _EXTRA.get(name, (0.0, name, "", 1.0))
        e = given.get(name)
        kinds = e.kinds if e is not None else CALIBRATED_KINDS
        acts: dict[str, int] = {}
        lines = []
        for o in net.observations:
            if o.kind in kinds:
                acts[o.kind] = acts.get(o.kind, 0) + 1
                lines.append(o.line)
        approx = float(e.value) if e is not None else math.nan
        value = float(res.values["calibration"][k, 0])
        corr = {other: float(cov[k, j] / math.sqrt(cov[k, k] * cov[j, j]))
                for j, other in enumerate(ps.ids) if j != k and cov[k, k] > 0 and cov[j, j] > 0}
        out.append({
            "name": name, "symbol": symbol, "line": e.line if e is not None else None,
            "acts_on": acts, "acts_on_lines": [min(lines), max(lines)] if lines else None,
            "model": "m·ℓ + c·sign(ℓ) = f(x)", "null_value": null,
            "approximate": approx, "adjusted": value, "correction": value - approx,
            "sigma": float(sd[k]), "sigma_apriori": float(sd0[k]),
            "unit": unit, "convention": _EXTRA_CONVENTION.get(name, ""),
            "approximate_in_unit": (approx - null) * factor, "adjusted_in_unit": (value - null) * factor,
            "correction_in_unit": (value - approx) * factor, "sigma_in_unit": float(sd[k]) * factor,
            "correlation": corr,
            "test": _student_test(value, null, float(sd[k]), res.redundancy, alpha)})
    return out


def _approximate_orientations(net: KrummNetwork, res: LeastSquaresResult) -> np.ndarray | None:
    """The orientation unknowns' starting values (the solver leaves the
    adjusted ones in the problem): those :func:`krumm_problem` starts from,
    None if they cannot be rebuilt for this problem's stations."""
    from .krumm import krumm_problem
    try:
        fresh = krumm_problem(net).parameter_sets.get("orientations")
    except (SapgoError, ValueError, KeyError, IndexError):
        return None
    if fresh is None or fresh.ids != res.problem.parameter_sets["orientations"].ids:
        return None
    return fresh.values[:, 0].copy()


# Dimension of a restriction in powers of the coordinates' unit: a Fraction,
# _ANY for a bare number (it takes the dimension its context gives it), None
# where the expression mixes dimensions.
_ANY = "any"


def _dimension(node: tuple) -> Any:
    from fractions import Fraction
    op = node[0]
    if op == "num":
        return _ANY
    if op == "var":
        return Fraction(1)
    if op == "neg":
        return _dimension(node[1])
    if op == "call":
        dims = [_dimension(a) for a in node[2]]
        if any(d is None for d in dims):
            return None
        if node[1] == "sqrt":
            return dims[0] if dims[0] == _ANY else dims[0] / 2
        if node[1] == "atan2":
            known = {d for d in dims if d != _ANY}
            return Fraction(0) if len(known) <= 1 else None
        return Fraction(0) if all(d in (_ANY, 0) for d in dims) else None
    a, b = _dimension(node[1]), _dimension(node[2])
    if a is None or b is None:
        return None
    if op in ("add", "sub"):
        return b if a == _ANY else a if b == _ANY or a == b else None
    if op == "mul":    # a number times a length: a coefficient
        return b if a == _ANY else a if b == _ANY else a + b
    if op == "div":
        return (a if b == _ANY else -b if a == _ANY else a - b)
    # pow: a dimensionless exponent; a constant one where the base has a dimension
    if not (b == _ANY or b == 0):
        return None
    if a == _ANY or a == 0:
        return a
    if _reads_a_coordinate(node[2]):
        return None
    from .krumm import _evaluate
    e = float(_evaluate(node[2], np.zeros(0))[0])
    if not math.isfinite(e):
        return None
    frac = Fraction(e).limit_denominator(12)
    return a * frac if abs(float(frac) - e) < 1e-12 else None


def _reads_a_coordinate(node: tuple) -> bool:
    if node[0] == "var":
        return True
    if node[0] == "num":
        return False
    if node[0] == "call":
        return any(_reads_a_coordinate(a) for a in node[2])
    return any(_reads_a_coordinate(a) for a in node[1:])


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def _condition_unit(expression: tuple) -> str | None:
    """Unit of a restriction's value from its expression (coordinates in m,
    numbers taking the dimension of what they are added to): ``"m²"`` for
    ``(xG-xH)^2+(yG-yH)^2-1440.6^2``, ``"m"`` for ``h5 - h3 - 3.36``,
    ``"m^(3/2)"`` for a half power, ``""`` for a ratio or an angle [rad];
    None where the dimensions do not agree."""
    try:
        d = _dimension(expression) if expression else None
    except (ValueError, ZeroDivisionError, OverflowError, IndexError, TypeError):
        return None
    if d is None:
        return None
    if d == _ANY or d == 0:
        return ""
    if d == 1:
        return COORDINATE_UNIT
    if d.denominator != 1:
        return f"{COORDINATE_UNIT}^({d})"
    return COORDINATE_UNIT + str(d).translate(_SUPERSCRIPT)


def _restrictions(net: KrummNetwork, res: LeastSquaresResult) -> list[dict[str, Any]]:
    """Every condition of the problem: its text and line, ``g(x̂)`` at the
    adjusted values with its unit, ``|g|/‖∇g‖`` (the coordinate change [m]
    that would close it to first order) and whether it holds to the
    iteration's tolerance (a ``correction_tol`` part of the smallest σ of the
    coordinates it reads)."""
    problem = res.problem
    by_line = {c.line: c for c in net.conditions}
    std = {name: res.std(name) for name in {s for c in problem.conditions for s, _, _ in c.parameters}}
    out = []
    for cond in problem.conditions:
        hit = _LINE.search(cond.name)
        kc = by_line.get(int(hit.group(1))) if hit else None
        x = np.array([res.values[s][b, c] for s, b, c in cond.parameters], dtype=float)
        g, grad = cond.function(x)
        g = float(g)
        grad = np.asarray(grad, dtype=float).reshape(x.size)
        free = np.array([not problem.parameter_sets[s].fixed[b, c] for s, b, c in cond.parameters], dtype=bool)
        norm = float(np.linalg.norm(grad[free]))
        shift = abs(g) / norm if norm > 0 else math.nan
        sds = [float(std[s][b, c]) for (s, b, c), f in zip(cond.parameters, free) if f]
        sds = [v for v in sds if v > 0]
        tol = res.correction_tol * min(sds) if sds else math.nan
        out.append({"name": cond.name, "text": kc.text if kc is not None else cond.name,
                    "line": kc.line if kc is not None else None,
                    "names": list(kc.names) if kc is not None else [],
                    "value": g, "unit": _condition_unit(getattr(kc, "_expression", ())) if kc is not None else None,
                    "gradient_norm": norm, "shift": shift, "shift_unit": COORDINATE_UNIT,
                    "tolerance": tol, "holds": bool(np.isfinite(shift) and shift <= tol),
                    "redundancy": 1})
    return out


# -- ellipsoidal coordinates of a network on a transverse Mercator grid ------------------

#: Units of ``[Coordinates,B…,L…]`` (dms prints its seconds' decimals).
_GEOGRAPHIC_UNITS = ("dms", "deg", "gon", "rad")
#: Ground length [m] one unit of the last printed digit of B and L may stand for at most:
#: half a millimetre, so that B, L carry the grid's mm (dms: 0.00001″, deg and gon: 1e-9).
GEOGRAPHIC_RESOLUTION = 0.5e-3
_NORTH_EAST = ("true north and east: the grid covariance of x, y rotated by γ (north = grid bearing −γ, "
               "east = 90° − γ) and divided by k")
_CONVERGENCE = ("γ: meridian convergence, the true bearing of grid north, clockwise (positive east of the "
                "central meridian in the northern hemisphere); true bearing = grid bearing + γ")


def _geographic_units(net: KrummNetwork) -> dict[str, str]:
    """Unit of B and of L in the file's ``[Coordinates,B…,L…]`` header
    (``Bdms`` → ``"dms"``); dms where the file cannot be read again (the
    reader keeps radians, not the unit)."""
    out = {"B": "dms", "L": "dms"}
    for _, name, units in _section_headers(net):
        cols = {u[:1]: u[1:] for u in units}
        if name == "Coordinates" and set(cols) == {"B", "L"}:
            out.update({c: u for c, u in cols.items() if u in _GEOGRAPHIC_UNITS})
            break
    return out


def _geographic_decimals(unit: str, a: float) -> int:
    """Decimals of an angle in ``unit`` (dms: of its seconds) whose last digit
    is at most :data:`GEOGRAPHIC_RESOLUTION` on an ellipsoid of semi-major axis ``a``."""
    per_digit = ANGLE_UNITS["s" if unit == "dms" else unit]
    return max(0, math.ceil(-math.log10(GEOGRAPHIC_RESOLUTION / (a * per_digit))))


def _angle_text(value_rad: float, unit: str, decimals: int) -> str:
    if unit == "dms":
        return _dms(math.degrees(value_rad), decimals)
    return f"{value_rad / ANGLE_UNITS[unit]:.{decimals}f}"


def grid_factors(projection: Any, latitude: np.ndarray | float,
                 longitude: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Point scale factor k and meridian convergence γ [rad] of the grid of
    ``projection`` (a :class:`~sapgo.io.krumm.KrummProjection`) at B, L [rad],
    from PROJ (:meth:`pyproj.Proj.get_factors`).

    k is the ratio of a grid length to its ground length (on the ellipsoid)
    at the point; the transverse Mercator is conformal, so k is the same in
    every direction (the geometric mean of PROJ's meridional and parallel
    scales, which agree to ~1e-11). γ is the true bearing of grid north,
    clockwise: positive east of the central meridian in the northern
    hemisphere, so that true bearing = grid bearing + γ.

    Raises
    ------
    ImportError
        Without pyproj.
    pyproj.exceptions.ProjError
        Where PROJ cannot compute them.
    """
    import pyproj  # optional (sapgo[crs]); a network has a projection only where it is installed

    f = pyproj.Proj(projection.definition).get_factors(np.degrees(np.asarray(longitude, dtype=float)),
                                                       np.degrees(np.asarray(latitude, dtype=float)),
                                                       errcheck=True)
    k = np.sqrt(np.asarray(f.meridional_scale, dtype=float) * np.asarray(f.parallel_scale, dtype=float))
    return k, np.radians(np.asarray(f.meridian_convergence, dtype=float))


def _north_east_covariance(c_xy: np.ndarray, k: float, gamma: float) -> np.ndarray:
    """The 2×2 grid covariance of x (east), y (north) as the covariance of
    the ground position in true north, east (that order): grid north is
    γ east of true north, so true north points to grid bearing −γ, true east
    to 90° − γ; and a conformal grid scales lengths by k in every direction."""
    s, c = math.sin(gamma), math.cos(gamma)
    R = np.array([[-s, c], [c, s]])            # rows: true north, true east in grid (x, y)
    return R @ c_xy @ R.T / (k * k)


def _geographic(net: KrummNetwork, res: LeastSquaresResult, cov: np.ndarray,
                points: list[dict[str, Any]]) -> dict[str, Any] | None:
    """B, L of each adjusted grid position, its shift from the given B, L,
    σ in true north and east, k and γ, added to the entries of ``points``;
    what the section states, or None for a plane network."""
    proj = net.projection
    comps = res.problem.parameter_sets["points"].components
    if proj is None or "x" not in comps or "y" not in comps:
        return None
    from pyproj.exceptions import ProjError

    ps = res.problem.parameter_sets["points"]
    ix, iy = comps.index("x"), comps.index("y")
    xy = res.values["points"][:, [ix, iy]]
    approx = net.coordinates[:, :2]
    # A point of heights only has no grid position: fixed x, y without values.
    ok = np.all(np.isfinite(xy), axis=1) & ~np.any(ps.fixed[:, [ix, iy]] & np.isnan(approx), axis=1)
    n = len(ps.ids)
    lat, lon, k, gamma = (np.full(n, math.nan) for _ in range(4))
    idx = np.flatnonzero(ok)
    try:
        if idx.size:
            lat[idx], lon[idx] = proj.to_geographic(xy[idx, 0], xy[idx, 1])
            k[idx], gamma[idx] = grid_factors(proj, lat[idx], lon[idx])
    except ProjError:
        # Point by point, so that one PROJ cannot take back costs only its own row.
        for i in idx:
            try:
                b, l_ = proj.to_geographic(xy[i, 0], xy[i, 1])
                lat[i], lon[i] = float(b), float(l_)
                kk, gg = grid_factors(proj, lat[i], lon[i])
                k[i], gamma[i] = float(kk), float(gg)
            except ProjError:
                lat[i] = lon[i] = k[i] = gamma[i] = math.nan
    ok &= np.isfinite(lat) & np.isfinite(lon) & np.isfinite(k) & np.isfinite(gamma)
    units = _geographic_units(net)
    a, e2 = proj.a, proj.e2
    for i, entry in enumerate(points):
        keys = ("latitude", "longitude", "latitude_text", "longitude_text", "shift_north", "shift_east",
                "sigma_north", "sigma_east", "correlation_north_east", "scale_factor", "convergence_deg",
                "ellipse_bearing_true_deg")
        if not ok[i]:
            entry.update(dict.fromkeys(keys))
            continue
        g = net.geographic.get(entry["point"])
        # L as the file writes it: 291°10' stays 291°10', not −68°50' (PROJ's).
        ref = g.longitude if g is not None else proj.central_meridian
        written = lon[i] + 2.0 * math.pi * round((ref - lon[i]) / (2.0 * math.pi))
        shift_n = shift_e = None
        if g is not None:
            bm = 0.5 * (lat[i] + g.latitude)
            w2 = 1.0 - e2 * math.sin(bm) ** 2
            shift_n = (lat[i] - g.latitude) * a * (1.0 - e2) / w2 ** 1.5
            shift_e = math.remainder(lon[i] - g.longitude, 2.0 * math.pi) * a / math.sqrt(w2) * math.cos(bm)
        c_ne = _north_east_covariance(cov[i][np.ix_([ix, iy], [ix, iy])], k[i], gamma[i])
        sn, se = (math.sqrt(max(float(c_ne[j, j]), 0.0)) for j in (0, 1))
        entry.update({
            "latitude": math.degrees(lat[i]), "longitude": math.degrees(lon[i]),
            "latitude_text": _angle_text(lat[i], units["B"], _geographic_decimals(units["B"], a)),
            "longitude_text": _angle_text(written, units["L"], _geographic_decimals(units["L"], a)),
            "shift_north": shift_n, "shift_east": shift_e, "sigma_north": sn, "sigma_east": se,
            "correlation_north_east": float(c_ne[0, 1] / (sn * se)) if sn > 0 and se > 0 else None,
            "scale_factor": float(k[i]), "convergence_deg": math.degrees(gamma[i]),
            "ellipse_bearing_true_deg": ((entry["ellipse_bearing_deg"] + math.degrees(gamma[i])) % 180.0
                                         if "ellipse_bearing_deg" in entry else None)})
    return {"definition": proj.definition, "units": {"latitude": units["B"], "longitude": units["L"]},
            "decimals": {"latitude": _geographic_decimals(units["B"], a),
                         "longitude": _geographic_decimals(units["L"], a)},
            "resolution": GEOGRAPHIC_RESOLUTION,
            "latitude_longitude": "inverse transverse Mercator of the adjusted grid x, y (PROJ)",
            "longitude_range": "JSON longitude in (−180°, 180°]; the text writes L as the file does",
            "shift": "adjusted − given B, L on the ground [m]: north ΔB·M, east ΔL·N·cos B (M, N the radii of "
                     "curvature of the ellipsoid at the mean latitude)",
            "sigma": _NORTH_EAST, "scale_factor": "k = grid length / ground length at the point (PROJ)",
            "convergence": _CONVERGENCE,
            "ellipse_bearing": "ellipse_bearing_deg: grid bearing from grid north; ellipse_bearing_true_deg "
                               "= grid bearing + γ (mod 180°), from true north; relative ellipses: bearing_true_deg "
                               "with the mean γ of their two points"}


def _largest_shift(rel) -> dict[str, Any]:
    """The external reliability the summary states: the largest point shift
    an undetected MDB causes [m] and the point, for the JSON."""
    j = rel.worst_external
    ok = j is not None and bool(np.isfinite(rel.point_shift[j]))
    return {"max_point_shift": float(rel.point_shift[j]) if ok else None,
            "max_point_shift_at": str(rel.point[j]) if ok else None, "point_shift_unit": COORDINATE_UNIT}


def _unknowns_by_set(problem) -> dict[str, int]:
    return {name: int((~ps.fixed).sum()) for name, ps in problem.parameter_sets.items()}


def _reliability_sentence(rel) -> str:
    """The reliability summary with the unit of the point shift said (the
    coordinates are in metres)."""
    text = rel.summary()
    vague = " (its coordinates' unit)"
    if vague in text:
        j = rel.worst_external
        shift = float(rel.point_shift[j]) if j is not None else math.nan
        mm = f" ({1e3 * shift:.3g} mm)" if np.isfinite(shift) else ""
        return text.replace(vague, f" {COORDINATE_UNIT}{mm}")
    if "moving point" in text:
        return text + f" (point shifts in {COORDINATE_UNIT})"
    return text


#: Points whose distance from the origin lies in this band [m] are taken as geocentric
#: (Earth-centred) coordinates: a local grid never puts every point 6 350 ± 50 km from its origin.
GEOCENTRIC_BAND = (6.30e6, 6.40e6)


def coordinate_frame(net: KrummNetwork) -> str:
    """``"geocentric"`` when every point of a 3-D network lies at the Earth's
    radius from the origin (GNSS baselines in X, Y, Z), else ``"local"`` (x
    east, y north, z up)."""
    xyz = np.asarray(net.coordinates, dtype=float)
    if net.dimension != 3 or not len(xyz) or not np.all(np.isfinite(xyz)):
        return "local"
    r = np.linalg.norm(xyz, axis=1)
    return "geocentric" if np.all((r > GEOCENTRIC_BAND[0]) & (r < GEOCENTRIC_BAND[1])) else "local"


def network_summary(net: KrummNetwork, res: LeastSquaresResult, geometry: list[str] | None = None, *,
                    probability: float = CONFIDENCE, alpha: float = 0.001, power: float = 0.80,
                    outlier_scale: str = "a priori", snooping: Any = None,
                    relative: bool = True, significance: float = SIGNIFICANCE) -> dict[str, Any]:
    """Everything the report shows. Coordinates in metres; ellipse axes,
    corrections and σ of coordinates in metres too (the text shows mm);
    observations in the file's units (see :func:`observation_units`).

    Parameters
    ----------
    net : KrummNetwork
    res : LeastSquaresResult
        The adjustment of ``krumm_problem(net)``.
    geometry : list of str, optional
        Weak directions in words (default: found by
        :func:`sapgo.bundle.weak_geometry`).
    probability : float
        Of the confidence ellipses (default 0.95, Gama's ``conf-pr``).
    alpha : float
        Two-sided level per observation of the outlier test (and of the MDB).
    power : float
        Power of the test the MDB is stated for (default 0.80).
    outlier_scale : {"a priori", "a posteriori"}
        Baarda's w (σ0 a priori) or Pope's τ (m0) in the residual table.
    snooping : Snooping, bool or None
        A :class:`~sapgo.statistics._snooping.Snooping` of this network, or
        True to run :func:`~sapgo.statistics._snooping.data_snooping` here
        (same α and scale); None/False: not made. The report itself stays the
        adjustment with every observation.
    relative : bool
        Relative ellipses of every pair of points joined by an observation.
    significance : float
        Two-sided level of the t-test of each extra unknown (scale, additive
        constant) against its null value (default 0.05).

    Returns
    -------
    dict
        Besides the adjustment's numbers: ``"extra_unknowns"`` (one entry per
        scale / additive constant: SI values, the same in ``unit`` — ppm of
        m − 1, mm — and the t-test), ``"restrictions"`` (one per condition:
        text, line, ``g(x̂)`` and its unit, the closing shift in m), and in
        ``"general"`` the counts ``n_conditions``, ``datum_constraints`` and
        ``unknowns_by_set`` with ``redundancy_check`` (n − u + conditions +
        datum constraints, which equals the engine's redundancy).
        ``"projection"``: the PROJ definition of the grid (None for a plane
        network) and ``"geographic"``: what the geographic section states
        (units and decimals of B, L, conventions; None without a grid
        position). Then each point carries ``latitude``, ``longitude``
        (degrees, decimal; longitude in (−180°, 180°], the text writing L as
        the file does), ``latitude_text``, ``longitude_text`` (as printed),
        ``shift_north``, ``shift_east`` (adjusted − given on the ground [m];
        None for a point without given B, L), ``sigma_north``,
        ``sigma_east`` [m] and ``correlation_north_east``, ``scale_factor``
        (k), ``convergence_deg`` (γ) and ``ellipse_bearing_true_deg``
        (grid bearing + γ, mod 180°); each relative ellipse
        ``bearing_true_deg`` (with the mean γ of its two points). A point
        PROJ cannot take back, or one of heights only, has these None.
    """
    if not 0.0 < significance < 1.0:
        raise ValueError(f"significance must lie in (0, 1), got {significance!r}")
    if geometry is None:
        geometry = network_weak_geometry(res)
    problem = res.problem
    ps = problem.parameter_sets["points"]
    sd = res.std("points")
    cov = res.block_covariances("points")
    comps = ps.components
    dof = res.redundancy if res.redundancy > 0 else None
    horiz = [comps.index("x"), comps.index("y")] if "x" in comps else None
    approx = net.coordinates[:, [{"x": 0, "y": 1, "z": 2, "H": 2}[c] for c in comps]]
    if horiz:
        ell = confidence_ellipses(cov[:, horiz][:, :, horiz], probability, dof)
    ellz = error_ellipsoids(cov, probability, dof) if net.dimension == 3 and len(comps) == 3 else None
    points = []
    for i, pid in enumerate(ps.ids):
        entry: dict[str, Any] = {"point": pid, "fixed": [c for c, f in zip(comps, ps.fixed[i]) if f]}
        for k, c in enumerate(comps):
            entry[c] = float(res.values["points"][i, k])
            entry["s" + c] = float(sd[i, k])
        entry["approximate"] = {c: (None if np.isnan(approx[i, k]) else float(approx[i, k]))
                                for k, c in enumerate(comps)}
        entry["correction"] = {c: (None if np.isnan(approx[i, k]) else float(res.values["points"][i, k] - approx[i, k]))
                               for k, c in enumerate(comps)}
        if horiz:
            entry.update({"ellipse_a": float(ell.a[i]), "ellipse_b": float(ell.b[i]),
                          "ellipse_bearing_deg": float(np.degrees(ell.bearing[i])),
                          "ellipse_a_conf": float(ell.a_conf[i]), "ellipse_b_conf": float(ell.b_conf[i]),
                          "mean_position_error": float(ell.mean_position_error[i])})
        if ellz is not None:
            entry.update({"ellipsoid_axes": ellz.axes[i].tolist(), "ellipsoid_axes_conf": ellz.axes_conf[i].tolist(),
                          "ellipsoid_major_bearing_deg": float(np.degrees(ellz.bearing[i, 0])),
                          "ellipsoid_major_elevation_deg": float(np.degrees(ellz.elevation[i, 0]))})
        points.append(entry)
    geographic = _geographic(net, res, cov, points)

    rel_rows = []
    if horiz and relative:
        pairs = connected_pairs(problem, "points")
        if pairs.size:
            C = relative_covariances(res, pairs, set_name="points", scale="a posteriori")
            rl = confidence_ellipses(C, probability, dof)
            for t, (i, j) in enumerate(pairs):
                rel_rows.append({"from": ps.ids[i], "to": ps.ids[j], "a": float(rl.a[t]), "b": float(rl.b[t]),
                                 "bearing_deg": float(np.degrees(rl.bearing[t])),
                                 "a_conf": float(rl.a_conf[t]), "b_conf": float(rl.b_conf[t])})

    if geographic is not None:
        gamma = {p["point"]: p["convergence_deg"] for p in points}
        for r in rel_rows:
            g1, g2 = gamma.get(r["from"]), gamma.get(r["to"])
            # γ changes by hundredths of a degree across a network: its mean at the two ends.
            r["bearing_true_deg"] = (None if g1 is None or g2 is None
                                     else (r["bearing_deg"] + 0.5 * (g1 + g2)) % 180.0)

    orientations = []
    if "orientations" in problem.parameter_sets:
        os_ = problem.parameter_sets["orientations"]
        so = res.std("orientations")
        o0 = _approximate_orientations(net, res)
        for k, sid in enumerate(os_.ids):
            o = float(res.values["orientations"][k, 0])
            entry = {"station": sid, "o_deg": float(np.degrees(o)), "so_deg": float(np.degrees(so[k, 0])),
                     "approximate_deg": None, "correction_deg": None}
            if o0 is not None:
                d = math.remainder(o - float(o0[k]), 2.0 * math.pi)
                entry.update(approximate_deg=float(np.degrees(o0[k])), correction_deg=float(np.degrees(d)))
            orientations.append(entry)
    extra = _extra_unknowns(net, res, significance)
    restrictions = _restrictions(net, res)
    n_datum = 0 if problem.datum is None else int(problem.datum.n_constraints)
    n_cond = len(problem.conditions)
    counted = res.n_observations - res.n_unknowns + n_cond + n_datum

    ot = res.outlier_test(alpha=alpha, scale=outlier_scale)
    rel = reliability(res, alpha=alpha, power=power, scale="a priori", point_set="points")
    rows = _observation_rows(net, res, ot, rel)
    by_kind: dict[str, int] = {}
    for g in problem.groups:
        by_kind[g.name] = by_kind.get(g.name, 0) + int(g.observed.size)

    sn = None
    if snooping is True:
        from ..statistics._snooping import data_snooping
        sn = data_snooping(problem, alpha=alpha, scale=outlier_scale, stop=res.stop,
                           correction_tol=res.correction_tol, sigma0_rtol=res.sigma0_rtol)
    elif snooping:
        sn = snooping

    vt = variance_factor_test(res.sigma0, res.sigma0_apriori, res.redundancy, alpha=1.0 - probability)
    vt_report = variance_factor_test(res.sigma0, res.sigma0_apriori, res.redundancy)
    # σ0 back in the unit the file declared it in.
    f = {**ANGLE_UNITS, **LENGTH_UNITS}.get(net.sigma0_unit or "", 1.0)
    flagged = res.validity()
    k2 = confidence_factor(2, probability, dof)
    basis = "a posteriori" if dof is not None else "a priori"
    return {"sapgo_version": __version__, "command": "network", "file": net.path, "project": net.project,
            "dimension": net.dimension, "status": res.status, "message": res.message,
            "converged": res.converged, "stop": res.stop,
            "sigma0_apriori": res.sigma0_apriori / f, "sigma0_computed": res.sigma0 / f,
            "sigma0_unit": net.sigma0_unit, "redundancy": res.redundancy,
            "n_observations": res.n_observations, "n_unknowns": res.n_unknowns,
            "datum": "inner constraints (minimum trace)" if problem.datum is not None else "fixed components",
            "sigma0_test": None if vt_report is None else vt_report.as_dict(),
            "verdict": res.verdict(geometry=geometry).as_dict(),
            "validity": {"reliable": bool(not flagged.any()) and res.converged,
                         "summary": res.validity_summary(),
                         "flagged": [res.labels[i] for i in np.flatnonzero(flagged)]},
            "iterations": [{"iteration": it.number, "sigma0": it.sigma0 / f,
                            "max_correction_ratio": None if it.corrections is None else it.max_correction_ratio}
                           for it in res.history],
            "general": {"coordinates": _coordinate_counts(ps), "observations_by_group": by_kind,
                        "datum_defect": n_datum, "datum_constraints": n_datum, "n_conditions": n_cond,
                        "unknowns_by_set": _unknowns_by_set(problem),
                        "redundancy_check": {"n_observations": res.n_observations, "n_unknowns": res.n_unknowns,
                                             "n_conditions": n_cond, "datum_constraints": n_datum,
                                             "redundancy": counted, "agrees": counted == res.redundancy,
                                             "formula": "r = n − u + conditions + datum constraints"},
                        "pvv": float(res.cost),
                        "sigma0_test_at_probability": None if vt is None else vt.as_dict(),
                        "probability": probability},
            "confidence": {"probability": probability, "k": k2, "basis": basis,
                           "k3": confidence_factor(3, probability, dof) if ellz is not None else None,
                           "formula": ("k = √(d·F(d, r, p)), r = redundancy" if basis == "a posteriori"
                                       else "k = √χ²_d(p)")},
            "projection": None if net.projection is None else net.projection.definition, "geographic": geographic,
            "frame": coordinate_frame(net),
            "points": points, "orientations": orientations, "extra_unknowns": extra,
            "extra_unknowns_alpha": significance, "restrictions": restrictions, "relative_ellipses": rel_rows,
            "observations": rows, "outliers": ot.as_dict(), "outlier_summary": ot.summary(),
            "reliability": {**rel.as_dict(), **_largest_shift(rel)},
            "reliability_summary": _reliability_sentence(rel),
            "snooping": None if sn is None else {**sn.as_dict(), "summary": sn.summary()},
            "snooping_table": None if sn is None else sn.table(),
            "warnings": list(res.warnings)}


# -- the text ---------------------------------------------------------------------------

def _section(w, title: str) -> None:
    w(f"\n{title}\n{'=' * len(title)}\n\n")


def _observed_text(r: dict[str, Any], dec: int) -> str:
    if r["value_format"] == "dms":
        return _dms(r["observed"], max(0, dec))
    return f"{r['observed']:.{dec}f}"


def network_text_report(summary: dict[str, Any]) -> str:
    """The text report of :func:`network_summary` (fixed-width, GNU Gama's order)."""
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — geodetic network adjustment\n")
    if summary["project"]:
        w(summary["project"].strip() + "\n")
    w(f"file: {summary['file']}; {summary['dimension']}-D; datum: {summary['datum']}; "
      "standard errors a posteriori (scaled by the computed σ0)\n")
    if summary.get("projection"):
        w(f"grid: transverse Mercator {summary['projection']}; x, y and the observations on the grid "
          "(unreduced)\n")
    w("\n")
    w(verdict_lines(summary))
    unit = f" {summary['sigma0_unit']}" if summary["sigma0_unit"] else ""
    w(f"\n  σ0 a priori {summary['sigma0_apriori']:.6g}{unit}, computed {summary['sigma0_computed']:.6g}{unit}; "
      f"redundancy {summary['redundancy']} ({summary['n_observations']} observations, "
      f"{summary['n_unknowns']} unknowns)\n")
    w(f"  {summary['status'].replace('_', ' ')}: {summary['message']}\n")

    gen = summary.get("general")
    if gen is not None:
        _general(w, summary, gen, unit)
    _coordinates(w, summary)
    if summary.get("geographic"):
        _geographic_section(w, summary)
    if summary.get("orientations"):
        _orientations(w, summary)
    if summary.get("extra_unknowns"):
        _other_unknowns(w, summary)
    if summary.get("restrictions"):
        _restriction_table(w, summary)
    if "ellipse_a" in summary["points"][0]:
        _ellipses(w, summary)
    if summary.get("relative_ellipses"):
        _relative(w, summary)
    if summary.get("observations") is not None:
        _residuals(w, summary)
    if summary.get("outlier_summary") is not None:
        _section(w, "Outliers and reliability")
        w(f"  {summary['outlier_summary']}\n  {summary['reliability_summary']}\n")
        if summary.get("snooping_table"):
            w(f"\n  {summary['snooping']['summary']}\n\n")
            w("".join(f"  {line}\n" for line in summary["snooping_table"].splitlines()))
        else:
            w("  data snooping (iterative removal of flagged observations): not asked for\n")
    return out.getvalue()


def _general(w, summary: dict[str, Any], gen: dict[str, Any], unit: str) -> None:
    _section(w, "General parameters")
    c = gen["coordinates"]
    w(f"  {'coordinates':<22}{'xyz':>6}{'xy':>6}{'z':>6}\n")
    for what in ("adjusted", "fixed"):
        w(f"  {what:<22}{c[what]['xyz']:>6}{c[what]['xy']:>6}{c[what]['z']:>6}\n")
    w("\n")
    for name, count in gen["observations_by_group"].items():
        w(f"  {name:<22}{count:>6}\n")
    w(f"  {'observations':<22}{summary['n_observations']:>6}      {'unknowns':<16}{summary['n_unknowns']:>6}\n")
    by_set = gen.get("unknowns_by_set")
    if by_set:
        for name, count in by_set.items():
            if count:
                w(f"  {'':<22}{'':>6}        {_SET_NAMES.get(name, name):<14}{count:>6}\n")
    if "n_conditions" in gen:
        w(f"  {'conditions':<22}{gen['n_conditions']:>6}      {'datum defect':<16}{gen['datum_defect']:>6}\n")
        chk = gen["redundancy_check"]
        note = "" if chk["agrees"] else f"  ≠ the engine's {summary['redundancy']}: INCONSISTENT COUNT"
        w(f"  {'redundancy':<22}{summary['redundancy']:>6}      = {chk['n_observations']} − {chk['n_unknowns']} + "
          f"{chk['n_conditions']} + {chk['datum_constraints']} (observations − unknowns + conditions + datum "
          f"constraints){note}\n\n")
    else:
        w(f"  {'redundancy':<22}{summary['redundancy']:>6}      {'datum defect':<16}{gen['datum_defect']:>6}\n\n")
    w(f"  σ0 a priori  {summary['sigma0_apriori']:12.6g}{unit}\n")
    w(f"  m0 computed  {summary['sigma0_computed']:12.6g}{unit}      [pvv] {gen['pvv']:.5e}\n")
    p = gen["probability"]
    t = gen.get("sigma0_test_at_probability")
    if t is not None:
        ratio = summary["sigma0_computed"] / summary["sigma0_apriori"]
        inside = "contains" if t["consistent"] else "does NOT contain"
        w(f"  m0/σ0 = {ratio:.3f}; its {100 * p:g} % interval ({t['ratio_low']:.3f}, {t['ratio_high']:.3f}) "
          f"{inside} it (χ² with r = {t['dof']})\n")
    else:
        w("  m0/σ0: not tested (redundancy 0)\n")
    o = summary.get("outliers")
    if o is not None and o["max_at"] is not None:
        name = o["statistic"]
        verdict = "exceeds" if o["max_abs"] > o["test_value"] else "does not exceed"
        w(f"  largest |{name}| = {o['max_abs']:.2f} {verdict} the critical value {o['test_value']:.3f} "
          f"(α = {o['alpha']:g} per observation) at {o['max_at']}\n")


def _coordinates(w, summary: dict[str, Any]) -> None:
    pts = summary["points"]
    comps = [c for c in ("x", "y", "z", "H") if c in pts[0]]
    _section(w, "Adjusted coordinates")
    head = "".join(f"{c + ' [m]':>15}{'corr [mm]':>11}{'σ' + c + ' [mm]':>11}" for c in comps)
    w(f"  {'point':>8}{head}\n")
    for p in pts:
        cells = ""
        for c in comps:
            corr = p.get("correction", {}).get(c)
            ctext = f"{1e3 * corr:11.2f}" if corr is not None and c not in p["fixed"] else f"{'':>11}"
            stext = f"{'fixed':>11}" if c in p["fixed"] else f"{1e3 * p['s' + c]:11.2f}"
            cells += f"{p[c]:15.4f}{ctext}{stext}"
        w(f"  {p['point']:>8}{cells}\n")
    frame = ("geocentric X, Y, Z [m] (the points lie at the Earth's radius; error ellipses below are in the "
             "X–Y plane, their bearings from +Y, not from north)" if summary.get("frame") == "geocentric"
             else "x east, y north, z/H up [m]")
    w(f"\n  {frame}; correction = adjusted − approximate [mm]\n")


def _geographic_section(w, summary: dict[str, Any]) -> None:
    geo = summary["geographic"]
    pts = [p for p in summary["points"] if p.get("latitude") is not None]
    ub, ul = geo["units"]["latitude"], geo["units"]["longitude"]
    _section(w, "Adjusted geographic coordinates")
    res_text = "; ".join(f"{c} to {'0.' + '0' * (d - 1) + '1' if d else '1'}{'″' if u == 'dms' else ' ' + u}"
                         for c, u, d in (("B", ub, geo["decimals"]["latitude"]),
                                         ("L", ul, geo["decimals"]["longitude"])))
    w("  B, L: the adjusted grid x, y taken back to the ellipsoid by the inverse transverse Mercator of the grid "
      f"(PROJ),\n  in the unit of the file ({res_text}: ≤ {1e3 * geo['resolution']:g} mm on the ground);\n"
      "  shift N, E: adjusted − given B, L on the ground [m], north ΔB·M and east ΔL·N·cos B (M, N the radii of "
      "curvature);\n"
      "  σN, σE [mm]: the grid covariance of x, y rotated by γ onto true north and east (north = grid bearing "
      "−γ) and divided\n  by k: the grid is conformal, it scales every direction at a point by k;\n"
      "  k: point scale factor, grid length = k · ground length; γ [°]: meridian convergence, the true bearing of "
      "grid north,\n  clockwise (positive east of the central meridian in the northern hemisphere): "
      "true bearing = grid bearing + γ\n\n")
    bw = max([len(f"B [{ub}]")] + [len(p["latitude_text"]) for p in pts]) + 2
    lw = max([len(f"L [{ul}]")] + [len(p["longitude_text"]) for p in pts]) + 2
    w(f"  {'point':>8}{'B [' + ub + ']':>{bw}}{'L [' + ul + ']':>{lw}}{'shift N [m]':>13}{'shift E [m]':>13}"
      f"{'σN [mm]':>10}{'σE [mm]':>10}{'k':>12}{'γ [°]':>12}\n")
    for p in pts:
        shift = "".join(f"{round(v, 4) + 0.0:13.4f}" if v is not None else f"{'-':>13}"
                        for v in (p["shift_north"], p["shift_east"]))
        if {"x", "y"} <= set(p["fixed"]):
            sig = f"{'fixed':>10}{'fixed':>10}"
        else:
            sig = f"{1e3 * p['sigma_north']:10.2f}{1e3 * p['sigma_east']:10.2f}"
        # + 0.0: γ = −0.0 on the central meridian prints as 0.
        w(f"  {p['point']:>8}{p['latitude_text']:>{bw}}{p['longitude_text']:>{lw}}{shift}{sig}"
          f"{p['scale_factor']:12.7f}{round(p['convergence_deg'], 6) + 0.0:12.6f}\n")
    if not pts:
        w("  (no point with a grid position)\n")
    if any(p["shift_north"] is None for p in pts):
        w("\n  shift -: no given B, L (a point of the plane [Coordinates] on the same grid)\n")
    missing = [p["point"] for p in summary["points"] if p.get("latitude") is None]
    if missing:
        w(f"\n  without a grid position (heights only) or where PROJ cannot invert it: {', '.join(missing)}\n")


_SET_NAMES = {"points": "coordinates", "orientations": "orientations", "calibration": "scale/constant"}


def _orientations(w, summary: dict[str, Any]) -> None:
    _section(w, "Orientation unknowns")
    w("  one per set of directions: o, the bearing of the circle's zero (direction = bearing − o); "
      "correction = adjusted − approximate\n\n")
    w(f"  {'station':>10}{'approximate [°]':>18}{'corr. [″]':>12}{'adjusted [°]':>16}{'σ [″]':>10}\n")
    for o in summary["orientations"]:
        if o.get("approximate_deg") is not None:
            a = f"{o['approximate_deg'] % 360.0:18.6f}{3600.0 * o['correction_deg']:12.2f}"
        else:
            a = f"{'-':>18}{'-':>12}"
        w(f"  {o['station']:>10}{a}{o['o_deg'] % 360.0:16.6f}{3600.0 * o['so_deg']:10.2f}\n")


def _other_unknowns(w, summary: dict[str, Any]) -> None:
    rows = summary["extra_unknowns"]
    alpha = summary.get("extra_unknowns_alpha", SIGNIFICANCE)
    _section(w, "Other unknowns")
    w("  scale m and additive constant c of the observations they act on: m·ℓ + c·sign(ℓ) = f(x), ℓ the "
      "reading, f(x) the geometry;\n"
      "  m shown as (m − 1)·10⁶ ppm (positive: the instrument reads short), c in mm (added to the reading);\n"
      "  t = (estimate − null value)/σ with null m = 1, c = 0 and σ a posteriori, two-sided against Student's t "
      "with the redundancy\n\n")
    names = [f"{r['name']} {r['symbol']}" for r in rows]
    acts = [_counted(r["acts_on"]) + (f" (lines {r['acts_on_lines'][0]}–{r['acts_on_lines'][1]})"
                                      if r.get("acts_on_lines") else "") for r in rows]
    nw, aw = max(len(n) for n in names) + 2, max(len(a) for a in acts) + 2
    w(f"  {'unknown':<{nw}}{'acts on':<{aw}}{'approximate':>12}{'adjusted':>12}{'correction':>12}{'σ':>10} "
      f"{'unit':<5}{'t':>8}{'p-value':>10}  significant (α = {alpha:g})\n")
    for r, name, act in zip(rows, names, acts):
        d = _decimals(np.array([r["sigma_in_unit"]]))
        ap = f"{r['approximate_in_unit']:12.{d}f}" if np.isfinite(r["approximate_in_unit"]) else f"{'-':>12}"
        co = f"{r['correction_in_unit']:12.{d}f}" if np.isfinite(r["correction_in_unit"]) else f"{'-':>12}"
        t = r["test"]
        if t is None:
            test = f"{'n/t':>8}{'':>10}  not tested (redundancy 0)"
        else:
            pv = f"{t['p_value']:10.3g}" if t["p_value"] >= 1e-99 else f"{'<1e-99':>10}"
            test = f"{t['statistic']:8.2f}{pv}  {'yes' if t['significant'] else 'no'}"
        w(f"  {name:<{nw}}{act:<{aw}}{ap}{r['adjusted_in_unit']:12.{d}f}{co}{r['sigma_in_unit']:10.{d}f} "
          f"{r['unit']:<5}{test}\n")
    w("\n")
    for r in rows:
        val = (f"{r['adjusted']:.10f}" if r["name"] == "scale" else f"{1e3 * r['adjusted']:.4f} mm"
               if r["unit"] == "mm" else f"{r['adjusted']:.10g}")
        sd = (f"{r['sigma']:.3g}" if r["unit"] != "mm" else f"{1e3 * r['sigma']:.3g} mm")
        line = f" (line {r['line']})" if r.get("line") else ""
        w(f"  {r['symbol']} = {val} ± {sd}{line}")
        t = r["test"]
        if t is not None:
            w(f"; |t| {'>' if t['significant'] else '≤'} t({t['dof']}, {1 - alpha / 2:g}) = "
              f"{t['critical_value']:.3f}: {'differs' if t['significant'] else 'does not differ'} significantly "
              f"from {r['null_value']:g}")
        w("\n")
    for r in rows:
        for other, rho in r.get("correlation", {}).items():
            if rows.index(r) < [x["name"] for x in rows].index(other):
                w(f"  correlation of {r['name']} and {other}: {rho:+.3f}\n")


def _restriction_table(w, summary: dict[str, Any]) -> None:
    rows = summary["restrictions"]
    _section(w, "Restrictions")
    w("  conditions g(x) = 0 between the unknowns, held exactly (each adds 1 to the redundancy); g(x̂) at the "
      "adjusted\n  coordinates in the unit of the expression (coordinates in m); shift = |g(x̂)|/‖∇g‖, the "
      "coordinate change that would\n  close it to first order [mm]; holds: shift ≤ the iteration's tolerance\n\n")
    texts = [r["text"] if len(r["text"]) <= 60 else r["text"][:59] + "…" for r in rows]
    tw = max([9] + [len(t) for t in texts]) + 2
    w(f"  {'line':>6}  {'condition':<{tw}}{'g(x̂)':>14} {'unit':<5}{'shift [mm]':>12}{'redundancy':>12}  holds\n")
    for r, text in zip(rows, texts):
        line = f"{r['line']:>6}" if r.get("line") is not None else f"{'-':>6}"
        shift = f"{1e3 * r['shift']:12.3e}" if r["shift"] is not None and np.isfinite(r["shift"]) else f"{'-':>12}"
        unit = r["unit"] if r["unit"] is not None else "?"
        w(f"  {line}  {text:<{tw}}{r['value']:14.3e} {unit:<5}{shift}{'+' + str(r['redundancy']):>12}  "
          f"{'yes' if r['holds'] else 'NO'}\n")
    if any(r["unit"] is None for r in rows):
        w("  ?: the expression mixes dimensions; g in the unit it has\n")


def _ellipses(w, summary: dict[str, Any]) -> None:
    conf = summary.get("confidence")
    pts = [p for p in summary["points"] if not ({"x", "y"} <= set(p["fixed"]))]
    _section(w, "Mean errors and error ellipses")
    if conf is not None:
        w(f"  a, b: standard ellipse (1σ); a', b': confidence ellipse at {100 * conf['probability']:g} % "
          f"(k = {conf['k']:.3f}, {conf['basis']}: {conf['formula']})\n\n")
    has_conf = conf is not None and "ellipse_a_conf" in summary["points"][0]
    w(f"  {'point':>8}{'mp [mm]':>10}{'mxy [mm]':>10}{'a [mm]':>9}{'b [mm]':>9}{'bearing':>9}"
      + (f"{'a′ [mm]':>9}{'b′ [mm]':>9}" if has_conf else "") + "\n")
    for p in pts:
        mp = math.hypot(p["sx"], p["sy"])
        extra = f"{1e3 * p['ellipse_a_conf']:9.2f}{1e3 * p['ellipse_b_conf']:9.2f}" if has_conf else ""
        w(f"  {p['point']:>8}{1e3 * mp:10.2f}{1e3 * mp / math.sqrt(2):10.2f}{1e3 * p['ellipse_a']:9.2f}"
          f"{1e3 * p['ellipse_b']:9.2f}{p['ellipse_bearing_deg']:8.1f}°{extra}\n")
    if not pts:
        w("  (no point with free x, y)\n")
    if pts:
        worst = max(pts, key=lambda p: math.hypot(p["sx"], p["sy"]))
        mean = sum(math.hypot(p["sx"], p["sy"]) for p in pts) / len(pts)
        brg = ("grid bearing of the major axis, clockwise from grid north [°] (true bearing = grid bearing + γ "
               "of Adjusted geographic coordinates)" if summary.get("projection")
               else "direction of the major axis in the X–Y plane, clockwise from +Y [°] (geocentric: not a "
               "bearing)" if summary.get("frame") == "geocentric"
               else "bearing of the major axis from north [°]")
        w(f"\n  largest mp {1e3 * math.hypot(worst['sx'], worst['sy']):.2f} mm at {worst['point']}; "
          f"mean mp {1e3 * mean:.2f} mm; {brg}\n")
    if pts and "ellipsoid_axes" in pts[0]:
        k3 = conf.get("k3") if conf else None
        w(f"\n  error ellipsoids: semi-axes 1σ [mm], largest first; its bearing and elevation [°]"
          + (f"; at {100 * conf['probability']:g} % ×{k3:.3f}" if k3 else "") + "\n")
        w(f"  {'point':>8}{'a1':>9}{'a2':>9}{'a3':>9}{'bearing':>9}{'elev.':>7}\n")
        for p in pts:
            ax = p["ellipsoid_axes"]
            w(f"  {p['point']:>8}{1e3 * ax[0]:9.2f}{1e3 * ax[1]:9.2f}{1e3 * ax[2]:9.2f}"
              f"{p['ellipsoid_major_bearing_deg']:8.1f}°{p['ellipsoid_major_elevation_deg']:6.1f}°\n")


def _relative(w, summary: dict[str, Any]) -> None:
    conf = summary.get("confidence")
    _section(w, "Relative error ellipses")
    at = f", a′, b′ at {100 * conf['probability']:g} % (k = {conf['k']:.3f})" if conf else ""
    w("  of the coordinate difference of every pair of points joined by an observation (their cross\n"
      f"  covariance included); a, b 1σ [mm]{at}"
      + ("; bearings from grid north" if summary.get("projection") else "") + "\n\n")
    w(f"  {'from':>8}{'to':>9}{'a [mm]':>9}{'b [mm]':>9}{'bearing':>9}{'a′ [mm]':>9}{'b′ [mm]':>9}\n")
    for r in summary["relative_ellipses"]:
        w(f"  {r['from']:>8}{r['to']:>9}{1e3 * r['a']:9.2f}{1e3 * r['b']:9.2f}{r['bearing_deg']:8.1f}°"
          f"{1e3 * r['a_conf']:9.2f}{1e3 * r['b_conf']:9.2f}\n")


def _residuals(w, summary: dict[str, Any]) -> None:
    rows = summary["observations"]
    o = summary.get("outliers") or {}
    name = o.get("statistic", "w")
    _section(w, "Residuals")
    w(f"  v = adjusted − observed; v, σ and MDB in the unit of the file's σ; |{name}| standardized residual "
      f"({'σ0 a priori' if name == 'w' else 'm0'}); r redundancy number;\n"
      f"  MDB minimal detectable bias (α = {summary['reliability']['alpha']:g}, power "
      f"{summary['reliability']['power']:.0%}, δ0 = {summary['reliability']['delta0']:.2f}); "
      "flags: * exceeds the critical value, max largest, weak r < 5 %, n/t not testable (MDB —)\n\n")
    # Decimals per group, from its σ, so that each kind reads naturally.
    dec_s: dict[str, int] = {}
    dec_v: dict[str, int] = {}
    for g in dict.fromkeys(r["group"] for r in rows):
        rs = [r for r in rows if r["group"] == g]
        dec_s[g] = _decimals(np.array([r["sigma"] for r in rs]))
        if rs[0]["value_format"] == "dms":
            dec_v[g] = _decimals(np.array([r["sigma"] * _factor(r["sigma_unit"]) / _factor("s") for r in rs]))
        else:
            dec_v[g] = _decimals(np.array([r["sigma"] * _factor(r["sigma_unit"]) / _factor(r["value_unit"] or "m")
                                           for r in rs]))
    pw = max([8] + [len(p) for r in rows for p in r["points"]])
    w(f"  {'i':>4} {'kind':<18}{'from':>{pw}} {'to':>{pw}} {'fs':>{pw}} {'observed':>17} {'unit':<4}"
      f"{'v':>10}{'σ':>10}{'MDB':>10} {'unit':<4}{'|' + name + '|':>7}{'r [%]':>7}  flag\n")
    for r in rows:
        pts = (r["points"] + ["", "", ""])[:3] if r["points"] else [r["id"][:pw], "", ""]
        d, dv = dec_s[r["group"]], dec_v[r["group"]]
        obs = _observed_text(r, dv)
        vunit = "" if r["value_format"] == "dms" else r["value_unit"]
        stat = f"{abs(r['statistic']):7.2f}" if r["statistic"] is not None else f"{'n/t':>7}"
        # Not testable: no bias of any size would be detected; "—", not a number.
        mdb = f"{r['mdb']:9.{d}f}" if r["mdb"] is not None else f"{'—':>9}"
        # A space before each number keeps the columns apart when a value outgrows its width.
        w(f"  {r['i']:>4} {r['kind'][:18]:<18}{pts[0]:>{pw}} {pts[1]:>{pw}} {pts[2]:>{pw}} {obs:>17} {vunit:<4}"
          f" {r['residual']:9.{d}f} {r['sigma']:9.{d}f} {mdb} {r['sigma_unit']:<4}{stat}"
          f"{round(r['redundancy_percent'], 1) + 0.0:7.1f}  {' '.join(r['flags'])}".rstrip() + "\n")
