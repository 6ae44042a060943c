"""SAPGO-A through the Python API (sapgo.bundle): truth within σ on synthetic
blocks, error ellipsoids, check points, Wong's test by station ids, and the
datum diagnosis of singular blocks."""

from __future__ import annotations

import numpy as np
import pytest
from blocks import make_block

from sapgo.bundle import (AttitudePriors, BlockInput, Camera, ImageObservations, Photo, Point, Ranges,
                          StationPriors, adjust, compress_ids, error_ellipsoids, intersect, linear_intersection,
                          ray_directions, similarity_generators, SurfaceObservations)
from sapgo.bundle._datum import jacobian_products
from sapgo.errors import DatumError, InputError, RankDeficiencyError
from sapgo.geometry.camera import collinearity

SIGMA = 5e-6


def to_block(b, *, seed: int = 1, control=None, control_sigma: float | None = 0.05, check=(),
             fix_first: bool = False, start_noise: float = 1.0, stations_sigma: float | None = None,
             attitude_sigma: float | None = None) -> BlockInput:
    """A BlockInput from a tests/blocks.py block: perturbed image coordinates,
    control and approximations; pass points without coordinates."""
    rng = np.random.default_rng(seed)
    xy = b.xy + rng.normal(0, SIGMA, b.xy.shape)
    st0 = b.stations + np.concatenate([rng.normal(0, 5.0 * start_noise, (len(b.stations), 3)),
                                       rng.normal(0, 0.005 * start_noise, (len(b.stations), 3))], axis=1)
    photos = [Photo(str(i + 1), "c", b.stations[i] if fix_first and i == 0 else st0[i], fixed=fix_first and i == 0)
              for i in range(len(b.stations))]
    control = list(b.control if control is None else control)
    pts = []
    for j in range(len(b.points)):
        if j in control:
            if control_sigma is None:
                pts.append(Point(str(j), b.points[j], "control"))
            else:
                pts.append(Point(str(j), b.points[j] + rng.normal(0, control_sigma, 3), "control",
                                 [control_sigma] * 3))
        elif j in check:
            pts.append(Point(str(j), b.points[j], "check"))
        else:
            pts.append(Point(str(j), None, "pass"))
    image = ImageObservations([str(i + 1) for i in b.photo], [str(j) for j in b.point], xy, np.eye(2) * SIGMA ** 2)
    stations = attitudes = None
    others = range(1 if fix_first else 0, len(b.stations))
    if stations_sigma is not None:
        stations = StationPriors([str(i + 1) for i in others],
                                 b.stations[list(others), :3] + rng.normal(0, stations_sigma, (len(others), 3)),
                                 np.eye(3) * stations_sigma ** 2)
    if attitude_sigma is not None:
        attitudes = AttitudePriors([str(i + 1) for i in others],
                                   b.stations[list(others), 3:] + rng.normal(0, attitude_sigma, (len(others), 3)),
                                   np.eye(3) * attitude_sigma ** 2)
    return BlockInput([Camera("c", b.interior[0])], photos, pts, image, stations=stations, attitudes=attitudes)


@pytest.fixture(scope="module")
def block():
    return make_block()


@pytest.fixture(scope="module")
def small():
    """A smaller block for the singular cases, whose diagnosis is dense."""
    return make_block(strips=2, photos=3, spacing_px=3)


def _rays(b, j):
    return int(np.sum(b.point == j))


def test_truth_within_three_sigma_over_seeds(block):
    b = block
    check = [j for j in range(len(b.points)) if _rays(b, j) >= 4 and j not in b.control][::15][:3]
    inside = total = 0
    z = []
    for seed in range(6):
        r = adjust(to_block(b, seed=seed, check=check), scale="a priori")
        assert r.lsq.converged and r.verdict().level != "not reliable"  # caution: the χ² test errs 5 % of the time
        ids = [int(i) for i in r.point_ids]
        err = np.concatenate([(r.orientation - b.stations).ravel(), (r.points - b.points[ids]).ravel()])
        sd = np.concatenate([r.orientation_std.ravel(), r.points_std.ravel()])
        inside += int(np.sum(np.abs(err) <= 3 * sd))
        total += err.size
        assert r.check_ids == [str(j) for j in check]
        assert np.allclose(r.check_errors, r.check_computed - b.points[check])
        z.append(r.check_z)
        # The engine's point blocks are what is reported.
        assert np.allclose(r.points_covariance, r.lsq.block_covariances("points", "a priori"))
    assert inside / total >= 0.99
    z = np.concatenate(z).ravel()
    assert np.mean(np.abs(z) <= 3) >= 0.94 and 0.5 < np.sqrt(np.mean(z ** 2)) < 1.6


def test_a_posteriori_is_a_priori_scaled_by_m0(block):
    blk = to_block(block, seed=3)
    post, prior = adjust(blk), adjust(blk, scale="a priori")
    f = post.sigma0 / post.sigma0_apriori
    assert np.allclose(post.points_std, f * prior.points_std, rtol=1e-9)
    assert np.allclose(post.orientation_std, f * prior.orientation_std, rtol=1e-9)
    assert np.allclose(post.orientation_std_apriori, prior.orientation_std, rtol=1e-9)


def test_error_ellipsoid_axes_are_sqrt_eigenvalues(block):
    r = adjust(to_block(block, seed=2))
    C = r.points_covariance
    w = np.linalg.eigvalsh(C)[:, ::-1]
    assert np.allclose(r.ellipsoid_axes, np.sqrt(w), rtol=1e-10)
    assert np.all(np.diff(r.ellipsoid_axes, axis=1) <= 0)
    V = r.ellipsoid_vectors
    assert np.allclose(np.einsum("nai,nbi->nab", V, V), np.eye(3), atol=1e-10)
    assert np.allclose(np.einsum("na,nai,naj->nij", r.ellipsoid_axes ** 2, V, V), C, rtol=1e-8, atol=1e-14)
    assert np.all(V[:, :, 2] >= -1e-12)
    major = V[:, 0]
    assert np.allclose(np.sin(r.ellipsoid_elevation), major[:, 2])
    assert np.allclose(np.arctan2(major[:, 0], major[:, 1]) % (2 * np.pi), r.ellipsoid_azimuth)
    # Hand-made: major axis up; then along the NE diagonal, horizontal.
    axes, vec, az, el = error_ellipsoids(np.diag([1.0, 4.0, 9.0]))
    assert np.allclose(axes, [[3, 2, 1]]) and el[0] == pytest.approx(np.pi / 2)
    R = np.array([[1, 1, 0], [-1, 1, 0], [0, 0, np.sqrt(2)]]) / np.sqrt(2)   # rows: NE, NW, up
    axes, vec, az, el = error_ellipsoids(R.T @ np.diag([25.0, 4.0, 1.0]) @ R)
    assert np.allclose(axes, [[5, 2, 1]]) and np.degrees(az[0]) == pytest.approx(45.0)
    assert el[0] == pytest.approx(0.0, abs=1e-12)


def test_check_point_covariance_propagates_the_orientations(block):
    """σ of an intersected check point: its own image coordinates (N⁻¹) plus the
    adjusted orientations' covariance through ∂X/∂(orientation), the latter
    checked against finite differences of the intersection itself."""
    b = block
    j = next(j for j in range(len(b.points)) if _rays(b, j) >= 4 and j not in b.control)
    r = adjust(to_block(b, seed=4, check=[j]))
    rows = np.flatnonzero(b.point == j)
    xy = to_block(b, seed=4, check=[j]).image.xy[rows]
    phs = sorted(set(b.photo[rows].tolist()))
    eo = r.orientation.copy()

    def X_of(eo_):
        X, *_ = intersect(eo_[b.photo[rows]], np.repeat(b.interior, rows.size, 0), xy,
                          np.broadcast_to(np.eye(2) * SIGMA ** 2, (rows.size, 2, 2)), np.zeros(rows.size, int),
                          r.check_computed[:1])
        return X[0]
    X0 = X_of(eo)
    assert np.allclose(X0, r.check_computed[0], atol=1e-6)
    G = np.zeros((3, 6 * len(phs)))
    for a, p in enumerate(phs):
        for k in range(6):
            h = 1e-3 if k < 3 else 1e-7
            e1, e2 = eo.copy(), eo.copy()
            e1[p, k] += h
            e2[p, k] -= h
            G[:, 6 * a + k] = (X_of(e1) - X_of(e2)) / (2 * h)
    C_R = r.lsq.covariance_of([("stations", p) for p in phs])
    _, N_inv, *_ = intersect(eo[b.photo[rows]], np.repeat(b.interior, rows.size, 0), xy,
                             np.broadcast_to(np.eye(2) * SIGMA ** 2, (rows.size, 2, 2)), np.zeros(rows.size, int),
                             r.check_computed[:1])
    C = r.lsq.variance_factor * N_inv[0] + G @ C_R @ G.T
    assert np.allclose(r.check_covariance[0], C, rtol=1e-4)
    assert np.all(r.check_std[0] > np.sqrt(r.lsq.variance_factor * np.diag(N_inv[0])))


def test_rays_and_linear_intersection_are_exact_on_error_free_data(block):
    b = block
    io = np.repeat(b.interior, len(b.photo), 0)
    d = ray_directions(b.stations[b.photo], io, b.xy)
    X = linear_intersection(b.stations[b.photo, :3], d, b.point, len(b.points), 0.0)
    assert np.allclose(X, b.points, atol=1e-6)
    Xi, *_ = intersect(b.stations[b.photo], io, b.xy, np.broadcast_to(np.eye(2) * SIGMA ** 2, (len(b.xy), 2, 2)),
                       b.point, X + 1.0)
    assert np.allclose(Xi, b.points, atol=1e-8)


def test_compress_ids():
    ids = [str(i) for i in range(1, 13)]
    assert compress_ids(ids, [7, 8, 9, 10]) == "8–11"
    assert compress_ids(ids, [0, 1, 3, 4, 5, 11]) == "1, 2, 4–6, 12"
    assert compress_ids(["a", "b", "c"], []) == ""
    # Input order, not id order.
    assert compress_ids(["9", "3", "5", "1"], [0, 1, 2]) == "9–5"


def test_validity_summary_names_stations_and_points_by_ids(block):
    """One Gauss–Newton iteration from a poor start: the last corrections exceed σ,
    and the summary names the stations and points, consecutive ones as ranges."""
    r = adjust(to_block(block, seed=5, start_noise=8.0), max_iterations=1)
    assert not r.reliable and r.orientation_flagged.any()
    rows = np.flatnonzero(r.orientation_flagged.any(axis=1))
    text = r.validity_text
    noun = "stations" if rows.size > 1 else "station"
    assert f"{noun} {compress_ids(r.photo_ids, rows)} (" in text
    assert text.startswith("Wong's test failed")
    v = r.verdict()
    assert v.level == "not reliable" and v.words.startswith("σ NOT reliable: not converged (stopped at the iteration cap)")
    if rows.size >= 3 and np.all(np.diff(rows) == 1):
        assert "–" in text
    prow = np.flatnonzero(r.points_flagged.any(axis=1))
    if prow.size:
        assert compress_ids(r.point_ids, prow) in text
    assert r.lsq.validity().sum() == int(r.orientation_flagged.sum() + r.points_flagged.sum())
    ok = adjust(to_block(block, seed=5))
    assert ok.validity_text.startswith("Wong's test passed")


def test_similarity_generators_leave_image_coordinates_unchanged(small):
    """J·g = 0 for the seven generators, fixed nothing: the attitude part is right."""
    blk = to_block(small, control=[])
    with pytest.raises(DatumError) as exc:
        adjust(blk)
    assert len(exc.value.free) == 7
    from sapgo.lsq import Problem
    from sapgo.observations.image import image_group
    b = small
    p = Problem(sigma0=SIGMA)
    p.add_parameters("stations", b.stations)
    p.add_parameters("points", b.points)
    p.add_parameters("cameras", b.interior, fixed=True)
    p.add_observations(image_group(b.photo, b.point, np.zeros(len(b.photo), int), b.xy,
                                   np.broadcast_to(np.eye(2) * SIGMA ** 2, (len(b.xy), 2, 2)),
                                   ids=[str(i) for i in range(len(b.xy))]))
    g = similarity_generators(p, "stations", "points", b.points.mean(axis=0))
    Jg, norms = jacobian_products(p, g)
    col = np.concatenate([(norms[s][:, :, None] * g[s]).reshape(-1, 7) for s in ("stations", "points")])
    assert np.max(np.abs(Jg) / np.linalg.norm(col, axis=0)) < 1e-12
    # A finite rotation of the whole small by the generator's first order leaves xy unchanged to second order.
    t = 1e-4
    st = b.stations + t * g["stations"][:, :, 5]
    pt = b.points + t * g["points"][:, :, 5]
    xy, *_ = collinearity(st[b.photo], pt[b.point], np.repeat(b.interior, len(b.photo), 0))
    assert np.max(np.abs(xy - b.xy)) < 1e-9


def test_datum_diagnosis_without_control(small):
    with pytest.raises(DatumError) as exc:
        adjust(to_block(small, control=[]))
    msg = str(exc.value)
    assert msg.startswith("the block has no datum: translation X, translation Y, translation Z, rotation about X, "
                          "rotation about Y, rotation about Z and scale are free")
    assert isinstance(exc.value, RankDeficiencyError)
    assert exc.value.undetermined == []


def test_datum_diagnosis_two_control_points(small):
    """Two control points (weighted or fixed): the rotation about the line
    through them is the one free direction."""
    c = [int(small.control[0]), int(small.control[1])]
    for sigma in (0.05, None):
        with pytest.raises(DatumError) as exc:
            adjust(to_block(small, control=c, control_sigma=sigma))
        assert exc.value.free == [f"rotation about the line through points {c[0]} and {c[1]}"], str(exc.value)
        assert "add a control point off that line" in str(exc.value)


def test_datum_diagnosis_fixed_photo_leaves_scale(small):
    with pytest.raises(DatumError) as exc:
        adjust(to_block(small, control=[], fix_first=True))
    assert exc.value.free == ["scale (about photo 1's exposure station)"]
    with pytest.raises(DatumError) as exc:
        adjust(to_block(small, control=[int(small.control[2])], control_sigma=None))
    assert exc.value.free == ["rotation about X", "rotation about Y", "rotation about Z",
                              f"scale (all about point {int(small.control[2])})"]


def test_point_seen_on_one_photo_is_named(small):
    blk = to_block(small)
    X = np.array([150.0, 120.0, 5.0])
    xy, *_ = collinearity(small.stations[:1], X[None], small.interior)
    blk.points.append(Point("lonely", X + 1.0, "pass"))
    blk.image = ImageObservations(blk.image.photo + ["1"], blk.image.point + ["lonely"],
                                  np.vstack([blk.image.xy, xy]), np.eye(2) * SIGMA ** 2)
    with pytest.raises(DatumError) as exc:
        adjust(blk)
    assert exc.value.free == []
    assert len(exc.value.undetermined) == 1 and exc.value.undetermined[0].startswith("point lonely (")
    assert "seen on 1 photo)" in str(exc.value)
    assert str(exc.value).startswith("the normal equations are singular: not determined: point lonely")


def test_fixed_first_photo_and_station_priors(block):
    """The seeds' set-up: photo 1 error-free, tracking for the others, no control."""
    b = block
    inside = total = 0
    for seed in range(3):
        r = adjust(to_block(b, seed=seed, control=[], fix_first=True, stations_sigma=0.5,
                            attitude_sigma=np.radians(10 / 3600)), scale="a priori")
        assert r.lsq.converged and r.verdict().level != "not reliable"  # caution: the χ² test errs 5 % of the time
        assert np.all(r.orientation_std[0] == 0) and r.orientation_fixed[0].all()
        assert np.allclose(r.orientation[0], b.stations[0])
        assert np.all(r.orientation_std[1:] > 0)
        err = r.orientation[1:] - b.stations[1:]
        inside += int(np.sum(np.abs(err) <= 3 * r.orientation_std[1:]))
        total += err.size
        assert r.counts["station_positions"] == len(b.stations) - 1 and r.counts["control_points"] == 0
    assert inside / total >= 0.97


def test_ranges_and_weighted_camera(block):
    """A laser range to one point and a weighted focal length take part."""
    b = block
    blk = to_block(b, seed=7)
    j = int(b.point[b.photo == 2][0])
    rho = np.linalg.norm(b.points[j] - b.stations[2, :3])
    blk.ranges = Ranges(["3"], [str(j)], [rho + 0.1], 0.3)
    blk.cameras = [Camera("c", b.interior[0] + [0, 0, 5e-6], "weighted", [2e-6, 2e-6, 1e-5])]
    r = adjust(blk)
    assert "camera ranges" in r.lsq.residuals and r.counts["ranges"] == 1
    assert 0 < r.interior_std[0, 2] < 1e-5
    assert abs(r.interior[0, 2] - b.interior[0, 2]) < 3 * r.interior_std[0, 2] + 5e-6


def test_bad_block_input(block):
    blk = to_block(block)
    blk.image = ImageObservations(blk.image.photo[:-1] + ["99"], blk.image.point, blk.image.xy, blk.image.covariance)
    with pytest.raises(InputError, match="unknown photo '99'"):
        adjust(blk)
    blk = to_block(block)
    blk.ranges = Ranges(["1"], ["nope"], [1000.0], 1.0)
    with pytest.raises(InputError, match="unknown point 'nope'"):
        adjust(blk)
    blk = to_block(block)
    blk.photos.append(Photo("idle", "c", block.stations[0]))
    with pytest.raises(InputError, match="photo 'idle' has no image observations"):
        adjust(blk)
    with pytest.raises(InputError, match="not positive definite"):
        Point("p", [0, 0, 0], "control", [[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1.0]])
    with pytest.raises(InputError, match="needs finite known coordinates"):
        Point("p", [0, np.nan, 0], "control", [1.0, 1.0, 1.0])


def _surface(b, kinds, pairs, seed=0):
    """Error-free-plus-noise surface observations of the true points."""
    from sapgo.observations import (azimuth, height_difference, horizontal_angle, horizontal_distance, slope_distance,
                                    vertical_angle)
    rng = np.random.default_rng(seed)
    fn = {"distance": horizontal_distance, "slope_distance": slope_distance, "azimuth": azimuth,
          "height_difference": height_difference, "horizontal_angle": horizontal_angle,
          "vertical_angle": vertical_angle, "zenith_angle": lambda a, b: vertical_angle(a, b, zenith=True)}
    sig = {"distance": 0.005, "slope_distance": 0.005, "azimuth": np.radians(2 / 3600),
           "height_difference": 0.003, "horizontal_angle": np.radians(2 / 3600),
           "vertical_angle": np.radians(2 / 3600), "zenith_angle": np.radians(2 / 3600)}
    out = []
    for kind, pts in zip(kinds, pairs):
        val, _ = fn[kind](*(b.points[[p]] for p in pts))
        out.append(SurfaceObservations(kind, [tuple(str(p) for p in pts)], val[:, 0] + rng.normal(0, sig[kind]),
                                       sig[kind]))
    return out


@pytest.mark.parametrize("tilts", [("height_difference", "height_difference"), ("vertical_angle", "zenith_angle")])
def test_surface_observations_give_the_datum(block, tilts):
    """One fixed control point (translation), a slope distance (scale), an azimuth
    (rotation about Z) and two height differences or vertical/zenith angles
    (the tilts): a datum from surface observations alone, between points that
    are also imaged."""
    b = block
    c = int(b.control[4])
    far = [int(j) for j in b.control[:4]]
    inside = total = 0
    for seed in range(3):
        blk = to_block(b, seed=seed, control=[c], control_sigma=None)
        blk.surface = _surface(b, ["slope_distance", "azimuth", *tilts, "horizontal_angle"],
                               [(far[0], far[1]), (far[0], far[2]), (c, far[2]), (c, far[3]), (c, far[0], far[3])],
                               seed=seed)
        r = adjust(blk, scale="a priori")
        assert r.lsq.converged and r.verdict().level != "not reliable"  # caution: the χ² test errs 5 % of the time
        assert r.counts["surface_observations"] == 5 and len(r.surface_residuals) == 5
        assert {r.point_location[r.point_ids.index(str(j))][0] for j in far + [c]} == {"survey points"}
        assert np.all(np.abs(r.surface_residuals / r.surface_sigma) < 4)
        ids = [int(i) for i in r.point_ids]
        err = np.concatenate([(r.orientation - b.stations).ravel(), (r.points - b.points[ids]).ravel()])
        sd = np.concatenate([r.orientation_std.ravel(), r.points_std.ravel()])
        inside += int(np.sum(np.abs(err) <= 3 * sd))
        total += err.size
    assert inside / total >= 0.99


def test_surface_distance_alone_leaves_rotations_free(small):
    b = small
    c = int(b.control[2])
    blk = to_block(b, control=[c], control_sigma=None)
    blk.surface = _surface(b, ["slope_distance"], [(int(b.control[0]), int(b.control[4]))])
    with pytest.raises(DatumError) as exc:
        adjust(blk)
    assert exc.value.free == ["rotation about X", "rotation about Y", f"rotation about Z (all about point {c})"]


def test_surface_observation_to_a_check_point_is_refused(block):
    blk = to_block(block, check=[40])
    blk.surface = _surface(block, ["distance"], [(int(block.control[0]), 40)])
    with pytest.raises(InputError, match="'40' is a check point"):
        adjust(blk)


def test_large_block_diagnosis_without_dense_null_space():
    """Above the dense limit (here 9 000 unknowns) the datum is still found by
    the generators, and a point seen on one photo is named from the engine's
    per-block test."""
    b = make_block(strips=6, photos=20, spacing_px=5)
    blk = to_block(b, seed=1, control=[])
    X = np.array([150.0, 120.0, 5.0])
    xy, *_ = collinearity(b.stations[:1], X[None], b.interior)
    blk.points.append(Point("lonely", X + 1.0, "pass"))
    blk.image = ImageObservations(blk.image.photo + ["1"], blk.image.point + ["lonely"],
                                  np.vstack([blk.image.xy, xy]), np.eye(2) * SIGMA ** 2)
    with pytest.raises(DatumError) as exc:
        adjust(blk)
    assert len(exc.value.free) == 7
    assert exc.value.undetermined == ["point lonely (X, Y, Z; seen on 1 photo)"]


def test_joint_station_covariance(block):
    """Tracking with a joint (3n × 3n) covariance: block-diagonal equals the
    per-station form; correlation between stations changes the σ."""
    import dataclasses
    b = block
    base = to_block(b, seed=4, control=[], fix_first=True, stations_sigma=0.5,
                    attitude_sigma=np.radians(10 / 3600))
    n = len(base.stations)
    per = adjust(base, scale="a priori")
    joint = np.kron(np.eye(n), np.eye(3) * 0.25)
    same = adjust(dataclasses.replace(base, stations=StationPriors(base.stations.photo, base.stations.xyz, joint)),
                  scale="a priori")
    np.testing.assert_allclose(same.orientation_std, per.orientation_std, rtol=1e-8)
    # One velocity error shared along the orbit: strongly correlated stations.
    k = np.arange(n)
    corr = np.kron(0.25 * (0.5 + 0.5 * np.exp(-np.abs(k[:, None] - k[None, :]))), np.eye(3))
    other = adjust(dataclasses.replace(base, stations=StationPriors(base.stations.photo, base.stations.xyz, corr)),
                   scale="a priori")
    assert other.lsq.converged
    assert not np.allclose(other.orientation_std, per.orientation_std, rtol=1e-3)
    with pytest.raises(Exception, match="positive definite"):
        StationPriors(base.stations.photo, base.stations.xyz, -joint)


# ---------------------------------------------------------------------------
# horizontal-only and vertical-only control

def _hv_ids(b):
    """Four horizontal control points at the corners, five vertical ones at
    the edge midpoints and the centre."""
    x, y = b.points[:, 0], b.points[:, 1]
    h = [int(np.argmin(x + y)), int(np.argmax(x + y)), int(np.argmin(x - y)), int(np.argmax(x - y))]
    cx, cy = x.mean(), y.mean()
    v = [int(np.argmin((x - a) ** 2 + (y - c) ** 2))
         for a, c in [(x.min(), cy), (x.max(), cy), (cx, y.min()), (cx, y.max()), (cx, cy)]]
    assert not set(h) & set(v)
    return h, v


def hv_block(b, h, v, *, seed: int = 1, sigma: float | None = 0.05) -> BlockInput:
    """``to_block`` without full control, with horizontal control at ``h``
    (Z unknown) and vertical control at ``v`` (X, Y unknown)."""
    blk = to_block(b, seed=seed, control=[])
    rng = np.random.default_rng(1000 + seed)
    pts = list(blk.points)
    e = (lambda n: rng.normal(0, sigma, n)) if sigma is not None else (lambda n: np.zeros(n))
    for j in h:
        pts[j] = Point(str(j), [*(b.points[j, :2] + e(2)), None], "horizontal",
                       None if sigma is None else [sigma, sigma])
    for j in v:
        pts[j] = Point(str(j), [np.nan, np.nan, b.points[j, 2] + e(1)[0]], "vertical", sigma)
    blk.points = pts
    return blk


def test_horizontal_and_vertical_control_recover_the_truth(block):
    b = block
    h, v = _hv_ids(b)
    inside = total = 0
    for seed in range(3):
        r = adjust(hv_block(b, h, v, seed=seed), scale="a priori")
        assert r.lsq.converged and r.verdict().level != "not reliable"  # caution: the χ² test errs 5 % of the time
        ids = [int(i) for i in r.point_ids]
        err = np.concatenate([(r.orientation - b.stations).ravel(), (r.points - b.points[ids]).ravel()])
        sd = np.concatenate([r.orientation_std.ravel(), r.points_std.ravel()])
        inside += int(np.sum(np.abs(err) <= 3 * sd))
        total += err.size
    assert inside / total >= 0.97
    assert r.counts["control_points"] == 0
    assert (r.counts["horizontal_control"], r.counts["vertical_control"]) == (4, 5)
    roles = dict(zip(r.point_ids, r.point_roles))
    assert all(roles[str(j)] == "horizontal" for j in h) and all(roles[str(j)] == "vertical" for j in v)
    # Adjusted − given only for the known components.
    res = dict(zip(r.control_ids, r.control_residuals))
    assert sorted(res) == sorted(str(j) for j in h + v)
    for j in h:
        assert np.all(np.isfinite(res[str(j)][:2])) and np.isnan(res[str(j)][2])
    for j in v:
        assert np.all(np.isnan(res[str(j)][:2])) and np.isfinite(res[str(j)][2])
    # The priors enter with the right components, one group per role.
    groups = {g.name: g for g in r.lsq.problem.groups}
    assert groups["horizontal control"].components == ("X", "Y")
    assert groups["vertical control"].components == ("Z",)
    assert "ground control" not in groups
    assert groups["horizontal control"].observed.shape == (4, 2)
    assert groups["vertical control"].observed.shape == (5, 1)
    assert np.allclose(groups["vertical control"].observed[:, 0],
                       [p.xyz[2] for p in hv_block(b, h, v, seed=2).points if p.role == "vertical"])


def test_fixed_vertical_control_holds_z_only(block):
    b = block
    h, v = _hv_ids(b)
    r = adjust(hv_block(b, h, v, sigma=None))
    assert r.lsq.converged
    for j in v:
        k = r.point_ids.index(str(j))
        assert r.points_fixed[k].tolist() == [False, False, True]
        assert r.points[k, 2] == b.points[j, 2] and r.points_std[k, 2] == 0
        assert np.all(r.points_std[k, :2] > 0)
        assert np.all(np.abs(r.points[k, :2] - b.points[j, :2]) < 5 * r.points_std[k, :2])
    for j in h:
        k = r.point_ids.index(str(j))
        assert r.points_fixed[k].tolist() == [True, True, False]
        assert np.array_equal(r.points[k, :2], b.points[j, :2]) and r.points_std[k, 2] > 0
    assert not any(g.name.endswith("control") for g in r.lsq.problem.groups)


def test_horizontal_vertical_datum(small):
    h, v = _hv_ids(small)
    # Two horizontal and three vertical control points give a datum.
    r = adjust(hv_block(small, h[:2], v[:3]))
    assert r.lsq.converged
    # Horizontal control alone: the heights are free.
    with pytest.raises(DatumError) as exc:
        adjust(hv_block(small, h, []))
    assert exc.value.free == ["translation Z"], str(exc.value)
    assert str(exc.value).startswith("the datum of the block is incomplete: translation Z is free")
    # Vertical control alone: the horizontal position and orientation are free.
    with pytest.raises(DatumError) as exc:
        adjust(hv_block(small, [], v))
    free = exc.value.free
    assert free[:2] == ["translation X", "translation Y"] and free[2].startswith("rotation about Z"), str(exc.value)


def test_horizontal_vertical_point_input():
    p = Point("h", [1.0, 2.0, None], "horizontal", [0.1, 0.2])
    assert np.isnan(p.xyz[2]) and np.allclose(p.covariance, np.diag([0.01, 0.04])) and p.weighted
    # A 3×3 covariance (or three σ): the block of the known components is used.
    c3 = np.array([[1.0, 0.5, 0.2], [0.5, 2.0, 0.3], [0.2, 0.3, 3.0]])
    assert np.allclose(Point("h", [1, 2, np.nan], "horizontal", c3).covariance, c3[:2, :2])
    assert np.allclose(Point("v", [np.nan, np.nan, 5.0], "vertical", c3).covariance, [[3.0]])
    assert np.allclose(Point("v", [None, None, 5.0], "vertical", [0.1, 0.2, 0.3]).covariance,
                       [[0.09]])
    assert np.allclose(Point("v", [None, None, 5.0], "vertical", 0.1).covariance, [[0.01]])
    assert Point("v", [None, None, 5.0], "vertical").known == (2,)
    with pytest.raises(InputError, match="horizontal control point needs finite known X, Y"):
        Point("h", [1.0, None, 3.0], "horizontal")
    with pytest.raises(InputError, match="vertical control point needs finite known Z"):
        Point("v", [1.0, 2.0, None], "vertical")
    with pytest.raises(InputError, match="positive definite"):
        Point("v", [None, None, 5.0], "vertical", 0.0)
    with pytest.raises(InputError, match="2 standard errors"):
        Point("h", [1.0, 2.0, None], "horizontal", [0.1, 0.2, 0.3, 0.4])
