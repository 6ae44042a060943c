"""Krumm's geodetic network examples (GNU Gama test data) through the Krumm
reader, the geodetic observation types and the engine, against the published
adjusted coordinates and standard deviations (the ``.adj`` files).

Every ``.adj`` line is ``id`` then, per coordinate, the adjusted value [m], its
correction from the approximate coordinates of the ``.dat`` file and its
standard deviation — in mm for the height network, in cm for the others (the
corrections say so: they equal adjusted − approximate in that unit) — and, in
2-D and 3-D, the point's σ_P = √(Σσ²). A line starting with ``#`` is a comment
(the fixed point of the height network).

The published σ are a posteriori (m0²N⁻¹ with the computed m0) in every file:
the a priori ones differ by the factor m0/σ0 (0.65 to 14) except in
Wolf_3D_Distance_fix, whose m0 equals σ0 = 0.01 to 10⁻⁹, so the two agree
there. The free networks list every point in ``free``; their published datum is
the minimum-trace one over all points (the x corrections of Höpke's network sum
to −0.001 cm, Wolf's to 0.000 cm).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sapgo.errors import InputError, RankDeficiencyError, SapgoError
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import solve

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "krumm-networks"
NETWORKS = sorted(DATA.glob("*/*.dat")) if DATA.is_dir() else []
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"Krumm network data not found at {DATA}")

#: Unit of the corrections and σ in each .adj [m].
ADJ_UNIT = {"1D": 1e-3, "2D": 1e-2, "3D": 1e-2}


def read_adj(path: Path, dim: int) -> dict[str, tuple[list[tuple[str, str, str]], str | None]]:
    """Point id → (per coordinate (value, correction, σ) as printed, σ_P or None)."""
    out = {}
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.split("#", 1)[0].replace("\u2212", "-").strip()
        if not line:
            continue
        tok = line.split()
        n = {1: 4, 2: 8, 3: 11}[dim]
        assert len(tok) == n, f"{path.name}: unexpected line {raw!r}"
        out[tok[0]] = ([tuple(tok[1 + 3 * k: 4 + 3 * k]) for k in range(dim)], tok[-1] if dim > 1 else None)
    return out


def half_unit(text: str) -> float:
    """Half a unit in the last printed digit of a number."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0 ** (-decimals)


def adjust(path: Path):
    net = read_krumm(path)
    problem = krumm_problem(net)
    result = solve(problem)
    return net, problem, result


@needs_data
def test_all_networks_present():
    names = {p.stem for p in NETWORKS}
    assert {"Ghilani12_6_Height_fix", "Hoepke_Distance_free", "Wolf_DistanceDirectionAngle_free",
            "Wolf_3D_DistanceVerticalAngle_fix"} <= names
    for p in NETWORKS:
        assert p.with_suffix(".adj").exists()


def decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


@needs_data
@pytest.mark.parametrize("path", NETWORKS or [pytest.param(None, marks=pytest.mark.skip(
    reason=f"Krumm network data not found at {DATA}"))], ids=[p.stem for p in NETWORKS] or None)
def test_network_reproduces_published_adjustment(path: Path):
    """Every adjusted coordinate, σ and point σ_P rounds to the printed value
    (so each differs by at most half a unit of the last printed digit), and
    every σ printed to three or more significant digits is within 2 %."""
    net, problem, result = adjust(path)
    assert result.converged, result.message
    dim = net.dimension
    adj = read_adj(path.with_suffix(".adj"), dim)
    unit = ADJ_UNIT[path.parent.name]
    ps = problem.parameter_sets["points"]
    pos = {p: i for i, p in enumerate(ps.ids)}
    values = result.values["points"]
    post = result.std("points", "a posteriori")
    approx = net.coordinates[:, [0, 1, 2] if dim == 3 else [2] if dim == 1 else [0, 1]]
    for pid, (coords, sigma_p) in adj.items():
        i = pos[pid]
        for k, (val, corr, sig) in enumerate(coords):
            assert f"{values[i, k]:.{decimals(val)}f}" == val, f"{pid} component {k}: {values[i, k]:.6f}"
            assert f"{post[i, k] / unit:.{decimals(sig)}f}" == sig, f"{pid} component {k}: σ {post[i, k] / unit:.5f}"
            s_pub = float(sig) * unit
            if float(sig) >= 100 * half_unit(sig):
                assert abs(post[i, k] / s_pub - 1.0) <= 0.02
            # the correction column is adjusted − approximate in the stated unit
            # (Ghilani14_5's Campus: against the approximations the .dat comments
            # out as "a bug", see FORMAT.md's changelog)
            if not (path.stem == "Ghilani14_5_Distance_fix" and pid == "Campus"):
                assert abs((float(val) - approx[i, k]) / unit - float(corr)) <= half_unit(corr) + half_unit(val) / unit
        if sigma_p is not None:
            sp = float(np.sqrt(np.sum(post[i] ** 2))) / unit
            assert f"{sp:.{decimals(sigma_p)}f}" == sigma_p, f"{pid}: σ_P {sp:.5f}"


@needs_data
def test_published_sigma_are_a_posteriori():
    """A priori σ differ from the published ones by m0/σ0 wherever m0 ≠ σ0."""
    for path in NETWORKS:
        net, problem, result = adjust(path)
        ratio = result.sigma0 / result.sigma0_apriori
        adj = read_adj(path.with_suffix(".adj"), net.dimension)
        pid, (coords, _) = max(adj.items(), key=lambda kv: float(kv[1][0][0][2]))
        i = problem.parameter_sets["points"].ids.index(pid)
        s_pub = float(coords[0][2]) * ADJ_UNIT[path.parent.name]
        s_prior = result.std("points", "a priori")[i, 0]
        if abs(ratio - 1.0) > 0.05:
            assert abs(s_prior / s_pub - 1.0) > 0.04, path.stem
        assert abs(s_prior * ratio / s_pub - 1.0) < 0.02, path.stem


@needs_data
def test_free_networks_minimum_trace_over_all_points():
    for stem in ("Hoepke_Distance_free", "Wolf_DistanceDirectionAngle_free"):
        path = DATA / "2D" / f"{stem}.dat"
        net, problem, result = adjust(path)
        assert problem.datum is not None and len(problem.datum.points) == len(net.ids)
        # the corrections sum to zero per axis: the translation constraints
        corr = result.values["points"] - net.coordinates[:, :2]
        assert np.all(np.abs(corr.sum(axis=0)) < 1e-9)
        # redundancy counts the 3 datum constraints
        assert result.redundancy == result.n_observations - result.n_unknowns + 3
        # another datum (two points fixed) gives the same shape and residuals, larger trace
        net2 = read_krumm(path)
        net2.free = {}
        a, b = net2.ids[0], net2.ids[1]
        net2.fixed = {a: {"x", "y"}, b: {"x"}}
        p2 = krumm_problem(net2)
        r2 = solve(p2, correction_tol=1e-9)
        result = solve(krumm_problem(net), correction_tol=1e-9)
        assert r2.sigma0 == pytest.approx(result.sigma0, rel=1e-9)
        for g in result.residuals:
            np.testing.assert_allclose(r2.residuals[g], result.residuals[g], atol=1e-9)
        tr_free = float(np.sum(result.std("points") ** 2))
        tr_fixed = float(np.sum(r2.std("points") ** 2))
        assert tr_free < tr_fixed


@needs_data
def test_approximate_orientations_only_start_the_iteration():
    path = DATA / "2D" / "Wolf_DistanceDirectionAngle_free.dat"
    net, _, result = adjust(path)
    assert len(net.orientations) == 9
    net.orientations = {}
    r2 = solve(krumm_problem(net))
    np.testing.assert_allclose(r2.values["points"], result.values["points"], atol=1e-7)


@needs_data
def test_distance_blunder_line_is_commented_out():
    net = read_krumm(DATA / "2D" / "Ghilani14_5_Distance_fix.dat")
    assert [o.value for o in net.observations][0] == 5870.302
    assert len(net.observations) == 5
    assert all(o.sigma == 0.01 for o in net.observations)   # carried from the first line


# -- the reader on its own -------------------------------------------------------

def write(tmp_path: Path, text: str, name: str = "net.dat") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


BASE = """[Coordinates]
A 0 0
B 1000 0
C 0 1000
D 1000 1000
[Datum]
fix xA yA yB
[Sigma0]
1 mm
"""


def test_units_and_sigma_carry_over(tmp_path):
    p = write(tmp_path, BASE + """
[Winkel,dms,s]
A B C 270°00'00" 2.0 % comment
A C D 45°0'0.0"
[Angles]
B A D 100.0 0.001
[Directions]
C A 0.0 0.0003
C B 50.0
[Azimuth,dms]
A D 45°00'00" 1.5
% sigma^2 = sigma_c^2 + (s[km]*sigma_s)^2
[Distances]
A D 1414.214 0.002 0.003
[Distances,mm]
A B 1000000.0 3
""")
    net = read_krumm(p)
    assert net.sigma0 == pytest.approx(1e-3) and net.sigma0_unit == "mm"
    o = net.observations
    assert o[0].value == pytest.approx(1.5 * math.pi) and o[0].sigma == pytest.approx(2.0 * math.pi / 648000)
    assert o[1].sigma == o[0].sigma and o[1].value == pytest.approx(math.pi / 4)
    assert o[2].value == pytest.approx(math.pi / 2) and o[2].sigma == pytest.approx(0.001 * math.pi / 200)
    assert o[4].sigma == o[3].sigma and o[4].value == pytest.approx(math.pi / 4)
    assert o[5].kind == "azimuth" and o[5].sigma == pytest.approx(1.5 * math.pi / 648000)
    assert o[6].sigma == pytest.approx(math.hypot(0.002, 1.414214 * 0.003))   # proportional model
    assert o[7].value == pytest.approx(1000.0) and o[7].sigma == pytest.approx(0.003)
    net2 = read_krumm(p, distance_sigma_model="linear-variance")
    assert net2.observations[6].sigma == pytest.approx(math.sqrt(0.002 ** 2 + 1414.214 * 0.003 ** 2))
    prob = krumm_problem(net)
    assert prob.parameter_sets["orientations"].ids == ["C"]
    assert prob.parameter_sets["points"].fixed.tolist() == [[True, True], [False, True], [False, False], [False, False]]


def test_levelling_sigma_from_line_length(tmp_path):
    p = write(tmp_path, """[Coordinates]
A 100.0
B 0 0 101.0
[Datum]
fix A
[LevelledHeightDifferences]
A B 1.002 4000 0.002
B A -1.0 250
""")
    net = read_krumm(p)
    assert net.dimension == 1 and net.components == ("H",)
    assert net.observations[0].sigma == pytest.approx(0.004)
    assert net.observations[1].sigma == pytest.approx(0.001)
    r = solve(krumm_problem(net))
    # weighted mean of 1.002 (σ 4 mm) and 1.0 (σ 1 mm)
    w = np.array([1 / 16, 1.0])
    assert r.values["points"][1, 0] == pytest.approx(100.0 + (w @ [1.002, 1.0]) / w.sum())


@pytest.mark.parametrize("text, line, field, words", [
    (BASE + "[Distances]\nA B 1000.0\n", 11, "sigma_c", "no standard deviation"),
    (BASE + "[Distances]\nA B 10x0 0.01\n", 11, "value", "not a number"),
    (BASE + "[Distances]\nA E 1000 0.01\n", 11, "to", "not in [Coordinates]"),
    (BASE + "[Distances]\nA A 1000 0.01\n", 11, "to", "same point twice"),
    (BASE + "[Distances]\nA B 1000 -0.01\n", 11, "sigma_c", "positive"),
    (BASE + "[Distances]\nA B\n", 11, None, "fields"),
    (BASE + "[Winkel,dms,s]\nA B C 45.5 2\n", 11, "value", "degrees, minutes, seconds"),
    (BASE + "[Winkel,dms,s]\nA B C 45°61'0\" 2\n", 11, "value", "below 60"),
    (BASE + "[Angles,foo]\nA B C 45 2\n", 10, None, "unknown angle unit"),
    (BASE + "[Ellipsoid,dms]\n6378137.0 0.0066943800 9°0'0\" 1.0\n", 10, None, "not supported"),
    (BASE + "[3DBaseline]\nA B 1 2 3\n", 11, "covariance", "no covariance"),
    (BASE + "[Datum]\nfix xE\n", 11, "xE", "names no point"),
    (BASE + "[Datum]\nfix dyn\n", 11, "dyn", "no coordinate rows"),
    ("[Coordinates]\nA 0 0\nA 1 1\n[Distances]\nA A 1 1\n", 3, "id", "listed twice"),
    ("[Coordinates]\nA 0 abc\n", 2, "y", "not a number"),
    (BASE + "[Sigma0]\n1 furlong\n", 11, "unit", "unknown unit"),
    (BASE + "[SpatialDistances]\nA B 1000 0.01\n", 2, "z", "needs component"),
])
def test_bad_input_names_file_line_field(tmp_path, text, line, field, words):
    p = write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        net = read_krumm(p)
        krumm_problem(net)
    e = exc.value
    assert e.file == str(p) and e.line == line and e.field == field, str(e)
    assert words in str(e)


def test_free_datum_needs_every_component(tmp_path):
    p = write(tmp_path, """[Coordinates]
A 0 0
B 1000 0
C 0 1000
[Datum]
free xA yA xB
[Distances]
A B 1000 0.01
B C 1414.2 
A C 1000
""")
    with pytest.raises(InputError, match="needs all of") as exc:
        krumm_problem(read_krumm(p))
    assert exc.value.line == 5


def test_free_datum_with_wrong_defect_is_refused(tmp_path):
    """An angle-only free network lacks scale: the reader adds it; removing the
    scale constraint leaves a rank defect, adding one to a distance network
    over-constrains it — both refused."""
    xy = {"A": (0.0, 0.0), "B": (1000.0, 0.0), "C": (0.0, 1000.0), "D": (1000.0, 1000.0)}
    rng = np.random.default_rng(3)

    def az(s, t):
        return math.atan2(xy[t][0] - xy[s][0], xy[t][1] - xy[s][1])

    lines = []
    for st, bs, fs in ["ABC", "BCD", "CDA", "DAB", "ABD", "BCA"]:
        beta = (az(st, fs) - az(st, bs)) % (2 * math.pi) * 200 / math.pi + rng.normal(0, 0.001)
        lines.append(f"{st} {bs} {fs} {beta:.5f}" + (" 0.001" if not lines else ""))
    coords = "\n".join(f"{p} {x + rng.normal(0, 0.05):.3f} {y + rng.normal(0, 0.05):.3f}" for p, (x, y) in xy.items())
    text = (f"[Coordinates]\n{coords}\n[Datum]\nfree xA yA xB yB xC yC xD yD\n[Angles]\n"
            + "\n".join(lines) + "\n")
    net = read_krumm(write(tmp_path, text))
    prob = krumm_problem(net)
    assert prob.datum.scale and prob.datum.names() == ["translation X", "translation Y", "rotation about Z", "scale"]
    r = solve(prob)
    assert r.converged and r.redundancy == 6 - 8 + 4
    prob2 = krumm_problem(net)
    prob2.set_inner_constraints("points", components=(0, 1), scale=False)
    with pytest.raises(RankDeficiencyError):
        solve(prob2)
    text3 = text.replace("[Angles]", "[Distances]\nA D 1414.2 0.01\n[Angles]")
    prob3 = krumm_problem(read_krumm(write(tmp_path, text3, "d.dat")))
    assert not prob3.datum.scale
    assert solve(prob3).converged
    prob3.set_inner_constraints("points", components=(0, 1), scale=True)
    with pytest.raises(SapgoError, match="not the datum defect"):
        solve(prob3)


def test_plane_network_with_levelling(tmp_path):
    """Distances and levelled heights: x, y, H per point; C has no height and
    is not levelled, so its H is no unknown."""
    p = write(tmp_path, """[Coordinates]
A 0 0 100.0
B 1000 0 101.0
C 0 1000
[Datum]
fix xA yA yB zA
[Distances]
A B 1000.002 0.002
A C 1000.0
B C 1414.212
[LevelledHeightDifferences]
A B 1.003 1000 0.001
""")
    net = read_krumm(p)
    assert net.dimension == 2 and net.components == ("x", "y", "H")
    prob = krumm_problem(net)
    assert prob.parameter_sets["points"].fixed.tolist() == [[True, True, True], [False, True, False],
                                                           [False, False, True]]
    r = solve(prob)
    assert r.values["points"][1, 2] == pytest.approx(101.003)
    assert r.redundancy == 4 - 4
