"""Weak geometry: near-singular directions of a solved adjustment, in words.

:mod:`._datum` names the directions in which the normal equations are
*exactly* singular. A block or network can also be *nearly* singular — strips
hinged on a single line of pass points, a point intersected by two nearly
collinear rays or distances — and then the adjustment converges, the
standard errors come out enormous, and nothing says why. This module finds
such geometry after the adjustment and names it the way :mod:`._datum` names a
datum defect.

The test
--------
The block's (network's) *extent* L is the largest distance of any exposure
station or point position from their centroid. A position is weak when the
largest semi-axis of its error ellipsoid (of its 3 × 3, 2 × 2 or 1 × 1 block
of the covariance) exceeds ``ratio · L`` (default 0.1): at that size the
linearisation behind σ0²N⁻¹ no longer describes the errors, whatever the
σ say. The whole problem is also weak when the solver's condition number
exceeds ``condition_limit`` (default 10¹⁰) although no σ is that large.

The direction
-------------
For problems of at most ``max_unknowns`` unknowns the weak directions are
the eigenvectors of the joint covariance of all station and point positions
[m] whose eigenvalues are largest (of the covariance of all unknowns,
equilibrated by the Jacobian's column norms as the solver's condition number
is, when only the condition number is large). Directions whose σ lie within
a factor 3 of each other are nearly degenerate — any rotation of them is as
much an eigenvector, and rounding picks one — so within such a cluster the
most local combination (varimax) is named: one strip turning about its hinge
rather than a mixture of several. Each is named by the photos and points it
moves (those moving by more than 30 % of the largest displacement),
and the displacement of those is fitted by a rigid motion
``t + ω × (X − c) + s (X − c)`` about their centroid c; if the simplest such
motion that explains ≥ 90 % of the displacement's squared norm exists, it is
described with :func:`._datum.describe_free` ("rotation about the line
through points 8 and 18", "rotation about the axis at azimuth 90.0°, …"),
else it is "a deformation (not a rigid motion)". A named place (station or
point) lies on an axis when within 10⁻³ of the extent of it. Larger problems
get only the per-position test, naming the weak photos and points.

The condition number of the equilibrated system does not see a weak single
unknown (column equilibration scales it away: a point intersected at 0.001°
leaves it at 6) and saw the hinged 5 × 5 block at 3·10⁵ only; the σ test is
the one that finds both.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..lsq import LeastSquaresResult, Scale
from ._adjust import compress_ids
from ._datum import _Places, _join, _names, _positive, describe_free, jacobian_products

#: A position is weak when its largest σ semi-axis exceeds this fraction of the extent.
RATIO = 0.1
#: The problem is weak when the solver's condition number exceeds this.
CONDITION_LIMIT = 1e10
#: Positions moving by more than this fraction of the largest displacement are named.
MOVING = 0.3
#: A rigid motion describes the displacement when it explains this fraction of its squared norm.
RIGID = 0.9
#: A place lies on an axis (is named as on it) within this fraction of the extent.
PLACE_TOL = 1e-3
#: Weak directions whose σ are within this factor of each other are localised together (varimax).
DEGENERATE = 3.0
#: Largest number of weak directions named.
MAX_DIRECTIONS = 3
#: Position components by name: axis 0, 1, 2 (X east, Y north, Z up).
_AXIS_OF = {"X": 0, "x": 0, "X_c": 0, "E": 0, "Y": 1, "y": 1, "Y_c": 1, "N": 1,
            "Z": 2, "z": 2, "Z_c": 2, "H": 2, "h": 2}


@dataclass
class _Positions:
    """Every station and point position: where it is in the result, and its coordinates."""

    kind: list[str]              # "photo" or "point"
    ids: list[str]
    sets: list[str]              # parameter set of each position
    blocks: np.ndarray           # block index in its set
    comps: list[list[int]]       # position components of each position's block
    axes: list[list[int]]        # the embedding axes (0, 1, 2) of those components
    xyz: np.ndarray              # (n, 3), absent axes 0
    dims: list[int]              # the axes present anywhere

    def select(self, mask: np.ndarray) -> list[int]:
        return [int(k) for k in np.flatnonzero(mask)]


def _position_components(components: Sequence[str], station: bool) -> tuple[list[int], list[int]]:
    """Indices of the position components of a block and their axes."""
    if station:
        n = min(3, len(components))
        return list(range(n)), list(range(n))
    comps, axes = [], []
    for j, c in enumerate(components):
        a = _AXIS_OF.get(c)
        if a is not None and a not in axes:
            comps.append(j)
            axes.append(a)
    if not comps:
        n = min(3, len(components))
        comps, axes = list(range(n)), list(range(n))
    return comps, axes


def _positions(result: LeastSquaresResult, stations: str | None, points: str | Sequence[str]) -> _Positions:
    kind: list[str] = []
    ids: list[str] = []
    sets: list[str] = []
    blocks: list[int] = []
    comps: list[list[int]] = []
    axes: list[list[int]] = []
    xyz: list[np.ndarray] = []
    names = ([stations] if stations else []) + [p for p in _names(points) if p != stations]
    for name in names:
        ps = result.problem.parameter_sets.get(name)
        if ps is None or ps.values.ndim != 2 or ps.values.shape[0] == 0 or ps.values.shape[1] == 0:
            continue
        values = np.asarray(result.values.get(name, ps.values), dtype=float)
        c, a = _position_components(ps.components, name == stations)
        for b in range(values.shape[0]):
            x = np.zeros(3)
            x[a] = values[b, c]
            kind.append("photo" if name == stations else "point")
            ids.append(str(ps.ids[b]))
            sets.append(name)
            blocks.append(b)
            comps.append(c)
            axes.append(a)
            xyz.append(x)
    dims = sorted({x for a in axes for x in a})
    return _Positions(kind, ids, sets, np.array(blocks, dtype=np.intp), comps, axes,
                      np.array(xyz, dtype=float).reshape(-1, 3), dims)


def _along(u: np.ndarray) -> str:
    """Azimuth (clockwise from +Y) and elevation of a line, rounded before wrapping (no "360.0°")."""
    u = _positive(u)
    az = round(float(np.degrees(np.arctan2(u[0], u[1]))) % 360.0, 1) % 360.0 + 0.0
    el = round(float(np.degrees(np.arcsin(np.clip(u[2], -1.0, 1.0)))), 1) + 0.0
    return f"azimuth {az:.1f}°, elevation {el:.1f}°"


def _tidy(text: str) -> str:
    """No "azimuth 360.0°" and no negative zeros ("elevation -0.0°", "Z -0.000") in words."""
    return re.sub(r"-(0\.0+)(?![0-9])", r"\1", text.replace("azimuth 360.0°", "azimuth 0.0°"))


def _fmt(x: float) -> str:
    return f"{x:.2g}"


def _times(x: float) -> str:
    if not np.isfinite(x):
        return f"{x}×"
    if x >= 1e4:
        return f"{x:.3g}×"
    if x >= 10:
        return f"{x:.0f}×"
    return f"{x:.2g}×"


def _which(pos: _Positions, members: list[int], alone: bool = True) -> str:
    """Words for a set of positions: "photos 11–15 and 40 points", "point E"."""
    photos = [k for k in members if pos.kind[k] == "photo"]
    pts = [k for k in members if pos.kind[k] == "point"]
    parts = []
    if photos:
        # compress_ids works on positions in input order: the photos' set comes first.
        ph_ids = [pos.ids[k] for k in range(len(pos.ids)) if pos.kind[k] == "photo"]
        first = next(k for k in range(len(pos.ids)) if pos.kind[k] == "photo")
        parts.append(("photo " if len(photos) == 1 else "photos ")
                     + compress_ids(ph_ids, [k - first for k in photos]))
    if pts:
        if len(pts) <= 6:
            pt_ids = [pos.ids[k] for k in pts]
            parts.append(("point " if len(pts) == 1 else "points ") + _join(pt_ids))
        else:
            parts.append(f"{len(pts)} points")
    text = _join(parts) if parts else "nothing"
    if alone and len(members) == 1:
        text += " alone"
    return text


def _fit_rigid(X: np.ndarray, d: np.ndarray, dims: list[int]) -> tuple[np.ndarray, float, str] | None:
    """Simplest motion (t, ω, s) about the centroid that explains ≥ RIGID of ``d``.

    Returns the row (7,) with the motion about the centroid of X, the fraction
    explained, and the kind ("translation", "rotation", "scale",
    "similarity"); None when none does.
    """
    c = X.mean(axis=0)
    D = X - c
    n = len(X)
    G = np.zeros((n, 3, 7))
    G[:, :, :3] = np.eye(3)
    # ω × D = −[D]× ω
    G[:, 0, 4], G[:, 0, 5] = D[:, 2], -D[:, 1]
    G[:, 1, 3], G[:, 1, 5] = -D[:, 2], D[:, 0]
    G[:, 2, 3], G[:, 2, 4] = D[:, 1], -D[:, 0]
    G[:, :, 6] = D
    G = G[:, dims, :].reshape(-1, 7)
    b = d[:, dims].reshape(-1)
    total = float(b @ b)
    if not total > 0:
        return None
    candidates = [("translation", [0, 1, 2])]
    if len(dims) >= 2:
        candidates += [("rotation", [0, 1, 2, 3, 4, 5]), ("scale", [0, 1, 2, 6]),
                       ("similarity", list(range(7)))]
    fits = []
    for kind, cols in candidates:
        row = np.zeros(7)
        sol, *_ = np.linalg.lstsq(G[:, cols], b, rcond=None)
        row[cols] = sol
        if kind == "rotation":
            # A rotation about an axis, not a screw, when that explains as much.
            w = row[3:6]
            nw = np.linalg.norm(w)
            if nw > 0:
                plain = row.copy()
                u = w / nw
                plain[:3] -= (plain[:3] @ u) * u
                r = b - G @ plain
                if 1 - float(r @ r) / total >= RIGID:
                    row = plain
        r = b - G @ row
        fits.append((kind, row, 1.0 - float(r @ r) / total))
    best = max(f[2] for f in fits)
    for kind, row, explained in fits:
        if explained >= RIGID and explained >= best - 0.05:
            # Drop what the fit cannot see (min-norm zeros) or does not need.
            row = np.where(np.abs(row) > 1e-12 * np.max(np.abs(row)), row, 0.0)
            return row, explained, kind
    return None


def _motion_words(pos: _Positions, members: list[int], d: np.ndarray, extent: float, places: _Places) -> str:
    """How the moving positions move: along a direction, a rigid motion or a deformation."""
    dims = pos.dims
    if len(members) == 1:
        u = d[members[0]]
        nu = np.linalg.norm(u)
        if not nu > 0:
            return ""
        u = u / nu
        if dims == [2]:
            return " (vertically)"
        return f" (along {_along(u)})"
    X = pos.xyz[members]
    fit = _fit_rigid(X, d[members], dims)
    if fit is None:
        return " by a deformation (not a rigid motion)"
    row, _, _ = fit
    names = describe_free(row[None, :], X.mean(axis=0), extent, places)
    if not names:
        return " by a deformation (not a rigid motion)"
    return " by " + _tidy(_join(names))


def _top_eigen(C: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k largest eigenpairs of a symmetric matrix, largest first."""
    C = 0.5 * (C + C.T)
    n = C.shape[0]
    k = min(k, n)
    if n > 800 and k < n - 1:
        try:
            from scipy.sparse.linalg import eigsh
            w, V = eigsh(C, k=k, which="LA")
            order = np.argsort(w)[::-1]
            return w[order], V[:, order]
        except Exception:  # noqa: BLE001 — fall back to the dense solver
            pass
    w, V = np.linalg.eigh(C)
    return w[::-1][:k], V[:, ::-1][:, :k]


def _labels(labels: list[str], which: np.ndarray, limit: int = 6) -> str:
    names = [labels[i] for i in which]
    if len(names) > limit:
        return ", ".join(names[:limit]) + f" and {len(names) - limit} more"
    return _join(names) if names else ""


def weak_geometry(result: LeastSquaresResult, *, stations: str | None, points: str | Sequence[str],
                  places: list[tuple[str, str, np.ndarray]] | None = None, ratio: float = RATIO,
                  max_unknowns: int = 3000, condition_limit: float = CONDITION_LIMIT,
                  scale: Scale = "a posteriori", max_directions: int = MAX_DIRECTIONS) -> list[str]:
    """Name the weak (near-singular) geometry of a solved adjustment.

    Parameters
    ----------
    result : LeastSquaresResult
        The solved adjustment (``BundleResult.lsq``, or :func:`sapgo.lsq.solve`'s
        result for a network).
    stations : str or None
        The exposure-station set (X_c, Y_c, Z_c first), or None (a network).
    points : str or sequence of str
        The point set(s). Position components are found by name ("X", "Y",
        "Z", "x", "y", "z", "H"; x east, y north, H up), else the first
        three; a 2-D network's positions lie in the plane Z = 0, a levelling
        network's on the Z axis.
    places : list of (kind, id, xyz), optional
        Named positions (kind "photo" or "point") to locate axes and centres
        as :func:`sapgo.bundle._datum.diagnose` does; default every station
        and point, at its adjusted position.
    ratio : float
        A position is weak when its largest σ semi-axis exceeds ``ratio``
        times the extent (largest distance of a station or point from their
        centroid).
    max_unknowns : int
        Largest number of unknowns for which the weak directions are computed
        (from the joint covariance); above it only the weak positions are named.
    condition_limit : float
        ``result.condition`` above which the problem is weak even when no σ
        exceeds ``ratio`` times the extent.
    scale : {"a posteriori", "a priori"}
        Scaling of the covariance judged.
    max_directions : int
        Largest number of weak directions named.

    Returns
    -------
    list of str
        One sentence per weak direction, empty when the geometry is not weak.
        The first says which positions are weak and how much, then how the
        weakest direction moves them, e.g. ``"weak geometry: σ of the
        positions of photos 6–25 and 45 points reach 1.5e+06 m, 3.5e+02× the
        block's extent of 4.3e+03 m; the weakest direction (σ 5e+06 m) moves
        photos 21–25 and 15 points by rotation about the axis at azimuth
        90.0°, elevation 0.3° (about X …, Y …, Z …)"``; the others ``"weak
        geometry: another weak direction (σ …) moves …"``. The σ of a direction
        is that of the unit combination of all position coordinates [m].

    Never raises on odd input (NaN σ, fixed or empty sets): what cannot be
    judged is left out; an unexpected failure of the check itself is one
    sentence saying so (so that the verdict's geometry rung does not pass).
    """
    try:
        return _weak_geometry(result, stations, points, places, ratio, max_unknowns, condition_limit, scale,
                              max_directions)
    except Exception as exc:  # noqa: BLE001 — a diagnosis must not break the report it is part of
        # Not "no weak direction": what was not judged cannot pass the rung.
        return [f"weak geometry not judged: the check failed ({type(exc).__name__}: {exc})"]


def _weak_geometry(result: LeastSquaresResult, stations: str | None, points: str | Sequence[str],
                   places: list[tuple[str, str, np.ndarray]] | None, ratio: float, max_unknowns: int,
                   condition_limit: float, scale: Scale, max_directions: int) -> list[str]:
    pos = _positions(result, stations, points)
    n = len(pos.ids)
    if n == 0:
        return []
    what = "block" if stations and "photo" in pos.kind else "network"
    centre = pos.xyz.mean(axis=0)
    extent = float(np.max(np.linalg.norm(pos.xyz - centre, axis=1)))
    L = extent if np.isfinite(extent) and extent > 0 else 1.0
    limit = ratio * L

    # Per position: the largest semi-axis of its error ellipsoid.
    semi = np.full(n, np.nan)
    for name in dict.fromkeys(pos.sets):
        try:
            B = np.asarray(result.block_covariances(name, scale), dtype=float)
        except Exception:  # noqa: BLE001
            continue
        ks = np.flatnonzero(np.array(pos.sets) == name)
        c = pos.comps[ks[0]]                      # the same for every block of a set
        S = B[pos.blocks[ks]][:, c][:, :, c]
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        finite = np.all(np.isfinite(S), axis=(1, 2))
        if finite.any():
            semi[ks[finite]] = np.sqrt(np.clip(np.linalg.eigvalsh(S[finite])[:, -1], 0.0, None))
        infinite = ~finite & np.any(np.diagonal(S, axis1=1, axis2=2) == np.inf, axis=1)
        semi[ks[infinite]] = np.inf
    with np.errstate(invalid="ignore"):
        weak = semi > limit
    cond = float(result.condition) if result.condition is not None else float("nan")
    ill = bool(np.isfinite(cond) and cond > condition_limit) or cond == np.inf
    if not weak.any() and not ill:
        return []

    p = int(result.n_unknowns)
    places_obj = _Places(places if places is not None else
                         [(pos.kind[k], pos.ids[k], pos.xyz[k]) for k in range(n)], extent)
    places_obj.tol = PLACE_TOL * L
    cond_words = f" (condition number {cond:.2g})" if ill else ""

    if weak.any():
        worst = float(np.nanmax(semi[weak]))
        members = pos.select(weak)
        one = len(members) == 1
        head = (f"weak geometry: σ of the position{'' if one else 's'} of {_which(pos, members, alone=False)} "
                f"reach{'es' if one else ''} {_fmt(worst)} m, {_times(worst / L)} the {what}'s extent of "
                f"{_fmt(extent)} m{cond_words}")
        dirs = _position_directions(result, pos, scale, max_directions) if p <= max_unknowns else None
        if dirs is None:
            return [head + (f"; the direction is not computed ({p} unknowns, above {max_unknowns})"
                            if p > max_unknowns else "")]
        out = []
        for j, (sigma, d) in enumerate(dirs):
            if j > 0 and not (sigma * np.linalg.norm(d, axis=1).max() > limit):
                break
            words = _direction_words(pos, d, extent, places_obj)
            if j == 0:
                out.append(f"{head}; the weakest direction (σ {_fmt(sigma)} m) moves {words}")
            else:
                out.append(f"weak geometry: another weak direction (σ {_fmt(sigma)} m) moves {words}")
        return out or [head]

    # Only the condition number says so.
    largest = np.nanmax(semi) if np.any(np.isfinite(semi)) else float("nan")
    where = (f" (the largest is {_fmt(largest)} m, of {_which(pos, [int(np.nanargmax(semi))], alone=False)})"
             if np.isfinite(largest) else "")
    head = (f"weak geometry: the condition number {cond:.2g} exceeds {condition_limit:.2g} although no σ of a "
            f"position reaches {ratio:g}× the {what}'s extent of {_fmt(extent)} m{where}")
    if p > max_unknowns:
        return [head + f"; the direction is not computed ({p} unknowns, above {max_unknowns})"]
    found = _equilibrated_direction(result, pos, scale)
    if found is None:
        return [head]
    d, others = found
    parts = []
    if np.linalg.norm(d, axis=1).max() > 0:
        parts.append("moves " + _direction_words(pos, d, extent, places_obj))
    if others:
        parts.append(("also changes " if parts else "changes ") + others)
    return [head + ("; the weakest direction " + " and ".join(parts) if parts else "")]


def _direction_words(pos: _Positions, d: np.ndarray, extent: float, places: _Places) -> str:
    m = np.linalg.norm(d, axis=1)
    members = pos.select(m > MOVING * m.max())
    return _which(pos, members) + _motion_words(pos, members, d, extent, places)


def _position_directions(result: LeastSquaresResult, pos: _Positions, scale: Scale, k: int
                         ) -> list[tuple[float, np.ndarray]] | None:
    """The k largest eigenpairs of the joint covariance of all positions: (σ [m], displacement (n, 3))."""
    sel = [(s, int(b)) for s, b in zip(pos.sets, pos.blocks)]
    target = [(j, a) for j in range(len(sel)) for a in pos.axes[j]]
    C = None
    try:
        # The position components alone (half the columns of whole station blocks).
        index = result.problem.unknown_index()
        cols = np.concatenate([index[s][b][pos.comps[j]] for j, (s, b) in enumerate(sel)])
        free = cols >= 0
        factor = result.variance_factor if scale == "a posteriori" else 1.0
        C = np.zeros((cols.size, cols.size))
        C[np.ix_(free, free)] = factor * np.asarray(result.cov.sub(cols[free]), dtype=float)
    except Exception:  # noqa: BLE001 — the public (whole-block) form instead
        C = None
    if C is None:
        sizes = [result.problem.parameter_sets[s].size for s, _ in sel]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        rows = np.concatenate([offsets[j] + np.array(pos.comps[j], dtype=int) for j in range(len(sel))])
        try:
            C = result.covariance_of(sel, scale)[np.ix_(rows, rows)]
        except Exception:  # noqa: BLE001
            return None
    if not np.all(np.isfinite(C)) or not np.any(C):
        return None
    w, V = _top_eigen(C, k + 2)
    keep = w > 0
    w, V = w[keep], V[:, keep]
    sigma, V = _localize(C, np.sqrt(w), V)
    out = []
    for sg, v in list(zip(sigma, V.T))[:k]:
        d = np.zeros((len(sel), 3))
        for (j, a), x in zip(target, v):
            d[j, a] = x
        out.append((float(sg), d))
    return out


def _varimax(V: np.ndarray, iterations: int = 200, tol: float = 1e-10) -> np.ndarray:
    """Orthogonal rotation of the columns of V maximising the variance of their squared entries (Kaiser)."""
    p, k = V.shape
    R = np.eye(k)
    objective = 0.0
    for _ in range(iterations):
        Lr = V @ R
        u, sv, vt = np.linalg.svd(V.T @ (Lr ** 3 - Lr * (np.sum(Lr ** 2, axis=0) / p)))
        R = u @ vt
        if sv.sum() <= objective * (1 + tol):
            break
        objective = sv.sum()
    return V @ R


def _localize(C: np.ndarray, sigma: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Within every cluster of near-equal σ (ratio below DEGENERATE) any rotation of the
    eigenvectors is as good an answer and rounding picks one at random: take the most
    local one (varimax), each direction's σ its own √(vᵀ C v), largest first."""
    sigma, V = sigma.copy(), V.copy()
    start = 0
    for i in range(1, sigma.size + 1):
        if i < sigma.size and sigma[i - 1] < DEGENERATE * sigma[i]:
            continue
        if i - start > 1:
            Vc = _varimax(V[:, start:i])
            sc = np.sqrt(np.maximum(np.einsum("ij,ij->j", Vc, C @ Vc), 0.0))
            order = np.argsort(sc)[::-1]
            V[:, start:i], sigma[start:i] = Vc[:, order], sc[order]
        start = i
    return sigma, V


def _equilibrated_direction(result: LeastSquaresResult, pos: _Positions, scale: Scale
                            ) -> tuple[np.ndarray, str] | None:
    """The weakest direction of all unknowns, equilibrated by the Jacobian's
    column norms (as the solver's condition number): the 1σ displacement of
    every position (n, 3) and the other unknowns it changes, in words."""
    problem = result.problem
    try:
        Q = np.asarray(result.covariance(scale), dtype=float)
    except Exception:  # noqa: BLE001
        return None
    if not np.all(np.isfinite(Q)) or Q.shape[0] == 0:
        return None
    index = problem.unknown_index()
    try:
        zeros = {s: np.zeros(ps.values.shape + (1,)) for s, ps in problem.parameter_sets.items()}
        _, norms = jacobian_products(problem, zeros)
        D = np.zeros(Q.shape[0])
        for s, idx in index.items():
            D[idx[idx >= 0]] = norms[s][idx >= 0]
    except Exception:  # noqa: BLE001 — the σ instead
        D = np.zeros(Q.shape[0])
    if not np.all(np.isfinite(D)) or not np.any(D > 0):
        sd = np.sqrt(np.clip(np.diag(Q), 0, None))
        D = np.where(sd > 0, 1.0 / np.where(sd > 0, sd, 1.0), 1.0)
    D = np.where(D > 0, D, 1.0)
    w, V = _top_eigen(D[:, None] * Q * D[None, :], 1)
    if not (w.size and w[0] > 0):
        return None
    v = V[:, 0]
    dx = v / D * np.sqrt(w[0])
    d = np.zeros((len(pos.ids), 3))
    is_position = np.zeros(Q.shape[0], dtype=bool)
    for k in range(len(pos.ids)):
        idx = index[pos.sets[k]][pos.blocks[k]]
        for c, a in zip(pos.comps[k], pos.axes[k]):
            if idx[c] >= 0:
                d[k, a] = dx[idx[c]]
                is_position[idx[c]] = True
    big = np.abs(v) >= MOVING * np.abs(v).max()
    if not np.any(big & is_position):
        d[:] = 0.0                     # the positions hardly take part
    return d, _labels(result.labels, np.flatnonzero(big & ~is_position))
