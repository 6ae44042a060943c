"""NIST StRD nonlinear regression: acceptance tests of ``sapgo.lsq``.

All 27 datasets from both NIST starting points are adjusted with unit weights
(σ = 1, σ0 = 1) by Levenberg–Marquardt, and the results are compared with the
certified values:

* parameters to 6 significant digits (relative 1e-6);
* standard deviations, i.e. the a posteriori ``m0² N⁻¹``, to relative 1e-5;
* residual sum of squares (``result.cost``) and residual standard deviation
  (``result.sigma0``) to relative 1e-6.

Lanczos1 is the one exception to the last two: its certified RSS is 1.4e-25,
so its residuals (~8e-14) are a few hundred ulps of the responses (~2.5) and a
double-precision evaluation of the model carries only about 3 digits of them;
its RSS, residual sd and standard deviations are checked to 1e-2 instead.

The datasets are read from ``shared/data/nist-strd`` beside the repository
(:data:`nist_strd.DATA_DIR`); without that folder the module is skipped.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from nist_strd import DATA_DIR, ERRATA, MODELS, NAMES, build_problem, load, read_dat, same_equation
from sapgo.errors import RankDeficiencyError
from sapgo.lsq import solve

if not DATA_DIR.is_dir():
    pytest.skip(f"NIST StRD data not found at {DATA_DIR} (expected ../shared/data/nist-strd "
                "beside the repository root)", allow_module_level=True)

PARAM_RTOL = 1e-6
SD_RTOL = 1e-5
FIT_RTOL = 1e-6  # residual sum of squares and residual standard deviation
#: Rounding-limited datasets: (sd rtol, RSS and residual-sd rtol). See the module docstring.
LOOSE = {"Lanczos1": (1e-2, 1e-2)}

LM = dict(method="levenberg-marquardt", correction_tol=1e-10, max_iterations=10_000)

#: Starting points the engine's Levenberg–Marquardt does not get from. Both were
#: tried with 10 000 iterations and with plain Gauss–Newton (which fails at once).
#: In both the first, nearly undamped, step runs a rate constant so far that its
#: exponential underflows at every x > 0: the Jacobian column of that parameter
#: becomes exactly zero, the cost is flat in it, and no descent method can come
#: back; the engine then (rightly) reports the parameter as undetermined.
UNREACHED = {
    ("BoxBOD", 1): "from b = (1, 1) the first LM step takes b2 to 109 (exp(-b2·x) ≈ 1e-48 at x ≥ 1), "
                   "the model degenerates to the constant b1 and the next step sends b2 to 1e46, "
                   "where its Jacobian column is exactly zero (MINPACK's lmder fails here too)",
    ("MGH17", 1): "at b4 = 1, b5 = 2 the Jacobian is already singular to 3e-14 (exp(-x·b4), exp(-x·b5) "
                  "vanish for x ≥ 10, so b2 and b3 only see x = 0); the first LM step takes b5 from 2 "
                  "to 1.6e4, where exp(-x·b5) underflows for every x > 0 and the b5 column is exactly zero",
}


@lru_cache(maxsize=None)
def _nist(name: str):
    return load(name)


def _cases():
    for name in NAMES:
        for start in (1, 2):
            marks = []
            if (name, start) in UNREACHED:
                marks.append(pytest.mark.xfail(strict=True, raises=RankDeficiencyError,
                                               reason=UNREACHED[(name, start)]))
            yield pytest.param(name, start, id=f"{name}-start{start}", marks=marks)


def _assert_rel(actual, certified, rtol, what):
    """Relative agreement; absolute (to rtol) where the certified value is 0."""
    actual, certified = np.atleast_1d(actual), np.atleast_1d(certified)
    scale = np.where(certified != 0, np.abs(certified), 1.0)
    err = np.abs(actual - certified) / scale
    assert np.all(err <= rtol), (f"{what}: worst relative error {err.max():.2e} > {rtol:g} "
                                 f"(got {actual.tolist()}, certified {certified.tolist()})")


# -- the data themselves -----------------------------------------------------------

def test_all_27_datasets_present():
    assert len(NAMES) == 27
    missing = [n for n in NAMES if not (DATA_DIR / f"{n}.dat").is_file()]
    assert not missing, f"missing from {DATA_DIR}: {missing}"


@pytest.mark.parametrize("name", NAMES)
def test_file_is_consistent(name):
    """The reader, the model function and the certified numbers agree."""
    nist = _nist(name)
    assert same_equation(nist.model_text, MODELS[name][0]), nist.model_text
    assert nist.dof == nist.n_observations - nist.n_parameters
    assert np.all(nist.certified_sd > 0)
    _assert_rel(nist.residual_sd, np.sqrt(nist.rss / nist.dof), 1e-9, "residual sd vs sqrt(RSS/dof)")
    if name != "Lanczos1":  # its 11-digit certified values leave residuals far above its RSS
        r = MODELS[name][1](nist.certified, nist.x) - nist.response
        _assert_rel(r @ r, nist.rss, 1e-8, "RSS at the certified values")
    if name == "Nelson":
        assert nist.x.shape == (128, 2)
    else:
        assert nist.x.shape == (nist.n_observations,)


@pytest.mark.parametrize("erratum", ERRATA, ids=lambda e: e.name)
def test_errata_are_what_the_file_implies(erratum):
    raw = read_dat(DATA_DIR / f"{erratum.name}.dat")
    fixed = _nist(erratum.name)
    if erratum.what == "certified b1":
        f = MODELS[erratum.name][1]
        r = f(fixed.certified, fixed.x) - fixed.response
        _assert_rel(r @ r, fixed.rss, 1e-8, "RSS at the corrected values")
        if raw.certified[0] == erratum.printed:
            r = f(raw.certified, raw.x) - raw.response
            assert abs(r @ r - raw.rss) > 1.0 * raw.rss  # the printed value is far off
    else:
        assert fixed.dof == fixed.n_observations - fixed.n_parameters == erratum.corrected
        _assert_rel(fixed.residual_sd ** 2 * erratum.corrected, fixed.rss, 1e-9, "RSS = sd² · (n − p)")


# -- the adjustment --------------------------------------------------------------------

@pytest.mark.parametrize(("name", "start"), list(_cases()))
def test_levenberg_marquardt_reproduces_certified_values(name, start):
    nist = _nist(name)
    res = solve(build_problem(nist, start), **LM)
    assert res.converged, res.message
    assert res.redundancy == nist.dof
    sd_rtol, fit_rtol = LOOSE.get(name, (SD_RTOL, FIT_RTOL))
    _assert_rel(res.values["b"][0], nist.certified, PARAM_RTOL, "parameters")
    _assert_rel(res.std("b", scale="a posteriori")[0], nist.certified_sd, sd_rtol, "standard deviations")
    _assert_rel(res.cost, nist.rss, fit_rtol, "residual sum of squares")
    _assert_rel(res.sigma0, nist.residual_sd, fit_rtol, "residual standard deviation")


#: NIST's "lower level of difficulty" datasets.
LOWER = ["Misra1a", "Chwirut2", "Chwirut1", "Lanczos3", "Gauss1", "Gauss2", "DanWood", "Misra1b"]


def test_lower_difficulty_set():
    assert [n for n in NAMES if _nist(n).difficulty == "lower"] == LOWER


@pytest.mark.parametrize("name", LOWER)
def test_gauss_newton_from_start2_on_lower_difficulty(name):
    """Undamped Gauss–Newton, every correction applied, gets the same answer."""
    nist = _nist(name)
    gn = solve(build_problem(nist, 2), method="gauss-newton",
               correction_tol=1e-10, max_iterations=100)
    assert gn.converged, gn.message
    assert all(it.damping == 0.0 for it in gn.history)
    _assert_rel(gn.values["b"][0], nist.certified, PARAM_RTOL, "parameters")
    _assert_rel(gn.std("b")[0], nist.certified_sd, SD_RTOL, "standard deviations")
    _assert_rel(gn.cost, nist.rss, FIT_RTOL, "residual sum of squares")
    _assert_rel(gn.sigma0, nist.residual_sd, FIT_RTOL, "residual standard deviation")
    lm = solve(build_problem(nist, 2), **LM)
    _assert_rel(gn.values["b"][0], lm.values["b"][0], PARAM_RTOL, "Gauss–Newton vs Levenberg–Marquardt")
