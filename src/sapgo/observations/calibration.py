"""Scale and additive constant of distance-like observations (EDM calibration).

An instrument with a scale error ``m`` and an additive (zero-point) constant
``c`` reads ``ℓ`` where the geometry gives ``f(x)``; the corrected reading
equals the geometry:

    m·ℓ + c·s = f(x),   i.e.   ℓ = (f(x) − c·s) / m,

with ``s = sign(ℓ)`` (+1 for distances; for signed quantities such as the
positions along a calibration line written as height differences, the
constant lengthens the measured magnitude). ``m`` and ``c`` are unknowns of an
*extra* parameter set (one component per block); either may be absent (then
``m = 1`` or ``c = 0``). Written as ``ℓ = m'·f + c'·s`` instead, the same
adjustment has ``m' = 1/m``, ``c' = −c/m``: the coordinates and their
covariance do not depend on the choice.

Derivatives of the prediction ``p = (f − c s)/m``: ``∂p/∂x = (∂f/∂x)/m``,
``∂p/∂m = −p/m``, ``∂p/∂c = −s/m``.
"""

from __future__ import annotations

import numpy as np

from ..lsq import ObservationGroup


def calibrated_group(group: ObservationGroup, *, scale: tuple[str, int] | None = None,
                     constant: tuple[str, int] | None = None, sign: float | np.ndarray = 1.0,
                     name: str | None = None) -> ObservationGroup:
    """The observations of a scalar group, read by an instrument with a scale
    and an additive constant.

    Parameters
    ----------
    group : ObservationGroup
        Scalar observations (one component per member) whose model is the
        geometric value ``f(x)``.
    scale, constant : (str, int), optional
        ``(set name, block)`` of the scale ``m`` (dimensionless) and of the
        additive constant ``c`` [units of the observations]; blocks of one
        component. None: not estimated (``m = 1``, ``c = 0``).
    sign : float or ndarray, shape (n,)
        ``s`` of the model (default +1).
    name : str, optional
        Name of the new group (default that of ``group``).
    """
    n, k = group.observed.shape
    if k != 1:
        raise ValueError(f"{group.name}: only scalar observations can be calibrated, got {k} components")
    if scale is None and constant is None:
        return group
    s = np.broadcast_to(np.asarray(sign, dtype=float), (n,)).copy()[:, None]
    base = len(group.uses)
    extra = [e for e in (scale, constant) if e is not None]
    uses = list(group.uses) + [(set_name, np.full(n, block, dtype=np.intp)) for set_name, block in extra]
    f_model = group.model
    has_m, has_c = scale is not None, constant is not None

    def model(*gathered: np.ndarray):
        f, jf = f_model(*gathered[:base])
        f = np.asarray(f, dtype=float).reshape(n, 1)
        e = list(gathered[base:])
        m = e.pop(0)[:, :1] if has_m else np.ones((n, 1))
        c = e.pop(0)[:, :1] if has_c else np.zeros((n, 1))
        pred = (f - c * s) / m
        jacs = [np.asarray(J, dtype=float) / m[:, :, None] for J in jf]
        if has_m:
            jacs.append((-pred / m)[:, :, None])
        if has_c:
            jacs.append((-s / m)[:, :, None])
        return pred, jacs

    return ObservationGroup(name or group.name, group.observed, group.covariance, uses, model,
                            list(group.ids), group.components)
