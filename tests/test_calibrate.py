"""Camera calibration from directional angles (Wong 1975, "Camera calibration"):
the observation model and its frames, the adjustment, its errors, the
simulation of the seeds' RBV camera, the project files and the command line."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from sapgo.calibrate import (CalibrationGeometryError, ParameterSpec, angle_model, angles_of, calibrate,
                             directional_angles, format_side, ideal_coordinates, reseau_grid, simulate_calibration,
                             unit_vector)
from sapgo.errors import InputError
from sapgo.geometry import arcsec_to_rad
from sapgo.geometry.camera import collinearity
from sapgo.io.calibration_project import (add_parser, format_dms_colon, load_calibration_project, parse_dms,
                                          run_calibration_project)
from sapgo.lsq import check_group_jacobian

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "calibration"
ARCSEC = float(arcsec_to_rad(1.0))
F = 0.126


def _truth(d: int = 0) -> tuple[np.ndarray, np.ndarray]:
    interior = np.array([12e-6, -30e-6, F, 0.07, 150.0][:3 + d])
    orientation = np.radians([0.3, -0.2, 120.0])
    return interior, orientation


def _angles(interior, orientation, xy):
    n = len(xy)
    return directional_angles(np.tile(interior, (n, 1)), np.tile(orientation, (n, 1)), xy)[0]


# -- the model --------------------------------------------------------------------

@pytest.mark.parametrize("d", [0, 1, 2])
def test_jacobians_match_finite_differences(d):
    rng = np.random.default_rng(d)
    n = 40
    # Parameters near the seeds' camera; k1, k2 sized so that a relative step is meaningful.
    interior = np.column_stack([rng.normal(0, 1e-4, n), rng.normal(0, 1e-4, n), rng.uniform(0.1, 0.2, n),
                                rng.uniform(-50, 50, n), rng.uniform(-5e4, 5e4, n)])[:, :3 + d]
    orientation = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n),
                                   rng.uniform(-np.pi, np.pi, n)])
    reseau = rng.uniform(-0.02, 0.02, (n, 2))
    # Steps of 1e-5 (of max(|value|, 1)): smaller ones are dominated by rounding in the k2 column.
    assert check_group_jacobian(directional_angles, interior, orientation, reseau, rel_step=1e-5) < 2e-6


def test_jacobian_of_the_wrapped_group_model_across_pi():
    # A camera turned about Y by 180°: α of its rays straddles ±π.
    n = 9
    xy = np.column_stack([np.linspace(-0.01, 0.01, n), np.linspace(0.005, -0.005, n)])
    interior, orientation = np.tile([0.0, 0.0, F], (n, 1)), np.tile([0.0, np.pi - 1e-3, 0.0], (n, 1))
    pred, _ = directional_angles(interior, orientation, xy)
    assert pred[:, 0].min() < -3.0 and pred[:, 0].max() > 3.0
    observed = pred.copy()
    observed[:, 0] = np.where(pred[:, 0] < 0, pred[:, 0] + 2 * np.pi, pred[:, 0])   # readings in [0, 2π)
    model = angle_model(observed)
    wrapped, _ = model(interior, orientation, xy)
    np.testing.assert_allclose(wrapped - observed, 0.0, atol=1e-12)
    assert check_group_jacobian(model, interior, orientation, xy, rel_step=1e-7) < 1e-5


def test_angle_definitions_are_consistent():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-3.0, 3.0, 100), rng.uniform(-1.5, 1.5, 100)
    u = unit_vector(a, b)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0)
    aa, bb = angles_of(u)
    np.testing.assert_allclose(aa, a, atol=1e-13)
    np.testing.assert_allclose(bb, b, atol=1e-13)
    np.testing.assert_allclose(angles_of(5.0 * u)[0], a, atol=1e-13)   # any length
    # α = β = 0 is the instrument's −Z; +α turns towards +X, +β towards +Y.
    np.testing.assert_allclose(unit_vector(0.0, 0.0), [0.0, 0.0, -1.0])
    assert unit_vector(0.1, 0.0)[0] > 0 and unit_vector(0.0, 0.1)[1] > 0
    # A camera aligned with the instrument: α = atan((x − x_p)/f), β = atan((y − y_p)/√((x − x_p)² + f²)).
    xy = np.array([[0.01, 0.0], [0.0, 0.01], [0.008, -0.006]])
    ang = _angles([1e-4, 2e-4, F], [0.0, 0.0, 0.0], xy)
    dx, dy = xy[:, 0] - 1e-4, xy[:, 1] - 2e-4
    np.testing.assert_allclose(ang[:, 0], np.arctan2(dx, F), atol=1e-15)
    np.testing.assert_allclose(ang[:, 1], np.arctan2(dy, np.hypot(dx, F)), atol=1e-15)


def test_rays_agree_with_the_collinearity_equation():
    # The instrument frame plays the ground frame of Eq. (2.21): a point far away
    # along the ray (α, β) images, by sapgo's collinearity, at the ideal
    # (distortion-free) reseau coordinates.
    rng = np.random.default_rng(4)
    n = 25
    xy = rng.uniform(-0.0127, 0.0127, (n, 2))
    interior, orientation = _truth(2)
    ang = _angles(interior, orientation, xy)
    far = 1e4 * unit_vector(ang[:, 0], ang[:, 1])
    station = np.tile(np.concatenate([[0.0, 0.0, 0.0], orientation]), (n, 1))
    img, *_ = collinearity(station, far, np.tile(interior[:3], (n, 1)))
    q, _, _ = ideal_coordinates(np.tile(interior, (n, 1)), xy)
    np.testing.assert_allclose(img, q + interior[:2], atol=1e-13)


def test_radial_distortion_is_browns():
    interior = np.array([[1e-3, -2e-3, F, 40.0, 3e4]])
    xy = np.array([[0.011, 0.004]])
    q, _, _ = ideal_coordinates(interior, xy)
    xb, yb = 0.011 - 1e-3, 0.004 + 2e-3
    r2 = xb ** 2 + yb ** 2
    L = 40.0 * r2 + 3e4 * r2 ** 2
    np.testing.assert_allclose(q[0], [xb - xb * L, yb - yb * L], rtol=1e-14)


# -- the adjustment -----------------------------------------------------------------

@pytest.mark.parametrize("distortion", [(), ("k1",), ("k1", "k2")])
def test_error_free_data_recover_the_truth(distortion):
    xy = reseau_grid()
    interior, orientation = _truth(len(distortion))
    ang = _angles(interior, orientation, xy)
    results = [calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC, distortion=distortion, eliminate=e)
               for e in (True, False)]
    truth = np.concatenate([interior, orientation])
    for r in results:
        assert r.converged and r.lsq.sigma0 < 1e-6
        assert r.parameter_names == ("x_p", "y_p", "f") + distortion + ("omega", "phi", "kappa")
        np.testing.assert_allclose(r.parameters[:3], truth[:3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.parameters, truth, rtol=1e-8, atol=1e-11)
        np.testing.assert_allclose(r.reseau, xy, atol=1e-13)
    # Brown's reduction and the dense solver agree (a priori: σ0 is zero here),
    # an order better than either matches the truth (the σ0 rule stops both
    # after two iterations, ~1e-9 from it; threaded BLAS rounds differently).
    a, b = results
    np.testing.assert_allclose(a.parameters, b.parameters, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(a.std_apriori, b.std_apriori, rtol=1e-8)


def test_noisy_calibration_reports_sigma_correlation_and_validity():
    xy = reseau_grid()
    interior, orientation = _truth(0)
    rng = np.random.default_rng(11)
    ang = _angles(interior, orientation, xy) + 2 * ARCSEC * rng.standard_normal(xy.shape)
    r = calibrate(xy + 2e-6 * rng.standard_normal(xy.shape), ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC)
    assert r.converged and r.reliable and r.validity_summary().startswith("Wong's test passed")
    assert r.redundancy == 2 * 81 - 6 and 0.8 < r.sigma0 < 1.2
    assert r.history[0].number == 0 and len(r.history) >= 2
    # The narrow field: principal point and rotation nearly inseparable.
    assert abs(r.correlation_of("x_p", "phi")) > 0.9999 and abs(r.correlation_of("y_p", "omega")) > 0.9999
    np.testing.assert_allclose(np.diag(r.correlation), 1.0)
    np.testing.assert_allclose(r.correlation, r.correlation.T)
    assert r.sigma("x_p") == pytest.approx(r.sigma("phi") * F, rel=0.01)
    true = np.concatenate([interior, orientation])
    assert np.all(np.abs(r.parameters - true) < 4 * r.std)
    assert np.all(np.abs(r.last_corrections) < r.std)


def test_fixed_and_weighted_parameters():
    xy = reseau_grid()
    interior, orientation = _truth(0)
    rng = np.random.default_rng(5)
    ang = _angles(interior, orientation, xy) + 2 * ARCSEC * rng.standard_normal(xy.shape)
    free = calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC)
    r = calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC,
                  parameters={"kappa": ParameterSpec("fixed", orientation[2]),
                              "x_p": ParameterSpec("weighted", interior[0], 5e-6)})
    assert r.modes == ("weighted", "free", "free", "free", "free", "fixed")
    assert r.value("kappa") == orientation[2] and r.sigma("kappa") == 0.0
    assert np.isnan(r.correlation_of("kappa", "f"))
    # The prior on x_p (5 µm against ~45 µm) also fixes φ through their correlation.
    assert r.sigma("x_p") < 5e-6 < free.sigma("x_p") and r.sigma("phi") < free.sigma("phi") / 5
    assert r.redundancy == free.redundancy + 2


def test_approximations_from_a_poor_setup():
    # A camera turned by 120° about its axis and tilted by a few degrees.
    xy = reseau_grid()
    interior = np.array([0.4e-3, -0.3e-3, 0.127])
    orientation = np.radians([3.0, -4.0, 120.0])
    ang = _angles(interior, orientation, xy)
    r = calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC)
    assert r.converged
    np.testing.assert_allclose(r.parameters, np.concatenate([interior, orientation]), atol=1e-10)


def test_too_few_reseau_points_is_an_error_naming_the_count():
    xy = reseau_grid()[[0, 8]]
    ang = _angles(*_truth(0), xy)
    with pytest.raises(InputError, match=r"2 reseau point\(s\) give 4 directional angles for 6 unknowns.*"
                                         r"at least 3 reseau points"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC)
    xy = reseau_grid()[[0, 8, 80]]
    ang = _angles(*_truth(1), xy)
    with pytest.raises(InputError, match=r"3 reseau point\(s\) give 6 directional angles for 7 unknowns.*"
                                         r"\(x_p, y_p, f, k1, omega, phi, kappa\); at least 4"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC, distortion=("k1",))
    # Three points off a line determine the six unknowns exactly (no redundancy).
    r = calibrate(xy, _angles(*_truth(0), xy), reseau_sigma=2e-6, angle_sigma=ARCSEC)
    assert r.redundancy == 0 and any("redundancy is zero" in n for n in r.notes)


def test_bad_values_are_named():
    xy = reseau_grid()[:12]
    ang = _angles(*_truth(0), xy)
    bad = ang.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match=r"reseau point '5': beta is not a finite number"):
        calibrate(xy, bad, reseau_sigma=2e-6, angle_sigma=ARCSEC)
    with pytest.raises(InputError, match=r"duplicate reseau point id 'a' \(rows 1 and 3\)"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC, ids=["a", "b", "a"] + [str(i) for i in range(9)])
    for s in (0.0, -1e-6, np.nan):
        with pytest.raises(InputError, match="σ must be a positive number"):
            calibrate(xy, ang, reseau_sigma=s, angle_sigma=ARCSEC)
    with pytest.raises(InputError, match="covariance of '1' is not positive definite"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=np.array([[1.0, 2.0], [2.0, 1.0]]) * ARCSEC ** 2)
    with pytest.raises(InputError, match=r"unknown camera parameter\(s\) \['k1'\].*add it to distortion"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC, parameters={"k1": ParameterSpec("fixed", 0.0)})
    with pytest.raises(InputError, match="distortion must be"):
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC, distortion=("k2",))


def test_rank_deficient_setups_are_diagnosed_by_name():
    # All reseau points on a line (within their measuring error).
    xy = np.column_stack([np.linspace(-0.01, 0.01, 9), np.full(9, 0.003)])
    ang = _angles(*_truth(0), xy)
    noisy = xy + 2e-6 * np.random.default_rng(0).standard_normal(xy.shape)
    with pytest.raises(CalibrationGeometryError, match="all 9 reseau points lie on one line"):
        calibrate(noisy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC)
    # Radial distortion with every point at one radius: k1 is a change of scale.
    t = np.linspace(0, 2 * np.pi, 9)[:-1]
    xy = 0.012 * np.column_stack([np.cos(t), np.sin(t)])
    ang = _angles(np.array([0.0, 0.0, F, 1.0]), np.zeros(3), xy)
    with pytest.raises(CalibrationGeometryError, match="undetermined combination.* of f, k1") as exc:
        calibrate(xy, ang, reseau_sigma=2e-6, angle_sigma=ARCSEC, distortion=("k1",))
    assert exc.value.parameters == [["f", "k1"]]


# -- simulation ---------------------------------------------------------------------

def test_the_rbv_reseau():
    side = format_side()
    assert side == pytest.approx(25.36e-3, abs=0.01e-3)
    xy = reseau_grid()
    assert xy.shape == (81, 2)
    assert np.allclose(xy.min(axis=0), -side / 2) and np.allclose(xy.max(axis=0), side / 2)
    # The corner points are at half the 16.2° field from the axis.
    corner = np.hypot(*xy[-1])
    assert np.degrees(np.arctan(corner / F)) == pytest.approx(8.1, abs=1e-12)


def test_a_simulated_case_is_reproducible_alone():
    sim = simulate_calibration(cases=3, seed=7)
    xy = reseau_grid()
    rng = np.random.default_rng([7, 2])
    xy_obs = xy + 2e-6 * rng.standard_normal(xy.shape)
    ang = _angles([0.0, 0.0, F], [0.0, 0.0, 0.0], xy) + 2 * ARCSEC * rng.standard_normal(xy.shape)
    r = calibrate(xy_obs, ang, reseau_sigma=2e-6, angle_sigma=2 * ARCSEC)
    np.testing.assert_array_equal(sim.estimates[2], r.parameters)
    np.testing.assert_array_equal(sim.std[2], r.std)


@pytest.mark.parametrize("seconds", [2.0, 4.0, 10.0])
def test_acceptance_true_errors_within_3_sigma(seconds):
    """The seeds' three cases, 500 simulated calibrations each (about 3 s each)."""
    sim = simulate_calibration(angle_sigma=seconds * ARCSEC, cases=500, seed=1975)
    assert sim.converged.all() and sim.redundancy == 156
    within = sim.within(3.0)
    assert np.all(within >= 0.99), dict(zip(sim.parameter_names, within))
    # The prediction is right in size too: RMS of true errors against σ (500 draws: ±3 %).
    ratio = sim.true_rms() / sim.expected_rms()
    assert np.all((ratio > 0.9) & (ratio < 1.1)), dict(zip(sim.parameter_names, ratio))
    # Wong's test: every last correction far below its σ.
    assert np.all(np.abs(sim.last_corrections) < 0.25 * sim.std)
    assert sim.mean_correlation("x_p", "phi") > 0.9999 and sim.mean_correlation("y_p", "omega") < -0.9999
    assert 0.98 < np.mean(sim.sigma0) < 1.02


# -- projects -------------------------------------------------------------------------

def test_the_command_line_module_mirrors_the_api_names():
    import sapgo.calibrate as api
    import sapgo.calibrate._calibrate as impl
    import sapgo.io.calibration_project as cp
    assert (cp.INTERIOR, cp.ORIENTATION, cp.DISTORTION) == (api.INTERIOR, api.ORIENTATION, api.DISTORTION)
    assert cp.WONG1975_ANGLE_SIGMA == api.WONG1975_ANGLE_SIGMA and cp.SYMBOL == impl.SYMBOL


def test_dms():
    assert parse_dms("-8:05:41.25") == pytest.approx(-np.radians(8 + 5 / 60 + 41.25 / 3600), abs=1e-15)
    assert parse_dms("0:00:01") == pytest.approx(ARCSEC)
    assert parse_dms("12°03'04.5\"") == pytest.approx(parse_dms("12:03:04.5"))
    for bad in ("8:60:00", "8:05", "abc", "8:05:61", "8.5"):
        with pytest.raises(ValueError):
            parse_dms(bad)
    for a in (-0.1412, 0.0, 1e-7, 2.5):
        assert abs(parse_dms(format_dms_colon(a)) - a) <= 0.005 * ARCSEC
    assert format_dms_colon(-1e-9) == "0:00:00.00"


def test_example_files_are_those_the_script_makes(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("make_calibration_example", EXAMPLE / "make_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "HERE", tmp_path)
    mod.main()
    for name in ("reseau.csv", "truth.csv"):
        assert (tmp_path / name).read_text() == (EXAMPLE / name).read_text(), name


def test_example_project_recovers_its_truth():
    project = load_calibration_project(EXAMPLE / "project.toml")
    assert len(project.ids) == 81 and project.distortion == ("k1",)
    assert project.reseau_cov[project.ids.index("23"), 0, 0] == pytest.approx(16e-12)
    r = run_calibration_project(project)
    truth = {row["parameter"]: float(row["value"]) for row in csv.DictReader((EXAMPLE / "truth.csv").open())}
    si = {"x_p": 1e-3, "y_p": 1e-3, "f": 1e-3, "k1": 1e6, "omega": np.pi / 180, "phi": np.pi / 180,
          "kappa": np.pi / 180}
    assert r.converged and r.reliable
    for name in r.parameter_names:
        assert abs(r.value(name) - truth[name] * si[name]) < 3 * r.sigma(name), name


# -- the command line -----------------------------------------------------------------

def main(argv):
    """``sapgo.cli.main`` with ``calibrate`` registered (a no-op once cli.py registers it)."""
    import sapgo.cli as cli
    original = cli.build_parser

    def build():
        p = original()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        if "calibrate" not in sub.choices:
            add_parser(sub)
        return p
    cli.build_parser = build
    try:
        return cli.main(argv)
    finally:
        cli.build_parser = original


def test_cli_on_the_example_project(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["calibrate", str(EXAMPLE / "project.toml"), "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "report.txt").read_text(encoding="utf-8")
    assert printed.splitlines()[5].startswith("VERDICT: σ reliable: converged") and "x_p–φ +0.9999" in printed
    assert sorted(p.name for p in out.iterdir()) == ["correlation.csv", "iterations.csv", "parameters.csv",
                                                     "report.txt", "reseau.csv"]
    doc = json.loads(js.read_text())
    api = run_calibration_project(EXAMPLE / "project.toml")
    assert doc["command"] == "calibrate" and doc["converged"] and doc["validity"]["reliable"]
    assert doc["verdict"]["level"] == "reliable" and [r["rung"] for r in doc["verdict"]["reasons"]] == [
        "convergence", "redundancy", "sigma0", "wong", "geometry"]
    assert doc["sigma0_computed"] == pytest.approx(api.sigma0, rel=1e-12)
    assert doc["parameters"]["f"]["value"] == pytest.approx(api.value("f") * 1e3, rel=1e-12)
    assert doc["parameters"]["x_p"]["sigma"] == pytest.approx(api.sigma("x_p") * 1e6, rel=1e-12)
    assert doc["parameters"]["phi"]["sigma"] == pytest.approx(api.sigma("phi") / ARCSEC, rel=1e-12)
    assert doc["parameters"]["k1"]["unit"] == "mm^-2"
    assert doc["correlation"]["pairs"]["x_p-phi"] == pytest.approx(api.correlation_of("x_p", "phi"))
    assert [p["id"] for p in doc["reseau"]] == api.reseau_ids
    rows = {r["parameter"]: r for r in csv.DictReader((out / "parameters.csv").open())}
    assert float(rows["y_p"]["sigma"]) == pytest.approx(api.sigma("y_p") * 1e6, rel=1e-9)
    corr = list(csv.DictReader((out / "correlation.csv").open()))
    assert float(corr[0]["phi"]) == pytest.approx(api.correlation_of("x_p", "phi"), rel=1e-9)
    assert len(list(csv.DictReader((out / "reseau.csv").open()))) == 81


def test_cli_a_priori_and_corrections(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["calibrate", str(EXAMPLE / "project.toml"), "--a-priori", "--corrections", "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "standard errors a priori" in printed and "        Δ x_p " in printed
    p = json.loads(js.read_text())["parameters"]["f"]
    assert p["sigma"] == pytest.approx(p["sigma_apriori"])


def test_cli_simulate(tmp_path, capsys):
    out, js = tmp_path / "sim", tmp_path / "s.json"
    assert main(["calibrate", "--simulate", "--angle-sigma", "2", "10", "--cases", "12", "--seed", "3",
                 "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "SET-UP 2: directional angles ±10\"" in printed
    assert "TRUE ERRORS VS. RMS ERRORS IN THE FIRST 5 SIMULATED CASES" in printed
    doc = json.loads(js.read_text())
    assert [s["angle_sigma_arcsec"] for s in doc["setups"]] == pytest.approx([2.0, 10.0], rel=1e-12)
    assert doc["camera"]["format_side_mm"] == pytest.approx(25.36, abs=0.01)
    sim = simulate_calibration(angle_sigma=10 * ARCSEC, cases=12, seed=3)
    assert doc["setups"][1]["parameters"]["x_p"]["expected_rms_apriori"] == pytest.approx(
        sim.expected_rms()[0] * 1e6, rel=1e-9)
    rows = list(csv.DictReader((out / "simulation_cases.csv").open()))
    assert len(rows) == 2 * 12 * 6
    assert (out / "simulation_report.txt").read_text(encoding="utf-8") == printed


def _project(tmp_path: Path, edit_table=None, edit_manifest=None) -> Path:
    shutil.copy(EXAMPLE / "project.toml", tmp_path / "project.toml")
    lines = (EXAMPLE / "reseau.csv").read_text().splitlines(keepends=True)
    if edit_table:
        lines = edit_table(lines)
    (tmp_path / "reseau.csv").write_text("".join(lines))
    if edit_manifest:
        (tmp_path / "project.toml").write_text(edit_manifest((tmp_path / "project.toml").read_text()))
    return tmp_path / "project.toml"


def _cell(lines, line, column, value):
    """Replace one cell (line counted from 1, as in the error messages)."""
    header = next(l for l in lines if not l.startswith("#")).strip().split(",")
    cells = lines[line - 1].rstrip("\n").split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells) + "\n"
    return lines


BAD = [
    ("nan", lambda l: _cell(l, 7, "y", "nan"), None, r"reseau\.csv:7, field 'y': 'nan' is not a finite number"),
    ("text", lambda l: _cell(l, 9, "x", "abc"), None, r"reseau\.csv:9, field 'x': 'abc' is not a number"),
    ("duplicate", lambda l: _cell(l, 8, "id", "12"), None, r"reseau\.csv:8, field 'id': duplicate id '12' \(first on line 6\)"),
    ("sigma zero", lambda l: _cell(l, 6, "sx", "0"), None, r"reseau\.csv:6, field 'sx': 0 is not > 0"),
    ("sigma negative", lambda l: _cell(l, 6, "sy", "-2"), None, r"reseau\.csv:6, field 'sy': -2 is not > 0"),
    ("bad dms", lambda l: _cell(l, 10, "alpha", "-4:67:39.95"), None,
     r"reseau\.csv:10, field 'alpha': '-4:67:39.95': minutes and seconds must be below 60"),
    ("empty angle", lambda l: _cell(l, 10, "beta", ""), None, r"reseau\.csv:10, field 'beta': empty cell"),
    ("missing column", lambda l: [x.replace(",beta,", ",bet,") for x in l], None,
     r"reseau\.csv:4, field '(beta|bet)'"),
    ("unknown column", lambda l: [x.replace(",sx,sy", ",sx,sz") for x in l], None,
     r"reseau\.csv:4, field 'sz': unknown column 'sz'"),
    ("too few", lambda l: l[:7], None, r"reseau\.csv, field 'id': 3 reseau point\(s\) give 6 directional angles "
     r"for 7 unknowns .* at least 4 reseau points are needed"),
    ("collinear", lambda l: l[:13], None, r"reseau\.csv, field 'x, y': all 9 reseau points \(lines 5–13\) lie on one line"),
    ("no default sigma", None, lambda t: re.sub(r"\nsigma = 2\.0 .*", "", t),
     r"reseau\.csv:5, field 'sx': empty cell, and the manifest gives no default σ of the reseau coordinates"),
    ("angle unit", None, lambda t: t.replace('angles = "dms"', 'angles = "degs"'),
     r"project\.toml, field 'units\.angles': unknown angle unit 'degs'"),
    ("distortion", None, lambda t: t.replace('["k1"]', '["k2"]'), r"project\.toml, field 'camera\.distortion'"),
    ("parameter", None, lambda t: t.replace("f = { value = 126.0 }", "k2 = { fixed = 0.0 }"),
     r"project\.toml, field 'parameters\.k2': k2 is not adjusted"),
    ("negative f", None, lambda t: t.replace("value = 126.0", "value = -126.0"),
     r"project\.toml, field 'parameters\.f\.value': expected a number > 0"),
    ("manifest sigma", None, lambda t: re.sub(r"\nsigma = 2\.0 .*", "\nsigma = -2.0", t),
     r"project\.toml, field 'reseau\.sigma': expected a number > 0"),
    ("unknown key", None, lambda t: t + "\n[extra]\n", r"project\.toml: unknown key\(s\) \['extra'\]"),
]


@pytest.mark.parametrize("edit_table, edit_manifest, message", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_cli_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, edit_table, edit_manifest, message):
    project = _project(tmp_path, edit_table, edit_manifest)
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["calibrate", str(project), "--out", str(out), "--json", str(js)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip()
    assert err.startswith("sapgo: error: ") and "\n" not in err
    assert re.search(message, err), err
    assert not out.exists() and not js.exists()


def test_cli_argument_errors(capsys):
    assert main(["calibrate"]) == 2
    assert "give a calibration PROJECT" in capsys.readouterr().err
    assert main(["calibrate", str(EXAMPLE / "project.toml"), "--simulate"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["calibrate", "--simulate", "--cases", "0"]) == 2
    assert "--cases: 0 is outside [1, 1000000]" in capsys.readouterr().err
    assert main(["calibrate", "--simulate", "--angle-sigma", "-2"]) == 2
    assert "--angle-sigma: '-2' is outside" in capsys.readouterr().err

