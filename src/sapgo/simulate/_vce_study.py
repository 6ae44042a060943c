"""The Apollo question answered by variance-component estimation.

Wong (1974, §3.4) fixed the relative weights of orbit tracking, laser
altimeter and stellar camera "after several trial solutions". Here every case
of the simulated Apollo 15 strip with all controls is adjusted three times:

1. **wrong weights** — the adjustment is told tracking σ ``× tracking_factor``
   and attitude σ ``× attitude_factor`` (default 3 and 1/3) while the errors
   are drawn with the true σ;
2. **VCE** — :func:`sapgo.statistics.variance_components` (Förstner by
   default) estimates one variance factor per observation group (image
   coordinates, station positions, attitudes; the altimeter ranges are held,
   see :data:`GROUPS`) from that adjustment; the true factors are
   ``1/tracking_factor²``, ``1/attitude_factor²`` and 1;
3. **estimated weights** — the block re-adjusted with its covariances
   multiplied by the estimated factors;
4. **true weights** — the block adjusted as it was simulated: what σ and
   coverage would be had the weights been known.

The study reports how well the factors are recovered (their mean against the
truth, the reported σ against the spread over cases, the fraction of cases
whose truth lies within ±1σ and ±2σ of the estimate) and what the σ of the
stations and points and their coverage of the true errors look like with the
wrong and with the estimated weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from ..bundle import BlockInput, adjust
from ..errors import InputError, SapgoError
from ..statistics import Coverage
from ._dtagen import FlightConfiguration, ObservationErrors, _count, apollo15_strip, generate
from ._study import _clustered_coverage, _one_blas_thread, _truth

#: Observation groups of the SAPGO-A problem whose variance factors are estimated, in report order.
#: The altimeter's camera ranges are held at their stated (true) σ: their
#: redundancy numbers are ≈ 0.04 each (0.44 for the 11 ranges at the true
#: weights) — the tracking and the images determine them, so the data cannot
#: tell their variance (estimated, their factor wanders from 1 to 40).
GROUPS = ("image coordinates", "station positions", "attitudes")
#: The weightings each case is adjusted with, in the order of the result arrays.
WEIGHTS = ("wrong", "estimated", "true")
#: Most adjustments of one case's VCE: Förstner's iteration is linear and slow
#: where the attitudes share their redundancy with the tracking.
MAX_VCE_ITERATIONS = 200
#: Most cases of one VCE study: a case is four adjustments and an iterated VCE (≈ 0.1 s).
MAX_VCE_CASES = 100_000


@dataclass
class VceStudy:
    """Result of :func:`apollo15_vce_study`.

    Attributes
    ----------
    cases, seed : int
    sigma_v : float
        Tracking accuracy of the truth [m/s] (Table 1 weights).
    tracking_factor, attitude_factor : float
        Multipliers of the tracking and attitude σ told to the first adjustment.
    method : str
        ``"foerstner"`` or ``"helmert"``.
    groups : tuple of str
        Observation groups (:data:`GROUPS`).
    true_factors : ndarray, shape (n_groups,)
        The variance factors that make the stated covariances true.
    status : list of str
        Per case: ``"ok"``, or why the case does not count (an adjustment
        that did not converge, a VCE that did not converge).
    estimates, stds, dofs : ndarray, shape (cases, n_groups)
        Estimated variance factors, their reported σ and the degrees of
        freedom ν of their scaled-χ² law; NaN where the case does not count.
    sigma0 : ndarray, shape (cases, 3)
        m0/σ0 with the wrong, the estimated and the true weights.
    station_error, point_error : ndarray, shape (3, cases, n, 3) / (3, cases, m, 3)
        True errors of the free station positions and of the points [m] with
        the wrong (index 0), the estimated (1) and the true (2) weights.
    station_std, point_std : ndarray, same shapes
        Their a posteriori σ [m].
    """

    cases: int
    seed: int
    sigma_v: float
    tracking_factor: float
    attitude_factor: float
    method: str
    groups: tuple[str, ...]
    true_factors: np.ndarray
    status: list[str]
    estimates: np.ndarray
    stds: np.ndarray
    dofs: np.ndarray
    iterations: np.ndarray
    sigma0: np.ndarray
    station_error: np.ndarray
    station_std: np.ndarray
    point_error: np.ndarray
    point_std: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return np.array([s == "ok" for s in self.status], dtype=bool)

    @property
    def n_ok(self) -> int:
        return int(self.ok.sum())

    def recovery(self) -> list[dict]:
        """Per group: the truth, the mean estimate with its standard error
        over the cases, the mean reported σ against the spread of the
        estimates, and the fractions of cases whose truth lies within ±1σ
        and ±2σ of the estimate (0.683 and 0.954 for a normal estimate) and
        within its 95 % interval from the scaled-χ² law of the estimate,
        ``[ν f̂/χ²_0.975(ν), ν f̂/χ²_0.025(ν)]`` (0.95 if that law holds: it
        is skewed where ν is small, the normal ±2σ is not)."""
        from scipy import stats
        ok = self.ok
        out = []
        for k, g in enumerate(self.groups):
            e, s, t = self.estimates[ok, k], self.stds[ok, k], float(self.true_factors[k])
            nu = self.dofs[ok, k]
            with np.errstate(invalid="ignore", divide="ignore"):
                inside = (nu * e / stats.chi2.ppf(0.975, nu) <= t) & (t <= nu * e / stats.chi2.ppf(0.025, nu))
            n = e.size
            spread = float(np.std(e, ddof=1)) if n > 1 else math.nan
            z = (e - t) / s
            out.append({"group": g, "true": t, "mean": float(np.mean(e)) if n else math.nan,
                        "mean_se": spread / math.sqrt(n) if n > 1 else math.nan,
                        "reported_std": float(np.sqrt(np.nanmean(s ** 2))) if n else math.nan,
                        "spread": spread,
                        "within_1sigma": float(np.mean(np.abs(z) <= 1.0)) if n else math.nan,
                        "within_2sigma": float(np.mean(np.abs(z) <= 2.0)) if n else math.nan,
                        "within_interval": float(np.mean(inside)) if n else math.nan,
                        "cases": n})
        return out

    def coverage(self, which: Literal["stations", "points"], weights: Literal["wrong", "estimated", "true"],
                 confidence: float = 0.99) -> list[Coverage]:
        """Coverage of the true errors by their a posteriori σ (all three
        components pooled), with the wrong, the estimated or the true
        weights; the interval is cluster-robust (a case's errors are
        correlated)."""
        k = WEIGHTS.index(weights)
        err = {"stations": self.station_error, "points": self.point_error}[which][k]
        std = {"stations": self.station_std, "points": self.point_std}[which][k]
        K = self.n_ok
        return _clustered_coverage(err[self.ok].reshape(K, -1), std[self.ok].reshape(K, -1), confidence, None)

    def rms(self, which: Literal["stations", "points"]) -> tuple[np.ndarray, np.ndarray]:
        """RMS over the counted cases and the stations or points of σ X, Y, Z
        and of the true errors [m], shape (3, 3) each: rows the wrong, the
        estimated and the true weights."""
        std = {"stations": self.station_std, "points": self.point_std}[which][:, self.ok]
        err = {"stations": self.station_error, "points": self.point_error}[which][:, self.ok]
        r = lambda a: np.sqrt(np.nanmean(a.reshape(-1, 3) ** 2, axis=0))  # noqa: E731
        return np.vstack([r(a) for a in std]), np.vstack([r(a) for a in err])


def _weighted(block: BlockInput, factors: dict[str, float]) -> BlockInput:
    """The block with each group's covariance multiplied by its factor."""
    f = lambda g: factors.get(g, 1.0)  # noqa: E731
    changes: dict = {"image": replace(block.image, covariance=block.image.covariance * f("image coordinates"))}
    if block.stations is not None:
        changes["stations"] = replace(block.stations, covariance=block.stations.covariance * f("station positions"))
    if block.attitudes is not None:
        changes["attitudes"] = replace(block.attitudes, covariance=block.attitudes.covariance * f("attitudes"))
    if block.ranges is not None:
        changes["ranges"] = replace(block.ranges, sigma=np.asarray(block.ranges.sigma) * math.sqrt(f("camera ranges")))
    if block.sigma0 is None:
        # σ0 defaults to the first image σ: keep the one of the stated weights.
        changes["sigma0"] = float(np.sqrt(block.image.covariance[0, 0, 0]))
    return replace(block, **changes)


def apollo15_vce_study(cases: int = 200, seed: int = 0, *, sigma_v: float = 0.5, tracking_factor: float = 3.0,
                       attitude_factor: float = 1.0 / 3.0, method: Literal["foerstner", "helmert"] = "foerstner",
                       config: FlightConfiguration | None = None) -> VceStudy:
    """Recover deliberately wrong relative weights of the Apollo 15 strip by VCE.

    Parameters
    ----------
    cases : int
        Monte Carlo cases, 1 to :data:`MAX_VCE_CASES`; case ``c`` draws its
        errors from ``default_rng([seed, c])`` exactly as :func:`apollo15_study`
        with all controls does.
    seed : int
    sigma_v : float
        Tracking accuracy of the truth [m/s].
    tracking_factor, attitude_factor : float
        The first adjustment weights tracking by ``tracking_factor × σ`` and
        the stellar camera by ``attitude_factor × σ`` (> 0).
    method : {"foerstner", "helmert"}
    config : FlightConfiguration, optional
        Default :func:`apollo15_strip`.
    """
    cases = _count(cases, "VCE study: cases", 1, MAX_VCE_CASES, "cases")
    seed = _count(seed, "VCE study: seed", 0, 2 ** 63 - 1, "seed")
    for name, v in (("tracking_factor", tracking_factor), ("attitude_factor", attitude_factor)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 1e-3 <= v <= 1e3):
            raise InputError(f"VCE study: {name} must lie between 0.001 and 1000, got {v!r}", field=name)
    if method not in ("foerstner", "helmert"):
        raise InputError(f"VCE study: method must be 'foerstner' or 'helmert', got {method!r}", field="method")
    from ..statistics import variance_components

    config = config or apollo15_strip()
    truth = _truth(config)
    errors = ObservationErrors.wong1974(sigma_v)
    told = {"station positions": tracking_factor ** 2, "attitudes": attitude_factor ** 2}
    true_factors = np.array([1.0 / told.get(g, 1.0) for g in GROUPS])
    G, n, m = len(GROUPS), truth.n_photos, truth.n_points
    est = np.full((cases, G), np.nan)
    std = np.full((cases, G), np.nan)
    dof = np.full((cases, G), np.nan)
    its = np.zeros(cases, dtype=int)
    s0 = np.full((cases, 3), np.nan)
    st_err = np.full((3, cases, n, 3), np.nan)
    st_std = np.full((3, cases, n, 3), np.nan)
    pt_err = np.full((3, cases, m, 3), np.nan)
    pt_std = np.full((3, cases, m, 3), np.nan)
    status: list[str] = []
    with _one_blas_thread():
        for c in range(cases):
            sim = generate(config, errors, np.random.default_rng([seed, c]), truth=truth)
            try:
                wrong = adjust(_weighted(sim.block, told))
                if wrong.lsq.status != "converged":
                    status.append(f"wrong weights: {wrong.lsq.message}")
                    continue
                vc = variance_components(wrong.lsq.problem, method=method, components={g: [g] for g in GROUPS},
                                         max_iterations=MAX_VCE_ITERATIONS)
                if not vc.converged:
                    status.append(f"VCE: {vc.message}")
                    continue
                f = {comp.name: comp.factor for comp in vc.components}
                right = adjust(_weighted(sim.block, {g: told.get(g, 1.0) * f.get(g, 1.0) for g in GROUPS}))
                if right.lsq.status != "converged":
                    status.append(f"estimated weights: {right.lsq.message}")
                    continue
                true = adjust(sim.block)
                if true.lsq.status != "converged":
                    status.append(f"true weights: {true.lsq.message}")
                    continue
            except (SapgoError, np.linalg.LinAlgError) as exc:
                status.append(f"failed: {exc}")
                continue
            status.append("ok")
            for k, g in enumerate(GROUPS):
                if g in f:
                    est[c, k], std[c, k], dof[c, k] = f[g], vc[g].std, vc[g].dof
            its[c] = vc.iterations
            for j, res in enumerate((wrong, right, true)):
                s0[c, j] = res.sigma0 / res.sigma0_apriori
                eo_e, p_e = sim.true_errors(res)
                eo_s, p_s = sim.standard_errors(res)
                free = eo_s[:, :3] > 0
                st_err[j, c] = np.where(free, eo_e[:, :3], np.nan)
                st_std[j, c] = np.where(free, eo_s[:, :3], np.nan)
                pt_err[j, c], pt_std[j, c] = p_e, p_s
    return VceStudy(cases, seed, float(sigma_v), float(tracking_factor), float(attitude_factor), method, GROUPS,
                    true_factors, status, est, std, dof, its, s0, st_err, st_std, pt_err, pt_std)


__all__ = ["GROUPS", "MAX_VCE_CASES", "MAX_VCE_ITERATIONS", "WEIGHTS", "VceStudy", "apollo15_vce_study"]
