"""Levelled height differences ``ΔH = H_to − H_from``.

The height is one component of the point blocks: the last by default (``H`` of
a 1-component height set, ``Z`` of an X, Y, Z set). Linear, so the Jacobian is
constant: −1 for the from point, +1 for the to point.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup
from ._planar import index, labels, variances


def height_difference(a: np.ndarray, b: np.ndarray, component: int = -1) -> tuple[np.ndarray, list[np.ndarray]]:
    """``b[:, component] − a[:, component]``, vectorised.

    Parameters
    ----------
    a, b : ndarray, shape (n, k_a), (n, k_b)
        From and to points [m].
    component : int
        Which component is the height (default the last).

    Returns
    -------
    pred : ndarray, shape (n, 1) [m]
    jacobians : [ndarray (n, 1, k_a), ndarray (n, 1, k_b)]
        −1 resp. +1 at the height component, 0 elsewhere.
    """
    n = a.shape[0]
    Ja = np.zeros((n, 1, a.shape[1]))
    Jb = np.zeros((n, 1, b.shape[1]))
    Ja[:, 0, component] = -1.0
    Jb[:, 0, component] = 1.0
    return (b[:, component] - a[:, component])[:, None], [Ja, Jb]


def height_difference_model(component: int = -1):
    """The group model ``(a, b) -> height_difference(a, b, component)``."""
    def model(a: np.ndarray, b: np.ndarray):
        return height_difference(a, b, component)
    return model


def levelling_sigma(sigma_km: float | np.ndarray, length: float | np.ndarray) -> np.ndarray:
    """σ of a levelled line from the σ of 1 km of levelling: ``σ_km·√(L [km])``.

    Parameters
    ----------
    sigma_km : float or ndarray [m]
    length : float or ndarray, line length [m]
    """
    return np.asarray(sigma_km, dtype=float) * np.sqrt(np.asarray(length, dtype=float) / 1000.0)


def height_difference_group(frm: Sequence[int], to: Sequence[int], observed: np.ndarray,
                            sigma: float | np.ndarray, *, component: int = -1, points: str = "points",
                            name: str = "height differences",
                            ids: Sequence[str] | None = None) -> ObservationGroup:
    """Observed height differences ``H_to − H_from`` as an observation group.

    Parameters
    ----------
    frm, to : int arrays, shape (n,)
    observed : ndarray, shape (n,) [m]
    sigma : float or ndarray, shape (n,) [m]
        σ of each difference (see :func:`levelling_sigma` for σ per km).
    component : int
        Height component of the point blocks (default the last).
    points, name, ids : as for the other groups.
    """
    observed = np.asarray(observed, dtype=float).reshape(-1)
    n = observed.size
    a, b = index(frm, n, name), index(to, n, name)
    return ObservationGroup(name, observed[:, None], variances(sigma, n, name),
                            [(points, a), (points, b)], height_difference_model(component),
                            labels(ids, a, b), ("dH",))
