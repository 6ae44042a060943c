"""Numerical tests of the generic least-squares engine :mod:`sapgo.lsq`.

Every test compares the engine with an independent computation (closed form,
a hand-assembled dense problem, a Monte Carlo simulation with known truth) so
that a wrong number makes it fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy import stats

from sapgo.errors import InputError, RankDeficiencyError, SapgoError
from sapgo.lsq import (
    ObservationGroup,
    Problem,
    check_group_jacobian,
    complex_step_jacobian,
    numerical_jacobian,
    solve,
    whitener,
)


# ---------------------------------------------------------------------------
# helpers: models and an independent dense reference
# ---------------------------------------------------------------------------

def linear_model(B: np.ndarray):
    """Member i predicts ``B[i] @ beta``; ``B`` has shape (n, m, p)."""
    def model(beta):
        return np.einsum("nij,nj->ni", B, beta), [B]
    return model


def distance_model(a, b):
    """Distance between two 2-D blocks (the same set used twice)."""
    d = np.sqrt(np.sum((a - b) ** 2, axis=1, keepdims=True))
    u = (a - b) / d
    return d, [u[:, None, :], -u[:, None, :]]


def dot_model(a, b):
    """``a · b``; with a == b (same block twice) the derivative is 2a."""
    return np.sum(a * b, axis=1, keepdims=True), [b[:, None, :], a[:, None, :]]


def local_frame_model(p, f):
    """Point p seen in a frame (tx, ty, th): ``R(th) p + t``."""
    x, y = p[:, 0], p[:, 1]
    tx, ty, th = f[:, 0], f[:, 1], f[:, 2]
    c, s = np.cos(th), np.sin(th)
    pred = np.stack([c * x - s * y + tx, s * x + c * y + ty], axis=1)
    Jp = np.stack([np.stack([c, -s], 1), np.stack([s, c], 1)], axis=1)
    one, zero = np.ones_like(x), np.zeros_like(x)
    Jf = np.stack([np.stack([one, zero, -s * x - c * y], 1),
                   np.stack([zero, one, c * x - s * y], 1)], axis=1)
    return pred, [Jp, Jf]


def scalar_problem(f, df, x0, observed, var=1e-4, sigma0=1.0):
    """One unknown x, every observation predicts f(x)."""
    observed = np.asarray(observed, dtype=float)
    m = observed.size

    def model(xb):
        with np.errstate(over="ignore", invalid="ignore"):
            return np.repeat(f(xb), m, axis=1), [np.repeat(df(xb), m, axis=1)[:, :, None]]

    p = Problem(sigma0)
    p.add_parameters("x", [[x0]], ids=["x"], components=("v",))
    p.add_observations(ObservationGroup(
        "g", observed[None, :], np.eye(m)[None] * var, [("x", [0])], model, ["obs"],
        tuple(f"c{i}" for i in range(m))))
    return p


def cstep_jacobian(F, x, h=1e-30):
    """Own complex-step Jacobian (independent of the engine's helper)."""
    cols = []
    for k in range(x.size):
        xc = x.astype(complex)
        xc[k] += 1j * h
        cols.append(np.imag(F(xc)) / h)
    return np.stack(cols, axis=1)


def dense_gauss_newton(F, x0, iterations=30):
    """Plain dense Gauss–Newton on a whitened residual function F."""
    x = np.array(x0, dtype=float)
    for _ in range(iterations):
        r = np.real(F(x.astype(complex)))
        J = cstep_jacobian(F, x)
        dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = x + dx
        if np.max(np.abs(dx)) < 1e-13 * max(1.0, np.max(np.abs(x))):
            break
    r = np.real(F(x.astype(complex)))
    J = cstep_jacobian(F, x)
    return x, r, J


# ---------------------------------------------------------------------------
# 1. linear weighted regression with full (correlated) covariance
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("layout", ["members of 3 correlated components", "one member, full covariance"])
def test_linear_regression_matches_closed_form(layout):
    rng = np.random.default_rng(11)
    n, m, p = 7, 3, 4
    B = rng.normal(size=(n, m, p))
    beta_true = np.array([1.5, -2.0, 0.25, 3.0])
    sigma0 = 2.5
    if layout.startswith("members"):
        Lc = np.tril(rng.normal(size=(n, m, m)))
        Lc[:, np.arange(m), np.arange(m)] = np.abs(Lc[:, np.arange(m), np.arange(m)]) + 0.2
        cov = Lc @ np.swapaxes(Lc, 1, 2)
        Sigma = scipy.linalg.block_diag(*cov)
        Bm, observed_shape = B, (n, m)
        uses_idx = np.zeros(n, dtype=int)
        ids = [f"r{i}" for i in range(n)]
        comps = ("a", "b", "c")
    else:
        N_all = n * m
        A = rng.normal(size=(N_all, N_all))
        Sigma = A @ A.T / N_all + 0.05 * np.eye(N_all)
        cov = Sigma[None]
        Bm, observed_shape = B.reshape(1, N_all, p), (1, N_all)
        uses_idx = np.zeros(1, dtype=int)
        ids = ["all"]
        comps = tuple(f"c{i}" for i in range(N_all))
    Bfull = B.reshape(n * m, p)
    noise = 1.7 * np.linalg.cholesky(Sigma) @ rng.normal(size=n * m)
    l = Bfull @ beta_true + noise

    prob = Problem(sigma0)
    prob.add_parameters("beta", np.zeros((1, p)), ids=["b"], components=("b0", "b1", "b2", "b3"))
    prob.add_observations(ObservationGroup(
        "obs", l.reshape(observed_shape), cov, [("beta", uses_idx)], linear_model(Bm), ids, comps))
    res = solve(prob)

    # closed form, W = Σ⁻¹ (σ0 cancels in the estimate)
    W = np.linalg.inv(Sigma)
    N = Bfull.T @ W @ Bfull
    xhat = np.linalg.solve(N, Bfull.T @ W @ l)
    Q = np.linalg.inv(N)
    v = Bfull @ xhat - l
    r = n * m - p
    m0 = sigma0 * math.sqrt(v @ W @ v / r)

    # the correlations matter: ignoring them gives another answer
    Wd = np.diag(1.0 / np.diag(Sigma))
    x_diag = np.linalg.solve(Bfull.T @ Wd @ Bfull, Bfull.T @ Wd @ l)
    assert np.max(np.abs(x_diag - xhat)) > 1e-3

    assert res.status == "converged"
    assert res.redundancy == r and res.n_observations == n * m and res.n_unknowns == p
    assert res.labels == ["beta[b].b0", "beta[b].b1", "beta[b].b2", "beta[b].b3"]
    np.testing.assert_allclose(res.x, xhat, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.values["beta"][0], xhat, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.covariance("a priori"), Q, rtol=1e-10, atol=0)
    np.testing.assert_allclose(res.N_inv, Q, rtol=1e-10, atol=0)
    assert res.sigma0 == pytest.approx(m0, rel=1e-10)
    assert res.sigma0_apriori == sigma0
    assert res.variance_factor == pytest.approx(m0 ** 2 / sigma0 ** 2, rel=1e-10)
    np.testing.assert_allclose(res.covariance("a posteriori"), Q * m0 ** 2 / sigma0 ** 2, rtol=1e-10, atol=0)
    np.testing.assert_allclose(res.covariance(), res.covariance("a posteriori"), rtol=0, atol=0)
    np.testing.assert_allclose(res.std("beta", "a priori")[0], np.sqrt(np.diag(Q)), rtol=1e-10)
    np.testing.assert_allclose(res.residuals["obs"].ravel(), v, rtol=1e-8, atol=1e-10)
    assert res.cost == pytest.approx(v @ W @ v, rel=1e-10)
    with pytest.raises(ValueError):
        res.covariance("posterior")


def test_zero_redundancy_uses_a_priori_scale():
    prob = Problem(3.0)
    B = np.array([[[1.0, 0.0], [1.0, 2.0]]])
    prob.add_parameters("beta", np.zeros((1, 2)))
    prob.add_observations(ObservationGroup(
        "obs", [[1.0, 5.0]], np.array([[[0.5, 0.1], [0.1, 0.2]]]), [("beta", [0])], linear_model(B),
        ["o"], ("u", "w")))
    res = solve(prob)
    np.testing.assert_allclose(res.x, [1.0, 2.0], rtol=1e-12)
    assert res.redundancy == 0
    assert math.isnan(res.sigma0)
    assert res.variance_factor == 1.0
    np.testing.assert_array_equal(res.covariance("a posteriori"), res.covariance("a priori"))
    Bf = B[0]
    np.testing.assert_allclose(res.covariance("a priori"),
                               np.linalg.inv(Bf.T @ np.linalg.inv([[0.5, 0.1], [0.1, 0.2]]) @ Bf), rtol=1e-10)
    assert any("redundancy is zero" in w for w in res.warnings)


# ---------------------------------------------------------------------------
# 2. two parameter sets, fixed components, weighted priors vs a dense solution
# ---------------------------------------------------------------------------

PTS_TRUE = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 80.0], [0.0, 90.0]])
FRAME_TRUE = np.array([5.0, -3.0, 0.3])
FIXED = np.array([[True, True], [False, True], [False, False], [False, False]])
PAIRS = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)])


def _two_set_data():
    rng = np.random.default_rng(5)
    d_var = rng.uniform(1, 4, size=len(PAIRS)) * 1e-4
    d_obs = np.linalg.norm(PTS_TRUE[PAIRS[:, 0]] - PTS_TRUE[PAIRS[:, 1]], axis=1) \
        + np.sqrt(d_var) * rng.normal(size=len(PAIRS))
    A = rng.normal(size=(4, 2, 2)) * 0.01
    loc_cov = A @ np.swapaxes(A, 1, 2) + np.eye(2) * 1e-5
    loc_true = local_frame_model(PTS_TRUE, np.tile(FRAME_TRUE, (4, 1)))[0]
    loc_obs = loc_true + np.einsum("nij,nj->ni", np.linalg.cholesky(loc_cov), rng.normal(size=(4, 2)))
    fr_cov = np.array([[4e-4, 1e-4, 2e-6], [1e-4, 3e-4, -1e-6], [2e-6, -1e-6, 1e-7]])
    fr_obs = FRAME_TRUE + np.linalg.cholesky(fr_cov) @ rng.normal(size=3)
    cp_cov = np.array([[2e-4, 1.2e-4], [1.2e-4, 1.5e-4]])
    cp_obs = PTS_TRUE[2] + np.linalg.cholesky(cp_cov) @ rng.normal(size=2)
    start_pts = PTS_TRUE + np.where(FIXED, 0.0, rng.normal(size=(4, 2)) * 0.5)
    start_frame = FRAME_TRUE + np.array([0.3, -0.2, 0.01])
    return dict(d_var=d_var, d_obs=d_obs, loc_cov=loc_cov, loc_obs=loc_obs, fr_cov=fr_cov, fr_obs=fr_obs,
                cp_cov=cp_cov, cp_obs=cp_obs, start_pts=start_pts, start_frame=start_frame)


def _two_set_problem(D, priors=True):
    prob = Problem(sigma0=0.7)
    prob.add_parameters("pts", D["start_pts"], ids=["A", "B", "C", "D"], components=("X", "Y"), fixed=FIXED)
    prob.add_parameters("frame", D["start_frame"][None], ids=["f"], components=("tx", "ty", "th"))
    prob.add_observations(ObservationGroup(
        "dist", D["d_obs"][:, None], D["d_var"][:, None, None],
        [("pts", PAIRS[:, 0]), ("pts", PAIRS[:, 1])], distance_model,
        [f"{a}-{b}" for a, b in PAIRS], ("d",)))
    prob.add_observations(ObservationGroup(
        "local", D["loc_obs"], D["loc_cov"], [("pts", np.arange(4)), ("frame", np.zeros(4, int))],
        local_frame_model, ["A", "B", "C", "D"], ("x", "y")))
    if priors:
        prob.add_prior("frame", [0], D["fr_obs"][None], D["fr_cov"][None])
        prob.add_prior("pts", [2], D["cp_obs"][None], D["cp_cov"][None], name="control")
    return prob


def _two_set_dense(D, priors=True):
    """Whitened residual of the same problem, assembled by hand."""
    free = ~FIXED
    covs = [np.array([[v]]) for v in D["d_var"]] + list(D["loc_cov"])
    obs = list(D["d_obs"]) + list(D["loc_obs"].ravel())
    if priors:
        covs += [D["fr_cov"], D["cp_cov"]]
        obs += list(D["fr_obs"]) + list(D["cp_obs"])
    Linv = np.linalg.inv(np.linalg.cholesky(scipy.linalg.block_diag(*covs)))
    obs = np.array(obs)

    def F(xf):
        P = D["start_pts"].astype(xf.dtype).copy()
        P[free] = xf[:5]
        tx, ty, th = xf[5], xf[6], xf[7]
        pred = [np.sqrt(np.sum((P[a] - P[b]) ** 2)) for a, b in PAIRS]
        for x, y in P:
            pred += [np.cos(th) * x - np.sin(th) * y + tx, np.sin(th) * x + np.cos(th) * y + ty]
        if priors:
            pred += [tx, ty, th, P[2, 0], P[2, 1]]
        return Linv @ (np.array(pred) - obs)

    x0 = np.concatenate([D["start_pts"][free], D["start_frame"]])
    return F, x0


def test_two_sets_fixed_components_and_priors_match_dense_solution():
    D = _two_set_data()
    prob = _two_set_problem(D)
    assert prob.unknown_labels() == ["pts[B].X", "pts[C].X", "pts[C].Y", "pts[D].X", "pts[D].Y",
                                     "frame[f].tx", "frame[f].ty", "frame[f].th"]
    F, x0 = _two_set_dense(D)

    # the engine's whitened residual and Jacobian at the start equal the dense ones
    r_eng, J_eng = prob.linearize()
    np.testing.assert_allclose(r_eng, np.real(F(x0.astype(complex))), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(J_eng, cstep_jacobian(F, x0), rtol=1e-9, atol=1e-9)

    res = solve(prob, correction_tol=1e-8)
    x_ref, r_ref, J_ref = dense_gauss_newton(F, x0)
    red = r_ref.size - x_ref.size
    m0_ref = 0.7 * math.sqrt(r_ref @ r_ref / red)
    Q_ref = np.linalg.inv(J_ref.T @ J_ref)

    # the priors change the answer, so the comparison sees whether they are used
    F_np, x0_np = _two_set_dense(D, priors=False)
    x_np = dense_gauss_newton(F_np, x0_np)[0]
    assert np.max(np.abs(x_np - x_ref) / np.sqrt(np.diag(Q_ref))) > 0.1

    assert res.status == "converged", res.message
    assert res.redundancy == red == 6 + 8 + 5 - 8
    np.testing.assert_allclose(res.x, x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.covariance("a priori"), Q_ref, rtol=1e-7, atol=1e-14)
    assert res.sigma0 == pytest.approx(m0_ref, rel=1e-8)
    C = res.covariance("a posteriori")
    np.testing.assert_allclose(C, Q_ref * (m0_ref / 0.7) ** 2, rtol=1e-7, atol=1e-14)

    # fixed components keep their values and have zero standard error
    np.testing.assert_array_equal(res.values["pts"][FIXED], D["start_pts"][FIXED])
    np.testing.assert_allclose(res.values["pts"][~FIXED], x_ref[:5], atol=1e-9)
    np.testing.assert_allclose(res.values["frame"][0], x_ref[5:], atol=1e-9)
    for scale in ("a priori", "a posteriori"):
        Cs = res.covariance(scale)
        sd = res.std("pts", scale)
        assert sd.shape == (4, 2)
        np.testing.assert_array_equal(sd[FIXED], 0.0)
        np.testing.assert_allclose(sd[~FIXED], np.sqrt(np.diag(Cs))[:5], rtol=1e-12)
        np.testing.assert_allclose(res.std("frame", scale)[0], np.sqrt(np.diag(Cs))[5:], rtol=1e-12)

        # covariance_of: pts[B] (X free, Y fixed) and the frame, in that order
        sub = res.covariance_of([("pts", 1), ("frame", 0)], scale)
        sel = [0, 5, 6, 7]
        expect = np.zeros((5, 5))
        pos = [0, 2, 3, 4]
        expect[np.ix_(pos, pos)] = Cs[np.ix_(sel, sel)]
        np.testing.assert_allclose(sub, expect, rtol=1e-12, atol=0)
        # reversed order and a fully fixed block
        sub2 = res.covariance_of([("frame", 0), ("pts", 0), ("pts", 3)], scale)
        sel2 = [5, 6, 7, 3, 4]
        expect2 = np.zeros((7, 7))
        pos2 = [0, 1, 2, 5, 6]
        expect2[np.ix_(pos2, pos2)] = Cs[np.ix_(sel2, sel2)]
        np.testing.assert_allclose(sub2, expect2, rtol=1e-12, atol=0)

        bc = res.block_covariances("pts", scale)
        assert bc.shape == (4, 2, 2)
        np.testing.assert_array_equal(bc[0], 0.0)
        np.testing.assert_allclose(bc[1], [[Cs[0, 0], 0.0], [0.0, 0.0]], rtol=1e-12, atol=0)
        np.testing.assert_allclose(bc[2], Cs[1:3, 1:3], rtol=1e-12, atol=0)
        np.testing.assert_allclose(bc[3], Cs[3:5, 3:5], rtol=1e-12, atol=0)
        np.testing.assert_allclose(res.block_covariances("frame", scale)[0], Cs[5:, 5:], rtol=1e-12, atol=0)
        for k in range(4):
            np.testing.assert_allclose(res.covariance_of([("pts", k)], scale), bc[k], rtol=1e-12, atol=0)

    # residuals per group, unwhitened
    P = res.values["pts"]
    np.testing.assert_allclose(
        res.residuals["dist"][:, 0],
        np.linalg.norm(P[PAIRS[:, 0]] - P[PAIRS[:, 1]], axis=1) - D["d_obs"], atol=1e-10)
    np.testing.assert_allclose(res.residuals["prior frame"][0], res.values["frame"][0] - D["fr_obs"], atol=1e-12)
    np.testing.assert_allclose(res.residuals["control"][0], P[2] - D["cp_obs"], atol=1e-12)


# ---------------------------------------------------------------------------
# 3. a block touched twice by the same member
# ---------------------------------------------------------------------------

def test_block_used_twice_by_one_member_accumulates_jacobian():
    rng = np.random.default_rng(3)
    Q0 = np.array([[1.0, 2.0], [3.0, -1.0], [-2.0, 0.5]])
    fixed = np.array([[False, True], [False, False], [False, False]])
    dot_pairs = np.array([(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0)])
    dist_pairs = np.array([(0, 1), (1, 2), (0, 2)])
    truth = Q0 + np.where(fixed, 0.0, 0.1)
    dot_obs = np.sum(truth[dot_pairs[:, 0]] * truth[dot_pairs[:, 1]], axis=1) + 0.01 * rng.normal(size=6)
    dist_obs = np.linalg.norm(truth[dist_pairs[:, 0]] - truth[dist_pairs[:, 1]], axis=1) + 0.01 * rng.normal(size=3)

    prob = Problem()
    prob.add_parameters("q", Q0, fixed=fixed)
    prob.add_observations(ObservationGroup(
        "dot", dot_obs[:, None], np.full((6, 1, 1), 1e-4), [("q", dot_pairs[:, 0]), ("q", dot_pairs[:, 1])],
        dot_model, [f"{a}.{b}" for a, b in dot_pairs], ("p",)))
    prob.add_observations(ObservationGroup(
        "dist", dist_obs[:, None], np.full((3, 1, 1), 4e-4), [("q", dist_pairs[:, 0]), ("q", dist_pairs[:, 1])],
        distance_model, [f"{a}-{b}" for a, b in dist_pairs], ("d",)))

    def F(xf):
        P = Q0.astype(xf.dtype).copy()
        P[~fixed] = xf
        pred = [P[a] @ P[b] for a, b in dot_pairs] + [np.sqrt(np.sum((P[a] - P[b]) ** 2)) for a, b in dist_pairs]
        return (np.array(pred) - np.concatenate([dot_obs, dist_obs])) / np.array([0.01] * 6 + [0.02] * 3)

    x0 = Q0[~fixed]
    r, J = prob.linearize()
    J_ref = cstep_jacobian(F, x0)
    np.testing.assert_allclose(r, np.real(F(x0.astype(complex))), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-10)
    # member (1,1): d(q1·q1)/dq1 = 2 q1 — twice what one use alone would give
    np.testing.assert_allclose(J[1, 1:3], 2 * Q0[1] / 0.01, rtol=1e-12)
    # member (0,0) with q0.Y fixed: only 2·q0.X on the one free column
    np.testing.assert_allclose(J[0], [2 * Q0[0, 0] / 0.01, 0, 0, 0, 0], rtol=1e-12, atol=0)

    res = solve(prob, correction_tol=1e-9)
    x_ref, r_ref, J_ref = dense_gauss_newton(F, x0)
    assert res.converged
    np.testing.assert_allclose(res.x, x_ref, atol=1e-10)
    np.testing.assert_allclose(res.covariance("a priori"), np.linalg.inv(J_ref.T @ J_ref), rtol=1e-8)


# ---------------------------------------------------------------------------
# 4. Monte Carlo: a priori σ and m0 are statistically right
# ---------------------------------------------------------------------------

def test_monte_carlo_coverage_and_variance_factor():
    """2-D intersection from five correlated distances to fixed stations.

    Tolerances (derived from K, two-sided 99.9 %):

    * Each replication's event ``|x̂_k − x_k| ≤ σ_k`` (a priori σ) has, for a
      model that is linear over the noise (σ ≈ 1 cm at 100 m: curvature effects
      ~ σ²/d ≈ 1e-6 σ), probability p = erf(1/√2) = 0.6827, independently over
      the K replications, so the count is Binomial(K, p); the accepted range is
      its exact 0.05 % and 99.95 % quantiles (for K = 2000 about ±0.034 around
      0.683).
    * m0²/σ0² = vᵀΣ⁻¹v / r is χ²_r / r per replication, so K·r·mean is
      χ²_{K·r} (sum of independent χ²_r); the accepted range for the mean is
      χ²_{K·r} quantiles 0.05 %/99.95 % divided by K·r (for K = 2000, r = 3
      about 1 ± 0.060).
    """
    K = 2000
    rng = np.random.default_rng(20240607)
    stations = np.array([[0.0, 0.0], [120.0, 10.0], [90.0, 110.0], [-20.0, 95.0], [40.0, -60.0]])
    truth = np.array([45.0, 38.0])
    ns = len(stations)
    sd = np.array([0.01, 0.015, 0.008, 0.012, 0.02])
    corr = 0.4 ** np.abs(np.subtract.outer(np.arange(ns), np.arange(ns)))
    Sigma = corr * np.outer(sd, sd)
    L = np.linalg.cholesky(Sigma)
    d_true = np.linalg.norm(stations - truth, axis=1)

    def model(pt, *st):
        S = np.stack(st, axis=1)                      # (1, ns, 2)
        diff = pt[:, None, :] - S
        d = np.sqrt(np.sum(diff ** 2, axis=2))        # (1, ns)
        u = diff / d[:, :, None]
        return d, [u] + [np.zeros((1, ns, 2))] * ns

    inside = np.zeros((K, 2), dtype=bool)
    vf = np.empty(K)
    iters = []
    for k in range(K):
        l = d_true + L @ rng.normal(size=ns)
        prob = Problem()
        prob.add_parameters("pt", (truth + [0.7, -0.5])[None], ids=["P"], components=("X", "Y"))
        prob.add_parameters("st", stations, fixed=True)
        prob.add_observations(ObservationGroup(
            "d", l[None], Sigma[None], [("pt", [0])] + [("st", [j]) for j in range(ns)], model,
            ["P"], tuple(f"s{j}" for j in range(ns))))
        res = solve(prob)
        assert res.converged
        iters.append(res.iterations)
        err = res.values["pt"][0] - truth
        inside[k] = np.abs(err) <= res.std("pt", "a priori")[0]
        vf[k] = res.variance_factor
    r = ns - 2
    p1 = math.erf(1 / math.sqrt(2))
    lo, hi = stats.binom.ppf(0.0005, K, p1) / K, stats.binom.isf(0.0005, K, p1) / K
    frac = inside.mean(axis=0)
    assert np.all((lo <= frac) & (frac <= hi)), (frac, lo, hi)
    vlo, vhi = stats.chi2.ppf(0.0005, K * r) / (K * r), stats.chi2.isf(0.0005, K * r) / (K * r)
    assert vlo <= vf.mean() <= vhi, (vf.mean(), vlo, vhi)
    assert max(iters) <= 6


# ---------------------------------------------------------------------------
# 5. rank deficiency
# ---------------------------------------------------------------------------

SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _square_network(fixed=False):
    """Square with all six distances: every coordinate's Jacobian column has the
    same norm (√1.5), so the equilibrated null space is the parameter-space one."""
    prob = Problem()
    prob.add_parameters("pts", SQUARE, ids=["A", "B", "C", "D"], components=("X", "Y"), fixed=fixed)
    d = np.linalg.norm(SQUARE[PAIRS[:, 0]] - SQUARE[PAIRS[:, 1]], axis=1)
    prob.add_observations(ObservationGroup(
        "dist", d[:, None], np.full((6, 1, 1), 1e-4), [("pts", PAIRS[:, 0]), ("pts", PAIRS[:, 1])],
        distance_model, [f"{a}-{b}" for a, b in PAIRS], ("d",)))
    return prob


@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
def test_rank_deficiency_free_network_has_three_directions(method):
    prob = _square_network()
    prob.parameter_sets["pts"].values += np.array([[0.01, -0.02], [0.0, 0.01], [-0.01, 0.0], [0.02, 0.01]])
    labels = prob.unknown_labels()
    # precondition: the rigid motions really are null vectors of J
    _, J = prob.linearize()
    tx = np.tile([1.0, 0.0], 4)
    ty = np.tile([0.0, 1.0], 4)
    P = prob.parameter_sets["pts"].values
    rot = np.column_stack([-P[:, 1], P[:, 0]]).ravel()
    np.testing.assert_allclose(J @ np.column_stack([tx, ty, rot]), 0.0, atol=1e-10)
    with pytest.raises(RankDeficiencyError) as ei:
        solve(prob, method=method)
    e = ei.value
    assert isinstance(e, SapgoError)
    assert len(e.null_space) == 3
    named = {nm for d in e.null_space for nm, _ in d}
    assert named == set(labels)
    msg = str(e)
    assert "3 undetermined direction" in msg
    for lab in labels:
        assert lab in msg
    for d in e.null_space:
        comps = np.array([c for _, c in d])
        assert np.max(np.abs(comps)) == pytest.approx(1.0)
        assert np.all(np.diff(np.abs(comps)) <= 1e-12)  # largest first


def test_rank_deficiency_rotation_about_fixed_point():
    fixed = np.zeros((4, 2), dtype=bool)
    fixed[0] = True  # A fixed: only the rotation about A is left
    with pytest.raises(RankDeficiencyError) as ei:
        solve(_square_network(fixed))
    e = ei.value
    assert len(e.null_space) == 1
    comps = dict(e.null_space[0])
    # rotation about A = (-1, -1): δP ∝ (−(y−yA), x−xA): B (0, 2), C (−2, 2), D (−2, 0)
    assert set(comps) == {"pts[B].Y", "pts[C].X", "pts[C].Y", "pts[D].X"}
    sign = np.sign(comps["pts[B].Y"])
    expect = {"pts[B].Y": 1.0, "pts[C].X": -1.0, "pts[C].Y": 1.0, "pts[D].X": -1.0}
    for k, v in expect.items():
        assert sign * comps[k] == pytest.approx(v, abs=1e-8)
    assert "1 undetermined direction" in str(e)
    assert "pts[B].X" not in str(e) and "pts[D].Y" not in str(e)


@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
def test_rank_deficiency_unobserved_parameter_named(method):
    prob = Problem()
    prob.add_parameters("pts", np.column_stack([SQUARE, np.zeros(4)]), ids=["A", "B", "C", "D"],
                        components=("X", "Y", "Z"), fixed=np.array([[True] * 3, [True] * 3] + [[False] * 3] * 2))

    def model(p):
        return p[:, :2], [np.broadcast_to(np.eye(2, 3), (p.shape[0], 2, 3))]

    # C and D are observed in X and Y only: nothing observes C.Z or D.Z
    prob.add_observations(ObservationGroup(
        "xy", SQUARE[2:], np.broadcast_to(np.eye(2) * 1e-4, (2, 2, 2)), [("pts", [2, 3])], model,
        ["C", "D"], ("x", "y")))
    with pytest.raises(RankDeficiencyError) as ei:
        solve(prob, method=method)
    e = ei.value
    assert e.null_space == [[("pts[C].Z", 1.0)], [("pts[D].Z", 1.0)]]
    msg = str(e)
    assert "pts[C].Z" in msg and "pts[D].Z" in msg
    assert "2 unknown(s) not touched" in msg
    assert "pts[C].X" not in msg


# ---------------------------------------------------------------------------
# 6. bad covariances
# ---------------------------------------------------------------------------

GOOD = np.array([[2.0, 0.3], [0.3, 1.0]])
BAD = {
    "not positive definite": np.array([[1.0, 2.0], [2.0, 1.0]]),
    "semidefinite": np.array([[1.0, 1.0], [1.0, 1.0]]),
    "negative variance": np.array([[-1.0, 0.0], [0.0, 1.0]]),
    "asymmetric": np.array([[2.0, 0.3], [0.2, 1.0]]),
    "nan": np.array([[2.0, np.nan], [np.nan, 1.0]]),
    "inf": np.array([[np.inf, 0.0], [0.0, 1.0]]),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_covariance_names_member(kind):
    cov = np.stack([GOOD, GOOD, BAD[kind], BAD[kind]])
    prob = Problem()
    prob.add_parameters("pts", np.zeros((4, 2)), ids=["p0", "p1", "p2", "p3"])
    ident = lambda p: (p, [np.broadcast_to(np.eye(2), (p.shape[0], 2, 2))])  # noqa: E731
    with pytest.raises(InputError) as ei:
        ObservationGroup("targets", np.zeros((4, 2)), cov, [("pts", np.arange(4))], ident,
                         ["t0", "t1", "t2", "t3"], ("x", "y"))
    msg = str(ei.value)
    assert "'t2'" in msg and "targets" in msg
    assert "'t0'" not in msg and "'t1'" not in msg and "'t3'" not in msg
    # the same through add_prior: the block id is named
    with pytest.raises(InputError) as ei:
        prob.add_prior("pts", [0, 1, 2, 3], np.zeros((4, 2)), cov)
    assert "'p2'" in str(ei.value) and "'p1'" not in str(ei.value)
    assert prob.groups == []


def test_whitener_whitens():
    rng = np.random.default_rng(8)
    A = rng.normal(size=(5, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    Linv = whitener(cov)
    np.testing.assert_allclose(Linv @ cov @ np.swapaxes(Linv, 1, 2), np.broadcast_to(np.eye(3), cov.shape),
                               atol=1e-12)
    np.testing.assert_array_equal(np.triu(Linv, 1), 0.0)
    with pytest.raises(InputError, match="sigma0"):
        Problem(0.0)


def test_rounding_level_asymmetry_is_accepted():
    # (R @ (3.4524143486308922·I)) @ R.T as numpy computes it for some rotation R
    cov = np.array([[3.4524143486308922, -4.097160139914077e-17],
                    [-1.092513703217492e-16, 3.4524143486308922]])
    assert np.max(np.abs(cov - cov.T)) / np.max(np.abs(cov)) < 1e-16
    whitener(cov[None], ids=["p"])


# ---------------------------------------------------------------------------
# 7. iteration history and stopping rules
# ---------------------------------------------------------------------------

T = np.linspace(0.0, 2.0, 12)
EXP_TRUE = np.array([2.0, -0.7])


def _exp_fit(start=(1.5, -0.4), sigma0=1.0, seed=21):
    """y = a·exp(b t), heteroscedastic independent errors."""
    rng = np.random.default_rng(seed)
    sd = 0.01 * (1 + T)
    y = EXP_TRUE[0] * np.exp(EXP_TRUE[1] * T) + sd * rng.normal(size=T.size)

    def model(ab):
        a, b = ab[:, :1], ab[:, 1:]
        e = np.exp(b * T)
        return a * e, [np.stack([e, a * T * e], axis=2)]

    prob = Problem(sigma0)
    prob.add_parameters("ab", np.array([start]), ids=["c"], components=("a", "b"))
    prob.add_observations(ObservationGroup("y", y[None], np.diag(sd ** 2)[None], [("ab", [0])], model,
                                           ["curve"], tuple(f"t{i}" for i in range(T.size))))

    def cost(ab):
        return float(np.sum(((ab[0] * np.exp(ab[1] * T) - y) / sd) ** 2))
    return prob, cost


def test_iteration_history_and_sigma0_rule():
    prob, cost = _exp_fit(sigma0=0.5)
    x0 = prob.get_vector().copy()
    res = solve(prob, stop="wong1974")
    h = res.history
    assert res.status == "converged" and res.converged
    assert "σ0 changed by less than 0.01·σ0" in res.message and "wong1974" in res.message
    assert h[0].number == 0 and h[0].corrections is None
    assert h[0].cost == pytest.approx(cost(x0), rel=1e-12)
    red = T.size - 2
    assert h[0].sigma0 == pytest.approx(0.5 * math.sqrt(cost(x0) / red), rel=1e-12)
    x = x0.copy()
    for k, it in enumerate(h[1:], start=1):
        assert it.number == k
        assert it.corrections.shape == (2,)
        assert it.damping == 0.0
        x = x + it.corrections
        assert it.cost == pytest.approx(cost(x), rel=1e-10)
        assert it.sigma0 == pytest.approx(0.5 * math.sqrt(cost(x) / red), rel=1e-10)
    np.testing.assert_allclose(res.x, x, rtol=1e-14)
    assert res.iterations == len(h) - 1 >= 3
    s = np.array([it.sigma0 for it in h])
    assert np.all(np.diff(s) <= 1e-12 * s[0])          # m0 decreasing
    assert s[0] > 10 * s[-1]
    dm = np.abs(np.diff(s))
    assert dm[-1] < 0.01 * 0.5 and np.all(dm[:-1] >= 0.01 * 0.5)  # stopped at the first time the rule held

    # the rule is in units of the a priori σ0 (0.5 here), and stops at the first
    # iteration where it holds: m0 runs 10.2, 1.00, 0.5446, 0.5444, ...
    stops = {}
    for rtol in (5.0, 0.6, 0.01, 1e-9):
        rr = solve(_exp_fit(sigma0=0.5)[0], stop="wong1974", sigma0_rtol=rtol)
        assert rr.status == "converged"
        d = np.abs(np.diff([it.sigma0 for it in rr.history]))
        assert d[-1] < rtol * 0.5 and np.all(d[:-1] >= rtol * 0.5), (rtol, d)
        stops[rtol] = rr.iterations
    assert stops[5.0] == 2 and stops[0.6] == 3 and stops[0.01] == res.iterations == 3 and stops[1e-9] >= 5

    # max_correction_ratio of iteration 1: |Δ| / σ at the start values — the
    # a priori σ there, since m0 ≫ σ0 at the start (the smaller of the two)
    J0 = prob_J(x0)
    assert cost(x0) / red > 1
    sd0 = np.sqrt(np.diag(np.linalg.inv(J0.T @ J0)))
    assert h[1].max_correction_ratio == pytest.approx(np.max(np.abs(h[1].corrections) / sd0), rel=1e-8)


def prob_J(ab):
    sd = 0.01 * (1 + T)
    e = np.exp(ab[1] * T)
    return np.column_stack([e, ab[0] * T * e]) / sd[:, None]


def test_correction_tol_rule_and_max_iterations():
    res = solve(_exp_fit()[0], correction_tol=1e-6)
    assert res.status == "converged"
    assert "all corrections below 1e-06·σ" in res.message
    ratios = [it.max_correction_ratio for it in res.history[1:]]
    assert ratios[-1] < 1e-6 and all(q >= 1e-6 for q in ratios[:-1])
    ref = solve(_exp_fit()[0], correction_tol=1e-12, max_iterations=100)
    np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=1e-6 * np.sqrt(np.diag(ref.covariance())).max())
    assert not res.validity().any()

    lim = solve(_exp_fit()[0], correction_tol=1e-300, max_iterations=2)
    assert lim.status == "max_iterations" and not lim.converged
    assert "(2)" in lim.message and lim.message.startswith("not converged")
    assert len(lim.history) == 3 and lim.iterations == 2
    np.testing.assert_allclose(lim.x, np.array([1.5, -0.4]) + lim.history[1].corrections
                               + lim.history[2].corrections, rtol=1e-14)

    none = solve(_exp_fit()[0], max_iterations=0)
    assert none.status == "max_iterations" and len(none.history) == 1
    np.testing.assert_array_equal(none.x, [1.5, -0.4])
    np.testing.assert_array_equal(none.last_correction, [0.0, 0.0])
    assert none.validity_summary().endswith("no iteration was made")
    with pytest.raises(ValueError):
        solve(_exp_fit()[0], max_iterations=-1)
    with pytest.raises(ValueError):
        solve(_exp_fit()[0], method="newton")


# ---------------------------------------------------------------------------
# 8. oscillation and divergence; Levenberg–Marquardt
# ---------------------------------------------------------------------------

def _atan_problem():
    # GN on atan: x ← x − atan(x)(1+x²) overshoots for |x0| > 1.39 and alternates sign
    return scalar_problem(np.arctan, lambda x: 1 / (1 + x ** 2), 1.5, [0.001, -0.001])


def test_gauss_newton_oscillates_on_atan():
    res = solve(_atan_problem())
    assert res.status == "oscillating" and not res.converged
    assert "reversed direction" in res.message
    xs = 1.5 + np.cumsum([it.corrections[0] for it in res.history[1:]])
    assert np.all(np.sign(xs[1:]) == -np.sign(xs[:-1]))   # alternating
    assert np.all(np.abs(np.diff(np.abs(xs))) > 0)
    assert abs(res.x[0]) > 100
    # Wong's test alone passes here (σ is huge out at x > 100); the verdict does not.
    v = res.verdict()
    assert v.level == "not reliable" and v.words.startswith("σ NOT reliable: not converged (oscillating)")


def test_levenberg_marquardt_converges_on_atan():
    res = solve(_atan_problem(), method="levenberg-marquardt")
    assert res.status == "converged", res.message
    # the minimum of Σ(atan x − l)² with l = ±0.001 is x = 0; σ_x = 0.01/√2
    assert abs(res.x[0]) < 1e-3 * 0.01
    costs = [it.cost for it in res.history]
    assert np.all(np.diff(costs) < 0)                      # every accepted step lowers the cost
    assert all(it.damping > 0 for it in res.history[1:])
    assert res.sigma0 == pytest.approx(math.sqrt(2e-6 / 1e-4), rel=1e-6)


def test_gauss_newton_diverges_on_cube_root():
    # r = ∛x: GN gives x ← −2x, cost grows by 2^(2/3) = 1.59 every iteration
    res = solve(scalar_problem(np.cbrt, lambda x: 1 / (3 * np.cbrt(x) ** 2), 1.0, [0.0, 0.0]))
    assert res.status == "diverging"
    assert "cost grew" in res.message
    np.testing.assert_allclose([it.corrections[0] for it in res.history[1:]], [-3.0, 6.0, -12.0], rtol=1e-12)
    c = np.array([it.cost for it in res.history])
    np.testing.assert_allclose(c[1:] / c[:-1], 2 ** (2 / 3), rtol=1e-12)


def test_gauss_newton_non_finite_is_diverging_and_restores_values():
    # exp(x) = 1 from x0 = −50: the GN step lands at ≈ e^50 and exp overflows
    prob = scalar_problem(np.exp, np.exp, -50.0, [1.0, 1.0])
    res = solve(prob)
    assert res.status == "diverging" and "non-finite" in res.message
    assert len(res.history) == 1
    np.testing.assert_array_equal(res.x, [-50.0])
    np.testing.assert_array_equal(prob.parameter_sets["x"].values, [[-50.0]])


def test_levenberg_marquardt_does_not_claim_convergence_when_stuck():
    res = solve(scalar_problem(np.exp, np.exp, -50.0, [1.0, 1.0]), method="levenberg-marquardt")
    assert res.status != "converged" or abs(res.x[0]) < 1.0


def test_levenberg_marquardt_on_linear_problem_equals_gauss_newton():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(6, 2, 3))
    l = rng.normal(size=(6, 2))
    cov = np.broadcast_to(np.array([[1.0, 0.6], [0.6, 2.0]]), (6, 2, 2))

    def build():
        p = Problem()
        p.add_parameters("b", np.zeros((1, 3)))
        p.add_observations(ObservationGroup("o", l, cov, [("b", np.zeros(6, int))], linear_model(B),
                                            [str(i) for i in range(6)], ("u", "w")))
        return p
    gn = solve(build(), correction_tol=1e-10)
    lm = solve(build(), method="levenberg-marquardt", correction_tol=1e-10)
    assert lm.converged
    np.testing.assert_allclose(lm.x, gn.x, atol=1e-9)
    np.testing.assert_allclose(lm.covariance(), gn.covariance(), rtol=1e-9)


def test_levenberg_marquardt_records_damping_used():
    rng = np.random.default_rng(4)
    B = rng.normal(size=(8, 1, 2))
    l = rng.normal(size=(8, 1))
    p = Problem()
    p.add_parameters("b", np.zeros((1, 2)))
    p.add_observations(ObservationGroup("o", l, np.ones((8, 1, 1)), [("b", np.zeros(8, int))],
                                        linear_model(B), [str(i) for i in range(8)], ("u",)))
    _, J = p.linearize()
    s_max = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)[0]
    lam0 = 1e-3 * s_max ** 2      # the documented initial damping; accepted at once on a linear problem
    res = solve(p, method="levenberg-marquardt")
    assert res.history[1].damping == pytest.approx(lam0, rel=1e-12)


# ---------------------------------------------------------------------------
# 9. Wong's validity test
# ---------------------------------------------------------------------------

LIN_SD = math.sqrt(0.005)   # a priori σ of 'lin' (two observations of variance 0.01)


def _validity_problem():
    """Set 'lin' is observed directly and starts 1.5 a priori σ from its
    least-squares value 4.0 (linear: one iteration corrects it exactly); set
    'ab' is the exponential fit from a poor start."""
    prob, _ = _exp_fit(start=(1.0, -0.1))
    prob.add_parameters("lin", [[4.0 + 1.5 * LIN_SD]], ids=["k"], components=("v",))
    prob.add_observations(ObservationGroup(
        "lin obs", [[3.9, 4.1]], np.array([[[0.01, 0.0], [0.0, 0.01]]]), [("lin", [0])],
        lambda v: (np.repeat(v, 2, axis=1), [np.ones((1, 2, 1))]), ["k"], ("u", "w")))
    return prob


def test_wong_validity_flags_large_last_correction():
    res = solve(_validity_problem(), max_iterations=1)
    assert res.labels == ["ab[c].a", "ab[c].b", "lin[k].v"]
    dx = res.last_correction
    np.testing.assert_array_equal(dx, res.history[1].corrections)
    assert dx[2] == pytest.approx(-1.5 * LIN_SD, rel=1e-10)
    sd_pri = np.sqrt(np.diag(res.covariance("a priori")))
    assert sd_pri[2] == pytest.approx(LIN_SD, rel=1e-10)
    vf = res.variance_factor
    assert vf > 1.5 ** 2         # so 'lin' passes under the a posteriori scale
    np.testing.assert_allclose(np.sqrt(np.diag(res.covariance("a posteriori"))), sd_pri * math.sqrt(vf), rtol=1e-12)
    expected = {"a priori": [True, True, True], "a posteriori": [True, True, False]}
    for scale, flags in expected.items():
        ratio = np.abs(dx) / np.sqrt(np.diag(res.covariance(scale)))
        assert ratio[0] > 3 and ratio[1] > 3
        np.testing.assert_array_equal(res.validity(scale), flags)
        summary = res.validity_summary(scale)
        assert f"Wong's test failed for {sum(flags)} of 3" in summary
        assert "ab[c].a" in summary and "ab[c].b" in summary
        assert ("lin[k].v" in summary) == flags[2]
    np.testing.assert_array_equal(res.validity(), expected["a posteriori"])


def test_wong_validity_passes_when_converged():
    res = solve(_validity_problem(), max_iterations=50)
    assert res.converged
    ratio = np.abs(res.last_correction) / np.sqrt(np.diag(res.covariance()))
    assert np.all(ratio < 0.1)
    assert not res.validity().any() and not res.validity("a priori").any()
    assert res.validity_summary().startswith("Wong's test passed")
    assert res.verdict().reliable, res.verdict().words
    assert not res.warnings


# ---------------------------------------------------------------------------
# 10. derivative helpers
# ---------------------------------------------------------------------------

def _f(x):
    return np.array([np.sin(x[0]) * np.exp(x[1]), x[0] ** 2 * x[1] ** 3, np.log(x[0]) / x[1]])


def _f_jac(x):
    a, b = x
    return np.array([[np.cos(a) * np.exp(b), np.sin(a) * np.exp(b)],
                     [2 * a * b ** 3, 3 * a ** 2 * b ** 2],
                     [1 / (a * b), -np.log(a) / b ** 2]])


def test_complex_step_and_numerical_jacobian():
    x = np.array([0.7, 1.3])
    np.testing.assert_allclose(complex_step_jacobian(_f, x), _f_jac(x), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(numerical_jacobian(_f, x), _f_jac(x), rtol=1e-8, atol=1e-9)
    assert complex_step_jacobian(_f, x).shape == (3, 2)


def test_check_group_jacobian():
    rng = np.random.default_rng(9)
    a = rng.normal(size=(5, 2)) + 3.0
    b = rng.normal(size=(5, 2))
    assert check_group_jacobian(distance_model, a, b) < 1e-8
    assert check_group_jacobian(dot_model, a, b) < 1e-8
    assert check_group_jacobian(local_frame_model, a * 10, np.column_stack([b, [0.1, 0.2, 0.3, -0.4, 1.0]])) < 1e-8

    def wrong(a, b):
        d, (Ja, Jb) = dot_model(a, b)
        Ja = Ja.copy()
        Ja[:, :, 1] *= 1.1    # ∂/∂a_1 = b_1 reported as 1.1·b_1
        return d, [Ja, Jb]

    # relative error of that column: 0.1·max|b_1| / (1.1·max|b_1|)
    assert check_group_jacobian(wrong, a, b) == pytest.approx(0.1 / 1.1, rel=1e-6)


def _distance_network(drop=None):
    from sapgo.lsq import Problem
    from sapgo.observations import horizontal_distance_group
    pts = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [60.0, 70.0]])
    frm = np.array([0, 0, 1, 2, 0, 1, 2])
    to = np.array([3, 1, 3, 3, 2, 2, 1])
    obs = np.hypot(*(pts[to] - pts[frm]).T) + np.array([0.003, -0.002, 0.001, 0.004, -0.001, 0.002, -0.003])
    keep = np.ones(frm.size, bool)
    if drop is not None:
        keep[drop] = False
    p = Problem()
    fixed = np.array([[True, True], [False, True], [False, False], [False, False]])
    p.add_parameters("points", pts + 0.5 * ~fixed, components=("x", "y"), fixed=fixed)
    p.add_observations(horizontal_distance_group(frm[keep], to[keep], obs[keep], 0.002, name="d"))
    return p


def test_group_subset_and_scaled_equal_a_rebuilt_problem():
    from sapgo.lsq import solve
    full = _distance_network()
    vals = {k: ps.values.copy() for k, ps in full.parameter_sets.items()}
    keep = np.ones(7, bool)
    keep[4] = False
    sub = solve(full.copy([full.groups[0].subset(keep, vals)]))
    ref = solve(_distance_network(drop=4))
    np.testing.assert_allclose(sub.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sub.N_inv, ref.N_inv, rtol=1e-12)
    assert sub.redundancy == ref.redundancy == 1
    # A variance factor f leaves x alone, multiplies N⁻¹ by f and divides m0 by √f.
    sc = solve(full.copy([full.groups[0].scaled(4.0)]))
    # The copies are independent: solving them left the original's values alone.
    np.testing.assert_array_equal(full.parameter_sets["points"].values, _distance_network().parameter_sets["points"].values)
    base = solve(full)
    np.testing.assert_allclose(sc.x, base.x, atol=1e-12)
    np.testing.assert_allclose(sc.N_inv, 4.0 * base.N_inv, rtol=1e-10)
    assert sc.sigma0 == pytest.approx(base.sigma0 / 2.0, rel=1e-12)


def test_whitener_of_an_empty_group_is_empty():
    """A group of no members (e.g. every member dropped by a subset) has an
    empty (0, m, m) whitener, not a reshape error; the ObservationGroup of no
    members builds, and its whitened residuals are empty."""
    from sapgo.lsq._problem import whitener
    for shape in [(0, 1, 1), (0, 3, 3), (2, 0, 0)]:
        W = whitener(np.zeros(shape))
        assert W.shape == shape and W.dtype == float
    np.testing.assert_allclose(whitener(np.array([[[4.0]]])), [[[0.5]]])    # non-empty: unchanged
    g = ObservationGroup("none", np.zeros((0, 2)), np.zeros((0, 2, 2)), [], lambda: (np.zeros((0, 2)), []),
                         [], ("a", "b"))
    assert g.whitener.shape == (0, 2, 2)
    assert (g.whitener @ np.zeros((0, 2, 1))).shape == (0, 2, 1)
