"""Hostile input to ``sapgo aicon`` and ``sapgo surface`` (defects found by fuzzing).

The oracle of every test: the command line (run in-process) either exits 0
with a finite, consistent result, or exits 2 with one line on standard error
that starts "sapgo: error:" and names the file (and the line and field where
one is at fault) — never a traceback, a hang or a silent wrong answer.

The AICON blocks are synthetic (a ring of ten convergent images around forty
points, projected through the camera model of the JAICOV export), so these
tests need no shared data.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.errors import InputError
from sapgo.geometry.rotation import angles_from_matrix
from sapgo.io.aicon import _html_text, read_phc, read_report, read_scale
from sapgo.observations.aicon_camera import aicon_project
from sapgo.threed import inverse_transformation, surface_orientation


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``sapgo ARGV`` in-process: exit status, stdout, stderr (a SystemExit
    escaping ``main`` would count by its status, and fail the one-line test)."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc: int, err: str, file: str | Path, line: int | None = None,
                          field: str | None = None, says: tuple[str, ...] = ()) -> None:
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, f"not one line: {err!r}"
    assert err.startswith("sapgo: error: "), err
    assert str(file) in err, err
    if line is not None:
        assert f"{file}:{line}" in err, err
    if field is not None:
        assert f"field '{field}'" in err, err
    for s in says:
        assert s in err, err


def finite_json(value) -> bool:
    """Every number in a decoded JSON document is finite."""
    if isinstance(value, dict):
        return all(finite_json(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_json(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


# ---------------------------------------------------------------------------
# a synthetic AICON block

CAM = np.array([-28.78507, 0.01735, 0.05669, -1.09607e-4, 1.49566e-7, 0.0, 5.79843e-6, -8.64454e-6,
                -7.00801e-5, -3.12627e-5, 13.488])
IOR = """1 -999 -28.78507 0.01735 0.05669 -1.09607e-004 1.49566e-007 13.488
0.00000e+000
5.79843e-006 -8.64454e-006
-7.00801e-005 -3.12627e-005
35.96800 23.97900 8688 5792
"""
N_IMAGES, N_POINTS = 10, 40


def synthetic_block(d: Path, seed: int = 0) -> Path:
    """Write ``d/b.ior .eor .obc .phc .scale``: ten images on a ring 1.5 m
    from forty points in a 1 × 1 × 0.4 m box, every point on every image
    (line = (image − 1)·40 + point of the .phc), image noise 0.5 µm, one
    scale bar 1–2. Returns the prefix ``d/b``."""
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-500, 500, (N_POINTS, 2)), rng.uniform(-200, 200, N_POINTS)])
    st = []
    for k in range(N_IMAGES):
        a = 2 * np.pi * k / N_IMAGES
        X0 = np.array([1500 * np.cos(a), 1500 * np.sin(a), 900 + 200 * (k % 2)])
        z = X0 / np.linalg.norm(X0)                 # the camera looks along −z, at the centre
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        roll = 0.5 * (k % 3)                        # swings in κ decouple the principal point
        R = np.array([[np.cos(roll), np.sin(roll), 0], [-np.sin(roll), np.cos(roll), 0], [0, 0, 1]])
        st.append(np.r_[X0, angles_from_matrix(R @ np.array([x, np.cross(z, x), z]))])
    st = np.array(st)
    d.mkdir(parents=True, exist_ok=True)
    (d / "b.ior").write_text(IOR)
    (d / "b.eor").write_text("".join(f"{k + 1} 1 " + " ".join(repr(v) for v in s) + " 0 1 3\n"
                                     for k, s in enumerate(st.tolist())))
    (d / "b.obc").write_text("".join(f"{j + 1} " + " ".join(repr(v) for v in p) + f" 0.01 0.01 0.01 {N_IMAGES} 1 1 0\n"
                                     for j, p in enumerate(pts.tolist())))
    img, pnt = (a.ravel() for a in np.meshgrid(np.arange(N_IMAGES), np.arange(N_POINTS), indexing="ij"))
    xy, _ = aicon_project(st[img], pts[pnt], np.tile(CAM, (img.size, 1)))
    xy = xy + rng.normal(0.0, 5e-4, xy.shape)
    (d / "b.phc").write_text("".join(f"{i + 1} {j + 1} {v[0]!r} {v[1]!r} 0 0 0 0 1 1 1\n"
                                     for i, j, v in zip(img.tolist(), pnt.tolist(), xy.tolist())))
    length = float(np.linalg.norm(pts[0] - pts[1]))
    (d / "b.scale").write_text(f'0 "bar" 1 2 {length!r} 0.01 1\n')
    return d / "b"


def phc_line(image: int, point: int) -> int:
    return (image - 1) * N_POINTS + point


@pytest.fixture()
def block(tmp_path) -> Path:
    return synthetic_block(tmp_path / "blk")


def edit_lines(path: Path, edit) -> None:
    """Rewrite a file line by line: ``edit(number, line)`` returns the new
    line, None to keep it or [] to delete it (numbers as before the edit)."""
    out = []
    for no, line in enumerate(path.read_text().splitlines(), start=1):
        new = edit(no, line)
        if new is None:
            out.append(line)
        elif isinstance(new, str):
            out.append(new)
    path.write_text("\n".join(out) + "\n")


def test_synthetic_block_adjusts(block, tmp_path, capsys):
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), "--json", str(js)], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert s["status"] == "converged" and finite_json(s)
    assert s["n_image_points"] == N_IMAGES * N_POINTS and s["dropped"] == []
    assert 0.8 < s["sigma0"] / 5e-4 < 1.2
    assert "dropped" not in out


# ---------------------------------------------------------------------------
# 1. no usable image coordinates

@pytest.mark.parametrize("case", ["empty", "comments only", "all inactive", "no known point", "no known image"])
def test_aicon_without_usable_image_coordinates(block, capsys, case):
    phc = Path(str(block) + ".phc")
    if case == "empty":
        phc.write_text("")
    elif case == "comments only":
        phc.write_text("# nothing measured\n\n")
    elif case == "all inactive":
        edit_lines(phc, lambda no, ln: ln[:-len("1 1 1")] + "1 0 1")
    elif case == "no known point":
        edit_lines(phc, lambda no, ln: " ".join([ln.split()[0], "9" + ln.split()[1]] + ln.split()[2:]))
    else:
        edit_lines(phc, lambda no, ln: " ".join(["7" + ln.split()[0]] + ln.split()[1:]))
    rc, out, err = run(["aicon", str(block)], capsys)
    says = {"empty": "no image coordinates", "comments only": "no image coordinates",
            "all inactive": "all 400 image coordinates are inactive",
            "no known point": "no such point in the .obc", "no known image": "no such image in the .eor"}[case]
    assert_one_line_error(rc, err, phc, says=("no usable image coordinates", says))
    assert out == ""


def test_aicon_inputs_must_be_regular_files(block, capsys):
    phc = Path(str(block) + ".phc")
    phc.unlink()
    os.mkfifo(phc)                       # reading a FIFO with no writer would block for ever
    rc, _, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, phc, says=("FIFO",))
    phc.unlink()
    phc.mkdir()
    rc, _, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, phc, says=("directory",))


# ---------------------------------------------------------------------------
# 2. a long .scale file is read in linear time

def test_aicon_scale_file_of_20000_lines(block, tmp_path, capsys):
    scale = Path(str(block) + ".scale")
    first = scale.read_text()
    scale.write_text(first + "".join(f'{k} "bar {k}" {k % 40 + 1} {(k + 1) % 40 + 1} 100.0 0.01 0\n'
                                     for k in range(1, 20000)))
    t0 = time.perf_counter()
    bars = read_scale(scale)
    assert time.perf_counter() - t0 < 10.0          # was 102 s: the file re-read for every line
    assert len(bars) == 20000 and bars[-1].line == 20000 and bars[-1].id == "19999"
    js = tmp_path / "r.json"
    t0 = time.perf_counter()
    rc, out, err = run(["aicon", str(block), "--json", str(js)], capsys)
    assert rc == 0, err
    assert time.perf_counter() - t0 < 10.0
    s = json.loads(js.read_text())
    assert len(s["scale_bars"]) == 1 and s["inactive"]["scale bars"] == 19999 and finite_json(s)
    assert "19999 scale bars" in out


@pytest.mark.parametrize("text,field,says", [
    ('0 "bar" 1 2 100.0 1e-300 1\n', "sigma", "outside"),
    ('0 "bar" 1 2 100.0 1e300 1\n', "sigma", "outside"),
    ('0 "bar" 1 2 -100.0 0.01 1\n', "length", "positive"),
    ('0 "bar" 1 1 100.0 0.01 1\n', "point B", "both ends"),
    ('0 "bar" 1\n', "point A", "missing point ids"),
])
def test_aicon_scale_bar_values_are_checked(block, capsys, text, field, says):
    scale = Path(str(block) + ".scale")
    scale.write_text("# bars\n" + text)
    rc, _, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, scale, line=2, field=field, says=(says,))


# ---------------------------------------------------------------------------
# 3. only LF, CR LF and CR end a line

def test_aicon_0x85_is_not_a_line_break(block, capsys):
    phc = Path(str(block) + ".phc")
    lines = phc.read_bytes().split(b"\n")
    # 0x85 (NEL for str.splitlines) in a comment: the later line numbers stay an editor's.
    lines.insert(0, b"# measured by J\x85rgen \x0c caf\xe9")
    bad = lines[3].split(b" ")
    bad[3] = b"abc"
    lines[3] = b" ".join(bad)
    phc.write_bytes(b"\n".join(lines))
    rc, _, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, phc, line=4, field="y", says=("'abc'",))
    # Inside a number it is a character of the number, not a separator.
    lines[3] = lines[4].replace(b" 0 0 0 0 ", b"\x85 0 0 0 0 ", 1)
    phc.write_bytes(b"\n".join(lines))
    rc, _, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, phc, line=4, field="y")


def test_aicon_0x85_in_a_comment_is_harmless(block, tmp_path, capsys):
    for ext in (".eor", ".obc", ".phc", ".scale", ".ior"):
        f = Path(str(block) + ext)
        f.write_bytes(b"# \x85\xa0 comment\r\n" + f.read_bytes().replace(b"\n", b"\r\n"))
    assert read_phc(Path(str(block) + ".phc")).lines[0] == 2
    js = tmp_path / "r.json"
    rc, _, err = run(["aicon", str(block), "--json", str(js), "--quiet"], capsys)
    assert rc == 0, err
    assert json.loads(js.read_text())["n_image_points"] == N_IMAGES * N_POINTS


def test_aicon_report_text_lines(tmp_path):
    htm = tmp_path / "r.htm"
    htm.write_bytes(b"<p>S0:  0.000405 caf\xe9\x85 x</p>\r\n<p>S0 apriori: 0.0005</p>\n\n")
    assert _html_text(htm) == [" S0:  0.000405 caf\xe9\x85 x", " S0 apriori: 0.0005"]
    with pytest.raises(InputError, match="it is a directory") as e:
        read_report(tmp_path)
    assert e.value.file == str(tmp_path)


# ---------------------------------------------------------------------------
# 4. what cannot be used is dropped, counted and named

def test_aicon_dropped_observations_are_named(block, tmp_path, capsys):
    phc = Path(str(block) + ".phc")
    extra = ["1 999 1.0 1.0 0 0 0 0 1 1 1",          # no such point
             "77 1 1.0 1.0 0 0 0 0 1 1 1"]           # no such image
    extra += [f"2 {500 + k} 1.0 1.0 0 0 0 0 1 1 1" for k in range(12)]   # 12 more unknown points
    text = phc.read_text()
    # Point 40 only on image 1 (a single ray); image 10 keeps only points 1 and 2.
    edit_lines(phc, lambda no, ln: [] if (ln.split()[1] == "40" and ln.split()[0] != "1")
               or (ln.split()[0] == "10" and ln.split()[1] not in ("1", "2")) else None)
    phc.write_text(phc.read_text() + "\n".join(extra) + "\n")
    n_kept = len(phc.read_text().splitlines())
    assert text != phc.read_text()
    scale = Path(str(block) + ".scale")
    scale.write_text(scale.read_text() + '1 "to nowhere" 1 888 100.0 0.01 1\n')
    Path(str(block) + ".obc").write_text(Path(str(block) + ".obc").read_text()
                                         + "41 0 0 0 0.01 0.01 0.01 0 1 1 0\n")  # never measured
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), "--json", str(js)], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert s["status"] == "converged" and finite_json(s)
    by_kind: dict[str, list[dict]] = {}
    for d in s["dropped"]:
        by_kind.setdefault(d["kind"], []).append(d)
    coords = {d["id"]: d for d in by_kind["image coordinate"]}
    # 14 unknown references, the single ray of point 40 and image 10's two points.
    assert len(coords) == 14 + 1 + 2
    assert s["n_image_points"] == n_kept - len(coords)
    assert coords["1/999"]["reason"] == "no such point in the .obc" and coords["1/999"]["file"] == str(phc)
    assert coords["77/1"]["reason"] == "no such image in the .eor"
    assert "fewer than two usable images" in coords["1/40"]["reason"] and coords["1/40"]["line"] == 40
    assert "fewer than three usable points" in coords["10/1"]["reason"]
    assert {d["id"] for d in by_kind["point"]} == {"40", "41"}
    assert [d["id"] for d in by_kind["image"]] == ["10"]
    (bar,) = by_kind["scale bar"]
    assert bar["id"] == "1-888" and bar["line"] == 2 and "888" in bar["reason"]
    assert s["skipped"]["image coordinates of unknown or inactive points/images"] == 14
    assert s["skipped"]["image coordinates of points or images left undetermined"] == 3
    assert "40" not in {p["id"] for p in s["points"]} and "10" not in {i["id"] for i in s["images"]}
    # The text report counts and names them (ten per kind, then how many more).
    line = next(ln for ln in out.splitlines() if ln.startswith("dropped 17 image coordinates"))
    assert f"point 999 on image 1 (line {n_kept - 13}: no such point in the .obc)" in line
    assert "and 7 more" in line
    assert any(ln.startswith("dropped 1 scale bar ") and "1-888" in ln for ln in out.splitlines())
    assert any(ln.startswith("dropped 2 points ") for ln in out.splitlines())
    assert any(ln.startswith("dropped 1 image ") and "image 10 " in ln for ln in out.splitlines())


def test_aicon_image_of_an_unknown_camera(block, tmp_path, capsys):
    edit_lines(Path(str(block) + ".eor"), lambda no, ln: " ".join(["3", "9"] + ln.split()[2:]) if no == 3 else None)
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), "--json", str(js)], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    dropped = [d for d in s["dropped"] if d["kind"] == "image coordinate"]
    assert len(dropped) == N_POINTS and {d["reason"] for d in dropped} == {"its camera 9 is not in the .ior"}
    assert [d["line"] for d in dropped] == [phc_line(3, p) for p in range(1, N_POINTS + 1)]
    assert "3" not in {i["id"] for i in s["images"]}
    assert "dropped 40 image coordinates" in out and "and 30 more" in out


def test_aicon_inactive_things_are_counted(block, tmp_path, capsys):
    edit_lines(Path(str(block) + ".phc"), lambda no, ln: ln[:-len("1 1 1")] + "1 0 1" if no <= 5 else None)
    edit_lines(Path(str(block) + ".obc"), lambda no, ln: ln[:-len("1 1 0")] + "0 1 0" if no == 30 else None)
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), "--json", str(js)], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert s["inactive"]["image coordinates"] == 5 and s["inactive"]["points"] == 1
    assert s["skipped"] == {"inactive image coordinates": 5,
                            "image coordinates of unknown or inactive points/images": N_IMAGES}
    assert "not used, marked inactive in the files: 5 image coordinates, 1 point" in out
    assert len([d for d in s["dropped"] if d["reason"] == "point inactive in the .obc"]) == N_IMAGES


def test_aicon_failed_adjustment_names_the_block(block, capsys):
    """Starting points a kilometre off (the rays miss them by far): the
    engine's error names the block it came from."""
    edit_lines(Path(str(block) + ".obc"), lambda no, ln: " ".join(
        [ln.split()[0]] + [repr(float(v) + 1e6) for v in ln.split()[1:4]] + ln.split()[4:]))
    rc, out, err = run(["aicon", str(block)], capsys)
    assert_one_line_error(rc, err, f"{block} (AICON block)", says=("not determined",))
    assert out == ""


@pytest.mark.parametrize("argv,option", [(["--free", "ck,R0"], "--free"), (["--prior", "R0=1"], "--prior"),
                                         (["--camera-model", "brown", "--free", "A1"], "--free")])
def test_aicon_unknown_camera_parameter_names_the_option(block, capsys, argv, option):
    rc, _, err = run(["aicon", str(block), *argv], capsys)
    assert_one_line_error(rc, err, "", field=option, says=("unknown or non-adjustable",))


# ---------------------------------------------------------------------------
# 5. numeric options

@pytest.mark.parametrize("option,value", [
    ("--sigma-image", "1e300"), ("--sigma-image", "1e-300"), ("--sigma-image", "0"), ("--sigma-image", "-1"),
    ("--sigma-image", "nan"), ("--sigma-image", "inf"), ("--sigma-image", "abc"),
    ("--test-value", "nan"), ("--test-value", "-1"), ("--test-value", "0"), ("--test-value", "inf"),
])
def test_aicon_numeric_options_are_checked(block, tmp_path, capsys, option, value):
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), option, value, "--json", str(js)], capsys)
    assert_one_line_error(rc, err, "", says=(f"argument {option}", repr(value)))
    assert out == "" and not js.exists()


@pytest.mark.parametrize("value,says", [
    ("A1=nan", "finite"), ("A1=inf", "finite"), ("A1=-1e-5", "> 0"), ("A1=0", "> 0"), ("A1=1e-300", "within"),
    ("A1=x", "NAME=SIGMA"), ("=1e-5", "NAME=SIGMA"), ("A1", "NAME=SIGMA"),
])
def test_aicon_prior_sigma_is_checked(block, tmp_path, capsys, value, says):
    js = tmp_path / "r.json"
    rc, out, err = run(["aicon", str(block), "--prior", value, "--json", str(js)], capsys)
    assert_one_line_error(rc, err, "", field="--prior", says=(repr(value), says))
    assert out == "" and not js.exists()
    rc, _, err = run(["aicon", str(block), "--prior", "A1=1e-5", "--prior", "A1=2e-5"], capsys)
    assert_one_line_error(rc, err, "", field="--prior", says=("twice",))


def test_aicon_good_numeric_options(block, tmp_path, capsys):
    js = tmp_path / "r.json"
    rc, _, err = run(["aicon", str(block), "--sigma-image", "0.001", "--test-value", "3", "--prior", "A1=1e-5",
                      "--json", str(js), "--quiet"], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert finite_json(s) and s["sigma0_apriori"] == 0.001
    assert s["outliers"]["test_value"] == 3.0
    assert s["cameras"][0]["parameters"]["A1"]["prior_sigma"] == 1e-5


# ---------------------------------------------------------------------------
# 6. surface: linear in the number of points, equal to the dense formula

def dense_reference(X: np.ndarray, C: np.ndarray, fix_scale: bool) -> np.ndarray:
    """The covariance of the seven parameters as the earlier implementation
    formed it: the (3n, 7) Jacobian, the dense (3n, 3n) covariance, N⁻¹."""
    n = len(X)
    centroid = X.mean(axis=0)
    _, J, _ = inverse_transformation(np.r_[centroid, 0.0, 0.0, 0.0, 1.0], X - centroid)
    k = 6 if fix_scale else 7
    J = J.reshape(3 * n, 7)[:, :k]
    full = C
    if C.shape == (n, 3, 3):
        full = np.zeros((3 * n, 3 * n))
        for i in range(n):
            full[3 * i:3 * i + 3, 3 * i:3 * i + 3] = C[i]
    Q = np.zeros((7, 7))
    Q[:k, :k] = np.linalg.inv(J.T @ np.linalg.solve(full, J))
    return Q


def random_surface(n: int, seed: int, joint: bool = False) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(0, 1, (n, 3)) * [800.0, 500.0, 40.0] + [4.5e5, 5.2e6, 300.0]
    if joint:
        M = rng.normal(0, 1, (3 * n, 3 * n))
        return X, M @ M.T / n + np.eye(3 * n)
    L = rng.normal(0, 1, (n, 3, 3))
    return X, L @ np.swapaxes(L, 1, 2) + 0.1 * np.eye(3)


@pytest.mark.parametrize("n,joint,fix_scale", [(3, False, False), (4, False, True), (25, False, False),
                                               (25, True, False), (12, True, True), (200, False, True)])
def test_surface_equals_the_dense_formula(n, joint, fix_scale):
    X, C = random_surface(n, seed=n, joint=joint)
    res = surface_orientation(X, C, fix_scale=fix_scale)
    Q = dense_reference(X, C, fix_scale)
    assert np.allclose(res.covariance, Q, rtol=1e-10, atol=1e-10 * np.abs(Q).max())
    assert np.allclose(res.std, np.sqrt(np.diag(Q)), rtol=1e-10, atol=0)
    assert (res.std[6] == 0) == fix_scale


def write_points(path: Path, X: np.ndarray, sig: np.ndarray) -> None:
    path.write_text("point,X,Y,Z,sX,sY,sZ\n" + "".join(
        f"{i + 1},{x[0]!r},{x[1]!r},{x[2]!r},{s[0]!r},{s[1]!r},{s[2]!r}\n"
        for i, (x, s) in enumerate(zip(X.tolist(), sig.tolist()))))


def test_surface_cli_equals_the_dense_formula(tmp_path, capsys):
    rng = np.random.default_rng(5)
    X = rng.uniform(-1000, 1000, (30, 3)) * [1, 1, 0.05]
    sig = rng.uniform(0.01, 0.05, (30, 3))
    pts = tmp_path / "p.csv"
    write_points(pts, X, sig)
    js = tmp_path / "s.json"
    rc, _, err = run(["surface", str(pts), "--json", str(js), "--quiet"], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    Q = dense_reference(X, np.apply_along_axis(np.diag, 1, sig ** 2), False)
    std = np.sqrt(np.diag(Q))
    got = [s["sigma"][k]["sigma"] for k in ("X_T", "Y_T", "Z_T", "omega", "phi", "kappa", "scale")]
    assert np.allclose(got[:3], std[:3], rtol=1e-10)
    assert np.allclose(got[3:6], np.degrees(std[3:6]) * 3600, rtol=1e-10)
    assert got[6] == pytest.approx(std[6], rel=1e-10)


def test_surface_of_20000_points(tmp_path, capsys):
    """Was an (3n × 3n) dense covariance: 41 s at 2 000 points, 26.8 GiB at 20 000."""
    rng = np.random.default_rng(9)
    X = np.column_stack([rng.uniform(-1000, 1000, (20000, 2)), rng.normal(0, 5, 20000)])
    pts = tmp_path / "p.csv"
    sig = rng.uniform(0.5, 2.0, (20000, 3))
    write_points(pts, X, sig)
    js = tmp_path / "s.json"
    t0 = time.perf_counter()
    rc, _, err = run(["surface", str(pts), "--json", str(js), "--quiet"], capsys)
    assert rc == 0, err
    assert time.perf_counter() - t0 < 10.0
    s = json.loads(js.read_text())
    assert s["points"] == 20000 and finite_json(s)
    assert all(v["sigma"] > 0 for v in s["sigma"].values())
    # σ of the translations: nearly those of the weighted mean, (Σ σ⁻²)^−½ per axis
    # (the weighted centroid is near the centroid, so the rotations barely couple).
    got = [s["sigma"][k]["sigma"] for k in ("X_T", "Y_T", "Z_T")]
    assert np.allclose(got, 1 / np.sqrt((sig ** -2).sum(axis=0)), rtol=1e-3)


SURFACE = "point,X,Y,Z,sX,sY,sZ\n1,0,0,0,1,1,1\n2,100,0,0,1,1,1\n3,0,100,0,1,1,1\n4,100,100,5,1,1,1\n"


@pytest.mark.parametrize("old,new,line,field,says", [
    ("2,100,0,0,", "2,1e300,0,0,", 3, "X", "beyond"),
    ("3,0,100,0,", "3,0,-1e11,0,", 4, "Y", "beyond"),
    ("4,100,100,5,", "4,100,100,nan,", 5, "Z", "not a finite number"),
    ("4,100,100,5,", "4,100,100,inf,", 5, "Z", "not a finite number"),
    ("2,100,0,0,1,1,1", "2,100,0,0,1,1e-300,1", 3, "sY", "outside"),
    ("2,100,0,0,1,1,1", "2,100,0,0,1,1,1e300", 3, "sZ", "outside"),
    ("3,0,100,0,1,1,1", "3,0,100,0,0,1,1", 4, "sX", "not > 0"),
])
def test_surface_absurd_values(tmp_path, capsys, old, new, line, field, says):
    pts = tmp_path / "p.csv"
    assert old in SURFACE
    pts.write_text(SURFACE.replace(old, new))
    js = tmp_path / "s.json"
    rc, out, err = run(["surface", str(pts), "--json", str(js)], capsys)
    assert_one_line_error(rc, err, pts, line=line, field=field, says=(says,))
    assert out == "" and not js.exists()


@pytest.mark.parametrize("sigma", [["1e-300", "1", "1"], ["1", "1e300", "1"], ["1", "nan", "1"], ["1", "1", "-1"]])
def test_surface_absurd_default_sigma(tmp_path, capsys, sigma):
    pts = tmp_path / "p.csv"
    pts.write_text("point,X,Y,Z\n1,0,0,0\n2,100,0,0\n3,0,100,0\n")
    rc, _, err = run(["surface", str(pts), "--sigma", *sigma], capsys)
    # nan and negative values stop at the option's type, the others at the σ bounds.
    if "argument --sigma" in err:
        assert_one_line_error(rc, err, "")
    else:
        assert_one_line_error(rc, err, "", field="--sigma")


def test_surface_coincident_points(tmp_path, capsys):
    pts = tmp_path / "p.csv"
    pts.write_text("point,X,Y,Z,sX,sY,sZ\n" + "".join(f"{k},5e6,5e6,100,1,1,1\n" for k in range(1, 6)))
    rc, _, err = run(["surface", str(pts)], capsys)
    assert_one_line_error(rc, err, pts, says=("collinear",))


def test_surface_points_must_be_a_regular_file(tmp_path, capsys):
    fifo = tmp_path / "p.csv"
    os.mkfifo(fifo)
    rc, _, err = run(["surface", str(fifo), "--sigma", "1", "1", "1"], capsys)
    assert_one_line_error(rc, err, fifo, says=("FIFO",))
    rc, _, err = run(["surface", str(tmp_path), "--sigma", "1", "1", "1"], capsys)
    assert_one_line_error(rc, err, tmp_path, says=("directory",))


def test_surface_orientation_names_the_point_of_a_bad_covariance():
    X = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.1]])
    C = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    C[2, 0, 0] = -1.0
    with pytest.raises(InputError, match="'c'.*not positive definite"):
        surface_orientation(X, C, ids=["a", "b", "c", "d"])
    # All weight on two points: the turn about the line through them is undetermined.
    C = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    C[2:] *= 1e40
    with pytest.raises(InputError, match="undetermined"):
        surface_orientation(X, C)
