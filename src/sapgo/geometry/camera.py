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

from .rotation import rotation_matrix_and_phi_derivative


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
    M, dMp = rotation_matrix_and_phi_derivative(station[:, 3], station[:, 4], station[:, 5])
    n = len(station)
    d = point - station[:, :3]
    c = np.einsum("nji,nj->ni", M, d)                      # Mᵀ d
    # ∂c/∂(ω, φ, κ) = (∂M/∂a)ᵀ d; ∂M/∂ω and ∂M/∂κ are M with columns or rows
    # permuted (rotation.py), so only φ needs a product.
    dc = np.empty((n, 3, 3))                               # [n, component of c, angle]
    dc[:, 0, 0] = 0.0
    dc[:, 1, 0] = -c[:, 2]
    dc[:, 2, 0] = c[:, 1]
    dc[:, :, 1] = np.einsum("nji,nj->ni", dMp, d)
    dc[:, :, 2] = M[:, 1, :] * d[:, :1] - M[:, 0, :] * d[:, 1:2]
    f = interior[:, 2]
    u, v, w = c[:, 0], c[:, 1], c[:, 2]
    # x = x_p + s·u, y = y_p + s·v with s = −f/w, so ∂(x, y)/∂c = s·(e_x − (u/w) e_z), s·(e_y − (v/w) e_z).
    sc, xt, yt = -f / w, u / w, v / w
    xy = np.stack([interior[:, 0] + sc * u, interior[:, 1] + sc * v], axis=-1)
    J_point = np.empty((n, 2, 3))                          # ∂c_i/∂X_j = M[j, i]
    J_point[:, 0, :] = sc[:, None] * (M[:, :, 0] - xt[:, None] * M[:, :, 2])
    J_point[:, 1, :] = sc[:, None] * (M[:, :, 1] - yt[:, None] * M[:, :, 2])
    J_station = np.empty((n, 2, 6))
    J_station[:, :, :3] = -J_point
    J_station[:, 0, 3:] = sc[:, None] * (dc[:, 0, :] - xt[:, None] * dc[:, 2, :])
    J_station[:, 1, 3:] = sc[:, None] * (dc[:, 1, :] - yt[:, None] * dc[:, 2, :])
    J_interior = np.zeros((n, 2, 3))
    J_interior[:, 0, 0] = 1.0
    J_interior[:, 1, 1] = 1.0
    J_interior[:, 0, 2] = -xt
    J_interior[:, 1, 2] = -yt
    return xy, J_station, J_point, J_interior
