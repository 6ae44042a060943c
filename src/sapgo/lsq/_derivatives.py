"""Derivatives for models written without an analytic Jacobian, and checks of
analytic ones."""

from __future__ import annotations

from typing import Callable

import numpy as np


def complex_step_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                          h: float = 1e-30) -> np.ndarray:
    """Jacobian of a real-analytic vector function by the complex step.

    ``∂f/∂x_k = Im f(x + i h e_k) / h`` has no subtractive cancellation, so it
    is exact to rounding; ``f`` must accept complex input (NumPy ufuncs do).

    Parameters
    ----------
    f : callable, ndarray (k,) -> ndarray (m,)
    x : ndarray, shape (k,)

    Returns
    -------
    ndarray, shape (m, k)
    """
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        xc = x.astype(complex)
        xc[k] += 1j * h
        cols.append(np.imag(np.asarray(f(xc))) / h)
    return np.stack(cols, axis=-1)


def numerical_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                       rel_step: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian, shape (m, k), with steps ``rel_step·max(|x_k|, 1)``."""
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        h = rel_step * max(abs(x[k]), 1.0)
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        cols.append((np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * h))
    return np.stack(cols, axis=-1)


def check_group_jacobian(model: Callable, *blocks: np.ndarray, rel_step: float = 1e-6) -> float:
    """Largest relative difference between a group model's analytic Jacobian
    blocks and central differences, over all members and blocks.

    Parameters
    ----------
    model : the group's model (see :data:`sapgo.lsq.Model`)
    *blocks : ndarray, shape (n, k_s) each
        Gathered parameter values at which to compare.
    """
    pred, jacs = model(*blocks)
    pred = np.asarray(pred)
    n = pred.shape[0]
    worst = 0.0
    for s, (B, Ja) in enumerate(zip(blocks, jacs)):
        Ja = np.broadcast_to(np.asarray(Ja), pred.shape + (B.shape[1],))
        for k in range(B.shape[1]):
            h = rel_step * np.maximum(np.abs(B[:, k]), 1.0)
            Bp, Bm = B.copy(), B.copy()
            Bp[:, k] += h
            Bm[:, k] -= h
            args_p = list(blocks); args_p[s] = Bp
            args_m = list(blocks); args_m[s] = Bm
            fd = (np.asarray(model(*args_p)[0]) - np.asarray(model(*args_m)[0])) / (2 * h.reshape(n, *([1] * (pred.ndim - 1))))
            scale = np.maximum(np.abs(fd).max(), np.abs(Ja[..., k]).max())
            if scale > 0:
                worst = max(worst, float(np.abs(fd - Ja[..., k]).max() / scale))
    return worst
