"""GNSS baselines: coordinate differences ``Δ = to − from`` between two points.

A baseline observes the three components ``(ΔX, ΔY, ΔZ)`` of the vector from
one point to another jointly, with a full 3×3 covariance (the correlations a
GNSS baseline solution reports). The model is linear: ``∂Δ/∂to = I``,
``∂Δ/∂from = −I`` over the first three components of the point blocks. The
axes are those of the point set — east, north, up of a local system, or
geocentric X, Y, Z — whichever the coordinates are given in; no rotation
between the two is applied.

:func:`coordinate_difference_group` is one component alone (a scalar
observation, e.g. one member of a cluster stacked with
:func:`sapgo.observations.stacked.stack_groups`); :func:`baseline_group` all
three with their covariance.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import index, labels, variances


def coordinate_difference(a: np.ndarray, b: np.ndarray,
                          component: int | np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """``b[:, c] − a[:, c]``, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b)
        From and to points [m].
    component : int or int array, shape (n,)
        Which component each member differences (0, 1, 2 for x, y, z).

    Returns
    -------
    pred : ndarray, shape (n, 1) [m]
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        −1 resp. +1 at the component, 0 elsewhere.
    """
    n = a.shape[0]
    comp = np.broadcast_to(np.asarray(component, dtype=np.intp), (n,))
    rows = np.arange(n)
    Ja = np.zeros((n, 1, a.shape[1]))
    Jb = np.zeros((n, 1, b.shape[1]))
    Ja[rows, 0, comp] = -1.0
    Jb[rows, 0, comp] = 1.0
    return (b[rows, comp] - a[rows, comp])[:, None], [Ja, Jb]


def coordinate_difference_group(frm: Sequence[int], to: Sequence[int], component: int | Sequence[int],
                                observed: np.ndarray, sigma: float | np.ndarray, *,
                                points: str = "points", name: str = "coordinate differences",
                                ids: Sequence[str] | None = None) -> ObservationGroup:
    """Single observed coordinate differences (one baseline component each).

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
        Blocks of the point set at either end.
    component : int or int array, shape (n,)
        Component differenced (0, 1, 2).
    observed : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
    points, name, ids : as for the other groups.
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    a, b = index(frm, n, name), index(to, n, name)
    comp = np.broadcast_to(np.asarray(component, dtype=np.intp), (n,)).copy()

    def model(x: np.ndarray, y: np.ndarray):
        return coordinate_difference(x, y, comp)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name), [(points, a), (points, b)],
                            model, labels(ids, a, b), ("d",))


def baseline(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Baseline vector from a to b, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 3
        From and to points [m].

    Returns
    -------
    pred : ndarray, shape (n, 3)
        ``b[:, :3] − a[:, :3]`` [m].
    jacobians : [ndarray (n, 3, k_a), ndarray (n, 3, k_b)]
        ``−I`` and ``+I`` over the first three components.
    """
    if a.shape[1] < 3 or b.shape[1] < 3:
        raise ValueError("baselines need point blocks of at least three components")
    n = a.shape[0]
    Ja = np.zeros((n, 3, a.shape[1]))
    Jb = np.zeros((n, 3, b.shape[1]))
    Ja[:, :, :3] = -np.eye(3)
    Jb[:, :, :3] = np.eye(3)
    return b[:, :3] - a[:, :3], [Ja, Jb]


def baseline_group(frm: Sequence[int], to: Sequence[int], observed: np.ndarray, covariance: np.ndarray, *,
                   points: str = "points", name: str = "baselines",
                   ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed baselines (three correlated components each) as a group.

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
    observed : ndarray, shape (n, 3)
        ``(ΔX, ΔY, ΔZ)`` = to − from [m].
    covariance : ndarray, shape (n, 3, 3) [m²]
        Symmetric positive definite per baseline.
    points, name, ids : as for the other groups.
    """
    observed = np.asarray(observed, dtype=float).reshape(-1, 3)
    n = observed.shape[0]
    a, b = index(frm, n, name), index(to, n, name)
    return ObservationGroup(name, observed, np.asarray(covariance, dtype=float).reshape(n, 3, 3),
                            [(points, a), (points, b)], baseline, labels(ids, a, b), ("dx", "dy", "dz"))
