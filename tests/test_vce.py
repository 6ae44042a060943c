"""Variance-component estimation (:mod:`sapgo.statistics._vce`).

Checked against brute-force dense computations (redundancy shares, the Helmert
matrix), the closed form of a levelling loop, a Monte Carlo simulation with
known true factors (bias, σ of the estimates, size and power of the test of
f = 1), a real Krumm network (fixed and free datum), and a Schur-eliminated
bundle (the simulated Apollo 15 strip) against the same problem solved densely.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from sapgo.errors import InputError, SapgoError
from sapgo.lsq import ObservationGroup, Problem, solve
from sapgo.observations import height_difference_group
from sapgo.statistics import variance_factor_test
from sapgo.statistics import _vce
from sapgo.statistics._vce import VarianceComponents, variance_components

KRUMM = Path("/work/shared/data/krumm-networks")


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def linear_group(name: str, X: np.ndarray, y: np.ndarray, cov: np.ndarray, set_name: str = "beta"
                 ) -> ObservationGroup:
    """Members observe ``X[i] @ beta`` (X: (n, m, p), y: (n, m), cov: (n, m, m))."""
    n, m, _ = X.shape

    def model(b):
        return np.einsum("nij,nj->ni", X, b), [X]

    return ObservationGroup(name, y, cov, [(set_name, np.zeros(n, dtype=int))], model,
                            [f"{name}{i}" for i in range(n)], tuple(f"y{j}" for j in range(m)))


def regression(rng: np.random.Generator, true_f, n: int = 40, p: int = 3, sigma: float = 1.0,
               design_seed: int = 1) -> Problem:
    """One scalar group per entry of ``true_f`` (stated σ = ``sigma``, true σ
    = √f · sigma), all observing the same p coefficients; the design is fixed
    (``design_seed``) so that cases differ only by their errors."""
    drng = np.random.default_rng(design_seed)
    beta = np.arange(1.0, p + 1.0)
    prob = Problem()
    prob.add_parameters("beta", np.zeros((1, p)))
    for k, f in enumerate(true_f):
        X = np.concatenate([np.ones((n, 1)), drng.uniform(-1, 1, (n, p - 1))], axis=1)[:, None, :]
        y = X[:, 0] @ beta + rng.normal(0.0, np.sqrt(f) * sigma, n)
        prob.add_observations(linear_group(f"g{k}", X, y[:, None], np.full((n, 1, 1), sigma ** 2)))
    return prob


def dense_whitened(problem: Problem, values: dict) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Whitened residuals and Jacobian assembled by hand, and each group's rows."""
    e, J, rows, row = [], [], [], 0
    for g in problem.groups:
        gathered = [values[s][idx] for s, idx in g.uses]
        pred, jacs = g.model(*gathered)
        n, m = g.observed.shape
        e.append(np.einsum("nij,nj->ni", g.whitener, pred - g.observed).ravel())
        J.append(np.einsum("nij,njk->nik", g.whitener, jacs[0]).reshape(n * m, -1))
        rows.append(np.arange(row, row + n * m))
        row += n * m
    return np.concatenate(e), np.concatenate(J), rows


def correlated_problem(seed: int = 3) -> Problem:
    """Three groups of a 4-parameter linear model, one with correlated
    2-component members, with different stated σ."""
    rng = np.random.default_rng(seed)
    p = 4
    prob = Problem(sigma0=0.01)
    prob.add_parameters("beta", np.zeros((1, p)))
    beta = rng.normal(size=p)
    X1 = rng.normal(size=(12, 1, p))
    prob.add_observations(linear_group("a", X1, X1[:, 0] @ beta[:, None] + rng.normal(0, 0.01, (12, 1)),
                                       np.full((12, 1, 1), 0.01 ** 2)))
    X2 = rng.normal(size=(7, 2, p))
    C = np.array([[4.0, 1.5], [1.5, 2.0]]) * 1e-4
    y2 = np.einsum("nij,j->ni", X2, beta) + rng.multivariate_normal([0, 0], C, 7)
    prob.add_observations(linear_group("b", X2, y2, np.broadcast_to(C, (7, 2, 2)).copy()))
    X3 = rng.normal(size=(5, 1, p))
    prob.add_observations(linear_group("c", X3, X3[:, 0] @ beta[:, None] + rng.normal(0, 0.05, (5, 1)),
                                       np.full((5, 1, 1), 0.02 ** 2)))
    return prob


# ---------------------------------------------------------------------------
# 1. brute force and closed forms
# ---------------------------------------------------------------------------

def test_foerstner_redundancy_shares_equal_brute_force():
    prob = correlated_problem()
    v = variance_components(prob, max_iterations=1)
    # The first estimate is made at the stated weights, i.e. from solve(prob).
    ref = solve(prob.copy())
    e, J, rows = dense_whitened(prob, ref.values)
    R = np.eye(J.shape[0]) - J @ np.linalg.solve(J.T @ J, J.T)
    # Redundancy numbers of correlated members are diag(L R L⁻¹), not diag R;
    # the per-group sums agree (trace), which is what r_k must equal.
    Linv = np.zeros_like(R)
    for g, rw in zip(prob.groups, rows):
        n, m = g.observed.shape
        for i in range(n):
            Linv[rw[i * m:(i + 1) * m][:, None], rw[i * m:(i + 1) * m]] = g.whitener[i]
    rn = np.diag(np.linalg.inv(Linv) @ R @ Linv)
    r_brute = np.array([rn[rw].sum() for rw in rows])
    np.testing.assert_allclose([c.redundancy for c in v], r_brute, rtol=1e-10)
    assert abs(r_brute.sum() - ref.redundancy) < 1e-10
    q = np.array([e[rw] @ e[rw] for rw in rows])
    np.testing.assert_allclose(v.history[1], q / r_brute, rtol=1e-9)
    # The stated covariances enter q_k: with σ0 = 0.01 the factor is still
    # relative to the covariances, not to σ0.
    np.testing.assert_allclose([c.quadratic_form for c in v], q, rtol=1e-9)


def test_helmert_matrix_equals_explicit_traces():
    prob = correlated_problem()
    v = variance_components(prob, method="helmert", max_iterations=1)
    ref = solve(prob.copy())
    e, J, rows = dense_whitened(prob, ref.values)
    Ninv = np.linalg.inv(J.T @ J)
    Nk = [J[rw].T @ J[rw] for rw in rows]
    K = len(rows)
    H = np.empty((K, K))
    for k in range(K):
        for l in range(K):
            H[k, l] = np.trace(Ninv @ Nk[k] @ Ninv @ Nk[l])
        H[k, k] += rows[k].size - 2 * np.trace(Ninv @ Nk[k])
    np.testing.assert_allclose(v.helmert_matrix, H, rtol=1e-9, atol=1e-12)
    q = np.array([e[rw] @ e[rw] for rw in rows])
    np.testing.assert_allclose(v.history[1], np.linalg.solve(H, q), rtol=1e-8)
    # Rows sum to the redundancy shares: the reason both methods share a fixed point.
    np.testing.assert_allclose(H.sum(axis=1), [c.redundancy for c in v], rtol=1e-9)
    np.testing.assert_allclose(v.stds, v.history[1] * np.sqrt(2 * np.diag(np.linalg.inv(H))), rtol=1e-8)


def levelling_loop(sig_a: float = 0.001, sig_b: float = 0.003):
    """One closed loop of 5 height differences, two instruments (groups)."""
    i = np.array([0, 1, 2, 3, 4])
    j = np.array([1, 2, 3, 4, 0])
    H = np.array([[100.0], [101.2], [99.7], [102.5], [100.9]])
    dh = (H[j] - H[i])[:, 0] + np.array([0.0021, -0.0012, 0.0043, 0.0005, -0.0031])
    p = Problem(sigma0=0.001)
    p.add_parameters("points", H + 0.01, fixed=np.array([[True], [False], [False], [False], [False]]))
    sa, sb = np.full(3, sig_a), np.full(2, sig_b)
    p.add_observations(height_difference_group(i[:3], j[:3], dh[:3], sa, name="level A"))
    p.add_observations(height_difference_group(i[3:], j[3:], dh[3:], sb, name="level B"))
    return p, dh, np.concatenate([sa, sb])


def test_levelling_loop_closed_form():
    p, dh, sig = levelling_loop()
    v = variance_components(p)
    s2 = sig ** 2
    # One loop: r_i = σ_i²/Σσ², and every residual is −r_i · misclosure, so
    # q_k/r_k = misclosure²/Σσ² for every group: both get the same factor, at once.
    np.testing.assert_allclose([c.redundancy for c in v], [s2[:3].sum() / s2.sum(), s2[3:].sum() / s2.sum()],
                               rtol=1e-10)
    f = dh.sum() ** 2 / s2.sum()
    np.testing.assert_allclose(v.history[1], [f, f], rtol=1e-8)
    assert v.converged and v.iterations == 2
    np.testing.assert_allclose(v.factors, [f, f], rtol=1e-8)


def test_single_pooled_component_is_the_variance_factor_test():
    prob = correlated_problem()
    ref = solve(prob.copy())
    for method in ("foerstner", "helmert"):
        v = variance_components(prob, components={"all": ["a", "b", "c"]}, method=method, tolerance=1e-10)
        c = v["all"]
        # Pooled, f̂ = vᵀΣ⁻¹v / r = (m0/σ0)², ν = r: the χ² test of σ0.
        assert abs(c.factor / ref.variance_factor - 1) < 1e-8
        assert abs(c.dof - ref.redundancy) < 1e-8
        t = variance_factor_test(ref.sigma0, ref.sigma0_apriori, ref.redundancy)
        assert abs(c.p_value - t.p_value) < 1e-8
        assert (c.low, c.high) == pytest.approx((t.low ** 2, t.high ** 2), rel=1e-9)


def test_helmert_and_foerstner_reach_the_same_fixed_point():
    prob = regression(np.random.default_rng(11), (4.0, 0.25, 1.0), n=15, p=4)
    vf = variance_components(prob, tolerance=1e-12, max_iterations=200)
    vh = variance_components(prob, method="helmert", tolerance=1e-12, max_iterations=200)
    assert vf.converged and vh.converged
    np.testing.assert_allclose(vf.factors, vh.factors, rtol=1e-9)
    # At Förstner's fixed point one Helmert step moves nothing (H·1 = r = q).
    step = variance_components(vf.problem, method="helmert", max_iterations=1)
    np.testing.assert_allclose(step.history[1], 1.0, atol=1e-9)
    # With little redundancy per unknown Förstner's σ is the lower bound of
    # Helmert's, (H⁻¹)_kk ≥ 1/r_k.
    assert np.all(vf.stds <= vh.stds * (1 + 1e-12))
    # The re-weighted adjustment has σ0 as stated: every q_k = r_k.
    assert abs(vh.result.variance_factor - 1) < 1e-9


def test_acceleration_changes_the_path_not_the_fixed_point():
    prob = regression(np.random.default_rng(5), (9.0, 0.1, 1.0), n=12, p=5)
    plain = variance_components(prob, accelerate=False, tolerance=1e-10, max_iterations=500)
    fast = variance_components(prob, accelerate=True, tolerance=1e-10, max_iterations=500)
    assert plain.converged and fast.converged
    np.testing.assert_allclose(fast.factors, plain.factors, rtol=1e-8)
    assert fast.iterations < plain.iterations


def test_input_problem_is_untouched():
    prob = correlated_problem()
    before = prob.get_vector().copy()
    cov = [g.covariance.copy() for g in prob.groups]
    v = variance_components(prob, method="helmert")
    np.testing.assert_array_equal(prob.get_vector(), before)
    for g, c in zip(prob.groups, cov):
        np.testing.assert_array_equal(g.covariance, c)
    # The returned problem carries the factors.
    for g, g0, f in zip(v.problem.groups, prob.groups, v.factors):
        np.testing.assert_allclose(g.covariance, f * g0.covariance, rtol=1e-14)


# ---------------------------------------------------------------------------
# 2 and 5. Monte Carlo with known true factors
# ---------------------------------------------------------------------------

#: True factors of the groups of the simulation: two clearly off, two under
#: H0 (for the size of the test), one at 3 (its power).
TRUE_F = np.array([4.0, 0.25, 1.0, 3.0, 1.0])
CASES = 500


@pytest.fixture(scope="module")
def monte_carlo():
    """Every case estimated by both methods. The problems are small (5
    groups of 40 observations, 3 unknowns: r_k ≈ 39), so Förstner's σ is
    close to Helmert's; a tolerance of 1e-3 is 200 times below σ(f̂)/f̂ ≈ 0.23."""
    out = {m: {"f": [], "s": [], "differs": [], "converged": []} for m in _vce.VCE_METHODS}
    for case in range(CASES):
        prob = regression(np.random.default_rng([2024, case]), TRUE_F)
        for m in _vce.VCE_METHODS:
            v = variance_components(prob, method=m, tolerance=1e-3)
            out[m]["f"].append(v.factors)
            out[m]["s"].append(v.stds)
            out[m]["differs"].append([c.differs for c in v])
            out[m]["converged"].append(v.converged)
    return {m: {k: np.array(x) for k, x in d.items()} for m, d in out.items()}


@pytest.mark.parametrize("method", _vce.VCE_METHODS)
def test_monte_carlo_unbiased_and_sigma_matches_spread(monte_carlo, method):
    mc = monte_carlo[method]
    assert mc["converged"].all()
    f, s = mc["f"], mc["s"]
    spread = f.std(axis=0, ddof=1)
    # Unbiased within the 99.9 % interval of the mean (z = 3.29; iterated
    # REML estimates are biased only at O(p/n), far below it here).
    z = (f.mean(axis=0) - TRUE_F) / (spread / np.sqrt(CASES))
    assert np.all(np.abs(z) < 3.29), z
    # Reported σ (mean over cases: σ̂ is proportional to f̂, so its mean is
    # the σ at the true factor) against the spread within 10 %: the sample
    # std of 500 cases has a relative σ of about √((2 + κ)/(4·500)) ≈ 3.3 %
    # (κ ≈ 12/r the excess kurtosis of χ²(r)/r), so 10 % is 3σ.
    ratio = s.mean(axis=0) / spread
    assert np.all(np.abs(ratio - 1) < 0.10), ratio


@pytest.mark.parametrize("method", _vce.VCE_METHODS)
def test_monte_carlo_size_and_power_of_the_test(monte_carlo, method):
    d = monte_carlo[method]["differs"]
    h0 = d[:, TRUE_F == 1.0].ravel()          # 2 groups × 500 cases
    k = int(h0.sum())
    # Clopper–Pearson 99 % interval of the rejection rate must hold α = 0.05.
    lo = stats.beta.ppf(0.005, k, h0.size - k + 1)
    hi = stats.beta.ppf(0.995, k + 1, h0.size - k)
    assert lo <= 0.05 <= hi, (k / h0.size, lo, hi)
    # f = 3 with r ≈ 39: f̂ ≈ 3 ± 0.7 against an acceptance bound near 1.5.
    assert d[:, TRUE_F == 3.0].mean() > 0.97
    assert d[:, (TRUE_F == 4.0) | (TRUE_F == 0.25)].mean() > 0.99


def test_monte_carlo_methods_agree_case_by_case(monte_carlo):
    # Same fixed point; both stop within about 1e-3 of it.
    np.testing.assert_allclose(monte_carlo["foerstner"]["f"], monte_carlo["helmert"]["f"], rtol=5e-3)


# ---------------------------------------------------------------------------
# 3. Krumm networks
# ---------------------------------------------------------------------------

def _krumm(name: str) -> Problem:
    path = KRUMM / "2D" / name
    if not path.exists():
        pytest.skip(f"Krumm network {path} not available (the shared data directory {KRUMM} is absent)")
    from sapgo.io.krumm import krumm_problem, read_krumm
    return krumm_problem(read_krumm(path))


def test_krumm_distances_against_angles():
    prob = _krumm("Ghilani16_2_DistanceAngleAzimuth_fix.dat")
    plain = solve(prob.copy())
    comps = {"distances": ["distances"], "angles": ["angles", "azimuths"]}
    runs = {m: variance_components(prob, components=comps, method=m, tolerance=1e-8, correction_tol=1e-8)
            for m in _vce.VCE_METHODS}
    for v in runs.values():
        assert v.converged, v.message
        assert np.all(np.isfinite(v.factors)) and np.all(v.factors > 0)
        assert all(c.estimated for c in v)
        # Redundancy shares add up to the redundancy of the net.
        assert abs(sum(c.redundancy for c in v) - plain.redundancy) < 1e-6
        # Consistent with σ0: re-weighted by the factors, m0 equals the stated σ0.
        assert abs(v.result.sigma0 / v.result.sigma0_apriori - 1) < 1e-6
        # Both kinds are ~8× too pessimistic here, as the net's m0/σ0 = 0.35 says.
        assert np.all(np.abs(v.factors / plain.variance_factor - 1) < 0.2)
    np.testing.assert_allclose(runs["foerstner"].factors, runs["helmert"].factors, rtol=1e-6)


def test_krumm_free_network_inner_constraints():
    # Directions with one distance and one angle, datum by inner constraints:
    # N⁻¹ is the minimum-trace generalised inverse.
    prob = _krumm("Wolf_DistanceDirectionAngle_free.dat")
    assert prob.datum is not None
    plain = solve(prob.copy())
    runs = {m: variance_components(prob, method=m, tolerance=1e-9, correction_tol=1e-8) for m in _vce.VCE_METHODS}
    for v in runs.values():
        assert v.converged, v.message
        # The lone distance fixes the scale and nothing checks it.
        assert v["distances"].status == "not estimable" and v["distances"].factor == 1.0
        assert np.isnan(v["distances"].std)
        assert any("distances" in w for w in v.warnings)
        assert v["directions"].estimated and v["angles"].estimated
        # tr(N⁻¹N) = rank: the shares still add up to n − u + d.
        assert abs(sum(c.redundancy for c in v) - plain.redundancy) < 1e-6
    np.testing.assert_allclose(runs["foerstner"].factors, runs["helmert"].factors, rtol=1e-6)


# ---------------------------------------------------------------------------
# 4. a Schur-eliminated bundle (SAPGO-A groups from the simulated strip)
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def apollo_problem() -> Problem:
    from sapgo.bundle import adjust
    from sapgo.simulate import ObservationErrors, apollo15_strip, generate
    # Six photos, 3 × 3 points per photo: 84 unknowns, so that the dense
    # reference solve is cheap; all four SAPGO-A groups (image coordinates,
    # tracked positions, attitudes, altimeter ranges) are estimable here.
    case = generate(apollo15_strip(photos_per_strip=6, grid=3), ObservationErrors.wong1974(0.5),
                    np.random.default_rng([1, 0]))
    return adjust(case.block, scale="a priori").lsq.problem


def _dense_copy(problem: Problem) -> Problem:
    d = problem.copy()
    d.eliminated = None
    return d


def test_schur_bundle_foerstner_agrees_with_dense(apollo_problem):
    prob = apollo_problem
    assert prob.eliminated == "points" and len(prob.groups) >= 2
    kw = dict(max_iterations=3, accelerate=False, correction_tol=1e-10)
    schur = variance_components(prob, **kw)
    dense = variance_components(_dense_copy(prob), **kw)
    assert type(schur.result.cov).__name__ == "SchurCovariance"
    assert type(dense.result.cov).__name__ == "DenseCovariance"
    np.testing.assert_allclose(schur.history, dense.history, rtol=1e-8)
    np.testing.assert_allclose([c.redundancy for c in schur], [c.redundancy for c in dense], rtol=1e-8)
    np.testing.assert_allclose(schur.stds, dense.stds, rtol=1e-8)


def test_schur_bundle_helmert_agrees_with_dense_and_foerstner(apollo_problem):
    prob = apollo_problem
    hs = variance_components(prob, method="helmert", max_iterations=2, accelerate=False, correction_tol=1e-10)
    hd = variance_components(_dense_copy(prob), method="helmert", max_iterations=2, accelerate=False,
                             correction_tol=1e-10)
    np.testing.assert_allclose(hs.helmert_matrix, hd.helmert_matrix, rtol=1e-7)
    np.testing.assert_allclose(hs.history, hd.history, rtol=1e-7)
    # Iterated to convergence on the Schur solver, both reach one fixed point.
    vf = variance_components(prob, tolerance=1e-7)
    vh = variance_components(prob, method="helmert", tolerance=1e-7)
    assert vf.converged and vh.converged
    np.testing.assert_allclose(vf.factors, vh.factors, rtol=1e-5)
    assert abs(sum(c.redundancy for c in vf) - vf.result.redundancy) < 1e-6


# ---------------------------------------------------------------------------
# 6. bad input and components that cannot be estimated
# ---------------------------------------------------------------------------

def test_bad_components():
    prob = correlated_problem()
    with pytest.raises(InputError, match="unknown observation group.*'nope'.*'a', 'b', 'c'"):
        variance_components(prob, components={"x": ["a", "nope"]})
    with pytest.raises(InputError, match="'components' is empty"):
        variance_components(prob, components={})
    with pytest.raises(InputError, match="'x' names no observation group"):
        variance_components(prob, components={"x": []})
    with pytest.raises(InputError, match="'a' is in two variance components"):
        variance_components(prob, components={"x": ["a"], "y": ["a", "b"]})
    with pytest.raises(InputError, match="names an observation group twice"):
        variance_components(prob, components={"x": ["a", "a"]})
    with pytest.raises(InputError, match="must map component names"):
        variance_components(prob, components=["a", "b"])
    with pytest.raises(InputError, match="expected a Problem"):
        variance_components(solve(prob.copy()))
    with pytest.raises(InputError, match="method"):
        variance_components(prob, method="minque")
    for bad in ({"tolerance": 0.0}, {"max_iterations": 0}, {"alpha": 1.5}, {"bounds": (2.0, 3.0)},
                {"min_redundancy": -1.0}):
        with pytest.raises(InputError):
            variance_components(prob, **bad)
    with pytest.raises(InputError, match="no observation groups"):
        p = Problem()
        p.add_parameters("beta", np.zeros((1, 2)))
        variance_components(p)


def test_unnamed_groups_are_held_and_one_string_is_one_group():
    prob = correlated_problem()
    v = variance_components(prob, components={"a": "a", "b": ["b"]}, method="helmert")
    assert v.names == ["a", "b"] and v.held_groups == ["c"]
    assert v["a"].groups == ("a",)
    np.testing.assert_array_equal(v.problem.groups[2].covariance, prob.groups[2].covariance)
    # Held groups enter Helmert's equations with their factor 1 on the right:
    # the same fixed point as Förstner with c held.
    vf = variance_components(prob, components={"a": "a", "b": ["b"]}, tolerance=1e-10)
    vh = variance_components(prob, components={"a": "a", "b": ["b"]}, method="helmert", tolerance=1e-10)
    np.testing.assert_allclose(vf.factors, vh.factors, rtol=1e-7)


def test_zero_redundancy_share_is_flagged_not_divided():
    # A prior on a parameter nothing else observes has redundancy number 0.
    prob = regression(np.random.default_rng(3), (1.0, 2.0), n=20, p=3)
    prob.add_parameters("c", np.zeros((1, 1)))
    prob.add_prior("c", [0], np.array([[0.3]]), np.array([[[0.01]]]), name="lone prior")
    for method in _vce.VCE_METHODS:
        v = variance_components(prob, method=method)
        c = v["lone prior"]
        assert c.status == "not estimable" and c.factor == 1.0 and c.redundancy < 1e-9
        assert np.isnan(c.std) and np.isnan(c.p_value) and not c.differs
        assert v.converged and v["g0"].estimated and v["g1"].estimated
        assert any("lone prior" in w and "not estimable" in w for w in v.warnings)
        assert "not estimable" in v.table() and "not estimated: lone prior" in v.summary()


def test_nothing_estimable_raises():
    # As many observations as unknowns: no redundancy at all.
    rng = np.random.default_rng(0)
    X = rng.normal(size=(3, 1, 3))
    prob = Problem()
    prob.add_parameters("beta", np.zeros((1, 3)))
    prob.add_observations(linear_group("only", X, rng.normal(size=(3, 1)), np.ones((3, 1, 1))))
    with pytest.raises(SapgoError, match=r"no variance component is estimable.*\(only: r = "):
        variance_components(prob)


@pytest.mark.parametrize("method", _vce.VCE_METHODS)
def test_component_going_to_zero_is_degenerate(method):
    # Group g1 is error-free and has redundancy of its own: its variance
    # cannot be told from 0, its factor falls until it leaves the bounds or
    # its redundancy share vanishes.
    rng = np.random.default_rng(8)
    prob = regression(rng, (1.0, 1.0), n=20, p=3)
    g = prob.groups[1]
    X = g.model(np.ones((20, 3)))[1][0]
    exact = ObservationGroup("exact", np.einsum("nij,j->ni", X, np.arange(1.0, 4.0)), g.covariance, g.uses,
                             g.model, g.ids, g.components)
    prob = prob.copy([prob.groups[0], exact])
    v = variance_components(prob, method=method, bounds=(1e-6, 1e6))
    c = v["exact"]
    assert c.status == "degenerate" and c.factor == 1.0 and np.isnan(c.std)
    assert any("exact" in w and "degenerate" in w for w in v.warnings)
    assert v.converged and v["g0"].estimated and np.isfinite(v["g0"].factor)


@pytest.mark.parametrize("method", _vce.VCE_METHODS)
def test_component_going_to_infinity_is_held_at_the_bound(method):
    # g1's stated σ are 10⁵ times too small (f = 10¹⁰, beyond the default
    # bounds): the first step would throw every factor past the bound, since
    # g1 contaminates the solution; shortened, the ratios still move, g1
    # stays at the bound and is held there, and g0, g2 are estimated from
    # their own residuals.
    prob = regression(np.random.default_rng(4), (1.0, 1e10, 2.0), n=20, p=3)
    v = variance_components(prob, method=method)
    c = v["g1"]
    assert c.status == "degenerate" and c.factor == 1e8 and "upper bound" in c.note
    assert v.converged and v["g0"].estimated and v["g2"].estimated
    wide = variance_components(prob, method=method, bounds=(1e-12, 1e12))
    assert wide.converged and all(x.estimated for x in wide)
    # Held at 10⁸, g1 barely counts: the others agree with the estimate that
    # lets g1 reach 10¹⁰ to 1e-3, against their σ(f̂)/f̂ ≈ 0.33.
    np.testing.assert_allclose(v.factors[[0, 2]], wide.factors[[0, 2]], rtol=1e-3)
    assert abs(np.log(wide["g1"].factor / 1e10)) < 4 * wide["g1"].std / wide["g1"].factor


def test_helmert_refuses_what_it_cannot_do(monkeypatch):
    # Two groups in one levelling loop share its only redundancy: H = r rᵀ is
    # singular, the components are not separable.
    p, _, _ = levelling_loop()
    with pytest.raises(SapgoError, match="cannot be separated.*foerstner"):
        variance_components(p, method="helmert")
    monkeypatch.setattr(_vce, "HELMERT_MAX_UNKNOWNS", 2)
    with pytest.raises(SapgoError, match="too large.*method='foerstner'"):
        variance_components(correlated_problem(), method="helmert")


def test_non_convergence_is_reported():
    prob = regression(np.random.default_rng(5), (9.0, 0.1, 1.0), n=12, p=5)
    v = variance_components(prob, max_iterations=2, accelerate=False)
    assert not v.converged and v.iterations == 2 and "not converged" in v.message
    assert "NOT CONVERGED" in v.summary()
    assert v.history.shape == (3, 3)
    # An adjustment that does not converge stops the estimation, said so.
    v = variance_components(prob, solve_max_iterations=0)
    assert not v.converged and "adjustment of iteration 1 stopped as 'max_iterations'" in v.message
    assert np.all(np.isnan(v.stds))
    # solve's own method reaches the same estimates.
    lm = variance_components(prob, solve_method="levenberg-marquardt", tolerance=1e-9, correction_tol=1e-8)
    gn = variance_components(prob, tolerance=1e-9, correction_tol=1e-8)
    np.testing.assert_allclose(lm.factors, gn.factors, rtol=1e-6)


# ---------------------------------------------------------------------------
# reports
# ---------------------------------------------------------------------------

def test_reports():
    from sapgo.io.report import to_json
    prob = regression(np.random.default_rng(3), (1.0, 4.0), n=20, p=3)
    prob.add_parameters("c", np.zeros((1, 1)))
    prob.add_prior("c", [0], np.array([[0.3]]), np.array([[[0.01]]]), name="lone prior")
    v = variance_components(prob)
    assert isinstance(v, VarianceComponents) and len(v) == 3
    d = json.loads(to_json(v.as_dict()))
    assert d["method"] == "foerstner" and d["converged"] is True
    assert [c["name"] for c in d["components"]] == ["g0", "g1", "lone prior"]
    assert d["components"][2]["std"] is None           # NaN becomes null
    assert d["components"][1]["factor"] == pytest.approx(v["g1"].factor)
    assert len(d["history"]) == v.iterations + 1
    lines = v.table().splitlines()
    # Fixed width: the rows of estimated components end with the p column,
    # as the header does.
    rows = [line.rstrip(" *") for line in lines[2:4]]
    assert {len(r) for r in rows} == {len(lines[0].rstrip())}
    assert lines[4].startswith("lone prior") and lines[4].rstrip().endswith("not estimable")
    assert "dimensionless" in v.table()
    with pytest.raises(KeyError, match="no variance component 'x'"):
        v["x"]
    c = v["g1"]
    assert c.sigma_scale == pytest.approx(np.sqrt(c.factor))
    assert c.sigma_scale_std == pytest.approx(c.std / (2 * np.sqrt(c.factor)))
