"""Observation types, one module each: a vectorised model (prediction and
analytic Jacobian blocks) and a constructor of the observation group.

Photogrammetric: :mod:`.image` (collinearity, Eq. 2.21), :mod:`.station`
(exposure-station positions), :mod:`.attitude` (camera attitudes),
:mod:`.camera_range` (laser altimeter).
"""

from .attitude import attitude_group
from .camera_range import range_group, range_model
from .image import image_group, image_model
from .station import station_position_group

__all__ = ["attitude_group", "image_group", "image_model", "range_group", "range_model",
           "station_position_group"]
