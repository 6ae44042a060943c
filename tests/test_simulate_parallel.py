"""Monte Carlo studies (sapgo.simulate.run_study) give the same numbers, bit
for bit and in case order, whatever the executor: serially, on a local process
pool, and on a Dask cluster (through a client or a scheduler address, in
worker processes or in threads of this one) — on the Apollo strip and on a
weak multi-strip block, where a multi-threaded BLAS in the serial run used to
change σ0, iterations and status; an unreachable scheduler is a SapgoError; a
case is a function of (seed, case) alone and runs with one BLAS thread."""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np
import pytest

from sapgo.errors import SapgoError
from sapgo.simulate import (Case, FlightConfiguration, ObservationErrors, Study, apollo15_study, run_case,
                            run_study)
from sapgo.simulate import _study
from sapgo.simulate._study import _THREAD_VARS

ARRAYS = ("eo_error", "eo_std", "eo_correction", "eo_flagged", "position_cov", "point_error", "point_std",
          "point_correction", "history_sigma0", "history_ratio")
SCALARS = ("case", "status", "message", "iterations", "sigma0", "sigma0_apriori", "redundancy", "geometry")
CASES, SEED = 8, 11


def test_fields_are_all_compared():
    # A field added to Case must be added here, or it escapes the comparison.
    assert {f.name for f in dataclasses.fields(Case)} == set(ARRAYS) | set(SCALARS)


def assert_same_case(a: Case, b: Case, label: str) -> None:
    """Equal bit for bit: values (NaN where NaN), dtype, shape and bytes."""
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        where = f"{label}: case {a.case} {name}"
        assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}"
        assert np.array_equal(x, y, equal_nan=True), f"{where} differs (max |Δ| {np.nanmax(np.abs(x - y))})"
        assert x.tobytes() == y.tobytes(), f"{where}: same values, different bits (signed zero or NaN payload)"
    for name in SCALARS:
        x, y = getattr(a, name), getattr(b, name)
        assert type(x) is type(y), f"{label}: case {a.case} {name}: {type(x).__name__} vs {type(y).__name__}"
        if isinstance(x, float):
            assert np.float64(x).tobytes() == np.float64(y).tobytes(), f"{label}: case {a.case} {name}: {x!r} vs {y!r}"
        else:
            assert x == y, f"{label}: case {a.case} {name}: {x!r} vs {y!r}"


def assert_same_study(reference, other, label: str) -> None:
    assert [c.case for c in other.cases] == list(range(len(reference.cases))), f"{label}: cases out of order"
    for a, b in zip(reference.cases, other.cases):
        assert_same_case(a, b, label)


@pytest.fixture(scope="module")
def study():
    return apollo15_study("all", 0.5, cases=CASES, seed=SEED)


@pytest.fixture(scope="module")
def serial(study):
    result = run_study(study, workers=1, progress=False)
    assert [c.case for c in result.cases] == list(range(CASES))
    # Not a vacuous comparison: the cases converged and differ from one another.
    assert result.n_converged == CASES
    assert not np.array_equal(result.cases[0].eo_error, result.cases[1].eo_error)
    return result


def test_process_pool_matches_serial(study, serial):
    env = {v: os.environ.get(v) for v in _THREAD_VARS}
    pooled = run_study(study, workers=2, progress=False)
    assert_same_study(serial, pooled, "process pool (2 workers)")
    # The one-BLAS-thread setting is for the children only.
    assert {v: os.environ.get(v) for v in _THREAD_VARS} == env


def test_dask_matches_serial(study, serial):
    distributed = pytest.importorskip("distributed", reason="the Dask executor needs the 'distributed' package")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            on_client = run_study(study, client=client, progress=False)
            # run_study leaves a client it was given open.
            assert client.status == "running"
        on_address = run_study(study, scheduler=cluster.scheduler_address, progress=False)
    assert_same_study(serial, on_client, "Dask, client=")
    assert_same_study(serial, on_address, "Dask, scheduler=")


def test_unreachable_scheduler_is_a_sapgo_error(study, monkeypatch):
    distributed = pytest.importorskip("distributed", reason="the Dask executor needs the 'distributed' package")
    # run_study lets Dask wait its connect timeout (30 s by default);
    # the same failure, in 2 s.

    class QuickClient(distributed.Client):
        def __init__(self, *args, timeout=None, **kwargs):
            super().__init__(*args, timeout=2, **kwargs)

    monkeypatch.setattr(distributed, "Client", QuickClient)
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens there
    t0 = time.perf_counter()
    with pytest.raises(SapgoError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9") as info:
        run_study(study, scheduler=address, progress=False)
    assert time.perf_counter() - t0 < 20
    assert isinstance(info.value.__cause__, OSError)


def test_case_is_reproducible(study):
    assert_same_case(run_case(study, 3), run_case(study, 3), "run_case twice")


def test_case_does_not_depend_on_study_size(study):
    smaller = dataclasses.replace(study, cases=5)
    assert smaller.seed == study.seed == SEED
    assert_same_case(run_case(study, 3), run_case(smaller, 3), "case 3 of 8 vs of 5")
    # And within run_study too.
    assert_same_case(run_study(study, workers=1, progress=False).cases[3],
                     run_study(smaller, workers=1, progress=False).cases[3], "run_study, 8 vs 5 cases")
    # Another seed, other errors.
    other = run_case(dataclasses.replace(study, seed=SEED + 1), 3)
    assert not np.array_equal(other.eo_error, run_case(study, 3).eo_error)
    assert not math.isnan(other.sigma0)


# ---------------------------------------------------------------------------
# a weak block of five strips, and the BLAS threads


@pytest.fixture
def two_blas_threads():
    """This process's BLAS at two threads outside the cases (as a serial run
    on any multi-core machine), so that a case not pinned to one thread would
    sum in another order than a pool worker's."""
    controls = _study._blas_controls()
    saved = [get() for get, _ in controls]
    for _, set_ in controls:
        set_(2)
    yield controls
    for (_, set_), n in zip(controls, saved):
        set_(n)


@pytest.fixture(scope="module")
def block_study():
    # 5 strips of 5 photos, a 3 × 3 pattern, 30 % side overlap, four corner
    # control points: strips joined by few points, a weak block on which the
    # iteration amplifies last-bit differences (serially with two BLAS
    # threads against one in the workers: other σ0, iterations and status).
    config = FlightConfiguration(focal_length=0.153, format_size=0.23, altitude=1500.0, photos_per_strip=5,
                                 strips=5, side_overlap=0.3, grid=3)
    return Study(config, ObservationErrors(image_sigma=5e-6, control="corners", fixed_photos=()), cases=4, seed=0,
                 name="5 × 5 block")


def test_multi_strip_block_pool_matches_serial(block_study, two_blas_threads):
    serial = run_study(block_study, workers=1, progress=False)
    # Not vacuous: the cases iterated and differ from one another.
    assert all(c.iterations > 1 for c in serial.cases)
    assert len({c.sigma0 for c in serial.cases}) == len(serial.cases)
    pooled = run_study(block_study, workers=2, progress=False)
    assert_same_study(serial, pooled, "5 × 5 block, process pool (2 workers)")
    if two_blas_threads:
        assert _study._blas_threads() == [2] * len(two_blas_threads)  # restored after the study


def test_multi_strip_block_dask_threads_match_serial(block_study, two_blas_threads):
    """Dask workers that are threads of this process: no environment sets
    their BLAS threads, the cases pin it themselves (concurrently)."""
    distributed = pytest.importorskip("distributed", reason="the Dask executor needs the 'distributed' package")
    serial = run_study(block_study, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            threaded = run_study(block_study, client=client, progress=False)
    assert_same_study(serial, threaded, "5 × 5 block, Dask threads")


def test_case_runs_with_one_blas_thread(monkeypatch, two_blas_threads):
    if not two_blas_threads:
        pytest.skip("no BLAS thread control found in this process (not Linux, or an unknown BLAS)")
    seen = []
    real = _study.adjust

    def adjust(*args, **kwargs):
        seen.append(_study._blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(_study, "adjust", adjust)
    run_case(apollo15_study("all", 0.5, cases=1, seed=SEED), 0)
    assert seen == [[1] * len(two_blas_threads)]
    assert _study._blas_threads() == [2] * len(two_blas_threads)
    # Nested and concurrent pinnings undo only when the last one leaves.
    with _study._one_blas_thread():
        with _study._one_blas_thread():
            assert _study._blas_threads() == [1] * len(two_blas_threads)
        assert _study._blas_threads() == [1] * len(two_blas_threads)
    assert _study._blas_threads() == [2] * len(two_blas_threads)
