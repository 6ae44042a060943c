"""The network report (``sapgo network``) in GNU Gama's order: sections
present and ordered, the residual table with one row per observation whose
numbers are the engine's, units as the file declares them (mm and cc in,
mm and cc out; dms angles with σ in seconds), ellipses and reliability from
the statistics modules, and the data-snooping section; the other unknowns
(scale and additive constant of distances, with their t-tests) and the
restrictions with g(x̂) on synthetic networks of known truth, the counts of
the general parameters against the engine's redundancy, the orientation
unknowns, the unit of the point shift."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from test_krumm_features import GON, azimuth, coords_block, edm_file, levelling, write
from test_snooping import synthetic_network

from sapgo.cli import main
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.io.network_report import (
    _condition_unit,
    _extra_unknowns,
    error_ellipses,
    network_summary,
    network_text_report,
    observation_units,
)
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


# -- other unknowns, restrictions, counts --------------------------------------------------

ORDER_EXTRA = ["Adjusted coordinates", "Other unknowns", "Restrictions", "Mean errors and error ellipses",
               "Residuals", "Outliers and reliability"]


def section(text: str, title: str) -> str:
    """Body of one section (up to the next title underlined with '=')."""
    body = text.split(f"\n{title}\n{'=' * len(title)}\n", 1)[1]
    return re.split(r"\n[^\n]+\n=+\n", body, maxsplit=1)[0]


def extra_rows(body: str) -> list[str]:
    return [line for line in body.splitlines() if re.match(r"  (scale m|additive constant c)\s{2,}\d", line)]


def edm_report(tmp_path: Path, m: float, c: float, noise: float, seed: int, name: str = "edm.dat", **kw):
    path = write(tmp_path, edm_file(m, c, noise, np.random.default_rng(seed)), name)
    return (path, *report_of(path, **kw))


def test_other_unknowns_are_the_engines_and_cover_the_truth(tmp_path, capsys):
    m_true, c_true = 1 + 30e-6, 0.004                       # +30 ppm, +4 mm
    path, net, res, s, text = edm_report(tmp_path, m_true, c_true, 0.001, seed=5)
    ex = s["extra_unknowns"]
    assert [e["name"] for e in ex] == res.problem.parameter_sets["calibration"].ids == ["scale", "additive constant"]
    sd = res.std("calibration")[:, 0]
    r = res.redundancy
    for k, (e, truth, null, factor, unit) in enumerate(zip(ex, (m_true, c_true), (1.0, 0.0), (1e6, 1e3),
                                                           ("ppm", "mm"))):
        assert e["adjusted"] == res.values["calibration"][k, 0] and e["sigma"] == sd[k]
        assert e["approximate"] == null and e["correction"] == e["adjusted"] - null
        assert e["unit"] == unit and e["null_value"] == null
        assert e["adjusted_in_unit"] == pytest.approx((e["adjusted"] - null) * factor, rel=1e-12)
        assert e["sigma_in_unit"] == pytest.approx(sd[k] * factor, rel=1e-12)
        assert abs(e["adjusted"] - truth) < 3 * e["sigma"]            # the truth lies within 3σ
        assert e["acts_on"] == {"distance": 21} and e["line"] == net.extra_unknowns[k].line
        t = e["test"]
        assert t["statistic"] == pytest.approx((e["adjusted"] - null) / sd[k], rel=1e-12) and t["dof"] == r
        assert t["p_value"] == pytest.approx(2 * stats.t.sf(abs(t["statistic"]), r), rel=1e-9)
        assert t["critical_value"] == pytest.approx(stats.t.ppf(0.975, r), rel=1e-12)
        assert t["significant"] is True                               # 30 ppm, 4 mm against σ ≈ 0.4 ppm, 0.6 mm
    assert ex[0]["adjusted_in_unit"] == pytest.approx(30.0, abs=3 * ex[0]["sigma_in_unit"])
    assert -1 < ex[0]["correlation"]["additive constant"] == ex[1]["correlation"]["scale"] < 0
    # The section: after the coordinates, before the ellipses; its numbers to their printed digits.
    pos = [text.find(f"\n{t}\n") for t in ORDER_EXTRA if t != "Restrictions"]
    assert all(p >= 0 for p in pos) and pos == sorted(pos)
    body = section(text, "Other unknowns")
    assert "(m − 1)·10⁶ ppm" in body and "m·ℓ + c·sign(ℓ) = f(x)" in body and "α = 0.05" in body
    rows = extra_rows(body)
    assert len(rows) == 2 and len(rows[0]) == len(rows[1])           # fixed width
    for e, row in zip(ex, rows):
        cells = row.split()
        assert cells[-1] == "yes" and cells[-4] == e["unit"] and "21 distances" in row
        for cell, key in zip(cells[-8:-4], ("approximate_in_unit", "adjusted_in_unit", "correction_in_unit",
                                             "sigma_in_unit")):
            dec = len(cell.split(".")[1])
            assert abs(float(cell) - e[key]) <= 0.5 * 10 ** -dec + 1e-12, (key, cell, e[key])
        assert float(cells[-3]) == pytest.approx(e["test"]["statistic"], abs=0.005)
        assert float(cells[-2]) == pytest.approx(e["test"]["p_value"], rel=5e-3)
    assert f"m = {ex[0]['adjusted']:.10f}" in body and f"t({r}, 0.975) = {stats.t.ppf(0.975, r):.3f}" in body
    # The counts: 21 − 10 + 0 + 0 = 11, the engine's redundancy; by set.
    gen = s["general"]
    assert gen["unknowns_by_set"] == {"points": 8, "calibration": 2}
    assert sum(gen["unknowns_by_set"].values()) == res.n_unknowns
    chk = gen["redundancy_check"]
    assert chk["agrees"] and chk["redundancy"] == res.redundancy == 21 - 10 == chk["n_observations"] - chk["n_unknowns"]
    assert "redundancy                11      = 21 − 10 + 0 + 0" in text
    assert "scale/constant     2" in section(text, "General parameters")
    # The JSON carries the same numbers, through the command line too.
    js = tmp_path / "edm.json"
    assert main(["network", str(path), "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "\nOther unknowns\n" in out and section(out, "Other unknowns") == body
    doc = json.loads(js.read_text())
    assert OLD_KEYS <= set(doc) and doc["extra_unknowns_alpha"] == 0.05
    for d, e in zip(doc["extra_unknowns"], ex):
        for key in ("adjusted", "sigma", "approximate", "adjusted_in_unit", "sigma_in_unit", "unit", "acts_on"):
            assert d[key] == e[key]
        assert d["test"] == e["test"]
    assert doc["general"]["redundancy_check"] == chk and doc["restrictions"] == []


def test_significance_of_the_extra_unknowns(tmp_path):
    """A null offset is not significant (seed 11, and at the level α over a
    Monte Carlo of 400 networks); a large one is; another α moves the
    critical value."""
    _, _, res, s, text = edm_report(tmp_path, 1.0, 0.0, 0.001, seed=11)
    assert [e["test"]["significant"] for e in s["extra_unknowns"]] == [False, False]
    assert all(abs(e["test"]["statistic"]) < e["test"]["critical_value"] for e in s["extra_unknowns"])
    rows = extra_rows(section(text, "Other unknowns"))
    assert [row.split()[-1] for row in rows] == ["no", "no"] and "does not differ significantly from 1" in text
    _, _, _, s2, t2 = edm_report(tmp_path, 1.0, 0.0, 0.001, seed=11, significance=0.5)
    assert s2["extra_unknowns"][0]["test"]["critical_value"] == pytest.approx(stats.t.ppf(0.75, res.redundancy))
    assert "α = 0.5" in section(t2, "Other unknowns")
    with pytest.raises(ValueError, match="significance"):
        network_summary(read_krumm(tmp_path / "edm.dat"), res, significance=1.0)
    rng = np.random.default_rng(2024)
    n, rejected = 400, np.zeros(2, int)
    for _ in range(n):
        p = write(tmp_path, edm_file(1.0, 0.0, 0.001, rng), "mc.dat")
        net = read_krumm(p)
        rejected += [e["test"]["significant"] for e in _extra_unknowns(net, solve(krumm_problem(net)), 0.05)]
    low, high = stats.binom.ppf([0.0005, 0.9995], n, 0.05)
    assert np.all((low <= rejected) & (rejected <= high)), rejected
    # A large offset: always significant.
    _, _, _, s3, _ = edm_report(tmp_path, 1 - 200e-6, -0.02, 0.001, seed=11)
    assert all(e["test"]["significant"] and e["test"]["p_value"] < 1e-6 for e in s3["extra_unknowns"])
    big = s3["extra_unknowns"][0]
    assert big["adjusted_in_unit"] == pytest.approx(-200.0, abs=3 * big["sigma_in_unit"])


def test_extra_unknowns_without_redundancy_are_not_tested(tmp_path):
    pts = {"P1": (0.0, 0.0), "P2": (1000.0, 0.0), "P3": (0.0, 1000.0), "P4": (600.0, 700.0)}
    m, c = 1 + 50e-6, 0.003
    obs = "\n".join(f"{a} {b} {(math.dist(pts[a], pts[b]) - c) / m!r}" + (" 0.001" if k == 0 else "")
                    for k, (a, b) in enumerate([("P1", "P2"), ("P1", "P4"), ("P2", "P4"), ("P3", "P4")]))
    approx = {**pts, "P4": (600.05, 699.97)}
    path = write(tmp_path, f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix P1 P2 P3\n[Distances]\n{obs}\n"
                 "[ApproximateScale]\n1\n[ApproximateAdditiveConstant]\n0\n", "r0.dat")
    net, res, s, text = report_of(path)
    assert res.redundancy == 0 and s["general"]["redundancy_check"]["agrees"]
    assert [e["test"] for e in s["extra_unknowns"]] == [None, None]
    assert s["extra_unknowns"][0]["adjusted"] == pytest.approx(m, abs=1e-10)
    assert section(text, "Other unknowns").count("not tested (redundancy 0)") == 2


def restricted_network(tmp_path: Path, restriction: str, name: str = "r.dat") -> tuple[Path, float]:
    truth = {"A": (0.0, 0.0), "B": (2000.0, 0.0), "G": (610.0, 820.0), "H": (1550.0, 950.0)}
    r = np.random.default_rng(17)
    dist = "\n".join(f"{a} {b} {math.dist(truth[a], truth[b]) + r.normal(0, 0.005)!r}" + (" 0.005" if k == 0 else "")
                     for k, (a, b) in enumerate([("A", "G"), ("B", "G"), ("A", "H"), ("B", "H"), ("G", "H")]))
    ang = (azimuth(truth["G"], truth["H"]) - azimuth(truth["G"], truth["A"])) % (2 * math.pi) / GON
    approx = {p: (x + 0.2, y - 0.1) if p in "GH" else (x, y) for p, (x, y) in truth.items()}
    d = 948.9                                   # the truth: 948.947 m
    text = (f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix A B\n[Distances]\n{dist}\n[Angles]\n"
            f"G A H {ang + 0.002!r} 0.001\n[Restrictions]\n{restriction.format(d=d)}\n")
    return write(tmp_path, text, name), d


def test_restrictions_hold_at_the_adjusted_coordinates(tmp_path):
    path, d = restricted_network(tmp_path, "(xG-xH)^2+(yG-yH)^2-{d}^2")
    net, res, s, text = report_of(path)
    assert res.converged
    (rs,) = s["restrictions"]
    assert rs["text"] == "(xG-xH)^2+(yG-yH)^2-948.9^2" and rs["line"] == net.conditions[0].line == 17
    assert path.read_text().splitlines()[rs["line"] - 1] == rs["text"]
    ids = res.problem.parameter_sets["points"].ids
    G, H = res.values["points"][ids.index("G")], res.values["points"][ids.index("H")]
    g = (G[0] - H[0]) ** 2 + (G[1] - H[1]) ** 2 - d ** 2
    assert rs["value"] == pytest.approx(g, abs=1e-9 * d ** 2)
    assert abs(rs["value"]) < 1e-8 * d ** 2 and rs["unit"] == "m²" and rs["holds"] and rs["redundancy"] == 1
    assert rs["gradient_norm"] == pytest.approx(2 * math.sqrt(2) * math.dist(G, H), rel=1e-9)
    assert rs["shift"] == pytest.approx(abs(rs["value"]) / rs["gradient_norm"]) and rs["shift"] < 1e-9
    # printed: g(x̂) with its unit, below 1e-8 of d²
    pos = [text.find(f"\n{t}\n") for t in ORDER_EXTRA if t != "Other unknowns"]
    assert all(p >= 0 for p in pos) and pos == sorted(pos)
    body = section(text, "Restrictions")
    (row,) = [line for line in body.splitlines() if rs["text"] in line]
    cells = row.split()
    assert cells[0] == "17" and cells[-1] == "yes" and cells[-2] == "+1" and cells[-4] == "m²"
    printed = float(cells[-5])
    assert abs(printed) < 1e-8 * d ** 2 and printed == pytest.approx(rs["value"], rel=1e-3, abs=1e-300)
    # counts: 6 observations − 4 unknowns + 1 condition + 0 datum constraints
    gen = s["general"]
    assert gen["n_conditions"] == 1 and gen["datum_defect"] == 0 and gen["redundancy_check"]["agrees"]
    assert res.redundancy == 6 - 4 + 1 == gen["redundancy_check"]["redundancy"]
    assert "conditions                 1      datum defect         0" in text
    assert "redundancy                 3      = 6 − 4 + 1 + 0" in text
    doc = json.loads(to_json(s))
    assert doc["restrictions"][0]["value"] == rs["value"] and doc["restrictions"][0]["unit"] == "m²"
    assert doc["general"]["n_conditions"] == 1
    # The same condition as a distance: g in m, also ~0.
    _, _, s2, t2 = report_of(restricted_network(tmp_path, "sqrt((xG - xH)^2 + (yG - yH)^2) - {d}", "root.dat")[0])
    assert s2["restrictions"][0]["unit"] == "m" and abs(s2["restrictions"][0]["value"]) < 1e-8 * d
    assert " m " in [line for line in t2.splitlines() if "sqrt((xG" in line][0]


def test_restriction_counts_in_a_free_network_and_a_levelling(tmp_path):
    pts = {"A": (0.0, 0.0), "B": (1000.0, 30.0), "C": (980.0, 1010.0), "D": (-20.0, 990.0)}
    r = np.random.default_rng(23)
    pairs = [("A", "B"), ("B", "C"), ("C", "D"), ("D", "A"), ("A", "C"), ("B", "D")]
    dist = "\n".join(f"{a} {b} {math.dist(pts[a], pts[b]) + r.normal(0, 0.003)!r}" + (" 0.003" if k == 0 else "")
                     for k, (a, b) in enumerate(pairs))
    approx = {p: (x + r.normal(0, 0.05), y + r.normal(0, 0.05)) for p, (x, y) in pts.items()}
    path = write(tmp_path, f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfree A B C D\n[Distances]\n{dist}\n"
                 "[Restrictions]\n(xA-xC)^2 + (yA-yC)^2 - 1400.0^2\n", "free.dat")
    net, res, s, text = report_of(path)
    gen = s["general"]
    # the datum defect counts the datum constraints only (3), not the condition
    assert gen["datum_defect"] == gen["datum_constraints"] == 3 and gen["n_conditions"] == 1
    assert res.redundancy == 6 - 8 + 1 + 3 == gen["redundancy_check"]["redundancy"]
    assert "= 6 − 8 + 1 + 3 (observations − unknowns + conditions + datum constraints)" in text
    assert "INCONSISTENT" not in text and s["restrictions"][0]["holds"]
    # A linear restriction of heights: g in m.
    lev = levelling(np.random.default_rng(13), "fix 1", {}) + "[Restrictions]\nh5 - h3 - 3.36\n"
    _, res2, s2, t2 = report_of(write(tmp_path, lev, "lev.dat"))
    (rs,) = s2["restrictions"]
    h = res2.values["points"][:, 0]
    assert rs["unit"] == "m" and rs["value"] == pytest.approx(h[4] - h[2] - 3.36, abs=1e-12)
    assert abs(rs["value"]) < 1e-9 and s2["general"]["redundancy_check"]["agrees"]
    assert res2.redundancy == 9 - 5 + 1


@pytest.mark.parametrize("expression, unit", [
    ("(xG-xH)^2+(yG-yH)^2-1440.6^2", "m²"), ("sqrt((xG-xH)**2+(yG-yH)**2) - 1440.6", "m"),
    ("hG - hH - 3.36", "m"), ("2*xG - xH", "m"), ("(xG-xH)/(yG-yH) - 0.5", ""),
    ("atan2(xH-xG, yH-yG) - 1.2", ""), ("xG^1.5 - 3*yG^1.5", "m^(3/2)"), ("xG*yG*xH - 1e9", "m³"),
    ("1/xG - 0.001", "m⁻¹"), ("xG*yG - 3*xH", None), ("sin(xG) - 0.5", None), ("xG^yG - 1", None)])
def test_unit_of_a_restriction(tmp_path, expression, unit):
    path = write(tmp_path, f"[Coordinates]\nG 0 0 0\nH 1 1 1\n[Datum]\n[SpatialDistances]\nG H 1.7 0.001\n"
                 f"[Restrictions]\n{expression}\n")
    (cond,) = read_krumm(path).conditions
    assert _condition_unit(cond._expression) == unit


def test_orientation_unknowns_and_the_unit_of_the_point_shift(tmp_path):
    path, _ = synthetic_network(tmp_path)
    net, res, s, text = report_of(path)
    start = krumm_problem(net).parameter_sets["orientations"].values[:, 0]
    assert len(s["orientations"]) == len(start) == 12
    for o, o0 in zip(s["orientations"], start):
        assert o["approximate_deg"] == pytest.approx(np.degrees(o0), abs=1e-12)
        assert (o["approximate_deg"] + o["correction_deg"] - o["o_deg"]) % 360.0 == pytest.approx(0.0, abs=1e-9)
        assert abs(o["correction_deg"]) < 180
    body = section(text, "Orientation unknowns")
    assert "approximate [°]" in body and "corr. [″]" in body
    row = [line for line in body.splitlines() if line.split()[:1] == [s["orientations"][0]["station"]]][0]
    cells = [float(c) for c in row.split()[1:]]
    o = s["orientations"][0]
    assert cells == pytest.approx([o["approximate_deg"] % 360, 3600 * o["correction_deg"], o["o_deg"] % 360,
                                   3600 * o["so_deg"]], abs=0.006)
    # The reliability sentence says the unit of the point shift.
    rel = reliability(res, point_set="points")
    j = rel.worst_external
    assert "coordinates' unit" not in s["reliability_summary"]
    assert f"moving point {rel.point[j]} by {rel.point_shift[j]:.3g} m ({1e3 * rel.point_shift[j]:.3g} mm)" \
        in s["reliability_summary"] and s["reliability_summary"] in text
    assert s["reliability"]["max_point_shift"] == pytest.approx(rel.point_shift[j])
    assert s["reliability"]["max_point_shift_at"] == rel.point[j] and s["reliability"]["point_shift_unit"] == "m"
    # No extra unknowns, no conditions: no such sections; the counts still add up.
    assert "\nOther unknowns\n" not in text and "\nRestrictions\n" not in text
    assert s["extra_unknowns"] == [] and s["restrictions"] == []
    assert s["general"]["unknowns_by_set"] == {"points": 20, "orientations": 12}
    assert s["general"]["redundancy_check"]["agrees"]


# -- a network given in latitude/longitude: its results back on the ellipsoid ------------------

NO_PYPROJ = "pyproj is not installed (pip install 'sapgo[crs]'): a network on a transverse Mercator grid is not read"
#: Offsets (ΔB, ΔL) [°] of the points from the network's origin; A and B are held fixed.
GEO_OFFSETS = {"A": (0.0, 0.0), "B": (0.025, 0.05), "C": (-0.015, 0.045), "D": (0.018, 0.015), "E": (-0.002, 0.075)}
GEO_SECTION = "Adjusted geographic coordinates"


def projected_network(tmp_path: Path, *, origin: tuple[float, float] = (48.13, 11.56), meridian: float = 9.0,
                      unit: str = "dms", plane_point: bool = False, seed: int = 7, name: str = "geo.dat"):
    """A synthetic network on a GRS 80 transverse Mercator grid (k0 0.9996,
    false easting 500 km): observations simulated on the grid from the true
    B, L (the reader takes them as grid observations), A and B fixed, the
    others given 0.00003° south-west of the truth (~3 m) for the adjustment
    to move; ``plane_point`` adds F in a plane ``[Coordinates]`` on the same
    grid (no given B, L). Returns the path, the network, the adjustment, the
    summary, the text and the given B, L [rad] as the file states them."""
    from test_krumm_projection import dms, parse_dms

    from sapgo.io.krumm import ELLIPSOIDS, KrummProjection

    def text(deg: float) -> str:
        return dms(deg) if unit == "dms" else f"{deg / (0.9 if unit == 'gon' else 1.0):.12f}"

    def back(t: str) -> float:
        return parse_dms(t) if unit == "dms" else float(t) * (0.9 if unit == "gon" else 1.0)

    a, rf, _ = ELLIPSOIDS["grs80"]
    mer = text(meridian)
    proj = KrummProjection("grs80", a, (2 - 1 / rf) / rf, rf, math.radians(back(mer)), 0.9996, 500_000.0, 0.0)
    true_bl = {p: (origin[0] + db, origin[1] + dl) for p, (db, dl) in GEO_OFFSETS.items()}
    if plane_point:
        true_bl["F"] = (origin[0] + 0.010, origin[1] + 0.030)
    true_text = {p: (text(b), text(lon)) for p, (b, lon) in true_bl.items()}
    truth = {p: np.array([float(v) for v in proj.to_grid(math.radians(back(b)), math.radians(back(lon)))])
             for p, (b, lon) in true_text.items()}
    rng = np.random.default_rng(seed)
    sd, sa = 0.002, math.radians(1 / 3600)

    def bearing(p: str, q: str) -> float:
        d = truth[q] - truth[p]
        return math.atan2(d[0], d[1])

    pairs = [("A", "B"), ("A", "C"), ("A", "D"), ("B", "D"), ("B", "E"), ("C", "E"), ("C", "D"), ("D", "E"),
             ("A", "E")] + ([("F", "A"), ("F", "C"), ("F", "D")] if plane_point else [])
    triples = [("A", "B", "C"), ("A", "C", "D"), ("B", "D", "E"), ("C", "E", "A"), ("D", "A", "E"), ("E", "C", "B")]
    dist = "".join(f"{p} {q} {np.linalg.norm(truth[q] - truth[p]) + rng.normal(0, sd):.5f} {sd}\n" for p, q in pairs)
    beta = [(bearing(s, f) - bearing(s, b)) % (2 * math.pi) + rng.normal(0, sa) for s, b, f in triples]
    ang = "".join(f"{s} {b} {f} {dms(math.degrees(v), 4)} 1\"\n" for (s, b, f), v in zip(triples, beta))
    given = {p: (t if p in "AB" else (text(back(t[0]) - 3e-5), text(back(t[1]) - 3e-5)))
             for p, t in true_text.items() if p != "F"}
    coords = "".join(f"{p} {b} {lon}\n" for p, (b, lon) in given.items())
    plane = (f"[Coordinates]\nF {truth['F'][0] + 1.0:.4f} {truth['F'][1] - 2.0:.4f}\n" if plane_point else "")
    path = write(tmp_path, f"[Ellipsoid,{unit}]\ngrs80 {mer} 0.9996 500000 0\n[Coordinates,B{unit},L{unit}]\n"
                           f"{coords}{plane}[Datum]\nfix xA yA xB yB\n[Distances]\n{dist}[Angles,dms,s]\n{ang}", name)
    net, res, summary, report = report_of(path)
    given_rad = {p: (math.radians(back(b)), math.radians(back(lon))) for p, (b, lon) in given.items()}
    return path, net, res, summary, report, given_rad


def geographic_rows(text: str) -> dict[str, list[str]]:
    body = section(text, GEO_SECTION)
    return {line.split()[0]: line.split() for line in body.splitlines()
            if re.match(r"^\s+[A-F]\s+-?\d", line)}


def printed_angle(cell: str, unit: str) -> float:
    """Radians of a printed B or L."""
    from test_krumm_projection import parse_dms
    if unit == "dms":
        return math.radians(parse_dms(cell))
    return float(cell) * {"deg": math.pi / 180, "gon": math.pi / 200, "rad": 1.0}[unit]


def last_digit(cell: str, unit: str) -> float:
    """Radians of one unit of the last printed digit."""
    dec = len(cell.rstrip('"').split(".")[1])
    return 10.0 ** -dec * {"dms": math.pi / 648000, "deg": math.pi / 180, "gon": math.pi / 200}[unit]


@pytest.mark.parametrize("unit, origin, meridian", [
    ("dms", (48.13, 11.56), 9.0),          # UTM 32 N, 2.6° east of the central meridian
    ("deg", (48.13, 11.56), 9.0),
    ("gon", (48.13, 11.56), 11.56),        # A on the central meridian
    ("dms", (44.85, 291.15), 291.0),       # Leick's way: west longitudes written beyond 180°
    ("dms", (-33.9, 18.4), 15.0),          # southern hemisphere
])
def test_geographic_coordinates_round_trip_in_the_files_unit(tmp_path, unit, origin, meridian):
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    path, net, res, s, text, given = projected_network(tmp_path, origin=origin, meridian=meridian, unit=unit)
    # Right after the grid coordinates, before the orientations and the ellipses.
    i = text.index(f"\n{GEO_SECTION}\n")
    assert text.index("\nAdjusted coordinates\n") < i < text.index("\nMean errors and error ellipses\n")
    assert "Orientation unknowns" not in text[:i]
    rows = geographic_rows(text)
    assert set(rows) == set("ABCDE")
    assert f"B [{unit}]" in section(text, GEO_SECTION) and f"L [{unit}]" in section(text, GEO_SECTION)
    by_id = {p["point"]: p for p in s["points"]}
    ps = res.problem.parameter_sets["points"]
    for pid in "ABCDE":
        p, cells = by_id[pid], rows[pid]
        assert cells[1] == p["latitude_text"] and cells[2] == p["longitude_text"]
        b, lon = printed_angle(cells[1], unit), printed_angle(cells[2], unit)
        # One unit of the last digit is the grid's half millimetre at most, and not far below it.
        step = last_digit(cells[1], unit)
        assert 0.05e-3 < net.projection.a * step <= 0.5e-3, (cells[1], step)
        assert last_digit(cells[2], unit) == step
        # The printed L is written as the file writes it (291°…, not −68°…).
        assert abs(lon - given[pid][1]) < 1e-4
        x, y = res.values["points"][ps.ids.index(pid), :2]
        b0, l0 = (float(v) for v in net.projection.to_geographic(x, y))
        assert abs(b - b0) <= 0.5 * step + 1e-15 and abs(math.remainder(lon - l0, 2 * math.pi)) <= 0.5 * step + 1e-15
        assert p["latitude"] == pytest.approx(math.degrees(b0), abs=1e-13)
        assert -180 < p["longitude"] <= 180 and p["longitude"] == pytest.approx(math.degrees(l0), abs=1e-12)
    for pid in "AB":
        # Held fixed, so the grid position is the given B, L projected: back within 1e-9″.
        p = by_id[pid]
        assert abs(p["latitude"] - math.degrees(given[pid][0])) * 3600 < 1e-9
        assert abs(math.remainder(math.radians(p["longitude"]) - given[pid][1], 2 * math.pi)) < math.radians(1e-9 / 3600)
        # The printed B, L: the given ones to the printed digits.
        for cell, value in zip(rows[pid][1:3], given[pid]):
            assert abs(printed_angle(cell, unit) - value) <= 0.5 * last_digit(cell, unit) * (1 + 1e-9)
        assert abs(p["shift_north"]) < 1e-7 and abs(p["shift_east"]) < 1e-7
        assert rows[pid][3:7] == ["0.0000", "0.0000", "fixed", "fixed"]
    # The free points were given 0.00003° south and west of the truth: the adjustment moves them back,
    # and the shift on the ground is the grid shift turned by γ and divided by k.
    for pid in "CDE":
        p = by_id[pid]
        i = ps.ids.index(pid)
        dx, dy = res.values["points"][i, :2] - net.coordinates[net.ids.index(pid), :2]
        g, k = math.radians(p["convergence_deg"]), p["scale_factor"]
        north, east = (-math.sin(g) * dx + math.cos(g) * dy) / k, (math.cos(g) * dx + math.sin(g) * dy) / k
        assert p["shift_north"] == pytest.approx(north, abs=2e-5) and p["shift_east"] == pytest.approx(east, abs=2e-5)
        b = given[pid][0]
        assert p["shift_north"] == pytest.approx(3e-5 * math.pi / 180 * 6.37e6, rel=0.01)
        assert p["shift_east"] == pytest.approx(3e-5 * math.pi / 180 * 6.39e6 * math.cos(b), rel=0.01)
        assert float(rows[pid][3]) == pytest.approx(p["shift_north"], abs=5e-5)


# sign: +1 where the network lies east of the central meridian, −1 west of it.
@pytest.mark.parametrize("origin, meridian, sign", [((48.13, 11.56), 9.0, 1), ((-33.9, 18.4), 15.0, 1),
                                                    ((48.13, 11.56), 11.7, -1), ((-33.9, 18.4), 21.0, -1)])
def test_scale_factor_and_convergence_are_projs_and_the_closed_forms(tmp_path, origin, meridian, sign):
    pyproj = pytest.importorskip("pyproj", reason=NO_PYPROJ)
    path, net, res, s, text, given = projected_network(tmp_path, origin=origin, meridian=meridian)
    proj = net.projection
    f = pyproj.Proj(proj.definition).get_factors([p["longitude"] for p in s["points"]],
                                                 [p["latitude"] for p in s["points"]])
    a, e2 = proj.a, proj.e2
    ep2 = e2 / (1 - e2)
    rows = geographic_rows(text)
    for j, p in enumerate(s["points"]):
        k, g = p["scale_factor"], p["convergence_deg"]
        assert k == pytest.approx(f.meridional_scale[j], abs=1e-10) and k == pytest.approx(f.parallel_scale[j],
                                                                                             abs=1e-10)
        assert g == pytest.approx(f.meridian_convergence[j], abs=1e-12)
        # East of the central meridian grid north lies east of true north in the north, west in the south.
        assert math.copysign(1, g) == sign * math.copysign(1, origin[0])
        # Independently: finite differences of the projection itself. True north on the grid is
        # ∂(x, y)/∂B, of length k·M; true east ∂(x, y)/∂L, of length k·N·cos B.
        # h = 1e-5 rad (64 m): PROJ's nanometres would swamp a shorter step.
        b, lon, h = math.radians(p["latitude"]), math.radians(p["longitude"]), 1e-5
        xn = np.array([float(v) for v in proj.to_grid(b + h, lon)]) - [float(v) for v in proj.to_grid(b - h, lon)]
        xe = np.array([float(v) for v in proj.to_grid(b, lon + h)]) - [float(v) for v in proj.to_grid(b, lon - h)]
        w = math.sqrt(1 - e2 * math.sin(b) ** 2)
        assert np.linalg.norm(xn) / (2 * h) / (a * (1 - e2) / w ** 3) == pytest.approx(k, abs=1e-10)
        assert np.linalg.norm(xe) / (2 * h) / (a / w * math.cos(b)) == pytest.approx(k, abs=1e-10)
        assert -math.atan2(xn[0], xn[1]) == pytest.approx(math.radians(g), abs=1e-9)
        # And the closed forms of the transverse Mercator (Snyder 1987, eq. 8-11 for k; the series of γ).
        dl = math.remainder(lon - proj.central_meridian, 2 * math.pi)
        t2, c = math.tan(b) ** 2, ep2 * math.cos(b) ** 2
        A = dl * math.cos(b)
        k_series = proj.scale_factor * (1 + (1 + c) * A ** 2 / 2 + (5 - 4 * t2 + 42 * c + 13 * c ** 2 - 28 * ep2)
                                        * A ** 4 / 24 + (61 - 148 * t2 + 16 * t2 ** 2) * A ** 6 / 720)
        g_series = dl * math.sin(b) * (1 + A ** 2 / 3 * (1 + 3 * c + 2 * c ** 2) + A ** 4 / 15 * (2 - t2))
        assert k == pytest.approx(k_series, abs=1e-9) and math.radians(g) == pytest.approx(g_series, abs=1e-9)
        cells = rows[p["point"]]
        assert float(cells[7]) == pytest.approx(k, abs=5e-8) and float(cells[8]) == pytest.approx(g, abs=5e-7)
        assert len(cells[7].split(".")[1]) == 7


def test_on_the_central_meridian_gamma_is_zero_and_k_is_k0(tmp_path):
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    # A (fixed) lies on the central meridian 11.56°.
    path, net, res, s, text, given = projected_network(tmp_path, meridian=11.56)
    a = next(p for p in s["points"] if p["point"] == "A")
    assert a["convergence_deg"] == pytest.approx(0.0, abs=1e-12)
    # PROJ's factors are numerical derivatives, good to ~5e-11.
    assert a["scale_factor"] == pytest.approx(0.9996, abs=1e-10)
    assert geographic_rows(text)["A"][7:] == ["0.9996000", "0.000000"]
    # Off it, both grow: k with the square of the distance, γ with its sign.
    e = next(p for p in s["points"] if p["point"] == "E")
    assert e["scale_factor"] > 0.9996 and e["convergence_deg"] > 0


def test_sigma_north_east_rotate_the_grid_covariance_and_divide_by_k(tmp_path):
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    path, net, res, s, text, given = projected_network(tmp_path)
    cov = res.block_covariances("points")
    ps = res.problem.parameter_sets["points"]
    rows = geographic_rows(text)
    turned = []
    for p in s["points"]:
        i = ps.ids.index(p["point"])
        C, k = cov[i][:2, :2], p["scale_factor"]
        # Rotation invariance: the trace is the same on any axes.
        assert p["sigma_north"] ** 2 + p["sigma_east"] ** 2 == pytest.approx(
            (p["sx"] ** 2 + p["sy"] ** 2) / k ** 2, rel=1e-12, abs=1e-30)
        if p["point"] in "AB":
            assert p["sigma_north"] == p["sigma_east"] == 0.0
            continue
        # The direction of true north on the grid from the projection itself (∂(x, y)/∂B):
        # the variance along it, divided by k², is σN²; true east is 90° clockwise from it.
        b, lon, h = math.radians(p["latitude"]), math.radians(p["longitude"]), 1e-5
        n = (np.array([float(v) for v in net.projection.to_grid(b + h, lon)])
             - [float(v) for v in net.projection.to_grid(b - h, lon)])
        n /= np.linalg.norm(n)
        e = np.array([n[1], -n[0]])
        assert p["sigma_north"] == pytest.approx(math.sqrt(n @ C @ n) / k, rel=1e-7)
        assert p["sigma_east"] == pytest.approx(math.sqrt(e @ C @ e) / k, rel=1e-7)
        assert p["correlation_north_east"] == pytest.approx((n @ C @ e) / math.sqrt((n @ C @ n) * (e @ C @ e)),
                                                            abs=1e-6)
        turned.append(max(abs(p["sigma_north"] - p["sy"]), abs(p["sigma_east"] - p["sx"])))
        cells = rows[p["point"]]
        assert float(cells[5]) == pytest.approx(1e3 * p["sigma_north"], abs=0.005)
        assert float(cells[6]) == pytest.approx(1e3 * p["sigma_east"], abs=0.005)
    # 1.9° of convergence turns σN, σE away from σy, σx by more than the printed digits somewhere.
    assert max(turned) > 2e-5


def test_true_bearings_do_not_depend_on_the_grid(tmp_path):
    """The same ground network on two grids (central meridians 9° and 11.6°,
    γ ≈ 1.9° and ≈ 0°): the grid bearings of the ellipses differ by the
    change in γ, their true bearings and σN, σE agree."""
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    *_, s9, t9, _ = projected_network(tmp_path, meridian=9.0, name="a.dat")
    *_, s11, t11, _ = projected_network(tmp_path, meridian=11.6, name="b.dat")
    for p, q in zip(s9["points"], s11["points"]):
        assert p["point"] == q["point"]
        if p["point"] in "AB":
            assert p["ellipse_bearing_true_deg"] is None or p["ellipse_a"] == 0
            continue
        turn = math.remainder(p["ellipse_bearing_deg"] - q["ellipse_bearing_deg"], 180.0)
        assert turn == pytest.approx(q["convergence_deg"] - p["convergence_deg"], abs=0.02) and abs(turn) > 1.5
        assert math.remainder(p["ellipse_bearing_true_deg"] - q["ellipse_bearing_true_deg"], 180.0) \
            == pytest.approx(0.0, abs=0.02)
        assert p["ellipse_bearing_true_deg"] == pytest.approx((p["ellipse_bearing_deg"] + p["convergence_deg"])
                                                              % 180.0, abs=1e-12)
        assert p["sigma_north"] == pytest.approx(q["sigma_north"], rel=2e-3)
        assert p["sigma_east"] == pytest.approx(q["sigma_east"], rel=2e-3)
    for r, r2 in zip(s9["relative_ellipses"], s11["relative_ellipses"]):
        assert math.remainder(r["bearing_true_deg"] - r2["bearing_true_deg"], 180.0) == pytest.approx(0.0, abs=0.02)
    # The text says the bearings are grid bearings.
    assert "grid bearing of the major axis, clockwise from grid north" in section(t9, "Mean errors and error ellipses")
    assert "bearings from grid north" in section(t9, "Relative error ellipses")
    assert "true bearing = grid bearing + γ" in section(t9, GEO_SECTION)


def test_geographic_json_keys_and_a_point_of_the_plane_grid(tmp_path):
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    path, net, res, s, text, given = projected_network(tmp_path, plane_point=True)
    doc = json.loads(to_json(s))
    assert doc["projection"] == net.projection.definition and doc["projection"].startswith("+proj=tmerc")
    assert doc["geographic"]["units"] == {"latitude": "dms", "longitude": "dms"}
    assert f"grid: transverse Mercator {net.projection.definition}" in text
    keys = {"latitude", "longitude", "sigma_north", "sigma_east", "scale_factor", "convergence_deg",
            "shift_north", "shift_east", "ellipse_bearing_true_deg"}
    for p in doc["points"]:
        assert keys <= set(p), p["point"]
        assert all(p[k] is not None for k in keys - {"shift_north", "shift_east", "ellipse_bearing_true_deg"})
    # F stands in a plane [Coordinates] on the same grid: B, L and σ, but no given B, L to shift from.
    f = next(p for p in doc["points"] if p["point"] == "F")
    assert f["shift_north"] is None and f["shift_east"] is None
    row = geographic_rows(text)["F"]
    assert row[3:5] == ["-", "-"] and "no given B, L" in section(text, GEO_SECTION)
    x, y = res.values["points"][res.problem.parameter_sets["points"].ids.index("F"), :2]
    b, lon = (math.degrees(float(v)) for v in net.projection.to_geographic(x, y))
    assert f["latitude"] == pytest.approx(b, abs=1e-12) and f["longitude"] == pytest.approx(lon, abs=1e-12)
    assert all("bearing_true_deg" in r for r in doc["relative_ellipses"])


def test_plane_networks_have_no_geographic_section(tmp_path):
    net, res, s, text = report_of(EXAMPLE)
    assert net.projection is None
    assert GEO_SECTION not in text and "grid:" not in text and "grid bearing" not in text
    assert "bearing of the major axis from north" in text
    assert s["projection"] is None and s["geographic"] is None
    assert not any("latitude" in p or "sigma_north" in p for p in s["points"])
    assert not any("bearing_true_deg" in r for r in s["relative_ellipses"])


def test_a_point_proj_cannot_take_back_is_named_not_fatal(tmp_path):
    pytest.importorskip("pyproj", reason=NO_PYPROJ)
    path, net, res, s, text, given = projected_network(tmp_path)
    i = res.problem.parameter_sets["points"].ids.index("E")
    res.values["points"][i, 0] = 1e9          # far beyond the projection's domain
    s2 = network_summary(net, res)
    t2 = network_text_report(s2)
    e = next(p for p in s2["points"] if p["point"] == "E")
    assert e["latitude"] is None and e["sigma_north"] is None and e["scale_factor"] is None
    assert set(geographic_rows(t2)) == set("ABCD")
    assert "where PROJ cannot invert it: E" in section(t2, GEO_SECTION)
    # The others keep their values.
    c, c2 = (next(p for p in x["points"] if p["point"] == "C") for x in (s, s2))
    assert c2["latitude"] == c["latitude"] and c2["sigma_east"] == c["sigma_east"]


def test_geocentric_baseline_networks_are_not_labelled_east_north(tmp_path):
    """GNSS baselines in Earth-centred X, Y, Z: the report must not call them
    east/north nor the ellipse directions bearings; a local network keeps its label."""
    from sapgo.io.krumm import krumm_problem, read_krumm
    from sapgo.io.network_report import coordinate_frame, network_summary, network_text_report
    from sapgo.lsq import solve
    base = np.array([4_000_000.0, 1_000_000.0, 4_800_000.0])
    offs = {"A": (0, 0, 0), "B": (3000, 1000, -2000), "C": (-1500, 4000, 500), "D": (2500, -3000, 1500)}
    pts = {k: base + np.array(v, float) for k, v in offs.items()}
    r = np.random.default_rng(4)
    lines = []
    for a, b in [("A", "B"), ("A", "C"), ("B", "C"), ("B", "D"), ("C", "D"), ("A", "D")]:
        d = pts[b] - pts[a] + r.normal(0, 0.003, 3)
        lines.append(f"{a} {b} {d[0]:.4f} {d[1]:.4f} {d[2]:.4f} 0.003 0.003 0.003")
    coords = "\n".join(f"{k} {v[0]:.4f} {v[1]:.4f} {v[2]:.4f}" for k, v in pts.items())
    f = tmp_path / "gnss.dat"
    f.write_text(f"[Coordinates]\n{coords}\n[Datum]\nfix A\n[3DBaseline]\n" + "\n".join(lines) + "\n")
    net = read_krumm(f)
    assert coordinate_frame(net) == "geocentric"
    summary = network_summary(net, solve(krumm_problem(net)))
    text = network_text_report(summary)
    assert summary["frame"] == "geocentric" and "geocentric X, Y, Z" in text and "x east, y north" not in text
    local = tmp_path / "local.dat"
    local.write_text(f.read_text().replace("[Coordinates]\n", "[Coordinates]\n").replace(
        coords, "\n".join(f"{k} {v[0] - base[0]:.4f} {v[1] - base[1]:.4f} {v[2] - base[2]:.4f}"
                           for k, v in pts.items())))
    assert coordinate_frame(read_krumm(local)) == "local"
