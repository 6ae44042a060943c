"""Closed-form similarity transformation between two point sets."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def similarity_from_points(ground: np.ndarray, model: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``model ≈ λ M (ground − T)`` in closed form.

    Umeyama's SVD solution (unweighted), valid for any rotation size; used as
    the initial approximation of THREED.

    Parameters
    ----------
    ground, model : ndarray, shape (n, 3), n ≥ 3

    Returns
    -------
    scale : float
        λ.
    M : ndarray, shape (3, 3)
        Proper rotation (det +1).
    T : ndarray, shape (3,)
        Ground coordinates of the model origin.

    Raises
    ------
    InputError
        If fewer than three points are given, or they are (nearly) collinear.
    """
    X = np.asarray(ground, dtype=float)
    x = np.asarray(model, dtype=float)
    if X.shape[0] < 3:
        raise InputError(f"at least three common points are needed, got {X.shape[0]}")
    cX, cx = X.mean(axis=0), x.mean(axis=0)
    dX, dx = X - cX, x - cx
    for pts, what in ((dX, "ground"), (dx, "model")):
        sv = np.linalg.svd(pts, compute_uv=False)
        if sv[0] == 0 or sv[1] < 1e-6 * sv[0]:
            raise InputError(f"the common points are collinear in the {what} system; "
                             "a 3D transformation needs three points not on one line")
    U, S, Vt = np.linalg.svd(dx.T @ dX)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    D = np.diag([1.0, 1.0, d])
    M = U @ D @ Vt
    scale = float(np.trace(np.diag(S) @ D) / np.sum(dX ** 2))
    t = cx - scale * M @ cX
    T = -M.T @ t / scale
    return scale, M, T
