"""Uncertainty in the orientation of a surface defined by triangulated pass
points (Wong 1974, §4.1 function 3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..lsq import ObservationGroup, Problem, solve
from ._transform import PARAMETERS, inverse_transformation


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

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Adjusted ground coordinates of the pass points [m], n ≥ 3, not collinear.
    covariance : ndarray, shape (n, 3, 3) or (3n, 3n)
        Their covariance: per point, or joint with cross-covariances as a
        simultaneous adjustment produces it [m²].
    ids : optional point ids
    fix_scale : bool
        Hold λ = 1 (a surface's size is often not of interest).
    """
    X = np.asarray(points, dtype=float)
    n = X.shape[0]
    if X.ndim != 2 or X.shape[1] != 3 or n < 3:
        raise InputError(f"need at least three points of shape (n, 3), got {X.shape}")
    C = np.asarray(covariance, dtype=float)
    if C.shape == (n, 3, 3):
        full = np.zeros((3 * n, 3 * n))
        for i in range(n):
            full[3 * i:3 * i + 3, 3 * i:3 * i + 3] = C[i]
        C = full
    if C.shape != (3 * n, 3 * n):
        raise InputError(f"covariance must have shape ({n}, 3, 3) or ({3 * n}, {3 * n}), got {C.shape}")
    centroid = X.mean(axis=0)
    shape = X - centroid
    sv = np.linalg.svd(shape, compute_uv=False)
    if sv[1] < 1e-9 * sv[0]:
        raise InputError("the points are collinear: they define no surface")

    def model(par: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        G, J, _ = inverse_transformation(par[0], shape)
        return G.reshape(1, -1), [J.reshape(1, 3 * n, 7)]

    problem = Problem()
    p0 = np.concatenate([centroid, [0.0, 0.0, 0.0, 1.0]])
    problem.add_parameters("surface", p0[None], ids=["surface"], components=PARAMETERS,
                           fixed=np.array([[False] * 6 + [fix_scale]]))
    problem.add_observations(ObservationGroup(
        "surface points", X.reshape(1, -1), C[None], [("surface", np.zeros(1, dtype=np.intp))],
        model, ids=["points"], components=tuple(f"{c}{i}" for i in (ids or range(n)) for c in "XYZ")))
    res = solve(problem, max_iterations=1)
    Cs = res.covariance_of([("surface", 0)], "a priori")
    # Near the identity M ≈ I − [Ω]× with Ω = (ω, φ, κ), so the surface turns
    # by +Ω and its normal n by Ω × n; its tilt error is that vector's part
    # in the tangent plane, for any orientation of the surface.
    _, _, Vt = np.linalg.svd(shape, full_matrices=True)
    normal, tangent = Vt[2], Vt[:2]
    A = -np.array([[0.0, -normal[2], normal[1]], [normal[2], 0.0, -normal[0]], [-normal[1], normal[0], 0.0]])
    B = tangent @ A
    ev = np.linalg.eigvalsh(B @ Cs[3:6, 3:6] @ B.T)
    return SurfaceOrientation([str(i) for i in (ids or range(1, n + 1))], centroid,
                              np.sqrt(np.diag(Cs)), Cs, float(np.sqrt(ev.max())))
