"""Exposure-station positions measured directly (orbit tracking), 3×3
covariance per station, possibly correlated between stations."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup


def station_position_group(photo: Sequence[int], xyz: np.ndarray, covariance: np.ndarray, *,
                           ids: Sequence[str], name: str = "station positions",
                           stations: str = "stations") -> ObservationGroup:
    """Tracking data: X_c, Y_c, Z_c of some exposure stations.

    Parameters
    ----------
    photo : int array, shape (n,)
        Blocks of the exposure-station set (components X_c, Y_c, Z_c, ω, φ, κ).
    xyz : ndarray, shape (n, 3) [m]
    covariance : ndarray, shape (n, 3, 3) per station, or (3n, 3n) jointly
        (stations whose errors are correlated, e.g. by one velocity error
        along the orbit) [m²].
    """
    photo = np.asarray(photo, dtype=np.intp)
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    n = photo.size
    cov = np.asarray(covariance, dtype=float)
    select = np.zeros((3, 6))
    select[:, :3] = np.eye(3)
    if cov.shape == (n, 3, 3):
        jac = np.broadcast_to(select, (n, 3, 6))
        return ObservationGroup(name, xyz, cov, [(stations, photo)],
                                lambda s: (s[:, :3], [jac]), list(ids), ("X_c", "Y_c", "Z_c"))
    if cov.shape != (3 * n, 3 * n):
        raise ValueError(f"{name}: covariance must have shape ({n}, 3, 3) or ({3 * n}, {3 * n}), got {cov.shape}")
    # One member of 3n components touching n blocks: the joint covariance
    # couples stations, which a per-station group cannot.
    uses = [(stations, photo[k:k + 1]) for k in range(n)]

    def joint(*blocks: np.ndarray):
        pred = np.concatenate([b[:, :3] for b in blocks], axis=1)
        jacs = []
        for k in range(n):
            J = np.zeros((1, 3 * n, 6))
            J[0, 3 * k:3 * k + 3, :3] = np.eye(3)
            jacs.append(J)
        return pred, jacs
    comps = tuple(f"{c}[{i}]" for i in ids for c in ("X_c", "Y_c", "Z_c"))
    return ObservationGroup(name, xyz.reshape(1, -1), cov[None], uses, joint, ["+".join(ids)], comps)
