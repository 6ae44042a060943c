"""Statistics of adjustment results, for every command.

* coverage of true errors by σ and the σ0 (variance-factor) test —
  :func:`coverage`, :func:`variance_factor_test`;
* variance-component estimation per observation group (Helmert, Förstner) —
  :mod:`sapgo.statistics._vce`;
* reliability (redundancy numbers, minimal detectable bias, internal and
  external reliability after Baarda) and iterative data snooping;
* confidence and relative error ellipses and ellipsoids at a stated
  probability.
"""

from ._coverage import (Coverage, SimulatedCases, VarianceFactorTest, column_rms, coverage, nan_rms,
                        variance_factor_test)
# Outlier tests live with the engine (they need its covariance providers).
from ..lsq._outliers import OutlierTest, normal_test_value, outlier_test, tau_test_value

__all__ = ["OutlierTest", "normal_test_value", "outlier_test", "tau_test_value", "Coverage", "SimulatedCases", "VarianceFactorTest", "column_rms", "coverage", "nan_rms",
           "variance_factor_test"]
