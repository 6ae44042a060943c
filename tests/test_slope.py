"""Slope accuracy (sapgo.slope, ``sapgo slope``): the rigorous σ against Monte
Carlo, the 1974 formulas (Eqs. 5.3–5.8) from their inputs, and what the
cross-covariance of two points of one THREED model changes."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from sapgo import cli
from sapgo.derived import point_covariance, slope_angle
from sapgo.errors import InputError
from sapgo.io.slope_project import chain_profiles, detect_kind, read_pairs, run_slope_project
from sapgo.io.threed_project import load_threed_project
from sapgo.slope import (C_EXACT, C_PRINTED, PairError, chain_pairs, format_dm, sigma_slope_eq53, sigma_slope_eq57,
                         sigma_slope_eq58, slope)
from sapgo.threed import threed, transformation_model

ROOT = Path(__file__).resolve().parents[1]
APOLLO = ROOT / "examples" / "apollo15"
MODEL_22_27 = APOLLO / "model_22-27.toml"
BLOCK = ROOT / "examples" / "block" / "project.toml"
ROW = ["126", "118", "110", "103"]                      # a profile along X (east)
COLUMN = ["106", "107", "108", "109", "110", "111", "112"]   # a profile along Y (north)


@pytest.fixture(scope="module")
def project():
    return load_threed_project(MODEL_22_27)


@pytest.fixture(scope="module")
def result(project):
    from sapgo.io.threed_project import run_threed_project
    return run_threed_project(project)


# ---------------------------------------------------------------------------
# the printed formulas

def test_constants_are_those_of_c_1414():
    # Printed: 1.414, 81.016, 4861, 2.916e5 — 1.414·(180/π)^k·60^m rounded;
    # the exact √2 gives 81.0285, 4861.71, 2.91702e5.
    per = {"rad": 1.0, "deg": 180 / math.pi, "min": 180 / math.pi * 60, "sec": 180 / math.pi * 3600}
    for unit, f in per.items():
        assert C_PRINTED[unit] == pytest.approx(1.414 * f, rel=2.5e-4)
        assert C_EXACT[unit] == pytest.approx(math.sqrt(2) * f, rel=1e-15)
        assert C_PRINTED[unit] / C_EXACT[unit] - 1 == pytest.approx(-2.5e-4, abs=1.1e-4)
    assert C_EXACT["min"] == pytest.approx(4861.708, abs=1e-3)


def test_1974_formulas_reproduced_from_their_inputs():
    # D = 5000 m, Δh = 100 m, σ_h = 20 m, σ_XY = 10 m; (Δh/D)² = 0.0004.
    D, dh = 5000.0, 100.0
    # Eq. (5.8), minutes: 4861·20 / (5000·1.0004) = 97220/5002.
    assert sigma_slope_eq58(dh, D, 20.0, "min") == pytest.approx(97220 / 5002, rel=1e-15)
    assert 97220 / 5002 == pytest.approx(19.436226, abs=1e-6)
    # Eq. (5.7), minutes: 4861/1.0004 · √(20²/5000² + (100/5000²)²·10²) = 4861/1.0004 · √1.60016e-5.
    assert sigma_slope_eq57(dh, D, 20.0, 10.0, "min") == pytest.approx(4861 / 1.0004 * math.sqrt(1.60016e-5),
                                                                       rel=1e-15)
    assert sigma_slope_eq57(dh, D, 20.0, 10.0, "min") == pytest.approx(19.437197, abs=1e-6)
    # Eq. (5.3) with σ_Δh² = 2σ_h² (5.4) and σ_D² = 2σ_XY² (5.5, corrected), radians:
    # √(800/25e6 + 1.6e-11·200)/1.0004 = √3.20032e-5/1.0004 — Eq. (5.6) with the exact √2.
    s53 = sigma_slope_eq53(dh, D, 20.0 * math.sqrt(2), 10.0 * math.sqrt(2))
    assert s53 == pytest.approx(math.sqrt(3.20032e-5) / 1.0004, rel=1e-14)
    assert s53 == pytest.approx(sigma_slope_eq57(dh, D, 20.0, 10.0, "rad", "exact"), rel=1e-14)
    # Eq. (5.5) as printed (D² instead of 1/D²) would give σ_D = √2·σ_XY·D² — 5·10⁷ times too large.


def _independent_pair(sig_xy: float, sig_h: float) -> tuple[np.ndarray, np.ndarray]:
    values = np.array([[0.0, 0.0, 300.0], [3000.0, 4000.0, 400.0]])  # D = 5000, Δh = 100
    cov = np.broadcast_to(np.diag([sig_xy ** 2, sig_xy ** 2, sig_h ** 2]), (2, 3, 3)).copy()
    return values, cov


def test_slope_of_independent_points_equals_the_1974_formulas():
    t = slope(_independent_pair(10.0, 20.0), [("0", "1")])
    assert t.distance[0] == pytest.approx(5000.0) and t.height_difference[0] == pytest.approx(100.0)
    assert t.slope[0] == pytest.approx(math.atan(0.02))
    assert t.sigma_h[0] == 20.0 and t.sigma_xy[0] == 10.0 and t.rho_h[0] == 0.0
    # Independent points, uncorrelated coordinates: Eq. (5.3) is the rigorous σ.
    assert t.sigma[0] == pytest.approx(t.sigma_eq53[0], rel=1e-12)
    assert t.sigma[0] == pytest.approx(t.sigma_independent[0], rel=1e-12)
    assert t.sigma_eq57[0] == pytest.approx(t.sigma[0], rel=1e-12)
    assert t.sigma_in("eq58", "min")[0] == pytest.approx(97220 / 5002, rel=1e-15)
    assert t.sigma_in("eq57", "min")[0] == pytest.approx(19.437197, abs=1e-6)
    assert t.sigma_in("rigorous", "min")[0] == pytest.approx(math.sqrt(3.20032e-5) / 1.0004 * C_EXACT["min"]
                                                             / math.sqrt(2), rel=1e-12)


def test_eq58_agrees_with_rigorous_without_cross_covariance_and_sigma_xy():
    t = slope(_independent_pair(1e-3, 20.0), [("0", "1")], constants="exact")
    assert t.sigma_in("eq58", "min")[0] == pytest.approx(t.sigma_in("rigorous", "min")[0], rel=1e-9)
    t = slope(_independent_pair(1e-3, 20.0), [("0", "1")])   # printed c = 4861: 0.015 % low
    assert t.sigma_in("eq58", "min")[0] == pytest.approx(t.sigma_in("rigorous", "min")[0], rel=2e-4)


# ---------------------------------------------------------------------------
# a real THREED result: rigorous σ, Monte Carlo, and the cross-covariance

def test_rigorous_sigma_matches_monte_carlo_of_the_joint_distribution(result):
    t = slope(result, chain=ROW + ["102"])
    values, C = point_covariance(result, ROW + ["102"])
    rng = np.random.default_rng(1974)
    draws = values.ravel() + rng.standard_normal((20000, C.shape[0])) @ np.linalg.cholesky(C).T
    draws = draws.reshape(-1, len(ROW) + 1, 3)
    S = np.stack([slope_angle(draws[:, k], draws[:, k + 1])[0] for k in range(len(ROW))], axis=1)
    mc = S.std(axis=0, ddof=1)
    assert mc == pytest.approx(t.sigma, rel=0.05)
    # The joint covariance of the slopes too (neighbouring pairs share a point).
    assert np.corrcoef(S.T) == pytest.approx(t.covariance / np.outer(t.sigma, t.sigma), abs=0.03)
    # Eq. (5.8) is far off: it takes the two heights as independent.
    assert np.all(mc < 0.6 * t.sigma_eq58)


def test_rigorous_sigma_matches_repeated_adjustments(project):
    """The joint covariance itself (not only its propagation): perturb model and
    ground coordinates by their stated σ about an exact configuration, adjust
    again, and compare the slopes' true errors with the a priori σ."""
    kw = dict(model_cov=project.model_control_cov, ground_cov=project.ground_control_cov, ids=project.control_ids,
              points_cov=project.model_points_cov, points_ids=project.point_ids, sigma0=project.sigma0,
              scale="a priori")
    r0 = threed(project.model_control, project.ground_control, points=project.model_points, **kw)
    G, P, par = r0.control_adjusted, r0.points_ground, r0.parameters
    m_ctrl = transformation_model(np.tile(par, (len(G), 1)), G)[0]
    m_pts = transformation_model(np.tile(par, (len(P), 1)), P)[0]
    chain = ["126", "118", "110", "106", "107"]
    k = [project.point_ids.index(i) for i in chain]
    truth = slope_angle(P[k[:-1]], P[k[1:]])[0]
    t0 = slope(r0, chain=chain)
    Lm, Lg, Lp = (np.linalg.cholesky(c) for c in (project.model_control_cov, project.ground_control_cov,
                                                  project.model_points_cov))
    rng = np.random.default_rng(27)
    err = []
    for _ in range(400):
        noise = lambda L, x: x + np.einsum("nij,nj->ni", L, rng.standard_normal(x.shape))  # noqa: E731
        r = threed(noise(Lm, m_ctrl), noise(Lg, G), points=noise(Lp, m_pts), **kw)
        X = r.points_ground[k]
        err.append(slope_angle(X[:-1], X[1:])[0] - truth)
    true_rms = np.sqrt(np.mean(np.square(err), axis=0))
    assert true_rms == pytest.approx(t0.sigma, rel=0.12)
    # Neighbours (~5 km): Eq. (5.8) twice too large. The 20-km line 110→106
    # less so: the farther apart, the less the heights' errors are shared.
    assert np.all(true_rms[[0, 1, 3]] < 0.65 * t0.sigma_eq58[[0, 1, 3]])
    assert true_rms[2] < t0.sigma_eq58[2]


def test_cross_covariance_of_one_model_makes_the_formulas_wrong(result):
    t = slope(result, chain=ROW)
    tc = slope(result, chain=COLUMN)
    for tab in (t, tc):
        # Without the cross-covariance, the rigorous σ is Eq. (5.3)'s (the
        # points' own XY–Z correlations aside) and close to Eqs. (5.7)/(5.8)…
        assert tab.sigma_independent == pytest.approx(tab.sigma_eq53, rel=0.01)
        assert tab.sigma_eq57 == pytest.approx(tab.sigma_eq58, rel=0.01)
        # …but the heights are strongly correlated, and the slope far better
        # determined than the 1974 formulas say.
        assert np.all(tab.rho_h > 0.7)
        assert np.all(tab.sigma < 0.6 * tab.sigma_eq58)
    # Along X the slope's σ is about σ_φ (9′17″), along Y about σ_ω (4′08″):
    # the tilt of the transformation dominates.
    sphi, somega = np.degrees(result.parameters_std[4:2:-1]) * 60
    assert t.sigma_in("rigorous", "min") == pytest.approx(np.full(3, sphi), rel=0.1)
    ratio = tc.sigma_in("rigorous", "min") / somega
    assert np.all((ratio > 1.0) & (ratio < 1.5))
    assert np.diag(t.covariance) == pytest.approx(t.sigma ** 2, rel=1e-12)


def test_slope_table_units_and_formatting(result):
    t = slope(result, [("126", "118"), ("118", "126")])
    assert t.slope[0] == pytest.approx(-t.slope[1]) and t.sigma[0] == pytest.approx(t.sigma[1])
    # The reversed pair is the same slope with the opposite sign: correlation −1.
    assert t.covariance[0, 1] == pytest.approx(-t.sigma[0] ** 2)
    assert t.sigma_in("rigorous", "sec")[0] == pytest.approx(60 * t.sigma_in("rigorous", "min")[0])
    assert t.sigma_in("eq58", "deg")[0] == pytest.approx(81.016 * t.sigma_h[0] / (t.distance[0]
                                                         * (1 + (t.height_difference[0] / t.distance[0]) ** 2)))
    assert format_dm(math.radians(1 + 13.7 / 60)) == "1°13.7'"
    assert format_dm(-math.radians(0.5 / 60)) == "-0°00.5'"
    assert format_dm(math.radians(59.99 / 60)) == "1°00.0'"
    assert chain_pairs(["a", "b", "c"]) == [("a", "b"), ("b", "c")]


def test_slope_refuses_bad_pairs(result):
    with pytest.raises(PairError, match="unknown point '999'") as e:
        slope(result, [("126", "118"), ("118", "999")])
    assert (e.value.pair, e.value.pair_field) == (1, "to")
    with pytest.raises(PairError, match="to itself"):
        slope(result, [("126", "126")])
    with pytest.raises(InputError, match="no pairs"):
        slope(result, [])
    with pytest.raises(InputError, match="either"):
        slope(result, [("126", "118")], chain=ROW)
    values = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [5.0, 0.0, 0.0]])
    cov = np.array([np.eye(3), np.eye(3), np.zeros((3, 3))])
    with pytest.raises(PairError, match="one vertical"):
        slope((values, cov), [("0", "1")])
    with pytest.raises(PairError, match="no covariance") as e:
        slope((values, cov), [("0", "2")])
    assert e.value.pair_field == "to"
    t = slope((values, cov), [("0", "2")], require_covariance=False)
    assert t.sigma[0] > 0 and t.notes == []


def test_bundle_block_slopes():
    from sapgo.io.bundle_project import run_bundle_project
    r = run_bundle_project(BLOCK)
    t = slope(r, chain=["1", "2", "3", "4"])
    assert np.all(t.sigma > 0) and len(t) == 3
    # The orientation errors correlate neighbouring points of a block too.
    assert t.rho_h[0] > 0.3
    with pytest.raises(PairError, match="check point"):
        slope(r, [("1", "20")])


# ---------------------------------------------------------------------------
# the command line

@pytest.fixture
def sapgo_main():
    return cli.main


def test_cli_runs_on_the_example(sapgo_main, tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "s.json"
    argv = ["slope", str(MODEL_22_27), "--chain", *ROW, "--chain", *COLUMN, "--out", str(out), "--json", str(js)]
    assert sapgo_main(argv) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "report.txt").read_text(encoding="utf-8")
    assert "RMS ERRORS IN SLOPE (cf. Wong 1974, Table 15)" in printed and "profile 2" in printed
    assert sorted(p.name for p in out.iterdir()) == ["report.txt", "slopes.csv"]
    doc = json.loads(js.read_text())
    assert doc["kind"] == "threed" and doc["scale"] == "a posteriori" and doc["c_eq57"] == 4861
    rows = list(csv.DictReader((out / "slopes.csv").open(encoding="utf-8")))
    assert len(rows) == len(doc["slopes"]) == 9
    api = slope(run_slope_project(MODEL_22_27, chain_profiles([ROW]))[1], chain=ROW)
    assert doc["slopes"][0]["sigma_rigorous"] == pytest.approx(api.sigma_in("rigorous", "min")[0], rel=1e-12)
    assert float(rows[0]["sigma_eq58"]) == pytest.approx(api.sigma_in("eq58", "min")[0], rel=1e-9)
    assert rows[0]["slope_dm"] == format_dm(api.slope[0])


def test_cli_pairs_file_a_priori_and_bundle(sapgo_main, tmp_path, capsys):
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("# two profiles\nprofile,from,to\nA,126,118\nA,118,110\nB,8,126\n")
    js = tmp_path / "s.json"
    assert sapgo_main(["slope", str(MODEL_22_27), "--pairs", str(pairs), "--a-priori", "--quiet",
                       "--json", str(js)]) == 0
    assert capsys.readouterr().out == ""
    doc = json.loads(js.read_text())
    assert doc["scale"] == "a priori" and [r["profile"] for r in doc["slopes"]] == ["A", "A", "B"]
    assert doc["pairs_file"] == str(pairs)
    assert sapgo_main(["slope", str(BLOCK), "--chain", "1", "2", "3"]) == 0
    assert "(SAPGO-A)" in capsys.readouterr().out
    assert detect_kind(BLOCK) == "adjust" and detect_kind(MODEL_22_27) == "threed"


def _copy_example(tmp_path: Path, fixed_ground: bool = False) -> Path:
    for f in APOLLO.glob("*.csv"):
        shutil.copy(f, tmp_path)
    text = MODEL_22_27.read_text()
    if fixed_ground:
        text = text.replace("sigma = [15.0, 10.0, 25.0]       # m", "fixed = true")
    (tmp_path / "p.toml").write_text(text)
    return tmp_path / "p.toml"


@pytest.mark.parametrize("case, pairs_text, line, field, words", [
    ("unknown point", "from,to\n126,118\n118,999\n", 3, "to", "unknown point '999'"),
    ("to itself", "from,to\n126,118\n110,110\n", 3, "to", "to itself"),
    ("fixed control", "from,to\n8,126\n", 2, "from", "no covariance"),
    ("empty table", "from,to\n", 1, "from", "no pairs"),
    ("empty cell", "from,to\n126,\n", 2, "to", "empty cell"),
    ("missing column", "from,too\n126,118\n", 1, "to", "missing column"),
])
def test_cli_bad_pairs(sapgo_main, tmp_path, capsys, case, pairs_text, line, field, words):
    project = _copy_example(tmp_path, fixed_ground=case == "fixed control")
    pairs = tmp_path / "pairs.csv"
    pairs.write_text(pairs_text)
    out, js = tmp_path / "out", tmp_path / "s.json"
    assert sapgo_main(["slope", str(project), "--pairs", str(pairs), "--out", str(out), "--json", str(js)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    err = cap.err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"sapgo: error: {pairs}:{line}, field '{field}': ") and words in err
    assert not out.exists() and not js.exists()


def test_cli_bad_chain_and_project(sapgo_main, tmp_path, capsys):
    js = tmp_path / "s.json"
    assert sapgo_main(["slope", str(MODEL_22_27), "--chain", "126", "999", "--json", str(js)]) == 2
    err = capsys.readouterr().err
    assert "field '--chain'" in err and "unknown point '999'" in err and not js.exists()
    assert sapgo_main(["slope", str(MODEL_22_27), "--chain", "126", "--json", str(js)]) == 2
    assert "at least two points" in capsys.readouterr().err
    sim = ROOT / "examples" / "threed-simulation" / "wong1975_case1.toml"
    assert sapgo_main(["slope", str(sim), "--chain", "1", "2", "--json", str(js)]) == 2
    assert "simulation" in capsys.readouterr().err and not js.exists()


def test_read_pairs_keeps_lines_and_profiles(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("# comment\nfrom,to,profile\n126,118,east\n\n118,110,east\n")
    p = read_pairs(f)
    assert p.pairs == [("126", "118"), ("118", "110")] and p.lines == [3, 5] and p.profiles == ["east", "east"]
    c = chain_profiles([["a", "b", "c"], ["d", "e"]])
    assert c.pairs == [("a", "b"), ("b", "c"), ("d", "e")] and c.lines is None
    assert c.profiles == ["profile 1", "profile 1", "profile 2"]


def test_formulas_from_the_eq410_sigma(result, sapgo_main, capsys):
    eq410 = dict(zip(result.points_ids, result.points_std_eq410))
    t = slope(result, chain=ROW)
    t410 = slope(result, chain=ROW, formula_sigma=eq410)
    assert np.array_equal(t410.sigma, t.sigma) and np.array_equal(t410.rho_h, t.rho_h)
    k = [result.points_ids.index(i) for i in ROW]
    assert t410.sigma_h == pytest.approx(0.5 * (result.points_std_eq410[k[:-1], 2] + result.points_std_eq410[k[1:], 2]))
    assert sapgo_main(["slope", str(MODEL_22_27), "--chain", *ROW, "--eq410"]) == 0
    assert "elevation σ by Eq. (4.10)" in capsys.readouterr().out
    assert sapgo_main(["slope", str(BLOCK), "--chain", "1", "2", "--eq410"]) == 2
    assert "field '--eq410'" in capsys.readouterr().err
