"""DTAGEN and the tracking model: simulated strips and blocks with known truth
(Wong 1974, §3.2–3.4; Wong 1975, "Lunar phototriangulation").

:func:`true_block` turns a :class:`FlightConfiguration` (e.g.
:func:`apollo15_strip`) into true exterior orientations, ground points and
error-free image coordinates; :func:`generate` perturbs one case of it by
:class:`ObservationErrors` — image coordinates, orbit tracking
(:class:`TrackingModel`, Table 1 of the 1974 report), laser-altimeter ranges,
stellar-camera attitudes, ground control — into a
:class:`sapgo.bundle.BlockInput`, with the truth kept in the returned
:class:`SimulatedBlock`. All randomness of a case comes from the
``numpy.random.Generator`` passed in, e.g. ``np.random.default_rng([seed, case])``.

Example
-------
>>> import numpy as np
>>> from sapgo.bundle import adjust
>>> from sapgo.simulate import ObservationErrors, apollo15_strip, generate
>>> case = generate(apollo15_strip(), ObservationErrors.wong1974(0.5), np.random.default_rng([1, 0]))
>>> result = adjust(case.block, scale="a priori")
>>> eo_err, pt_err = case.true_errors(result)
"""

from ._dtagen import (ALTIMETER_SIGMA, IMAGE_SIGMA, LUNAR_RADIUS, STELLAR_CAMERA_SIGMA, STREAMS, Approximations,
                      FlightConfiguration, ObservationErrors, SimulatedBlock, TrueBlock, apollo15_strip, generate,
                      true_block)
from ._experiments import (COMBINATIONS, SIGMA_V, ControlEffectiveness, apollo15_study, cantilever_study,
                           control_effectiveness)
from ._study import (AXES, SIGMA0_CONFIDENCE, STOP_RULES, Case, Failure, Finding, Nees, Sigma0Test, Study, StudyResult,
                     Trend, cases_table, points_table, run_case, run_study)
from ._vce_study import MAX_VCE_CASES, VceStudy, apollo15_vce_study
from ._tracking import (CORRELATIONS, ORBITAL_SPEED, TABLE1_INTERVAL, TABLE1_SIGMA_V, TIMING_SIGMA, WONG_1974_TABLE1,
                        TrackingModel, table1)

__all__ = ["MAX_VCE_CASES", "VceStudy", "apollo15_vce_study", "AXES", "COMBINATIONS", "Case", "ControlEffectiveness", "Failure", "Finding", "Nees", "SIGMA0_CONFIDENCE",
           "STOP_RULES", "Sigma0Test", "SIGMA_V", "Study", "StudyResult",
           "Trend", "apollo15_study", "cantilever_study", "cases_table", "control_effectiveness", "points_table", "run_case",
           "run_study",
           "ALTIMETER_SIGMA", "Approximations", "CORRELATIONS", "FlightConfiguration", "IMAGE_SIGMA", "LUNAR_RADIUS",
           "ORBITAL_SPEED", "ObservationErrors", "STELLAR_CAMERA_SIGMA", "STREAMS", "SimulatedBlock", "TABLE1_INTERVAL",
           "TABLE1_SIGMA_V", "TIMING_SIGMA", "TrackingModel", "TrueBlock", "WONG_1974_TABLE1", "apollo15_strip",
           "generate", "table1", "true_block"]
