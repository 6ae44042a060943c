"""--vce, --reliability and --snooping on every adjusting command: the
sections reach the report and the JSON, their numbers are the library's, and
bad options are one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"


def _run(tmp_path, argv, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc = main([*argv, "--out", str(out), "--json", str(js), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return (out / "report.txt").read_text(encoding="utf-8"), json.loads(js.read_text())


def test_adjust_reports_all_three_and_the_numbers_are_the_librarys(tmp_path, capsys):
    report, js = _run(tmp_path, ["adjust", str(EX / "block" / "project.toml"), "--vce", "helmert",
                                 "--reliability", "--snooping", "--alpha", "0.01", "--power", "0.9"], capsys)
    assert "VARIANCE COMPONENTS (Helmert" in report and "RELIABILITY:" in report and "DATA SNOOPING" in report
    names = [c["name"] for c in js["variance_components"]["components"]]
    assert "image coordinates" in names and "station positions" in names
    from sapgo.io.bundle_project import load_bundle_project, run_bundle_project
    from sapgo.statistics import noncentrality, reliability, variance_components
    res = run_bundle_project(load_bundle_project(EX / "block" / "project.toml"))
    vc = variance_components(res.lsq.problem, method="helmert")
    got = {c["name"]: c["factor"] for c in js["variance_components"]["components"]}
    for c in vc.components:
        assert got[c.name] == pytest.approx(c.factor, rel=1e-9)
    rel = reliability(res.lsq, alpha=0.01, power=0.9)
    assert js["reliability"]["delta0"] == pytest.approx(noncentrality(0.01, 0.9))
    assert js["reliability"]["alpha"] == 0.01 and js["reliability"]["power"] == 0.9
    assert js["reliability"]["max_mdb_ratio"] == pytest.approx(
        np.nanmax(np.where(rel.testable, rel.mdb / rel.sigma, np.nan)), rel=1e-9)
    assert js["reliability"]["not_testable"] == int((~rel.testable).sum())
    assert js["data_snooping"]["status"] in ("clean", "max_removals", "no redundancy", "singular", "not converged")


def test_threed_reports_vce_and_reliability(tmp_path, capsys):
    report, js = _run(tmp_path, ["threed", str(EX / "apollo15" / "model_18-23.toml"), "--vce", "foerstner",
                                 "--reliability"], capsys)
    assert "VARIANCE COMPONENTS (Förstner" in report and "RELIABILITY:" in report
    assert "DATA SNOOPING" not in report and "data_snooping" not in js
    assert {c["name"] for c in js["variance_components"]["components"]} >= {"model coordinates"}


def test_network_vce_and_snooping(tmp_path, capsys):
    report, js = _run(tmp_path, ["network", str(EX / "network" / "quadrilateral.dat"), "--vce", "helmert",
                                 "--snooping", "--confidence", "0.99"], capsys)
    assert "VARIANCE COMPONENTS (Helmert" in report
    assert {c["name"] for c in js["variance_components"]["components"]} == {"distances", "angles"}
    assert "at 99 %" in report


def test_aicon_reports_vce(tmp_path, capsys):
    from fuzz_harness import synthetic_aicon_block
    d = tmp_path / "blk"
    d.mkdir()
    for name, data in synthetic_aicon_block().items():
        (d / name).write_bytes(data)
    report, js = _run(tmp_path, ["aicon", str(d / "block"), "--vce", "foerstner", "--reliability", "--snooping"],
                      capsys)
    assert "VARIANCE COMPONENTS" in report and "RELIABILITY:" in report and "DATA SNOOPING" in report
    assert js["variance_components"]["components"][0]["name"] == "image coordinates"


@pytest.mark.parametrize("opt", [["--vce", "minque"], ["--alpha", "0"], ["--alpha", "nan"], ["--power", "1"],
                                 ["--power", "-0.5"]])
def test_bad_statistics_options_are_one_line(tmp_path, capsys, opt):
    out = tmp_path / "o"
    assert main(["adjust", str(EX / "block" / "project.toml"), "--out", str(out), *opt]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sapgo: error: sapgo adjust: argument")
    assert not out.exists()
