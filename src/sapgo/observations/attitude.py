"""Camera attitudes ω, φ, κ measured directly (stellar camera), 3×3
covariance per exposure."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles to (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def attitude_group(photo: Sequence[int], angles: np.ndarray, covariance: np.ndarray, *,
                   ids: Sequence[str], name: str = "attitudes", stations: str = "stations") -> ObservationGroup:
    """Stellar-camera attitudes of some exposure stations.

    The prediction is the measured angle plus the wrapped difference, so a
    parameter and a measurement on either side of ±180° compare correctly.

    Parameters
    ----------
    photo : int array, shape (n,)
    angles : ndarray, shape (n, 3)
        Measured ω, φ, κ [rad], the convention of Eq. (4.1).
    covariance : ndarray, shape (n, 3, 3) [rad²]
    """
    photo = np.asarray(photo, dtype=np.intp)
    angles = np.asarray(angles, dtype=float).reshape(-1, 3)
    select = np.zeros((3, 6))
    select[:, 3:] = np.eye(3)
    jac = np.broadcast_to(select, (photo.size, 3, 6))

    def model(s: np.ndarray):
        return angles + wrap(s[:, 3:] - angles), [jac]
    return ObservationGroup(name, angles, covariance, [(stations, photo)], model, list(ids), ("ω", "φ", "κ"))
