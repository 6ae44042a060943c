"""THREED from the command line: the files it writes, their agreement with the
Python API, check points, and simulation set-ups."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.io.threed_project import load_threed_project, run_threed_project
from sapgo.io.threed_simulation_project import load_threed_simulation, run_threed_simulation

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "apollo15"
SIMS = ROOT / "examples" / "threed-simulation"


def test_threed_command_writes_report_tables_and_json(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["threed", str(EXAMPLE / "model_18-23.toml"), "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "report.txt").read_text(encoding="utf-8")
    assert "Computed σ0                           0.012 mm" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "check_points.csv", "control_points.csv", "iterations.csv", "parameters.csv", "report.txt",
        "transformed_points.csv"]
    doc = json.loads(js.read_text())
    api = run_threed_project(EXAMPLE / "model_18-23.toml")
    assert doc["sigma0_computed"] == pytest.approx(api.sigma0 * 1e3, rel=1e-12)
    assert doc["parameters"]["phi"]["sigma"] == pytest.approx(np.degrees(api.parameters_std[4]) * 3600, rel=1e-12)
    assert doc["parameters"]["scale"]["value"] == pytest.approx(api.parameters[6] * 1e3, rel=1e-12)
    assert doc["validity"]["reliable"] is True and doc["converged"] is True
    assert [p["point"] for p in doc["transformed_points"]] == api.points_ids
    rows = list(csv.DictReader((out / "transformed_points.csv").open()))
    assert len(rows) == 26 and float(rows[0]["sZ"]) == pytest.approx(api.points_std[0, 2], rel=1e-9)
    params = {r["parameter"]: r for r in csv.DictReader((out / "parameters.csv").open())}
    assert float(params["X_T"]["sigma"]) == pytest.approx(api.parameters_std[0], rel=1e-9)


def test_a_priori_scaling_is_labelled(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["threed", str(EXAMPLE / "model_18-23.toml"), "--a-priori", "--quiet", "--json", str(js)]) == 0
    assert capsys.readouterr().out == ""
    doc = json.loads(js.read_text())
    assert doc["scale"] == "a priori"
    p = doc["parameters"]["X_T"]
    assert p["sigma"] == pytest.approx(p["sigma_apriori"])


def test_check_points_named_in_the_manifest(tmp_path):
    for f in EXAMPLE.glob("*.csv"):
        shutil.copy(f, tmp_path)
    text = (EXAMPLE / "model_18-23.toml").read_text().replace(
        'file = "model_18-23.csv"', 'file = "model_18-23.csv"\ncheck = ["17"]')
    (tmp_path / "p.toml").write_text(text)
    project = load_threed_project(tmp_path / "p.toml")
    assert "17" not in project.control_ids and project.roles["17"] == "check"
    r = run_threed_project(project)
    assert r.check_ids == ["17"] and len(r.control_ids) == 5
    truth = np.array([8701.0, 5200.0, 301.0])
    k = r.points_ids.index("17")
    assert np.allclose(r.check_errors[0], r.points_ground[k] - truth)
    # The σ of the difference includes the check point's own ground σ.
    assert np.allclose(r.check_std[0], np.sqrt(r.points_std[k] ** 2 + np.array([15.0, 10.0, 25.0]) ** 2))
    assert np.all(np.abs(r.check_errors[0]) < 3 * r.check_std[0])


def test_simulation_setup_from_grid_reproduces_the_paper_configuration():
    setup = load_threed_simulation(SIMS / "wong1975_case2.toml")
    assert setup.ground.shape == (25, 3)
    assert np.ptp(setup.ground[:, 0]) == 125000.0 and np.ptp(setup.ground[:, 1]) == 125000.0
    assert np.allclose(np.sqrt(np.diagonal(setup.ground_cov, axis1=1, axis2=2)), 10.0)
    sim = run_threed_simulation(setup, cases=40)
    # σ of a translation: ground σ/√25 and model σ/√25 combined.
    assert np.allclose(sim.expected_rms()[:3], np.hypot(10.0, 0.1) / 5, rtol=1e-3)
    again = run_threed_simulation(setup, cases=3)
    assert np.array_equal(again.true_errors, sim.true_errors[:3])


def test_simulation_command(tmp_path, capsys):
    js, out = tmp_path / "s.json", tmp_path / "o"
    assert main(["threed-simulate", str(SIMS / "wong1975_case1.toml"), "--cases", "30", "--json", str(js),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "30 independent cases (seed 1975)" in text and "TRUE ERRORS AGAINST σ" in text
    doc = json.loads(js.read_text())
    assert doc["cases"] == 30 and doc["status_counts"] == {"converged": 30}
    assert doc["parameters"]["X_T"]["expected_rms_apriori"] == pytest.approx(np.hypot(1.0, 0.1) / 5, rel=1e-3)
    rows = list(csv.DictReader((out / "simulation_cases.csv").open()))
    assert len(rows) == 30 * 7


def test_simulation_from_a_threed_project_uses_its_control():
    setup = load_threed_simulation(EXAMPLE / "model_18-23.toml")
    assert setup.control_ids == ["27", "29", "15", "14", "17", "30"]
    sim = run_threed_simulation(setup, cases=20, seed=3)
    real = run_threed_project(EXAMPLE / "model_18-23.toml")
    # The a priori σ of a simulated case depends only on the geometry and the
    # stated σ, so it comes close to the real adjustment's a priori σ.
    assert np.allclose(sim.expected_rms()[:3], real.parameters_std_apriori[:3], rtol=0.05)
