"""The network report (``sapgo network``) in GNU Gama's order: sections
present and ordered, the residual table with one row per observation whose
numbers are the engine's, units as the file declares them (mm and cc in,
mm and cc out; dms angles with σ in seconds), ellipses and reliability from
the statistics modules, and the data-snooping section."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
from test_snooping import synthetic_network

from sapgo.cli import main
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.io.network_report import error_ellipses, network_summary, network_text_report, observation_units
from sapgo.io.report import to_json
from sapgo.lsq import solve
from sapgo.statistics._ellipses import point_ellipses
from sapgo.statistics._reliability import reliability

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "network" / "quadrilateral.dat"
KRUMM = ROOT.parent / "shared" / "data" / "krumm-networks"
needs_data = pytest.mark.skipif(not KRUMM.is_dir(), reason=f"Krumm network data not found at {KRUMM}")

#: Section titles in the order of gama-local's text output.
ORDER = ["VERDICT:", "General parameters", "Adjusted coordinates", "Orientation unknowns",
         "Mean errors and error ellipses", "Relative error ellipses", "Residuals", "Outliers and reliability"]
OLD_KEYS = {"sapgo_version", "command", "file", "project", "dimension", "status", "message", "converged", "stop",
            "sigma0_apriori", "sigma0_computed", "sigma0_unit", "redundancy", "n_observations", "n_unknowns",
            "datum", "sigma0_test", "verdict", "validity", "iterations", "points", "warnings"}
ROW = re.compile(r"^\s+(\d+) ")


def report_of(path: Path, **kw):
    net = read_krumm(path)
    res = solve(krumm_problem(net))
    summary = network_summary(net, res, **kw)
    return net, res, summary, network_text_report(summary)


def residual_rows(text: str) -> list[str]:
    body = text.split("\nResiduals\n", 1)[1].split("\nOutliers and reliability\n", 1)[0]
    return [line for line in body.splitlines() if ROW.match(line)]


def positions(text: str) -> list[int]:
    return [text.find(f"\n{t}\n") if not t.endswith(":") else text.find(t) for t in ORDER]


def test_sections_in_gama_order_and_residual_table(tmp_path, capsys):
    js = tmp_path / "q.json"
    assert main(["network", str(EXAMPLE), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    pos = [p for p, t in zip(positions(text), ORDER) if t != "Orientation unknowns"]
    assert all(p >= 0 for p in pos), pos
    assert pos == sorted(pos)
    doc = json.loads(js.read_text())
    assert OLD_KEYS <= set(doc)
    rows = residual_rows(text)
    assert len(rows) == doc["n_observations"] == len(doc["observations"]) == 17
    # Row numbers 1..n, in the engine's order.
    assert [int(ROW.match(r).group(1)) for r in rows] == list(range(1, 18))
    net = read_krumm(EXAMPLE)
    res = solve(krumm_problem(net))
    ot = res.outlier_test()
    rel = reliability(res)
    f = {"m": 1.0, "s": np.pi / 180 / 3600}
    for k, r in enumerate(doc["observations"]):
        fs = f[r["sigma_unit"]]
        assert r["residual"] == pytest.approx(ot.residual[k] / fs, rel=1e-9, abs=1e-12)
        assert r["sigma_residual"] == pytest.approx(ot.sigma_residual[k] / fs, rel=1e-9)
        assert r["redundancy_percent"] == pytest.approx(100 * ot.redundancy_number[k], rel=1e-9)
        assert r["statistic"] == pytest.approx(ot.statistic[k], rel=1e-9)
        assert r["mdb"] == pytest.approx(rel.mdb[k] / fs, rel=1e-9)
        # The printed residual is the engine's to its printed digits.
        cells = rows[k].split()
        unit_at = len(cells) - 1 - cells[::-1].index(r["sigma_unit"])
        v_text = cells[unit_at - 3]
        dec = len(v_text.split(".")[1])
        assert abs(float(v_text) - r["residual"]) <= 0.5 * 10 ** -dec + 1e-12
    # Angles of [Angles,dms,s]: observed printed in d°m's" to the file's value, v and σ in seconds.
    ang = [r for r in doc["observations"] if r["kind"] == "angle"]
    assert ang and all(r["sigma_unit"] == "s" and r["value_format"] == "dms" for r in ang)
    assert all(r["sigma"] == pytest.approx(3.0) for r in ang)
    assert "264°37'11.20\"" in text                      # the file: 264°37'11.2"
    assert all(r["points"] == ["E", "A", "B"] for r in ang[:1])


def test_units_of_the_file_are_honoured(tmp_path):
    path, where = synthetic_network(tmp_path)
    net, res, summary, text = report_of(path)
    rows = summary["observations"]
    dist = [r for r in rows if r["kind"] == "distance"]
    dirs = [r for r in rows if r["kind"] == "direction"]
    assert dist and dirs and len(rows) == res.n_observations
    assert {r["sigma_unit"] for r in dist} == {"mm"} and {r["value_unit"] for r in dist} == {"m"}
    assert {r["sigma_unit"] for r in dirs} == {"cc"} and {r["value_unit"] for r in dirs} == {"gon"}
    v = np.concatenate([res.residuals[g.name].ravel() for g in res.problem.groups])
    cc = np.pi / 200 * 1e-4
    for k, r in enumerate(rows):
        fs = 1e-3 if r["kind"] == "distance" else cc
        assert r["residual"] == pytest.approx(v[k] / fs, rel=1e-9, abs=1e-12)
        assert r["sigma"] == pytest.approx(3.0 if r["kind"] == "distance" else 5.0)
    # The observed value in the file's unit: the line's own number.
    lines = path.read_text().splitlines()
    for r in rows[:3] + rows[-3:]:
        assert r["observed"] == pytest.approx(float(lines[r["line"] - 1].split()[2]), abs=1e-9)
    printed = residual_rows(text)
    assert sum(" mm " in line for line in printed) == len(dist)
    assert sum(" cc " in line for line in printed) == len(dirs)
    # Ellipses from the statistics module, a posteriori with k from F(2, r).
    ell = point_ellipses(res, probability=0.95)
    p5 = next(p for p in summary["points"] if p["point"] == "P5")
    i = net.ids.index("P5")
    assert p5["ellipse_a"] == pytest.approx(ell.a[i]) and p5["ellipse_a_conf"] == pytest.approx(ell.a_conf[i])
    assert summary["confidence"]["k"] == pytest.approx(ell.k) and summary["confidence"]["basis"] == "a posteriori"
    assert summary["relative_ellipses"] and summary["orientations"]
    pos = positions(text)
    assert all(p >= 0 for p in pos) and pos == sorted(pos)
    # Observations that do not carry their units, and no file to read the
    # section headers from: the reader's defaults (m, gon).
    from dataclasses import replace
    gone = copy.copy(net)
    gone.path = str(tmp_path / "missing.dat")
    gone.observations = [replace(o, unit=None, sigma_unit=None) if hasattr(o, "unit") else o
                         for o in net.observations]
    assert set(observation_units(gone).values()) == {("m", "m"), ("gon", "gon")}
    # Without the units on the observations the headers of the file give them.
    gone.path = net.path
    assert set(observation_units(gone).values()) == {("m", "mm"), ("gon", "cc")}


def test_snooping_section_and_json(tmp_path):
    planted = {("s", "P6", "P7"): 0.030, ("r", "P10", "P11"): 0.0060}
    path, where = synthetic_network(tmp_path, blunders=planted)
    net, res, summary, text = report_of(path, snooping=True, probability=0.99)
    sn = summary["snooping"]
    assert sn["status"] == "clean" and sn["removed"] == 2
    removed = sorted(int(s["id"].rsplit("line ", 1)[1].rstrip(")")) for s in sn["steps"])
    assert removed == sorted(where[k] for k in planted)
    assert "DATA SNOOPING" in text and "stopped: no observation is flagged" in text
    # The report itself is of every observation: the blunders are flagged in the table.
    flagged = [r for r in summary["observations"] if r["flagged"]]
    assert {r["line"] for r in flagged} >= {where[k] for k in planted}
    assert summary["confidence"]["probability"] == 0.99 and "99 %" in text
    doc = json.loads(to_json(summary))
    assert doc["snooping"]["steps"][0]["step"] == 1 and doc["outliers"]["flagged"] == len(flagged)
    # Without snooping the section says so.
    _, _, s2, t2 = report_of(path)
    assert s2["snooping"] is None and "not asked for" in t2


def test_error_ellipses_still_importable_from_the_report():
    C = np.array([[[4.0, 0.0], [0.0, 1.0]]])
    a, b, brg = error_ellipses(C)          # σ 2 east, 1 north: the major axis points east
    assert (a[0], b[0]) == (2.0, 1.0) and brg[0] == pytest.approx(np.pi / 2)


@needs_data
def test_height_and_spatial_networks():
    _, _, s1, t1 = report_of(KRUMM / "1D" / "Ghilani12_6_Height_fix.dat")
    assert "Mean errors and error ellipses" not in t1 and len(residual_rows(t1)) == s1["n_observations"]
    assert {r["sigma_unit"] for r in s1["observations"]} == {"m"}
    net, res, s3, t3 = report_of(KRUMM / "3D" / "Wolf_3D_DistanceVerticalAngle_fix.dat")
    assert "error ellipsoids" in t3 and len(residual_rows(t3)) == s3["n_observations"]
    p = next(p for p in s3["points"] if p["point"] == "P")
    cov = res.block_covariances("points")[net.ids.index("P")]
    assert sum(a * a for a in p["ellipsoid_axes"]) == pytest.approx(np.trace(cov), rel=1e-9)
    assert s3["confidence"]["k3"] > s3["confidence"]["k"]
    # Gama's order holds here too (no orientations).
    pos = [p for p, t in zip(positions(t3), ORDER) if t != "Orientation unknowns"]
    assert all(q >= 0 for q in pos) and pos == sorted(pos)


@needs_data
def test_free_network_report_keeps_published_values():
    net, res, s, text = report_of(KRUMM / "2D" / "Wolf_DistanceDirectionAngle_free.dat")
    p1 = next(p for p in s["points"] if p["point"] == "1")
    assert round(p1["x"], 4) == 184423.0335 and p1["sx"] == pytest.approx(0.02183, rel=2e-3)
    assert s["general"]["datum_defect"] == 3
    assert "Orientation unknowns" in text
    pos = positions(text)
    assert all(q >= 0 for q in pos) and pos == sorted(pos)
