"""Monte Carlo studies: many simulated cases of one configuration, each adjusted
by SAPGO-A, and the tests of whether σ0²N⁻¹ predicted their true errors
(Wong 1974 §3.3, Tables 2–7; 1975, "Lunar phototriangulation").

A case is a pure function of ``(study, case)``: its errors come from
``numpy.random.default_rng([study.seed, case])`` and nothing else, and it is
computed with one BLAS thread wherever it runs (:func:`run_case`), so a study
gives the same numbers, bit for bit, serially, on a local process pool, or on
a Dask cluster of the same machines, in any order of completion.

A case counts in the statistics only if the engine's stopping rule fired
and its numbers are finite (status ``"converged"``); the others keep their
status (``"non-finite"`` where σ0, a σ or a true error overflowed) and the
engine's message, and are reported by reason (:meth:`StudyResult.failures`).
The verdict (:meth:`StudyResult.findings`) is a ladder whose first rung that
fails is the headline: no case converged, or a converged case holds inf or
NaN; σ0 grossly off its a-priori value in most cases, or σ beyond 10³ block
sizes (or below the coordinates' rounding); σ under-covers the true errors;
σ over-states them; only if none fails, σ covers them.

A study's size is bounded so that it runs on a laptop (:class:`Study`): at
most :data:`MAX_CASES` cases and :data:`MAX_RESULT_BYTES` of kept results,
:data:`MAX_ITERATIONS` iterations per case; the block's own bounds are
:class:`FlightConfiguration`'s.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import numpy as np
import scipy.linalg  # noqa: F401 - loads SciPy's BLAS now, so that _one_blas_thread finds it
from scipy import stats

from ..bundle import adjust
from ..errors import InputError, SapgoError
from ..statistics import Coverage, coverage, nan_rms, variance_factor_test
from ._dtagen import (MAX_SEED, SIGMA_RELATIVE, Approximations, FlightConfiguration, ObservationErrors, TrueBlock,
                      _count, _shown, generate, true_block)

Scale = Literal["a posteriori", "a priori"]
Stop = Literal["corrections", "wong1974"]
STOP_RULES = ("corrections", "wong1974")
AXES = ("X", "Y", "Z")
#: Confidence of the χ² interval of m0/σ0 that each case's σ0 is tested against.
SIGMA0_CONFIDENCE = 0.95
#: Most cases of a study (the command line's ``--cases`` stops there too): a
#: million cases of the smallest block run for hours.
MAX_CASES = 1_000_000
#: Memory the cases of one study may keep [bytes]: every case holds its true
#: errors, σ and the joint covariance of the stations (:func:`case_bytes`), and
#: a laptop must hold them all, with room for the statistics over them.
MAX_RESULT_BYTES = 2 * 1024**3
#: Most iterations of a case (as the command line's ``--max-iterations``):
#: Gauss–Newton converges in a handful; a larger cap only postpones "not
#: converged", and every iteration is kept in the case's history.
MAX_ITERATIONS = 10_000
#: Tolerances of the stopping rules, as fractions of σ or σ0: below 10⁻¹² a
#: rule asks for changes under the rounding of the sums; above 1 it stops
#: while the corrections are still larger than σ.
TOLERANCE_RANGE = (1e-12, 1.0)


def case_bytes(config: FlightConfiguration, max_iterations: int = 30) -> int:
    """Memory one :class:`Case` of ``config`` keeps [bytes], at most: the
    (3n)² joint covariance of the stations, three (n, 6) and three (m, 3)
    arrays (m at most the block's grid nodes), the iteration history, and
    about 2 kB of Python objects."""
    n = config.n_photos
    ncol, nrow = config.grid_shape
    floats = 9 * n * n + 18 * n + 9 * ncol * nrow + 2 * (int(max_iterations) + 1)
    return 8 * floats + 6 * n + 2048


# ---------------------------------------------------------------------------
# one BLAS thread per case
#
# A multi-threaded BLAS splits its sums between threads, in an order that
# depends on the number of threads: the same case adjusted with 2 threads
# (a serial run on a 2-core machine) and with 1 (a pool worker, which gets
# OPENBLAS_NUM_THREADS=1) differs in the last bits, and on a weak block the
# iteration amplifies that to different σ0, iterations and status. The
# environment variable only acts when a library is loaded, so a running
# process is pinned through the libraries' own calls. (threadpoolctl does
# the same, but by design lets only the first thread that limits OpenBLAS
# change it again: a case on a Dask worker thread could not pin it.)

#: (library file name contains, getter, setter) of the thread-count calls;
#: NumPy's and SciPy's wheels bundle OpenBLAS with a prefix and, for 64-bit
#: integers, a suffix.
_BLAS_CALLS = (("openblas", "openblas_get_num_threads", "openblas_set_num_threads"),
               ("openblas", "openblas_get_num_threads64_", "openblas_set_num_threads64_"),
               ("openblas", "scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
               ("openblas", "scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
               ("mkl_rt", "MKL_Get_Max_Threads", "MKL_Set_Num_Threads"),
               ("blis", "bli_thread_get_num_threads", "bli_thread_set_num_threads"))
_blas_handles: dict[str, list[tuple[Callable[[], int], Callable[[int], None]]]] = {}
_blas_lock = threading.Lock()
_blas_depth = 0
_blas_saved: list[tuple[Callable[[int], None], int]] = []


@functools.lru_cache(maxsize=1)
def _blas_controls() -> list[tuple[Callable[[], int], Callable[[int], None]]]:
    """(get, set) of the thread count of every BLAS library loaded in this
    process (NumPy's and SciPy's each bundle one). Linux only (the loaded
    libraries are read from /proc/self/maps); elsewhere none are found and a
    process keeps its BLAS threads — results are then bit-identical between
    executors only where the pool's one-thread environment applies. Read
    once per process (NumPy's and SciPy's libraries are loaded on import of
    this module); reading the map costs 5 ms, a sixth of a case."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            fields = (line.split(None, 5) for line in f)
            paths = {x[5].strip() for x in fields if len(x) == 6 and x[5].startswith("/")}
    except OSError:
        return []
    out = []
    for path in sorted(paths):
        base = os.path.basename(path).lower()
        if not any(lib in base for lib, _, _ in _BLAS_CALLS) or ".so" not in base:
            continue
        if path not in _blas_handles:
            try:
                dll = ctypes.CDLL(path)  # already loaded: the same library, not a second copy
            except OSError:
                dll = None
            pairs = [(getattr(dll, g), getattr(dll, st)) for lib, g, st in _BLAS_CALLS
                     if dll is not None and lib in base and hasattr(dll, g) and hasattr(dll, st)]
            _blas_handles[path] = pairs[:1]  # one pair per library: the others are aliases
        out.extend(_blas_handles[path])
    return out


@contextlib.contextmanager
def _one_blas_thread():
    """Every loaded BLAS at one thread while the block runs, restored after.

    Re-entrant and thread-safe: concurrent cases (Dask threads) share one
    pinning, undone when the last of them leaves."""
    global _blas_depth, _blas_saved
    with _blas_lock:
        if _blas_depth == 0:
            _blas_saved = [(set_, int(get())) for get, set_ in _blas_controls()]
            for set_, n in _blas_saved:
                if n != 1:
                    set_(1)
        _blas_depth += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas_depth -= 1
            if _blas_depth == 0:
                for set_, n in _blas_saved:
                    if n != 1:
                        set_(n)
                _blas_saved = []


def _blas_threads() -> list[int]:
    """Current thread count of every loaded BLAS (for tests and diagnostics)."""
    with _blas_lock:
        return [int(get()) for get, _ in _blas_controls()]


# ---------------------------------------------------------------------------
# the study and its cases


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
    stop : {"corrections", "wong1974"}
        The stopping rule of :func:`sapgo.bundle.adjust`: ``"corrections"``
        (default) stops when every correction is below ``correction_tol``·σ;
        ``"wong1974"`` is the seeds' ``|m0_i − m0_(i−1)| < sigma0_rtol·σ0``.
        Only a case whose rule fired counts as converged.
    max_iterations : int
        ≥ 1; a case that reaches it unconverged is ``"max_iterations"``.
    sigma0_rtol : float
        Of the seeds' rule, > 0 (a fraction of the a-priori σ0).
    correction_tol : float
        Of the correction rule, > 0 (a fraction of σ).
    name : str
        A label for reports.

    Raises
    ------
    InputError
        (a ValueError) Cases outside [1, :data:`MAX_CASES`] or more than
        :data:`MAX_RESULT_BYTES` of results hold (:func:`case_bytes`); a
        seed outside [0, 2⁶³ − 1]; an unknown scale or stopping rule;
        max_iterations outside [1, :data:`MAX_ITERATIONS`]; a tolerance
        outside :data:`TOLERANCE_RANGE`; a σ out of proportion to the block
        (:meth:`ObservationErrors.check_scale`,
        :meth:`Approximations.check_scale`).
    """

    config: FlightConfiguration
    errors: ObservationErrors
    cases: int = 200
    seed: int = 0
    approximations: Approximations = field(default_factory=Approximations)
    scale: Scale = "a posteriori"
    stop: Stop = "corrections"
    max_iterations: int = 30
    sigma0_rtol: float = 0.01
    correction_tol: float = 1e-3
    name: str = ""

    def __post_init__(self) -> None:
        # InputError is a ValueError: one line on the command line, which
        # re-validates a study whose cases or seed it replaces.
        if not isinstance(self.config, FlightConfiguration):
            raise InputError(f"study: config must be a FlightConfiguration, got {type(self.config).__name__}")
        if not isinstance(self.errors, ObservationErrors):
            raise InputError(f"study: errors must be an ObservationErrors, got {type(self.errors).__name__}")
        if not isinstance(self.approximations, Approximations):
            raise InputError("study: approximations must be an Approximations, got "
                             f"{type(self.approximations).__name__}")
        object.__setattr__(self, "max_iterations",
                           _count(self.max_iterations, "study: max_iterations", 1, MAX_ITERATIONS,
                                  "max_iterations"))
        object.__setattr__(self, "cases", _count(self.cases, "study: cases", 1, MAX_CASES, "cases"))
        object.__setattr__(self, "seed", _count(self.seed, "study: seed", 0, MAX_SEED, "seed"))
        if self.scale not in ("a posteriori", "a priori"):
            raise InputError(f"study: scale must be 'a posteriori' or 'a priori', got {_shown(self.scale)}",
                             field="scale")
        if self.stop not in STOP_RULES:
            raise InputError(f"study: stop must be 'corrections' or 'wong1974', got {_shown(self.stop)}",
                             field="stop")
        lo, hi = TOLERANCE_RANGE
        for name in ("correction_tol", "sigma0_rtol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise InputError(f"study: {name} must be a positive number, got {_shown(v)}", field=name)
            if not lo <= v <= hi:
                raise InputError(f"study: {name} must lie between {lo:g} and {hi:g} (a fraction of "
                                 f"{'σ' if name == 'correction_tol' else 'σ0'}), got {v:g}", field=name)
        if not isinstance(self.name, str):
            raise InputError(f"study: name must be a string, got {_shown(self.name)}", field="name")
        self.errors.check_scale(self.config)
        self.approximations.check_scale(self.config)
        each = case_bytes(self.config, self.max_iterations)
        most = max(1, MAX_RESULT_BYTES // each)
        if self.cases > most:
            raise InputError(f"study: {self.cases} cases of this block ({self.config.n_photos} photos) would keep "
                             f"{self.cases * each / 1e9:.3g} GB of results; at most {most} cases "
                             f"({MAX_RESULT_BYTES / 2**30:g} GiB)", field="cases")


@functools.lru_cache(maxsize=8)
def _truth(config: FlightConfiguration) -> TrueBlock:
    # The truth depends on the configuration alone: computed once per process,
    # with one BLAS thread like the cases, whichever call comes first.
    with _one_blas_thread():
        return true_block(config)


@dataclass
class Case:
    """The outcome of one simulated case, in the truth's photo and point order.

    Attributes
    ----------
    case : int
    status : str
        The iteration's status (``"converged"`` only when the study's
        stopping rule fired and every number of the case is finite;
        ``"max_iterations"``, ``"diverging"``, ``"oscillating"``,
        ``"stalled"``), ``"non-finite"`` when the rule fired but σ0, a true
        error or a σ overflowed, or ``"failed"`` when the adjustment raised
        (the arrays are then NaN).
    message : str
        The engine's words for the status: how it converged, or why not (the
        exception's message for a failed case, e.g. which datum directions
        are free).
    iterations : int
    sigma0 : float
        Computed σ0 (m0) [m]; NaN for a failed case.
    sigma0_apriori : float
        The a-priori σ0 the adjustment used [m]; NaN for a failed case.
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
    geometry : str
        The weak directions of the block the adjustment found, in words
        (``"; "``-joined; empty when none).
    """

    case: int
    status: str
    message: str
    iterations: int
    sigma0: float
    sigma0_apriori: float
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
    geometry: str = ""


def run_case(study: Study, case: int) -> Case:
    """Generate case ``case`` of ``study`` and adjust it (no randomness but
    ``default_rng([study.seed, case])``; every BLAS at one thread, so that the
    numbers do not depend on where the case runs)."""
    with _one_blas_thread():
        return _run_case(study, case)


def _run_case(study: Study, case: int) -> Case:
    truth = _truth(study.config)
    n, m = truth.n_photos, truth.n_points
    rng = np.random.default_rng([study.seed, case])
    sim = generate(study.config, study.errors, rng, approximations=study.approximations, truth=truth)
    try:
        res = adjust(sim.block, scale=study.scale, stop=study.stop, max_iterations=study.max_iterations,
                     correction_tol=study.correction_tol, sigma0_rtol=study.sigma0_rtol)
    except (SapgoError, np.linalg.LinAlgError) as exc:  # one failed case, not a failed study
        nan6, nan3 = np.full((n, 6), np.nan), np.full((m, 3), np.nan)
        return Case(case, "failed", str(exc), 0, math.nan, math.nan, 0, np.array([math.nan]),
                    np.array([math.nan]), nan6, nan6.copy(), nan6.copy(), np.zeros((n, 6), bool),
                    np.full((3 * n, 3 * n), np.nan), nan3, nan3.copy(), nan3.copy())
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
    out = Case(case, res.lsq.status, res.lsq.message, res.lsq.iterations, float(res.sigma0),
               float(res.sigma0_apriori), int(res.lsq.redundancy), np.array([h.sigma0 for h in hist]),
               np.array([math.nan] + [h.max_correction_ratio for h in hist[1:]]),
               eo_err, eo_sd, eo_corr, res.orientation_flagged[order],
               six[:, :3, :, :3].reshape(3 * n, 3 * n), pt_err, pt_sd, pt_corr,
               "; ".join(res.geometry))
    bad = _nonfinite(out)
    if out.status == "converged" and bad:
        # The stopping rule fired, but the numbers overflowed (or lost all
        # meaning): such a case is no evidence about σ, and its inf/NaN must
        # not reach the statistics as if it were.
        out.status = "non-finite"
        out.message = f"the stopping rule fired, but these numbers are not finite: {bad}"
    return out


def _nonfinite(c: Case) -> str:
    """What of a case's numbers is not finite, in words ("" if all are): σ0,
    the true errors, σ or joint covariance of the stations, or a point's σ
    or true error (a NaN pair is a point the case does not hold)."""
    what = []
    if not (math.isfinite(c.sigma0) and math.isfinite(c.sigma0_apriori)):
        what.append("σ0")
    if not np.all(np.isfinite(c.eo_error)):
        what.append("the stations' true errors")
    if not (np.all(np.isfinite(c.eo_std)) and np.all(np.isfinite(c.position_cov))):
        what.append("the stations' σ")
    pe, ps = np.isfinite(c.point_error), np.isfinite(c.point_std)
    if np.any(pe != ps) or np.any(np.isinf(c.point_error)) or np.any(np.isinf(c.point_std)):
        what.append("the points' σ or true errors")
    return ", ".join(what)


def _run_chunk(study: Study, cases: Sequence[int]) -> list[Case]:
    # One pinning for the whole chunk (run_case's own nests inside it).
    with _one_blas_thread():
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
        a serial run, bit for bit (every case is computed with one BLAS
        thread, here as in the workers; across machines of other CPUs the
        BLAS kernels, and so the last bits, may differ).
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
        from concurrent.futures.process import BrokenProcessPool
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
            except BrokenProcessPool as exc:
                pool.shutdown(wait=False, cancel_futures=True)
                raise SapgoError(f"a worker process died while running the cases (killed, or out of memory: "
                                 f"{len(results)} of {K} cases were done); try fewer --workers") from exc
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
    hides shows as ``mean z² ≫ 1``. The test is one-sided: slopes much
    smaller than predicted (``mean z² ≪ 1``) are no accumulation — σ there
    over-states the errors, which the coverage judges
    (:meth:`StudyResult.findings`).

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
        Upper tail of ``Σ z² ~ χ²(K)``: the probability of slopes this much
        larger than predicted if σ were right.
    cases : int
    consistent : bool
        False only when the true slopes are significantly larger than
        predicted: ``mean z² > 1`` and ``p_value < 0.01``.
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


@dataclass(frozen=True)
class Sigma0Test:
    """The χ² test of every converged case's computed σ0 against its a-priori
    value (:func:`sapgo.statistics.variance_factor_test`, two-sided at
    ``confidence``), counted over the cases.

    A converged case whose m0/σ0 lies far outside its interval is a case the
    weights do not describe (a model or data error, or a solution that is
    not the minimum on a weak block); its a posteriori σ, scaled by that m0,
    can "cover" anything.

    Attributes
    ----------
    cases : int
        Converged cases with redundancy > 0 (those tested).
    outside, above, below : int
        Of those, m0/σ0 outside its interval; above it; below it.
    median_ratio : float
        Median m0/σ0 over the tested cases (NaN if none).
    confidence : float
    p_value : float
        Probability of at least ``outside`` cases outside if every σ0 were
        right (each outside with probability ``1 − confidence``; binomial).
    """

    cases: int
    outside: int
    above: int
    below: int
    median_ratio: float
    confidence: float
    p_value: float

    @property
    def gross(self) -> bool:
        """Most tested cases outside their interval: σ0 itself refutes the
        weights, and no coverage can be read as σ covering the errors."""
        return self.cases > 0 and 2 * self.outside > self.cases

    @property
    def significant(self) -> bool:
        """More cases outside than chance explains (binomial p < 0.01)."""
        return self.cases > 0 and self.p_value < 0.01


@dataclass(frozen=True)
class Failure:
    """Cases that did not converge for one reason: one status and the
    engine's message for it.

    Attributes
    ----------
    status : str
        ``"failed"`` (the adjustment raised), ``"max_iterations"``,
        ``"diverging"``, ``"oscillating"``, ``"stalled"``.
    message : str
    cases : tuple of int
        The case numbers, ascending.
    """

    status: str
    message: str
    cases: tuple[int, ...]


@dataclass(frozen=True)
class Finding:
    """One sentence of the verdict.

    Attributes
    ----------
    level : {"finding", "warning"}
        ``"warning"``: σ fails, or something limits what the study shows.
    text : str
    """

    level: Literal["finding", "warning"]
    text: str


def _reasons(failures: Sequence[Failure]) -> str:
    """The failures in words, by status: count and the most frequent message."""
    by: dict[str, list[Failure]] = {}
    for f in failures:
        by.setdefault(f.status, []).append(f)
    parts = []
    for status, group in by.items():
        n = sum(len(f.cases) for f in group)
        top = max(group, key=lambda f: len(f.cases))  # the first of the most frequent
        more = len(group) - 1
        parts.append(f"{n} {status.replace('_', ' ')}: {top.message}"
                     + (f" (and {more} other message{'s' if more > 1 else ''})" if more else ""))
    return "; ".join(parts)


def _fractions(cov: Sequence[Coverage]) -> str:
    return "; ".join(f"{100 * c.observed:.1f} % within {c.k:g}σ against the law's {100 * c.expected:.1f} %"
                     for c in cov)


@dataclass
class StudyResult:
    """All cases of a study and the statistics over them.

    Statistics use the cases whose iteration converged by the study's
    stopping rule (``converged``); the others are counted and reported with
    their reasons (:meth:`failures`), not hidden.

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
    def impossible(self) -> bool:
        """Every case failed with an exception (status ``"failed"``: e.g. an
        incomplete datum): the study cannot be run as configured."""
        return bool(self.cases) and all(c.status == "failed" for c in self.cases)

    def nonfinite_cases(self) -> list[tuple[int, str]]:
        """Converged cases holding numbers that are not finite, as (case,
        what in words). :func:`run_case` gives such a case the status
        ``"non-finite"``, so this is empty unless the cases were made or
        changed otherwise; :meth:`findings` then judges nothing."""
        return [(c.case, why) for c in self.cases if c.status == "converged" and (why := _nonfinite(c))]

    def failures(self) -> list[Failure]:
        """The cases that did not converge, grouped by status and message, in
        the order of their first case."""
        groups: dict[tuple[str, str], list[int]] = {}
        for c in self.cases:
            if c.status != "converged":
                groups.setdefault((c.status, c.message), []).append(c.case)
        return [Failure(s, m, tuple(cs)) for (s, m), cs in groups.items()]

    @property
    def sigma0_ratio(self) -> np.ndarray:
        """m0/σ0 of every case, shape (K,) (NaN for failed cases)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.array([c.sigma0 / c.sigma0_apriori for c in self.cases], dtype=float)

    def sigma0_test(self, confidence: float = SIGMA0_CONFIDENCE) -> Sigma0Test:
        """χ² test of each converged case's σ0, counted (:class:`Sigma0Test`)."""
        alpha = 1.0 - confidence
        ratios, above, below = [], 0, 0
        for c in self.cases:
            if c.status != "converged" or c.redundancy <= 0:  # no redundancy: σ0 not estimable
                continue
            with np.errstate(all="ignore"):
                r = float(np.float64(c.sigma0) / np.float64(c.sigma0_apriori))
            if math.isnan(r):  # not testable; findings() says why (non-finite numbers)
                continue
            if r > 1e150:
                # Beyond every χ² interval; r² would overflow the test's arithmetic.
                ratios.append(r)
                above += 1
                continue
            t = variance_factor_test(c.sigma0, c.sigma0_apriori, c.redundancy, alpha=alpha)
            if t is None:
                continue
            ratios.append(r)
            above += r > t.high
            below += r < t.low
        n, out = len(ratios), above + below
        p = float(stats.binom.sf(out - 1, n, alpha)) if n else 1.0
        return Sigma0Test(n, int(out), int(above), int(below), float(np.median(ratios)) if n else math.nan,
                          confidence, p)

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
        with np.errstate(over="ignore"):  # squares beyond the float range: inf
            return nan_rms(self.eo("std") if which == "stations" else self.points("std"))

    def true_rms(self, which: Literal["stations", "points"] = "stations") -> np.ndarray:
        """RMS over converged cases of the true errors: (n, 6) or (m, 3)."""
        with np.errstate(over="ignore"):  # squares beyond the float range: inf
            return nan_rms(self.eo("error") if which == "stations" else self.points("error"))

    def correction_rms(self, which: Literal["stations", "points"] = "stations") -> np.ndarray:
        with np.errstate(over="ignore"):  # squares beyond the float range: inf
            return nan_rms(self.eo("correction") if which == "stations" else self.points("correction"))

    def overstatement(self) -> float:
        """Expected RMS over true RMS of the free station positions, pooled
        over converged cases, stations and X, Y, Z: 1 if σ is right; N > 1
        where σ over-states the true errors N×. NaN without free positions,
        inf when the true errors vanish."""
        e, s = self.eo("error")[:, :, :3], self.eo("std")[:, :, :3]
        ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
        if not ok.any():
            return math.nan
        with np.errstate(over="ignore"):
            true, expected = float(np.sqrt(np.mean(e[ok] ** 2))), float(np.sqrt(np.mean(s[ok] ** 2)))
        if not (math.isfinite(true) and math.isfinite(expected)):
            return math.nan  # squares beyond the float range: no ratio to state
        return expected / true if true > 0 else math.inf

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

    def station_coverage(self, confidence: float = 0.99) -> dict[int, list[Coverage]]:
        """Per free station (index), the coverage of its X_c, Y_c, Z_c true
        errors within 1σ, 2σ, 3σ over the converged cases (as
        :meth:`coverage` with ``station``, the cases stacked once)."""
        e, s = self.eo("error")[:, :, :3], self.eo("std")[:, :, :3]
        return {int(k): _clustered_coverage(e[:, k], s[:, k], confidence, self.dof) for k in self.free_stations}

    def nees(self) -> list[Nees]:
        """Per free station, the χ² test of its 3D position error."""
        ok = [c for c in self.cases if c.status == "converged"]
        out = []
        for k in self.free_stations:
            vals = []
            dof = 0
            for c in ok:
                C = c.position_cov[3 * k:3 * k + 3, 3 * k:3 * k + 3]
                e = c.eo_error[k, :3]
                free = np.diag(C) > 0
                if not free.any() or not (np.all(np.isfinite(C)) and np.all(np.isfinite(e))):
                    continue
                try:
                    with np.errstate(all="ignore"):
                        v = float(e[free] @ np.linalg.solve(C[np.ix_(free, free)], e[free]))
                except np.linalg.LinAlgError:  # a singular 3×3 block: no χ² for this case
                    continue
                if math.isfinite(v):
                    vals.append(v)
                    # Per-station components can be partly fixed; count the free ones.
                    dof += int(free.sum())
            if not vals:
                continue
            with np.errstate(over="ignore"):
                total = float(np.sum(vals))
            p = 2 * min(stats.chi2.cdf(total, dof), stats.chi2.sf(total, dof))
            out.append(Nees(self.truth.photo_ids[k], total / len(vals), float(p), len(vals), bool(p >= 0.01)))
        return out

    def trend(self) -> list[Trend]:
        """Per axis, the one-sided test of systematic error accumulation
        along the strip: true slopes larger than σ predicts."""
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
                if not x.any():  # every free station at one step: no slope
                    continue
                w = x / (x @ x)
                with np.errstate(over="ignore", invalid="ignore"):  # inf/NaN are dropped below
                    b.append(float(w @ c.eo_error[free, a]))
                    sb.append(float(np.sqrt(max(w @ C[np.ix_(free, free)] @ w, 0.0))))
            b, sb = np.array(b), np.array(sb)
            keep = np.isfinite(b) & np.isfinite(sb) & (sb > 0)
            if not keep.any():
                continue
            b, sb = b[keep], sb[keep]
            with np.errstate(over="ignore"):  # z² beyond the float range is inf: p = 0, inconsistent
                z2 = (b / sb) ** 2
                total, mean = float(z2.sum()), float(z2.mean())
                rms_b, rms_sb = float(np.sqrt(np.mean(b ** 2))), float(np.sqrt(np.mean(sb ** 2)))
            # Upper tail only: slopes smaller than predicted are no accumulation.
            p = float(stats.chi2.sf(total, z2.size))
            out.append(Trend(axis, rms_b, rms_sb, mean, p, int(z2.size), not (mean > 1.0 and p < 0.01)))
        return out

    # -- the verdict ------------------------------------------------------
    def findings(self) -> list[Finding]:
        """The verdict in words, the headline first.

        The headline is the first rung of this ladder that fails:

        1. no case converged (the reasons; no statistics); or a converged
           case holds numbers that are not finite (σ0, a true error, a σ: no
           statistics — σ is not judged);
        2. σ0 fails its χ² test in most converged cases — σ0 is N× the
           a-priori value, and σ is not judged to cover anything; the
           stations' σ exceed 10³ × the block's size (the block is not
           determined) or fall below 10⁻¹² × it (below the rounding of the
           coordinates) — σ is not judged either;
        3. σ under-covers the true errors: a station with too few within 3σ,
           or too few over all stations within 1σ, 2σ or 3σ;
        4. σ over-states them: too many within 1σ, 2σ or 3σ over all
           stations, and N = expected RMS / true RMS above 1 by more than its
           sampling error (3/√(2K)); too many within kσ with the RMS right is
           a lighter tail, said as a finding;
        5. else σ covers the true errors — within the intervals on both sides.

        Rungs 2–4 that fail after the first follow it; then the cases that
        did not converge and why, σ0 outside its interval in more cases than
        chance, Wong's test, the trend test, and the weak geometry the
        engine named (the free motion of a hinged block), converged or not.
        """
        K, k_ok = len(self.cases), self.n_converged
        fails = self.failures()
        # The block's free or weak motion, as the engine named it, converged
        # or not: it is often why a case did not converge.
        weak = [c for c in self.cases if c.geometry]
        weak_words = ([Finding("warning", f"weak geometry in {len(weak)} of {K} cases (case {weak[0].case}: "
                                          f"{weak[0].geometry})")] if weak else [])
        if not k_ok:
            what = "no case converged" + (" — the study is impossible as configured" if self.impossible else "")
            return [Finding("warning", f"{what}: {_reasons(fails)}; no statistics")] + weak_words
        unconverged = ([Finding("warning", f"{K - k_ok} of {K} cases did not converge — {_reasons(fails)}; the "
                                           f"statistics use the {k_ok} converged cases only")] if k_ok < K else [])
        # run_case demotes a converged case whose numbers overflowed; a result
        # put together otherwise may still hold one, and no statistic over an
        # inf or a NaN means anything.
        bad = self.nonfinite_cases()
        if bad:
            return [Finding("warning", f"{len(bad)} of {k_ok} converged cases hold numbers that are not finite "
                                       f"(case {bad[0][0]}: {bad[0][1]}): no statistics — σ is not judged to "
                                       "cover anything")] + unconverged + weak_words
        ids = self.truth.photo_ids
        head: list[Finding] = []
        s0 = self.sigma0_test()
        if s0.gross:
            r = s0.median_ratio
            cause = ("a model or data error, or weak geometry (a solution that is no minimum)" if r > 1 else
                     "the stated σ are far too pessimistic, or the observations are not independent")
            head.append(Finding("warning", f"σ0 is {r:.3g}× the a-priori value (median m0/σ0; outside its "
                                           f"{100 * s0.confidence:g} % χ² interval in {s0.outside} of {s0.cases} "
                                           f"converged cases): {cause} — σ is not judged to cover anything"))
        # σ beyond 10³ block sizes: the observations do not determine the
        # block, and errors of that size "covered" by σ of that size show
        # nothing (the bound of the input σ, SIGMA_RELATIVE).
        L = self.study.config.size
        sd = self.eo("std")[:, :, :3]            # every converged case's σ, not an RMS that under- or overflows
        free_pos = sd[np.isfinite(sd) & (sd > 0)]
        largest = float(np.max(free_pos, initial=0.0))
        smallest = float(np.min(free_pos, initial=math.inf))
        if largest > SIGMA_RELATIVE[1] * L:
            head.append(Finding("warning", f"σ of the station positions reach {largest:.3g} m, {largest / L:.3g}× "
                                           f"the block's size of {L:.3g} m: the observations do not determine the "
                                           "block — σ is not judged to cover anything"))
        elif smallest < SIGMA_RELATIVE[0] * L:
            head.append(Finding("warning", f"σ of the station positions go down to {smallest:.3g} m, less than "
                                           f"{SIGMA_RELATIVE[0]:g}× the block's size of {L:.3g} m: finer than the "
                                           "rounding of its coordinates — σ is not judged to cover anything"))
        pooled = self.coverage()
        fs = self.free_stations
        under_st: list[str] = []
        under: list[Coverage] = []
        if not pooled or not pooled[0].count:
            head.append(Finding("finding", "no free station position: nothing for σ to cover"))
        else:
            by_station = self.station_coverage()
            # Too few within 3σ at a station, beyond the interval of this many cases.
            under_st = [ids[k] for k, cov in by_station.items() if cov[2].high < cov[2].expected]
            under = [c for c in pooled if c.high < c.expected]
            over = [c for c in pooled if c.low > c.expected]
            if under_st or under:
                words = (f"σ does NOT cover the true errors of stations {', '.join(under_st)} (fewer than 99 % "
                         f"within 3σ)" if under_st else "σ does NOT cover the true errors of the stations")
                if under:
                    words += f"; over all stations {_fractions(under)}"
                head.append(Finding("warning", words))
            n_over = self.overstatement()
            # σ over-states only if the RMS ratio says so beyond its own
            # sampling error (relative ≈ 1/√(2K), K cases as independent
            # clusters); more within 3σ than the law with the RMS right is a
            # tail lighter than normal, not σ too large.
            over_rms = bool(n_over > 1.0 + 3.0 / math.sqrt(2.0 * k_ok))
            if over and over_rms:
                head.append(Finding("warning", f"σ over-states the errors {n_over:.3g}× (expected RMS {n_over:.3g}× "
                                               f"the true RMS of the station positions; {_fractions(over)})"))
            if not head:
                head.append(Finding("finding", f"σ covers the true errors of every station (the fractions within "
                                               f"1σ, 2σ and 3σ agree with the law, neither fewer nor more, to the "
                                               f"intervals of {k_ok} cases)" if not over else
                                    f"σ covers the true errors of every station (expected RMS {n_over:.3g}× the "
                                    f"true RMS; none fewer within 1σ, 2σ, 3σ than the law, to the intervals of "
                                    f"{k_ok} cases)"))
                if over:
                    head.append(Finding("finding", f"the errors' tails are lighter than the law's: {_fractions(over)}, "
                                                   f"with σ matching the true RMS"))
        out = head[:1] + unconverged + head[1:]
        if s0.significant and not s0.gross:
            out.append(Finding("warning", f"m0/σ0 outside its {100 * s0.confidence:g} % χ² interval in {s0.outside} "
                                          f"of {s0.cases} converged cases ({s0.above} above, {s0.below} below; "
                                          f"{100 * (1 - s0.confidence):g} % expected by chance)"))
        flag = self.flagged_fraction()
        flagged = [ids[k] for k in fs if np.nanmax(flag[k, :3]) > 0.5]
        # Did Wong's test (last correction > σ) see what the true errors show?
        if under_st:
            miss = [s for s in under_st if s not in flagged]
            out.append(Finding("warning", f"Wong's validity test (last correction > σ) did not fire in most cases "
                                          f"for stations {', '.join(miss)}: σ fails undetected") if miss else
                       Finding("finding", "Wong's validity test fired (last correction > σ in most cases) at every "
                                          "such station"))
        elif under:
            out.append(Finding("warning", "Wong's validity test (last correction > σ) did not fire in most cases "
                                          "at any station: σ fails undetected") if not flagged else
                       Finding("finding", f"Wong's validity test fired (last correction > σ in most cases) at "
                                          f"stations {', '.join(flagged)}"))
        elif flagged:
            out.append(Finding("finding", f"last corrections exceed σ in most cases at stations {', '.join(flagged)}, "
                                          f"yet the true errors show no σ too small there"))
        for t in self.trend():
            if not t.consistent:
                out.append(Finding("warning", f"systematic accumulation along the strip in {t.axis}: true slopes "
                                              f"{t.slope_rms:.3g} m/station RMS against {t.predicted_rms:.3g} "
                                              f"predicted (mean z² {t.mean_z2:.2f}, p = {t.p_value:.2g})"))
        return out + weak_words

    def verdict(self) -> list[str]:
        """:meth:`findings` as sentences, the headline first."""
        return [f.text for f in self.findings()]

    @property
    def headline(self) -> str:
        """The first sentence of the verdict: the first rung that fails."""
        return self.findings()[0].text


def cases_table(result: StudyResult) -> tuple[list[str], list[list]]:
    """All cases' raw numbers, one row per case, station and component (with
    the status and the engine's message, so a case that did not converge
    says why)."""
    comps = ("X_c", "Y_c", "Z_c", "omega", "phi", "kappa")
    header = ["case", "status", "message", "iterations", "sigma0", "sigma0_apriori", "station", "component",
              "true_error", "std", "last_correction", "flagged"]
    rows = []
    for c in result.cases:
        for k, sid in enumerate(result.truth.photo_ids):
            for j, comp in enumerate(comps):
                rows.append([c.case, c.status, c.message, c.iterations, c.sigma0, c.sigma0_apriori, sid, comp,
                             c.eo_error[k, j], c.eo_std[k, j], c.eo_correction[k, j], bool(c.eo_flagged[k, j])])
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


__all__ = ["AXES", "Case", "Failure", "Finding", "Nees", "SIGMA0_CONFIDENCE", "STOP_RULES", "Sigma0Test", "Study",
           "StudyResult", "Trend", "cases_table", "points_table", "run_case", "run_study"]
