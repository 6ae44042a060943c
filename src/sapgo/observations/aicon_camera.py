"""Image coordinates with the AICON 3D Studio camera model.

The model of AICON's bundle adjustment ("Bündelblockausgleichung"), as written
in its ``.ior`` / ``.eor`` / ``.phc`` exports (and as modelled by the JAICOV
reader of applied-geodesy/bundle-adjustment):

Exterior orientation (``.eor`` rotation order 0): the projection centre
``(X0, Y0, Z0)`` and angles ``ω, φ, κ`` [rad] of ``M = R3(κ) R2(φ) R1(ω)`` —
exactly the matrix of Wong (1974), Eq. (4.1)
(:func:`sapgo.geometry.rotation.rotation_matrix`). The camera-frame vector of
an object point ``P`` is ``(kx, ky, N) = M (P − X0)``.

Interior orientation: AICON writes the principal distance ``ck`` *negative*
(``ck ≈ −28.785`` mm for a 28 mm lens) and the ideal image point is::

    xs = ck · kx / N          ys = ck · ky / N

i.e. the classical collinearity ``xs = −c kx / N`` with ``c = −ck > 0`` (the
camera looks along −N). This sign was established on the JAICOV example: the
exported adjusted orientations reproduce the measured ``.phc`` coordinates to
0.42 / 0.37 µm RMS, the report's residual level; the opposite sign is off by
~10 mm. The measured coordinate is ``x = xh + xs + Δx``,
``y = yh + ys + Δy`` with ``r² = xs² + ys²`` and the corrections

* radial, balanced at the zero-crossing radius R0 (constant, not adjusted)::

      Δr/r = A1 (r² − R0²) + A2 (r⁴ − R0⁴) + A3 (r⁶ − R0⁶)
      Δx_rad = xs · Δr/r,  Δy_rad = ys · Δr/r

* decentering: ``Δx_tan = B1 (r² + 2 xs²) + 2 B2 xs ys``,
  ``Δy_tan = B2 (r² + 2 ys²) + 2 B1 xs ys``
* affinity and shear (x only): ``Δx_aff = C1 xs + C2 ys``.

Distortion is a function of the ideal (undistorted) coordinates, so the model
is explicit in the observations and the Jacobians are closed-form.

Units: millimetres for image coordinates, ck, xh, yh, R0 and the object space
as written (mm in the JAICOV example); A1 [mm⁻²], A2 [mm⁻⁴], A3 [mm⁻⁶],
B1, B2 [mm⁻¹], C1, C2 [1].

Parameter blocks: stations ``(X0, Y0, Z0, ω, φ, κ)``, points ``(X, Y, Z)`` and
cameras :data:`CAMERA_COMPONENTS` (R0 is carried in the camera block so that
several cameras can share one group; hold it fixed).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..geometry.rotation import rotation_matrix_derivatives
from ..lsq import ObservationGroup

#: Components of an AICON camera block, in order.
CAMERA_COMPONENTS = ("ck", "xh", "yh", "A1", "A2", "A3", "B1", "B2", "C1", "C2", "R0")
#: Components of a station block.
STATION_COMPONENTS = ("X0", "Y0", "Z0", "omega", "phi", "kappa")


def aicon_project(station: np.ndarray, point: np.ndarray, camera: np.ndarray
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Predicted image coordinates and their Jacobians, vectorised.

    Parameters
    ----------
    station : ndarray, shape (n, 6)
        ``X0, Y0, Z0, ω, φ, κ``.
    point : ndarray, shape (n, 3)
        ``X, Y, Z``.
    camera : ndarray, shape (n, 11)
        :data:`CAMERA_COMPONENTS`.

    Returns
    -------
    xy : ndarray, shape (n, 2)
    jacobians : [ndarray (n, 2, 6), ndarray (n, 2, 3), ndarray (n, 2, 11)]
        With respect to station, point and camera.
    """
    station = np.asarray(station, dtype=float)
    point = np.asarray(point, dtype=float)
    camera = np.asarray(camera, dtype=float)
    n = station.shape[0]
    ck, xh, yh, A1, A2, A3, B1, B2, C1, C2, R0 = camera.T
    M, dM = rotation_matrix_derivatives(station[:, 3], station[:, 4], station[:, 5])
    M = M.reshape(n, 3, 3)
    dM = dM.reshape(n, 3, 3, 3)
    d = point - station[:, :3]
    k = np.einsum("nij,nj->ni", M, d)                       # (kx, ky, N)
    kx, ky, N = k.T
    xs = ck * kx / N
    ys = ck * ky / N
    r2 = xs * xs + ys * ys
    r4, r6 = r2 * r2, r2 * r2 * r2
    R02 = R0 * R0
    R04, R06 = R02 * R02, R02 * R02 * R02
    f = A1 * (r2 - R02) + A2 * (r4 - R04) + A3 * (r6 - R06)  # Δr / r
    x = xh + xs + xs * f + B1 * (r2 + 2 * xs * xs) + 2 * B2 * xs * ys + C1 * xs + C2 * ys
    y = yh + ys + ys * f + B2 * (r2 + 2 * ys * ys) + 2 * B1 * xs * ys
    xy = np.stack([x, y], axis=1)

    # ∂(x, y)/∂(xs, ys)
    g = A1 + 2 * A2 * r2 + 3 * A3 * r4                     # ∂f/∂(r²)
    D = np.empty((n, 2, 2))
    D[:, 0, 0] = 1 + f + 2 * xs * xs * g + 6 * B1 * xs + 2 * B2 * ys + C1
    D[:, 0, 1] = 2 * xs * ys * g + 2 * B1 * ys + 2 * B2 * xs + C2
    D[:, 1, 0] = 2 * xs * ys * g + 2 * B2 * xs + 2 * B1 * ys
    D[:, 1, 1] = 1 + f + 2 * ys * ys * g + 6 * B2 * ys + 2 * B1 * xs
    # ∂(xs, ys)/∂(kx, ky, N)
    U = np.zeros((n, 2, 3))
    U[:, 0, 0] = ck / N
    U[:, 1, 1] = ck / N
    U[:, 0, 2] = -xs / N
    U[:, 1, 2] = -ys / N
    DU = D @ U                                              # ∂(x, y)/∂k
    Jp = DU @ M                                             # ∂k/∂P = M
    Js = np.empty((n, 2, 6))
    Js[:, :, :3] = -Jp
    dk = np.einsum("naij,nj->nia", dM, d)                   # ∂k/∂(ω, φ, κ)
    Js[:, :, 3:] = DU @ dk

    Jc = np.zeros((n, 2, 11))
    Jc[:, :, 0] = np.einsum("nij,nj->ni", D, np.stack([xs, ys], 1) / ck[:, None])
    Jc[:, 0, 1] = 1.0
    Jc[:, 1, 2] = 1.0
    for j, p in ((3, r2 - R02), (4, r4 - R04), (5, r6 - R06)):
        Jc[:, 0, j] = xs * p
        Jc[:, 1, j] = ys * p
    Jc[:, 0, 6] = r2 + 2 * xs * xs
    Jc[:, 1, 6] = 2 * xs * ys
    Jc[:, 0, 7] = 2 * xs * ys
    Jc[:, 1, 7] = r2 + 2 * ys * ys
    Jc[:, 0, 8] = xs
    Jc[:, 0, 9] = ys
    df_dR0 = -(2 * A1 * R0 + 4 * A2 * R0 * R02 + 6 * A3 * R0 * R04)
    Jc[:, 0, 10] = xs * df_dR0
    Jc[:, 1, 10] = ys * df_dR0
    return xy, [Js, Jp, Jc]


def aicon_image_group(photo: Sequence[int], point: Sequence[int], camera: Sequence[int],
                      xy: np.ndarray, covariance: np.ndarray, *, ids: Sequence[str],
                      name: str = "image coordinates", stations: str = "stations",
                      points: str = "points", cameras: str = "cameras") -> ObservationGroup:
    """Measured image coordinates under the AICON camera model.

    Parameters
    ----------
    photo, point, camera : int arrays, shape (n,)
        Block indices into the station (6), point (3) and camera (11,
        :data:`CAMERA_COMPONENTS`) parameter sets.
    xy : ndarray, shape (n, 2)
        Measured image coordinates [mm], as in the ``.phc`` file.
    covariance : ndarray, shape (n, 2, 2) [mm²]
    ids : labels, e.g. ``"image/point"``
    """
    return camera_image_group(aicon_project, photo, point, camera, xy, covariance, ids=ids, name=name,
                              stations=stations, points=points, cameras=cameras)


def camera_image_group(model, photo: Sequence[int], point: Sequence[int], camera: Sequence[int],
                       xy: np.ndarray, covariance: np.ndarray, *, ids: Sequence[str], name: str,
                       stations: str, points: str, cameras: str) -> ObservationGroup:
    """Image coordinates under a camera ``model(station, point, camera)``."""
    return ObservationGroup(name, xy, covariance,
                            [(stations, np.asarray(photo)), (points, np.asarray(point)),
                             (cameras, np.asarray(camera))],
                            model, list(ids), ("x", "y"))
