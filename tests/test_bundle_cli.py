"""``sapgo adjust`` end to end: the example block, its files and JSON, and every
class of bad input as a one-line error (file, line, field), exit status 2 and
no file written."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.io.bundle_project import load_bundle_project, run_bundle_project

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "block"
PROJECT = "project.toml"

JSON_KEYS = {"sapgo_version", "command", "project", "title", "units", "scale", "status", "message", "converged", "verdict",
             "sigma0_predefined", "sigma0_computed", "sigma0_test", "redundancy", "n_observations", "n_unknowns",
             "condition", "counts", "validity", "iterations", "image_residuals_rms", "cameras", "photos", "points",
             "check_points", "surface_observations", "outliers", "warnings"}


def _truth() -> dict[str, np.ndarray]:
    rows = csv.DictReader(line for line in (EXAMPLE / "truth.csv").open() if not line.startswith("#"))
    return {r["point"]: np.array([float(r[c]) for c in "XYZ"]) for r in rows}


def test_example_end_to_end(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["adjust", str(EXAMPLE / PROJECT), "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "report.txt").read_text(encoding="utf-8")
    assert sorted(p.name for p in out.iterdir()) == [
        "cameras.csv", "check_points.csv", "image_residuals.csv", "iterations.csv", "outliers.csv", "photos.csv",
        "points.csv", "report.txt", "surface_residuals.csv"]
    lines = printed.splitlines()
    assert lines[5].startswith("VERDICT: σ reliable: converged (all corrections below 0.001·σ")
    order = [next(i for i, l in enumerate(lines) if l.startswith(h)) for h in
             ("VERDICT", "ITERATIONS", "EXTERIOR ORIENTATION", "GROUND POINTS", "CHECK POINTS")]
    assert order == sorted(order)

    doc = json.loads(js.read_text())
    assert set(doc) == JSON_KEYS
    # Data snooping on every observation (τ: σ0 estimated): none flagged in the example.
    assert lines[11].startswith("OUTLIERS: τ test") and doc["outliers"]["flagged"] == 0
    assert doc["outliers"]["testable"] + 96 == doc["n_observations"]
    rows = list(csv.DictReader((out / "outliers.csv").open()))
    assert len(rows) == doc["n_observations"] and rows[0]["flagged"] == ""
    assert doc["command"] == "adjust" and doc["converged"] is True and doc["validity"]["reliable"] is True
    assert doc["units"] == {"image": "mm", "image_sigma": "um", "ground": "m", "angles": "deg",
                            "angle_sigma": "arcsec"}
    assert doc["counts"] == {"photos": 8, "photos_fixed": 1, "cameras": 1, "control_points": 4,
                             "control_points_fixed": 0, "horizontal_control": 0, "vertical_control": 0,
                             "pass_points": 68, "check_points": 2,
                             "image_observations": 175, "station_positions": 7, "attitudes": 4, "ranges": 2,
                             "surface_observations": 0}
    api = run_bundle_project(EXAMPLE / PROJECT)
    assert doc["sigma0_computed"] == pytest.approx(api.sigma0 * 1e6, rel=1e-12)
    p2 = doc["photos"][1]
    assert p2["photo"] == "2" and p2["fixed"] == []
    assert p2["sphi"] == pytest.approx(np.degrees(api.orientation_std[1, 4]) * 3600, rel=1e-12)
    assert p2["Z_c"] == pytest.approx(api.orientation[1, 2], rel=1e-12)
    assert doc["photos"][0]["fixed"] == ["X_c", "Y_c", "Z_c", "omega", "phi", "kappa"]
    pt = doc["points"][0]
    assert set(pt["ellipsoid"]) == {"semi_axes", "axes", "azimuth", "elevation"}
    assert pt["ellipsoid"]["semi_axes"][0] == pytest.approx(np.sqrt(np.linalg.eigvalsh(pt["covariance"])[-1]))
    # The adjustment recovers the truth within its σ; the check points within theirs.
    truth = _truth()
    z = np.array([[(p[c] - truth[p["point"]]["XYZ".index(c)]) / p["s" + c] for c in "XYZ"] for p in doc["points"]])
    assert np.mean(np.abs(z) <= 3) > 0.98
    assert [c["point"] for c in doc["check_points"]] == api.check_ids and len(api.check_ids) == 2
    for c in doc["check_points"]:
        assert c["dX"] == pytest.approx(c["X"] - truth[c["point"]][0], abs=1e-9)
        assert max(abs(c["zX"]), abs(c["zY"]), abs(c["zZ"])) < 4
    it = doc["iterations"][1]
    assert set(it["corrections"]) == {"stations", "points", "cameras"} and "1" not in it["corrections"]["stations"]
    rows = list(csv.DictReader((out / "points.csv").open()))
    assert len(rows) == 72 and float(rows[0]["sZ"]) == pytest.approx(api.points_std[0, 2], rel=1e-9)


def test_a_priori_quiet_and_corrections(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["adjust", str(EXAMPLE / PROJECT), "--a-priori", "--quiet", "--json", str(js)]) == 0
    assert capsys.readouterr().out == ""
    doc = json.loads(js.read_text())
    assert doc["scale"] == "a priori"
    assert doc["photos"][3]["sX_c"] == pytest.approx(doc["photos"][3]["sX_c_apriori"])
    assert main(["adjust", str(EXAMPLE / PROJECT), "--corrections"]) == 0
    text = capsys.readouterr().out
    assert "        photo 2        X_c " in text and "        point 1  " in text and "arc-seconds" in text


# ---------------------------------------------------------------------------
# bad input

def _split(text: str) -> tuple[list[str], list[list[str]]]:
    comments = [l for l in text.splitlines() if l.startswith("#")]
    rows = [l.split(",") for l in text.splitlines() if l and not l.startswith("#")]
    return comments, rows


def _join(comments: list[str], rows: list[list[str]]) -> str:
    return "\n".join(comments + [",".join(r) for r in rows]) + "\n"


def cell(row: int, column: str, value: str) -> Callable[[str], str]:
    """Edit: data row ``row`` (0-based), ``column``."""
    def edit(text: str) -> str:
        c, rows = _split(text)
        rows[1 + row][rows[0].index(column)] = value
        return _join(c, rows)
    return edit


def where(column: str, value: str, target: str, new: str) -> Callable[[str], str]:
    """Edit: in the first row whose ``column`` is ``value``, set ``target``."""
    def edit(text: str) -> str:
        c, rows = _split(text)
        r = next(r for r in rows[1:] if r[rows[0].index(column)] == value)
        r[rows[0].index(target)] = new
        return _join(c, rows)
    return edit


def add_columns(**values: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        c, rows = _split(text)
        rows[0] += list(values)
        for r in rows[1:]:
            r += list(values.values())
        return _join(c, rows)
    return edit


def rename(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        c, rows = _split(text)
        rows[0][rows[0].index(old)] = new
        return _join(c, rows)
    return edit


def append(row: str) -> Callable[[str], str]:
    return lambda text: text + row + "\n"


def dup_row(k: int) -> Callable[[str], str]:
    def edit(text: str) -> str:
        c, rows = _split(text)
        return _join(c, rows + [list(rows[1 + k])])
    return edit


def replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def chain(*edits):
    def edit(text: str) -> str:
        for e in edits:
            text = e(text)
        return text
    return edit


def _check_point() -> str:
    _, rows = _split((EXAMPLE / "points.csv").read_text())
    return next(r[0] for r in rows[1:] if r[1] == "check")


def _control_rows() -> list[int]:
    _, rows = _split((EXAMPLE / "points.csv").read_text())
    return [k for k, r in enumerate(rows[1:]) if r[1] == "control"]


def _lines(name: str) -> int:
    return len((EXAMPLE / name).read_text().splitlines())


CHECK = _check_point()
CTRL = _control_rows()
L0 = 3   # line of data row 0: a comment line, then the header


@dataclass
class Case:
    edits: dict[str, Callable[[str], str]] = field(default_factory=dict)
    file: str = PROJECT
    line: int | None = None
    field: str | None = None
    says: tuple[str, ...] = ()


def build(tmp_path: Path, case: Case) -> Path:
    proj = tmp_path / "proj"
    shutil.copytree(EXAMPLE, proj)
    for name, edit in case.edits.items():
        (proj / name).write_text(edit((proj / name).read_text(encoding="utf-8")), encoding="utf-8")
    return proj / PROJECT


I, PH, PT, ST, AT, RG = "image.csv", "photos.csv", "points.csv", "stations.csv", "attitudes.csv", "ranges.csv"

CASES = {
    # unknown ids
    "image-point-on-unknown-photo": Case({I: cell(0, "photo", "99")}, I, L0, "photo", ("unknown photo id '99'", PH)),
    "image-unknown-point": Case({I: cell(5, "point", "9999")}, I, L0 + 5, "point", ("unknown point id '9999'", PT)),
    "photo-unknown-camera": Case({PH: cell(2, "camera", "rc31")}, PH, L0 + 2, "camera", ("unknown camera id 'rc31'",)),
    "station-unknown-photo": Case({ST: cell(1, "photo", "42")}, ST, L0 + 1, "photo", ("unknown photo id '42'",)),
    "attitude-unknown-photo": Case({AT: cell(0, "photo", "x")}, AT, L0, "photo", ("unknown photo id 'x'",)),
    "range-unknown-point": Case({RG: cell(0, "point", "777")}, RG, L0, "point", ("unknown point id '777'",)),
    "range-unknown-photo": Case({RG: cell(1, "photo", "0")}, RG, L0 + 1, "photo", ("unknown photo id '0'",)),
    "range-to-check-point": Case({RG: cell(0, "point", CHECK)}, RG, L0, "point", ("check point",)),
    "fixed-unknown-photo": Case({PROJECT: replace('fixed = ["1"]', 'fixed = ["10"]')}, PROJECT, None, "photos.fixed",
                                ("'10'",)),
    # photos without observations, duplicates
    "photo-without-observations": Case({PH: append("9,rc30,0,0,1500,0,0,0")}, PH, _lines(PH) + 1, "photo",
                                       ("photo '9' has no image observations",)),
    "duplicate-photo": Case({PH: cell(3, "photo", "2")}, PH, L0 + 3, "photo", ("duplicate id '2'", "line 4")),
    "duplicate-point": Case({PT: cell(4, "point", "4")}, PT, L0 + 4, "point", ("duplicate id '4'",)),
    "duplicate-observation": Case({I: dup_row(0)}, I, _lines(I) + 1, "point", ("measured twice", "line 3")),
    "duplicate-attitude": Case({AT: dup_row(1)}, AT, _lines(AT) + 1, "photo", ("given twice",)),
    # numbers
    "nan-image": Case({I: cell(3, "x", "nan")}, I, L0 + 3, "x", ("finite",)),
    "nan-photo": Case({PH: cell(4, "omega", "NaN")}, PH, L0 + 4, "omega", ("finite",)),
    "inf-station": Case({ST: cell(2, "Z_c", "inf")}, ST, L0 + 2, "Z_c", ("finite",)),
    "text-range": Case({RG: cell(1, "range", "far")}, RG, L0 + 1, "range", ("'far' is not a number",)),
    "negative-range": Case({RG: cell(0, "range", "-5")}, RG, L0, "range", ("not > 0",)),
    "empty-control-coordinate": Case({PT: cell(CTRL[0], "Z", "")}, PT, L0 + CTRL[0], "Z", ("empty cell",)),
    "half-empty-pass-point": Case({PT: where("role", "pass", "X", "12.5")}, PT, None, "Y", ("empty cell",)),
    "horizontal-without-y": Case({PT: chain(cell(CTRL[0], "role", "horizontal"), cell(CTRL[0], "Y", ""),
                                            cell(CTRL[0], "Z", ""))}, PT, L0 + CTRL[0], "Y",
                                 ("empty cell", "horizontal control point needs its known X, Y")),
    "vertical-sigma-zero": Case({PT: chain(add_columns(sX="", sY="", sZ=""), cell(CTRL[1], "role", "vertical"),
                                           cell(CTRL[1], "sZ", "0"))}, PT, L0 + CTRL[1], "sZ", ("not > 0",)),
    "vertical-with-sx": Case({PT: chain(add_columns(sX="", sY="", sZ=""), cell(CTRL[1], "role", "vertical"),
                                        cell(CTRL[1], "sX", "0.1"))}, PT, L0 + CTRL[1], "sX",
                             ("knows only Z", "leave sX empty")),
    "invalid-role": Case({PT: cell(0, "role", "contrl")}, PT, L0, "role", ("'contrl'",)),
    "bad-fixed-cell": Case({PH: chain(add_columns(fixed=""), cell(2, "fixed", "omega;height"))}, PH, L0 + 2, "fixed",
                           ("'omega;height'",)),
    # covariances
    "image-correlation-one": Case({I: chain(add_columns(sx="5", sy="5", rxy="0"), cell(2, "rxy", "1.0"))}, I, L0 + 2,
                                  "rxy", ("not positive definite",)),
    "station-correlations": Case({ST: add_columns(rXY="0.9", rXZ="0.9", rYZ="-0.9")}, ST, L0, "rXY,rXZ,rYZ",
                                 ("not positive definite",)),
    "control-sigma-zero": Case({PT: chain(add_columns(sX="", sY="", sZ=""), cell(CTRL[1], "sZ", "0"))}, PT,
                               L0 + CTRL[1], "sZ", ("not > 0",)),
    "attitude-sigma-negative": Case({AT: chain(add_columns(somega="10"), cell(0, "somega", "-10"))}, AT, L0, "somega",
                                    ("not > 0",)),
    "toml-sigma-zero": Case({PROJECT: replace("sigma = [5.0, 5.0]", "sigma = [5.0, 0.0]")}, PROJECT, None,
                            "image_coordinates.sigma", ("> 0",)),
    # missing columns and files
    "missing-column-image": Case({I: rename("y", "yy")}, I, 2, "y", ("missing column 'y'",)),
    "missing-column-photos": Case({PH: rename("kappa", "k")}, PH, 2, "kappa", ("missing column 'kappa'",)),
    "missing-image-sigma": Case({PROJECT: replace("sigma = [5.0, 5.0]", "")}, I, 2, "sx", ("missing column 'sx'",)),
    "missing-range-sigma": Case({PROJECT: replace("sigma = 0.3", "")}, RG, 2, "s", ("missing column 's'",)),
    "missing-file": Case({PROJECT: replace('file = "stations.csv"', 'file = "tracking.csv"')}, "tracking.csv", None,
                         None, ("cannot read",)),
    # the manifest
    "toml-unknown-key": Case({PROJECT: replace("[units]", "titel = 'x'\n[units]")}, PROJECT, None, None, ("'titel'",)),
    "toml-unknown-unit": Case({PROJECT: replace('image = "mm"', 'image = "mmm"')}, PROJECT, None, "units.image",
                              ("'mmm'",)),
    "toml-camera-without-f": Case({PROJECT: replace("f = 153.0", "")}, PROJECT, None, "cameras.rc30.f", ("missing f",)),
    "toml-syntax": Case({PROJECT: replace("sigma0 = 5.0", "sigma0 = ")}, PROJECT, 13, None, ("not valid TOML",)),
    "toml-unknown-section-key": Case({PROJECT: replace("sigma = 0.3", "sigmas = 0.3")}, PROJECT, None, "ranges",
                                     ("'sigmas'",)),
    # a block without datum: no fixed photo, no control, no tracking, no ranges
    "no-datum": Case({PROJECT: chain(replace('fixed = ["1"]', ""), replace('[station_positions]\nfile = "stations.csv"\n'
                                                                           'sigma = [0.5, 0.5, 0.5] # [m]', ""),
                                     replace('[ranges]\nfile = "ranges.csv"\nsigma = 0.3             # [m]', "")),
                      PT: lambda t: t.replace(",control,", ",pass,")}, PROJECT, None, None,
                     ("the datum of the block is incomplete", "translation X", "scale", "free")),
}


def run_main(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_adjust_bad_input(tmp_path, capsys, case):
    project = build(tmp_path, case)
    out, js = tmp_path / "out", tmp_path / "result.json"
    rc, stdout, err = run_main(["adjust", str(project), "--out", str(out), "--json", str(js)], capsys)
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.startswith("sapgo: error: ") and err.endswith("\n") and err.count("\n") == 1, err
    assert case.file in err, err
    if case.line is not None:
        assert f"{case.file}:{case.line}" in err, err
    if case.field is not None:
        assert f"field '{case.field}'" in err, err
    for s in case.says:
        assert s in err, err
    assert stdout == ""
    assert not out.exists() and not js.exists()


def test_baseline_copy_is_accepted(tmp_path, capsys):
    project = build(tmp_path, Case())
    rc, _, err = run_main(["adjust", str(project), "--quiet", "--json", str(tmp_path / "r.json")], capsys)
    assert rc == 0, err
    p = load_bundle_project(project)
    assert [ph.id for ph in p.block.photos] == [str(i) for i in range(1, 9)]


def test_pass_point_coordinates_and_check_table(tmp_path, capsys):
    """Pass points may carry approximations; check points may come in a table of their own."""
    truth = _truth()
    def edit(text: str) -> str:
        c, rows = _split(text)
        keep = [rows[0]]
        for r in rows[1:]:
            if r[1] == "pass" and int(r[0]) % 3 == 0:
                r[2:5] = [f"{v + 2.0:.3f}" for v in truth[r[0]]]
            if r[1] != "check":
                keep.append(r)
        return _join(c, keep)
    case = Case({PT: edit, PROJECT: lambda t: t + '\n[check_points]\nfile = "check.csv"\n'})
    project = build(tmp_path, case)
    (project.parent / "check.csv").write_text("point,X,Y,Z,sX,sY,sZ\n" + "".join(
        f"{k},{truth[k][0]:.3f},{truth[k][1]:.3f},{truth[k][2]:.3f},0.01,0.01,0.02\n"
        for k in ("20", "41")))
    r = run_bundle_project(project)
    assert r.check_ids == ["20", "41"] and r.lsq.converged
    ref = run_bundle_project(EXAMPLE / PROJECT)
    assert np.all(np.abs(r.points - ref.points) < 0.05 * ref.points_std)
    assert np.all(r.check_std > ref.check_std)           # the known coordinates' σ is included
    # A check point listed twice is refused.
    (project.parent / "points.csv").write_text((project.parent / "points.csv").read_text() + "41,pass,,,\n")
    rc, _, err = run_main(["adjust", str(project)], capsys)
    assert rc == 2 and "check.csv:3" in err and "also in" in err


def _surface_table() -> str:
    """A distance, an azimuth, a horizontal angle, a height difference, a
    vertical and a zenith angle between pass points of the example, from their
    true coordinates."""
    t = _truth()
    a, b, c = t["13"], t["27"], t["45"]
    az = lambda p, q: np.degrees(np.arctan2(q[0] - p[0], q[1] - p[1])) % 360  # noqa: E731
    return ("kind,at,from,to,value,s\n"
            f"distance,,13,27,{np.hypot(*(b - a)[:2]):.4f},\n"
            f"azimuth,,13,45,{az(a, c):.6f},\n"
            f"horizontal_angle,13,27,45,{(az(a, c) - az(a, b)) % 360:.6f},3.0\n"
            f"height_difference,,27,45,{c[2] - b[2]:.4f},0.01\n"
            f"vertical_angle,,27,45,{np.degrees(np.arctan2(c[2] - b[2], np.hypot(*(c - b)[:2]))):.6f},5.0\n"
            f"zenith_angle,,45,13,{np.degrees(np.arctan2(np.hypot(*(a - c)[:2]), a[2] - c[2])):.6f},5.0\n")


SURFACE_TOML = '\n[surface]\nfile = "surface.csv"\nsigma = { distance = 0.02, azimuth = 5.0 }\n'


def test_surface_observations_from_a_project(tmp_path, capsys):
    project = build(tmp_path, Case({PROJECT: lambda t: t + SURFACE_TOML}))
    (project.parent / "surface.csv").write_text(_surface_table())
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["adjust", str(project), "--out", str(out), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "SURFACE OBSERVATIONS" in text and "surface observations 6" in text
    doc = json.loads(js.read_text())
    s = doc["surface_observations"]
    assert [o["kind"] for o in s] == ["distance", "azimuth", "horizontal_angle", "height_difference",
                                      "vertical_angle", "zenith_angle"]
    assert s[4]["unit"] == s[5]["unit"] == "deg" and s[5]["sigma"] == pytest.approx(5.0)
    assert s[2]["points"] == "13:27→45" and s[2]["unit"] == "deg" and s[2]["residual_unit"] == "arcsec"
    assert s[0]["sigma"] == pytest.approx(0.02) and s[1]["sigma"] == pytest.approx(5.0)
    assert all(abs(o["normalized"]) < 4 for o in s)
    assert doc["converged"] and len(list(csv.DictReader((out / "surface_residuals.csv").open()))) == 6


SURFACE_CASES = {
    "surface-unknown-kind": ("distance,,13,27", "distanse,,13,27", 2, "kind", ("'distanse'",)),
    "surface-unknown-point": (",13,27,", ",13,270,", 2, "to", ("unknown point id '270'",)),
    "surface-check-point": ("azimuth,,13,45", f"azimuth,,13,{CHECK}", 3, "to", ("check point",)),
    "surface-no-sigma": ("height_difference,,27,45,", "slope_distance,,27,45,", 5, "s", ("no σ",)),
    "surface-text-value": ("distance,,13,27,", "distance,,13,27,x", 2, "value", ("is not a number",)),
}


@pytest.mark.parametrize("old,new,line,fld,says", SURFACE_CASES.values(), ids=SURFACE_CASES.keys())
def test_surface_bad_input(tmp_path, capsys, old, new, line, fld, says):
    project = build(tmp_path, Case({PROJECT: lambda t: t + SURFACE_TOML}))
    text = _surface_table()
    if fld == "value":
        lines = text.splitlines()
        lines[1] = ",".join(lines[1].split(",")[:4] + ["x", ""])
        text = "\n".join(lines) + "\n"
    else:
        assert old in text
        text = text.replace(old, new, 1)
    if fld == "s":
        text = text.replace(",0.01\n", ",\n")
    (project.parent / "surface.csv").write_text(text)
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc, stdout, err = run_main(["adjust", str(project), "--out", str(out), "--json", str(js)], capsys)
    assert rc == 2 and err.count("\n") == 1, err
    assert f"surface.csv:{line}" in err and f"field '{fld}'" in err, err
    for s_ in says:
        assert s_ in err, err
    assert not out.exists() and not js.exists()


def test_misspelt_sigma_column_is_an_error(tmp_path, capsys):
    """A σ column the table does not know must not fall back to the defaults."""
    src = Path(__file__).resolve().parents[1] / "examples" / "block"
    for f in src.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path)
    st = tmp_path / "stations.csv"
    lines = st.read_text().splitlines()
    header = next(i for i, l in enumerate(lines) if not l.startswith("#"))
    lines[header] += ",sXc"
    for i in range(header + 1, len(lines)):
        lines[i] += ",0.001"
    st.write_text("\n".join(lines) + "\n")
    assert main(["adjust", str(tmp_path / "project.toml"), "--json", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"stations.csv:{header + 1}" in err and "'sXc'" in err
    assert not (tmp_path / "o.json").exists()


def test_horizontal_and_vertical_control(tmp_path, capsys):
    """Control rows turned horizontal (Z empty) and vertical (X, Y empty, own
    σZ): listed with their role, dX, dY, dZ only for the known components,
    counted, and σ taken component-wise from [points] sigma."""
    h, v = CTRL[0], CTRL[1]
    edits = chain(add_columns(sX="", sY="", sZ=""), cell(h, "role", "horizontal"), cell(h, "Z", ""),
                  cell(v, "role", "vertical"), cell(v, "X", ""), cell(v, "Y", ""), cell(v, "sZ", "0.2"))
    project = build(tmp_path, Case({PT: edits}))
    js = tmp_path / "r.json"
    rc, stdout, err = run_main(["adjust", str(project), "--json", str(js)], capsys)
    assert rc == 0, err
    p = load_bundle_project(project)
    ids = [q.id for q in p.block.points]
    _, rows = _split((EXAMPLE / PT).read_text())
    hid, vid = rows[1 + h][0], rows[1 + v][0]
    ph, pv = p.block.points[ids.index(hid)], p.block.points[ids.index(vid)]
    assert ph.role == "horizontal" and np.isnan(ph.xyz[2]) and np.allclose(ph.covariance, np.diag([0.05, 0.05]) ** 2)
    assert pv.role == "vertical" and np.all(np.isnan(pv.xyz[:2])) and np.allclose(pv.covariance, [[0.04]])
    doc = json.loads(js.read_text())
    c = doc["counts"]
    assert (c["control_points"], c["horizontal_control"], c["vertical_control"]) == (len(CTRL) - 2, 1, 1)
    pts = {q["point"]: q for q in doc["points"]}
    assert pts[hid]["role"] == "horizontal" and pts[vid]["role"] == "vertical"
    assert pts[hid]["dZ"] is None and pts[hid]["dX"] is not None and pts[hid]["dY"] is not None
    assert pts[vid]["dX"] is None and pts[vid]["dY"] is None and pts[vid]["dZ"] is not None
    # The free components are adjusted: the truth within a few σ.
    truth = _truth()
    for pid, j in ((hid, 2), (vid, 0), (vid, 1)):
        q = pts[pid]
        assert abs(q["XYZ"[j]] - truth[pid][j]) < 4 * q["s" + "XYZ"[j]]
    assert "horizontal control 1, vertical control 1" in stdout
    assert any(line.split()[:2] == [hid, "horizontal"] for line in stdout.splitlines())


def _cross_table(rows: list[tuple[str, str, float]]) -> str:
    """photo_a, photo_b and a cross block ρ·σ² on the diagonal (σ 0.5 m)."""
    head = "photo_a,photo_b," + ",".join(f"c{a}{b}" for a in "XYZ" for b in "XYZ") + "\n"
    out = head
    for a, b, rho in rows:
        c = np.eye(3) * rho * 0.25
        out += f"{a},{b}," + ",".join(f"{v:g}" for v in c.ravel()) + "\n"
    return out


CROSS_TOML = lambda t: t.replace('[station_positions]\nfile = "stations.csv"\n',  # noqa: E731
                                 '[station_positions]\nfile = "stations.csv"\ncross_covariance = "cross.csv"\n')


def test_station_cross_covariance_from_a_project(tmp_path, capsys):
    """Tracking correlated along the orbit: the joint covariance from the
    station table's σ and a table of cross blocks equals the API's joint
    StationPriors, and changes the result."""
    from sapgo.bundle import adjust
    from sapgo.io.bundle_project import load_bundle_project
    project = build(tmp_path, Case({PROJECT: CROSS_TOML}))
    pairs = [("2", "3", 0.8), ("3", "4", 0.8), ("2", "4", 0.6)]
    (project.parent / "cross.csv").write_text(_cross_table(pairs))
    pr = load_bundle_project(project)
    C = pr.block.stations.covariance
    ids = list(pr.block.stations.photo)
    assert C.shape == (3 * len(ids), 3 * len(ids))
    a, b = ids.index("2"), ids.index("4")
    np.testing.assert_allclose(C[3 * a:3 * a + 3, 3 * b:3 * b + 3], np.eye(3) * 0.6 * 0.25)
    np.testing.assert_allclose(C[3 * a:3 * a + 3, 3 * a:3 * a + 3], np.eye(3) * 0.25)
    correlated = adjust(pr.block)
    plain = adjust(load_bundle_project(build(tmp_path / "plain", Case())).block)
    assert correlated.lsq.converged and not np.allclose(correlated.orientation_std, plain.orientation_std)
    assert main(["adjust", str(project), "--quiet"]) == 0


@pytest.mark.parametrize("rows, line, fld, says", [
    ([("2", "99", 0.5)], 2, "photo_b", "photo '99' has no station position"),
    ([("3", "3", 0.5)], 2, "photo_b", "own covariance comes from the station table"),
    ([("2", "3", 0.5), ("3", "2", 0.5)], 3, "photo_b", "given twice (first on line 2)"),
    ([("2", "3", 1.5)], None, None, "not positive definite"),
])
def test_station_cross_covariance_bad_input(tmp_path, capsys, rows, line, fld, says):
    project = build(tmp_path, Case({PROJECT: CROSS_TOML}))
    (project.parent / "cross.csv").write_text(_cross_table(rows))
    out = tmp_path / "out"
    assert main(["adjust", str(project), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cross.csv" in err and says in err, err
    if line is not None:
        assert f"cross.csv:{line}" in err and f"field '{fld}'" in err, err
    assert not out.exists()


def test_a_blunder_is_flagged_and_named(tmp_path, capsys):
    """60 µm added to one image x coordinate (σ 5 µm): the τ test flags it as
    the worst observation, and the report and outliers.csv name it."""
    def blunder(text: str) -> str:
        lines = text.splitlines()
        head = next(i for i, l in enumerate(lines) if l.startswith("photo"))
        cols = lines[head].split(",")
        row = lines[head + 10].split(",")
        row[cols.index("x")] = f"{float(row[cols.index('x')]) + 0.060:.6f}"
        lines[head + 10] = ",".join(row)
        return "\n".join(lines) + "\n"
    project = build(tmp_path, Case({I: blunder}))
    lines = (project.parent / I).read_text().splitlines()
    head = next(i for i, l in enumerate(lines) if l.startswith("photo"))
    photo, point = lines[head + 10].split(",")[:2]
    out = tmp_path / "out"
    assert main(["adjust", str(project), "--out", str(out), "--quiet"]) == 0
    report = (out / "report.txt").read_text()
    assert f"at image coordinates {photo}/{point}.x" in report and "none of" not in report.split("\n")[7]
    first = next(csv.DictReader((out / "outliers.csv").open()))
    assert (first["id"], first["component"], first["flagged"]) == (f"{photo}/{point}", "x", "yes")
