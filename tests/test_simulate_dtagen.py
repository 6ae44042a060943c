"""DTAGEN (sapgo.simulate): the true block obeys collinearity, the Apollo 15
strip has the seeds' pattern, Table 1 follows its formula to the printed
digit, the tracking models' draws match their covariances, cases are
reproducible from (seed, case), and a generated strip adjusts with its truth
inside 3σ."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sapgo.bundle import StationPriors, adjust
from sapgo.errors import InputError
from sapgo.geometry import arcsec_to_rad
from sapgo.simulate import (LUNAR_RADIUS, STELLAR_CAMERA_SIGMA, TABLE1_INTERVAL, Approximations,
                            FlightConfiguration, ObservationErrors, TrackingModel, apollo15_strip, generate,
                            table1, true_block)

#: Wong (1974), Table 1, typed from the report: stations 1–11 × σ_V = 0.1, 0.5, 1.0 m/s.
PRINTED_TABLE1 = np.array([
    [0, 0, 0], [4, 20, 40], [6, 29, 57], [7, 35, 70], [8, 40, 81], [9, 45, 90], [10, 50, 99],
    [11, 54, 107], [12, 57, 114], [12, 61, 121], [13, 64, 128]])


@pytest.fixture(scope="module")
def apollo():
    return true_block(apollo15_strip())


def eq_2_21(eo: np.ndarray, X: np.ndarray, io: np.ndarray) -> np.ndarray:
    """Eq. (2.21) and the elements of Eq. (4.1) written out literally, one observation per row."""
    w, p, k = eo[:, 3], eo[:, 4], eo[:, 5]
    cw, sw, cp, sp, ck, sk = np.cos(w), np.sin(w), np.cos(p), np.sin(p), np.cos(k), np.sin(k)
    m11, m12, m13 = cp * ck, cw * sk + sw * sp * ck, sw * sk - cw * sp * ck
    m21, m22, m23 = -cp * sk, cw * ck - sw * sp * sk, sw * ck + cw * sp * sk
    m31, m32, m33 = sp, -sw * cp, cw * cp
    dX, dY, dZ = (X - eo[:, :3]).T
    q = m13 * dX + m23 * dY + m33 * dZ
    x = io[0] - io[2] * (m11 * dX + m21 * dY + m31 * dZ) / q
    y = io[1] - io[2] * (m12 * dX + m22 * dY + m32 * dZ) / q
    return np.column_stack([x, y])


@pytest.mark.parametrize("config", [
    apollo15_strip(),
    apollo15_strip(radius=LUNAR_RADIUS, relief_sigma=800.0, attitude_sigma=0.02, position_sigma=300.0, seed=5,
                   principal_point=(1e-5, -2e-5)),
    FlightConfiguration(0.153, 0.23, 1500.0, 5, strips=3, side_overlap=0.3, relief_sigma=30.0,
                        attitude_sigma=0.01, attitude=(0.0, 0.0, 0.02)),
], ids=["apollo", "sphere-tilted", "block"])
def test_true_image_coordinates_satisfy_collinearity(config):
    t = true_block(config)
    eo, X = t.orientation[t.obs_photo], t.points[t.obs_point]
    assert np.allclose(eq_2_21(eo, X, t.interior), t.xy, rtol=0, atol=1e-15)
    # In the format, and every point on at least two photos.
    assert np.all(np.abs(t.xy - t.interior[:2]) <= 0.5 * np.array(config.format_size) * (1 + 1e-9))
    assert t.rays.min() >= 2


def test_apollo_strip_layout(apollo):
    cfg = apollo.config
    assert (cfg.focal_length, cfg.format_size, cfg.altitude, cfg.n_photos) == (0.0767, (0.114, 0.114), 110.3e3, 11)
    assert cfg.base == pytest.approx(0.4 * 0.114 * 110.3e3 / 0.0767)
    assert np.allclose(cfg.extent, 0.8) and cfg.grid_steps[0] == 2
    assert cfg.grid_spacing[0] == pytest.approx(cfg.base / 2)
    # 25 points on every photo but the two ends, whose outer two columns no
    # other photo sees; 15 shared by neighbours, 5 by photos two apart.
    assert apollo.points_per_photo.tolist() == [15] + [25] * 9 + [15]
    assert apollo.n_points == 21 * 5 and len(apollo.xy) == 9 * 25 + 2 * 15
    assert all(len(apollo.shared_points(i, i + 1)) == 15 for i in range(10))
    assert all(len(apollo.shared_points(i, i + 2)) == 5 for i in range(9))
    assert all(len(apollo.shared_points(i, i + 3)) == 0 for i in range(8))
    # Each interior photo's 25 points form a 5 × 5 pattern at 0.8 of the format.
    for i in range(1, 10):
        xy = apollo.xy[apollo.obs_photo == i]
        assert np.allclose(np.unique(np.round(xy[:, 0], 9)), np.linspace(-0.0456, 0.0456, 5))
        assert np.allclose(np.unique(np.round(xy[:, 1], 9)), np.linspace(-0.0456, 0.0456, 5))
    # The nadir point images at the principal point, straight below the station.
    c = apollo.centre_point
    assert np.allclose(apollo.points[c, :2], apollo.orientation[:, :2])
    assert np.allclose(apollo.ranges, 110.3e3)
    assert np.all(apollo.rays[c][1:-1] == 3)


def test_keeping_single_ray_points_gives_25_on_every_photo():
    t = true_block(apollo15_strip(single_ray_points=True))
    assert t.points_per_photo.tolist() == [25] * 11 and t.n_points == 25 * 5


def test_sphere_points_and_nadir_attitude():
    t = true_block(apollo15_strip(radius=LUNAR_RADIUS))
    X, Y, Z = t.points.T
    assert np.allclose(Z, np.sqrt(LUNAR_RADIUS ** 2 - X ** 2 - Y ** 2) - LUNAR_RADIUS, rtol=0, atol=1e-6)
    assert np.allclose(np.linalg.norm(t.orientation[:, :3] + [0, 0, LUNAR_RADIUS], axis=1), LUNAR_RADIUS + 110.3e3)
    # Cameras follow the local vertical: the nadir point images at the centre.
    rows = [np.flatnonzero((t.obs_photo == i) & (t.obs_point == t.centre_point[i]))[0] for i in range(t.n_photos)]
    assert np.allclose(t.xy[rows], 0.0, rtol=0, atol=1e-12)
    assert np.allclose(t.ranges, 110.3e3)


def test_table1_reproduced_to_the_printed_digit():
    sd = table1()
    assert np.array_equal(np.rint(sd), PRINTED_TABLE1)
    # The formula: σ_k² = (k − 1)(σ_V Δt)² + (v σ_t)², v σ_t = 1.6 m.
    k = np.arange(1, 12)[:, None]
    v = np.array([0.1, 0.5, 1.0])
    expect = np.where(k > 1, np.sqrt((k - 1) * (v * TABLE1_INTERVAL) ** 2 + 1.6 ** 2), 0.0)
    assert np.allclose(sd, expect)
    # Neither Δt at the edge of the admissible range nor a formula without
    # the timing term gives all 30 figures.
    assert not np.array_equal(np.rint(table1(interval=40.40)), PRINTED_TABLE1)
    assert not np.array_equal(np.rint(table1(interval=40.49)), PRINTED_TABLE1)
    assert not any(np.array_equal(np.rint(table1(interval=dt, sigma_t=0.0)), PRINTED_TABLE1)
                   for dt in np.arange(40.0, 41.0, 0.001))


@pytest.mark.parametrize("correlation", ["independent", "random-walk", "velocity"])
def test_tracking_covariance_and_draws(correlation):
    model = TrackingModel(0.5, correlation=correlation)
    steps = np.array([3, 1, 2, 4, 5, 6, 7, 8, 9, 10])          # unsorted on purpose
    C = model.covariance(steps)
    assert C.shape == (30, 30) and np.allclose(C, C.T)
    assert np.linalg.eigvalsh(C).min() > 0
    StationPriors([str(i) for i in steps], np.zeros((10, 3)), C)   # accepted as a joint covariance
    assert np.allclose(np.sqrt(np.diagonal(C))[::3], model.station_sigma(steps))
    if correlation != "velocity":                              # Table 1's marginals
        assert np.allclose(model.station_sigma(np.arange(11)), table1()[:, 1])
    N = 4000
    e = model.draw(np.random.default_rng(12345), steps, size=N).reshape(N, 30)
    # Mean within 4.5 standard errors; each sample covariance entry within
    # 5 of its standard errors sqrt((C_ii C_jj + C_ij²)/N) (900 entries).
    sd = np.sqrt(np.diagonal(C))
    assert np.all(np.abs(e.mean(axis=0)) <= 4.5 * sd / np.sqrt(N))
    S = e.T @ e / N
    se = np.sqrt((np.outer(np.diagonal(C), np.diagonal(C)) + C ** 2) / N)
    assert np.all(np.abs(S - C) <= 5 * se)
    # The correlations the model claims are there (and absent where it says so).
    R = S / np.outer(np.sqrt(np.diagonal(S)), np.sqrt(np.diagonal(S)))
    if correlation == "independent":
        assert np.max(np.abs(R - np.eye(30))) < 0.08
    else:
        assert R[0, 3] > 0.5                                   # X of the stations at 3 and 1 intervals
    assert np.max(np.abs(R[0, [1, 2]])) < 0.08                 # no X–Y, X–Z correlation


def test_tracking_model_rejects_the_epoch_and_bad_values():
    model = TrackingModel(0.1, correlation="velocity")
    assert model.station_sigma([0, 1])[0] == 0.0
    assert np.all(model.draw(np.random.default_rng(0), [0, 2])[0] == 0)
    with pytest.raises(InputError, match="epoch"):
        model.covariance([0, 1, 2])
    with pytest.raises(InputError, match="correlation"):
        TrackingModel(0.1, correlation="shared")
    with pytest.raises(InputError, match="sigma_v"):
        TrackingModel(-1.0)


def test_generate_observations(apollo):
    cfg = apollo.config
    case = generate(cfg, ObservationErrors.wong1974(0.5), np.random.default_rng([7, 0]), truth=apollo)
    b = case.block
    # Photo 1 fixed, error free; stations 2–11 tracked with Table 1's column 2.
    assert b.photos[0].fixed.all() and np.array_equal(b.photos[0].orientation, apollo.orientation[0])
    assert not any(p.fixed.any() for p in b.photos[1:])
    assert list(b.stations.photo) == [str(k) for k in range(2, 12)]
    assert np.array_equal(np.rint(np.sqrt(b.stations.covariance[:, 0, 0])), PRINTED_TABLE1[1:, 1])
    # Altimeter from every station to its nadir point, ±3 m.
    assert list(b.ranges.point) == apollo.centre_point_ids and np.all(b.ranges.sigma == 3.0)
    assert np.all(np.abs(b.ranges.distance - apollo.ranges) < 5 * 3.0)
    # Stellar camera 10″, 20″, 10″ on photos 2–11.
    assert np.allclose(STELLAR_CAMERA_SIGMA, arcsec_to_rad(np.array([10.0, 20.0, 10.0])))
    assert np.allclose(np.sqrt(np.diagonal(b.attitudes.covariance, axis1=1, axis2=2)), STELLAR_CAMERA_SIGMA)
    # Image errors of the stated size; error-free observations kept.
    r = (b.image.xy - apollo.xy) / 5e-6
    assert 0.85 < np.std(r) < 1.15 and abs(np.mean(r)) < 0.2
    assert b.sigma0 == 5e-6 and np.allclose(b.image.covariance, np.eye(2) * 25e-12)
    # Approximations away from the truth, pass points left to intersection.
    assert np.abs(np.array([p.orientation for p in b.photos[1:]])[:, :3] - apollo.orientation[1:, :3]).max() > 10
    assert all(p.role == "pass" and np.all(np.isnan(p.xyz)) for p in b.points)


def test_control_check_and_fixing(apollo):
    cfg = apollo.config
    errs = ObservationErrors(control="corners", control_sigma=10.0, check=("P53",), altimeter_sigma=3.0,
                             fixed_photos=(), fixed_components={"2": "position"})
    case = generate(cfg, errs, np.random.default_rng(3), truth=apollo,
                    approximations=Approximations(point_sigma=50.0))
    roles = {p.id: p for p in case.block.points}
    assert case.control_ids == ["P1", "P5", "P101", "P105"]
    assert all(roles[c].role == "control" and np.allclose(roles[c].covariance, np.eye(3) * 100)
               for c in case.control_ids)
    assert roles["P53"].role == "check" and np.array_equal(roles["P53"].xyz, apollo.points[52])
    # P53 is photo 6's nadir point: the range goes to the next nearest one.
    assert apollo.centre_point_ids[5] == "P53" and case.range_points[5] != "P53"
    assert case.fixed[1].tolist() == [True] * 3 + [False] * 3 and not case.fixed[0].any()
    assert np.array_equal(case.block.photos[1].orientation[:3], apollo.orientation[1, :3])
    assert all(np.all(np.isfinite(p.xyz)) for p in case.block.points)
    r = adjust(case.block, scale="a priori")
    eo, pts = case.true_errors(r)
    eo_sd, pts_sd = case.standard_errors(r)
    assert r.lsq.converged and r.check_ids == ["P53"]
    assert np.array_equal(pts[52], r.check_errors[0]) and np.array_equal(pts_sd[52], r.check_std[0])
    assert np.all(np.isfinite(pts)) and np.all(eo[1, :3] == 0) and np.all(eo_sd[1, :3] == 0)
    cant = ObservationErrors.cantilever()
    assert cant.fixed_photos == ("1",) and cant.fixed_components == (("2", (True,) * 3 + (False,) * 3),)
    assert cant.tracking is None and cant.altimeter_sigma is None and cant.attitude_sigma is None


def test_cases_are_reproducible(apollo):
    cfg = apollo.config
    errs = ObservationErrors.wong1974(0.5, correlation="velocity")

    def arrays(case):
        b = case.block
        return [b.image.xy, b.stations.xyz, b.stations.covariance, b.ranges.distance, b.attitudes.angles,
                np.array([p.orientation for p in b.photos])]
    a = arrays(generate(cfg, errs, np.random.default_rng([11, 4])))
    again = arrays(generate(cfg, errs, np.random.default_rng([11, 4])))
    other = arrays(generate(cfg, errs, np.random.default_rng([11, 5])))
    assert all(np.array_equal(x, y) for x, y in zip(a, again))
    assert not any(np.array_equal(x, y) for x, y in zip(a[:2] + a[3:], other[:2] + other[3:]))
    # The image errors of a case do not depend on which controls are on.
    bare = generate(cfg, ObservationErrors(), np.random.default_rng([11, 4]), truth=apollo)
    assert np.array_equal(bare.block.image.xy, a[0]) and bare.block.stations is None
    # The truth depends on the configuration's seed only.
    rough = [true_block(apollo15_strip(relief_sigma=100.0, seed=s)).points for s in (1, 1, 2)]
    assert np.array_equal(rough[0], rough[1]) and not np.array_equal(rough[0], rough[2])


def test_adjusting_a_generated_apollo_strip(apollo):
    case = generate(apollo.config, ObservationErrors.wong1974(0.5), np.random.default_rng([2024, 0]), truth=apollo)
    start = time.perf_counter()
    r = adjust(case.block, scale="a priori")
    elapsed = time.perf_counter() - start
    assert r.lsq.converged and r.reliable
    eo, pts = case.true_errors(r)
    z = eo[1:, :3] / r.orientation_std[1:, :3]
    assert np.mean(np.abs(z) <= 3) >= 0.9
    # Expected RMS of the stations near the seeds' Tables 2–4 (10–18, 7–11, 6–16 m).
    assert np.all((r.orientation_std[1:, :3] > 3) & (r.orientation_std[1:, :3] < 40))
    eo_sd, pts_sd = case.standard_errors(r)
    assert np.array_equal(eo_sd, r.orientation_std)
    c = apollo.centre_point
    assert np.array_equal(pts_sd[c], r.points_std[[r.point_ids.index(p) for p in apollo.centre_point_ids]])
    zc = pts[c] / pts_sd[c]
    assert np.mean(np.abs(zc) <= 3) >= 0.9
    assert np.all(eo[0] == 0)
    assert elapsed < 10


def test_cantilever_adjusts():
    t = true_block(apollo15_strip())
    case = generate(t.config, ObservationErrors.cantilever(), np.random.default_rng([5, 0]), truth=t)
    assert case.block.stations is None and case.block.ranges is None and case.block.attitudes is None
    r = adjust(case.block, scale="a priori")
    assert r.lsq.converged
    assert np.all(r.orientation_std[1, :3] == 0) and np.all(r.orientation_std[1, 3:] > 0)
    # The error propagation grows along the cantilever.
    assert np.all(np.diff(r.orientation_std[2:, 0]) > 0)


@pytest.mark.parametrize("changes, message", [
    ({"forward_overlap": 1.0}, "forward_overlap"),
    ({"forward_overlap": 60}, "forward_overlap"),
    ({"photos_per_strip": 0}, "photos_per_strip"),
    ({"strips": 0}, "strips"),
    ({"focal_length": 0.0}, "focal_length"),
    ({"grid": 1}, "grid"),
    ({"pattern_extent": 0.75}, "whole number"),
    ({"pattern_extent": 0.6}, "pattern_extent"),
    ({"strips": 2, "side_overlap": 0.0}, "side_overlap"),
    ({"radius": -1.0}, "radius"),
    ({"radius": 100e3}, "half a radian"),
    ({"attitude_sigma": -1.0}, "attitude_sigma"),
])
def test_bad_configuration(changes, message):
    with pytest.raises(InputError, match=message):
        apollo15_strip(**changes)
    assert issubclass(InputError, ValueError)


def test_bad_errors(apollo):
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="image_sigma"):
        ObservationErrors(image_sigma=0.0)
    with pytest.raises(InputError, match="fixed photo '12'"):
        generate(apollo.config, ObservationErrors(fixed_photos=("12",)), rng, truth=apollo)
    with pytest.raises(InputError, match="'Q1'"):
        generate(apollo.config, ObservationErrors(control=("Q1",)), rng, truth=apollo)
    with pytest.raises(InputError, match="both control and check"):
        generate(apollo.config, ObservationErrors(control="corners", check=("P1",)), rng, truth=apollo)
    with pytest.raises(InputError, match="another flight configuration"):
        generate(apollo15_strip(seed=9), ObservationErrors(), rng, truth=apollo)
