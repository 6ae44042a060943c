"""Vertical angles (elevation above the horizon) and zenith angles.

With ``Δ = (to + (0, 0, h_t)) − (from + (0, 0, h_i))`` (instrument height
``h_i`` above the station mark, target height ``h_t`` above the target mark;
both 0 by default), ``s = √(ΔX² + ΔY²)`` and ``ρ = |Δ|``:

* vertical angle ``e = atan2(ΔZ, s)`` in [−π/2, π/2], positive upwards — what
  Wolf (1979) and the Krumm ``[VerticalAngles]`` sections observe;
* zenith angle ``z = atan2(s, ΔZ) = π/2 − e`` in [0, π], from the zenith —
  Krumm ``[ZenithAngles]``.

Neither crosses the ±π cut, so no wrapping is needed. A plane (non-geodetic)
Z up is assumed: no earth curvature or refraction. Point blocks need at least
three components X (east), Y (north), Z (up) [m].
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import _pad, index, labels, variances
from .slope_distance import _delta


def vertical_angle(a: np.ndarray, b: np.ndarray, from_dh: float | np.ndarray = 0.0,
                   to_dh: float | np.ndarray = 0.0, zenith: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """Vertical (or zenith) angle from a to b, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b), k ≥ 3
        Station and target points (X, Y, Z) [m].
    from_dh, to_dh : float or ndarray, shape (n,)
        Instrument and target heights [m].
    zenith : bool
        Return the zenith angle ``π/2 − e`` instead of the elevation ``e``.

    Returns
    -------
    pred : ndarray, shape (n, 1) [rad]
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        ``∂e/∂b = (−ΔZ ΔX/(s ρ²), −ΔZ ΔY/(s ρ²), s/ρ²)``, ``∂e/∂a = −∂e/∂b``;
        the zenith angle's are the negatives. Undefined for a vertical sight.
    """
    d = _delta(a, b, from_dh, to_dh)
    s = np.hypot(d[:, 0], d[:, 1])
    rho2 = s * s + d[:, 2] ** 2
    e = np.arctan2(d[:, 2], s)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = -d[:, 2] / (s * rho2)
        g = np.stack([f * d[:, 0], f * d[:, 1], s / rho2], axis=1)
    if zenith:
        e, g = 0.5 * np.pi - e, -g
    return e[:, None], [_pad(-g, a.shape[1])[:, None, :], _pad(g, b.shape[1])[:, None, :]]


def vertical_angle_model(from_dh: float | np.ndarray = 0.0, to_dh: float | np.ndarray = 0.0,
                         zenith: bool = False):
    """The group model ``(a, b) -> vertical_angle(a, b, from_dh, to_dh, zenith)``."""
    def model(a: np.ndarray, b: np.ndarray):
        return vertical_angle(a, b, from_dh, to_dh, zenith)
    return model


def vertical_angle_group(frm: Sequence[int], to: Sequence[int], observed: np.ndarray,
                         sigma: float | np.ndarray, *, zenith: bool = False,
                         from_dh: float | np.ndarray = 0.0, to_dh: float | np.ndarray = 0.0,
                         points: str = "points", name: str | None = None,
                         ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed vertical angles (``zenith=False``) or zenith angles as a group.

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
        Station and target blocks of the point set.
    observed : ndarray, shape (n,) [rad]
    sigma : float or ndarray, shape (n,) [rad]
    zenith : bool
    from_dh, to_dh : float or ndarray, shape (n,) [m]
    points : str
    name : str, optional
        Default ``"vertical angles"`` or ``"zenith angles"``.
    ids : list of str, optional
    """
    name = name or ("zenith angles" if zenith else "vertical angles")
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    a, b = index(frm, n, name), index(to, n, name)
    fdh = np.broadcast_to(np.asarray(from_dh, dtype=float), (n,)).copy()
    tdh = np.broadcast_to(np.asarray(to_dh, dtype=float), (n,)).copy()
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, a), (points, b)], vertical_angle_model(fdh, tdh, zenith),
                            labels(ids, a, b), ("zenith" if zenith else "elevation",))
