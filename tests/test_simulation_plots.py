"""Plots of Monte Carlo studies (sapgo.io.simulation_plots): every function
returns a 990 × 770 PNG, draws failed cases and fixed stations without a
warning, and says how to install matplotlib when it is missing."""

from __future__ import annotations

import dataclasses
import io
import math
import sys

import numpy as np
import pytest

from sapgo.errors import SapgoError
from sapgo.io import simulation_plots as sp
from sapgo.simulate import apollo15_strip, apollo15_study, cantilever_study, control_effectiveness, run_study

# A warning (empty slice, division by a zero σ, missing glyph) is a failure.
pytestmark = pytest.mark.filterwarnings("error")

SIZE = (770, 990)  # rows, columns: 7 × 9 inches at 110 dpi
needs_matplotlib = pytest.mark.skipif(not sp.available(), reason="matplotlib is not installed")


@pytest.fixture(scope="module")
def apollo():
    return run_study(apollo15_study("all", 0.5, cases=6, seed=3), workers=1)


@pytest.fixture(scope="module")
def cantilever():
    return run_study(cantilever_study(cases=4), workers=1)


@pytest.fixture(scope="module")
def effectiveness():
    return control_effectiveness(cases=1, sigma_v=(0.5,))


def _failed(case):
    """The case as run_case returns it when the adjustment raised."""
    n, m = case.eo_error.shape[0], case.point_error.shape[0]
    nan6, nan3 = np.full((n, 6), np.nan), np.full((m, 3), np.nan)
    return dataclasses.replace(case, status="failed", message="simulated failure", iterations=0, sigma0=math.nan,
                               sigma0_apriori=math.nan, redundancy=0, history_sigma0=np.array([math.nan]),
                               history_ratio=np.array([math.nan]), eo_error=nan6, eo_std=nan6.copy(),
                               eo_correction=nan6.copy(), eo_flagged=np.zeros((n, 6), bool),
                               position_cov=np.full((3 * n, 3 * n), np.nan), point_error=nan3,
                               point_std=nan3.copy(), point_correction=nan3.copy())


def _check_png(data: bytes) -> None:
    import matplotlib.image

    assert isinstance(data, bytes)
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    img = matplotlib.image.imread(io.BytesIO(data), format="png")
    assert img.shape[:2] == SIZE


@needs_matplotlib
def test_available():
    assert sp.available() is True


@needs_matplotlib
@pytest.mark.parametrize("draw", [sp.station_errors_png, sp.centre_points_png, sp.normalized_errors_png,
                                  sp.iterations_png])
@pytest.mark.parametrize("which", ["apollo", "cantilever"])
def test_study_plots(draw, which, request):
    _check_png(draw(request.getfixturevalue(which)))


@needs_matplotlib
def test_control_effectiveness_png(effectiveness):
    _check_png(sp.control_effectiveness_png(effectiveness, 0))
    _check_png(sp.control_effectiveness_png(effectiveness, -1))
    with pytest.raises(ValueError, match="sigma_v_index"):
        sp.control_effectiveness_png(effectiveness, 1)


@needs_matplotlib
def test_cases_argument(apollo):
    # More cases asked for than there are: all are drawn.
    _check_png(sp.centre_points_png(apollo, cases=50))
    with pytest.raises(ValueError, match="cases"):
        sp.iterations_png(apollo, cases=-1)


@needs_matplotlib
def test_failed_case_still_plots(apollo):
    cases = list(apollo.cases)
    cases[1] = _failed(cases[1])
    bad = dataclasses.replace(apollo, cases=cases)
    assert bad.n_converged == len(cases) - 1
    for draw in (sp.station_errors_png, sp.centre_points_png, sp.normalized_errors_png, sp.iterations_png):
        _check_png(draw(bad))


@needs_matplotlib
def test_no_converged_case_still_plots(cantilever):
    bad = dataclasses.replace(cantilever, cases=[_failed(c) for c in cantilever.cases])
    assert bad.n_converged == 0
    for draw in (sp.station_errors_png, sp.centre_points_png, sp.normalized_errors_png, sp.iterations_png):
        _check_png(draw(bad))


@needs_matplotlib
def test_unconverged_study_plots():
    # Every case stopped by the iteration cap: drawn, marked, no statistics.
    capped = run_study(dataclasses.replace(cantilever_study(cases=2), max_iterations=1), workers=1)
    assert capped.n_converged == 0 and {c.status for c in capped.cases} == {"max_iterations"}
    for draw in (sp.station_errors_png, sp.centre_points_png, sp.normalized_errors_png, sp.iterations_png):
        _check_png(draw(capped))


@needs_matplotlib
def test_iterations_under_the_seeds_rule(cantilever):
    seeds = dataclasses.replace(cantilever, study=dataclasses.replace(cantilever.study, stop="wong1974"))
    assert sp.iterations_png(seeds) != sp.iterations_png(cantilever)  # the rule drawn is the study's
    _check_png(sp.iterations_png(seeds))


def test_rms_matches_study_result(cantilever):
    # The plots' warning-free RMS is StudyResult's, fixed stations (σ = 0) included.
    np.testing.assert_array_equal(sp._rms(cantilever.eo("std")), cantilever.expected_rms())
    np.testing.assert_array_equal(sp._rms(cantilever.points("error")), cantilever.true_rms("points"))
    assert np.all(np.isnan(sp._rms(np.full((3, 2), np.nan))))
    assert np.all(np.isnan(sp._rms(np.zeros((0, 2)))))


def test_without_matplotlib(monkeypatch, apollo, effectiveness):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert sp.available() is False
    for call in (lambda: sp.station_errors_png(apollo), lambda: sp.centre_points_png(apollo),
                 lambda: sp.normalized_errors_png(apollo), lambda: sp.iterations_png(apollo),
                 lambda: sp.control_effectiveness_png(effectiveness, 0)):
        with pytest.raises(SapgoError, match="pip install"):
            call()


@needs_matplotlib
def test_threads_draw_the_same_bytes(cantilever):
    # Own Figure and canvas per call: no shared pyplot state between threads.
    from concurrent.futures import ThreadPoolExecutor

    serial = sp.iterations_png(cantilever)
    with ThreadPoolExecutor(2) as pool:
        assert list(pool.map(sp.iterations_png, [cantilever] * 2)) == [serial] * 2


@needs_matplotlib
def test_block_of_strips():
    # Two strips: lines break between them; the tick labels follow the photos.
    config = dataclasses.replace(apollo15_strip(), photos_per_strip=6, strips=2)
    result = run_study(cantilever_study(cases=2, config=config), workers=1)
    assert len(set(result.truth.strip)) == 2
    _check_png(sp.station_errors_png(result))
