"""Inner constraints (free-network, minimum-trace datum) in the engine.

The constrained solution is checked against independent computations at the
adjusted values: with all points as datum points and no other unknowns its
covariance is the pseudo-inverse N⁺ (the minimum-norm, minimum-trace
inverse); with a subset of datum points, or with direction-set orientations
among the unknowns, it is the S-transformation S N⁺ Sᵀ,
S = I − V (Vᵀ E V)⁻¹ Vᵀ E (V the null space of N, E selecting the datum
points' coordinates).
"""

from __future__ import annotations

import numpy as np
import pytest

from sapgo.errors import RankDeficiencyError, SapgoError
from sapgo.lsq import Problem, solve
from sapgo.observations import (
    azimuth,
    azimuth_group,
    direction,
    direction_group,
    height_difference_group,
    horizontal_distance,
    horizontal_distance_group,
    slope_distance,
    slope_distance_group,
)


def distance_network(n=7, seed=1, dim=2):
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0, 2000, (n, dim)) + 5e5
    i, j = np.triu_indices(n, 1)
    f = horizontal_distance if dim == 2 else slope_distance
    d = f(truth[i], truth[j])[0][:, 0] + rng.normal(0, 0.003, i.size)
    p = Problem(sigma0=0.003)
    p.add_parameters("points", truth + rng.normal(0, 0.5, truth.shape), ids=[f"P{k}" for k in range(n)])
    grp = horizontal_distance_group if dim == 2 else slope_distance_group
    p.add_observations(grp(i, j, d, 0.003))
    return p, truth


def null_space(N, d):
    w, V = np.linalg.eigh(N)
    return V[:, :d]


def s_transform(N, d, E):
    V = null_space(N, d)
    S = np.eye(N.shape[0]) - V @ np.linalg.solve(V.T @ E @ V, V.T @ E)
    return S @ np.linalg.pinv(N, rcond=1e-12, hermitian=True) @ S.T


def normal_matrix(problem):
    _, J = problem.linearize()
    return J.T @ J


def test_all_points_gives_the_pseudo_inverse():
    p, _ = distance_network()
    x0 = p.parameter_sets["points"].values.copy()
    ic = p.set_inner_constraints("points")
    assert ic.names() == ["translation X", "translation Y", "rotation about Z"]
    r = solve(p, correction_tol=1e-10)
    assert r.converged
    assert r.redundancy == 21 - 14 + 3
    N = normal_matrix(p)
    np.testing.assert_allclose(r.N_inv, np.linalg.pinv(N, rcond=1e-12, hermitian=True), rtol=1e-7, atol=1e-14)
    # minimum norm: no translation or rotation of the corrections
    x = r.values["points"]
    dx = x - x0
    c = x - x.mean(axis=0)
    assert np.all(np.abs(dx.sum(axis=0)) < 1e-9)
    assert abs(np.sum(-c[:, 1] * dx[:, 0] + c[:, 0] * dx[:, 1])) < 1e-6
    # the trace is smaller than that of any other datum, e.g. two points fixed
    p2, _ = distance_network()
    p2.parameter_sets["points"].fixed[0] = True
    p2.parameter_sets["points"].fixed[1, 1] = True   # P1 lies east of P0: its y fixes the rotation
    r2 = solve(p2, correction_tol=1e-10)
    assert r2.sigma0 == pytest.approx(r.sigma0, rel=1e-9)
    assert np.trace(r.N_inv) < np.sum(r2.std("points", "a priori") ** 2)


def test_subset_of_datum_points_is_the_s_transformation():
    p, _ = distance_network()
    sel = ["P1", "P3", "P4", "P6"]
    p.set_inner_constraints("points", points=sel)
    r = solve(p, correction_tol=1e-10)
    N = normal_matrix(p)
    mask = np.zeros((7, 2))
    mask[[1, 3, 4, 6]] = 1.0
    E = np.diag(mask.ravel())
    Q = s_transform(N, 3, E)
    np.testing.assert_allclose(r.N_inv, Q, rtol=1e-7, atol=1e-13)
    # minimum trace over the datum points, among all datums
    Qall = np.linalg.pinv(N, rcond=1e-12, hermitian=True)
    assert np.trace(E @ r.N_inv) < np.trace(E @ Qall)


def test_directions_with_orientation_unknowns_and_levenberg_marquardt():
    rng = np.random.default_rng(7)
    n = 6
    truth = rng.uniform(0, 3000, (n, 2)) + [2e5, 6e5]
    st, tg = np.nonzero(~np.eye(n, dtype=bool))
    o_true = rng.uniform(0, 2 * np.pi, (n, 1))
    r_obs = direction(truth[st], truth[tg], o_true[st])[0][:, 0] + rng.normal(0, 1e-5, st.size)
    d_obs = horizontal_distance(truth[[0]], truth[[3]])[0][:, 0] + 0.002

    start = truth + rng.normal(0, 0.3, truth.shape)
    o_start = o_true + rng.normal(0, 1e-3, o_true.shape)

    def build():
        p = Problem(sigma0=1e-5)
        p.add_parameters("points", start.copy())
        p.add_parameters("orientations", o_start.copy())
        p.add_observations(direction_group(st, tg, st, r_obs, 1e-5))
        p.add_observations(horizontal_distance_group([0], [3], d_obs, 0.003))
        p.set_inner_constraints("points", points=[0, 1, 2, 3])
        return p

    p = build()
    r = solve(p, correction_tol=1e-10)
    assert r.converged and r.redundancy == st.size + 1 - (2 * n + n) + 3
    N = normal_matrix(p)
    E = np.zeros((3 * n, 3 * n))
    E[np.arange(8), np.arange(8)] = 1.0                # x, y of points 0..3; not the orientations
    np.testing.assert_allclose(r.N_inv, s_transform(N, 3, E), rtol=1e-6, atol=1e-15)
    # the datum points' corrections neither translate nor rotate
    dx = r.values["points"][:4] - start[:4]
    assert np.all(np.abs(dx.sum(axis=0)) < 1e-9)
    # the same by Levenberg–Marquardt
    r_lm = solve(build(), method="levenberg-marquardt", correction_tol=1e-10)
    assert r_lm.converged and r_lm.sigma0 == pytest.approx(r.sigma0, rel=1e-7)
    np.testing.assert_allclose(r_lm.values["points"], r.values["points"], atol=1e-7)


def test_three_d_slope_distances_six_parameter_defect():
    p, _ = distance_network(n=6, seed=3, dim=3)
    p.set_inner_constraints("points")
    assert p.n_constraints() == 6
    r = solve(p, correction_tol=1e-10)
    assert r.converged and r.redundancy == 15 - 18 + 6
    np.testing.assert_allclose(r.N_inv, np.linalg.pinv(normal_matrix(p), rcond=1e-12, hermitian=True),
                               rtol=1e-6, atol=1e-13)


def test_levelling_network_translation_only():
    H = np.array([[100.0], [102.5], [99.0], [101.0]])
    i = np.array([0, 1, 2, 3, 0])
    j = np.array([1, 2, 3, 0, 2])
    dh = (H[j] - H[i])[:, 0] + [0.002, -0.001, 0.001, 0.0, -0.002]
    p = Problem(sigma0=0.001)
    p.add_parameters("points", H + 0.01)
    p.add_observations(height_difference_group(i, j, dh, 0.001))
    p.set_inner_constraints("points")
    assert p.datum.names() == ["translation H"]
    r = solve(p)
    assert abs(np.sum(r.values["points"] - (H + 0.01))) < 1e-12
    np.testing.assert_allclose(r.N_inv, np.linalg.pinv(normal_matrix(p), hermitian=True), atol=1e-14)


def test_constraints_that_are_not_the_defect_are_refused():
    # scale of a distance network: over-constrained
    p, _ = distance_network()
    p.set_inner_constraints("points", scale=True)
    with pytest.raises(SapgoError, match="not the datum defect"):
        solve(p)
    # the rotation missing: the defect stays, named by parameter
    p, _ = distance_network()
    p.set_inner_constraints("points", rotation=False)
    with pytest.raises(RankDeficiencyError):
        solve(p)
    # the rotation of a network with an azimuth
    p, truth = distance_network()
    p.add_observations(azimuth_group([0], [1], azimuth(truth[[0]], truth[[1]])[0][:, 0], 1e-5))
    p.set_inner_constraints("points")
    with pytest.raises(SapgoError, match="not the datum defect"):
        solve(p)
    # one datum point cannot fix a rotation
    p, _ = distance_network()
    p.set_inner_constraints("points", points=["P2"])
    with pytest.raises(SapgoError, match="linearly dependent"):
        solve(p)


def test_argument_checks_and_point_pairs_under_elimination():
    p, _ = distance_network()
    with pytest.raises(ValueError, match="unknown parameter set"):
        p.set_inner_constraints("nope")
    with pytest.raises(ValueError, match="no block"):
        p.set_inner_constraints("points", points=["Q"])
    with pytest.raises(ValueError, match="rotation axes"):
        p.set_inner_constraints("points", rotation=(0,))
    with pytest.raises(ValueError, match="components"):
        p.set_inner_constraints("points", components=(0, 0))
    assert p.n_constraints() == 0
    # Distances couple point pairs: with the set marked for elimination every
    # point stays reduced, and the free network is the dense solver's.
    sols = []
    for elim in (False, True):
        q, _ = distance_network()
        if elim:
            q.eliminated = "points"
        q.set_inner_constraints("points", rotation=True)
        sols.append(solve(q))
    np.testing.assert_allclose(sols[1].x, sols[0].x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sols[1].variances(), sols[0].variances(), rtol=1e-8)
