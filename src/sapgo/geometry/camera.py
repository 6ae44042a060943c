"""The frame camera: collinearity as Eq. (2.21) of Wong (1974).

For exposure station i with perspective centre (X_c, Y_c, Z_c) and rotation
M(ω, φ, κ) of Eq. (4.1), a ground point j images at::

    x_ij = x_p − f · [m11 ΔX + m21 ΔY + m31 ΔZ] / [m13 ΔX + m23 ΔY + m33 ΔZ]
    y_ij = y_p − f · [m12 ΔX + m22 ΔY + m32 ΔZ] / [m13 ΔX + m23 ΔY + m33 ΔZ]

with ΔX = X_j − X_c etc. The bracketed sums are the components of
``c = Mᵀ (X − X_c)``: in SAPGO-A's equation M takes camera axes into ground
axes. Image coordinates are in the camera frame with x, y in the focal
plane, the principal point at (x_p, y_p), the camera's z axis pointing away
from the scene (so c_3 < 0 for a point in front of the camera, and a point
in the +x direction of a vertical photograph images at +x). Lengths in
metres (f, x, y too), angles in radians.
"""

from __future__ import annotations

import numpy as np

from .rotation import rotation_matrix_derivatives


def collinearity(station: np.ndarray, point: np.ndarray, interior: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Image coordinates by Eq. (2.21) and their Jacobians, vectorised.

    Parameters
    ----------
    station : ndarray, shape (n, 6)
        Exterior orientation per observation: X_c, Y_c, Z_c [m], ω, φ, κ [rad].
    point : ndarray, shape (n, 3)
        Ground coordinates X, Y, Z [m].
    interior : ndarray, shape (n, 3)
        Interior orientation x_p, y_p, f [m].

    Returns
    -------
    xy : ndarray, shape (n, 2)
    J_station : ndarray, shape (n, 2, 6)
    J_point : ndarray, shape (n, 2, 3)
    J_interior : ndarray, shape (n, 2, 3)
    """
    M, dM = rotation_matrix_derivatives(station[:, 3], station[:, 4], station[:, 5])
    d = point - station[:, :3]
    c = np.einsum("nji,nj->ni", M, d)                      # Mᵀ d
    dc_dang = np.einsum("naji,nj->nia", dM, d)             # (∂M/∂a)ᵀ d, (n, 3, 3)
    f = interior[:, 2]
    u, v, w = c[:, 0], c[:, 1], c[:, 2]
    xy = np.stack([interior[:, 0] - f * u / w, interior[:, 1] - f * v / w], axis=-1)
    # ∂(x, y)/∂c
    dxy_dc = np.zeros((len(u), 2, 3))
    dxy_dc[:, 0, 0] = -f / w
    dxy_dc[:, 0, 2] = f * u / w ** 2
    dxy_dc[:, 1, 1] = -f / w
    dxy_dc[:, 1, 2] = f * v / w ** 2
    J_point = np.einsum("nac,njc->naj", dxy_dc, M)         # ∂c/∂X = Mᵀ
    J_station = np.empty((len(u), 2, 6))
    J_station[:, :, :3] = -J_point
    J_station[:, :, 3:] = dxy_dc @ dc_dang
    J_interior = np.zeros((len(u), 2, 3))
    J_interior[:, 0, 0] = 1.0
    J_interior[:, 1, 1] = 1.0
    J_interior[:, 0, 2] = -u / w
    J_interior[:, 1, 2] = -v / w
    return xy, J_station, J_point, J_interior
