"""Statistics of adjustment results, for every command.

* coverage of true errors by σ and the σ0 (variance-factor) test —
  :func:`coverage`, :func:`variance_factor_test`;
* outlier tests (redundancy numbers, Baarda's w, Pope's τ) —
  :func:`outlier_test`;
* variance-component estimation per observation group (Helmert, Förstner) —
  :func:`variance_components`;
* reliability (redundancy numbers, minimal detectable bias, internal and
  external reliability after Baarda) — :func:`reliability`; iterative data
  snooping — :func:`data_snooping`;
* standard and confidence error ellipses and ellipsoids at a stated
  probability, absolute and relative — :func:`point_ellipses`,
  :func:`relative_ellipses`, :func:`confidence_ellipses`,
  :func:`error_ellipsoids`.
"""

from ._coverage import (Coverage, SimulatedCases, VarianceFactorTest, column_rms, coverage, nan_rms,
                        variance_factor_test)
from ._ellipses import (Ellipses, Ellipsoids, confidence_ellipses, confidence_factor, connected_pairs,
                        error_ellipses, error_ellipsoids, joint_covariances, point_ellipses, relative_covariances,
                        relative_ellipses)
from ._reliability import EXTERNAL_LIMIT, Reliability, noncentrality, reliability
from ._snooping import Snooping, SnoopingStep, data_snooping
from ._vce import VCE_METHODS, VarianceComponent, VarianceComponents, variance_components

# Outlier tests live with the engine (they need its covariance providers).
from ..lsq._outliers import OutlierTest, normal_test_value, outlier_test, tau_test_value

__all__ = ["EXTERNAL_LIMIT", "Coverage", "Ellipses", "Ellipsoids", "OutlierTest", "Reliability", "SimulatedCases", "Snooping",
           "SnoopingStep", "VCE_METHODS", "VarianceComponent", "VarianceComponents", "VarianceFactorTest",
           "column_rms", "confidence_ellipses", "confidence_factor", "connected_pairs", "coverage",
           "data_snooping", "error_ellipses", "error_ellipsoids", "joint_covariances", "nan_rms",
           "noncentrality", "normal_test_value", "outlier_test", "point_ellipses", "relative_covariances",
           "relative_ellipses", "reliability", "tau_test_value", "variance_components", "variance_factor_test"]
