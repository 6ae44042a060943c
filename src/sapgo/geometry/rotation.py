"""The ω-φ-κ rotation matrix of the seeds.

``M = R3(κ) · R2(φ) · R1(ω)`` with the element definitions of Wong (1974),
Eq. (4.1)::

    m11 =  cos φ cos κ    m12 = cos ω sin κ + sin ω sin φ cos κ    m13 = sin ω sin κ − cos ω sin φ cos κ
    m21 = −cos φ sin κ    m22 = cos ω cos κ − sin ω sin φ sin κ    m23 = sin ω cos κ + cos ω sin φ sin κ
    m31 =  sin φ          m32 = −sin ω cos φ                       m33 = cos ω cos φ

M rotates ground-parallel axes into the model (or camera) axes: a ground
vector ``d`` has model components ``M d``. Angles in radians.
"""

from __future__ import annotations

import numpy as np


def rotation_matrix(omega, phi, kappa) -> np.ndarray:
    """M(ω, φ, κ) of Eq. (4.1).

    Parameters
    ----------
    omega, phi, kappa : float or ndarray of shape (n,)
        Radians.

    Returns
    -------
    ndarray, shape (3, 3) or (n, 3, 3)
    """
    return rotation_matrix_and_phi_derivative(omega, phi, kappa)[0]


def rotation_matrix_and_phi_derivative(omega, phi, kappa) -> tuple[np.ndarray, np.ndarray]:
    """M and ∂M/∂φ, element by element from Eq. (4.1), shapes (..., 3, 3).

    ∂M/∂ω and ∂M/∂κ are M with columns or rows permuted (see
    :func:`rotation_matrix_derivatives`); the collinearity hot path, per
    observation, forms their products with M directly.
    """
    omega, phi, kappa = np.broadcast_arrays(*np.asarray([omega, phi, kappa], dtype=float))
    co, so = np.cos(omega), np.sin(omega)
    cp, sp = np.cos(phi), np.sin(phi)
    ck, sk = np.cos(kappa), np.sin(kappa)
    M = np.empty(omega.shape + (3, 3))
    dMp = np.empty(omega.shape + (3, 3))
    spck, spsk = sp * ck, sp * sk
    M[..., 0, 0] = cp * ck
    M[..., 0, 1] = co * sk + so * spck
    M[..., 0, 2] = so * sk - co * spck
    M[..., 1, 0] = -cp * sk
    M[..., 1, 1] = co * ck - so * spsk
    M[..., 1, 2] = so * ck + co * spsk
    M[..., 2, 0] = sp
    M[..., 2, 1] = -so * cp
    M[..., 2, 2] = co * cp
    cpck, cpsk = cp * ck, cp * sk
    dMp[..., 0, 0] = -spck
    dMp[..., 0, 1] = so * cpck
    dMp[..., 0, 2] = -co * cpck
    dMp[..., 1, 0] = spsk
    dMp[..., 1, 1] = -so * cpsk
    dMp[..., 1, 2] = co * cpsk
    dMp[..., 2, 0] = cp
    dMp[..., 2, 1] = so * sp
    dMp[..., 2, 2] = -co * sp
    return M, dMp


def rotation_matrix_derivatives(omega, phi, kappa) -> tuple[np.ndarray, np.ndarray]:
    """M and its partial derivatives.

    Returns
    -------
    M : ndarray, shape (..., 3, 3)
    dM : ndarray, shape (..., 3, 3, 3)
        ``dM[..., a, :, :] = ∂M/∂(ω, φ, κ)[a]``.
    """
    M, dMp = rotation_matrix_and_phi_derivative(omega, phi, kappa)
    dM = np.empty(M.shape[:-2] + (3, 3, 3))
    # ∂/∂ω: columns (0, −m_·3, m_·2); ∂/∂κ: rows (m_2·, −m_1·, 0).
    dM[..., 0, :, 0] = 0.0
    dM[..., 0, :, 1] = -M[..., :, 2]
    dM[..., 0, :, 2] = M[..., :, 1]
    dM[..., 1, :, :] = dMp
    dM[..., 2, 0, :] = M[..., 1, :]
    dM[..., 2, 1, :] = -M[..., 0, :]
    dM[..., 2, 2, :] = 0.0
    return M, dM


def angles_from_matrix(M: np.ndarray) -> np.ndarray:
    """(ω, φ, κ) in radians of a rotation matrix of the form of Eq. (4.1).

    φ is returned in [−π/2, π/2], ω and κ in (−π, π]. At φ = ±90° (gimbal
    lock) only ω ± κ is defined; κ is then set to 0.

    Parameters
    ----------
    M : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    M = np.asarray(M, dtype=float)
    phi = np.arcsin(np.clip(M[..., 2, 0], -1.0, 1.0))
    cphi = np.hypot(M[..., 0, 0], M[..., 1, 0])
    lock = cphi < 1e-12
    omega = np.where(lock, np.arctan2(M[..., 1, 2], M[..., 1, 1]), np.arctan2(-M[..., 2, 1], M[..., 2, 2]))
    kappa = np.where(lock, 0.0, np.arctan2(-M[..., 1, 0], M[..., 0, 0]))
    return np.stack([omega, phi, kappa], axis=-1)
