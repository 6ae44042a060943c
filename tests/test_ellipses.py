"""Error ellipses and ellipsoids: axes and bearings of hand-made covariances,
the confidence factor against closed forms, coverage at p = 0.95 by Monte
Carlo (a priori and a posteriori), relative ellipses against the explicit
difference covariance (dense, eliminated points, inner constraints), and the
Krumm networks' published σ.

Monte Carlo: the estimator's error of a solved network, linearised at the
solution, is ``N⁻¹ Jᵀ ε`` with ε whitened noise and the whitened residuals
``(I − J N⁻¹ Jᵀ) ε`` give m0 per case. K = 20000 cases: the binomial
(Clopper–Pearson) 99.9 % interval of a 0.95 coverage is about ±0.005.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from blocks import block_problem, make_block
from scipy import stats
from test_inner_constraints_schur import free_network
from test_krumm import read_adj

from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import solve
from sapgo.statistics._ellipses import (
    confidence_ellipses,
    confidence_factor,
    connected_pairs,
    error_ellipses,
    error_ellipsoids,
    joint_covariances,
    point_ellipses,
    relative_covariances,
    relative_ellipses,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "network" / "quadrilateral.dat"
KRUMM = ROOT.parent / "shared" / "data" / "krumm-networks"


def cov_of(a: float, b: float, bearing_deg: float) -> np.ndarray:
    t = np.radians(bearing_deg)
    u = np.array([np.sin(t), np.cos(t)])          # major axis (east, north)
    v = np.array([np.cos(t), -np.sin(t)])
    return a * a * np.outer(u, u) + b * b * np.outer(v, v)


def clopper_pearson(hits: int, n: int, conf: float = 0.999) -> tuple[float, float]:
    a = 1 - conf
    lo = stats.beta.ppf(a / 2, hits, n - hits + 1) if hits else 0.0
    hi = stats.beta.ppf(1 - a / 2, hits + 1, n - hits) if hits < n else 1.0
    return float(lo), float(hi)


def test_axes_and_bearing_of_hand_made_covariances():
    cases = [(3.0, 1.0, 30.0), (2.0, 0.5, 0.0), (2.0, 0.5, 90.0), (5.0, 4.0, 150.0), (1.0, 0.0, 45.0)]
    C = np.array([cov_of(*c) for c in cases])
    a, b, brg = error_ellipses(C)
    np.testing.assert_allclose(a, [c[0] for c in cases], rtol=1e-12)
    np.testing.assert_allclose(b, [c[1] for c in cases], atol=1e-12)
    np.testing.assert_allclose(np.degrees(brg), [c[2] for c in cases], atol=1e-9)
    # Bearing 210° is the same axis as 30°: reported in [0, 180).
    assert np.degrees(error_ellipses(cov_of(3, 1, 210)[None])[2][0]) == pytest.approx(30.0)
    # A circle has no major axis: bearing 0.
    assert error_ellipses(np.eye(2)[None] * 4.0)[2][0] == 0.0
    ell = confidence_ellipses(C, 0.95)
    assert ell.k == pytest.approx(np.sqrt(-2 * np.log(0.05)))      # χ²₂: closed form
    np.testing.assert_allclose(ell.a_conf, ell.k * a)
    np.testing.assert_allclose(ell.mean_position_error ** 2, np.trace(C, axis1=1, axis2=2))
    std = confidence_ellipses(C, None)
    assert std.k == 1.0 and std.probability == pytest.approx(1 - np.exp(-0.5))


def test_contains_uses_axes_and_bearing():
    ell = confidence_ellipses(cov_of(3.0, 1.0, 30.0)[None], None)
    t = np.radians(30.0)
    u, v = np.array([np.sin(t), np.cos(t)]), np.array([np.cos(t), -np.sin(t)])
    pts = np.array([2.99 * u, 3.01 * u, 0.99 * v, 1.01 * v, 1.5 * v])[:, None, :]
    assert ell.contains(pts)[:, 0].tolist() == [True, False, True, False, False]


def test_ellipsoid_axes_and_directions():
    rng = np.random.default_rng(4)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    s = np.array([5.0, 2.0, 0.5])
    C = (Q * s ** 2) @ Q.T
    el = error_ellipsoids(C[None], 0.95)
    np.testing.assert_allclose(el.axes[0], s, rtol=1e-12)
    for j in range(3):
        assert abs(abs(el.directions[0, :, j] @ Q[:, j]) - 1) < 1e-12
        assert el.directions[0, 2, j] >= 0
    assert el.k == pytest.approx(np.sqrt(stats.chi2.ppf(0.95, 3)))
    d = el.directions[0, :, 0]
    assert el.elevation[0, 0] == pytest.approx(np.arcsin(d[2]))
    assert el.bearing[0, 0] == pytest.approx(np.mod(np.arctan2(d[0], d[1]), 2 * np.pi))
    # A vertical axis has elevation 90°.
    v = error_ellipsoids(np.diag([1.0, 4.0, 9.0])[None])
    assert np.degrees(v.elevation[0, 0]) == pytest.approx(90.0)
    assert np.degrees(v.bearing[0, 1]) == pytest.approx(0.0)       # north


def test_confidence_factor_closed_forms():
    for r in (1, 3, 11, 100):
        alpha = 0.05
        # d = 2, a posteriori: GNU Gama's √(r (α^(−2/r) − 1)).
        assert confidence_factor(2, 0.95, r) == pytest.approx(np.sqrt(r * (alpha ** (-2 / r) - 1)), rel=1e-9)
        # d = 1: F(1, r) = t², the two-sided Student interval.
        assert confidence_factor(1, 0.95, r) == pytest.approx(stats.t.ppf(0.975, r), rel=1e-9)
    assert confidence_factor(1, 0.95) == pytest.approx(1.959964, abs=1e-6)
    assert confidence_factor(3, 0.95) == pytest.approx(2.7955, abs=1e-4)
    assert np.isnan(confidence_factor(2, 0.95, 0))
    # Many degrees of freedom: F → χ²/d.
    assert confidence_factor(2, 0.95, 10 ** 7) == pytest.approx(confidence_factor(2, 0.95), rel=1e-5)
    with pytest.raises(ValueError):
        confidence_factor(2, 1.0)


def _linear_cases(res, K: int, seed: int):
    """Errors of the unknowns and variance factors of K linearised replicates."""
    _, J = res.problem.linearize()
    Ninv = res.N_inv
    rng = np.random.default_rng(seed)
    eps = rng.normal(size=(K, J.shape[0]))
    dx = eps @ (Ninv @ J.T).T                                  # (K, p)
    e = eps - dx @ J.T                                         # whitened residuals
    vf = np.sum(e * e, axis=1) / res.redundancy                 # (m0/σ0)² per case
    return dx, vf


def test_confidence_ellipse_coverage_by_monte_carlo():
    res = solve(krumm_problem(read_krumm(EXAMPLE)), correction_tol=1e-10)
    r = res.redundancy
    K = 20000
    dx, vf = _linear_cases(res, K, seed=7)
    index = res.problem.unknown_index()["points"]
    ids = res.problem.parameter_sets["points"].ids
    C_prior = res.block_covariances("points", "a priori")
    for pid in ("C", "D", "E"):
        i = ids.index(pid)
        err = dx[:, index[i, :2]]
        # A priori: the stated σ, k from χ²₂.
        prior = point_ellipses(res, scale="a priori", probability=0.95)
        sel = confidence_ellipses(np.broadcast_to(C_prior[i, :2, :2], (K, 2, 2)), 0.95)
        assert prior.k == sel.k
        hits = int(sel.contains(err).sum())
        lo, hi = clopper_pearson(hits, K)
        assert lo <= 0.95 <= hi, (pid, hits / K)
        # A posteriori: each case's own m0² N⁻¹, k from F(2, r).
        post = confidence_ellipses(vf[:, None, None] * C_prior[i, :2, :2], 0.95, dof=r)
        hits = int(post.contains(err).sum())
        lo, hi = clopper_pearson(hits, K)
        assert lo <= 0.95 <= hi, (pid, hits / K)
        # The χ² factor with an estimated m0 (r = 11) covers clearly less: the test can fail.
        wrong = confidence_ellipses(vf[:, None, None] * C_prior[i, :2, :2], 0.95)
        assert wrong.contains(err).mean() < 0.935
    # Relative ellipse C–D, a posteriori.
    i, j = ids.index("C"), ids.index("D")
    derr = dx[:, index[j, :2]] - dx[:, index[i, :2]]
    Crel = relative_covariances(res, [(i, j)], scale="a priori")[0]
    rel = confidence_ellipses(vf[:, None, None] * Crel, 0.95, dof=r)
    lo, hi = clopper_pearson(int(rel.contains(derr).sum()), K)
    assert lo <= 0.95 <= hi
    # The 3-D form of the same check (ellipsoid of x, y of C and x of D).
    cols = [index[i, 0], index[i, 1], index[j, 0]]
    C3 = res.N_inv[np.ix_(cols, cols)]
    el = error_ellipsoids(vf[:, None, None] * C3, 0.95, dof=r)
    lo, hi = clopper_pearson(int(el.contains(dx[:, cols]).sum()), K)
    assert lo <= 0.95 <= hi


def _explicit_relative(res, set_name, i, j, comps=(0, 1)):
    C = res.covariance_of([(set_name, i), (set_name, j)])
    k = res.problem.parameter_sets[set_name].size
    D = np.zeros((len(comps), 2 * k))
    for t, c in enumerate(comps):
        D[t, c], D[t, k + c] = -1.0, 1.0
    return D @ C @ D.T


def test_relative_ellipse_equals_explicit_difference_covariance():
    res = solve(krumm_problem(read_krumm(EXAMPLE)))
    pairs = connected_pairs(res.problem)
    ids = res.problem.parameter_sets["points"].ids
    # Both ends of A–B are fixed: left out. A–C etc. stay.
    names = {(ids[i], ids[j]) for i, j in pairs}
    assert ("A", "B") not in names and {("A", "C"), ("C", "E"), ("C", "D")} <= names
    rel = relative_ellipses(res, pairs, probability=0.95)
    expl = np.array([_explicit_relative(res, "points", i, j) for i, j in pairs])
    a, b, brg = error_ellipses(expl)
    np.testing.assert_allclose(rel.a, a, rtol=1e-12)
    np.testing.assert_allclose(rel.b, b, rtol=1e-12)
    np.testing.assert_allclose(rel.bearing, brg, atol=1e-12)
    assert rel.k == pytest.approx(confidence_factor(2, 0.95, res.redundancy))
    # The cross covariance matters: without it the ellipse of C–D is larger.
    i, j = ids.index("C"), ids.index("D")
    B = res.block_covariances("points")
    naive = error_ellipses((B[i] + B[j])[None])[0][0]
    assert naive > 1.05 * rel.a[[tuple(p) for p in pairs.tolist()].index((i, j))]


def test_relative_ellipses_with_eliminated_points_and_inner_constraints():
    b = make_block()
    r = solve(block_problem(b, seed=3, eliminate=True)[0])
    pairs = np.array([(0, 5), (3, 40), (10, 11)])
    rel = relative_ellipses(r, pairs, set_name="points")
    expl = np.array([_explicit_relative(r, "points", i, j) for i, j in pairs])
    np.testing.assert_allclose(rel.a, error_ellipses(expl)[0], rtol=1e-9)
    J = joint_covariances(r, "points", pairs)
    np.testing.assert_allclose(J[1], r.covariance_of([("points", 3), ("points", 40)]), rtol=1e-9, atol=1e-15)
    for eliminate in (False, True):
        rf = solve(free_network(eliminate))
        expl = np.array([_explicit_relative(rf, "points", i, j) for i, j in pairs])
        rel = relative_ellipses(rf, pairs, set_name="points")
        np.testing.assert_allclose(rel.a, error_ellipses(expl)[0], rtol=1e-9)


@pytest.mark.skipif(not KRUMM.is_dir(), reason=f"Krumm network data not found at {KRUMM} (../shared/data absent)")
def test_standard_ellipses_agree_with_published_sigma():
    """a² + b² = σx² + σy² and b ≤ σx, σy ≤ a with the published (a
    posteriori) σ of every free point, to the rounding of the printed σ."""
    nets = sorted(KRUMM.glob("2D/*.dat")) + sorted(KRUMM.glob("3D/*.dat"))
    assert nets
    for path in nets:
        net = read_krumm(path)
        res = solve(krumm_problem(net))
        ell = point_ellipses(res, probability=0.95)
        ids = res.problem.parameter_sets["points"].ids
        for pid, (coords, _) in read_adj(path.with_suffix(".adj"), net.dimension).items():
            i = ids.index(pid)
            sx, sy = (float(c[2]) * 1e-2 for c in coords[:2])            # cm in every 2-D/3-D .adj
            hx, hy = (0.5 * 10.0 ** -len(c[2].split(".")[1]) * 1e-2 for c in coords[:2])
            tol = 2 * (sx * hx + sy * hy) + hx * hx + hy * hy
            assert abs(ell.a[i] ** 2 + ell.b[i] ** 2 - (sx * sx + sy * sy)) <= tol, (path.stem, pid)
            assert ell.b[i] <= min(sx, sy) + max(hx, hy) and max(sx, sy) <= ell.a[i] + max(hx, hy)
