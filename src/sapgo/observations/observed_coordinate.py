"""Observed coordinates: a point component measured directly, ``ℓ = x_c``.

These carry prior knowledge of coordinates into an adjustment — the weighted
(dynamic) datum of a geodetic network, where the datum points are not held
fixed but observed with their standard deviations or a covariance matrix. A
single component per member here; several correlated ones are stacked into
one member with :func:`sapgo.observations.stacked.stack_groups` (a datum with
a full covariance matrix). Linear: the Jacobian is 1 at the observed
component.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import index, labels, variances


def coordinate(x: np.ndarray, component: int | np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """``x[:, c]``, vectorised.

    Parameters
    ----------
    x : ndarray, shape (n, k)
        Point blocks [m].
    component : int or int array, shape (n,)
        Component observed by each member.

    Returns
    -------
    pred : ndarray, shape (n, 1) [m]
    jacobians : [ndarray (n, 1, k)]
        1 at the observed component, 0 elsewhere.
    """
    n = x.shape[0]
    comp = np.broadcast_to(np.asarray(component, dtype=np.intp), (n,))
    rows = np.arange(n)
    J = np.zeros((n, 1, x.shape[1]))
    J[rows, 0, comp] = 1.0
    return x[rows, comp][:, None], [J]


def coordinate_group(block: Sequence[int], component: int | Sequence[int], observed: np.ndarray,
                     sigma: float | np.ndarray, *, points: str = "points", name: str = "observed coordinates",
                     ids: Sequence[str] | None = None) -> ObservationGroup:
    """Directly observed coordinates as an observation group.

    Parameters
    ----------
    block : int array, shape (n,)
        Block of the point set each member observes.
    component : int or int array, shape (n,)
        Component observed (0, 1, 2 for x, y, z — or the height's index).
    observed : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
    points, name : str
    ids : list of str, optional
        Labels (default the block indices).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    b = index(block, n, name)
    comp = np.broadcast_to(np.asarray(component, dtype=np.intp), (n,)).copy()

    def model(x: np.ndarray):
        return coordinate(x, comp)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name), [(points, b)], model,
                            labels(ids, b), ("coordinate",))
