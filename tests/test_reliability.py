"""Reliability (Baarda): δ0, minimal detectable bias, external reliability.

* against a brute-force dense computation with explicit B, P and Q_vv, on a
  small plane network and on correlated 3-D observations (dense and with the
  points eliminated);
* the external reliability against re-adjusting with the MDB planted in the
  observation (a levelling network, linear: to rounding; the plane network,
  nonlinear: to the linearisation, ∇/s ≈ 4·10⁻⁵);
* by Monte Carlo: a blunder of the MDB's size is detected by the engine's
  w-test with the stated power, and without it the false-alarm rate is α
  (2000 adjustments each; the binomial 99.9 % interval of a rate 0.80 from
  2000 cases is about ±0.03, of 0.05 about ±0.016).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from blocks import block_problem, make_block
from scipy import stats
from test_brown_camera import convergent_block
from test_outliers import correlated_problem

from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import Problem, outlier_test, solve
from sapgo.lsq._outliers import normal_test_value
from sapgo.observations import height_difference_group, horizontal_distance_group
from sapgo.observations.image import image_group
from sapgo.statistics._reliability import EXTERNAL_LIMIT, noncentrality, reliability

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "network" / "quadrilateral.dat"
KW = dict(correction_tol=1e-10, max_iterations=100)


def dense(result):
    """Explicit B (unwhitened Jacobian), P = Σ⁻¹, N⁻¹, Σ and Q_vv of all observations."""
    p = result.problem
    _, J = p.linearize()
    n = J.shape[0]
    Winv = np.zeros((n, n))
    row = 0
    for g in p.groups:
        k, m = g.observed.shape
        for i in range(k):
            Winv[row:row + m, row:row + m] = g.whitener[i]
            row += m
    L = np.linalg.inv(Winv)
    B = L @ J
    P = Winv.T @ Winv
    Ninv = result.N_inv          # a generalised inverse under inner constraints
    Sigma = L @ L.T
    Qvv = Sigma - B @ Ninv @ B.T
    return B, P, Ninv, Sigma, Qvv


def check_against_brute_force(res, rel, *, rtol=1e-9):
    B, P, Ninv, Sigma, Qvv = dense(res)
    d0 = rel.delta0
    q = np.diag(P @ Qvv @ P)
    r = np.diag(Qvv @ P)
    ok = rel.testable
    np.testing.assert_allclose(rel.redundancy_number, r, atol=max(1e-9, rtol / 100))
    np.testing.assert_allclose(rel.mdb[ok], d0 / np.sqrt(q[ok]), rtol=rtol)
    np.testing.assert_allclose(rel.delta_bar[ok], d0 * np.sqrt((np.diag(P)[ok] - q[ok]) / q[ok]), rtol=1e-6)
    v = np.concatenate([res.residuals[g.name].ravel() for g in res.problem.groups])
    # w is of order 1: 1e-7 absolute is far below any decision on it.
    np.testing.assert_allclose(rel.statistic[ok], (P @ v)[ok] / np.sqrt(q[ok]), rtol=max(rtol, 1e-7), atol=1e-7)
    # External: ∇x = N⁻¹ Bᵀ P e_i ∇_i, the largest point shift and its point.
    dX = Ninv @ B.T @ P[:, ok] * rel.mdb[ok]
    idx = res.problem.unknown_index()[rel.point_set]
    free = idx >= 0
    shifts = np.sqrt(np.sum((dX[np.maximum(idx, 0)] * free[:, :, None]) ** 2, axis=1))   # (points, obs)
    np.testing.assert_allclose(rel.point_shift[ok], shifts.max(axis=0), rtol=rtol, atol=1e-15)
    ids = np.array(res.problem.parameter_sets[rel.point_set].ids, dtype=object)
    moved = shifts.max(axis=0) > 0
    assert np.all(rel.point[ok][moved] == ids[shifts.argmax(axis=0)][moved])
    i = int(np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 2])
    np.testing.assert_allclose(rel.shift(i), Ninv @ B.T @ P[:, i] * rel.mdb[i], rtol=rtol, atol=1e-15)


def test_noncentrality():
    d = noncentrality(0.001, 0.80)
    assert d == pytest.approx(4.13, abs=0.005)
    # Baarda's c + Φ⁻¹(1 − β): the second tail is below 10⁻¹².
    assert d == pytest.approx(stats.norm.isf(0.0005) + stats.norm.isf(0.2), abs=1e-9)
    d = noncentrality(0.05, 0.80)
    c = stats.norm.isf(0.025)
    assert stats.norm.sf(c - d) + stats.norm.cdf(-c - d) == pytest.approx(0.80, abs=1e-12)
    with pytest.raises(ValueError):
        noncentrality(0.001, 1.0)


def test_plane_network_against_brute_force():
    res = solve(krumm_problem(read_krumm(EXAMPLE)), **KW)
    rel = reliability(res)
    assert not rel.correlated.any() and rel.point_set == "points"
    check_against_brute_force(res, rel)
    # Uncorrelated: MDB = δ0 σ/√r, δ̄0 = δ0 √((1 − r)/r), w the outlier test's.
    ot = outlier_test(res)
    r = ot.redundancy_number
    np.testing.assert_allclose(rel.mdb, rel.delta0 * rel.sigma / np.sqrt(r), rtol=1e-9)
    np.testing.assert_allclose(rel.delta_bar, rel.delta0 * np.sqrt(np.maximum(1 - r, 0) / r), atol=1e-6)
    np.testing.assert_allclose(rel.statistic, ot.statistic, rtol=1e-9)
    # A posteriori: σ, MDB and shifts scale by m0/σ0.
    post = reliability(res, scale="a posteriori")
    f = res.sigma0 / res.sigma0_apriori
    np.testing.assert_allclose(post.mdb, f * rel.mdb, rtol=1e-12)
    np.testing.assert_allclose(post.point_shift, f * rel.point_shift, rtol=1e-12)
    np.testing.assert_allclose(post.statistic, outlier_test(res, scale="a posteriori").statistic, rtol=1e-9)
    # The weakest observation is the one with the smallest redundancy number.
    assert rel.weakest == int(np.argmin(r))
    d = rel.as_dict()
    assert d["max_mdb_ratio_at"] == rel.label(rel.weakest) and d["testable"] == 17
    assert "δ0 = 4.13" in rel.summary() and rel.table(limit=3).count("\n") == 5


@pytest.mark.parametrize("eliminate", [False, True])
def test_correlated_observations_against_brute_force(eliminate):
    res = solve(correlated_problem(eliminate), **KW)
    rel = reliability(res, point_set="g", min_redundancy=0.0)
    assert rel.correlated[:30].all() and not rel.correlated[30:].any()
    check_against_brute_force(res, rel, rtol=1e-7)
    # The general formula is not the uncorrelated one here (up to 2 %, far
    # beyond the 1e-7 of the agreement with the brute force).
    simple = rel.delta0 * rel.sigma / np.sqrt(rel.redundancy_number)
    assert np.max(np.abs(rel.mdb[:30] / simple[:30] - 1)) > 1e-2


def free_ring(eliminate: bool, seed: int = 2) -> Problem:
    """A small convergent ring (6 cameras, 25 points) as a free network:
    inner constraints over all points (7 parameters)."""
    from sapgo.geometry.camera import collinearity
    sigma, interior = 1e-3, np.array([0.0, 0.0, 24.0])
    st, pts, ph, pt = convergent_block(6, 25)
    rng = np.random.default_rng(seed)
    xy = collinearity(st[ph], pts[pt], np.tile(interior, (ph.size, 1)))[0] + rng.normal(0, sigma, (ph.size, 2))
    p = Problem(sigma0=sigma)
    p.add_parameters("stations", st + np.r_[[3.0] * 3, [1e-3] * 3] * rng.uniform(-1, 1, st.shape))
    p.add_parameters("points", pts + rng.uniform(-2, 2, pts.shape), eliminate=eliminate)
    p.add_parameters("cameras", interior[None, :], fixed=True)
    p.add_observations(image_group(ph, pt, np.zeros(ph.size, int), xy,
                                   np.broadcast_to(np.eye(2) * sigma ** 2, (ph.size, 2, 2)),
                                   ids=[f"{i}/{j}" for i, j in zip(ph, pt)]))
    p.set_inner_constraints("points", scale=True)
    return p


def test_eliminated_points_and_inner_constraints_equal_dense():
    b = make_block(photos=4, spacing_px=4)
    d = reliability(solve(block_problem(b, seed=3, eliminate=False)[0], correction_tol=1e-9))
    s = reliability(solve(block_problem(b, seed=3, eliminate=True)[0], correction_tol=1e-9))
    ok = d.testable & s.testable
    assert ok.sum() > 0.5 * ok.size          # (two-ray points have untestable coordinates)
    np.testing.assert_allclose(s.mdb[ok], d.mdb[ok], rtol=1e-9)
    np.testing.assert_allclose(s.point_shift[ok], d.point_shift[ok], rtol=1e-9)
    assert np.all(s.point[ok] == d.point[ok])
    # Inner constraints (S-transformation with eliminated points) against the
    # dense constrained solver; normal-equation precision on a convergent ring
    # (see test_inner_constraints_schur): redundancy numbers to 1e-4 absolute,
    # so MDB ∝ 1/√r to 1e-3 relative.
    rd = solve(free_ring(False))
    from sapgo.lsq._datum_schur import TransformedCovariance
    rs = solve(free_ring(True))
    assert isinstance(rs.cov, TransformedCovariance)
    fd, fs = reliability(rd), reliability(rs)
    ok = fd.testable & fs.testable
    np.testing.assert_allclose(fs.mdb[ok], fd.mdb[ok], rtol=1e-3)
    np.testing.assert_allclose(fs.point_shift[ok], fd.point_shift[ok], rtol=1e-3)
    i = int(np.flatnonzero(ok)[7])
    sd = fd.shift(i)
    np.testing.assert_allclose(fs.shift(i), sd, atol=1e-4 * np.abs(sd).max())
    check_against_brute_force(rd, fd, rtol=1e-6)


def levelling(seed: int = 0, blunder: tuple[int, float] | None = None, *, noise: bool = True):
    rng = np.random.default_rng(seed)
    H = np.array([[100.0], [102.1], [98.7], [101.5], [99.9], [103.3], [100.8], [97.6]])
    i = np.array([0, 1, 2, 3, 4, 5, 6, 7, 0, 1, 2, 3, 0, 2, 4, 6])
    j = np.array([1, 2, 3, 4, 5, 6, 7, 0, 4, 5, 6, 7, 2, 5, 7, 3])
    sig = np.linspace(1e-3, 3e-3, i.size)
    dh = (H[j] - H[i])[:, 0] + (rng.normal(0, sig) if noise else 0.0)
    if blunder is not None:
        dh[blunder[0]] += blunder[1]
    p = Problem(sigma0=1e-3)
    p.add_parameters("points", H + 0.01, fixed=np.array([[True]] + [[False]] * 7))
    p.add_observations(height_difference_group(i, j, dh, sig))
    return p


def test_external_reliability_equals_readjusting_with_the_mdb_planted():
    # Linear (levelling): to rounding.
    res = solve(levelling(1), **KW)
    rel = reliability(res)
    for k in (0, 9, 14):
        moved = solve(levelling(1, (k, rel.mdb[k])), **KW)
        np.testing.assert_allclose(moved.x - res.x, rel.shift(k), rtol=1e-8, atol=1e-12)
        dx = np.abs(moved.values["points"] - res.values["points"])[:, 0]
        assert dx.max() == pytest.approx(rel.point_shift[k], rel=1e-8)
        assert res.problem.parameter_sets["points"].ids[int(dx.argmax())] == rel.point[k]
    # Nonlinear (distances and angles): to the linearisation.
    net = read_krumm(EXAMPLE)
    res = solve(krumm_problem(net), **KW)
    rel = reliability(res)
    for k in (1, 4, 12):
        p = krumm_problem(net)
        g = next(g for g in p.groups if g.name == rel.group[k])
        g.observed[rel.member[k], 0] += rel.mdb[k]
        moved = solve(p, **KW)
        np.testing.assert_allclose(moved.x - res.x, rel.shift(k), rtol=0, atol=2e-3 * np.abs(rel.shift(k)).max())
        shift = np.linalg.norm(moved.values["points"] - res.values["points"], axis=1)
        assert shift.max() == pytest.approx(rel.point_shift[k], rel=2e-3)


def test_planted_mdb_is_detected_with_the_stated_power():
    """2000 adjustments with a blunder of the MDB's size in one observation,
    and 2000 without: detection rate 0.80 and false-alarm rate α within their
    binomial 99.9 % intervals."""
    rel = reliability(solve(levelling(0, noise=False), **KW))
    k = 5                                     # r ≈ 0.44: neither weak nor trivial
    assert 0.3 < rel.redundancy_number[k] < 0.9
    K = 2000
    detected = 0
    false_001 = false_05 = 0
    c05 = normal_test_value(0.05)
    n = rel.mdb.size
    for case in range(K):
        ot = outlier_test(solve(levelling(10 + case, (k, rel.mdb[k])), **KW))
        detected += bool(ot.flagged[k])
        # Clean: one fixed observation per case, so the cases are independent.
        clean = outlier_test(solve(levelling(10 + case), **KW))
        t = case % n
        false_001 += bool(clean.flagged[t])
        false_05 += bool(abs(clean.statistic[t]) > c05)
    lo, hi = stats.binom.interval(0.999, K, 0.80)
    assert lo <= detected <= hi, detected / K
    lo, hi = stats.binom.interval(0.999, K, 0.001)
    assert lo <= false_001 <= hi, false_001
    lo, hi = stats.binom.interval(0.999, K, 0.05)
    assert lo <= false_05 <= hi, false_05 / K


def test_not_testable_observation():
    """A point fixed by exactly two distances: their redundancy numbers are 0,
    a blunder there does not show, MDB and δ̄0 are infinite."""
    pts = np.array([(0.0, 0.0), (300.0, 0.0), (0.0, 300.0), (200.0, 250.0), (150.0, -200.0)])
    frm = np.array([0, 1, 2, 0, 1])
    to = np.array([3, 3, 3, 4, 4])       # D from A, B, C (r = 1 between them); W from A and B only
    s = np.linalg.norm(pts[to] - pts[frm], axis=1) + [0.001, -0.002, 0.001, 0.5, 0.0]
    p = Problem(sigma0=1.0)
    p.add_parameters("points", pts + [[0, 0], [0, 0], [0, 0], [0.1, 0.0], [0.3, -0.2]], components=("x", "y"),
                     fixed=np.array([[True, True]] * 3 + [[False, False]] * 2))
    p.add_observations(horizontal_distance_group(frm, to, s, 0.002, name="distances"))
    res = solve(p, **KW)
    rel = reliability(res)
    assert rel.testable.tolist() == [True, True, True, False, False]
    assert np.all(np.isfinite(rel.mdb[:3]))
    assert np.all(np.isinf(rel.mdb[3:])) and np.all(np.isinf(rel.delta_bar[3:]))
    assert np.all(np.isnan(rel.point_shift[3:])) and np.all(np.isnan(rel.statistic[3:]))
    assert "2 not testable" in rel.summary()
    rows = rel.table().splitlines()
    assert all("n/t" in line for line in rows[-3:-1])      # untestable rows come last
    assert np.all(np.isnan(rel.shift(3)))


def test_external_reliability_skipped_above_the_limit(monkeypatch):
    from sapgo.statistics import _reliability
    res = solve(levelling(2), **KW)
    monkeypatch.setattr(_reliability, "EXTERNAL_LIMIT", 10)
    rel = _reliability.reliability(res)
    assert np.all(np.isnan(rel.point_shift)) and "not computed" in rel.external
    assert np.isfinite(rel.mdb).all()
    forced = _reliability.reliability(res, external=True)
    assert np.isfinite(forced.point_shift).all()
    assert EXTERNAL_LIMIT >= 1e7
