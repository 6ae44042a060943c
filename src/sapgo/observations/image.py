"""Image coordinates: collinearity, Eq. (2.21), 2×2 covariance per point."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..geometry.camera import collinearity
from ..lsq import ObservationGroup


def image_model(station: np.ndarray, point: np.ndarray, interior: np.ndarray):
    """Engine model of image coordinates: blocks (n, 6), (n, 3), (n, 3) →
    prediction (n, 2) and Jacobians (n, 2, 6), (n, 2, 3), (n, 2, 3)."""
    xy, Js, Jp, Ji = collinearity(station, point, interior)
    return xy, [Js, Jp, Ji]


def image_group(photo: Sequence[int], point: Sequence[int], camera: Sequence[int], xy: np.ndarray,
                covariance: np.ndarray, *, ids: Sequence[str], name: str = "image coordinates",
                stations: str = "stations", points: str = "points", cameras: str = "cameras"
                ) -> ObservationGroup:
    """Measured image coordinates as an observation group.

    Parameters
    ----------
    photo, point, camera : int arrays, shape (n,)
        Block indices into the exposure-station, ground-point and camera
        (interior orientation x_p, y_p, f) parameter sets.
    xy : ndarray, shape (n, 2)
        Measured image coordinates [m], camera frame of Eq. (2.21).
    covariance : ndarray, shape (n, 2, 2) [m²]
    ids : labels, e.g. "photo/point"
    """
    return ObservationGroup(name, xy, covariance,
                            [(stations, np.asarray(photo)), (points, np.asarray(point)), (cameras, np.asarray(camera))],
                            image_model, list(ids), ("x", "y"))
