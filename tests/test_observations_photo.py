"""Photogrammetric observation types: Eq. (2.21) literally, Jacobians against
finite differences, resection and intersection, and a synthetic block."""

from __future__ import annotations

import numpy as np
import pytest
from blocks import block_problem, make_block

from sapgo.geometry.camera import collinearity
from sapgo.lsq import Problem, check_group_jacobian, solve
from sapgo.observations.attitude import attitude_group
from sapgo.observations.camera_range import range_group, range_model
from sapgo.observations.image import image_group, image_model
from sapgo.observations.station import station_position_group


def eq221(x_p, y_p, f, Xc, Yc, Zc, om, ph, ka, X, Y, Z):
    """Eq. (2.21) solved for x, y, with the m_ij printed under Eq. (4.1)."""
    s, c = np.sin, np.cos
    m11, m12, m13 = c(ph) * c(ka), c(om) * s(ka) + s(om) * s(ph) * c(ka), s(om) * s(ka) - c(om) * s(ph) * c(ka)
    m21, m22, m23 = -c(ph) * s(ka), c(om) * c(ka) - s(om) * s(ph) * s(ka), s(om) * c(ka) + c(om) * s(ph) * s(ka)
    m31, m32, m33 = s(ph), -s(om) * c(ph), c(om) * c(ph)
    den = m13 * (X - Xc) + m23 * (Y - Yc) + m33 * (Z - Zc)
    x = x_p - f * (m11 * (X - Xc) + m21 * (Y - Yc) + m31 * (Z - Zc)) / den
    y = y_p - f * (m12 * (X - Xc) + m22 * (Y - Yc) + m32 * (Z - Zc)) / den
    return x, y


def random_geometry(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    st = np.column_stack([rng.uniform(-500, 500, (n, 2)), rng.uniform(1000, 2000, n),
                          rng.normal(0, 0.1, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    pt = np.column_stack([st[:, :2] + rng.uniform(-300, 300, (n, 2)), rng.uniform(-50, 50, n)])
    io = np.column_stack([rng.normal(0, 1e-4, (n, 2)), rng.uniform(0.08, 0.3, n)])
    return st, pt, io


def test_collinearity_is_eq_2_21_literally():
    st, pt, io = random_geometry(50)
    xy, *_ = collinearity(st, pt, io)
    x, y = eq221(*io.T, *st.T, *pt.T)
    assert np.allclose(xy[:, 0], x, rtol=0, atol=1e-15) and np.allclose(xy[:, 1], y, rtol=0, atol=1e-15)


def test_vertical_photo_sign_convention():
    """A vertical photograph (ω = φ = κ = 0) over flat ground: a point east (+X)
    of the nadir images at +x, north (+Y) at +y, scale f/H."""
    st = np.array([[0.0, 0.0, 1000.0, 0.0, 0.0, 0.0]])
    xy, *_ = collinearity(st.repeat(2, 0), np.array([[100.0, 0.0, 0.0], [0.0, 50.0, 0.0]]),
                          np.array([[0.0, 0.0, 0.15]]).repeat(2, 0))
    assert np.allclose(xy, [[0.015, 0.0], [0.0, 0.0075]])


def test_image_and_range_jacobians():
    st, pt, io = random_geometry(40, seed=3)
    assert check_group_jacobian(image_model, st, pt, io, rel_step=1e-7) < 1e-6
    assert check_group_jacobian(range_model, st, pt, rel_step=1e-7) < 1e-6


def _problem_with(stations: np.ndarray, group_factory) -> Problem:
    p = Problem()
    p.add_parameters("stations", stations.copy())
    p.add_parameters("points", np.zeros((1, 3)))
    p.add_observations(group_factory())
    return p


def test_station_and_attitude_groups_observe_the_right_components():
    st, _, _ = random_geometry(3, seed=4)
    cov = np.broadcast_to(np.eye(3), (3, 3, 3))
    g = station_position_group([0, 1, 2], st[:, :3] + 1.0, cov, ids=["a", "b", "c"])
    pred, (J,) = g.model(st)
    assert np.allclose(pred, st[:, :3]) and np.allclose(J[:, :, :3], np.eye(3)) and not J[:, :, 3:].any()
    # Attitude near ±180°: the wrapped prediction is within π of the measurement.
    meas = st[:, 3:].copy()
    meas[0, 2] = np.pi - 1e-3
    s = st.copy()
    s[0, 5] = -np.pi + 1e-3
    a = attitude_group([0, 1, 2], meas, cov, ids=["a", "b", "c"])
    pred, _ = a.model(s)
    assert pred[0, 2] - meas[0, 2] == pytest.approx(2e-3)
    assert check_group_jacobian(a.model, s) < 1e-7


def test_joint_station_covariance_equals_separate_when_uncorrelated():
    st, _, _ = random_geometry(3, seed=5)
    meas = st[:, :3] + np.array([[1.0, -2, 0.5], [0.3, 0.2, -1], [2, 1, 1]])
    C = np.diag([1.0, 4, 9, 1, 4, 9, 1, 4, 9])
    g_joint = station_position_group([0, 1, 2], meas, C, ids=["a", "b", "c"])
    g_sep = station_position_group([0, 1, 2], meas, np.array([np.diag([1.0, 4, 9])] * 3), ids=["a", "b", "c"])
    (pj, Jj), (ps, Js) = g_joint.model(st[0:1], st[1:2], st[2:3]), g_sep.model(st)
    assert np.allclose(pj.reshape(3, 3), ps)
    assert np.allclose(np.stack([J[0, 3 * k:3 * k + 3] for k, J in enumerate(Jj)]), Js)


def test_space_resection_recovers_exact_orientation():
    """One photo, fixed control points, error-free image coordinates: the
    adjustment returns the true exterior orientation from a poor start."""
    rng = np.random.default_rng(6)
    truth = np.array([[500.0, -300.0, 1200.0, 0.04, -0.06, 2.5]])
    pts = np.column_stack([rng.uniform(-400, 1400, 8), rng.uniform(-1200, 600, 8), rng.uniform(-30, 30, 8)])
    io = np.array([[1e-5, -2e-5, 0.15]])
    xy, *_ = collinearity(np.repeat(truth, 8, 0), pts, np.repeat(io, 8, 0))
    p = Problem(sigma0=5e-6)
    p.add_parameters("stations", truth + [[40.0, -30.0, 50.0, 0.05, -0.05, 0.1]])
    p.add_parameters("points", pts, fixed=True)
    p.add_parameters("cameras", io, fixed=True)
    p.add_observations(image_group(np.zeros(8, int), np.arange(8), np.zeros(8, int), xy,
                                   np.broadcast_to(np.eye(2) * 25e-12, (8, 2, 2)), ids=[str(i) for i in range(8)]))
    r = solve(p, correction_tol=1e-10)
    assert r.converged
    assert np.allclose(r.values["stations"], truth, rtol=0, atol=1e-7)


def test_space_intersection_sigma_matches_monte_carlo():
    """One point from two fixed photos: σ from N⁻¹ equals the scatter of the
    intersected point over perturbed image coordinates."""
    st = np.array([[0.0, 0.0, 1000.0, 0.0, 0.0, 0.0], [600.0, 0.0, 1000.0, 0.0, 0.0, 0.0]])
    truth = np.array([[300.0, 100.0, 20.0]])
    io = np.array([[0.0, 0.0, 0.15]])
    xy0, *_ = collinearity(st, truth.repeat(2, 0), io.repeat(2, 0))
    sigma = 5e-6
    rng = np.random.default_rng(7)
    est = []
    for k in range(600):
        p = Problem(sigma0=sigma)
        p.add_parameters("stations", st, fixed=True)
        p.add_parameters("points", truth + 1.0)
        p.add_parameters("cameras", io, fixed=True)
        p.add_observations(image_group([0, 1], [0, 0], [0, 0], xy0 + rng.normal(0, sigma, (2, 2)),
                                       np.broadcast_to(np.eye(2) * sigma ** 2, (2, 2, 2)), ids=["a", "b"]))
        r = solve(p, correction_tol=1e-8)
        est.append(r.values["points"][0])
        if k == 0:
            sd = r.std("points", "a priori")[0]
    mc = np.std(est, axis=0, ddof=1)
    # 600 draws: the sample σ is within ±3·σ/sqrt(2·600) ≈ ±8.7 % (3 sd).
    assert np.allclose(mc, sd, rtol=0.087)


def test_block_truth_within_three_sigma_and_schur_equals_dense():
    b = make_block()
    inside, total = 0, 0
    for seed in range(20):
        p, _, _ = block_problem(b, seed=seed)
        r = solve(p)
        assert r.converged
        err = np.concatenate([(r.values["stations"] - b.stations).ravel(), (r.values["points"] - b.points).ravel()])
        sd = np.concatenate([r.std("stations", "a priori").ravel(), r.std("points", "a priori").ravel()])
        inside += int(np.sum(np.abs(err) <= 3 * sd))
        total += err.size
    assert inside / total >= 0.99
    dense = solve(block_problem(b, seed=3, eliminate=False)[0], correction_tol=1e-9)
    schur = solve(block_problem(b, seed=3, eliminate=True)[0], correction_tol=1e-9)
    np.testing.assert_allclose(schur.x, dense.x, rtol=1e-9, atol=1e-9)
    sd_d, sd_s = dense.std("points"), schur.std("points")
    np.testing.assert_allclose(sd_s, sd_d, rtol=1e-9)
    np.testing.assert_allclose(schur.std("stations"), dense.std("stations"), rtol=1e-9)


def test_range_group_in_an_adjustment():
    """A laser range to the nadir point fixes the height of one exposure."""
    st = np.array([[0.0, 0.0, 1000.0, 0.0, 0.0, 0.0]])
    p = Problem(sigma0=1.0)
    p.add_parameters("stations", st + [[0, 0, 7.0, 0, 0, 0]], fixed=np.array([[True] * 2 + [False] + [True] * 3]))
    p.add_parameters("points", np.zeros((1, 3)), fixed=True)
    p.add_observations(range_group([0], [0], [1000.0], 3.0, ids=["r"]))
    r = solve(p, correction_tol=1e-10)
    assert r.values["stations"][0, 2] == pytest.approx(1000.0)
    assert r.std("stations", "a priori")[0, 2] == pytest.approx(3.0)
