"""Image coordinates with Brown's radial and decentering distortion.

The frame camera of Eq. (2.21) with the lens model of Brown (1971, "Close-range
camera calibration"), written in the ideal image coordinates as in AICON's
and OpenCV's models (distortion a function of the undistorted coordinates, so
the model is explicit in the observations)::

    xs = −c · kx / N        ys = −c · ky / N        r² = xs² + ys²
    x = x_p + xs + xs (k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 xs²) + 2 p2 xs ys
    y = y_p + ys + ys (k1 r² + k2 r⁴ + k3 r⁶) + p2 (r² + 2 ys²) + 2 p1 xs ys

with ``(kx, ky, N) = M (P − X0)``, ``M = R3(κ) R2(φ) R1(ω)`` of Eq. (4.1) and
the principal distance ``c > 0`` (the camera looks along −N, as in SAPGO-A).
The decentering terms are Brown's photogrammetric form; OpenCV's ``p1, p2``
are these with the two swapped.

This is the AICON model of :mod:`sapgo.observations.aicon_camera` with
``ck = −c``, ``A1..A3 = k1..k3`` unbalanced (``R0 = 0``), ``B1, B2 = p1, p2``
and no affinity: the projection and its Jacobians are that model's, mapped.

Units: as the image coordinates (mm or m) for c, x_p, y_p; k1 [unit⁻²],
k2 [unit⁻⁴], k3 [unit⁻⁶], p1, p2 [unit⁻¹].
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from .aicon_camera import CAMERA_COMPONENTS as AICON_COMPONENTS
from .aicon_camera import aicon_project, camera_image_group

#: Components of a Brown camera block, in order.
BROWN_COMPONENTS = ("c", "x_p", "y_p", "k1", "k2", "k3", "p1", "p2")

# Column of each Brown component in the AICON block, and the sign of the map.
_TO_AICON = np.array([AICON_COMPONENTS.index(a) for a in ("ck", "xh", "yh", "A1", "A2", "A3", "B1", "B2")])
_SIGN = np.array([-1.0, 1, 1, 1, 1, 1, 1, 1])


def brown_project(station: np.ndarray, point: np.ndarray, camera: np.ndarray
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Predicted image coordinates and their Jacobians, vectorised.

    Parameters
    ----------
    station : ndarray, shape (n, 6)
        ``X0, Y0, Z0, ω, φ, κ``.
    point : ndarray, shape (n, 3)
    camera : ndarray, shape (n, 8)
        :data:`BROWN_COMPONENTS`.

    Returns
    -------
    xy : ndarray, shape (n, 2)
    jacobians : [ndarray (n, 2, 6), ndarray (n, 2, 3), ndarray (n, 2, 8)]
    """
    camera = np.asarray(camera, dtype=float)
    full = np.zeros((camera.shape[0], len(AICON_COMPONENTS)))
    full[:, _TO_AICON] = camera * _SIGN
    xy, (Js, Jp, Jc) = aicon_project(station, point, full)
    return xy, [Js, Jp, Jc[:, :, _TO_AICON] * _SIGN]


def brown_from_aicon(camera: np.ndarray) -> np.ndarray:
    """The Brown camera that images every point as the AICON ``camera``
    (:data:`~sapgo.observations.aicon_camera.CAMERA_COMPONENTS`) does, up to
    its affinity and shear C1, C2, which Brown's model lacks.

    AICON's radial term is balanced, ``Δr/r = A1 (r² − R0²) + …``: its
    constant part ``f0 = −(A1 R0² + A2 R0⁴ + A3 R0⁶)`` is a scale of the image,
    i.e. a principal distance ``c = −ck (1 + f0)``; with ``s = 1 + f0``,
    ``k_i = A_i / s^(2i+1)`` and ``p_i = B_i / s²``.
    """
    ck, xh, yh, A1, A2, A3, B1, B2, _, _, R0 = np.asarray(camera, dtype=float)
    s = 1.0 - (A1 * R0 ** 2 + A2 * R0 ** 4 + A3 * R0 ** 6)
    return np.array([-ck * s, xh, yh, A1 / s ** 3, A2 / s ** 5, A3 / s ** 7, B1 / s ** 2, B2 / s ** 2])


def brown_image_group(photo: Sequence[int], point: Sequence[int], camera: Sequence[int],
                      xy: np.ndarray, covariance: np.ndarray, *, ids: Sequence[str],
                      name: str = "image coordinates", stations: str = "stations",
                      points: str = "points", cameras: str = "cameras") -> ObservationGroup:
    """Measured image coordinates under Brown's camera model.

    Parameters
    ----------
    photo, point, camera : int arrays, shape (n,)
        Block indices into the station (6), point (3) and camera (8,
        :data:`BROWN_COMPONENTS`) parameter sets.
    xy : ndarray, shape (n, 2)
        Measured image coordinates.
    covariance : ndarray, shape (n, 2, 2)
    ids : labels, e.g. ``"image/point"``
    """
    return camera_image_group(brown_project, photo, point, camera, xy, covariance, ids=ids, name=name,
                              stations=stations, points=points, cameras=cameras)
