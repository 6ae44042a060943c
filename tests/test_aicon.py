"""AICON camera model, AICON file readers and the JAICOV close-range block (issue 6).

The data (an AICON 3D Studio export with its adjustment report) lives outside
the repository in ``shared/data/jaicov-close-range``; tests that need it skip
when it is absent.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sapgo.errors import InputError
from sapgo.io.aicon import (REPORT_NAMES, add_parser, adjust_block, aicon_summary, build_problem,
                            perturbed_start, read_block, read_eor, read_ior, read_obc, read_phc,
                            read_report, read_scale)
from sapgo.lsq import check_group_jacobian
from sapgo.observations.aicon_camera import CAMERA_COMPONENTS, aicon_project

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "jaicov-close-range"
PREFIX = DATA / "example"
needs_data = pytest.mark.skipif(not (DATA / "example.phc").exists(),
                                reason=f"JAICOV close-range data not found at {DATA} (shared data absent)")

# The exported interior orientation of the example (camera 1), CAMERA_COMPONENTS order.
CAM = np.array([-28.78507, 0.01735, 0.05669, -1.09607e-4, 1.49566e-7, 0.0, 5.79843e-6, -8.64454e-6,
                -7.00801e-5, -3.12627e-5, 13.488])


@pytest.fixture(scope="module")
def block():
    return read_block(PREFIX)


@pytest.fixture(scope="module")
def report():
    return read_report(PREFIX.with_suffix(".htm"))


# -- camera model ---------------------------------------------------------------------------

def _synthetic(n=25, seed=3):
    rng = np.random.default_rng(seed)
    pt = rng.normal(0, 300, (n, 3))
    st = np.column_stack([rng.normal(0, 50, (n, 2)), rng.normal(1500, 50, n), rng.normal(0, 0.2, (n, 3))])
    cam = np.tile(CAM, (n, 1))
    cam[:, 5] = 3e-10              # exercise A3 too
    return st, pt, cam


def test_jacobian_matches_finite_differences():
    st, pt, cam = _synthetic()
    assert check_group_jacobian(aicon_project, st, pt, cam) < 1e-6


def test_jacobian_scaled_distortion_parameters():
    # A1..A3, B1, B2 are tiny numbers: step each so that the image moves by about 1e-5 mm.
    st, pt, cam = _synthetic(8)
    _, (_, _, Jc) = aicon_project(st, pt, cam)
    for j, name in enumerate(CAMERA_COMPONENTS):
        h = 1e-5 / max(np.abs(Jc[:, :, j]).max(), 1.0)
        cp, cm = cam.copy(), cam.copy()
        cp[:, j] += h
        cm[:, j] -= h
        fd = (aicon_project(st, pt, cp)[0] - aicon_project(st, pt, cm)[0]) / (2 * h)
        assert np.allclose(fd, Jc[:, :, j], rtol=1e-6, atol=1e-9 * max(np.abs(fd).max(), 1e-30)), name


def test_no_distortion_is_plain_collinearity():
    st, pt, cam = _synthetic(5)
    cam[:, 1:10] = 0.0
    xy, _ = aicon_project(st, pt, cam)
    from sapgo.geometry.rotation import rotation_matrix
    k = np.einsum("nij,nj->ni", rotation_matrix(st[:, 3], st[:, 4], st[:, 5]), pt - st[:, :3])
    assert np.allclose(xy, cam[:, :1] * k[:, :2] / k[:, 2:])


# -- readers on bad input ------------------------------------------------------------------

IOR = """       1     -999   -28.78507     0.01735     0.05669 -1.09607e-004 1.49566e-007     13.488
                                               0.00000e+000
                                               5.79843e-006 -8.64454e-006
                                               -7.00801e-005 -3.12627e-005
                                                  35.96800    23.97900  8688  5792
"""


def _bad(tmp_path, name, text, reader, line, fld):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(InputError) as e:
        reader(f)
    assert e.value.file == str(f)
    assert e.value.line == line
    assert e.value.field == fld
    return e.value


def test_read_ior_small(tmp_path):
    f = tmp_path / "a.ior"
    f.write_text(IOR)
    cam = read_ior(f)["1"]
    assert np.allclose(cam.vector(), CAM)
    assert cam.sensor == (35.968, 23.979, 8688, 5792)


def test_readers_reject_malformed_lines(tmp_path):
    _bad(tmp_path, "a.ior", IOR.replace("0.05669", "0.05x69"), read_ior, 1, "yh")
    _bad(tmp_path, "b.ior", IOR.replace("5.79843e-006 -8.64454e-006", "5.79843e-006"), read_ior, 3, "B2")
    _bad(tmp_path, "c.ior", IOR.replace("-28.78507", "0.0"), read_ior, 1, "ck")
    err = _bad(tmp_path, "a.eor", "1 1 1 2 3 0.1 0.2 0.3 0 307 3\n2 1 1 2 3 0.1 0.2 0.3 2 307 3\n",
               read_eor, 2, "rotation order")
    assert "not supported" in str(err)
    _bad(tmp_path, "b.eor", "1 1 1 2 3 0.1 0.2 nan 0 307 3\n", read_eor, 1, "kappa")
    _bad(tmp_path, "a.obc", "# comment\n6 573.0 -49.4 -121.7 0.0026 0.0029 0.0035 66 1 1\n",
         read_obc, 2, "datum")
    _bad(tmp_path, "b.obc", "6 1 2 3 0 0 0 5 1 1 0\n6 1 2 3 0 0 0 5 1 1 0\n", read_obc, 2, "point id")
    _bad(tmp_path, "a.phc", "1 6 7.1 3.5 0 0 0 0 1 1 1\n1 14 -1.2 abc 0 0 0 0 1 1 1\n", read_phc, 2, "y")
    _bad(tmp_path, "a.scale", '0 Scalebar 506 507 1389.688 0.01 1\n', read_scale, 1, "name")
    _bad(tmp_path, "b.scale", '0 "Scalebar" 506 507 1389.688 0 1\n', read_scale, 1, "sigma")
    with pytest.raises(InputError, match="5 lines per camera"):
        (tmp_path / "d.ior").write_text("\n".join(IOR.splitlines()[:4]))
        read_ior(tmp_path / "d.ior")
    with pytest.raises(InputError, match="cannot read"):
        read_phc(tmp_path / "missing.phc")


# -- the JAICOV data ----------------------------------------------------------------------

@needs_data
def test_readers_on_data(block):
    assert list(block.cameras) == ["1"]
    assert np.allclose(block.cameras["1"].vector(), CAM)
    assert len(block.images) == 115 and all(im.active and im.status == 3 for im in block.images.values())
    assert len(block.points) == 157 and sum(p.active for p in block.points.values()) == 150
    c = block.coordinates
    assert c.xy.shape == (10366, 2) and int(c.active.sum()) == 9976
    (bar,) = block.scale_bars
    assert (bar.a, bar.b, bar.length, bar.sigma, bar.name) == ("506", "507", 1389.688, 0.01, "Scalebar")


@needs_data
def test_report_parser(report):
    assert report.s0 == 0.000405 and report.s0_apriori == 0.0005
    assert (report.n_observations, report.n_unknowns, report.n_conditions, report.redundancy) == \
        (19945, 1147, 6, 18804)
    assert report.outliers == 0
    assert report.ior["Ck"] == (-28.78507, 2.513178e-4)
    assert report.ior["C1"] == (-7.00801e-5, None)
    assert report.correlation[("B1", "Xh")] == 0.939 and report.correlation[("Xh", "B1")] == 0.939
    assert len(report.eor) == 115 and len(report.points) == 150
    vals, sig = report.eor["1"]
    assert np.allclose(vals, [1606.2912, -869.4681, 244.4480, 1.38765400, 0.65197607, -2.97428824])
    assert np.allclose(sig, [0.0163, 0.0275, 0.0214, 0.000028, 0.000020, 0.000075])
    assert len(report.rotation) == 115 and np.allclose(report.rotation["1"], [0.000040, 0.000022, 0.000041])
    assert np.allclose(report.points["1089"][1], [0.0040, 0.0089, 0.0067])


@needs_data
def test_exported_solution_reproduces_the_measurements(block):
    """The first proof of model and conventions: AICON's adjusted orientation
    and points reproduce the measured image coordinates at the report's
    residual level (rms vx 0.000418, vy 0.000369 mm), and the residuals are
    those written in the .phc (columns 7, 8)."""
    ap = build_problem(block)
    v = ap.problem.residuals()["image coordinates"]
    rms = np.sqrt(np.mean(v ** 2, axis=0))
    assert np.allclose(rms, [0.000418, 0.000369], rtol=0.01)
    c = block.coordinates
    keep = [j for j in range(len(c.image)) if c.active[j] and c.point[j] in block.points
            and block.points[c.point[j]].active]
    assert np.abs(v - c.extra[keep, 2:]).max() < 2e-5      # export rounding (0.1 µm of X0 ≈ 0.01 µm)


@needs_data
def test_jacobian_on_data(block):
    ap = build_problem(block)
    g = ap.problem.groups[0]
    sel = np.arange(0, g.observed.shape[0], 97)
    blocks = [ap.problem.parameter_sets[s].values[idx[sel]] for s, idx in g.uses]
    assert check_group_jacobian(g.model, *blocks) < 1e-6


@needs_data
def test_counts_match_report(block, report):
    ap = build_problem(block)
    p = ap.problem
    assert p.n_observations() == report.n_observations == 19945
    assert p.n_unknowns() == report.n_unknowns == 1147
    assert p.n_constraints() == report.n_conditions == 6
    assert p.n_observations() - p.n_unknowns() + p.n_constraints() == report.redundancy == 18804
    assert ap.n_image_points == 9972
    assert ap.skipped == {"inactive image coordinates": 390,
                          "image coordinates of unknown or inactive points/images": 4}


def _subset(tmp_path: Path, n_images: int = 12) -> Path:
    """A small AICON block cut from the example: the first images and the
    points they see at least four times."""
    keep_img = {str(i) for i in range(1, n_images + 1)}
    phc = [ln for ln in (DATA / "example.phc").read_text().splitlines()
           if ln.split()[0] in keep_img and ln.split()[9] == "1"]
    rays = Counter(ln.split()[1] for ln in phc)
    keep_pt = {p for p, k in rays.items() if k >= 4} | {"506", "507"}
    out = tmp_path / "sub"
    out.mkdir()
    (out / "sub.ior").write_text((DATA / "example.ior").read_text())
    (out / "sub.eor").write_text("\n".join(ln for ln in (DATA / "example.eor").read_text().splitlines()
                                           if ln.split()[0] in keep_img) + "\n")
    (out / "sub.obc").write_text("\n".join(ln for ln in (DATA / "example.obc").read_text().splitlines()
                                           if ln.split()[0] in keep_pt) + "\n")
    (out / "sub.phc").write_text("\n".join(ln for ln in phc if ln.split()[1] in keep_pt) + "\n")
    (out / "sub.scale").write_text((DATA / "example.scale").read_text())
    return out


@needs_data
def test_cli_on_a_subset(tmp_path, capsys):
    d = _subset(tmp_path)
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["aicon", str(d), "--out", str(tmp_path / "o"), "--json", str(tmp_path / "r.json")])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "sigma0 a priori 0.000500 mm" in text and "camera 1" in text
    s = json.loads((tmp_path / "r.json").read_text())
    assert s["status"] == "converged" and s["n_conditions"] == 6
    assert 0.0003 < s["sigma0"] < 0.0006
    assert {"report.txt", "stations.csv", "points.csv", "cameras.csv"} <= {p.name for p in (tmp_path / "o").iterdir()}


@needs_data
@pytest.mark.slow
def test_acceptance_jaicov_self_calibration(block, report):
    """Issue 6: from perturbed orientations and points (and a camera with no
    distortion), the free-network self-calibration converges to AICON's
    solution (points eliminated, inner constraints by S-transformation)."""
    st, pt = perturbed_start(block, position=5.0, angle=2e-3, point=2.0, seed=1)
    cam0 = CAM.copy()
    cam0[0] = -28.8
    cam0[1:8] = 0.0           # xh, yh, A1, A2, A3, B1, B2 start at zero
    ap = build_problem(block, stations=st, points=pt, cameras={"1": cam0})
    res, secs = adjust_block(ap)
    s = aicon_summary(block, ap, res, secs)
    assert res.status == "converged"
    assert (res.n_observations, res.n_unknowns, ap.problem.n_constraints(), res.redundancy) == \
        (19945, 1147, 6, 18804)
    assert res.sigma0_apriori == report.s0_apriori
    assert abs(res.sigma0 / report.s0 - 1) < 0.02
    cam = s["cameras"][0]["parameters"]
    for name in ("ck", "xh", "yh", "A1", "A2", "B1", "B2"):
        ref, ref_sig = report.ior[REPORT_NAMES[name]]
        assert abs(cam[name]["value"] - ref) < ref_sig, name
        assert abs(cam[name]["sigma"] / ref_sig - 1) < 0.10, name
    eo = np.array([im["sigma"] for im in s["images"]])
    eo_ref = np.array([report.eor[im["id"]][1] for im in s["images"]])
    with np.errstate(divide="ignore"):     # the report prints some angle σ as 0.000000
        ratio_eo = np.median(eo / eo_ref, axis=0)
    # X0, Y0, Z0, ω, φ: measured 1.001 1.000 1.000 0.993 1.092. The report's
    # κ column is not a propagation of the covariance it prints otherwise
    # (median ratio 0.62; one image's σ_κ printed as 0): its srx, sry, srz —
    # σ of the rotations about the object axes, which no Euler singularity
    # distorts — are twice ours for 113 of 115 images within 5 % (the other
    # two have 5 rays each), median ratio 1.00 per axis. So the rotational
    # covariance is AICON's; the κ column is AICON's conversion.
    assert np.all(np.abs(ratio_eo[:5] - 1) < 0.10), ratio_eo
    rot = np.array([im["sigma_rotation"] for im in s["images"]])
    rot_ref = np.array([report.rotation[im["id"]] for im in s["images"]]) / 2
    ratio_rot = rot_ref / rot
    assert np.all(np.abs(np.median(ratio_rot, axis=0) - 1) < 0.01), np.median(ratio_rot, axis=0)
    assert np.sum(np.all(np.abs(ratio_rot - 1) < 0.05, axis=1)) >= 113
    sp = np.array([p["sigma"] for p in s["points"]])
    sp_ref = np.array([report.points[p["id"]][1] for p in s["points"]])
    ratio_pt = np.median(sp / sp_ref, axis=0)
    assert np.all(np.abs(ratio_pt - 1) < 0.10), ratio_pt
    # No outliers at the report's test value (τ, σ0 estimated), as AICON found none;
    # sapgo's default (α = 0.05 for the block) is that value to 2e-5.
    ot = res.outlier_test(scale="a posteriori", test_value=4.706214)
    assert ot.count == 0 and ot.n_testable > 19000, ot.summary()
    assert s["outliers"]["flagged"] == 0 and abs(s["outliers"]["test_value"] - 4.706214) < 1e-3
    assert report.outliers in (None, 0)
