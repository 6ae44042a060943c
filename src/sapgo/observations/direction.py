"""Directions: horizontal circle readings of a set (round) of directions,
each set with its own orientation unknown, as in Wolf (1979).

A direction observed at station S to target T in set k is
``r = α(S→T) − o_k``: the grid azimuth (clockwise from north,
:mod:`sapgo.observations.azimuth`) minus the set's orientation ``o_k`` — the
azimuth of the circle's zero. The orientations are a parameter set of one
component per set (default name ``"orientations"``); a station observed in two
rounds has two orientation blocks.

Wrapping: the model made by :func:`direction_model` knows the observed readings
and returns the prediction moved by a multiple of 2π to within π of each, so the
engine's residual ``pred − observed`` lies in (−π, π].
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import horizontal_azimuth, index, labels, near, variances, wrap_2pi


def direction(s: np.ndarray, t: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Direction reading from s to t with orientation o, vectorised.

    Parameters
    ----------
    s, t : ndarray, shape (n, k), k ≥ 2
        Station and target points (X east, Y north first) [m].
    o : ndarray, shape (n, 1)
        Orientation unknown of each reading's set [rad].

    Returns
    -------
    pred : ndarray, shape (n, 1)
        ``α(S→T) − o`` wrapped to [0, 2π) [rad].
    jacobians : [ndarray (n, 1, k_s), ndarray (n, 1, k_t), ndarray (n, 1, 1)]
        Azimuth derivatives for s and t; ``∂r/∂o = −1``.
    """
    az, Js, Jt = horizontal_azimuth(s, t)
    pred = wrap_2pi(az - o[:, 0])
    return pred[:, None], [Js[:, None, :], Jt[:, None, :], np.full((s.shape[0], 1, 1), -1.0)]


def direction_model(observed: np.ndarray):
    """Group model for readings ``observed`` (shape (n,) [rad]):
    :func:`direction` moved to within π of each observation."""
    obs = np.asarray(observed, dtype=float).reshape(-1, 1)

    def model(s: np.ndarray, t: np.ndarray, o: np.ndarray):
        pred, jac = direction(s, t, o)
        return near(pred, obs), jac
    return model


def approximate_orientations(points: np.ndarray, station: Sequence[int], target: Sequence[int],
                             set_index: Sequence[int], observed: np.ndarray,
                             n_sets: int | None = None) -> np.ndarray:
    """Initial orientation of every set: the circular mean of ``α(S→T) − r``
    over its readings, from the approximate point coordinates.

    Parameters
    ----------
    points : ndarray, shape (n_points, k)
    station, target, set_index : int arrays, shape (n,)
    observed : ndarray, shape (n,) [rad]
    n_sets : int, optional
        Number of sets (default ``max(set_index) + 1``).

    Returns
    -------
    ndarray, shape (n_sets, 1) [rad], in [0, 2π); 0 for a set without readings.
    """
    st, tg = np.asarray(station, dtype=np.intp), np.asarray(target, dtype=np.intp)
    k = np.asarray(set_index, dtype=np.intp)
    n_sets = int(k.max()) + 1 if n_sets is None else n_sets
    az, _, _ = horizontal_azimuth(points[st], points[tg])
    d = az - np.asarray(observed, dtype=float)
    c = np.bincount(k, np.cos(d), n_sets)
    s = np.bincount(k, np.sin(d), n_sets)
    return wrap_2pi(np.arctan2(s, c))[:, None]


def direction_group(station: Sequence[int], target: Sequence[int], set_index: Sequence[int],
                    observed: np.ndarray, sigma: float | np.ndarray, *, points: str = "points",
                    orientations: str = "orientations", name: str = "directions",
                    ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed directions as an observation group.

    Parameters
    ----------
    station, target : int arrays, shape (n,)
        Blocks of the point set ``points``.
    set_index : int array, shape (n,)
        Block of the orientation set ``orientations`` (one component, [rad])
        that each reading belongs to.
    observed : ndarray, shape (n,) [rad]
    sigma : float or ndarray, shape (n,) [rad]
    points, orientations, name : str
    ids : list of str, optional
        Labels (default ``"s→t"`` from the block indices).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    s, t, k = index(station, n, name), index(target, n, name), index(set_index, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, s), (points, t), (orientations, k)], direction_model(observed),
                            labels(ids, s, t), ("direction",))
