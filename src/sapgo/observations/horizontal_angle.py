"""Horizontal angles at a station from a backsight to a foresight, clockwise.

``β = α(S→F) − α(S→B)`` wrapped to [0, 2π), with ``α`` the grid azimuth of
:mod:`sapgo.observations.azimuth` (clockwise from north), i.e. the angle turned
clockwise from the backsight B to the foresight F, as a theodolite reads it.

Wrapping: the model made by :func:`horizontal_angle_model` knows the observed
angles and returns the prediction moved by a multiple of 2π to within π of each,
so the engine's residual ``pred − observed`` lies in (−π, π].
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import horizontal_azimuth, index, labels, near, variances, wrap_2pi


def horizontal_angle(s: np.ndarray, b: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Clockwise angle at s from b to f, vectorised.

    Parameters
    ----------
    s, b, f : ndarray, shape (n, k), k ≥ 2
        Station, backsight and foresight points (X east, Y north first) [m].

    Returns
    -------
    pred : ndarray, shape (n, 1)
        ``β`` in [0, 2π) [rad].
    jacobians : [ndarray (n, 1, k_s), ndarray (n, 1, k_b), ndarray (n, 1, k_f)]
        ``∂β/∂f = ∂α(S→F)/∂f``, ``∂β/∂b = −∂α(S→B)/∂b``,
        ``∂β/∂s = ∂α(S→F)/∂s − ∂α(S→B)/∂s`` [rad/m].
    """
    a_f, Js_f, Jf = horizontal_azimuth(s, f)
    a_b, Js_b, Jb = horizontal_azimuth(s, b)
    beta = wrap_2pi(a_f - a_b)
    return beta[:, None], [(Js_f - Js_b)[:, None, :], -Jb[:, None, :], Jf[:, None, :]]


def horizontal_angle_model(observed: np.ndarray):
    """Group model for angles observed as ``observed`` (shape (n,) [rad]):
    :func:`horizontal_angle` moved to within π of each observation."""
    obs = np.asarray(observed, dtype=float).reshape(-1, 1)

    def model(s: np.ndarray, b: np.ndarray, f: np.ndarray):
        pred, jac = horizontal_angle(s, b, f)
        return near(pred, obs), jac
    return model


def horizontal_angle_group(station: Sequence[int], backsight: Sequence[int], foresight: Sequence[int],
                           observed: np.ndarray, sigma: float | np.ndarray, *, points: str = "points",
                           name: str = "horizontal angles",
                           ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed horizontal angles as an observation group.

    Parameters
    ----------
    station, backsight, foresight : int arrays, shape (n,)
        Blocks of the point set ``points`` (used three times per member).
    observed : ndarray, shape (n,) [rad]
    sigma : float or ndarray, shape (n,) [rad]
    points, name : str
    ids : list of str, optional
        Labels (default ``"s-b-f"`` from the block indices).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    s, b, f = index(station, n, name), index(backsight, n, name), index(foresight, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, s), (points, b), (points, f)], horizontal_angle_model(observed),
                            labels(ids, s, b, f, sep="-"), ("angle",))
