"""Propagation of variance to derived quantities (Wong 1974, §5.1).

Any quantity computed from adjusted unknowns, ``y = f(x)``, has the
covariance ``C_y = J C_x Jᵀ`` to first order, with ``J = ∂f/∂x`` at the
adjusted values. :func:`derived` does that for any function, with an analytic
Jacobian when one is given and a numerical one otherwise. The common
quantities of two ground points — horizontal distance, slope distance, height
difference, slope angle, azimuth — and the angle between two planes come with
analytic Jacobians, vectorised over pairs.

The covariance that matters is the *joint* one: two points of one THREED model
share the errors of the seven transformation parameters, and two points of a
SAPGO-A block share those of the orientations, so the cross-covariance between
their coordinates is not zero, and a quantity relating them (a height
difference, a slope) is more — or less — precise than their separate σ
suggest. :func:`point_covariance` gives the joint ``3n × 3n`` covariance of any
points of a :class:`~sapgo.threed.ThreedResult` or a
:class:`~sapgo.bundle.BundleResult`.

Units are SI throughout: metres, radians, m², rad², m·rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from .errors import InputError

__all__ = ["Derived", "derived", "pair_derived", "point_covariance", "point_ids",
           "horizontal_distance", "slope_distance", "height_difference", "slope_angle", "azimuth",
           "plane_angle", "QUANTITIES"]

#: Relative step of central differences: ε^(1/3) balances the truncation
#: error (∝ h²) against rounding (∝ ε/h).
_CENTRAL_STEP = float(np.finfo(float).eps) ** (1.0 / 3.0)


@dataclass(frozen=True)
class Derived:
    """Derived quantities with their propagated covariance.

    Attributes
    ----------
    value : ndarray, shape (m,)
        ``f(x)``, in the units ``f`` returns (SI: m, rad).
    covariance : ndarray, shape (m, m)
        ``J C Jᵀ``, in the squared units of ``value``.
    jacobian : ndarray, shape (m, k)
        ``∂f/∂x`` at ``x``.
    labels : list of str or None
        One per quantity, as given.
    method : {"analytic", "central", "complex-step"}
        How the Jacobian was obtained.
    """

    value: np.ndarray
    covariance: np.ndarray
    jacobian: np.ndarray
    labels: list[str] | None
    method: str

    @property
    def std(self) -> np.ndarray:
        """Standard errors, shape (m,): ``√diag C``."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix, shape (m, m); NaN rows and columns where σ is 0."""
        s = self.std
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(s, s)

    def __len__(self) -> int:
        return self.value.size


def _check_cov(x: np.ndarray, cov: np.ndarray) -> np.ndarray:
    k = x.size
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (k, k):
        raise InputError(f"covariance must have shape ({k}, {k}) for {k} unknowns, got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise InputError("covariance has non-finite entries")
    if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-300 + 1e-12 * float(np.abs(cov).max(initial=0.0))):
        raise InputError("covariance is not symmetric")
    return cov


def _central_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Central differences with the step of component k scaled to
    ``max(|x_k|, σ_k)``: to |x_k| so that ``x_k ± h`` differ from ``x_k`` in
    enough digits (rounding), to σ_k so that a small unknown with a large σ
    (an angle near 0) is differenced over the range its errors span."""
    scale = np.maximum(np.abs(x), np.sqrt(np.clip(np.diag(cov), 0.0, None)))
    h = _CENTRAL_STEP * np.where(scale > 0, scale, 1.0)
    cols = []
    for k in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[k] += h[k]
        xm[k] -= h[k]
        hk = xp[k] - xm[k]  # the step actually taken, after rounding of x ± h
        cols.append((np.atleast_1d(np.asarray(f(xp), dtype=float))
                     - np.atleast_1d(np.asarray(f(xm), dtype=float))) / hk)
    return np.stack(cols, axis=-1)


def derived(f: Callable[[np.ndarray], np.ndarray | float], x: np.ndarray, cov: np.ndarray, *,
            jacobian: np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
            labels: Sequence[str] | None = None,
            method: Literal["central", "complex-step"] = "central") -> Derived:
    """Value and covariance of ``y = f(x)`` by the law of propagation of variance.

    ``C_y = J C_x Jᵀ`` with ``J = ∂f/∂x`` at ``x`` — first order, as
    Eq. (5.2) of Wong (1974); good while ``f`` is nearly linear over the
    range of the errors (a few σ).

    Parameters
    ----------
    f : callable, ndarray (k,) -> float or ndarray (m,)
        The derived quantities; units are those ``f`` returns (SI: m, rad).
    x : array_like, shape (k,)
        Adjusted values of the unknowns (SI).
    cov : array_like, shape (k, k)
        Their joint covariance (SI, squared units). Rows of zeros (fixed
        unknowns) are allowed.
    jacobian : ndarray (m, k), or callable ndarray (k,) -> ndarray (m, k), optional
        The analytic Jacobian; when omitted it is computed numerically.
    labels : sequence of str, optional
        One name per quantity, carried into the result.
    method : {"central", "complex-step"}
        Numerical Jacobian without ``jacobian``: central differences with a
        step ``ε^(1/3)·max(|x_k|, σ_k)`` per component (relative error about
        ε^(2/3) ≈ 4·10⁻¹¹ for smooth ``f``), or the complex step
        (:func:`sapgo.lsq._derivatives.complex_step_jacobian`), exact to
        rounding but only for ``f`` that is real-analytic and written with
        operations that carry complex numbers through (``np.sqrt``,
        ``np.arctan``, arithmetic — not ``abs``, ``np.hypot`` or
        ``np.arctan2``, which would silently give wrong derivatives; hence
        not the default).

    Returns
    -------
    Derived

    Examples
    --------
    The horizontal distance of two independent points, σ 1 m per coordinate:

    >>> import numpy as np
    >>> from sapgo.derived import derived
    >>> x = np.array([0.0, 0.0, 0.0, 300.0, 400.0, 10.0])
    >>> d = derived(lambda v: np.sqrt((v[3] - v[0]) ** 2 + (v[4] - v[1]) ** 2), x, np.eye(6))
    >>> round(float(d.value[0]), 6), round(float(d.std[0]), 6)   # σ_D = √2 σ
    (500.0, 1.414214)
    """
    x = np.asarray(x, dtype=float).ravel()
    cov = _check_cov(x, cov)
    value = np.atleast_1d(np.asarray(f(x), dtype=float)).ravel()
    m = value.size
    if jacobian is not None:
        J = np.asarray(jacobian(x) if callable(jacobian) else jacobian, dtype=float)
        used = "analytic"
    elif method == "central":
        J = _central_jacobian(f, x, cov)
        used = "central"
    elif method == "complex-step":
        from .lsq._derivatives import complex_step_jacobian
        J = complex_step_jacobian(lambda v: np.atleast_1d(f(v)), x)
        used = "complex-step"
    else:
        raise ValueError(f"method must be 'central' or 'complex-step', got {method!r}")
    J = J.reshape(m, x.size) if J.size == m * x.size else J
    if J.shape != (m, x.size):
        raise InputError(f"jacobian must have shape ({m}, {x.size}), got {J.shape}")
    C = J @ cov @ J.T
    C = 0.5 * (C + C.T)  # exactly symmetric, whatever the rounding of the products
    if labels is not None:
        labels = [str(s) for s in labels]
        if len(labels) != m:
            raise InputError(f"{len(labels)} labels for {m} quantities")
    return Derived(value, C, J, labels, used)


# ---------------------------------------------------------------------------
# quantities of two points, vectorised over pairs: value (n,), Jacobian (n, 6)
# with respect to (X_p, Y_p, Z_p, X_q, Y_q, Z_q).

def _pair(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.atleast_2d(np.asarray(p, dtype=float))
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if p.shape != q.shape or p.shape[-1] != 3:
        raise InputError(f"points must both have shape (n, 3), got {p.shape} and {q.shape}")
    return p, q, q - p


def _both(Jq: np.ndarray) -> np.ndarray:
    """Jacobian of a function of ``q − p`` only: −J for p, +J for q."""
    return np.concatenate([-Jq, Jq], axis=-1)


def horizontal_distance(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``D = √(ΔX² + ΔY²)`` from p to q, with ∂D/∂(p, q).

    Parameters
    ----------
    p, q : ndarray, shape (n, 3) or (3,)
        From and to points (X, Y, Z) [m].

    Returns
    -------
    D : ndarray, shape (n,) [m]
    J : ndarray, shape (n, 6)
        ``(−ΔX/D, −ΔY/D, 0, ΔX/D, ΔY/D, 0)``; NaN where D = 0 (not differentiable).
    """
    p, q, d = _pair(p, q)
    D = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        Jq = np.stack([d[:, 0] / D, d[:, 1] / D, np.zeros_like(D)], axis=-1)
    return D, _both(Jq)


def slope_distance(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``L = |q − p|`` [m] and ∂L/∂(p, q) = (−Δ/L, Δ/L), shape (n,), (n, 6)."""
    p, q, d = _pair(p, q)
    L = np.sqrt(np.einsum("ni,ni->n", d, d))
    with np.errstate(invalid="ignore", divide="ignore"):
        Jq = d / L[:, None]
    return L, _both(Jq)


def height_difference(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Δh = Z_q − Z_p`` [m] and its (constant) Jacobian (0, 0, −1, 0, 0, 1)."""
    p, q, d = _pair(p, q)
    Jq = np.zeros_like(d)
    Jq[:, 2] = 1.0
    return d[:, 2].copy(), _both(Jq)


def slope_angle(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope from p to q, ``S = atan(Δh / D)`` (Eq. 5.1) [rad], with ∂S/∂(p, q).

    Positive uphill from p to q; in (−π/2, π/2). With
    ``∂S/∂Δh = D / (D² + Δh²)`` and ``∂S/∂D = −Δh / (D² + Δh²)`` (the
    derivatives under Eq. 5.2) and ``∂D/∂(ΔX, ΔY) = (ΔX, ΔY)/D``.

    Returns
    -------
    S : ndarray, shape (n,) [rad]
    J : ndarray, shape (n, 6) [rad/m]; NaN where D = 0.
    """
    p, q, d = _pair(p, q)
    D = np.hypot(d[:, 0], d[:, 1])
    dh = d[:, 2]
    S = np.arctan2(dh, D)  # = atan(Δh/D) for D > 0, and defined at D = 0
    r2 = D * D + dh * dh
    with np.errstate(invalid="ignore", divide="ignore"):
        dS_dD = -dh / r2
        Jq = np.stack([dS_dD * d[:, 0] / D, dS_dD * d[:, 1] / D, D / r2], axis=-1)
    return S, _both(Jq)


def azimuth(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grid azimuth from p to q, clockwise from +Y (north) towards +X (east),
    ``A = atan2(ΔX, ΔY)`` in [0, 2π) [rad], with ∂A/∂(p, q) [rad/m]
    (``∂A/∂ΔX = ΔY/D²``, ``∂A/∂ΔY = −ΔX/D²``; NaN where D = 0)."""
    p, q, d = _pair(p, q)
    A = np.mod(np.arctan2(d[:, 0], d[:, 1]), 2 * np.pi)
    D2 = d[:, 0] ** 2 + d[:, 1] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        Jq = np.stack([d[:, 1] / D2, -d[:, 0] / D2, np.zeros_like(D2)], axis=-1)
    return A, _both(Jq)


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]×`` with ``[v]× w = v × w``, shape (n, 3, 3)."""
    z = np.zeros(v.shape[0])
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], axis=1)


def _normal(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``n = (b − a) × (c − a)`` and ∂n/∂(a, b, c), shape (n, 3), (n, 3, 9)."""
    u, v = b - a, c - a
    Su, Sv = _skew(u), _skew(v)
    # dn = du × v + u × dv = −[v]× du + [u]× dv, du = db − da, dv = dc − da.
    return np.cross(u, v), np.concatenate([Sv - Su, -Sv, Su], axis=-1)


def plane_angle(first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle between two planes (faces), each through three points, with its Jacobian.

    The angle between the normals ``n = (b − a) × (c − a)`` of the faces
    (a, b, c), ``θ = atan2(|n₁ × n₂|, n₁ · n₂)`` in [0, π] [rad] — the
    dihedral angle's supplement or itself, as the point order orients the
    normals. ``∂θ/∂n₁ = (c (n₂ × w)/s − s n₂) / (s² + c²)``,
    ``∂θ/∂n₂ = (c (w × n₁)/s − s n₁) / (s² + c²)`` with ``w = n₁ × n₂``,
    ``s = |w|``, ``c = n₁ · n₂``. Not differentiable for parallel faces
    (s = 0: NaN Jacobian) nor for degenerate ones (collinear points).

    Parameters
    ----------
    first, second : ndarray, shape (n, 3, 3) or (3, 3)
        The three points (rows a, b, c; columns X, Y, Z) of each face [m].

    Returns
    -------
    theta : ndarray, shape (n,) [rad]
    J : ndarray, shape (n, 18) [rad/m]
        With respect to the nine coordinates of the first face (a, b, c, each
        X, Y, Z), then the nine of the second.
    """
    F1 = np.asarray(first, dtype=float).reshape(-1, 3, 3)
    F2 = np.asarray(second, dtype=float).reshape(-1, 3, 3)
    if F1.shape != F2.shape:
        raise InputError(f"faces must both have shape (n, 3, 3), got {F1.shape} and {F2.shape}")
    n1, J1 = _normal(F1[:, 0], F1[:, 1], F1[:, 2])
    n2, J2 = _normal(F2[:, 0], F2[:, 1], F2[:, 2])
    w = np.cross(n1, n2)
    s = np.sqrt(np.einsum("ni,ni->n", w, w))
    c = np.einsum("ni,ni->n", n1, n2)
    theta = np.arctan2(s, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        ds1 = np.cross(n2, w) / s[:, None]
        ds2 = np.cross(w, n1) / s[:, None]
        den = (s * s + c * c)[:, None]
        g1 = (c[:, None] * ds1 - s[:, None] * n2) / den
        g2 = (c[:, None] * ds2 - s[:, None] * n1) / den
    J = np.concatenate([np.einsum("ni,nij->nj", g1, J1), np.einsum("ni,nij->nj", g2, J2)], axis=-1)
    return theta, J


#: The two-point quantities by name, for :func:`pair_derived`.
QUANTITIES: dict[str, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]] = {
    "horizontal_distance": horizontal_distance,
    "slope_distance": slope_distance,
    "height_difference": height_difference,
    "slope": slope_angle,
    "azimuth": azimuth,
}


def pair_derived(values: np.ndarray, cov: np.ndarray, pairs: np.ndarray,
                 quantity: str | Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                 labels: Sequence[str] | None = None) -> Derived:
    """A two-point quantity for many pairs of points, with the joint covariance of all of them.

    Parameters
    ----------
    values : ndarray, shape (n, 3)
        Coordinates of n points [m].
    cov : ndarray, shape (3n, 3n)
        Their joint covariance [m²] (e.g. from :func:`point_covariance`),
        ordered point by point (X₁, Y₁, Z₁, X₂, …).
    pairs : ndarray of int, shape (m, 2)
        Rows (from, to) indexing ``values``.
    quantity : str or callable
        A name of :data:`QUANTITIES`, or a function ``(p, q) -> (value (m,),
        jacobian (m, 6))`` like :func:`slope_angle`.
    labels : sequence of str, optional

    Returns
    -------
    Derived
        ``value`` (m,), ``covariance`` (m, m) including the correlations
        between pairs that share points or errors, ``jacobian`` (m, 3n).
    """
    fn = QUANTITIES[quantity] if isinstance(quantity, str) else quantity
    values = np.asarray(values, dtype=float).reshape(-1, 3)
    n = values.shape[0]
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise InputError(f"pair indices must lie in [0, {n}), got {pairs.min()}..{pairs.max()}")
    cov = _check_cov(values.ravel(), cov)
    val, Jp = fn(values[pairs[:, 0]], values[pairs[:, 1]])
    m = val.size
    # Scatter each pair's (m, 6) Jacobian into the (m, 3n) one; both ends add,
    # so a pair from a point to itself would correctly give a zero row.
    J = np.zeros((m, 3 * n))
    rows = np.arange(m)[:, None]
    np.add.at(J, (rows, 3 * pairs[:, :1] + np.arange(3)), Jp[:, :3])
    np.add.at(J, (rows, 3 * pairs[:, 1:] + np.arange(3)), Jp[:, 3:])
    C = J @ cov @ J.T
    C = 0.5 * (C + C.T)
    if labels is not None:
        labels = [str(s) for s in labels]
    return Derived(val, C, J, labels, "analytic")


# ---------------------------------------------------------------------------
# joint covariance of points of a result

def point_ids(result: object) -> list[str]:
    """Ids of the points of a result that :func:`point_covariance` knows.

    ThreedResult: the transformed points (pass and check points), then the
    control points (adjusted ground coordinates). BundleResult: the control
    and pass points of the adjustment (check points are intersected
    afterwards and are not unknowns of it).
    """
    from .bundle import BundleResult
    from .threed import ThreedResult
    if isinstance(result, ThreedResult):
        return list(result.points_ids) + list(result.control_ids)
    if isinstance(result, BundleResult):
        return list(result.point_ids)
    raise TypeError(f"expected a ThreedResult or BundleResult, got {type(result).__name__}")


def _unknown(result: object, pid: str) -> InputError:
    from .bundle import BundleResult
    if isinstance(result, BundleResult) and pid in result.check_ids:
        return InputError(f"point '{pid}' is a check point: it is intersected after the adjustment and has "
                          "no covariance with the adjusted points")
    known = point_ids(result)
    more = ", …" if len(known) > 12 else ""
    return InputError(f"unknown point '{pid}' (the result has {len(known)} points: "
                      f"{', '.join(known[:12])}{more})")


def point_covariance(result: object, ids: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of points of an adjustment and their joint covariance.

    Parameters
    ----------
    result : ThreedResult or BundleResult
    ids : sequence of str
        Distinct point ids (see :func:`point_ids`).

    Returns
    -------
    values : ndarray, shape (n, 3)
        X, Y, Z [m].
    cov : ndarray, shape (3n, 3n)
        Joint covariance [m²], in the result's scaling (``result.scale``:
        a posteriori or a priori), point by point (X₁, Y₁, Z₁, X₂, …). Fixed
        components have zero rows.

    Notes
    -----
    **THREED.** A transformed point is ``X = T + λ⁻¹ Mᵀ x`` (§4.2) of the
    adjusted parameters θ and its own model coordinates x, which are not
    observations of the adjustment and are independent of everything in
    it. So

        Cov(X_i, X_j) = J_θ,i C_θ J_θ,jᵀ + δ_ij J_x C_x,i J_xᵀ,

    where the first term — the seven parameters' errors, common to every
    point of the model — makes the cross-covariance of two points anything
    but zero. The diagonal blocks are taken as they are from
    ``result.points_covariance`` (which holds both terms); the cross blocks
    are ``J_θ,i C_θ J_θ,jᵀ``. Adjusted control points are unknowns of the
    adjustment: their covariance with θ and with each other comes from the
    engine (``lsq.covariance_of``), and ``Cov(X_i, G_c) = J_θ,i C_θG``.
    ``J_θ`` is evaluated at the model coordinates ``x = λ M (X − T)``
    recovered from the transformed point.

    **SAPGO-A.** Every point is an unknown of the adjustment; the joint
    covariance is the engine's ``covariance_of`` over the points' blocks
    (``result.point_location``), which for eliminated points is Brown's
    ``N_ee⁻¹ δ_ij + G_i Q G_jᵀ`` — the orientations' errors, shared by
    the points seen on the same photos, again give the cross terms.

    Raises
    ------
    InputError
        Unknown or repeated ids.
    """
    from .bundle import BundleResult
    from .threed import ThreedResult
    ids = [str(i) for i in ids]
    seen: set[str] = set()
    for pid in ids:
        if pid in seen:
            raise InputError(f"point '{pid}' is named twice; give distinct points")
        seen.add(pid)
    if isinstance(result, ThreedResult):
        return _threed_points(result, ids)
    if isinstance(result, BundleResult):
        pos = {pid: k for k, pid in enumerate(result.point_ids)}
        for pid in ids:
            if pid not in pos:
                raise _unknown(result, pid)
        k = [pos[pid] for pid in ids]
        values = result.points[k].copy().reshape(-1, 3)
        cov = result.lsq.covariance_of([result.point_location[j] for j in k], result.scale) if k else np.zeros((0, 0))
        return values, 0.5 * (cov + cov.T)
    raise TypeError(f"expected a ThreedResult or BundleResult, got {type(result).__name__}")


def _threed_points(result, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
    from .threed import inverse_transformation, transformation_model
    pos_p = {pid: k for k, pid in enumerate(result.points_ids)}
    pos_c = {pid: k for k, pid in enumerate(result.control_ids)}
    for pid in ids:
        if pid not in pos_p and pid not in pos_c:
            raise _unknown(result, pid)
    n = len(ids)
    # The engine's parameters refer to the model centroid (see threed()).
    par = result.lsq.values["transformation"][0]
    ctrl = [pid for pid in ids if pid in pos_c]
    slot = {pid: 7 + 3 * j for j, pid in enumerate(ctrl)}
    C_all = result.lsq.covariance_of([("transformation", 0)] + [("ground", pos_c[pid]) for pid in ctrl],
                                     result.scale)
    values = np.empty((n, 3))
    A = np.zeros((3 * n, C_all.shape[0]))
    passes = [a for a, pid in enumerate(ids) if pid in pos_p]
    if passes:
        kp = [pos_p[ids[a]] for a in passes]
        X = result.points_ground[kp]
        model, _ = transformation_model(np.tile(par, (len(kp), 1)), X)
        _, J_theta, _ = inverse_transformation(par, model)
        for b, a in enumerate(passes):
            values[a] = X[b]
            A[3 * a:3 * a + 3, :7] = J_theta[b]
    for a, pid in enumerate(ids):
        if pid in pos_c:
            values[a] = result.control_adjusted[pos_c[pid]]
            A[3 * a:3 * a + 3, slot[pid]:slot[pid] + 3] = np.eye(3)
    cov = A @ C_all @ A.T
    cov = 0.5 * (cov + cov.T)
    # The transformed points' own blocks exactly as THREED reports them
    # (parameter and model-coordinate terms): the model term is what the
    # cross blocks lack.
    for a in passes:
        cov[3 * a:3 * a + 3, 3 * a:3 * a + 3] = result.points_covariance[pos_p[ids[a]]]
    return values, cov
