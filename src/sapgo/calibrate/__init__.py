"""Camera calibration from directional angles (Wong 1975, "Camera calibration").

:func:`calibrate` adjusts the interior orientation (x_p, y_p, f, optionally
Brown's radial distortion k1, k2) and the camera's orientation in the
goniometer's frame (ω, φ, κ) from the horizontal and vertical angles of the
rays through the reseau points and the measured reseau coordinates;
:func:`simulate_calibration` predicts and checks its accuracy (the seeds'
RBV camera by default). The observation model and its frames are in
:mod:`sapgo.calibrate._model`.

Example
-------
>>> import numpy as np
>>> from sapgo.calibrate import calibrate, directional_angles, reseau_grid
>>> xy = reseau_grid()                                   # 9 × 9 over the RBV format [m]
>>> n = len(xy)
>>> ang, _ = directional_angles(np.tile([0.0, 0.0, 0.126], (n, 1)), np.zeros((n, 3)), xy)
>>> r = calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=np.radians(2 / 3600))
>>> round(r.value("f") * 1e3, 6)
126.0
"""

from ..threed import ParameterSpec
from ._calibrate import CalibrationGeometryError, CalibrationResult, approximate, calibrate, readable_label
from ._model import (DISTORTION, INTERIOR, ORIENTATION, angle_model, angles_of, directional_angles,
                     ideal_coordinates, interior_components, unit_vector)
from ._simulate import (RBV_FIELD_OF_VIEW, RBV_FOCAL_LENGTH, RBV_GRID, RBV_RESEAU_SIGMA, WONG1975_ANGLE_SIGMA,
                        CalibrationSimulation, format_side, reseau_grid, simulate_calibration)

__all__ = ["CalibrationGeometryError", "CalibrationResult", "CalibrationSimulation", "DISTORTION", "INTERIOR",
           "ORIENTATION", "ParameterSpec", "RBV_FIELD_OF_VIEW", "RBV_FOCAL_LENGTH", "RBV_GRID", "RBV_RESEAU_SIGMA",
           "WONG1975_ANGLE_SIGMA", "angle_model", "angles_of", "approximate", "calibrate", "directional_angles",
           "format_side", "ideal_coordinates", "interior_components", "readable_label", "reseau_grid",
           "simulate_calibration", "unit_vector"]
