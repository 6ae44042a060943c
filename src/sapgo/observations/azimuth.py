"""Grid azimuths (grid bearings) from a station to a target.

The azimuth is the grid bearing clockwise from +Y (grid north) towards +X
(east): ``α = atan2(ΔX, ΔY)`` in [0, 2π), with ``Δ = target − station`` from the
first two components of the point blocks.

Wrapping: the engine forms ``v = pred − observed``. The group model therefore
takes the observed values (a closure made by :func:`azimuth_model`) and returns
the predicted azimuth shifted by a multiple of 2π to within π of each observed
value, so that every residual is the wrapped difference in (−π, π] — an
azimuth observed as 359.99° and predicted as 0.01° has residual +0.02°.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import horizontal_azimuth, index, labels, near, variances


def azimuth(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Azimuth from a to b, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 2
        Station and target points; components 0, 1 are X (east), Y (north) [m].

    Returns
    -------
    pred : ndarray, shape (n, 1)
        Azimuth in [0, 2π) [rad].
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        ``∂α/∂(X_b, Y_b) = (ΔY, −ΔX)/s²`` [rad/m], ``∂α/∂a = −∂α/∂b``.
    """
    az, Ja, Jb = horizontal_azimuth(a, b)
    return az[:, None], [Ja[:, None, :], Jb[:, None, :]]


def azimuth_model(observed: np.ndarray):
    """Group model for azimuths observed as ``observed`` (shape (n,) [rad]):
    :func:`azimuth` with the prediction moved to within π of each observation."""
    obs = np.asarray(observed, dtype=float).reshape(-1, 1)

    def model(a: np.ndarray, b: np.ndarray):
        pred, jac = azimuth(a, b)
        return near(pred, obs), jac
    return model


def azimuth_group(station: Sequence[int], target: Sequence[int], observed: np.ndarray,
                  sigma: float | np.ndarray, *, points: str = "points", name: str = "azimuths",
                  ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed azimuths as an observation group.

    Parameters
    ----------
    station, target : int arrays, shape (n,)
        Blocks of the point set ``points``.
    observed : ndarray, shape (n,) [rad]
        Any representative (mod 2π) is accepted.
    sigma : float or ndarray, shape (n,) [rad]
    points, name : str
    ids : list of str, optional
        Labels (default ``"i→j"``).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    s, t = index(station, n, name), index(target, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, s), (points, t)], azimuth_model(observed),
                            labels(ids, s, t), ("azimuth",))
