"""Brown's radial and decentering camera model: the equations, Jacobians,
the map from AICON's parameters, self-calibration on a convergent block, and
the close-range command with it (on the JAICOV data when present)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sapgo.geometry.rotation import angles_from_matrix, rotation_matrix
from sapgo.lsq import Problem, check_group_jacobian, solve
from sapgo.observations.aicon_camera import aicon_project
from sapgo.observations.brown_camera import BROWN_COMPONENTS, brown_from_aicon, brown_image_group, brown_project

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "jaicov-close-range"
needs_data = pytest.mark.skipif(not (DATA / "example.phc").exists(),
                                reason=f"JAICOV close-range data not found at {DATA} (shared data absent)")

# c, x_p, y_p [mm], k1 [mm⁻²], k2 [mm⁻⁴], k3 [mm⁻⁶], p1, p2 [mm⁻¹]: a 24 mm lens.
TRUE = np.array([24.1, 0.12, -0.08, -2.1e-4, 3.0e-7, -2.0e-10, 1.5e-5, -2.5e-5])


def convergent_block(n_cameras: int = 10, n_points: int = 80, seed: int = 0):
    """A target field in a 1 m cube seen from a ring of convergent cameras
    2.5 m away, every second one rolled by 90° (what separates c, x_p, y_p
    from the orientations)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-500, 500, (n_points, 3))
    stations = []
    for i in range(n_cameras):
        az = 2 * np.pi * i / n_cameras
        X0 = np.array([2500 * np.cos(az), 2500 * np.sin(az), 600 + 300 * (i % 3)])
        back = X0 / np.linalg.norm(X0)          # camera +N axis: away from the scene
        side = np.cross([0.0, 0.0, 1.0], back)
        side /= np.linalg.norm(side)
        up = np.cross(back, side)
        R = np.vstack([side, up, back])         # rows: camera axes in ground (M)
        if i % 2:
            R = np.vstack([up, -side, back])
        stations.append(np.r_[X0, angles_from_matrix(R)])
    st = np.array(stations)
    ph, pt = np.meshgrid(np.arange(n_cameras), np.arange(n_points), indexing="ij")
    return st, pts, ph.ravel(), pt.ravel()


def test_equations_as_written():
    st, pts, ph, pt = convergent_block(3, 10)
    xy, _ = brown_project(st[ph], pts[pt], np.tile(TRUE, (ph.size, 1)))
    c, xp, yp, k1, k2, k3, p1, p2 = TRUE
    k = np.einsum("nij,nj->ni", rotation_matrix(st[ph, 3], st[ph, 4], st[ph, 5]), pts[pt] - st[ph, :3])
    xs, ys = -c * k[:, 0] / k[:, 2], -c * k[:, 1] / k[:, 2]
    r2 = xs ** 2 + ys ** 2
    rad = k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    x = xp + xs + xs * rad + p1 * (r2 + 2 * xs ** 2) + 2 * p2 * xs * ys
    y = yp + ys + ys * rad + p2 * (r2 + 2 * ys ** 2) + 2 * p1 * xs * ys
    np.testing.assert_allclose(xy, np.column_stack([x, y]), rtol=0, atol=1e-12)
    assert np.all(np.abs(xy) < 20)             # on a 36 × 24 mm format: the points are in view


def test_jacobians_match_finite_differences():
    st, pts, ph, pt = convergent_block(4, 12)
    cam = np.tile(TRUE, (ph.size, 1))
    assert check_group_jacobian(brown_project, st[ph], pts[pt], cam) < 1e-6
    # The distortion coefficients are tiny numbers: step each so that the image moves by ~1e-5 mm.
    _, (_, _, Jc) = brown_project(st[ph], pts[pt], cam)
    for j, name in enumerate(BROWN_COMPONENTS):
        h = 1e-5 / max(np.abs(Jc[:, :, j]).max(), 1.0)
        cp, cm = cam.copy(), cam.copy()
        cp[:, j] += h
        cm[:, j] -= h
        fd = (brown_project(st[ph], pts[pt], cp)[0] - brown_project(st[ph], pts[pt], cm)[0]) / (2 * h)
        np.testing.assert_allclose(Jc[:, :, j], fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max(), err_msg=name)


def test_brown_from_aicon_images_every_point_alike():
    """AICON's balanced radial term is Brown's unbalanced one and a principal
    distance: without affinity the two cameras image every point alike."""
    st, pts, ph, pt = convergent_block(4, 20)
    aicon = np.array([-24.0, 0.02, 0.05, -1.1e-4, 1.5e-7, 2e-11, 5.8e-6, -8.6e-6, 0.0, 0.0, 13.5])
    a, _ = aicon_project(st[ph], pts[pt], np.tile(aicon, (ph.size, 1)))
    b, _ = brown_project(st[ph], pts[pt], np.tile(brown_from_aicon(aicon), (ph.size, 1)))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11)


def _calibration_problem(xy: np.ndarray, st0: np.ndarray, pts0: np.ndarray, cam0: np.ndarray,
                         ph: np.ndarray, pt: np.ndarray, sigma: float, control: np.ndarray) -> Problem:
    p = Problem(sigma0=sigma)
    p.add_parameters("stations", st0)
    fixed = np.zeros(pts0.shape, bool)
    fixed[control] = True
    p.add_parameters("points", pts0, fixed=fixed, eliminate=True)
    p.add_parameters("cameras", cam0[None, :], components=BROWN_COMPONENTS)
    cov = np.broadcast_to(np.eye(2) * sigma ** 2, (ph.size, 2, 2)).copy()
    p.add_observations(brown_image_group(ph, pt, np.zeros(ph.size, int), xy, cov,
                                         ids=[f"{i}/{j}" for i, j in zip(ph, pt)]))
    return p


def test_self_calibration_recovers_the_camera():
    """Error-free image coordinates: every camera parameter back to rounding
    from a start with no distortion; with 1 µm noise (one fixed seed) σ0
    near its a priori value and every parameter within 3σ of the truth."""
    st, pts, ph, pt = convergent_block()
    xy, _ = brown_project(st[ph], pts[pt], np.tile(TRUE, (ph.size, 1)))
    rng = np.random.default_rng(4)
    st0 = st + np.r_[[5.0] * 3, [2e-3] * 3] * rng.uniform(-1, 1, st.shape)
    pts0 = pts + rng.uniform(-3, 3, pts.shape)
    control = np.arange(6)
    pts0[control] = pts[control]
    cam0 = np.r_[24.0, 0.0, 0.0, [0.0] * 5]
    r = solve(_calibration_problem(xy, st0.copy(), pts0.copy(), cam0, ph, pt, 1e-3, control))
    assert r.converged and r.sigma0 < 1e-9
    np.testing.assert_allclose(r.values["cameras"][0], TRUE, rtol=1e-7, atol=1e-14)

    noisy = xy + rng.normal(0, 1e-3, xy.shape)
    r = solve(_calibration_problem(noisy, st0.copy(), pts0.copy(), cam0, ph, pt, 1e-3, control))
    assert r.converged and abs(r.sigma0 / 1e-3 - 1) < 0.1
    z = (r.values["cameras"][0] - TRUE) / r.std("cameras")[0]
    assert np.all(np.abs(z) < 3), dict(zip(BROWN_COMPONENTS, z.round(2)))


@needs_data
@pytest.mark.slow
def test_jaicov_with_brown_and_a_prior():
    """The JAICOV block self-calibrated with Brown's model (no affinity, which
    AICON held at its exported values) fits as well as AICON's model: σ0
    within 1 % of the report's 0.000405 mm; a prior on k3 enters as one
    observation and one unknown more."""
    from sapgo.io.aicon import adjust_block, aicon_summary, aicon_text_report, build_problem, read_block
    block = read_block(DATA / "example")
    ap = build_problem(block, model="brown", priors={"k3": 1e-9})
    res, secs = adjust_block(ap)
    assert res.status == "converged"
    assert (res.n_observations, res.n_unknowns) == (19946, 1148)
    assert abs(res.sigma0 / 0.000405 - 1) < 0.01
    s = aicon_summary(block, ap, res, secs)
    cam = s["cameras"][0]
    assert cam["model"] == "brown" and cam["free"] == ["c", "x_p", "y_p", "k1", "k2", "k3", "p1", "p2"]
    assert cam["parameters"]["k3"]["prior_sigma"] == 1e-9
    assert abs(cam["parameters"]["k3"]["value"]) < 3 * 1e-9
    assert "brown model" in aicon_text_report(s) and "prior σ" in aicon_text_report(s)


def test_bad_camera_parameters_are_named():
    from sapgo.errors import InputError
    from sapgo.io.aicon import build_problem
    with pytest.raises(InputError, match="k9"):
        build_problem(_tiny_block(), model="brown", free=("c", "k9"))
    with pytest.raises(InputError, match="R0"):
        build_problem(_tiny_block(), model="aicon", free=("ck", "R0"))
    with pytest.raises(InputError, match="positive"):
        build_problem(_tiny_block(), model="brown", priors={"k1": -1.0})
    with pytest.raises(InputError, match="camera model"):
        build_problem(_tiny_block(), model="opencv")


def _tiny_block():
    """The smallest AiconBlock the parameter checks run on (they come first)."""
    from sapgo.io import aicon
    return aicon.AiconBlock.__new__(aicon.AiconBlock)


def test_cli_rejects_a_malformed_prior(tmp_path, capsys):
    from sapgo.cli import main
    assert main(["aicon", str(tmp_path / "nothing"), "--camera-model", "brown", "--prior", "k1"]) == 2
    err = capsys.readouterr().err
    assert "--prior" in err and "NAME=SIGMA" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


@needs_data
@pytest.mark.slow
def test_cli_brown_free_list(tmp_path):
    """The command with Brown's model and an explicit free list (k3 held)."""
    import json

    from sapgo.cli import main
    assert main(["aicon", str(DATA / "example"), "--camera-model", "brown", "--free", "c,x_p,y_p,k1,k2,p1,p2",
                 "--json", str(tmp_path / "r.json"), "--quiet"]) == 0
    s = json.loads((tmp_path / "r.json").read_text())
    cam = s["cameras"][0]
    assert cam["model"] == "brown" and cam["parameters"]["k3"]["sigma"] is None
    assert abs(s["sigma0"] / 0.000405 - 1) < 0.01
