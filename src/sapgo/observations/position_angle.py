"""Spatial (position) angles: the angle at a station between two 3-D sights.

With ``u = A − S`` and ``v = B − S`` (station S, targets A and B; X east,
Y north, Z up, all three components), the position angle is

    θ = atan2(|u × v|, u · v)  in [0, π],

the angle in the plane of the two sights — not its projection onto the
horizon (that is :mod:`sapgo.observations.horizontal_angle`). It is symmetric
in A and B. Derivatives, with ``û, v̂`` the unit sights:

    ∂θ/∂A = −(v̂ − cos θ · û) / (|u| sin θ),
    ∂θ/∂B = −(û − cos θ · v̂) / (|v| sin θ),
    ∂θ/∂S = −(∂θ/∂A + ∂θ/∂B),

undefined where the sights are parallel (θ = 0 or π). No wrapping is needed:
θ never crosses the ±π cut.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import _pad, index, labels, variances


def position_angle(s: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Spatial angle at s between the sights to a and b, vectorised.

    Parameters
    ----------
    s, a, b : ndarray, shape (n, k), k ≥ 3
        Station and the two targets (X, Y, Z) [m].

    Returns
    -------
    pred : ndarray, shape (n, 1)
        θ in [0, π] [rad].
    jacobians : [ndarray (n, 1, k_s), ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        [rad/m], over X, Y, Z; zero beyond.
    """
    if min(s.shape[1], a.shape[1], b.shape[1]) < 3:
        raise ValueError("position angles need 3-component point blocks (X, Y, Z)")
    u = a[:, :3] - s[:, :3]
    v = b[:, :3] - s[:, :3]
    lu = np.linalg.norm(u, axis=1)
    lv = np.linalg.norm(v, axis=1)
    cross = np.linalg.norm(np.cross(u, v), axis=1)
    dot = np.einsum("ij,ij->i", u, v)
    theta = np.arctan2(cross, dot)
    with np.errstate(divide="ignore", invalid="ignore"):
        uh, vh = u / lu[:, None], v / lv[:, None]
        cos, sin = np.cos(theta)[:, None], np.sin(theta)[:, None]
        ga = -(vh - cos * uh) / (lu[:, None] * sin)
        gb = -(uh - cos * vh) / (lv[:, None] * sin)
    gs = -(ga + gb)
    return theta[:, None], [_pad(gs, s.shape[1])[:, None, :], _pad(ga, a.shape[1])[:, None, :],
                            _pad(gb, b.shape[1])[:, None, :]]


def position_angle_group(station: Sequence[int], first: Sequence[int], second: Sequence[int],
                         observed: np.ndarray, sigma: float | np.ndarray, *, points: str = "points",
                         name: str = "position angles", ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed position angles as an observation group.

    Parameters
    ----------
    station, first, second : int arrays, shape (n,)
        Blocks of the point set: the station and the two targets.
    observed : ndarray, shape (n,) [rad]
    sigma : float or ndarray, shape (n,) [rad]
    points, name : str
    ids : list of str, optional
        Labels (default ``"s-a-b"`` from the block indices).
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    s, a, b = index(station, n, name), index(first, n, name), index(second, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, s), (points, a), (points, b)], position_angle,
                            labels(ids, s, a, b, sep="-"), ("position angle",))
