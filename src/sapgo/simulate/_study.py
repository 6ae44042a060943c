"""Monte Carlo studies: many simulated cases of one configuration, each adjusted
by SAPGO-A, and the tests of whether σ0²N⁻¹ predicted their true errors
(Wong 1974 §3.3, Tables 2–7; 1975, "Lunar phototriangulation").

A case is a pure function of ``(study, case)``: its errors come from
``numpy.random.default_rng([study.seed, case])`` and nothing else, so a study
gives the same numbers serially, on a local process pool, or on a Dask
cluster, in any order of completion.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np
from scipy import stats

from ..bundle import adjust
from ..errors import SapgoError
from ..statistics import Coverage, coverage, nan_rms
from ._dtagen import Approximations, FlightConfiguration, ObservationErrors, TrueBlock, generate, true_block

Scale = Literal["a posteriori", "a priori"]
AXES = ("X", "Y", "Z")


@dataclass(frozen=True)
class Study:
    """One Monte Carlo study: a flight configuration flown ``cases`` times,
    each with fresh observation errors, each adjusted by SAPGO-A.

    Parameters
    ----------
    config : FlightConfiguration
    errors : ObservationErrors
        What is observed and how well; which photos and components are held.
    cases : int
        Number of independent cases K.
    seed : int
        Case ``c`` draws its errors from ``default_rng([seed, c])``.
    approximations : Approximations
        How far the starting values lie from the truth.
    scale : {"a posteriori", "a priori"}
        σ reported and judged: a posteriori (σ0 computed, as SAPGO-A printed;
        judged against Student's t with the redundancy) or a priori (σ0 as
        stated; judged against the normal law).
    max_iterations : int
    sigma0_rtol, correction_tol : float or None
        The stopping rules of :func:`sapgo.bundle.adjust` (the seeds'
        ``|Δσ0| < 0.01 σ0`` by default).
    name : str
        A label for reports.
    """

    config: FlightConfiguration
    errors: ObservationErrors
    cases: int = 200
    seed: int = 0
    approximations: Approximations = field(default_factory=Approximations)
    scale: Scale = "a posteriori"
    max_iterations: int = 30
    sigma0_rtol: float | None = 0.01
    correction_tol: float | None = 1e-3
    name: str = ""

    def __post_init__(self) -> None:
        if int(self.cases) != self.cases or self.cases < 1:
            raise ValueError(f"study: cases must be a positive integer, got {self.cases!r}")
        if self.scale not in ("a posteriori", "a priori"):
            raise ValueError(f"study: scale must be 'a posteriori' or 'a priori', got {self.scale!r}")


@functools.lru_cache(maxsize=8)
def _truth(config: FlightConfiguration) -> TrueBlock:
    # The truth depends on the configuration alone: computed once per process.
    return true_block(config)


@dataclass
class Case:
    """The outcome of one simulated case, in the truth's photo and point order.

    Attributes
    ----------
    case : int
    status : str
        The iteration's status, or ``"failed"`` when the adjustment raised
        (``message`` says why; the arrays are then NaN).
    message : str
    iterations : int
    sigma0 : float
        Computed σ0 [m].
    redundancy : int
    history_sigma0, history_ratio : ndarray, shape (iterations + 1,), (iterations + 1,)
        σ0 and max |Δ|/σ per iteration (NaN at iteration 0).
    eo_error, eo_std, eo_correction : ndarray, shape (n, 6)
        True error, σ (in the study's scale) and last correction of
        X_c, Y_c, Z_c [m], ω, φ, κ [rad]; 0 for held components.
    eo_flagged : ndarray of bool, shape (n, 6)
        Wong's test: last correction larger than σ.
    position_cov : ndarray, shape (3n, 3n)
        Joint covariance of all station positions (study's scale).
    point_error, point_std, point_correction : ndarray, shape (m, 3)
        Of every point of the truth (NaN for points not adjusted; check
        points: intersected minus true, no correction).
    """

    case: int
    status: str
    message: str
    iterations: int
    sigma0: float
    redundancy: int
    history_sigma0: np.ndarray
    history_ratio: np.ndarray
    eo_error: np.ndarray
    eo_std: np.ndarray
    eo_correction: np.ndarray
    eo_flagged: np.ndarray
    position_cov: np.ndarray
    point_error: np.ndarray
    point_std: np.ndarray
    point_correction: np.ndarray


def run_case(study: Study, case: int) -> Case:
    """Generate case ``case`` of ``study`` and adjust it (no randomness but
    ``default_rng([study.seed, case])``)."""
    truth = _truth(study.config)
    n, m = truth.n_photos, truth.n_points
    rng = np.random.default_rng([study.seed, case])
    sim = generate(study.config, study.errors, rng, approximations=study.approximations, truth=truth)
    try:
        res = adjust(sim.block, scale=study.scale, max_iterations=study.max_iterations,
                     sigma0_rtol=study.sigma0_rtol, correction_tol=study.correction_tol)
    except (SapgoError, np.linalg.LinAlgError) as exc:  # one failed case, not a failed study
        nan6, nan3 = np.full((n, 6), np.nan), np.full((m, 3), np.nan)
        return Case(case, "failed", str(exc), 0, math.nan, 0, np.array([math.nan]), np.array([math.nan]),
                    nan6, nan6.copy(), nan6.copy(), np.zeros((n, 6), bool), np.full((3 * n, 3 * n), np.nan),
                    nan3, nan3.copy(), nan3.copy())
    eo_err, pt_err = sim.true_errors(res)
    eo_sd, pt_sd = sim.standard_errors(res)
    ph = {p: k for k, p in enumerate(res.photo_ids)}
    order = [ph[p] for p in truth.photo_ids]
    eo_corr = res.orientation_last_correction[order]
    pos = {p: k for k, p in enumerate(truth.point_ids)}
    pt_corr = np.full((m, 3), np.nan)
    if res.point_ids:
        pt_corr[[pos[i] for i in res.point_ids]] = res.points_last_correction
    cov = res.lsq.covariance_of([("stations", k) for k in order], scale=study.scale)
    six = cov.reshape(n, 6, n, 6)
    hist = res.lsq.history
    return Case(case, res.lsq.status, res.lsq.message, res.lsq.iterations, float(res.sigma0),
                int(res.lsq.redundancy), np.array([h.sigma0 for h in hist]),
                np.array([math.nan] + [h.max_correction_ratio for h in hist[1:]]),
                eo_err, eo_sd, eo_corr, res.orientation_flagged[order],
                six[:, :3, :, :3].reshape(3 * n, 3 * n), pt_err, pt_sd, pt_corr)


def _run_chunk(study: Study, cases: Sequence[int]) -> list[Case]:
    return [run_case(study, c) for c in cases]


class _Progress:
    """A one-line progress bar on stderr (only when it is a terminal, or forced)."""

    def __init__(self, total: int, enabled: bool | None) -> None:
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def advance(self, k: int = 1) -> None:
        self.done += k
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
        sys.stderr.write(f"\r  [{bar:<30}] {self.done}/{self.total} cases, {rate:.1f}/s")
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run_study(study: Study, *, workers: int | None = None, scheduler: str | None = None,
              progress: bool | None = None, client=None) -> "StudyResult":
    """Run every case of a study.

    Parameters
    ----------
    study : Study
    workers : int, optional
        Local worker processes; default the number of CPUs; 1 runs the cases
        in this process.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``); the
        cases then run on that cluster (needs the ``distributed`` package).
    progress : bool, optional
        Progress bar on stderr; default when stderr is a terminal.
    client : distributed.Client, optional
        An existing Dask client instead of ``scheduler``.

    Returns
    -------
    StudyResult
        Cases in case order, whatever the executor: the numbers are those of
        a serial run, bit for bit.
    """
    t0 = time.perf_counter()
    K = int(study.cases)
    bar = _Progress(K, progress)
    results: dict[int, Case] = {}
    if scheduler is not None or client is not None:
        try:
            from distributed import Client, as_completed
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise SapgoError("running on a Dask cluster needs the 'distributed' package "
                             "(pip install 'sapgo[dask]')") from exc
        own = client is None
        if own:
            try:
                # Waits distributed.comm.timeouts.connect (30 s unless configured).
                client = Client(scheduler)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SapgoError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        futures = []
        try:
            chunks = _chunks(K, sum(client.nthreads().values()))
            futures = client.map(_run_chunk, [study] * len(chunks), chunks, pure=False)
            for fut in as_completed(futures):
                out = fut.result()
                results.update((c.case, c) for c in out)
                bar.advance(len(out))
        except BaseException:
            if futures and not own:
                client.cancel(futures)  # a client we were lent keeps running otherwise
            raise
        finally:
            if own:
                client.close()
    elif (workers or _cpus()) > 1 and K > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed as done
        import multiprocessing as mp
        # spawn: no inherited BLAS threads or locks; each worker one BLAS thread.
        ctx = mp.get_context("spawn")
        n = min(workers or _cpus(), K)
        with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
            # Workers spawn on submit and read the environment then.
            with _single_threaded_children():
                futs = [pool.submit(_run_chunk, study, ch) for ch in _chunks(K, n)]
            try:
                for f in done(futs):
                    out = f.result()
                    results.update((c.case, c) for c in out)
                    bar.advance(len(out))
            except BaseException:
                # Else leaving the with block waits for every chunk still queued.
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    else:
        for ch in _chunks(K, 1):
            out = _run_chunk(study, ch)
            results.update((c.case, c) for c in out)
            bar.advance(len(out))
    return StudyResult(study, _truth(study.config), [results[c] for c in range(K)], time.perf_counter() - t0)


def _cpus() -> int:
    """CPUs this process may run on (the affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def _chunks(K: int, executors: int) -> list[list[int]]:
    """Cases in runs of at most 25, about four per executor."""
    chunk = max(1, min(25, K // (4 * max(1, executors))))
    return [list(range(i, min(K, i + chunk))) for i in range(0, K, chunk)]


_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_env_lock = threading.Lock()


@contextlib.contextmanager
def _single_threaded_children():
    """Spawned workers get one BLAS thread each (the parallelism is over
    cases; threads on top would oversubscribe the cores). The environment is
    process-wide: the lock keeps concurrent run_study calls from restoring
    each other's values."""
    with _env_lock:
        saved = {v: os.environ.get(v) for v in _THREAD_VARS}
        os.environ.update({v: "1" for v in _THREAD_VARS})
        try:
            yield
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old


# ---------------------------------------------------------------------------
# statistics over cases


def _clustered_coverage(e: np.ndarray, s: np.ndarray, confidence: float, dof: int | None) -> list[Coverage]:
    """Coverage pooled over the parameters of every case, shape (K, p).

    Errors of one case are correlated (they share its stations' errors and
    its σ0), so the binomial interval of :func:`sapgo.statistics.coverage`,
    which assumes independent errors, is too narrow for the pool. The
    interval here is the wider of that one and the cluster-robust one (cases
    as independent clusters: ratio estimator, normal approximation).
    """
    base = coverage(e, s, confidence=confidence, dof=dof)
    if e.size == 0:
        return base
    ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
    n_c = ok.sum(axis=1).astype(float)
    keep = n_c > 0
    K = int(keep.sum())
    if K < 2 or np.all(n_c[keep] == 1):
        return base
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(ok, np.abs(e / np.where(ok, s, 1.0)), np.inf)
    q = stats.norm.ppf(0.5 + confidence / 2)
    out = []
    for c in base:
        h = np.sum(z[keep] <= c.k, axis=1)
        p = h.sum() / n_c[keep].sum()
        se = np.sqrt(np.sum((h - p * n_c[keep]) ** 2) / (K * (K - 1))) / n_c[keep].mean()
        lo, hi = min(c.low, max(0.0, p - q * se)), max(c.high, min(1.0, p + q * se))
        out.append(Coverage(c.k, c.observed, c.expected, float(lo), float(hi), c.count,
                            bool(lo <= c.expected <= hi)))
    return out


@dataclass(frozen=True)
class Trend:
    """Systematic accumulation along the strip, per axis (§3.3.3 conclusion 3).

    Per case, the least-squares slope b of the stations' true position error
    against station number, and its σ predicted by the adjustment's own joint
    covariance of all stations, ``σ_b² = aᵀ C a`` (a the slope's weights).
    If σ0²N⁻¹ is right, ``z = b/σ_b`` is standard normal; a drift that σ
    hides shows as ``mean z² ≫ 1``.

    Attributes
    ----------
    axis : str
    slope_rms : float
        RMS of the per-case slopes [m per station].
    predicted_rms : float
        RMS of the predicted σ_b [m per station].
    mean_z2 : float
        Mean of z² over the cases (1 if σ is right).
    p_value : float
        Of ``Σ z² ~ χ²(K)``, two-sided.
    cases : int
    consistent : bool
        ``p_value ≥ 0.01``.
    """

    axis: str
    slope_rms: float
    predicted_rms: float
    mean_z2: float
    p_value: float
    cases: int
    consistent: bool


@dataclass(frozen=True)
class Nees:
    """χ² consistency of one station's position error (NEES, normalised
    estimation error squared): ``eᵀ C⁻¹ e`` averaged over the cases is 3 if
    C is the error's covariance; ``Σ ~ χ²(3K)``."""

    station: str
    mean: float
    p_value: float
    cases: int
    consistent: bool


@dataclass
class StudyResult:
    """All cases of a study and the statistics over them.

    Statistics use the cases whose iteration converged (``converged``);
    the others are counted and reported, not hidden.

    Attributes
    ----------
    study : Study
    truth : TrueBlock
    cases : list of Case, in case order
    seconds : float
        Wall time of :func:`run_study`.
    """

    study: Study
    truth: TrueBlock
    cases: list[Case]
    seconds: float = 0.0

    # -- stacked arrays ---------------------------------------------------
    def _stack(self, name: str, ok: bool = True) -> np.ndarray:
        sel = [c for c in self.cases if (c.status == "converged" or not ok)]
        if not sel:
            shape = getattr(self.cases[0], name).shape
            return np.zeros((0,) + shape)
        return np.stack([getattr(c, name) for c in sel])

    @property
    def status(self) -> list[str]:
        return [c.status for c in self.cases]

    @property
    def converged(self) -> np.ndarray:
        return np.array([c.status == "converged" for c in self.cases])

    @property
    def n_converged(self) -> int:
        return int(self.converged.sum())

    @property
    def free_stations(self) -> np.ndarray:
        """Stations with at least one free position component (indices)."""
        return np.flatnonzero(np.any(self._stack("eo_std")[:, :, :3] > 0, axis=(0, 2))) if self.n_converged \
            else np.zeros(0, int)

    def eo(self, what: Literal["error", "std", "correction"]) -> np.ndarray:
        """(K_converged, n, 6) true errors, σ or last corrections."""
        return self._stack({"error": "eo_error", "std": "eo_std", "correction": "eo_correction"}[what])

    def points(self, what: Literal["error", "std", "correction"]) -> np.ndarray:
        """(K_converged, m, 3) of every point of the truth."""
        return self._stack({"error": "point_error", "std": "point_std", "correction": "point_correction"}[what])

    def expected_rms(self, which: Literal["stations", "points"] = "stations") -> np.ndarray:
        """RMS over converged cases of σ: (n, 6) or (m, 3)."""
        return nan_rms(self.eo("std") if which == "stations" else self.points("std"))

    def true_rms(self, which: Literal["stations", "points"] = "stations") -> np.ndarray:
        """RMS over converged cases of the true errors: (n, 6) or (m, 3)."""
        return nan_rms(self.eo("error") if which == "stations" else self.points("error"))

    def correction_rms(self, which: Literal["stations", "points"] = "stations") -> np.ndarray:
        return nan_rms(self.eo("correction") if which == "stations" else self.points("correction"))

    def flagged_fraction(self) -> np.ndarray:
        """Per station and component, the fraction of converged cases whose
        last correction exceeded σ (Wong's test), shape (n, 6)."""
        f = self._stack("eo_flagged")
        return f.mean(axis=0) if len(f) else np.full(self.cases[0].eo_flagged.shape, np.nan)

    @property
    def dof(self) -> int | None:
        if self.study.scale == "a priori":
            return None
        r = [c.redundancy for c in self.cases if c.status == "converged"]
        return int(min(r)) if r else None

    def coverage(self, which: Literal["stations", "points"] = "stations", *, components=slice(0, 3),
                 station: int | None = None, confidence: float = 0.99) -> list[Coverage]:
        """Fraction of true errors within 1σ, 2σ, 3σ (pooled over converged
        cases and, unless ``station`` is given, over stations/points and the
        selected components), with intervals that treat each case as one
        independent cluster of correlated errors."""
        if which == "stations":
            e, s = self.eo("error")[:, :, components], self.eo("std")[:, :, components]
        else:
            e, s = self.points("error")[:, :, components], self.points("std")[:, :, components]
        if station is not None:
            e, s = e[:, station], s[:, station]
        K = len(e)
        return _clustered_coverage(e.reshape(K, -1) if K else e.ravel(), s.reshape(K, -1) if K else s.ravel(),
                                   confidence, self.dof)

    def nees(self) -> list[Nees]:
        """Per free station, the χ² test of its 3D position error."""
        ok = [c for c in self.cases if c.status == "converged"]
        out = []
        for k in self.free_stations:
            vals = []
            for c in ok:
                C = c.position_cov[3 * k:3 * k + 3, 3 * k:3 * k + 3]
                e = c.eo_error[k, :3]
                free = np.diag(C) > 0
                if free.any():
                    vals.append(float(e[free] @ np.linalg.solve(C[np.ix_(free, free)], e[free])))
            if not vals:
                continue
            total = float(np.sum(vals))
            # Per-station components can be partly fixed; use the actual count.
            dof = int(sum(int((np.diag(c.position_cov[3 * k:3 * k + 3, 3 * k:3 * k + 3]) > 0).sum()) for c in ok))
            p = 2 * min(stats.chi2.cdf(total, dof), stats.chi2.sf(total, dof))
            out.append(Nees(self.truth.photo_ids[k], total / len(vals), float(p), len(vals), bool(p >= 0.01)))
        return out

    def trend(self) -> list[Trend]:
        """Per axis, the test of systematic error accumulation along the strip."""
        ok = [c for c in self.cases if c.status == "converged"]
        steps = self.truth.step.astype(float)
        out = []
        for a, axis in enumerate(AXES):
            b, sb = [], []
            for c in ok:
                C = c.position_cov[a::3, a::3]
                free = np.diag(C) > 0
                if free.sum() < 3:
                    continue
                x = steps[free] - steps[free].mean()
                w = x / (x @ x)
                b.append(float(w @ c.eo_error[free, a]))
                sb.append(float(np.sqrt(max(w @ C[np.ix_(free, free)] @ w, 0.0))))
            if not b:
                continue
            b, sb = np.array(b), np.array(sb)
            z2 = (b / sb) ** 2
            total = float(z2.sum())
            p = 2 * min(stats.chi2.cdf(total, z2.size), stats.chi2.sf(total, z2.size))
            out.append(Trend(axis, float(np.sqrt(np.mean(b ** 2))), float(np.sqrt(np.mean(sb ** 2))),
                             float(z2.mean()), float(p), int(z2.size), bool(p >= 0.01)))
        return out

    def verdict(self) -> list[str]:
        """Findings in words: where σ covers the true errors and where not,
        and whether Wong's validity test said so."""
        words = []
        K, k_ok = len(self.cases), self.n_converged
        if k_ok < K:
            bad = {}
            for c in self.cases:
                if c.status != "converged":
                    bad[c.status] = bad.get(c.status, 0) + 1
            words.append(f"{K - k_ok} of {K} cases did not converge ("
                         + ", ".join(f"{v} {s.replace('_', ' ')}" for s, v in bad.items())
                         + "); the statistics use the converged cases only")
        if not k_ok:
            return words
        ids = self.truth.photo_ids
        flag, fs = self.flagged_fraction(), self.free_stations
        # Under-covered: fewer within 3σ than the law says, beyond the
        # binomial interval of this many cases.
        cov3 = [self.coverage(station=int(k))[2] for k in fs]
        under = [ids[k] for k, c in zip(fs, cov3) if c.high < c.expected]
        flagged = [ids[k] for k in fs if np.nanmax(flag[k, :3]) > 0.5]
        if under:
            words.append(f"σ does NOT cover the true errors of stations {', '.join(under)} "
                         f"(fewer than 99 % within 3σ)")
            miss = [s for s in under if s not in flagged]
            if miss:
                words.append(f"Wong's validity test (last correction > σ) did not fire in most cases for "
                             f"stations {', '.join(miss)}: σ there fails undetected")
            else:
                words.append("Wong's validity test fired (last correction > σ in most cases) at every such "
                             "station")
        else:
            words.append(f"σ covers the true errors of every station (the fraction within 3σ agrees with "
                         f"the law to the binomial interval of {k_ok} cases)")
        if flagged and not under:
            words.append(f"last corrections exceed σ in most cases at stations {', '.join(flagged)}, "
                         f"yet σ covers the true errors there")
        for t in self.trend():
            if not t.consistent:
                words.append(f"systematic accumulation along the strip in {t.axis}: true slopes "
                             f"{t.slope_rms:.3g} m/station RMS against {t.predicted_rms:.3g} predicted "
                             f"(mean z² {t.mean_z2:.2f}, p = {t.p_value:.2g})")
        return words


def cases_table(result: StudyResult) -> tuple[list[str], list[list]]:
    """All cases' raw numbers, one row per case, station and component."""
    comps = ("X_c", "Y_c", "Z_c", "omega", "phi", "kappa")
    header = ["case", "status", "iterations", "sigma0", "station", "component", "true_error", "std",
              "last_correction", "flagged"]
    rows = []
    for c in result.cases:
        for k, sid in enumerate(result.truth.photo_ids):
            for j, comp in enumerate(comps):
                rows.append([c.case, c.status, c.iterations, c.sigma0, sid, comp, c.eo_error[k, j],
                             c.eo_std[k, j], c.eo_correction[k, j], bool(c.eo_flagged[k, j])])
    return header, rows


def points_table(result: StudyResult) -> tuple[list[str], list[list]]:
    """All cases' raw numbers of the points, one row per case, point and axis
    (adjusted pass and control points; check points: intersected)."""
    header = ["case", "status", "point", "component", "true_error", "std", "last_correction"]
    rows = []
    for c in result.cases:
        for k, pid in enumerate(result.truth.point_ids):
            for a, ax in enumerate(AXES):
                if np.isfinite(c.point_error[k, a]) or c.status != "converged":
                    rows.append([c.case, c.status, pid, ax, c.point_error[k, a], c.point_std[k, a],
                                 c.point_correction[k, a]])
    return header, rows


__all__ = ["AXES", "Case", "Nees", "Study", "StudyResult", "Trend", "cases_table", "points_table", "run_case", "run_study"]
