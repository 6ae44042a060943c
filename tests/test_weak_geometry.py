"""Weak (near-singular) geometry named after the adjustment (sapgo.bundle._weak).

Synthetic blocks and networks with known truth: strips hinged on a single line
of pass points, a network point intersected by two nearly collinear
distances, an ill-conditioned pair of unknowns; and the well-posed examples,
which must give nothing.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from blocks import block_problem, make_block

from sapgo.bundle import adjust
from sapgo.bundle._weak import _fit_rigid, weak_geometry
from sapgo.io.bundle_project import run_bundle_project
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.io.threed_project import load_threed_project, run_threed_project
from sapgo.lsq import ObservationGroup, Problem, solve
from sapgo.simulate import FlightConfiguration, ObservationErrors, generate, true_block

ROOT = Path(__file__).resolve().parents[1]
KRUMM = ROOT.parent / "shared" / "data" / "krumm-networks"

#: The reported block: 5 strips of 5 photos, 3 × 3 pass points per photo, 30 %
#: side overlap, the four corner points as control, photo 1 fixed (DTAGEN's
#: default). With a 3 × 3 pattern adjacent strips share a single row of pass
#: points, and the corner points lie on the outermost of those rows: every
#: strip but the first can turn about its hinge.
HINGED = FlightConfiguration(0.153, 0.23, 1500.0, 5, strips=5, side_overlap=0.3, grid=3)


def _sentences_ok(w: list[str]) -> None:
    assert isinstance(w, list) and all(isinstance(s, str) and s.startswith("weak geometry: ") for s in w)


@pytest.fixture(scope="module", params=["gauss-newton", "levenberg-marquardt"])
def hinged(request):
    # Gauss–Newton wanders along the hinges and stops where the σ are
    # astronomical (10⁵–10⁷ m); Levenberg–Marquardt reaches the minimum, where
    # they are 0.2–0.4 of the block's extent. Both must be named.
    truth = true_block(HINGED)
    sim = generate(HINGED, ObservationErrors(control="corners"), 1, truth=truth)
    return sim, adjust(sim.block, method=request.param)


def _hinge_points(sim, a: int, b: int) -> set[str]:
    """Pass points seen from both strips a and b (0-based): their common row."""
    strip = np.asarray(sim.truth.strip)[np.asarray(sim.truth.obs_photo)]
    seen = lambda s: {sim.truth.point_ids[j] for j in np.asarray(sim.truth.obs_point)[strip == s]}  # noqa: E731
    return seen(a) & seen(b)


def _line_points(sentence: str) -> list[str]:
    return re.findall(r"\bP\d+\b", sentence.split("the line through points", 1)[1])


# ---------------------------------------------------------------------------
# 1. the hinged block

def test_hinged_strips_are_named(hinged):
    sim, r = hinged
    w = weak_geometry(r.lsq, stations="stations", points="points")
    _sentences_ok(w)
    assert 1 <= len(w) <= 3
    first = w[0]
    # σ beyond a tenth of the block: the worst semi-axis of any station or point.
    axes = np.concatenate([np.sqrt(np.linalg.eigvalsh(r.orientation_covariance[:, :3, :3])[:, -1]),
                           np.sqrt(np.linalg.eigvalsh(r.points_covariance)[:, -1])])
    reach = float(re.search(r"reach (\S+) m", first)[1])
    assert reach == pytest.approx(axes.max(), rel=0.05)
    xyz = np.vstack([r.orientation[:, :3], r.points])
    extent = np.max(np.linalg.norm(xyz - xyz.mean(axis=0), axis=1))
    assert float(re.search(r"extent of (\S+) m", first)[1]) == pytest.approx(extent, rel=0.05)
    assert reach > 0.2 * extent
    # Strip 1 (photos 1–5) holds photo 1 and two control points; the weak
    # photos run to the last strip.
    assert re.match(r"weak geometry: σ of the positions of photos \d+–25 and \d+ points reach", first)
    assert "the weakest direction (σ" in first
    # One direction is the last strip (photos 21–25) turning about the line
    # of pass points it shares with strip 4 (the corner points lie on it).
    hinge = [s for s in w if "moves photos 21–25 and" in s and "by rotation about the line through points" in s]
    assert len(hinge) == 1
    named = _line_points(hinge[0])
    assert len(named) >= 2 and set(named) <= _hinge_points(sim, 3, 4)


def test_hinge_axis_through_control_points(hinged):
    # The places the bundle's datum diagnosis uses: photos and control points.
    # The axis passes through two corner points, which are named.
    sim, r = hinged
    places = [("photo", i, x) for i, x in zip(r.photo_ids, r.orientation[:, :3])]
    places += [("point", i, r.points[k]) for k, i in enumerate(r.point_ids) if r.point_roles[k] != "pass"]
    w = weak_geometry(r.lsq, stations="stations", points=["points"], places=places)
    hinge = [s for s in w if "moves photos 21–25 and" in s and "the line through points" in s]
    assert len(hinge) == 1
    named = _line_points(hinge[0])
    assert len(named) == 2 and set(named) <= set(sim.control_ids) & _hinge_points(sim, 3, 4)


def test_hinged_block_without_directions_names_the_weak_photos(hinged):
    _, r = hinged
    w = weak_geometry(r.lsq, stations="stations", points="points", max_unknowns=10)
    assert len(w) == 1
    assert re.search(r"photos \d+–25 and", w[0]) and w[0].endswith("the direction is not computed "
                                                                  f"({r.lsq.n_unknowns} unknowns, above 10)")


def test_same_flight_with_5x5_pattern_is_not_weak():
    # Two rows of pass points shared between strips: no hinge, no sentence.
    cfg = replace(HINGED, grid=5)
    r = adjust(generate(cfg, ObservationErrors(control="corners"), 1).block)
    assert weak_geometry(r.lsq, stations="stations", points="points") == []


# ---------------------------------------------------------------------------
# 2. well-posed examples: no false alarm

def test_bundle_example_is_not_weak():
    r = run_bundle_project(ROOT / "examples" / "block" / "project.toml")
    sets = [s for s in ("points", "survey points") if s in r.lsq.problem.parameter_sets]
    print(f"\nexamples/block/project.toml: condition {r.lsq.condition:.4g}, {r.lsq.n_unknowns} unknowns")
    assert weak_geometry(r.lsq, stations="stations", points=sets) == []


def test_synthetic_test_block_is_not_weak():
    p, *_ = block_problem(make_block())
    res = solve(p)
    assert weak_geometry(res, stations="stations", points="points") == []


@pytest.mark.parametrize("name", ["model_18-23", "model_20-25", "model_22-27"])
def test_apollo15_models_are_not_weak(name):
    t = run_threed_project(load_threed_project(ROOT / "examples" / "apollo15" / f"{name}.toml"))
    print(f"\nexamples/apollo15/{name}.toml: condition {t.lsq.condition:.4g}")
    assert weak_geometry(t.lsq, stations=None, points="ground") == []


def test_quadrilateral_network_is_not_weak():
    res = solve(krumm_problem(read_krumm(ROOT / "examples" / "network" / "quadrilateral.dat")))
    print(f"\nexamples/network/quadrilateral.dat: condition {res.condition:.4g}")
    assert weak_geometry(res, stations=None, points="points") == []


@pytest.mark.skipif(not KRUMM.is_dir(), reason=f"Krumm network data not found at {KRUMM}")
def test_krumm_networks_are_not_weak():
    # 1-D levelling, 2-D and 3-D, fixed and free (inner constraints).
    files = sorted(KRUMM.glob("*/*.dat"))
    assert files
    for f in files:
        res = solve(krumm_problem(read_krumm(f)))
        assert weak_geometry(res, stations=None, points="points") == [], f.name


# ---------------------------------------------------------------------------
# 3. a network point fixed by two nearly collinear distances

#: A and B fixed 1 km apart; C and D well intersected (distances with small
#: errors, for a redundancy and a σ0 to estimate); P beyond B, ``h`` metres off
#: the line AB, by the distances AP and BP alone: the rays meet at ≈ h/2000 rad.
_XY = {"A": (1000.0, 1000.0), "B": (2000.0, 1000.0), "C": (1500.0, 1600.0), "D": (1500.0, 400.0)}
_ERR = {("A", "B"): 0.003, ("A", "C"): -0.004, ("B", "C"): 0.002, ("A", "D"): 0.005, ("B", "D"): -0.003,
        ("C", "D"): 0.004, ("A", "P"): 0.0, ("B", "P"): 0.0}


def _weak_point_network(tmp_path: Path, h: float):
    xy = dict(_XY, P=(3000.0, 1000.0 + h))
    lines = ["[Coordinates]"] + [f"{k} {x:.4f} {y:.4f}" for k, (x, y) in xy.items()]
    lines += ["[Datum]", "fix xA yA xB yB", "[Sigma0]", "1", "[Distances]"]
    lines += [f"{a} {b} {math.dist(xy[a], xy[b]) + e:.7f} 0.005" for (a, b), e in _ERR.items()]
    path = tmp_path / f"weak_{h:g}.dat"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    res = solve(krumm_problem(read_krumm(path)))
    assert res.converged
    return res


def _azimuth(sentence: str) -> float:
    return float(re.search(r"along azimuth ([\d.]+)°", sentence)[1])


def test_point_on_a_half_degree_intersection(tmp_path):
    res = _weak_point_network(tmp_path, 17.45)        # 0.5°
    sd = res.std("points")
    # σ across the rays ≈ √2·5 mm / 0.0087 rad ≈ 0.8 m (a posteriori: × m0/σ0):
    # large against the other points (mm), but 4·10⁻⁴ of the network's extent
    # — not weak by the default test (σ0²N⁻¹ still describes the errors) …
    assert sd[-1, 1] > 100 * sd[2:4].max()
    assert weak_geometry(res, stations=None, points="points") == []
    # … and named with a lower ratio.
    w = weak_geometry(res, stations=None, points="points", ratio=1e-4)
    assert len(w) == 1
    assert "σ of the position of point P reaches" in w[0]
    assert "moves point P alone (along azimuth" in w[0]
    # Across the rays, which run nearly east–west: north–south.
    assert min(_azimuth(w[0]) % 180.0, 180.0 - _azimuth(w[0]) % 180.0) < 2.0


def test_point_on_a_grazing_intersection(tmp_path):
    res = _weak_point_network(tmp_path, 0.03)         # 0.0009°: σ across the rays of hundreds of metres
    w = weak_geometry(res, stations=None, points="points")
    assert len(w) == 1
    assert "σ of the position of point P reaches" in w[0] and "network's extent" in w[0]
    assert "moves point P alone (along azimuth" in w[0]
    assert min(_azimuth(w[0]) % 180.0, 180.0 - _azimuth(w[0]) % 180.0) < 2.0


# ---------------------------------------------------------------------------
# 4. ill-conditioned, no σ of a position large: named by the condition number

def test_condition_number_alone_names_the_unknowns():
    t = np.arange(10.0)
    eps = 1e-11                                   # a and b nearly the same unknown

    def model(x):
        pred = x[:, 0] + x[:, 1] * (1 + eps * t)
        return pred[:, None], [np.stack([np.ones_like(t), 1 + eps * t], axis=1)[:, None, :]]

    rng = np.random.default_rng(0)
    p = Problem(sigma0=0.01)
    pts = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [30.0, 80.0, 5.0]])
    p.add_parameters("points", pts + 0.1, ids=["1", "2", "3"], components=("X", "Y", "Z"))
    p.add_prior("points", [0, 1, 2], pts + rng.normal(0, 0.01, pts.shape), np.broadcast_to(np.eye(3) * 1e-4, (3, 3, 3)))
    p.add_parameters("p", np.array([[1.0, 2.0]]), ids=["0"], components=("a", "b"))
    p.add_observations(ObservationGroup("line", 3.0 + rng.normal(0, 0.01, 10), np.full((10, 1, 1), 1e-4),
                                        [("p", np.zeros(10, dtype=int))], model, [str(i) for i in t], ("y",)))
    res = solve(p)
    assert res.condition > 1e10
    w = weak_geometry(res, stations=None, points="points")
    assert len(w) == 1
    assert "the condition number" in w[0] and "exceeds 1e+10" in w[0]
    assert w[0].endswith("the weakest direction changes p[0].a and p[0].b")
    assert weak_geometry(res, stations=None, points="points", condition_limit=1e12) == []


# ---------------------------------------------------------------------------
# 5. the rigid-motion fit, and odd input

def test_rigid_fit_finds_a_rotation_and_rejects_a_deformation():
    rng = np.random.default_rng(4)
    X = rng.uniform(-100, 100, (20, 3))
    axis_point, w = np.array([10.0, -5.0, 0.0]), np.array([0.0, 0.0, 1e-3])
    d = np.cross(w, X - axis_point)
    row, explained, kind = _fit_rigid(X, d, [0, 1, 2])
    assert kind == "rotation" and explained > 0.999
    assert np.allclose(row[3:6], w) and row[6] == 0.0
    assert _fit_rigid(X, rng.normal(size=X.shape), [0, 1, 2]) is None
    assert _fit_rigid(X, np.zeros_like(X), [0, 1, 2]) is None
    # Levelling: heights move together, a translation.
    row, _, kind = _fit_rigid(X * [0, 0, 1], np.tile([0.0, 0.0, 0.2], (20, 1)), [2])
    assert kind == "translation" and row[2] == pytest.approx(0.2)


def test_odd_input_never_raises(hinged):
    _, r = hinged
    res = r.lsq
    assert weak_geometry(res, stations="no such set", points=["nor this"]) == []
    assert weak_geometry(res, stations=None, points=[]) == []
    # Only the cameras (fixed, not positions by name): zero σ, nothing weak.
    assert weak_geometry(res, stations=None, points="cameras") == []
    # NaN covariances and condition, an empty and a fixed set.
    p = Problem()
    p.add_parameters("points", np.array([[0.0, 0.0], [10.0, 0.0]]), components=("x", "y"), fixed=True)
    p.add_parameters("empty", np.zeros((0, 3)), components=("X", "Y", "Z"))
    nan = SimpleNamespace(problem=p, values={"points": p.parameter_sets["points"].values},
                          block_covariances=lambda s, scale="a posteriori": np.full((2, 2, 2), np.nan),
                          condition=float("nan"), n_unknowns=0, labels=[])
    assert weak_geometry(nan, stations="empty", points=["points", "empty"]) == []
    # A result the check cannot read: said so, never "no weak direction".
    broken = SimpleNamespace(problem=p, values=None, condition=1e20, n_unknowns=0, labels=[])
    w = weak_geometry(broken, stations=None, points="points")
    assert len(w) == 1 and w[0].startswith("weak geometry not judged: the check failed (AttributeError")
