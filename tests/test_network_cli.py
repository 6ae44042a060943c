"""``sapgo network``: the shipped example and a published network end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.io.network_report import error_ellipses

ROOT = Path(__file__).resolve().parents[1]
KRUMM = ROOT.parent / "shared" / "data" / "krumm-networks"
TRUTH = {"C": (1780.0, 1930.0), "D": (940.0, 1810.0), "E": (1400.0, 1450.0)}


def test_example_network_recovers_its_truth(tmp_path, capsys):
    js = tmp_path / "n.json"
    assert main(["network", str(ROOT / "examples" / "network" / "quadrilateral.dat"), "--json", str(js)]) == 0
    assert "geodetic network adjustment" in capsys.readouterr().out
    doc = json.loads(js.read_text())
    assert doc["status"] == "converged" and doc["redundancy"] == 11 and doc["validity"]["reliable"]
    pts = {p["point"]: p for p in doc["points"]}
    assert pts["A"]["fixed"] == ["x", "y"] and pts["A"]["sx"] == 0.0
    for pid, (x, y) in TRUTH.items():
        p = pts[pid]
        assert abs(p["x"] - x) < 3 * p["sx"] and abs(p["y"] - y) < 3 * p["sy"]


def test_error_ellipse_axes_and_bearing():
    # σ 3 along the bearing 30° (from north, clockwise) and 1 across it.
    t = np.radians(30.0)
    u = np.array([np.sin(t), np.cos(t)])
    v = np.array([np.cos(t), -np.sin(t)])
    C = 9 * np.outer(u, u) + np.outer(v, v)
    a, b, brg = error_ellipses(C[None])
    assert a[0] == pytest.approx(3.0) and b[0] == pytest.approx(1.0)
    assert np.degrees(brg[0]) == pytest.approx(30.0)


def test_published_free_network_from_the_command_line(tmp_path):
    path = KRUMM / "2D" / "Wolf_DistanceDirectionAngle_free.dat"
    if not path.exists():
        pytest.skip(f"reference network not found: {path} (../shared/data is absent)")
    js = tmp_path / "w.json"
    assert main(["network", str(path), "--json", str(js), "--quiet"]) == 0
    doc = json.loads(js.read_text())
    assert doc["datum"].startswith("inner constraints")
    p1 = next(p for p in doc["points"] if p["point"] == "1")
    # Published: 184423.0335 ± 2.183 cm, 726419.6616 ± 3.117 cm.
    assert round(p1["x"], 4) == 184423.0335 and round(p1["y"], 4) == 726419.6616
    assert p1["sx"] == pytest.approx(0.02183, rel=2e-3) and p1["sy"] == pytest.approx(0.03117, rel=2e-3)


def test_bad_network_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.dat"
    bad.write_text("[Coordinates]\nA 0 0\nB 100 x\n")
    assert main(["network", str(bad), "--json", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.dat:3" in err
    assert not (tmp_path / "o.json").exists()
