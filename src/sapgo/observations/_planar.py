"""Shared pieces of the geodetic surface observations: angle wrapping, the
grid azimuth with its Jacobian, and σ arguments turned into covariances.

Ground points are blocks of a parameter set with components X (east), Y
(north) and, for 3-D sets, Z (up); horizontal quantities read the first two
components only, so a set may hold 2 or 3 (or more) components per point.

A member observed between two points of the same set lists that set once per
point in ``uses`` (the engine adds the Jacobian blocks, also where both are the
same block); such a set cannot be the eliminated (Schur) set of a problem.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_pi(x: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−π, π]: ``π − ((π − x) mod 2π)``."""
    return np.pi - np.mod(np.pi - np.asarray(x, dtype=float), TWO_PI)


def wrap_2pi(x: np.ndarray) -> np.ndarray:
    """Angles wrapped to [0, 2π)."""
    w = np.mod(np.asarray(x, dtype=float), TWO_PI)
    return np.where(w >= TWO_PI, 0.0, w)  # mod can round up to 2π for tiny negatives


def near(pred: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The representative of ``pred`` (mod 2π) within π of ``observed``.

    A group model returns this, so that the engine's residual
    ``pred − observed`` is the wrapped difference, in (−π, π].
    """
    return observed + wrap_pi(pred - observed)


def horizontal_azimuth(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid azimuth from a to b and its derivatives.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 2
        Points; components 0 and 1 are X (east) and Y (north) [m].

    Returns
    -------
    az : ndarray, shape (n,)
        ``atan2(ΔX, ΔY)`` clockwise from +Y (north), in [0, 2π) [rad].
    J_a, J_b : ndarray, shape (n, k_a), (n, k_b)
        ``∂az/∂a`` and ``∂az/∂b`` [rad/m]; zero beyond the first two components.
        ``∂az/∂X_b = ΔY/s²``, ``∂az/∂Y_b = −ΔX/s²``, ``J_a = −J_b`` (s the
        horizontal distance; infinite when the two points coincide in plan).
    """
    dx = b[:, 0] - a[:, 0]
    dy = b[:, 1] - a[:, 1]
    s2 = dx * dx + dy * dy
    az = wrap_2pi(np.arctan2(dx, dy))
    with np.errstate(divide="ignore", invalid="ignore"):
        gx, gy = dy / s2, -dx / s2
    return az, _pad(np.stack([-gx, -gy], axis=1), a.shape[1]), _pad(np.stack([gx, gy], axis=1), b.shape[1])


def _pad(J: np.ndarray, k: int) -> np.ndarray:
    """Derivatives (n, j) with respect to the first j components, zero-padded to (n, k)."""
    n, j = J.shape
    if k < j:
        raise ValueError(f"point blocks need at least {j} components, got {k}")
    if k == j:
        return J
    out = np.zeros((n, k))
    out[:, :j] = J
    return out


def variances(sigma: float | np.ndarray, n: int, what: str) -> np.ndarray:
    """σ (scalar or (n,)) as covariances of shape (n, 1, 1)."""
    sig = np.asarray(sigma, dtype=float)
    try:
        sig = np.broadcast_to(sig.reshape(-1) if sig.ndim else sig, (n,))
    except ValueError:
        raise ValueError(f"{what}: {sig.size} standard deviations for {n} observations") from None
    return (sig ** 2)[:, None, None]


def index(values: Sequence[int] | np.ndarray, n: int | None, what: str) -> np.ndarray:
    """Block indices as an int array of shape (n,)."""
    idx = np.asarray(values, dtype=np.intp).reshape(-1)
    if n is not None and idx.size != n:
        raise ValueError(f"{what}: {idx.size} indices for {n} observations")
    return idx


def labels(ids: Sequence[str] | None, *parts: np.ndarray, sep: str = "→") -> list[str]:
    """Member labels: the given ids, or the block indices joined by ``sep``."""
    if ids is not None:
        return [str(i) for i in ids]
    return [sep.join(str(int(p[i])) for p in parts) for i in range(parts[0].size)]
