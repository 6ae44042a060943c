"""Uncertainty in the orientation of a surface defined by triangulated pass
points (Wong 1974, §4.1 function 3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..lsq._problem import whitener
from ._transform import inverse_transformation

#: Singular values of the whitened, column-equilibrated Jacobian below this
#: fraction of the largest are a rank defect (the engine's default ``rcond``).
RCOND = 1e-12


@dataclass
class SurfaceOrientation:
    """σ of the seven orientation parameters of a point-defined surface.

    The surface's own frame has its origin at the centroid of the points and
    axes parallel to the ground axes, so ω and φ are its tilts about the X and
    Y axes and κ its swing about Z. The standard errors are those implied by
    the points' covariance alone (a priori: the surface fits its own points
    exactly, so there is no σ0 to estimate).

    Attributes
    ----------
    centroid : ndarray, shape (3,)
    std : ndarray, shape (7,)
        In the order of :data:`PARAMETERS` [m, rad, dimensionless].
    covariance : ndarray, shape (7, 7)
    tilt_std_max : float
        Semi-major axis of the error ellipse of the surface normal's direction
        [rad], whatever the surface's attitude (the normal is that of the
        best-fitting plane through the points).
    """

    ids: list[str]
    centroid: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    tilt_std_max: float


def surface_orientation(points: np.ndarray, covariance: np.ndarray, *,
                        ids: Sequence[str] | None = None, fix_scale: bool = False) -> SurfaceOrientation:
    """σ of (X_T, Y_T, Z_T, ω, φ, κ, λ) of the surface through ``points``.

    The surface is the points' shape about their centroid, ``X_j = T +
    λ⁻¹ Mᵀ x_j`` (:func:`~sapgo.threed.inverse_transformation`) at T = the
    centroid, M = I, λ = 1, where it fits the points exactly; the covariance
    of the parameters is ``(Jᵀ Σ⁻¹ J)⁻¹`` with J that model's Jacobian and Σ
    the points' covariance (the single least-squares step of the seeds'
    program, which converges at once: the corrections vanish).

    Cost: with per-point covariances (shape (n, 3, 3)) every point is
    whitened by its own 3×3 Cholesky factor, so time and memory are linear in
    n (20 000 points take well under a second). A joint (3n, 3n) covariance
    is factored as a whole: cubic in n, as a dense covariance must be.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Adjusted ground coordinates of the pass points [m], n ≥ 3, finite,
        not collinear.
    covariance : ndarray, shape (n, 3, 3) or (3n, 3n)
        Their covariance: per point, or joint with cross-covariances as a
        simultaneous adjustment produces it [m²]. Symmetric positive definite.
    ids : optional point ids, n of them (they name the point in errors)
    fix_scale : bool
        Hold λ = 1 (a surface's size is often not of interest); its σ and
        covariances are then zero.

    Raises
    ------
    InputError
        Fewer than three points, non-finite coordinates, a covariance of the
        wrong shape or not positive definite (naming the point), collinear or
        coincident points, or a covariance that leaves the orientation
        undetermined (e.g. all weight on two points).
    """
    X = np.asarray(points, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 3:
        raise InputError(f"need at least three points of shape (n, 3), got {X.shape}")
    n = X.shape[0]
    if not np.all(np.isfinite(X)):
        raise InputError(f"point {int(np.argwhere(~np.isfinite(X))[0, 0]) + 1}: coordinates are not finite")
    labels = [str(i) for i in ids] if ids is not None else [str(i) for i in range(1, n + 1)]
    if len(labels) != n:
        raise InputError(f"{len(labels)} ids for {n} points")
    C = np.asarray(covariance, dtype=float)
    if C.shape not in ((n, 3, 3), (3 * n, 3 * n)):
        raise InputError(f"covariance must have shape ({n}, 3, 3) or ({3 * n}, {3 * n}), got {C.shape}")
    centroid = X.mean(axis=0)
    shape = X - centroid
    # One SVD of the (n, 3) shape gives the collinearity test and the plane
    # (full_matrices=False: the n×n U of a full SVD would be quadratic in n).
    _, sv, Vt = np.linalg.svd(shape, full_matrices=False)
    # Coincident points (sv = 0) are collinear too; and a spread at the
    # rounding level of the coordinates themselves is no shape.
    rounding = 1e-12 * np.sqrt(n) * np.abs(X).max()
    if not sv[1] > max(1e-9 * sv[0], rounding):
        raise InputError("the points are collinear (or coincide to the precision of their coordinates): "
                         "they define no surface")

    free = 6 if fix_scale else 7
    p0 = np.concatenate([centroid, [0.0, 0.0, 0.0, 1.0]])
    _, J, _ = inverse_transformation(p0, shape)                 # (n, 3, 7)
    J = J[:, :, :free]
    # Whitened Jacobian L⁻¹ J (Σ = L Lᵀ): block by block for per-point
    # covariances, so nothing of size n² is ever formed.
    if C.shape == (n, 3, 3):
        A = np.matmul(whitener(C, what="surface points", ids=labels), J).reshape(3 * n, free)
    else:
        A = whitener(C[None], what="surface points", ids=["points"])[0] @ J.reshape(3 * n, free)
    if not np.all(np.isfinite(A)):
        raise InputError("the points' coordinates and covariance are of absurd size: the weighted "
                         "Jacobian is not finite")
    # Column equilibration and the SVD of the (3n, 7) whitened Jacobian, as
    # the engine's dense solver does: the covariance keeps every digit and a
    # rank defect shows exactly. Linear in n (7 columns).
    d = np.linalg.norm(A, axis=0)
    d = np.where(d > 0, d, 1.0)
    _, s, W = np.linalg.svd(A / d, full_matrices=False)
    if not s[-1] > RCOND * s[0]:
        raise InputError("the points' covariance leaves the surface's orientation undetermined (the normal "
                         f"equations are singular, condition limit {RCOND:g})")
    Cf = (W.T / s ** 2) @ W / np.outer(d, d)
    Cs = np.zeros((7, 7))
    Cs[:free, :free] = 0.5 * (Cf + Cf.T)
    if not np.all(np.isfinite(Cs)):
        raise InputError("the points' coordinates and covariance are of absurd size: the covariance of the "
                         "orientation is not finite")
    # Near the identity M ≈ I − [Ω]× with Ω = (ω, φ, κ), so the surface turns
    # by +Ω and its normal n by Ω × n; its tilt error is that vector's part
    # in the tangent plane, for any orientation of the surface.
    normal, tangent = Vt[2], Vt[:2]
    A3 = -np.array([[0.0, -normal[2], normal[1]], [normal[2], 0.0, -normal[0]], [-normal[1], normal[0], 0.0]])
    B = tangent @ A3
    ev = np.linalg.eigvalsh(B @ Cs[3:6, 3:6] @ B.T)
    return SurfaceOrientation(labels, centroid, np.sqrt(np.diag(Cs)), Cs, float(np.sqrt(ev.max())))
