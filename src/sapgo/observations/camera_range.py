"""Camera-to-ground ranges (laser altimeter): straight-line distance from the
perspective centre to a ground point."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup


def range_model(station: np.ndarray, point: np.ndarray):
    """‖X − X_c‖ and its Jacobians: blocks (n, 6), (n, 3) → (n, 1), [(n, 1, 6), (n, 1, 3)]."""
    d = point - station[:, :3]
    rho = np.linalg.norm(d, axis=1, keepdims=True)
    u = d / rho
    J_station = np.zeros((len(d), 1, 6))
    J_station[:, 0, :3] = -u
    return rho, [J_station, u[:, None, :]]


def range_group(photo: Sequence[int], point: Sequence[int], ranges: np.ndarray, sigma: np.ndarray, *,
                ids: Sequence[str], name: str = "camera ranges", stations: str = "stations",
                points: str = "points") -> ObservationGroup:
    """Laser-altimeter ranges.

    Parameters
    ----------
    photo, point : int arrays, shape (n,)
    ranges : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
    """
    ranges = np.asarray(ranges, dtype=float).reshape(-1)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), ranges.shape)
    return ObservationGroup(name, ranges[:, None], (sig ** 2)[:, None, None],
                            [(stations, np.asarray(photo)), (points, np.asarray(point))],
                            range_model, list(ids), ("range",))
