"""Horizontal distances between two ground points.

The horizontal distance is ``s = √(ΔX² + ΔY²)`` with ``Δ = to − from``, from the
first two components (X east, Y north) of the point blocks; any further
component (Z) is ignored. A slope distance through the third component is
:mod:`sapgo.observations.slope_distance`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import _pad, index, labels, variances


def horizontal_distance(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Horizontal distance from a to b, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 2
        From and to points [m]; components 0, 1 are X (east), Y (north).

    Returns
    -------
    pred : ndarray, shape (n, 1)
        ``s`` [m].
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        ``∂s/∂b = (ΔX, ΔY)/s = −∂s/∂a``, zero for components beyond the first
        two. Undefined (NaN) when the points coincide in plan.
    """
    dx = b[:, 0] - a[:, 0]
    dy = b[:, 1] - a[:, 1]
    s = np.hypot(dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.stack([dx / s, dy / s], axis=1)
    return s[:, None], [_pad(-u, a.shape[1])[:, None, :], _pad(u, b.shape[1])[:, None, :]]


def horizontal_distance_model():
    """The group model: :func:`horizontal_distance` itself (it needs no data)."""
    return horizontal_distance


def horizontal_distance_group(frm: Sequence[int], to: Sequence[int], observed: np.ndarray,
                              sigma: float | np.ndarray, *, points: str = "points",
                              name: str = "horizontal distances",
                              ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed horizontal distances as an observation group.

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
        Blocks of the point set ``points`` at either end (the set is used
        twice, once per end; the engine adds both Jacobian blocks).
    observed : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
        Standard deviation of each distance.
    points : str
        Name of the point parameter set.
    name : str
        Name of the group.
    ids : list of str, optional
        One label per distance (default ``"i→j"`` from the block indices).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    a, b = index(frm, n, name), index(to, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, a), (points, b)], horizontal_distance,
                            labels(ids, a, b), ("s",))
