"""Camera calibration from directional angles: the observation model.

A travelling telescope (goniometer) sights, through the lens, the reseau
points engraved on the camera's focal plane, and reads for each the
horizontal angle α and the vertical angle β of the ray through the lens's
rear nodal point (the perspective centre). The reseau image coordinates are
measured too (Wong 1975, "Camera calibration").

Frames
------
*Camera frame*: sapgo's frame of Eq. (2.21) (:mod:`sapgo.geometry.camera`):
x, y in the focal plane, principal point at (x_p, y_p), perspective centre at
(x_p, y_p, f), z pointing away from the object side. The ray of reseau point j
has camera components::

    r_j = (x_j − x_p − dx_j,  y_j − y_p − dy_j,  −f)

with Brown's radial distortion (none by default)::

    x̄ = x_j − x_p,  ȳ = y_j − y_p,  ρ² = x̄² + ȳ²,
    dx_j = x̄ (k1 ρ² + k2 ρ⁴),   dy_j = ȳ (k1 ρ² + k2 ρ⁴)

``dx`` is the displacement of the image from its distortion-free position
(outward for k1 > 0). ``r_j`` points from the perspective centre towards the
object side, i.e. towards the telescope (the diapositive convention of
Eq. 2.21, where a point in front of the camera has c_3 < 0).

*Instrument frame* (the goniometer's): Y is its primary ("vertical")
axis, X the secondary (trunnion) axis at α = 0, Z = X × Y; the camera
faces the telescope along −Z. The ray's instrument components are::

    u_j = M(ω, φ, κ) · r_j

with M = R3(κ)·R2(φ)·R1(ω) of Eq. (4.1). This is the convention of
Eq. (2.21), where a ground vector d has camera components c = Mᵀ d: the
instrument frame takes the place of the ground frame, so (ω, φ, κ) mean what
a photo's attitude means in SAPGO-A, and a point at infinity in the
direction u_j images, by :func:`sapgo.geometry.camera.collinearity`, exactly
at the reseau point. ω = φ = κ = 0 is a camera whose axes are parallel to
the instrument's. The translation between the frames does not enter
directions.

*Angles*::

    α = atan2(u_x, −u_z)                 horizontal angle, about Y, from −Z towards +X
    β = atan2(u_y, √(u_x² + u_z²))       vertical angle, elevation out of the XZ plane towards +Y

so that ``u / |u| = (cos β sin α, sin β, −cos β cos α)``: a theodolite
whose standing axis is Y. For a camera aligned with the instrument,
α ≈ (x − x_p)/f and β ≈ (y − y_p)/f. α is returned within π of the
observed value (the residual is wrapped to (−π, π]). A constant offset of
the horizontal circle is a rotation of the camera about Y and is absorbed by
(ω, φ, κ); the vertical circle must be free of index error.

Units are SI: metres (k1 in m⁻², k2 in m⁻⁴), radians.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..geometry.rotation import rotation_matrix_derivatives

#: Interior-orientation components, in block order; the first 3 + (number of
#: distortion terms) are used.
INTERIOR = ("x_p", "y_p", "f", "k1", "k2")
#: Orientation of the camera relative to the instrument.
ORIENTATION = ("omega", "phi", "kappa")
#: Distortion terms, in order.
DISTORTION = ("k1", "k2")


def unit_vector(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Instrument components of the unit ray with angles (α, β), shape (..., 3):
    ``(cos β sin α, sin β, −cos β cos α)``."""
    alpha, beta = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    cb = np.cos(beta)
    return np.stack([cb * np.sin(alpha), np.sin(beta), -cb * np.cos(alpha)], axis=-1)


def angles_of(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(α, β) of instrument vectors u, shape (..., 3) (any length)."""
    u = np.asarray(u, dtype=float)
    return np.arctan2(u[..., 0], -u[..., 2]), np.arctan2(u[..., 1], np.hypot(u[..., 0], u[..., 2]))


def ideal_coordinates(interior: np.ndarray, reseau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distortion-corrected image vectors relative to the principal point.

    Parameters
    ----------
    interior : ndarray, shape (n, 3 + d), d = 0, 1, 2
        x_p, y_p, f [, k1 [, k2]].
    reseau : ndarray, shape (n, 2)
        Reseau coordinates x, y [m].

    Returns
    -------
    q : ndarray, shape (n, 2)
        ``(x − x_p − dx, y − y_p − dy)``.
    D : ndarray, shape (n, 2, 2)
        ``∂q/∂(x, y)``; ``∂q/∂(x_p, y_p) = −D``.
    Dk : ndarray, shape (n, 2, d)
        ``∂q/∂(k1, k2)``.
    """
    d = interior.shape[1] - 3
    q0 = reseau - interior[:, :2]
    n = q0.shape[0]
    if d == 0:
        return q0.copy(), np.broadcast_to(np.eye(2), (n, 2, 2)).copy(), np.zeros((n, 2, 0))
    rho2 = np.sum(q0 ** 2, axis=1)
    k1 = interior[:, 3]
    k2 = interior[:, 4] if d > 1 else np.zeros(n)
    L = k1 * rho2 + k2 * rho2 ** 2
    dL = 2.0 * (k1 + 2.0 * k2 * rho2)                       # ∂L/∂q0 = dL · q0
    q = q0 * (1.0 - L)[:, None]
    D = (1.0 - L)[:, None, None] * np.eye(2) - dL[:, None, None] * q0[:, :, None] * q0[:, None, :]
    Dk = np.empty((n, 2, d))
    Dk[:, :, 0] = -q0 * rho2[:, None]
    if d > 1:
        Dk[:, :, 1] = -q0 * (rho2 ** 2)[:, None]
    return q, D, Dk


def directional_angles(interior: np.ndarray, orientation: np.ndarray, reseau: np.ndarray
                       ) -> tuple[np.ndarray, list[np.ndarray]]:
    """α, β of the rays through reseau points, with analytic Jacobians.

    Parameters
    ----------
    interior : ndarray, shape (n, 3 + d)
        x_p, y_p, f [m] and d ∈ {0, 1, 2} radial terms k1 [m⁻²], k2 [m⁻⁴].
    orientation : ndarray, shape (n, 3)
        ω, φ, κ of the camera relative to the instrument [rad].
    reseau : ndarray, shape (n, 2)
        True reseau coordinates x, y [m].

    Returns
    -------
    angles : ndarray, shape (n, 2)
        α, β [rad] (α in (−π, π]).
    jacobians : [ndarray (n, 2, 3 + d), ndarray (n, 2, 3), ndarray (n, 2, 2)]
        With respect to the interior block, the orientation and the reseau
        coordinates.
    """
    n = reseau.shape[0]
    q, D, Dk = ideal_coordinates(interior, reseau)
    r = np.concatenate([q, -interior[:, 2:3]], axis=1)             # (n, 3)
    M, dM = rotation_matrix_derivatives(orientation[:, 0], orientation[:, 1], orientation[:, 2])
    u = np.einsum("nij,nj->ni", M, r)
    ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]
    h2 = ux ** 2 + uz ** 2
    h = np.sqrt(h2)
    u2 = h2 + uy ** 2
    alpha = np.arctan2(ux, -uz)
    beta = np.arctan2(uy, h)
    # ∂(α, β)/∂u
    dA = np.zeros((n, 2, 3))
    dA[:, 0, 0] = -uz / h2
    dA[:, 0, 2] = ux / h2
    dA[:, 1, 0] = -uy * ux / (h * u2)
    dA[:, 1, 1] = h / u2
    dA[:, 1, 2] = -uy * uz / (h * u2)
    dAM = dA @ M                                                   # ∂(α, β)/∂r, (n, 2, 3)
    J_reseau = dAM[:, :, :2] @ D                                   # ∂/∂(x, y)
    d = interior.shape[1] - 3
    J_int = np.empty((n, 2, 3 + d))
    J_int[:, :, :2] = -J_reseau
    J_int[:, :, 2] = -dAM[:, :, 2]
    if d:
        J_int[:, :, 3:] = dAM[:, :, :2] @ Dk
    J_ori = dA @ np.einsum("naij,nj->nia", dM, r)                  # (n, 2, 3)
    return np.stack([alpha, beta], axis=1), [J_int, J_ori, J_reseau]


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle moved by a multiple of 2π into (−π, π]."""
    a = np.asarray(angle, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def angle_model(observed: np.ndarray):
    """Group model for observed (α, β), shape (n, 2) [rad]: :func:`directional_angles`
    with α moved to within π of its observation, so that the engine's residual
    ``predicted − observed`` lies in (−π, π]."""
    obs = np.asarray(observed, dtype=float).reshape(-1, 2)

    def model(interior: np.ndarray, orientation: np.ndarray, reseau: np.ndarray):
        pred, jac = directional_angles(interior, orientation, reseau)
        pred = pred.copy()
        pred[:, 0] = obs[:, 0] + wrap(pred[:, 0] - obs[:, 0])
        return pred, jac
    return model


def interior_components(distortion: Sequence[str]) -> tuple[str, ...]:
    """Names of the interior block's components for the given distortion terms."""
    return INTERIOR[:3 + len(tuple(distortion))]
