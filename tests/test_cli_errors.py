"""Bad input on the command line.

The rule (``sapgo.cli``): bad input gives a one-line error naming file, line
and field, exit status 2, and writes no output file. Every bad project here is
the Apollo 15 example copied into ``tmp_path`` with one thing corrupted; each
command is given both ``--out`` and ``--json`` so that a stray write would show.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

from sapgo.cli import main
from sapgo.io import atomic
from sapgo.io.atomic import write_outputs

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "apollo15"
PROJECT = "model_18-23.toml"
MODEL = "model_18-23.csv"
GROUND = "ground_control.csv"

# Line numbers in the example tables (header = line 1).
MODEL_LINE = {pid: k + 2 for k, pid in enumerate(
    ["27", "29", "15", "14", "17", "30", "2", "28", "175"])}
GROUND_LINE = {pid: k + 2 for k, pid in enumerate(
    ["8", "9", "10", "21", "22", "23", "24", "11", "12", "25", "26", "19", "20", "18",
     "27", "29", "15", "14", "17", "30"])}
CONTROL = ["27", "29", "15", "14", "17", "30"]


# ---------------------------------------------------------------------------
# building bad projects

def _rows(text: str) -> list[list[str]]:
    return [line.split(",") for line in text.splitlines()]


def _join(rows: list[list[str]]) -> str:
    return "\n".join(",".join(r) for r in rows) + "\n"


def set_cell(pid: str, column: str, value: str) -> Callable[[str], str]:
    """Edit: the cell of row ``pid`` in ``column``."""
    def edit(text: str) -> str:
        rows = _rows(text)
        j = rows[0].index(column)
        for r in rows[1:]:
            if r[0] == pid:
                r[j] = value
        return _join(rows)
    return edit


def add_columns(**values: str) -> Callable[[str], str]:
    """Edit: append columns with the same value in every row."""
    def edit(text: str) -> str:
        rows = _rows(text)
        rows[0] += list(values)
        for r in rows[1:]:
            r += list(values.values())
        return _join(rows)
    return edit


def rename_column(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        rows = _rows(text)
        rows[0][rows[0].index(old)] = new
        return _join(rows)
    return edit


def replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def chain(*edits: Callable[[str], str]) -> Callable[[str], str]:
    def edit(text: str) -> str:
        for e in edits:
            text = e(text)
        return text
    return edit


def on_a_line(columns: tuple[str, str, str], ids: list[str], step: tuple[float, float, float]
              ) -> Callable[[str], str]:
    """Edit: put the points ``ids`` on one straight line."""
    def edit(text: str) -> str:
        rows = _rows(text)
        js = [rows[0].index(c) for c in columns]
        k = 0
        for r in rows[1:]:
            if r[0] in ids:
                k += 1
                for j, s in zip(js, step):
                    r[j] = f"{k * s:.4f}"
        return _join(rows)
    return edit


@dataclass
class Case:
    """A corruption of the example and what the error must say."""

    toml: Callable[[str], str] | None = None
    model: Callable[[str], str] | None = None
    ground: Callable[[str], str] | None = None
    file: str = PROJECT               # basename the message must name ("" where an option is at fault)
    line: int | None = None           # then "FILE:LINE" must appear
    field: str | None = None          # then "field 'FIELD'" must appear
    says: tuple[str, ...] = ()        # further substrings
    extra: dict[str, str] = dataclasses.field(default_factory=dict)


def build(tmp_path: Path, case: Case) -> Path:
    proj = tmp_path / "proj"
    proj.mkdir()
    for name, edit in ((PROJECT, case.toml), (MODEL, case.model), (GROUND, case.ground)):
        text = (EXAMPLE / name).read_text(encoding="utf-8")
        (proj / name).write_text(edit(text) if edit else text, encoding="utf-8")
    for name, text in case.extra.items():
        (proj / name).write_text(text, encoding="utf-8")
    return proj / PROJECT


def assert_one_line_error(rc: int, err: str, case: Case) -> None:
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, f"not one line: {err!r}"
    assert err.startswith("sapgo: error: "), err
    assert case.file in err, err
    if case.line is not None:
        assert f"{case.file}:{case.line}" in err, err
    if case.field is not None:
        assert f"field '{case.field}'" in err, err
    for s in case.says:
        assert s in err, err


def assert_nothing_written(out: Path, js: Path) -> None:
    assert not js.exists()
    assert not out.exists() or not any(out.iterdir())


M, G = MODEL, GROUND
sig_cols = add_columns(sx="0.010", sy="0.010", sz="0.010")
no_model_sigma = replace("sigma = [0.010, 0.010, 0.010]", "")

THREED_CASES = {
    # point ids
    "unknown-point-id": Case(model=set_cell("27", "point", "999"), file=M, line=2, field="point",
                             says=("unknown point id '999'", GROUND)),
    "check-point-not-in-ground": Case(model=set_cell("2", "role", "check"), file=M,
                                      line=MODEL_LINE["2"], field="point", says=("'2'",)),
    "duplicate-model-id": Case(model=set_cell("15", "point", "29"), file=M, line=4, field="point",
                               says=("duplicate id '29'", "line 3")),
    "duplicate-ground-id": Case(ground=set_cell("10", "point", "9"), file=G, line=4, field="point",
                                says=("duplicate id '9'",)),
    "empty-id": Case(model=set_cell("17", "point", ""), file=M, line=MODEL_LINE["17"], field="point"),
    "invalid-role": Case(model=set_cell("29", "role", "contrl"), file=M, line=3, field="role",
                         says=("'contrl'", "control, pass, check")),
    # geometry of the control
    "too-few-control": Case(model=chain(*(set_cell(p, "role", "pass") for p in ("15", "14", "17", "30"))),
                            file=M, field="point", says=("2 control point(s)", "at least three")),
    "collinear-ground": Case(ground=on_a_line(("X", "Y", "Z"), CONTROL, (1000.0, 2000.0, 50.0)),
                             file=G, field="point", says=("collinear in the ground system",)),
    "collinear-model": Case(model=on_a_line(("x", "y", "z"), CONTROL, (10.0, -5.0, 0.5)),
                            file=M, field="point", says=("collinear in the model system",)),
    # numbers
    "non-numeric-model": Case(model=set_cell("29", "x", "abc"), file=M, line=3, field="x",
                              says=("'abc' is not a number",)),
    "non-numeric-ground": Case(ground=set_cell("9", "Y", "abc"), file=G, line=3, field="Y",
                               says=("'abc'",)),
    "non-numeric-sigma": Case(model=chain(sig_cols, set_cell("14", "sy", "1e-2x")), file=M, line=5,
                              field="sy", says=("'1e-2x'",)),
    "nan-model": Case(model=set_cell("15", "z", "nan"), file=M, line=4, field="z", says=("finite",)),
    "inf-ground": Case(ground=set_cell("27", "Z", "inf"), file=G, line=GROUND_LINE["27"], field="Z",
                       says=("finite",)),
    "minus-inf-model": Case(model=set_cell("30", "y", "-inf"), file=M, line=7, field="y"),
    "nan-sigma": Case(model=chain(sig_cols, set_cell("17", "sz", "NaN")), file=M, line=6, field="sz"),
    "missing-column-model": Case(model=rename_column("z", "h"), file=M, line=1, field="z",
                                 says=("missing column 'z'",)),
    "missing-column-ground": Case(ground=rename_column("X", "E"), file=G, line=1, field="X",
                                  says=("missing column 'X'",)),
    "missing-sigma-column": Case(toml=no_model_sigma, file=M, line=1, field="sx",
                                 says=("missing column 'sx'",)),
    "no-ground-sigma": Case(toml=replace("sigma = [15.0, 10.0, 25.0]", ""), field="ground.sigma"),
    "empty-cell": Case(model=set_cell("14", "z", ""), file=M, line=5, field="z", says=("empty cell",)),
    "empty-sigma-cell": Case(toml=no_model_sigma, model=chain(sig_cols, set_cell("29", "sx", "")),
                             file=M, line=3, field="sx", says=("empty cell",)),
    "sigma-zero": Case(model=chain(sig_cols, set_cell("15", "sx", "0")), file=M, line=4, field="sx",
                       says=("not > 0",)),
    "sigma-negative": Case(model=chain(sig_cols, set_cell("15", "sx", "-1")), file=M, line=4, field="sx",
                           says=("not > 0",)),
    "ground-sigma-column-zero": Case(ground=chain(add_columns(sX="15", sY="10", sZ="25"),
                                                  set_cell("9", "sZ", "0.0")),
                                     file=G, line=3, field="sZ"),
    "sigma-underflows": Case(model=chain(sig_cols, set_cell("30", "sz", "1e-300")), file=M, line=7,
                             field="sz", says=("too small or too large",)),
    "toml-sigma-zero": Case(toml=replace("[0.010, 0.010, 0.010]", "[0.010, 0.0, 0.010]"),
                            field="model.sigma", says=("> 0",)),
    "toml-sigma-negative": Case(toml=replace("[15.0, 10.0, 25.0]", "-15.0"), field="ground.sigma",
                                says=("> 0",)),
    "toml-sigma0-zero": Case(toml=replace("sigma0 = 0.010", "sigma0 = 0"), field="adjustment.sigma0"),
    "correlation-one": Case(model=chain(add_columns(rxy="0"), set_cell("29", "rxy", "1.0")), file=M,
                            line=3, field="rxy,rxz,ryz", says=("not positive definite",)),
    "correlation-triple": Case(ground=chain(add_columns(rXY="0.9", rXZ="0.9", rYZ="-0.9")), file=G,
                               line=2, field="rXY,rXZ,rYZ", says=("not positive definite",)),
    "correlation-out-of-range": Case(model=chain(add_columns(rxy="0", rxz="0"), set_cell("14", "rxz", "-1.5")),
                                     file=M, line=5, field="rxz", says=("outside",)),
    "too-many-cells": Case(model=replace("-0.7990\n", "-0.7990,5\n"), file=M, line=2),
    # the manifest
    "toml-syntax": Case(toml=replace("sigma0 = 0.010", "sigma0 = "), line=12, says=("not valid TOML",)),
    "toml-unknown-top-key": Case(toml=replace("[units]", "titel = 'x'\n[units]"), says=("'titel'",)),
    "toml-unknown-section": Case(toml=replace("[adjustment]", "[adjustmnt]"), says=("'adjustmnt'",)),
    "toml-unknown-adjustment-key": Case(toml=replace("sigma0 = 0.010", "sigma_0 = 0.010"),
                                        field="adjustment", says=("'sigma_0'", "[adjustment]")),
    "toml-unknown-model-key": Case(toml=replace("sigma = [0.010", "sigmas = [0.010"), says=("'sigmas'",)),
    "toml-unknown-ground-key": Case(toml=replace("[ground]", "[ground]\nfixd = true"), says=("'fixd'",)),
    "toml-unknown-units-key": Case(toml=replace("angles = ", "angle = "), says=("'angle'",)),
    "unknown-length-unit": Case(toml=replace('model = "mm"', 'model = "mmm"'), field="units.model",
                                says=("'mmm'",)),
    "unknown-angle-unit": Case(toml=replace('angles = "deg"', 'angles = "degree"'), field="units.angles",
                               says=("'degree'",)),
    "missing-model-file": Case(toml=replace('file = "model_18-23.csv"', 'file = "nope.csv"'),
                               file="nope.csv", says=("cannot read",)),
    "missing-ground-file": Case(toml=replace('file = "ground_control.csv"', 'file = "gone/ground.csv"'),
                                file="ground.csv", says=("cannot read",)),
    "no-file-key": Case(toml=replace('file = "ground_control.csv"', ''), field="ground.file"),
    "unknown-parameter": Case(toml=lambda t: t + "\n[parameters]\nlambda = { fixed = 0.0066 }\n",
                              field="parameters.lambda", says=("unknown parameter",)),
    "weighted-parameter-sigma-zero": Case(toml=lambda t: t + "\n[parameters]\nkappa = { value = 52.86, sigma = 0 }\n",
                                          field="parameters.kappa.sigma", says=("> 0",)),
    "weighted-parameter-no-value": Case(toml=lambda t: t + "\n[parameters]\nkappa = { sigma = 0.05 }\n",
                                        field="parameters.kappa.value"),
    "weighted-parameter-text-sigma": Case(toml=lambda t: t + "\n[parameters]\nkappa = { value = 52.86, sigma = 'small' }\n",
                                          field="parameters.kappa.sigma"),
    "weighted-parameter-mode-word": Case(toml=lambda t: t + "\n[parameters]\nkappa = \"weighted\"\n",
                                         field="parameters.kappa"),
    "fixed-and-sigma": Case(toml=lambda t: t + "\n[parameters]\nkappa = { fixed = 52.86, sigma = 0.05 }\n",
                            field="parameters.kappa"),
    "scale-parameter-zero": Case(toml=lambda t: t + "\n[parameters]\nscale = { fixed = 0 }\n",
                                 field="parameters.scale.fixed", says=("> 0",)),
    "bad-scale-option": Case(toml=replace("sigma0 = 0.010", "sigma0 = 0.010\nscale = 'posteriori'"),
                             field="adjustment.scale"),
}


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("case", THREED_CASES.values(), ids=THREED_CASES.keys())
def test_threed_bad_input(tmp_path, capsys, case):
    project = build(tmp_path, case)
    out, js = tmp_path / "out", tmp_path / "result.json"
    rc, stdout, err = run_main(["threed", str(project), "--out", str(out), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, case)
    assert stdout == ""
    assert_nothing_written(out, js)
    assert not out.exists()


def test_threed_missing_project(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc, _, err = run_main(["threed", str(tmp_path / "absent.toml"), "--out", str(out), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, Case(file="absent.toml", says=("cannot read project",)))
    assert_nothing_written(out, js)


def test_threed_project_not_utf8(tmp_path, capsys):
    project = build(tmp_path, Case())
    project.write_bytes(b'title = "caf\xe9"\n' + project.read_bytes())
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc, _, err = run_main(["threed", str(project), "--out", str(out), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, Case(file=PROJECT, says=("UTF-8",)))
    assert_nothing_written(out, js)


def test_table_not_utf8(tmp_path, capsys):
    project = build(tmp_path, Case())
    model = project.parent / MODEL
    model.write_bytes(model.read_bytes().replace(b"27,control", b"27\xe9,control"))
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc, _, err = run_main(["threed", str(project), "--out", str(out), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, Case(file=MODEL, says=("UTF-8",)))
    assert_nothing_written(out, js)


def test_good_project_writes_everything(tmp_path, capsys):
    """The baseline the corruptions start from is itself accepted."""
    project = build(tmp_path, Case())
    out, js = tmp_path / "out", tmp_path / "result.json"
    rc, stdout, err = run_main(["threed", str(project), "--out", str(out), "--json", str(js), "--quiet"], capsys)
    assert rc == 0, err
    assert err == "" and stdout == ""
    assert js.is_file() and (out / "report.txt").is_file()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


# ---------------------------------------------------------------------------
# threed-simulate

SIMULATE_CASES = {
    "project-duplicate-id": (Case(ground=set_cell("10", "point", "9"), file=G, line=4, field="point"), []),
    "project-bad-sigma": (Case(toml=replace("[15.0, 10.0, 25.0]", "[15.0, 0, 25.0]"), field="ground.sigma"), []),
    # an option, not a file, is at fault: the message names the option
    "cases-zero": (Case(file="", says=("--cases", "0 is outside [1, 1000000]")), ["--cases", "0"]),
    "scale-negative": (Case(file="", says=("--scale", "> 0")), ["--scale", "-1"]),
}


@pytest.mark.parametrize("case,opts", SIMULATE_CASES.values(), ids=SIMULATE_CASES.keys())
def test_simulate_bad_input(tmp_path, capsys, case, opts):
    project = build(tmp_path, case)
    out, js = tmp_path / "out", tmp_path / "sim.json"
    rc, stdout, err = run_main(["threed-simulate", str(project), "--cases", "2", *opts,
                                "--out", str(out), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, case)
    assert stdout == ""
    assert_nothing_written(out, js)
    assert not out.exists()


# ---------------------------------------------------------------------------
# surface

SURFACE_CASES = {
    "non-numeric": (Case(file=G, line=5, field="X", says=("'12.5.3'",)),
                    set_cell("21", "X", "12.5.3"), ["--sigma", "15", "10", "25"]),
    "sigma-column-zero": (Case(file=G, line=3, field="sY", says=("not > 0",)),
                          chain(add_columns(sX="15", sY="10", sZ="25"), set_cell("9", "sY", "0")), []),
    "no-sigma": (Case(file=G, line=1, field="sX", says=("missing column 'sX'",)), None, []),
    "collinear": (Case(file=G, says=("collinear",)),
                  lambda t: "\n".join(t.splitlines()[:1] + [f"{k},{k}.0,{2 * k}.0,{3 * k}.0" for k in range(1, 6)]) + "\n",
                  ["--sigma", "1", "1", "1"]),
    "two-points": (Case(file=G, says=("three",)), lambda t: "\n".join(t.splitlines()[:3]) + "\n",
                   ["--sigma", "1", "1", "1"]),
    "sigma-option-zero": (Case(file="", says=("--sigma", "> 0")), None, ["--sigma", "0", "1", "1"]),
    "unknown-unit": (Case(file="", says=("--units", "'yd'")), None, ["--units", "yd", "--sigma", "1", "1", "1"]),
}


@pytest.mark.parametrize("case,edit,opts", SURFACE_CASES.values(), ids=SURFACE_CASES.keys())
def test_surface_bad_input(tmp_path, capsys, case, edit, opts):
    points = tmp_path / GROUND
    text = (EXAMPLE / GROUND).read_text(encoding="utf-8")
    points.write_text(edit(text) if edit else text, encoding="utf-8")
    js = tmp_path / "surface.json"
    rc, stdout, err = run_main(["surface", str(points), *opts, "--json", str(js)], capsys)
    assert_one_line_error(rc, err, case)
    assert stdout == ""
    assert not js.exists()


def test_surface_good_input(tmp_path, capsys):
    points = tmp_path / GROUND
    shutil.copy(EXAMPLE / GROUND, points)
    js = tmp_path / "surface.json"
    rc, _, err = run_main(["surface", str(points), "--sigma", "15", "10", "25", "--json", str(js), "--quiet"],
                          capsys)
    assert rc == 0, err
    assert js.is_file()


# ---------------------------------------------------------------------------
# end to end through the installed console script

def _console_script() -> list[str]:
    script = Path(sys.executable).with_name("sapgo")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "sapgo.cli"]


def test_console_script_exit_status(tmp_path):
    case = THREED_CASES["non-numeric-model"]
    project = build(tmp_path, case)
    out, js = tmp_path / "out", tmp_path / "result.json"
    proc = subprocess.run([*_console_script(), "threed", str(project), "--out", str(out), "--json", str(js)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert_one_line_error(proc.returncode, proc.stderr, case)
    assert not out.exists() and not js.exists()


# ---------------------------------------------------------------------------
# atomic output

def _leftovers(*dirs: Path) -> list[Path]:
    return [p for d in dirs if d.exists() for p in d.iterdir()]


def test_failed_write_midway_leaves_no_file(tmp_path):
    """The second file cannot be encoded halfway through its text."""
    targets = {tmp_path / "a.txt": "fine\n", tmp_path / "b.txt": "x" * 100_000 + "\ud800" + "y",
               tmp_path / "c.txt": "never"}
    with pytest.raises(UnicodeEncodeError):
        write_outputs(targets)
    assert _leftovers(tmp_path) == []


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    targets = {tmp_path / "a.txt": "a", tmp_path / "b.txt": "b"}
    real, n = os.fsync, []

    def interrupt(fd):
        n.append(fd)
        if len(n) == 2:
            raise KeyboardInterrupt
        return real(fd)

    monkeypatch.setattr(atomic.os, "fsync", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_outputs(targets)
    assert _leftovers(tmp_path) == []


def test_failed_rename_keeps_earlier_results(tmp_path, monkeypatch):
    """A target that existed before is never left half-written or removed."""
    old = tmp_path / "a.txt"
    old.write_text("old result")
    real, calls = os.replace, []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(OSError):
        write_outputs({old: "new result", tmp_path / "b.txt": "b"})
    assert old.read_text() in ("old result", "new result")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
