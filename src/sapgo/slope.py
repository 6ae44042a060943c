"""Slope accuracy (Wong 1974, §5): the slope between two points and its standard error.

The slope from point i to point j is (Eq. 5.1)::

    S_ij = atan((h_j − h_i) / D) = atan(Δh / D),   D = √((X_j − X_i)² + (Y_j − Y_i)²)

Its standard error is given here two ways:

* **rigorously**, ``σ_S² = J C Jᵀ`` with ``J = ∂S/∂(X_i, Y_i, Z_i, X_j, Y_j, Z_j)``
  and ``C`` the *joint* 6 × 6 covariance of the two points, cross-covariance
  included (:func:`sapgo.derived.point_covariance`). Two points of one
  THREED model share the transformation's errors, two points of a SAPGO-A
  block those of the orientations: their heights are correlated, and
  ``σ_Δh² = σ_hi² + σ_hj² − 2 ρ σ_hi σ_hj`` can be far from ``2 σ_h²``;
* **by the 1974 formulas**, which take the two points as independent:

  - Eq. (5.3): ``σ_S² = [1 + (Δh/D)²]⁻² [σ_Δh²/D² + (Δh/D²)² σ_D²]``, here with
    ``σ_Δh² = σ_hi² + σ_hj²`` and ``σ_D² = [ΔX² (σ_Xi² + σ_Xj²) + ΔY² (σ_Yi² + σ_Yj²)] / D²``
    (Eqs. 5.4 and 5.5 before their equal-σ assumption) — :func:`sigma_slope_eq53`;
  - Eqs. (5.6)/(5.7), all four horizontal σ equal to σ_XY and both elevation
    σ equal to σ_h: ``σ_S = c [1 + (Δh/D)²]⁻¹ [σ_h²/D² + (Δh/D²)² σ_XY²]^½`` —
    :func:`sigma_slope_eq57`;
  - Eq. (5.8), the σ_XY term neglected (D ≫ Δh):
    ``σ_S = c σ_h / (D [1 + (Δh/D)²])`` — :func:`sigma_slope_eq58`.

  As in §5.2, σ_h is the mean of the two end points' elevation σ (and σ_XY,
  here, the mean of their four horizontal σ).

Two remarks on the printed text:

* **Eq. (5.5) is misprinted**: ``σ_D² = D² {(X_j − X_i)² σ_Xj² + …}`` must read
  ``σ_D² = D⁻² {…}`` (∂D/∂X_j = (X_j − X_i)/D); only then does ``{2D²} σ_XY²``
  give the printed result ``σ_D² = 2 σ_XY²``. The correct formula is
  implemented. (Eq. 5.6 also writes ``(h/D)²`` for ``(Δh/D)²``.)
* **The constants c** of Eq. (5.7) are those of ``c = 1.414`` (√2 to four
  digits) times the unit conversion, not of √2 itself:

  ======  =========  ===============================  =============================
  unit    printed    1.414 · (180/π)ᵏ · 60ᵐ           exact √2 · (180/π)ᵏ · 60ᵐ
  ======  =========  ===============================  =============================
  rad     1.414      1.414                            1.414214
  deg     81.016     81.0162                          81.0285
  min     4861       4860.97                          4861.71
  sec     2.916e5    2.91658e5                        2.91702e5 (would print 2.917e5)
  ======  =========  ===============================  =============================

  so the printed values are 0.015–0.035 % below the exact ones — far below
  the digits of any σ they give. ``constants="printed"`` (default) uses them
  as printed, ``"exact"`` the exact values.

Units: metres and radians inside; :meth:`SlopeTable.sigma_in` converts to
degrees, minutes or seconds of arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Mapping, Sequence

import numpy as np

from .derived import _unknown, pair_derived, point_covariance, point_ids, slope_angle
from .errors import InputError

__all__ = ["C_PRINTED", "C_EXACT", "PairError", "SlopeTable", "chain_pairs", "slope", "sigma_slope_eq53",
           "sigma_slope_eq57", "sigma_slope_eq58", "format_dm"]

AngleUnit = Literal["rad", "deg", "min", "sec"]
Constants = Literal["printed", "exact"]

#: Radians per unit.
_PER_UNIT = {"rad": 1.0, "deg": math.pi / 180.0, "min": math.pi / 180.0 / 60.0, "sec": math.pi / 180.0 / 3600.0}
#: The constant c of Eq. (5.7) as printed in Wong (1974), per unit of σ_S.
C_PRINTED: dict[str, float] = {"rad": 1.414, "deg": 81.016, "min": 4861.0, "sec": 2.916e5}
#: √2 converted exactly: 1.41421, 81.0285, 4861.71, 291702.
C_EXACT: dict[str, float] = {u: math.sqrt(2.0) / f for u, f in _PER_UNIT.items()}


def _c(unit: str, constants: str) -> float:
    if unit not in _PER_UNIT:
        raise ValueError(f"unit must be one of {tuple(_PER_UNIT)}, got {unit!r}")
    if constants not in ("printed", "exact"):
        raise ValueError(f"constants must be 'printed' or 'exact', got {constants!r}")
    return (C_PRINTED if constants == "printed" else C_EXACT)[unit]


def sigma_slope_eq53(dh: np.ndarray, D: np.ndarray, sigma_dh: np.ndarray, sigma_D: np.ndarray) -> np.ndarray:
    """Eq. (5.3): σ of the slope [rad] from σ_Δh and σ_D [m].

    ``σ_S = [1 + (Δh/D)²]⁻¹ [σ_Δh²/D² + (Δh/D²)² σ_D²]^½`` — exact first-order
    propagation when Δh and D are uncorrelated. Vectorised; D, Δh in metres.
    """
    dh, D = np.asarray(dh, dtype=float), np.asarray(D, dtype=float)
    t = dh / D
    return np.sqrt(np.asarray(sigma_dh) ** 2 / D ** 2 + (dh / D ** 2) ** 2 * np.asarray(sigma_D) ** 2) / (1.0 + t * t)


def sigma_slope_eq57(dh: np.ndarray, D: np.ndarray, sigma_h: np.ndarray, sigma_xy: np.ndarray,
                     unit: AngleUnit = "rad", constants: Constants = "printed") -> np.ndarray:
    """Eqs. (5.6)/(5.7): σ of the slope from σ_h and σ_XY [m], in ``unit``.

    ``σ_S = c [1 + (Δh/D)²]⁻¹ [σ_h²/D² + (Δh/D²)² σ_XY²]^½`` with c from
    :data:`C_PRINTED` (or :data:`C_EXACT`): 1.414 rad, 81.016 deg, 4861 min,
    2.916·10⁵ sec. It assumes σ_hi = σ_hj = σ_h (Eq. 5.4: σ_Δh² = 2σ_h²) and
    all four horizontal σ equal to σ_XY (Eq. 5.5, corrected: σ_D² = 2σ_XY²),
    and the two points independent.
    """
    dh, D = np.asarray(dh, dtype=float), np.asarray(D, dtype=float)
    t = dh / D
    return _c(unit, constants) * np.sqrt(np.asarray(sigma_h) ** 2 / D ** 2
                                         + (dh / D ** 2) ** 2 * np.asarray(sigma_xy) ** 2) / (1.0 + t * t)


def sigma_slope_eq58(dh: np.ndarray, D: np.ndarray, sigma_h: np.ndarray,
                     unit: AngleUnit = "rad", constants: Constants = "printed") -> np.ndarray:
    """Eq. (5.8): ``σ_S = c σ_h / (D [1 + (Δh/D)²])`` in ``unit`` (σ_h, D, Δh in m).

    Eq. (5.7) without its σ_XY term, which §5.2 found negligible for the
    Apollo 15 profiles (D ≫ Δh).
    """
    dh, D = np.asarray(dh, dtype=float), np.asarray(D, dtype=float)
    t = dh / D
    return _c(unit, constants) * np.asarray(sigma_h, dtype=float) / (D * (1.0 + t * t))


def format_dm(angle_rad: float, decimals: int = 1) -> str:
    """An angle as signed degrees and minutes, ``-1°23.4'`` (Table 15's slopes)."""
    total = round(abs(float(angle_rad)) * 180.0 / math.pi * 60.0, decimals)
    d, m = divmod(total, 60.0)
    m = round(m, decimals)
    if m >= 60.0:
        d, m = d + 1, m - 60.0
    sign = "-" if angle_rad < 0 and total > 0 else ""
    return f"{sign}{int(d)}°{m:0{3 + decimals if decimals else 2}.{decimals}f}'"


class PairError(InputError):
    """A bad pair: ``pair`` is its index in the list given, ``field`` the
    end (``"from"``, ``"to"``) or ``None``, for callers that map it to a line."""

    def __init__(self, message: str, pair: int, field: str | None = None) -> None:
        super().__init__(message)
        self.pair = pair
        self.pair_field = field


def chain_pairs(points: Sequence[str]) -> list[tuple[str, str]]:
    """Consecutive pairs of a profile: ``[a, b, c, d]`` → ``[(a, b), (b, c), (c, d)]``."""
    points = [str(p) for p in points]
    if len(points) < 2:
        raise InputError(f"a chain needs at least two points, got {len(points)}")
    return list(zip(points[:-1], points[1:]))


@dataclass
class SlopeTable:
    """Slopes of pairs of points with their standard errors (Wong 1974, §5, Table 15).

    Every array has one entry per pair, in the order given. Lengths in metres,
    angles and their σ in radians (see :meth:`sigma_in` for other units).

    Attributes
    ----------
    from_ids, to_ids : list of str
    from_xyz, to_xyz : ndarray, shape (m, 3) [m]
    distance : ndarray (m,)
        Horizontal distance D [m].
    height_difference : ndarray (m,)
        Δh = h_j − h_i [m].
    slope : ndarray (m,)
        S = atan(Δh/D) [rad], positive uphill from ``from`` to ``to``.
    sigma : ndarray (m,)
        Rigorous σ of S from the joint 6 × 6 covariance of both points [rad].
    sigma_independent : ndarray (m,)
        The same propagation with the cross-covariance of the two points set to
        zero (each point's own 3 × 3 kept) [rad]: what the cross-covariance
        changes, alone.
    sigma_eq53, sigma_eq57, sigma_eq58 : ndarray (m,)
        By Eq. (5.3) (independent points, uncorrelated coordinates), Eq. (5.7)
        and Eq. (5.8), with the exact √2 [rad]; :meth:`sigma_in` with
        ``constants="printed"`` gives them with the printed c.
    sigma_h : ndarray (m,)
        Mean of the two end points' elevation σ [m] (§5.2), from ``formula_sigma`` where given.
    sigma_xy : ndarray (m,)
        Mean of their four horizontal σ [m].
    sigma_dh, sigma_D : ndarray (m,)
        Rigorous σ of Δh and D [m].
    rho_h : ndarray (m,)
        Correlation of the two end points' elevations (0 for independent points).
    covariance : ndarray (m, m)
        Rigorous joint covariance of all the slopes [rad²]: pairs that share a
        point, or a model, are correlated.
    scale : str or None
        Scaling of the covariance it came from ("a posteriori", "a priori").
    constants : {"printed", "exact"}
        The constants c used by :meth:`sigma_in` for Eqs. (5.7)/(5.8).
    """

    from_ids: list[str]
    to_ids: list[str]
    from_xyz: np.ndarray
    to_xyz: np.ndarray
    distance: np.ndarray
    height_difference: np.ndarray
    slope: np.ndarray
    sigma: np.ndarray
    sigma_independent: np.ndarray
    sigma_eq53: np.ndarray
    sigma_eq57: np.ndarray
    sigma_eq58: np.ndarray
    sigma_h: np.ndarray
    sigma_xy: np.ndarray
    sigma_dh: np.ndarray
    sigma_D: np.ndarray
    rho_h: np.ndarray
    covariance: np.ndarray
    scale: str | None = None
    constants: str = "printed"
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.from_ids)

    def sigma_in(self, kind: Literal["rigorous", "independent", "eq53", "eq57", "eq58"] = "rigorous",
                 unit: AngleUnit = "min") -> np.ndarray:
        """σ of the slopes by ``kind`` in ``unit`` (rad, deg, min, sec).

        Eqs. (5.7) and (5.8) use the constant c for that unit
        (``self.constants``: as printed, e.g. 4861 for minutes, or exact);
        the others are converted exactly.
        """
        if kind == "eq57":
            return sigma_slope_eq57(self.height_difference, self.distance, self.sigma_h, self.sigma_xy,
                                    unit, self.constants)
        if kind == "eq58":
            return sigma_slope_eq58(self.height_difference, self.distance, self.sigma_h, unit, self.constants)
        arr = {"rigorous": self.sigma, "independent": self.sigma_independent, "eq53": self.sigma_eq53}.get(kind)
        if arr is None:
            raise ValueError(f"kind must be rigorous, independent, eq53, eq57 or eq58, got {kind!r}")
        _c(unit, "exact")
        return arr / _PER_UNIT[unit]


def _source(source: object, ids: Sequence[str] | None) -> tuple[list[str], object]:
    """The ids a source offers, and a function giving (values, cov) for a subset."""
    if isinstance(source, tuple):
        if len(source) != 2:
            raise InputError("a (values, covariance) tuple is expected")
        values = np.asarray(source[0], dtype=float).reshape(-1, 3)
        n = values.shape[0]
        cov = np.asarray(source[1], dtype=float)
        if cov.shape == (n, 3, 3):  # independent points
            from scipy.linalg import block_diag
            cov = block_diag(*cov)
        if cov.shape != (3 * n, 3 * n):
            raise InputError(f"covariance of {n} points must have shape ({3 * n}, {3 * n}) or ({n}, 3, 3), "
                             f"got {cov.shape}")
        names = [str(i) for i in (ids if ids is not None else range(n))]
        if len(names) != n:
            raise InputError(f"{len(names)} ids for {n} points")
        if len(set(names)) != n:
            raise InputError("point ids must be distinct")
        pos = {p: k for k, p in enumerate(names)}

        def take(sel: list[str]) -> tuple[np.ndarray, np.ndarray]:
            k = np.array([pos[p] for p in sel], dtype=np.intp)
            cols = (3 * k[:, None] + np.arange(3)).ravel()
            return values[k], cov[np.ix_(cols, cols)]
        return names, take
    names = point_ids(source)
    return names, lambda sel: point_covariance(source, sel)


def slope(source: object, pairs: Sequence[tuple[str, str]] | None = None, *,
          chain: Sequence[str] | None = None, ids: Sequence[str] | None = None,
          constants: Constants = "printed", require_covariance: bool = True,
          formula_sigma: Mapping[str, np.ndarray] | None = None) -> SlopeTable:
    """Slopes between pairs of points and their σ, rigorous and by Eqs. (5.3)–(5.8).

    Parameters
    ----------
    source : ThreedResult, BundleResult, or tuple (values, cov)
        An adjustment (points and joint covariance through
        :func:`sapgo.derived.point_covariance`, in the result's scaling), or
        coordinates ``values`` (n, 3) [m] with their joint covariance
        (3n, 3n) — or (n, 3, 3) for independent points — [m²].
    pairs : sequence of (from, to), optional
        Point ids (for a tuple source: ``ids``, default ``"0"``, ``"1"``, …).
    chain : sequence of ids, optional
        A profile instead of ``pairs``: its consecutive pairs.
    ids : sequence of str, optional
        Ids of the points of a tuple source.
    constants : {"printed", "exact"}
        The c of Eqs. (5.7)/(5.8) used by :meth:`SlopeTable.sigma_in`.
    require_covariance : bool
        Refuse a point whose covariance is zero (an error-free, i.e. fixed,
        control point): the 1974 formulas, which average the two end points'
        σ, are meaningless for it. Default True.
    formula_sigma : mapping of id to array (σX, σY, σZ) [m], optional
        The σ to feed the 1974 formulas (σ_h, σ_XY, Eq. 5.3's σ_Δh and σ_D)
        instead of ``√diag`` of the covariance — e.g. THREED's σ by
        Eq. (4.10), which the 1974 program printed (Table 14) and §5.2 used.
        Points not named keep their own. The rigorous σ is unaffected.

    Returns
    -------
    SlopeTable

    Raises
    ------
    PairError
        A pair naming an unknown point, a point to itself, two points on one
        vertical (D = 0: the slope is ±90° and not differentiable), or (with
        ``require_covariance``) a point without covariance; ``pair`` says which.
    InputError
        No pairs, or both or neither of ``pairs`` and ``chain``.
    """
    if (pairs is None) == (chain is None):
        raise InputError("give either pairs or chain")
    pairs = chain_pairs(chain) if chain is not None else [(str(a), str(b)) for a, b in pairs]
    if not pairs:
        raise InputError("no pairs of points given")
    names, take = _source(source, ids)
    known = set(names)
    for k, (a, b) in enumerate(pairs):
        for end, pid in (("from", a), ("to", b)):
            if pid not in known:
                if not isinstance(source, tuple):  # the result says why (e.g. a check point)
                    raise PairError(_unknown(source, pid).reason, k, end)
                more = ", …" if len(names) > 12 else ""
                raise PairError(f"unknown point '{pid}' (known: {', '.join(names[:12])}{more})", k, end)
        if a == b:
            raise PairError(f"pair from point '{a}' to itself: a slope needs two points", k, "to")
    order = list(dict.fromkeys(p for pair in pairs for p in pair))
    pos = {p: k for k, p in enumerate(order)}
    values, cov = take(order)
    var = np.diagonal(cov).reshape(-1, 3)
    if require_covariance:
        for k, (a, b) in enumerate(pairs):
            for end, pid in (("from", a), ("to", b)):
                if not np.any(var[pos[pid]] > 0):
                    raise PairError(f"point '{pid}' has no covariance (σ 0: an error-free, fixed control point); "
                                    "its slope σ would rest on the other point alone", k, end)
    idx = np.array([[pos[a], pos[b]] for a, b in pairs], dtype=np.intp)
    p, q = values[idx[:, 0]], values[idx[:, 1]]
    d = q - p
    D = np.hypot(d[:, 0], d[:, 1])
    flat = np.flatnonzero(~(D > 1e-9 * np.maximum(np.abs(d[:, 2]), 1.0)))
    if flat.size:
        k = int(flat[0])
        raise PairError(f"points '{pairs[k][0]}' and '{pairs[k][1]}' are on one vertical (horizontal distance "
                        f"{D[k]:.3g} m): the slope is ±90° and its σ undefined", k, "to")

    res = pair_derived(values, cov, idx, slope_angle, labels=[f"{a}→{b}" for a, b in pairs])
    S, sig = res.value, res.std
    # 6 × 6 blocks of each pair: own blocks and the cross block.
    c3 = 3 * idx[:, :, None] + np.arange(3)  # (m, 2, 3)
    cols = c3.reshape(-1, 6)
    C6 = cov[cols[:, :, None], cols[:, None, :]]
    _, J6 = slope_angle(p, q)
    C6_ind = C6.copy()
    C6_ind[:, :3, 3:] = 0.0
    C6_ind[:, 3:, :3] = 0.0
    sig_ind = np.sqrt(np.einsum("ni,nij,nj->n", J6, C6_ind, J6))
    fvar = var.copy()
    for pid, sg in (formula_sigma or {}).items():
        if str(pid) in pos:
            fvar[pos[str(pid)]] = np.asarray(sg, dtype=float).reshape(3) ** 2
    var_p, var_q = fvar[idx[:, 0]], fvar[idx[:, 1]]
    s_p, s_q = np.sqrt(var_p), np.sqrt(var_q)
    dh = d[:, 2]
    # Eq. (5.3) with Eqs. (5.4)/(5.5) before their equal-σ assumption
    # (points independent, coordinates uncorrelated).
    sdh_ind = np.sqrt(var_p[:, 2] + var_q[:, 2])
    sD_ind = np.sqrt(d[:, 0] ** 2 * (var_p[:, 0] + var_q[:, 0]) + d[:, 1] ** 2 * (var_p[:, 1] + var_q[:, 1])) / D
    sigma_h = 0.5 * (s_p[:, 2] + s_q[:, 2])
    sigma_xy = 0.25 * (s_p[:, 0] + s_p[:, 1] + s_q[:, 0] + s_q[:, 1])
    # Rigorous σ of Δh and D: the (0,0,−1,0,0,1) and ∂D rows through C6.
    Jh = np.zeros((len(pairs), 6))
    Jh[:, 2], Jh[:, 5] = -1.0, 1.0
    uq = np.stack([d[:, 0] / D, d[:, 1] / D, np.zeros_like(D)], axis=-1)
    JD = np.concatenate([-uq, uq], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        shh = np.sqrt(C6[:, 2, 2] * C6[:, 5, 5])  # of the covariance, whatever feeds the formulas
        rho = np.where(shh > 0, C6[:, 2, 5] / shh, 0.0)
    notes = []
    if not require_covariance and np.any(sigma_h == 0):
        notes.append("some pairs join two points without elevation σ: their σ by Eqs. (5.7)/(5.8) is 0")
    return SlopeTable(
        from_ids=[a for a, _ in pairs], to_ids=[b for _, b in pairs], from_xyz=p, to_xyz=q,
        distance=D, height_difference=dh, slope=S, sigma=sig, sigma_independent=sig_ind,
        sigma_eq53=sigma_slope_eq53(dh, D, sdh_ind, sD_ind),
        sigma_eq57=sigma_slope_eq57(dh, D, sigma_h, sigma_xy, "rad", "exact"),
        sigma_eq58=sigma_slope_eq58(dh, D, sigma_h, "rad", "exact"),
        sigma_h=sigma_h, sigma_xy=sigma_xy,
        sigma_dh=np.sqrt(np.einsum("ni,nij,nj->n", Jh, C6, Jh)),
        sigma_D=np.sqrt(np.einsum("ni,nij,nj->n", JD, C6, JD)),
        rho_h=rho, covariance=res.covariance, scale=getattr(source, "scale", None),
        constants=constants, notes=notes)
