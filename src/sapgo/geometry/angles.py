"""Angle units: radians inside, arc-seconds and degrees-minutes-seconds at the edges."""

from __future__ import annotations

import numpy as np

ARCSEC = np.pi / (180.0 * 3600.0)


def rad_to_arcsec(a):
    """Radians to arc-seconds."""
    return np.asarray(a) / ARCSEC


def arcsec_to_rad(a):
    """Arc-seconds to radians."""
    return np.asarray(a) * ARCSEC


def format_dms(angle_rad: float, decimals: int = 0, sign: bool = True, degrees: bool = False) -> str:
    """Format an angle as degrees, minutes and seconds: ``-12°03'04.5"``.

    Rounding is done on the seconds, and carried into minutes and degrees.
    Unless ``degrees`` is true, magnitudes below one degree drop the degrees
    (``3'53"``) as the seeds' Table 13 prints standard errors.
    """
    total = round(abs(float(angle_rad)) / ARCSEC, decimals)
    d, rem = divmod(total, 3600.0)
    m, s = divmod(rem, 60.0)
    s = round(s, decimals)
    if s >= 60.0:
        s -= 60.0
        m += 1
    if m >= 60:
        m -= 60
        d += 1
    sec = f"{s:0{3 + decimals if decimals else 2}.{decimals}f}"
    text = (f"{int(d)}°{int(m):02d}'" if d or degrees else f"{int(m)}'") + f'{sec}"'
    return ("-" if sign and angle_rad < 0 and total > 0 else "") + text
