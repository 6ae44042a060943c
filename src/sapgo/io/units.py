"""Declared units, converted to SI (metres, radians) at the edges."""

from __future__ import annotations

import math

from ..errors import InputError

LENGTH = {"m": 1.0, "km": 1e3, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "ft": 0.3048}
ANGLE = {"rad": 1.0, "deg": math.pi / 180, "arcmin": math.pi / 180 / 60,
         "arcsec": math.pi / 180 / 3600, "gon": math.pi / 200, "mgon": math.pi / 200e3}


def length_factor(unit: str, *, where: str = "units") -> float:
    """Metres per ``unit``."""
    try:
        return LENGTH[unit]
    except (KeyError, TypeError):
        raise InputError(f"unknown length unit {str(unit)[:40]!r}; expected one of {sorted(LENGTH)}", field=where) from None


def angle_factor(unit: str, *, where: str = "units") -> float:
    """Radians per ``unit``."""
    try:
        return ANGLE[unit]
    except (KeyError, TypeError):
        raise InputError(f"unknown angle unit {str(unit)[:40]!r}; expected one of {sorted(ANGLE)}", field=where) from None


class DeclaredUnits:
    """Mixin for project objects with a ``units`` dict: SI factors of the
    declared units (``model``, ``ground``, ``image``, ``image_sigma``
    lengths; ``angles``, ``angle_sigma``), for the keys a project declares."""

    units: dict[str, str]

    @property
    def model_factor(self) -> float:
        """Metres per model unit."""
        return length_factor(self.units["model"])

    @property
    def ground_factor(self) -> float:
        """Metres per ground unit."""
        return length_factor(self.units["ground"])

    @property
    def image_factor(self) -> float:
        """Metres per image-coordinate unit."""
        return length_factor(self.units["image"])

    @property
    def image_sigma_factor(self) -> float:
        """Metres per unit of image-coordinate σ."""
        return length_factor(self.units["image_sigma"])

    @property
    def angle_factor(self) -> float:
        """Radians per angle unit."""
        return angle_factor(self.units["angles"])

    @property
    def angle_sigma_factor(self) -> float:
        """Radians per unit of angle σ."""
        return angle_factor(self.units["angle_sigma"])
