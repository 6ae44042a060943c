"""Observation types, one module each: a vectorised model (prediction and
analytic Jacobian blocks) and a constructor of the observation group.

Photogrammetric: :mod:`.image` (collinearity, Eq. 2.21), :mod:`.station`
(exposure-station positions), :mod:`.attitude` (camera attitudes),
:mod:`.camera_range` (laser altimeter).

Geodetic (ground points X east, Y north, Z up; SI units; angles clockwise from
grid north): :mod:`.distance` (horizontal), :mod:`.slope_distance`,
:mod:`.azimuth`, :mod:`.horizontal_angle`, :mod:`.direction` (sets with an
orientation unknown), :mod:`.height_difference` (levelling),
:mod:`.vertical_angle` (vertical and zenith angles), :mod:`.position_angle`
(spatial angles between two 3-D sights), :mod:`.gnss_baseline` (coordinate
differences, GNSS baselines with their 3×3 covariance),
:mod:`.observed_coordinate` (coordinates observed directly: a weighted datum).
Angular models return the prediction within π of the observed value, so
residuals are wrapped to (−π, π].

Combinators: :mod:`.stacked` (scalar groups observed jointly, with a full
covariance: correlated observations) and :mod:`.calibration` (scale and
additive constant of distance-like observations as extra unknowns).
"""

from .attitude import attitude_group
from .azimuth import azimuth, azimuth_group, azimuth_model
from .calibration import calibrated_group
from .camera_range import range_group, range_model
from .direction import approximate_orientations, direction, direction_group, direction_model
from .distance import horizontal_distance, horizontal_distance_group, horizontal_distance_model
from .gnss_baseline import baseline, baseline_group, coordinate_difference, coordinate_difference_group
from .height_difference import height_difference, height_difference_group, levelling_sigma
from .horizontal_angle import horizontal_angle, horizontal_angle_group, horizontal_angle_model
from .image import image_group, image_model
from .observed_coordinate import coordinate, coordinate_group
from .position_angle import position_angle, position_angle_group
from .slope_distance import slope_distance, slope_distance_group, slope_distance_model
from .stacked import stack_groups
from .station import station_position_group
from .vertical_angle import vertical_angle, vertical_angle_group, vertical_angle_model

__all__ = ["approximate_orientations", "attitude_group", "azimuth", "azimuth_group", "azimuth_model",
           "baseline", "baseline_group", "calibrated_group", "coordinate", "coordinate_difference",
           "coordinate_difference_group", "coordinate_group", "position_angle", "position_angle_group",
           "stack_groups", "direction", "direction_group", "direction_model", "height_difference",
           "height_difference_group", "horizontal_angle", "horizontal_angle_group",
           "horizontal_angle_model", "horizontal_distance", "horizontal_distance_group", "horizontal_distance_model",
           "image_group", "image_model", "levelling_sigma", "range_group", "range_model",
           "slope_distance", "slope_distance_group", "slope_distance_model",
           "station_position_group", "vertical_angle", "vertical_angle_group", "vertical_angle_model"]
