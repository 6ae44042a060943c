"""Rotations, angle units and similarity transformations."""

from .angles import arcsec_to_rad, format_dms, rad_to_arcsec
from .rotation import angles_from_matrix, rotation_matrix, rotation_matrix_derivatives
from .similarity import similarity_from_points

__all__ = ["angles_from_matrix", "arcsec_to_rad", "format_dms", "rad_to_arcsec",
           "rotation_matrix", "rotation_matrix_derivatives", "similarity_from_points"]
