"""Statistical checks of adjustment results: coverage of true errors by σ."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Coverage:
    """Fraction of true errors within ``k σ`` against the normal expectation.

    Attributes
    ----------
    k : float
    observed : float
        Fraction of ``|error| ≤ k σ``.
    expected : float
        ``2 Φ(k) − 1`` (0.683, 0.954, 0.997 for k = 1, 2, 3), or from
        Student's t for a posteriori σ.
    low, high : float
        Two-sided binomial (Clopper–Pearson) interval of the observed fraction
        at ``confidence``, from ``count`` samples.
    count : int
    consistent : bool
        Whether ``expected`` lies inside [low, high].
    """

    k: float
    observed: float
    expected: float
    low: float
    high: float
    count: int
    consistent: bool


def coverage(errors: np.ndarray, sigma: np.ndarray, ks=(1.0, 2.0, 3.0),
             confidence: float = 0.99, dof: int | None = None) -> list[Coverage]:
    """Coverage of true errors by their standard errors.

    Parameters
    ----------
    errors, sigma : array_like of equal shape
        True errors and the σ predicted for them; entries with σ = 0 (fixed
        parameters) or non-finite values are ignored.
    ks : sequence of float
    confidence : float
        Of the Clopper–Pearson interval.
    dof : int, optional
        For a posteriori σ (scaled by a σ0 estimated with ``dof`` degrees of
        freedom) error/σ follows Student's t, not the normal law: the
        expected fractions are ``2 T_dof(k) − 1`` (0.66 for k = 1, dof = 11).
    """
    e = np.asarray(errors, dtype=float).ravel()
    s = np.asarray(sigma, dtype=float).ravel()
    ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
    z = np.abs(e[ok] / s[ok])
    n = z.size
    out = []
    alpha = 1.0 - confidence
    for k in ks:
        hits = int(np.sum(z <= k))
        lo = stats.beta.ppf(alpha / 2, hits, n - hits + 1) if hits > 0 else 0.0
        hi = stats.beta.ppf(1 - alpha / 2, hits + 1, n - hits) if hits < n else 1.0
        expected = float(2 * (stats.norm.cdf(k) if dof is None else stats.t.cdf(k, dof)) - 1)
        if n == 0:  # no sample: nothing shown, nothing passed
            out.append(Coverage(float(k), float("nan"), expected, float("nan"), float("nan"), 0, False))
            continue
        out.append(Coverage(float(k), hits / n, expected, float(lo), float(hi), n, bool(lo <= expected <= hi)))
    return out


@dataclass(frozen=True)
class VarianceFactorTest:
    """Two-sided χ² test of the computed σ0 against the predefined one.

    Under the stated covariances, ``r · m0² / σ0²`` follows χ² with r degrees
    of freedom (r the redundancy).

    Attributes
    ----------
    statistic : float
        ``r · m0² / σ0²``.
    dof : int
    p_value : float
        Two-sided.
    low, high : float
        Acceptance interval of ``m0 / σ0`` at level ``alpha``.
    consistent : bool
    verdict : str
        One sentence for a report.
    """

    statistic: float
    dof: int
    p_value: float
    low: float
    high: float
    consistent: bool
    verdict: str

    def as_dict(self) -> dict:
        """The keys of ``sigma0_test`` in the JSON outputs."""
        return {"statistic": self.statistic, "dof": self.dof, "p_value": self.p_value, "ratio_low": self.low,
                "ratio_high": self.high, "consistent": self.consistent, "verdict": self.verdict}


def variance_factor_test(sigma0: float, sigma0_apriori: float, redundancy: int,
                         alpha: float = 0.05) -> VarianceFactorTest | None:
    """χ² test of the variance factor; None when the redundancy is zero."""
    if redundancy <= 0 or not np.isfinite(sigma0):
        return None
    ratio = float(sigma0) / float(sigma0_apriori)
    # NumPy arithmetic: a ratio beyond 1e154 squares to inf (p = 0) instead
    # of raising OverflowError as Python floats do.
    with np.errstate(over="ignore"):
        t = float(np.float64(redundancy) * np.float64(ratio) ** 2)
    cdf = stats.chi2.cdf(t, redundancy)
    p = float(2 * min(cdf, 1 - cdf))
    low = float(np.sqrt(stats.chi2.ppf(alpha / 2, redundancy) / redundancy))
    high = float(np.sqrt(stats.chi2.ppf(1 - alpha / 2, redundancy) / redundancy))
    ok = low <= ratio <= high
    r3 = f"{ratio:.3f}" if ratio < 1e4 else f"{ratio:.3g}"
    if ok:
        verdict = (f"computed σ0 is consistent with the predefined one (m0/σ0 = {r3}, "
                   f"{100 * (1 - alpha):g} % interval [{low:.3f}, {high:.3f}], r = {redundancy})")
    elif ratio < low:
        verdict = (f"computed σ0 is significantly smaller than predefined (m0/σ0 = {r3} < {low:.3f}, "
                   f"r = {redundancy}): the stated σ are too pessimistic, and a posteriori σ rest on that estimate")
    else:
        verdict = (f"computed σ0 is significantly larger than predefined (m0/σ0 = {r3} > {high:.3f}, "
                   f"r = {redundancy}): the stated σ are too optimistic, or there are blunders or a wrong model")
    return VarianceFactorTest(float(t), int(redundancy), p, low, high, bool(ok), verdict)


def column_rms(a: np.ndarray) -> np.ndarray:
    """Root mean square of each column of ``a`` (K, p); NaN where K = 0."""
    return np.sqrt(np.mean(a ** 2, axis=0)) if len(a) else np.full(a.shape[1:], np.nan)


def nan_rms(a: np.ndarray) -> np.ndarray:
    """Root mean square over axis 0 of the finite entries; NaN (silently)
    where a column has none (failed cases, points a case does not hold)."""
    a = np.asarray(a, dtype=float)
    if not len(a):
        return np.full(a.shape[1:], np.nan)
    finite = np.isfinite(a)
    n = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.sqrt(np.sum(np.where(finite, a, 0.0) ** 2, axis=0) / np.where(n > 0, n, np.nan))


class SimulatedCases:
    """Statistics over K simulated cases of p parameters (a mixin).

    The class using it holds ``parameter_names`` (p), ``std``,
    ``std_apriori``, ``true_errors`` (K, p), ``status`` (K) and the
    ``redundancy`` of a case; statistics use the converged cases only.
    """

    parameter_names: Sequence[str]
    std: np.ndarray
    std_apriori: np.ndarray
    true_errors: np.ndarray
    status: list[str]
    redundancy: int

    @property
    def cases(self) -> int:
        return len(self.status)

    @property
    def converged(self) -> np.ndarray:
        """Mask of the cases whose iteration converged, shape (K,)."""
        return np.array([s == "converged" for s in self.status], dtype=bool)

    def _std(self, scale: str) -> np.ndarray:
        return self.std_apriori if scale == "a priori" else self.std

    def expected_rms(self, scale: str = "a priori") -> np.ndarray:
        """Root mean square of the predicted σ over converged cases, shape (p,)."""
        return column_rms(self._std(scale)[self.converged])

    def true_rms(self) -> np.ndarray:
        """Root mean square of the true errors over converged cases, shape (p,)."""
        return column_rms(self.true_errors[self.converged])

    def coverage(self, scale: str = "a posteriori", confidence: float = 0.99) -> dict[str, list[Coverage]]:
        """Per free parameter, the coverage of true errors by σ.

        A posteriori σ are judged against Student's t with the redundancy as
        degrees of freedom, a priori σ against the normal law.
        """
        s = self._std(scale)
        dof = None if scale == "a priori" else self.redundancy
        ok = self.converged
        return {p: coverage(self.true_errors[ok, k], s[ok, k], confidence=confidence, dof=dof)
                for k, p in enumerate(self.parameter_names) if np.any(s[:, k] > 0)}
