"""Spatial (slope) distances between two ground points in 3-D.

``d = √(ΔX² + ΔY² + ΔZ²)`` with ``Δ = (to + (0, 0, h_t)) − (from + (0, 0, h_i))``:
the distance from the instrument, ``h_i`` above the station mark, to the target,
``h_t`` above the target mark (both 0 by default). Point blocks need at least
three components X (east), Y (north), Z (up) [m].
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import _pad, index, labels, variances


def _delta(a: np.ndarray, b: np.ndarray, from_dh, to_dh) -> np.ndarray:
    if a.shape[1] < 3 or b.shape[1] < 3:
        raise ValueError("slope distances and vertical angles need 3-component point blocks (X, Y, Z)")
    d = b[:, :3] - a[:, :3]
    d[:, 2] += np.asarray(to_dh, dtype=float) - np.asarray(from_dh, dtype=float)
    return d


def slope_distance(a: np.ndarray, b: np.ndarray, from_dh: float | np.ndarray = 0.0,
                   to_dh: float | np.ndarray = 0.0) -> tuple[np.ndarray, list[np.ndarray]]:
    """Slope distance from a to b, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 3
        From and to points (X, Y, Z) [m].
    from_dh, to_dh : float or ndarray, shape (n,)
        Instrument and target heights above the points [m].

    Returns
    -------
    pred : ndarray, shape (n, 1)
        ``d`` [m].
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        ``∂d/∂b = Δ/d = −∂d/∂a`` over X, Y, Z; zero beyond.
    """
    d = _delta(a, b, from_dh, to_dh)
    rho = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = d / rho[:, None]
    return rho[:, None], [_pad(-u, a.shape[1])[:, None, :], _pad(u, b.shape[1])[:, None, :]]


def slope_distance_model(from_dh: float | np.ndarray = 0.0, to_dh: float | np.ndarray = 0.0):
    """The group model ``(a, b) -> slope_distance(a, b, from_dh, to_dh)``."""
    def model(a: np.ndarray, b: np.ndarray):
        return slope_distance(a, b, from_dh, to_dh)
    return model


def slope_distance_group(frm: Sequence[int], to: Sequence[int], observed: np.ndarray,
                         sigma: float | np.ndarray, *, from_dh: float | np.ndarray = 0.0,
                         to_dh: float | np.ndarray = 0.0, points: str = "points",
                         name: str = "slope distances",
                         ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed slope distances as an observation group.

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
        Blocks of the point set at either end.
    observed : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
    from_dh, to_dh : float or ndarray, shape (n,)
        Instrument and target heights [m].
    points, name, ids : see :func:`sapgo.observations.distance.horizontal_distance_group`.
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    a, b = index(frm, n, name), index(to, n, name)
    fdh = np.broadcast_to(np.asarray(from_dh, dtype=float), (n,)).copy()
    tdh = np.broadcast_to(np.asarray(to_dh, dtype=float), (n,)).copy()
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, a), (points, b)], slope_distance_model(fdh, tdh),
                            labels(ids, a, b), ("d",))
