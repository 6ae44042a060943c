"""Hostile input: the reproducers of a fuzzing run, each rebuilt as a test.

The oracle for every case: exit 0 with finite, consistent results, or exit 2
with one line on stderr naming the file (and line and field where there is
one). Never a traceback, a hang, or a silent wrong answer.
"""

from __future__ import annotations

import csv
import importlib.abc
import json
import os
import shutil
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main

ROOT = Path(__file__).resolve().parents[1]
APOLLO = ROOT / "examples" / "apollo15"
NETWORK = ROOT / "examples" / "network" / "quadrilateral.dat"
CALIBRATION = ROOT / "examples" / "calibration"
BLOCK = ROOT / "examples" / "block"


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_line_error(rc: int, err: str, *names: str) -> None:
    assert rc == 2, err
    assert err.startswith("sapgo: error: ") and err.count("\n") == 1, err
    for n in names:
        assert n in err, err


def copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def shift_table(path: Path, columns: tuple[str, ...], offset: float) -> None:
    rows = list(csv.DictReader(path.open()))
    for r in rows:
        for c in columns:
            r[c] = repr(float(r[c]) + offset)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def set_cell(path: Path, row: "Callable[[str], bool]", column: int, value: str) -> int:
    """Set cell ``column`` of the first line for which ``row`` holds; returns
    that line's index (its line number less one)."""
    lines = path.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if row(ln))
    cells = lines[k].split(",")
    cells[column] = value
    lines[k] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return k


# ---------------------------------------------------------------------------
# options

COMMANDS = {
    "threed": [APOLLO / "model_18-23.toml"],
    "adjust": [BLOCK / "project.toml"],
    "network": [NETWORK],
    "calibrate": [CALIBRATION / "project.toml"],
    "slope": [APOLLO / "model_22-27.toml", "--chain", "101", "102"],
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("option", [["--max-iterations", "-1"], ["--max-iterations", "0"],
                                    ["--max-iterations", "10" * 30], ["--tolerance", "nan"],
                                    ["--tolerance", "-1"], ["--stop", "never"]])
def test_bad_stopping_option_is_one_line(command, option, capsys, tmp_path):
    rc, out, err = run([command, *COMMANDS[command], *option, "--out", tmp_path / "o"], capsys)
    one_line_error(rc, err, option[0])
    assert out == "" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv", [
    ["threed-simulate", ROOT / "examples/threed-simulation/wong1975_case1.toml", "--seed", "-1"],
    ["threed-simulate", ROOT / "examples/threed-simulation/wong1975_case1.toml", "--cases", str(10**9)],
    ["threed-simulate", ROOT / "examples/threed-simulation/wong1975_case1.toml", "--scale", "inf"],
    ["threed-simulate", ROOT / "examples/threed-simulation/wong1975_case1.toml", "--rotation", "nan", "0", "0"],
    ["simulate", "apollo15", "--seed", "-1"],
    ["simulate", "apollo15", "--workers", "0"],
    ["simulate", "apollo15", "--sigma-v", "0"],
    ["calibrate", "--simulate", "--seed", "-1"],
    ["calibrate", "--simulate", "--reseau-sigma", "1e300"],
    ["calibrate", "--simulate", "--angle-sigma", "nan"],
])
def test_bad_option_value_is_one_line(argv, capsys):
    rc, out, err = run(argv, capsys)
    one_line_error(rc, err, "argument --")


def test_usage_error_is_one_line(capsys):
    rc, _, err = run(["adjust"], capsys)
    one_line_error(rc, err, "sapgo adjust", "--help")
    rc, _, err = run(["no-such-command"], capsys)
    one_line_error(rc, err, "invalid choice")


# ---------------------------------------------------------------------------
# manifests and tables

def test_integer_beyond_the_conversion_limit(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text().replace("sigma0 = 0.010", "sigma0 = " + "7" * 5000))
    rc, _, err = run(["threed", toml], capsys)
    one_line_error(rc, err, "model_18-23.toml")
    assert len(err) < 400


def test_huge_integer_value_is_named_briefly(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text().replace("sigma0 = 0.010", "sigma0 = " + "9" * 400))
    rc, _, err = run(["threed", toml], capsys)
    one_line_error(rc, err, "model_18-23.toml", "adjustment.sigma0", "digits")


@pytest.mark.parametrize("value", ["1e308", "1e-300", "1e200"])
def test_sigma_of_absurd_size(tmp_path, capsys, value):
    """σ whose square overflows or underflows, or a σ0 of 1e308: refused or a
    numerical failure, never a report of inf σ."""
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text().replace("sigma = [15.0, 10.0, 25.0]", f"sigma = [{value}, 10.0, 25.0]"))
    rc, _, err = run(["threed", toml, "--quiet"], capsys)
    one_line_error(rc, err, "model_18-23.toml")


def test_sigma0_of_1e308(tmp_path, capsys):
    """σ0 a priori 1e308 printed "computed inf", σ inf and "σ reliable"."""
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text().replace("sigma0 = 0.010", "sigma0 = 1e308"))
    rc, out, err = run(["threed", toml, "--json", tmp_path / "r.json"], capsys)
    one_line_error(rc, err, "model_18-23.toml", "adjustment.sigma0", "too small or too large")


def test_pass_point_at_1e308(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    model = proj / "model_18-23.csv"
    lines = model.read_text().splitlines()
    lines[-1] = ",".join(lines[-1].split(",")[:2] + ["1e308", "0", "0"])
    model.write_text("\n".join(lines) + "\n")
    rc, _, err = run(["threed", proj / "model_18-23.toml", "--json", tmp_path / "r.json"], capsys)
    one_line_error(rc, err, "model_18-23.csv:", "field 'x'", "outside")
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("extra, cells, says", [
    # sx, sy, sz in a ground table (whose columns are sX, sY, sZ) were ignored.
    (",sx,sy,sz", ",1,1,1", ("field 'sx'", "did you mean 'sX'")),
    # Z twice: the last one won.
    (",Z", ",1", ("duplicate column 'Z'",)),
])
def test_ground_table_columns(tmp_path, capsys, extra, cells, says):
    proj = copy(APOLLO, tmp_path)
    g = proj / "ground_control.csv"
    lines = g.read_text().splitlines()
    g.write_text("\n".join([lines[0] + extra] + [ln + cells for ln in lines[1:]]) + "\n")
    rc, _, err = run(["threed", proj / "model_18-23.toml"], capsys)
    one_line_error(rc, err, "ground_control.csv:1", *says)


def test_quoted_cell_with_a_newline_is_shown_on_one_line(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    g = proj / "ground_control.csv"
    lines = g.read_text().splitlines()
    lines[2] = '"9\nbis",' + ",".join(lines[2].split(",")[1:-1]) + ',"23\n2.0"'
    g.write_text("\n".join(lines) + "\n")
    rc, _, err = run(["threed", proj / "model_18-23.toml"], capsys)
    one_line_error(rc, err, "ground_control.csv")
    assert "\\n" in err


@pytest.mark.parametrize("kind", ["fifo", "directory", "device"])
def test_table_that_is_not_a_regular_file(tmp_path, capsys, kind):
    """A FIFO (reading it would wait for a writer), a directory or
    /dev/zero (endless) named as a table: refused at once."""
    proj = copy(APOLLO, tmp_path)
    g = proj / "ground_control.csv"
    g.unlink()
    if kind == "fifo":
        os.mkfifo(g)
    elif kind == "directory":
        g.mkdir()
    else:
        g.symlink_to("/dev/zero")
    result = {}
    t = threading.Thread(target=lambda: result.update(rc=main(["threed", str(proj / "model_18-23.toml")])))
    t.start()
    t.join(20)
    assert not t.is_alive(), "hangs"
    err = capsys.readouterr().err
    one_line_error(result["rc"], err, "ground_control.csv")


def test_network_with_every_point_fixed(tmp_path, capsys):
    net = tmp_path / "fixed.dat"
    net.write_text(NETWORK.read_text().replace("fix xA yA xB yB", "fix xA yA xB yB xC yC xD yD xE yE"))
    rc, _, err = run(["network", net], capsys)
    one_line_error(rc, err, "fixed.dat", "nothing to adjust")


def test_unit_given_as_a_list(tmp_path, capsys):
    proj = copy(CALIBRATION, tmp_path)
    toml = proj / "project.toml"
    toml.write_text(toml.read_text().replace('angles = "dms"', "angles = []"))
    rc, _, err = run(["calibrate", toml], capsys)
    one_line_error(rc, err, "project.toml", "units.angles")


def test_solver_error_names_the_project(tmp_path, capsys):
    """An error raised inside the adjustment (here: every parameter of the
    transformation fixed and the ground fixed — nothing to adjust) names
    the project file."""
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    text = toml.read_text().replace('sigma = [15.0, 10.0, 25.0]       # m', 'fixed = true')
    text += ("\n[parameters]\n" + "".join(f"{p} = {{ mode = \"fixed\", value = {v} }}\n" for p, v in
             [("X_T", 8754.0), ("Y_T", 6463.0), ("Z_T", 410.0), ("omega", 0.0), ("phi", 0.0), ("kappa", 0.9),
              ("scale", 0.00667)]))
    toml.write_text(text)
    rc, _, err = run(["threed", toml], capsys)
    one_line_error(rc, err, str(toml))


# ---------------------------------------------------------------------------
# offsets: far origins change no σ

def _threed_json(project: Path, tmp_path: Path, name: str) -> dict:
    js = tmp_path / f"{name}.json"
    assert main(["threed", str(project), "--json", str(js), "--quiet"]) == 0
    return json.loads(js.read_text())


@pytest.mark.parametrize("offset", [1e6, 1e9])
def test_model_coordinates_far_from_their_origin(tmp_path, offset):
    """Model coordinates offset by 10⁹ mm tripled σ0 and gave nan σ with
    "σ reliable": the adjustment now runs on centred model coordinates."""
    ref = _threed_json(APOLLO / "model_18-23.toml", tmp_path, "ref")
    proj = copy(APOLLO, tmp_path)
    shift_table(proj / "model_18-23.csv", ("x", "y", "z"), offset)
    s = _threed_json(proj / "model_18-23.toml", tmp_path, "shifted")
    assert s["sigma0_computed"] == pytest.approx(ref["sigma0_computed"], rel=1e-6)
    assert s["verdict"]["level"] == ref["verdict"]["level"]
    for a, b in zip(ref["transformed_points"], s["transformed_points"]):
        for k in ("X", "Y", "Z"):
            assert b[k] == pytest.approx(a[k], abs=1e-3)
        for k in ("sX", "sY", "sZ"):
            assert b[k] == pytest.approx(a[k], rel=1e-5)
    # The translation refers to the user's origin, far away: λ⁻¹ Mᵀ c.
    tx = s["parameters"]["X_T"]
    assert abs(tx["value"]) > offset * 1e-3 * 10


@pytest.mark.parametrize("offset", [1e4, 1e6])
def test_slope_far_from_the_origin(tmp_path, capsys, offset):
    """`slope` failed at a model offset of 10 000 ("covariance is not symmetric")."""
    args = ["--chain", "101", "102", "103", "--json"]
    assert main(["slope", str(APOLLO / "model_22-27.toml"), *args, str(tmp_path / "ref.json"), "--quiet"]) == 0
    proj = copy(APOLLO, tmp_path)
    shift_table(proj / "model_22-27.csv", ("x", "y", "z"), offset)
    rc = main(["slope", str(proj / "model_22-27.toml"), *args, str(tmp_path / "s.json"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    ref, s = (json.loads((tmp_path / f).read_text()) for f in ("ref.json", "s.json"))
    for a, b in zip(ref["slopes"], s["slopes"]):
        assert b["sigma_rigorous"] == pytest.approx(a["sigma_rigorous"], rel=1e-5)
        assert b["sigma_eq58"] == pytest.approx(a["sigma_eq58"], rel=1e-5)


# ---------------------------------------------------------------------------
# interruptions

class _Interrupting(importlib.abc.MetaPathFinder):
    def __init__(self, name):
        self.name = name

    def find_spec(self, fullname, path, target=None):
        if fullname == self.name:
            raise KeyboardInterrupt
        return None


def test_ctrl_c_while_a_heavy_module_loads(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the import of SciPy (here: of the command's module,
    which imports it) is "interrupted", status 130, not a traceback."""
    monkeypatch.delitem(sys.modules, "sapgo.io.threed_project", raising=False)
    finder = _Interrupting("sapgo.io.threed_project")
    monkeypatch.setattr(sys, "meta_path", [finder] + sys.meta_path)
    rc, _, err = run(["threed", APOLLO / "model_18-23.toml", "--out", tmp_path / "o"], capsys)
    assert rc == 130 and err == "sapgo: interrupted; no output was written\n"
    assert not (tmp_path / "o").exists()


def test_interruption_inside_an_extension_import(tmp_path, capsys, monkeypatch):
    """SIGTERM while SciPy's compiled modules initialise reaches Python as
    "ImportError: initialization failed" caused by the interruption."""
    from sapgo import cli

    class Failing(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path, target=None):
            if fullname == "sapgo.io.threed_project":
                try:
                    raise cli._Terminated
                except KeyboardInterrupt as exc:
                    raise ImportError("initialization failed") from exc
            return None

    monkeypatch.delitem(sys.modules, "sapgo.io.threed_project", raising=False)
    monkeypatch.setattr(sys, "meta_path", [Failing()] + sys.meta_path)
    rc, _, err = run(["threed", APOLLO / "model_18-23.toml"], capsys)
    assert rc == 143 and err == "sapgo: terminated; no output was written\n"


def test_rotation_of_1e308_is_not_an_angle(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text() + "\n[parameters]\nomega = { fixed = 1e308 }\n")
    rc, _, err = run(["threed", toml], capsys)
    one_line_error(rc, err, "model_18-23.toml", "parameters.omega.fixed", "more than two turns")


def test_photo_angle_of_1e308_is_not_an_angle(tmp_path, capsys):
    proj = copy(BLOCK, tmp_path)
    photos = proj / "photos.csv"
    lines = photos.read_text().splitlines()
    cells = lines[3].split(",")
    cells[-1] = "1e308"
    lines[3] = ",".join(cells)
    photos.write_text("\n".join(lines) + "\n")
    rc, _, err = run(["adjust", proj / "project.toml"], capsys)
    one_line_error(rc, err, "photos.csv:4", "field 'kappa'", "outside")


def test_calibration_simulation_without_a_converged_case(tmp_path, capsys):
    """Every case stopped at the iteration cap: no statistics (it printed
    "nan %" and "+nan"), exit 2 with one line, the report written."""
    rc, out, err = run(["calibrate", "--simulate", "--cases", "2", "--max-iterations", "2",
                        "--out", tmp_path / "o"], capsys)
    one_line_error(rc, err, "impossible as configured")
    assert "nan" not in out and "NOT RELIABLE: no case converged" in out
    assert (tmp_path / "o" / "simulation_report.txt").is_file()


def test_sigma0_test_beyond_the_float_square():
    """m0/σ0 above 1e154: its square overflows a Python float (OverflowError)."""
    from sapgo.statistics import variance_factor_test
    t = variance_factor_test(1e200, 1.0, 10)
    assert not t.consistent and t.p_value == 0.0 and "1e+200" in t.verdict


def test_nul_byte_in_a_table_name(tmp_path, capsys):
    proj = copy(APOLLO, tmp_path)
    toml = proj / "model_18-23.toml"
    toml.write_text(toml.read_text().replace('file = "ground_control.csv"', 'file = "ground\\u0000.csv"'))
    rc, _, err = run(["threed", toml], capsys)
    one_line_error(rc, err, "NUL byte")


@pytest.mark.parametrize("option", ["--out", "--json"])
def test_empty_output_path(option, capsys):
    rc, _, err = run(["threed", APOLLO / "model_18-23.toml", option, ""], capsys)
    one_line_error(rc, err, f"{option} ''")


def test_check_point_at_1e308(tmp_path, capsys):
    """A check point's known X of 1e308 (found by the 30-minute fuzz run):
    the adjustment was fine, its true error -1e308 and error/σ -inf were
    printed under "σ reliable". Coordinates beyond 10⁷ km are refused."""
    proj = copy(BLOCK, tmp_path)
    k = set_cell(proj / "points.csv", lambda ln: ",check," in ln, 2, "1e308")
    rc, _, err = run(["adjust", proj / "project.toml"], capsys)
    one_line_error(rc, err, f"points.csv:{k + 1}", "field 'X'", "outside")


def test_threed_api_refuses_non_finite_transformed_points():
    """Through the Python API (no table bound): a pass point at 1e308 is a
    numerical failure naming the point, not inf coordinates."""
    from sapgo.errors import NumericalError
    from sapgo.threed import threed
    ground = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 10.0], [0.0, 1000.0, -5.0], [1000.0, 1000.0, 3.0]])
    model = ground * 1e-3
    with pytest.raises(NumericalError, match="far"):
        threed(model, ground, model_cov=np.array([1e-5] * 3), ground_cov=np.array([0.1] * 3),
               points=np.array([[1e308, 0.0, 0.0]]), points_ids=["far"])


def test_json_of_arrays_holding_nan():
    """A diverged THREED under `slope` (ground Z scaled by 10⁶, found by the
    fuzz run) put NaN inside an array of its summary: to_json raised."""
    from sapgo.io.report import to_json
    doc = json.loads(to_json({"a": np.array([[1.0, np.nan], [np.inf, 2.0]]), "b": [np.float64("nan")]}))
    assert doc == {"a": [[1.0, None], [None, 2.0]], "b": [None]}


def test_simulated_rotation_of_1e308(tmp_path, capsys):
    """`rotation = [1e308, 0, 0]` in a threed-simulate set-up was accepted."""
    src = ROOT / "examples/threed-simulation/wong1975_case1.toml"
    bad = tmp_path / "rot.toml"
    bad.write_text(src.read_text().replace("rotation = [0.0, 0.0, 0.0]", "rotation = [1e308, 0.0, 0.0]"))
    rc, _, err = run(["threed-simulate", bad, "--cases", "2"], capsys)
    one_line_error(rc, err, "rot.toml", "simulation.rotation", "more than two turns")
    rc, _, err = run(["threed-simulate", src, "--cases", "2", "--rotation", "1e308", "0", "0"], capsys)
    one_line_error(rc, err, "--rotation", "outside [-720, 720]")


def test_reseau_coordinate_of_1e308(tmp_path, capsys):
    """An image coordinate of 1e308 was reported as "all reseau points lie on
    one line"; image coordinates beyond 1 m are refused, naming the cell."""
    proj = copy(CALIBRATION, tmp_path)
    k = set_cell(proj / "reseau.csv", lambda ln: ln[:1].isdigit(), 1, "1e308")
    rc, _, err = run(["calibrate", proj / "project.toml"], capsys)
    one_line_error(rc, err, f"reseau.csv:{k + 1}", "field 'x'", "outside")
