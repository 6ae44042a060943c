"""Outlier tests on observations (redundancy numbers, Baarda's w, Pope's τ).

Checked against a brute-force dense computation (full N⁻¹, C_vv = Σ − B N⁻¹ Bᵀ
for the stacked observations), against the closed form of a single levelling
loop, on a planted blunder in a synthetic block, and for the false-alarm rate
without blunders. The Schur path (points eliminated; dense and banded reduced
inverse) is compared with the dense solver and with the per-member ``sub()``
fallback.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from blocks import block_problem, make_block
from scipy import stats

from sapgo.lsq import ObservationGroup, Problem, solve
from sapgo.lsq._outliers import (
    _group_jacobian,
    _hat_generic,
    member_hat,
    normal_test_value,
    outlier_test,
    tau_test_value,
)
from sapgo.observations import height_difference_group
from sapgo.threed import transformation_model


def brute_force(result):
    """Redundancy numbers, σ_v (a priori) and w from the full dense matrices."""
    p = result.problem
    _, J = p.linearize()
    H = J @ result.N_inv @ J.T
    n = H.shape[0]
    L = np.zeros((n, n))
    Winv = np.zeros((n, n))
    row = 0
    for g in p.groups:
        k, m = g.observed.shape
        for i in range(k):
            Winv[row:row + m, row:row + m] = g.whitener[i]
            L[row:row + m, row:row + m] = np.linalg.inv(g.whitener[i])
            row += m
    R = np.eye(n) - H
    Cvv = L @ R @ L.T
    rn = np.diag(L @ R @ Winv)
    v = np.concatenate([result.residuals[g.name].ravel() for g in p.groups])
    sv = np.sqrt(np.diag(Cvv))
    return rn, sv, v / sv, Cvv


def correlated_problem(eliminate: bool, seed: int = 0):
    """Model coordinates (full 3×3 covariances) by the 7-parameter transformation."""
    rng = np.random.default_rng(seed)
    n = 10
    ground = rng.uniform(-2000, 2000, (n, 3))
    truth = np.array([10.0, -20.0, 5.0, 0.2, -0.1, 1.1, 0.5])
    model, _ = transformation_model(np.tile(truth, (n, 1)), ground)
    A = rng.normal(size=(n, 3, 3)) * 0.3 + np.eye(3)
    mcov = 1e-4 * A @ np.swapaxes(A, 1, 2)
    model += np.einsum("nij,nj->ni", np.linalg.cholesky(mcov), rng.normal(size=(n, 3)))
    X = ground + rng.normal(0, 1.0, ground.shape)
    p = Problem(sigma0=1.0)
    p.add_parameters("t", (truth + [1, -1, 2, 0.01, -0.01, 0.02, 0.001])[None], components=tuple("abcdefg"))
    p.add_parameters("g", X.copy(), eliminate=eliminate)
    p.add_observations(ObservationGroup("model", model, mcov, [("t", np.zeros(n, int)), ("g", np.arange(n))],
                                        transformation_model, [str(i) for i in range(n)], ("x", "y", "z")))
    p.add_prior("g", np.arange(n), X, np.broadcast_to(np.eye(3), (n, 3, 3)), name="ground")
    return p


KW = dict(correction_tol=1e-10, max_iterations=100)


def test_per_point_hat_matrix_of_a_dense_reduced_inverse(monkeypatch):
    """The per-point form used when points couple to many reduced unknowns
    gives the brute-force redundancy numbers too."""
    from sapgo.lsq import _outliers
    monkeypatch.setattr(_outliers, "PER_POINT_WIDTH", 0)
    r = solve(correlated_problem(True), **KW)
    ot = outlier_test(r, min_redundancy=0.0)
    rn, sv, w, _ = brute_force(r)
    np.testing.assert_allclose(ot.redundancy_number, rn, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ot.sigma_residual, sv, rtol=1e-7)


@pytest.mark.parametrize("eliminate", [False, True])
def test_correlated_against_brute_force(eliminate):
    r = solve(correlated_problem(eliminate), **KW)
    ot = outlier_test(r, min_redundancy=0.0)
    rn, sv, w, Cvv = brute_force(r)
    assert abs(ot.redundancy_number.sum() - r.redundancy) < 1e-9
    np.testing.assert_allclose(ot.redundancy_number, rn, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ot.sigma_residual, sv, rtol=1e-9)
    np.testing.assert_allclose(ot.statistic, w, rtol=1e-9, atol=1e-9)
    # The 3-D member test: vᵀ C_vv⁻¹ v of each member's block.
    v = r.residuals["model"]
    T = [v[i] @ np.linalg.solve(Cvv[3 * i:3 * i + 3, 3 * i:3 * i + 3], v[i]) for i in range(len(v))]
    # (I − H) is ill-conditioned here (σ 1 m ground priors against 1 cm models): 1e-6.
    np.testing.assert_allclose(ot.members["model"]["statistic"], T, rtol=1e-6)
    assert np.all(ot.members["model"]["dof"] == 3)


@pytest.mark.parametrize("eliminate", [False, True])
def test_block_against_brute_force_and_redundancy(eliminate):
    b = make_block()
    r = solve(block_problem(b, seed=3, eliminate=eliminate)[0], correction_tol=1e-9)
    ot = outlier_test(r)
    assert abs(ot.redundancy_number.sum() - r.redundancy) < 1e-8
    assert np.all((ot.redundancy_number > -1e-9) & (ot.redundancy_number < 1 + 1e-9))
    if not eliminate:
        rn, sv, w, _ = brute_force(r)
        np.testing.assert_allclose(ot.redundancy_number, rn, rtol=0, atol=1e-9)
        ok = ot.testable
        # σ_v = σ √r loses relative digits where r is at rounding level (untestable).
        np.testing.assert_allclose(ot.sigma_residual[ok], sv[ok], rtol=1e-9)
        np.testing.assert_allclose(ot.statistic[ok], w[ok], rtol=1e-9, atol=1e-9)
        assert np.all(np.isnan(ot.statistic[~ok]))


def test_schur_equals_dense_on_block():
    b = make_block()
    kw = dict(correction_tol=1e-9)
    d = outlier_test(solve(block_problem(b, seed=4, eliminate=False)[0], **kw))
    s = outlier_test(solve(block_problem(b, seed=4, eliminate=True)[0], **kw))
    np.testing.assert_allclose(s.redundancy_number, d.redundancy_number, rtol=0, atol=1e-9)
    ok = d.testable & s.testable
    np.testing.assert_allclose(s.sigma_residual[ok], d.sigma_residual[ok], rtol=1e-7)
    np.testing.assert_allclose(s.statistic[ok], d.statistic[ok], rtol=1e-6, atol=1e-9)


def test_banded_schur_against_per_member_sub():
    # 120 photos: the reduced system is banded (_BandQ), the fast path reads
    # point cliques; the fallback builds each member's covariance by sub().
    b = make_block(strips=4, photos=30, spacing_px=3)
    p = block_problem(b, seed=3)[0]
    r = solve(p)
    assert type(r.cov.Q).__name__ == "_BandQ"
    g = p.groups[0]
    H = member_hat(r, g)
    sel = np.arange(0, len(g.ids), 17)
    uses = [(s, i[sel], c[sel], j[sel]) for s, i, c, j in _group_jacobian(p, g, r.values, p.unknown_index())]
    Hg = _hat_generic(r.cov, uses, sel.size, 2)
    np.testing.assert_allclose(H[sel], Hg, rtol=0, atol=1e-10)
    ot = outlier_test(r)
    assert abs(ot.redundancy_number.sum() - r.redundancy) < 1e-7


def test_planted_blunder_is_flagged_and_largest():
    b = make_block()
    p0 = block_problem(b, seed=5)[0]
    clean = outlier_test(solve(p0))
    sigma = 5e-6
    # A well-controlled x coordinate (redundancy number above 0.5) whose own
    # random error is small (a 10σ blunder shows as about 10 √r σ in w, plus
    # the error already there).
    cand = np.flatnonzero((clean.group == "image coordinates") & (clean.component == "x")
                          & (clean.redundancy_number > 0.5) & (np.abs(np.nan_to_num(clean.statistic)) < 1))
    k = int(cand[np.argmax(clean.redundancy_number[cand])])
    member = int(clean.member[k])
    p = block_problem(b, seed=5)[0]
    p.groups[0].observed[member, 0] += 10 * sigma
    r = solve(p)
    for scale in ("a priori", "a posteriori"):
        ot = outlier_test(r, scale=scale)
        assert ot.flagged[k], ot.table(5)
        assert ot.argmax == k
        assert ot.max_abs > 6
        assert ot.members["image coordinates"]["flagged"][member]
    assert str(p.groups[0].ids[member]) in ot.summary()


def test_false_alarms_without_blunder_consistent_with_binomial():
    b = make_block(strips=3, photos=8, spacing_px=6)
    r = solve(block_problem(b, seed=11)[0])
    for alpha in (0.001, 0.01, 0.05):
        ot = outlier_test(r, alpha=alpha)
        lo, hi = stats.binom.interval(0.999, ot.n_testable, alpha)
        assert lo <= ot.count <= hi, (alpha, ot.count, ot.n_testable)
        mem = ot.members["image coordinates"]
        ok = mem["dof"] > 0
        lo, hi = stats.binom.interval(0.999, int(ok.sum()), alpha)
        assert lo <= int(mem["flagged"][ok].sum()) <= hi


def levelling_loop():
    H = np.array([[100.0], [102.5], [99.0], [101.0]])
    i = np.array([0, 1, 2, 3])
    j = np.array([1, 2, 3, 0])
    sig = np.array([0.001, 0.002, 0.0015, 0.003])
    dh = (H[j] - H[i])[:, 0] + [0.002, -0.001, 0.004, 0.0]
    p = Problem(sigma0=0.001)
    p.add_parameters("points", H + 0.01, fixed=np.array([[True], [False], [False], [False]]))
    p.add_observations(height_difference_group(i, j, dh, sig))
    return p, dh, sig


def test_levelling_loop_closed_form():
    p, dh, sig = levelling_loop()
    r = solve(p)
    assert r.redundancy == 1
    ot = outlier_test(r)
    s2 = sig ** 2
    np.testing.assert_allclose(ot.redundancy_number, s2 / s2.sum(), rtol=1e-12)
    misclosure = dh.sum()
    # v = f − l = −(σ_i²/Σσ²) · misclosure; all |w| are equal: the blunder is not locatable.
    np.testing.assert_allclose(ot.residual, -s2 / s2.sum() * misclosure, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ot.sigma_residual, s2 / np.sqrt(s2.sum()), rtol=1e-12)
    np.testing.assert_allclose(np.abs(ot.statistic), abs(misclosure) / np.sqrt(s2.sum()), rtol=1e-9)
    # With σ0 estimated from r = 1, |τ| = 1 for every observation, and τ has no test value.
    tau = outlier_test(r, scale="a posteriori")
    np.testing.assert_allclose(np.abs(tau.statistic), 1.0, rtol=1e-9)
    assert np.isnan(tau.test_value) and tau.count == 0 and "no test value" in tau.summary()


def test_free_levelling_network_redundancy():
    H = np.array([[100.0], [102.5], [99.0], [101.0]])
    i = np.array([0, 1, 2, 3, 0])
    j = np.array([1, 2, 3, 0, 2])
    dh = (H[j] - H[i])[:, 0] + [0.002, -0.001, 0.001, 0.0, -0.002]
    p = Problem(sigma0=0.001)
    p.add_parameters("points", H + 0.01)
    p.add_observations(height_difference_group(i, j, dh, 0.001))
    p.set_inner_constraints("points")
    r = solve(p)
    ot = outlier_test(r)
    assert r.redundancy == 2
    assert abs(ot.redundancy_number.sum() - 2) < 1e-12
    rn, sv, w, _ = brute_force(r)
    np.testing.assert_allclose(ot.statistic, w, rtol=1e-9)


def test_critical_values():
    assert abs(normal_test_value(0.001) - 3.2905) < 1e-4
    for rr in (2, 5, 30, 1000):
        c = tau_test_value(0.001, rr)
        # τ²/r ~ Beta(1/2, (r−1)/2): the two derivations agree.
        assert abs(c ** 2 / rr - stats.beta.isf(0.001, 0.5, (rr - 1) / 2)) < 1e-10
        assert c < np.sqrt(rr)
    assert abs(tau_test_value(0.001, 10 ** 6) - normal_test_value(0.001)) < 1e-3
    assert np.isnan(tau_test_value(0.001, 1))


def test_given_test_value_and_family_alpha():
    b = make_block()
    r = solve(block_problem(b, seed=3)[0])
    ot = outlier_test(r, test_value=4.706214, scale="a posteriori")  # AICON's stated value
    assert ot.test_value == 4.706214
    assert abs(tau_test_value(ot.alpha, r.redundancy) - 4.706214) < 1e-9
    assert ot.count == 0
    fam = outlier_test(r, family_alpha=0.05)
    assert abs(fam.alpha - 0.05 / fam.n_testable) < 1e-15
    text = ot.table(limit=5)
    assert "τ" in text and "test value 4.706" in text
    d = ot.as_dict()
    assert d["flagged"] == 0 and d["testable"] == ot.n_testable


def test_speed_on_ten_thousand_image_points(capsys):
    b = make_block(strips=5, photos=40, spacing_px=4)
    r = solve(block_problem(b, seed=3)[0])
    t0 = time.perf_counter()
    ot = outlier_test(r)
    dt = time.perf_counter() - t0
    assert abs(ot.redundancy_number.sum() - r.redundancy) < 1e-6
    with capsys.disabled():
        print(f"\noutlier_test: {len(b.photo)} image points ({ot.residual.size} observations, "
              f"{r.n_unknowns} unknowns, {type(r.cov.Q).__name__}) in {dt:.3f} s")
