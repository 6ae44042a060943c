"""Error ellipses and ellipsoids: standard (1σ), at a stated probability, and
relative (between two points), from the covariance of an adjustment.

Conventions
-----------
* Coordinates: x east, y north, z up (the Krumm files, GNU Gama with
  ``axes-xy="en"``). Covariances in the coordinates' unit squared (m²); axes in
  that unit (m).
* Bearing: of the major semi-axis, clockwise from north (+y) towards east
  (+x), in [0, π) rad — an axis has no sense, so the bearing is defined modulo
  π. (A left-handed x-north, y-east system gives the same numbers with the
  roles of x and y swapped.)
* A *standard* ellipse has the 1σ semi-axes: the square roots of the
  eigenvalues of the 2×2 covariance. It holds the true position with
  probability ``1 − exp(−1/2)`` = 39.3 % only (a priori).
* A *confidence* ellipse (ellipsoid) at probability p is the standard one
  scaled by k, the region ``eᵀ C⁻¹ e ≤ k²``:

  - a priori (C from the stated σ, ``σ0² N⁻¹``): ``eᵀ C⁻¹ e ~ χ²(d)``, so
    ``k = √χ²_d(p)`` (2.448 for d = 2, p = 0.95; 2.796 for d = 3);
  - a posteriori (C = ``m0² N⁻¹`` with m0 estimated from r degrees of freedom,
    the redundancy): ``eᵀ C⁻¹ e / d ~ F(d, r)``, so ``k = √(d F_{d,r}(p))``
    (for d = 2 this is GNU Gama's ``√(r (α^(−2/r) − 1))``, α = 1 − p).

  Which one applies is a property of the covariance passed in; the functions
  here take ``dof=None`` for a priori and ``dof=r`` for a posteriori.
* A *relative* ellipse of points i and j is that of the coordinate difference
  ``x_j − x_i``, whose covariance ``C_ii + C_jj − C_ij − C_ji`` needs the
  cross covariance of the two points (:func:`joint_covariances`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..lsq import LeastSquaresResult, Problem


# -- the scale factor --------------------------------------------------------------

def confidence_factor(dim: int, probability: float, dof: int | None = None) -> float:
    """Scale factor k of a confidence region ``eᵀ C⁻¹ e ≤ k²``.

    Parameters
    ----------
    dim : int
        Dimension d of the region (1 interval, 2 ellipse, 3 ellipsoid).
    probability : float
        Probability p in (0, 1) that the region holds the true value.
    dof : int, optional
        None (or ``inf``): C is known (a priori), ``k = √χ²_d(p)``. An
        integer r: C was scaled by m0² estimated with r degrees of freedom
        (a posteriori), ``k = √(d F_{d,r}(p))``; NaN for r ≤ 0.

    Returns
    -------
    float
    """
    from scipy import stats
    if not (0.0 < probability < 1.0):
        raise ValueError(f"probability must lie in (0, 1), got {probability!r}")
    if int(dim) < 1:
        raise ValueError(f"dim must be at least 1, got {dim!r}")
    d = int(dim)
    if dof is None or not np.isfinite(dof):
        return float(np.sqrt(stats.chi2.ppf(probability, d)))
    if dof <= 0:
        return float("nan")
    return float(np.sqrt(d * stats.f.ppf(probability, d, dof)))


def _basis(dof: int | None) -> str:
    return "a priori" if dof is None or not np.isfinite(dof) else "a posteriori"


def _probability_of(k: float, d: int, dof: int | None) -> float:
    from scipy import stats
    if dof is None or not np.isfinite(dof):
        return float(stats.chi2.cdf(k * k, d))
    return float(stats.f.cdf(k * k / d, d, dof)) if dof > 0 else float("nan")


# -- ellipses ---------------------------------------------------------------------

@dataclass(frozen=True)
class Ellipses:
    """Error ellipses of n points (or point differences).

    Attributes
    ----------
    a, b : ndarray, shape (n,)
        Semi-major and semi-minor axes at 1σ, in the coordinates' unit.
    bearing : ndarray, shape (n,)
        Bearing of the major axis, clockwise from north, in [0, π) [rad].
    k : float
        Scale factor of the confidence ellipses (1 for standard ellipses).
    probability : float
        Probability that the ellipse scaled by k holds the true position.
    dof : int or None
        None: k from χ² (a priori covariance); r: from F(2, r) (a posteriori).
    """

    a: np.ndarray
    b: np.ndarray
    bearing: np.ndarray
    k: float
    probability: float
    dof: int | None = None

    @property
    def basis(self) -> str:
        """``"a priori"`` (k from χ²) or ``"a posteriori"`` (k from F)."""
        return _basis(self.dof)

    @property
    def a_conf(self) -> np.ndarray:
        """Semi-major axes of the confidence ellipses, ``k a``."""
        return self.k * self.a

    @property
    def b_conf(self) -> np.ndarray:
        """Semi-minor axes of the confidence ellipses, ``k b``."""
        return self.k * self.b

    @property
    def mean_position_error(self) -> np.ndarray:
        """``√(a² + b²) = √(σx² + σy²)`` (Helmert's point error)."""
        return np.hypot(self.a, self.b)

    def contains(self, errors: np.ndarray) -> np.ndarray:
        """Whether position errors lie inside the confidence ellipses.

        Parameters
        ----------
        errors : ndarray, shape (..., n, 2)
            (east, north) errors, estimated minus true, same unit as the axes.

        Returns
        -------
        ndarray of bool, shape (..., n)
            Judged in the frame of the axes (so it tests a, b and the bearing,
            not only the quadratic form); a degenerate axis (b = 0) holds only
            errors with no component across it.
        """
        e = np.asarray(errors, dtype=float)
        s, c = np.sin(self.bearing), np.cos(self.bearing)
        along = e[..., 0] * s + e[..., 1] * c           # on the major axis (s, c)
        across = e[..., 0] * c - e[..., 1] * s          # on the minor axis (c, −s)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(along == 0, 0.0, (along / self.a_conf) ** 2) + \
                np.where(across == 0, 0.0, (across / self.b_conf) ** 2)
        return q <= 1.0

    def as_dict(self, unit: float = 1.0) -> dict:
        """Lists for JSON: axes divided by ``unit`` (e.g. 1e-3 for mm), bearing in degrees."""
        return {"a": (self.a / unit).tolist(), "b": (self.b / unit).tolist(),
                "bearing_deg": np.degrees(self.bearing).tolist(), "k": self.k,
                "probability": self.probability, "basis": self.basis}


def _axes2(cov2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cov2 = np.asarray(cov2, dtype=float)
    if cov2.ndim != 3 or cov2.shape[1:] != (2, 2):
        raise ValueError(f"expected covariances of shape (n, 2, 2), got {cov2.shape}")
    w, V = np.linalg.eigh(0.5 * (cov2 + np.swapaxes(cov2, 1, 2)))
    a, b = np.sqrt(np.maximum(w[:, 1], 0.0)), np.sqrt(np.maximum(w[:, 0], 0.0))
    major = V[:, :, 1]
    bearing = np.mod(np.arctan2(major[:, 0], major[:, 1]), np.pi)
    # A circle has no major axis; eigh's choice is arbitrary, report 0.
    round_ = (w[:, 1] - w[:, 0]) <= 1e-12 * np.maximum(np.abs(w[:, 1]), 1e-300)
    bearing = np.where(round_, 0.0, bearing)
    return a, b, bearing


def error_ellipses(cov2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Semi-axes and orientation of 2×2 covariances (x east, y north).

    Parameters
    ----------
    cov2 : ndarray, shape (n, 2, 2)
        In the coordinates' unit squared.

    Returns
    -------
    a, b : ndarray, shape (n,)
        Semi-major and semi-minor axes (1σ), in the coordinates' unit.
    bearing : ndarray, shape (n,)
        Bearing of the major axis, clockwise from north, in [0, π) [rad]
        (0 for a circle).
    """
    return _axes2(cov2)


def confidence_ellipses(cov2: np.ndarray, probability: float | None = 0.95,
                        dof: int | None = None) -> Ellipses:
    """Standard and confidence ellipses of 2×2 covariances.

    Parameters
    ----------
    cov2 : ndarray, shape (n, 2, 2)
        Covariance of (east, north), unit².
    probability : float or None
        Probability of the confidence ellipses (default 0.95, GNU Gama's
        ``conf-pr``). None: standard ellipses only (k = 1; the probability is
        then the one the 1σ ellipse has, 39.3 % a priori).
    dof : int, optional
        None when ``cov2`` is a priori; the redundancy r when it was scaled by
        an m0² estimated from r degrees of freedom.

    Returns
    -------
    Ellipses
    """
    a, b, brg = _axes2(cov2)
    if probability is None:
        return Ellipses(a, b, brg, 1.0, _probability_of(1.0, 2, dof), dof)
    return Ellipses(a, b, brg, confidence_factor(2, probability, dof), float(probability), dof)


# -- ellipsoids --------------------------------------------------------------------

@dataclass(frozen=True)
class Ellipsoids:
    """Error ellipsoids of n points.

    Attributes
    ----------
    axes : ndarray, shape (n, 3)
        Semi-axes at 1σ, largest first, in the coordinates' unit.
    directions : ndarray, shape (n, 3, 3)
        ``directions[i, :, j]`` is the unit vector (east, north, up) of axis j
        of point i, pointing upwards (z ≥ 0); for a horizontal axis the sense
        with bearing in [0, π).
    k, probability, dof :
        As in :class:`Ellipses`, with d = 3.
    """

    axes: np.ndarray
    directions: np.ndarray
    k: float
    probability: float
    dof: int | None = None

    @property
    def basis(self) -> str:
        return _basis(self.dof)

    @property
    def axes_conf(self) -> np.ndarray:
        """Semi-axes of the confidence ellipsoids, ``k · axes``, shape (n, 3)."""
        return self.k * self.axes

    @property
    def bearing(self) -> np.ndarray:
        """Bearing of each axis, clockwise from north in [0, 2π) [rad], shape (n, 3)."""
        d = self.directions
        return np.mod(np.arctan2(d[:, 0, :], d[:, 1, :]), 2 * np.pi)

    @property
    def elevation(self) -> np.ndarray:
        """Angle of each axis above the horizontal, in [0, π/2] [rad], shape (n, 3)."""
        d = self.directions
        return np.arctan2(d[:, 2, :], np.hypot(d[:, 0, :], d[:, 1, :]))

    def contains(self, errors: np.ndarray) -> np.ndarray:
        """Whether errors, shape (..., n, 3), lie inside the confidence ellipsoids."""
        e = np.asarray(errors, dtype=float)
        proj = np.einsum("...ni,nij->...nj", e, self.directions)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(proj == 0, 0.0, (proj / self.axes_conf) ** 2)
        return q.sum(axis=-1) <= 1.0


def error_ellipsoids(cov3: np.ndarray, probability: float | None = None, dof: int | None = None) -> Ellipsoids:
    """Axes and directions of 3×3 covariances (x east, y north, z up).

    Parameters
    ----------
    cov3 : ndarray, shape (n, 3, 3)
    probability : float or None
        Of the confidence ellipsoids (None: standard ones, k = 1, which hold
        the point with probability 19.9 % a priori).
    dof : int, optional
        As in :func:`confidence_ellipses`.
    """
    cov3 = np.asarray(cov3, dtype=float)
    if cov3.ndim != 3 or cov3.shape[1:] != (3, 3):
        raise ValueError(f"expected covariances of shape (n, 3, 3), got {cov3.shape}")
    w, V = np.linalg.eigh(0.5 * (cov3 + np.swapaxes(cov3, 1, 2)))
    w, V = w[:, ::-1], V[:, :, ::-1]
    up = V[:, 2, :]
    brg = np.arctan2(V[:, 0, :], V[:, 1, :])
    flip = (up < 0) | ((up == 0) & ((brg < 0) | (brg >= np.pi)))
    V = np.where(flip[:, None, :], -V, V)
    axes = np.sqrt(np.maximum(w, 0.0))
    if probability is None:
        return Ellipsoids(axes, V, 1.0, _probability_of(1.0, 3, dof), dof)
    return Ellipsoids(axes, V, confidence_factor(3, probability, dof), float(probability), dof)


# -- covariance blocks from an adjustment -------------------------------------------

def _component_indices(result: "LeastSquaresResult", set_name: str,
                       components: Sequence[str] | Sequence[int] | None, default: int) -> np.ndarray:
    ps = result.problem.parameter_sets[set_name]
    if components is None:
        if not default:
            return np.arange(ps.size, dtype=np.intp)
        for pair in (("x", "y"), ("X", "Y"), ("E", "N")):
            if all(c in ps.components for c in pair):
                return np.array([ps.components.index(c) for c in pair], dtype=np.intp)
        return np.arange(min(default, ps.size), dtype=np.intp)
    out = []
    for c in components:
        if isinstance(c, (int, np.integer)):
            if not 0 <= int(c) < ps.size:
                raise ValueError(f"component {c} out of range for set '{set_name}' of size {ps.size}")
            out.append(int(c))
        elif c in ps.components:
            out.append(ps.components.index(c))
        else:
            raise ValueError(f"set '{set_name}' has no component {c!r} (it has {', '.join(ps.components)})")
    return np.array(out, dtype=np.intp)


def _factor(result: "LeastSquaresResult", scale: str) -> float:
    if scale not in ("a priori", "a posteriori"):
        raise ValueError(f"scale must be 'a priori' or 'a posteriori', got {scale!r}")
    return result.variance_factor if scale == "a posteriori" else 1.0


def joint_covariances(result: "LeastSquaresResult", set_name: str, blocks: np.ndarray, *,
                      components: Sequence[str] | Sequence[int] | None = None,
                      scale: str = "a posteriori") -> np.ndarray:
    """Joint covariance of q blocks of a set, for n selections at once.

    Works for every solver (dense, Schur-eliminated points, inner-constraint
    datum): the engine's covariance provider gives the requested entries of
    ``N⁻¹`` without forming it (the same numbers as
    :meth:`LeastSquaresResult.covariance_of`, vectorised over selections).

    Parameters
    ----------
    result : LeastSquaresResult
    set_name : str
        Parameter set, e.g. ``"points"``.
    blocks : array of int, shape (n, q)
        Block indices per selection (e.g. q = 2 for point pairs).
    components : sequence of str or int, optional
        Components of each block (default: all of the set's).
    scale : {"a posteriori", "a priori"}
        ``m0² N⁻¹`` or ``σ0² N⁻¹``.

    Returns
    -------
    ndarray, shape (n, q·c, q·c)
        Block-major order (block 0's c components, then block 1's, …);
        fixed components give zero rows and columns.
    """
    blocks = np.atleast_2d(np.asarray(blocks, dtype=np.intp))
    comp = _component_indices(result, set_name, components, 0)
    index = result.problem.unknown_index()[set_name]
    n, q = blocks.shape
    if blocks.size and (blocks.min() < 0 or blocks.max() >= index.shape[0]):
        raise ValueError(f"block index out of range for set '{set_name}'")
    cols = index[blocks][:, :, comp].reshape(n, q * comp.size)
    if n == 0:
        return np.zeros((0, q * comp.size, q * comp.size))
    return _factor(result, scale) * result.cov.blocks(cols)


def relative_covariances(result: "LeastSquaresResult", pairs: np.ndarray, *, set_name: str = "points",
                         components: Sequence[str] | Sequence[int] | None = None,
                         scale: str = "a posteriori") -> np.ndarray:
    """Covariance of ``x_j − x_i`` for point pairs ``(i, j)``, shape (n, c, c),
    from the joint covariance of the two points (cross covariance included).
    Default components: x, y (or X, Y; else the first two)."""
    pairs = np.atleast_2d(np.asarray(pairs, dtype=np.intp)).reshape(-1, 2)
    comp = _component_indices(result, set_name, components, 2)
    C = joint_covariances(result, set_name, pairs, components=comp.tolist(), scale=scale)
    c = comp.size
    return C[:, :c, :c] + C[:, c:, c:] - C[:, :c, c:] - C[:, c:, :c]


def point_ellipses(result: "LeastSquaresResult", *, set_name: str = "points", probability: float | None = 0.95,
                   scale: str = "a posteriori", components: Sequence[str] | Sequence[int] | None = None
                   ) -> Ellipses:
    """Absolute ellipses of every block of a set (default components x, y),
    with k for ``scale`` (a posteriori: F with the redundancy)."""
    comp = _component_indices(result, set_name, components, 2)
    if comp.size != 2:
        raise ValueError("an ellipse needs two components")
    cov = result.block_covariances(set_name, scale)[:, comp][:, :, comp]
    dof = result.redundancy if scale == "a posteriori" else None
    return confidence_ellipses(cov, probability, dof)


def relative_ellipses(result: "LeastSquaresResult", pairs: np.ndarray, *, set_name: str = "points",
                      probability: float | None = 0.95, scale: str = "a posteriori",
                      components: Sequence[str] | Sequence[int] | None = None) -> Ellipses:
    """Relative ellipses of point pairs ``(i, j)`` (block indices, shape
    (n, 2)): the ellipses of the covariance of ``x_j − x_i``; k as in
    :func:`point_ellipses`."""
    C = relative_covariances(result, pairs, set_name=set_name, components=components, scale=scale)
    if C.shape[1] != 2:
        raise ValueError("an ellipse needs two components")
    dof = result.redundancy if scale == "a posteriori" else None
    return confidence_ellipses(C, probability, dof)


def connected_pairs(problem: "Problem", set_name: str = "points") -> np.ndarray:
    """Every pair of distinct blocks of a set that one observation member
    touches together (a distance, a direction; an angle gives its three
    pairs), as sorted unique rows ``(i, j)``, i < j, shape (n, 2).
    Pairs whose two blocks are both entirely fixed are left out (their
    relative ellipse is zero)."""
    ps = problem.parameter_sets[set_name]
    found = []
    for g in problem.groups:
        idx = [i for s, i in g.uses if s == set_name]
        for u in range(len(idx)):
            for v in range(u + 1, len(idx)):
                found.append(np.stack([idx[u], idx[v]], axis=1))
    if not found:
        return np.zeros((0, 2), dtype=np.intp)
    P = np.sort(np.concatenate(found), axis=1)
    P = P[P[:, 0] != P[:, 1]]
    P = np.unique(P, axis=0) if P.size else P.reshape(0, 2)
    free = ~ps.fixed.all(axis=1)
    return P[free[P[:, 0]] | free[P[:, 1]]].astype(np.intp)
