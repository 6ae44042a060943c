"""Geodetic surface observation types: closed-form values, analytic Jacobians
against central differences (random geometry in every quadrant, sights near
north where the azimuth jumps from 2π to 0, residuals near ±π), wrapping of
angular residuals, and small adjustments through the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sapgo.lsq import Problem, check_group_jacobian, solve
from sapgo.observations import (
    approximate_orientations,
    azimuth,
    azimuth_group,
    azimuth_model,
    direction,
    direction_group,
    direction_model,
    height_difference,
    height_difference_group,
    horizontal_angle,
    horizontal_angle_group,
    horizontal_angle_model,
    horizontal_distance,
    horizontal_distance_group,
    levelling_sigma,
    slope_distance,
    slope_distance_group,
    slope_distance_model,
    vertical_angle,
    vertical_angle_group,
    vertical_angle_model,
)
from sapgo.observations._planar import wrap_pi

TOL = 1e-6
#: Central-difference step (relative to max(|x|, 1), coordinates ~3 km): large
#: enough that the rounding of angles of size ~2π does not swamp the small
#: derivatives of sights close to north (∂α/∂Y ≈ ΔX/s² → 0), small enough for
#: the truncation error on 100-m sights.
STEP = STEP_NORTH = 1e-5
rng = np.random.default_rng(20240611)


def pairs(n: int = 40, k: int = 2, scale: float = 1000.0):
    """Random from/to points, the offsets spread over all four quadrants.

    Coordinates stay away from 0: the difference steps are relative to
    max(|x|, 1), and a 1e-5 m step would drown a sight's small derivatives in
    the rounding of a ~2π angle.
    """
    a = rng.uniform(-scale, scale, (n, k)) + 3 * scale
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.1
    r = rng.uniform(50.0, 2000.0, n)
    b = a.copy()
    b[:, 0] += r * np.sin(ang)
    b[:, 1] += r * np.cos(ang)
    if k > 2:
        b[:, 2] += rng.uniform(-300, 300, n)
    return a, b


def near_north(n: int = 10, k: int = 2):
    """Sights within 1e-4 rad of north, on both sides (azimuth ≈ 0 or ≈ 2π)."""
    a = rng.uniform(-100, 100, (n, k)) + 3000.0
    eps = np.linspace(-1e-4, 1e-4, n)
    b = a.copy()
    b[:, 0] += 500.0 * np.sin(eps)
    b[:, 1] += 500.0 * np.cos(eps)
    return a, b


# -- closed form ------------------------------------------------------------------

def test_azimuth_quadrants_and_north():
    s = np.zeros((5, 2))
    t = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0], [0.0, 5.0]])
    az, _ = azimuth(s, t)
    np.testing.assert_allclose(az[:, 0], np.radians([45, 135, 225, 315, 0]), atol=1e-15)
    assert np.all((az >= 0) & (az < 2 * np.pi))
    # just west of north: close to 2π, never 2π itself
    az, _ = azimuth(np.zeros((1, 2)), np.array([[-1e-300, 1.0]]))
    assert 0.0 <= az[0, 0] < 2 * np.pi


def test_horizontal_angle_clockwise_from_backsight():
    s = np.zeros((2, 2))
    b = np.array([[0.0, 1.0], [1.0, 0.0]])     # north, east
    f = np.array([[1.0, 0.0], [0.0, 1.0]])     # east, north
    beta, _ = horizontal_angle(s, b, f)
    np.testing.assert_allclose(beta[:, 0], [np.pi / 2, 1.5 * np.pi])


def test_direction_is_azimuth_minus_orientation():
    s, t = np.zeros((1, 2)), np.array([[1.0, 1.0]])
    r, jac = direction(s, t, np.array([[np.radians(50.0)]]))
    assert r[0, 0] == pytest.approx(np.radians(355.0))
    assert jac[2][0, 0, 0] == -1.0


def test_distances_and_heights():
    a = np.array([[0.0, 0.0, 10.0]])
    b = np.array([[3.0, 4.0, 22.0]])
    assert horizontal_distance(a, b)[0][0, 0] == pytest.approx(5.0)
    assert slope_distance(a, b)[0][0, 0] == pytest.approx(13.0)
    assert slope_distance(a, b, from_dh=1.5, to_dh=1.5)[0][0, 0] == pytest.approx(13.0)
    assert slope_distance(a, b, from_dh=0.0, to_dh=-12.0)[0][0, 0] == pytest.approx(5.0)
    assert height_difference(a, b)[0][0, 0] == pytest.approx(12.0)
    assert height_difference(a[:, 2:], b[:, 2:])[0][0, 0] == pytest.approx(12.0)
    assert float(levelling_sigma(0.006, 250.0)) == pytest.approx(0.003)
    # horizontal quantities ignore Z, with a zero Jacobian for it
    _, (Ja, Jb) = horizontal_distance(a, b)
    assert Ja[0, 0, 2] == 0.0 and Jb[0, 0, 2] == 0.0


def test_vertical_and_zenith_angle_wolf_geometry():
    """Wolf (1979) p. 87: P 400 m above the stations, 300 m away → 59.033 gon."""
    a = np.array([[1200.0, 900.0, 900.0]])
    p = np.array([[900.0, 900.0, 1300.0]])
    e, _ = vertical_angle(a, p)
    z, _ = vertical_angle(a, p, zenith=True)
    assert e[0, 0] * 200 / np.pi == pytest.approx(59.0334, abs=1e-4)
    assert e[0, 0] + z[0, 0] == pytest.approx(np.pi / 2)
    # downwards: negative vertical angle, zenith angle beyond 90°
    e2, _ = vertical_angle(p, a)
    assert e2[0, 0] == pytest.approx(-e[0, 0])


# -- Jacobians against finite differences ------------------------------------------

@pytest.mark.parametrize("k", [2, 3])
def test_jacobian_horizontal_distance(k):
    a, b = pairs(k=k)
    assert check_group_jacobian(horizontal_distance, a, b) < TOL


@pytest.mark.parametrize("k", [2, 3])
def test_jacobian_azimuth_all_quadrants_and_north(k):
    for (a, b), step in ((pairs(k=k), STEP), (near_north(k=k), STEP_NORTH)):
        obs = azimuth(a, b)[0][:, 0] + rng.normal(0, 1e-5, a.shape[0])
        assert check_group_jacobian(azimuth_model(obs), a, b, rel_step=step) < TOL


def test_jacobian_azimuth_residual_near_pi():
    """Observation ≈ prediction + π: the residual is near the cut, the model
    still continuous on each side of it."""
    a, b = pairs()
    pred = azimuth(a, b)[0][:, 0]
    obs = pred + np.pi - 1e-3
    assert check_group_jacobian(azimuth_model(obs), a, b, rel_step=STEP) < TOL


@pytest.mark.parametrize("k", [2, 3])
def test_jacobian_horizontal_angle(k):
    s, f = pairs(k=k)
    a2, b2 = pairs(k=k)
    b = s + (b2 - a2)[::-1]              # another sight from the same station
    obs = horizontal_angle(s, b, f)[0][:, 0] + 1e-5
    assert check_group_jacobian(horizontal_angle_model(obs), s, b, f, rel_step=STEP) < TOL
    # backsight or foresight due north of the station
    s2, f2 = near_north(k=k)
    b2 = s2 + rng.uniform(100, 500, (s2.shape[0], k))
    obs2 = horizontal_angle(s2, b2, f2)[0][:, 0]
    assert check_group_jacobian(horizontal_angle_model(obs2), s2, b2, f2, rel_step=STEP_NORTH) < TOL
    obs3 = horizontal_angle(s2, f2, b2)[0][:, 0]
    assert check_group_jacobian(horizontal_angle_model(obs3), s2, f2, b2, rel_step=STEP_NORTH) < TOL


def test_jacobian_direction():
    s, t = pairs()
    o = rng.uniform(0, 2 * np.pi, (s.shape[0], 1))
    obs = direction(s, t, o)[0][:, 0] - 2e-5
    assert check_group_jacobian(direction_model(obs), s, t, o, rel_step=STEP) < TOL
    # reading near zero: azimuth ≈ orientation
    s2, t2 = near_north()
    o2 = np.zeros((s2.shape[0], 1))
    assert check_group_jacobian(direction_model(np.zeros(s2.shape[0])), s2, t2, o2, rel_step=STEP_NORTH) < TOL


def test_jacobian_slope_distance_and_vertical_angles():
    a, b = pairs(k=3)
    fdh, tdh = rng.uniform(1, 2, a.shape[0]), rng.uniform(0, 2, a.shape[0])
    assert check_group_jacobian(slope_distance_model(fdh, tdh), a, b) < TOL
    assert check_group_jacobian(vertical_angle_model(fdh, tdh), a, b) < TOL
    assert check_group_jacobian(vertical_angle_model(fdh, tdh, zenith=True), a, b) < TOL
    # 4-component blocks: zero Jacobian beyond Z
    a4 = np.hstack([a, rng.normal(size=(a.shape[0], 1))])
    _, (Ja, Jb) = vertical_angle(a4, b)
    assert Ja.shape == (a.shape[0], 1, 4) and np.all(Ja[:, 0, 3] == 0.0)


def test_jacobian_height_difference():
    a, b = pairs(k=3)
    assert check_group_jacobian(lambda x, y: height_difference(x, y, 2), a, b) < TOL


# -- wrapping ----------------------------------------------------------------------

def test_wrap_pi_range():
    x = np.array([np.pi, -np.pi, 3 * np.pi, 0.0, 2 * np.pi - 1e-9, -1e-9, 7.0])
    w = wrap_pi(x)
    assert np.all((w > -np.pi) & (w <= np.pi))
    np.testing.assert_allclose(w, [np.pi, np.pi, np.pi, 0.0, -1e-9, -1e-9, 7.0 - 2 * np.pi], atol=1e-12)


def test_angular_residuals_wrapped_across_north():
    """Observed 359.9999°, computed 0.0001°: residual +0.0002°, not −359.9998°."""
    eps = np.radians(1e-4)
    s = np.zeros((1, 2))
    t = np.array([[500 * np.sin(eps), 500 * np.cos(eps)]])
    p = Problem()
    p.add_parameters("points", np.vstack([s, t]), fixed=True)
    p.add_parameters("orientations", [[2 * np.pi - eps]])
    p.add_observations(azimuth_group([0], [1], [2 * np.pi - eps], 1e-5))
    p.add_observations(direction_group([0], [1], [0], [eps], 1e-5))
    p.add_observations(horizontal_angle_group([0], [1], [1], [2 * np.pi - 1e-7], 1e-5, name="angle"))
    res = p.residuals()
    assert res["azimuths"][0, 0] == pytest.approx(2 * eps, rel=1e-6)
    assert res["directions"][0, 0] == pytest.approx(eps, rel=1e-6)
    assert res["angle"][0, 0] == pytest.approx(1e-7, rel=1e-6)


def test_approximate_orientations_circular_mean():
    pts = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 0.0]])
    o_true = np.radians(359.0)
    az = np.array([0.0, np.pi / 2])
    obs = (az - o_true) % (2 * np.pi) + [1e-4, -1e-4]
    o = approximate_orientations(pts, [0, 0], [1, 2], [0, 0], obs)
    assert o.shape == (1, 1) and o[0, 0] == pytest.approx(o_true, abs=1e-9)


# -- through the engine -------------------------------------------------------------

def test_resection_by_angles_directions_azimuth_distance():
    """A free point observed by every horizontal type from three fixed points:
    error-free observations give the true point back, from a start 30 m off."""
    pts = np.array([[0.0, 0.0], [1000.0, 100.0], [300.0, 900.0], [450.0, 380.0]])
    truth = pts.copy()
    start = pts.copy()
    start[3] += [30.0, -20.0]
    fixed = np.zeros((4, 2), bool)
    fixed[:3] = True
    p = Problem(sigma0=1.0)
    p.add_parameters("points", start, fixed=fixed, ids=list("ABCP"))
    d = horizontal_distance(truth[[3, 3]], truth[[0, 1]])[0][:, 0]
    p.add_observations(horizontal_distance_group([3, 3], [0, 1], d, 0.002))
    az = azimuth(truth[[0]], truth[[3]])[0][:, 0]
    p.add_observations(azimuth_group([0], [3], az, 1e-5))
    ang = horizontal_angle(truth[[3, 3]], truth[[0, 1]], truth[[1, 2]])[0][:, 0]
    p.add_observations(horizontal_angle_group([3, 3], [0, 1], [1, 2], ang, 1e-5))
    o = 0.7
    r = direction(truth[[2, 2]], truth[[3, 0]], np.full((2, 1), o))[0][:, 0]
    p.add_parameters("orientations", [[0.6]])
    p.add_observations(direction_group([2, 2], [3, 0], [0, 0], r, 1e-5))
    res = solve(p, correction_tol=1e-10)
    assert res.converged
    np.testing.assert_allclose(res.values["points"][3], truth[3], atol=1e-8)
    assert res.values["orientations"][0, 0] == pytest.approx(o, abs=1e-10)


def test_3d_intersection_by_slope_distances_vertical_angles_levelling():
    pts = np.array([[0.0, 0.0, 100.0], [800.0, 50.0, 120.0], [200.0, 700.0, 90.0], [400.0, 300.0, 180.0]])
    start = pts.copy()
    start[3] += [5.0, -4.0, 3.0]
    fixed = np.zeros((4, 3), bool)
    fixed[:3] = True
    p = Problem()
    p.add_parameters("points", start, fixed=fixed)
    fr, to = np.array([0, 1, 2]), np.array([3, 3, 3])
    p.add_observations(slope_distance_group(fr, to, slope_distance(pts[fr], pts[to], 1.5, 1.2)[0][:, 0], 0.003,
                                            from_dh=1.5, to_dh=1.2))
    p.add_observations(vertical_angle_group(fr, to, vertical_angle(pts[fr], pts[to], 1.5, 1.2, zenith=True)[0][:, 0],
                                            1e-5, zenith=True, from_dh=1.5, to_dh=1.2))
    p.add_observations(height_difference_group([0], [3], [80.0], 0.001))
    res = solve(p, correction_tol=1e-10)
    assert res.converged
    np.testing.assert_allclose(res.values["points"][3], pts[3], atol=1e-8)


def test_constructor_input_checks():
    with pytest.raises(ValueError, match="indices"):
        horizontal_distance_group([0, 1], [1], [1.0, 2.0], 0.01)
    with pytest.raises(ValueError, match="standard deviations"):
        azimuth_group([0, 1], [1, 0], [1.0, 2.0], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="3-component"):
        slope_distance(np.zeros((1, 2)), np.ones((1, 2)))
    g = horizontal_angle_group([0], [1], [2], [1.0], 1e-5)
    assert g.ids == ["0-1-2"] and g.covariance.shape == (1, 1, 1)
    assert horizontal_distance_group([0], [1], [5.0], 0.01, ids=["A→B"]).ids == ["A→B"]
    assert math.isclose(vertical_angle_group([0], [1], [0.1], 1e-5).covariance[0, 0, 0], 1e-10)
