"""Generic weighted nonlinear least squares with propagation of variance.

Knows nothing of cameras or files: a :class:`Problem` holds parameter sets and
observation groups; :func:`solve` adjusts it and returns a
:class:`LeastSquaresResult` with the iteration history, σ0, σ0²N⁻¹ under both
scalings and Wong's validity test; :func:`verdict` the ladder of checks that
says whether those σ may be trusted; :func:`outlier_test` gives redundancy
numbers, standardized residuals and data snooping for every observation.
"""

from ._conditions import Condition
from ._derivatives import check_group_jacobian, complex_step_jacobian, numerical_jacobian
from ._problem import Model, ObservationGroup, ParameterSet, Problem, whitener
from ._outliers import OutlierTest, outlier_test
from ._solver import SCALES, STOP_RULES, Iteration, LeastSquaresResult, Scale, Stop, solve
from ._verdict import CONDITION_LIMIT, Reason, Verdict, verdict

__all__ = [
    "Condition", "Iteration", "LeastSquaresResult", "Model", "ObservationGroup", "OutlierTest", "ParameterSet", "Problem",
    "CONDITION_LIMIT", "Reason", "SCALES", "STOP_RULES", "Scale", "Stop", "Verdict", "check_group_jacobian", "complex_step_jacobian", "numerical_jacobian",
    "outlier_test", "solve", "verdict", "whitener",
]
