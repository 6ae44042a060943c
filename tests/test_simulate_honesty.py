"""Monte Carlo honesty: what `sapgo simulate` says must follow from what the
cases show.

Every rung of the verdict's headline (sapgo.simulate.StudyResult.findings) is
made to fail here by a small study with known truth — a close-range strip of
five photos whose σ covers its true errors; the same cases with σ stated 10×
too large (over-statement, which shows at 1σ), 0.7× too small (under-coverage,
seen at 1σ) and σ0 30× its a-priori value (a model error); a study whose
iteration cap stops every case; one whose cases all fail (no datum); the
5 × 5 block of hinged strips of the report. Also: failure reasons reach the
text, the JSON and cases.csv; no crash when no case converges; the trend test
is one-sided; σ of millimetres print with their digits; the study manifest
takes the stopping rule.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import re

import pytest

from sapgo.cli import main
from sapgo.errors import InputError
from sapgo.io import simulation_report as rep
from sapgo.io.report import to_json
from sapgo.io.study_project import load_study
from sapgo.simulate import (Approximations, FlightConfiguration, ObservationErrors, Study, StudyResult, run_study)
from sapgo.simulate import _study

COVERS = "covers the true errors"


def close_range(**study) -> Study:
    """A close-range strip: f 24 mm, 36 mm format, 5 m above ground of ±0.2 m
    relief, five photos, 5 × 5 points, four corner control points held fixed,
    no photo fixed; image σ 2 µm, so the stations' σ are 0.4–2 mm."""
    config = FlightConfiguration(focal_length=0.024, format_size=0.036, altitude=5.0, photos_per_strip=5,
                                 grid=5, relief_sigma=0.2)
    kw = {"cases": 30, "seed": 1, "approximations": Approximations(position_sigma=0.05, attitude_sigma=2e-3),
          "name": "close-range strip", **study}
    errors = kw.pop("errors", ObservationErrors(image_sigma=2e-6, control="corners", fixed_photos=()))
    return Study(config, errors, **kw)


@pytest.fixture(scope="module")
def normal() -> StudyResult:
    return run_study(close_range(), workers=1, progress=False)


def rescaled(result: StudyResult, sigma: float = 1.0, sigma0: float = 1.0) -> StudyResult:
    """The same cases with every σ (and covariance) claimed ``sigma`` times
    as large, and σ0 computed ``sigma0`` times as large (a posteriori σ
    scale with it: a model error the weights do not describe)."""
    f = sigma * sigma0
    cases = [dataclasses.replace(c, sigma0=c.sigma0 * sigma0, eo_std=c.eo_std * f, point_std=c.point_std * f,
                                 position_cov=c.position_cov * f ** 2) for c in result.cases]
    return dataclasses.replace(result, cases=cases)


def levels(result: StudyResult) -> list[str]:
    return [f.level for f in result.findings()]


# ---------------------------------------------------------------------------
# the rungs of the headline


def test_normal_study_covers(normal):
    """Rung 5 passes: all converged, σ0 consistent, coverage within its
    intervals on both sides, no trend, nothing to warn about."""
    r = normal
    assert r.n_converged == 30 and not r.failures() and not r.impossible
    assert r.headline.startswith("σ covers the true errors of every station")
    assert levels(r) == ["finding"]
    s0 = r.sigma0_test()
    assert s0.cases == 30 and not s0.gross and not s0.significant and 0.9 < s0.median_ratio < 1.1
    assert 0.8 < r.overstatement() < 1.25
    assert all(c.consistent for c in r.coverage())
    assert all(t.consistent for t in r.trend())


def test_sigma_stated_10x_too_large_over_states(normal):
    """Rung 4: σ 10× the true errors puts ~100 % within 1σ against 68 % —
    an over-statement, not "σ covers"; N is expected RMS / true RMS."""
    r = rescaled(normal, sigma=10.0)
    n = r.overstatement()
    assert n == pytest.approx(10 * normal.overstatement(), rel=1e-12)
    head = r.headline
    assert head.startswith(f"σ over-states the errors {n:.3g}×"), head
    assert re.search(r"100\.0 % within 1σ against the law's 6\d", head)  # seen at 1σ, where it shows
    assert not any(COVERS in t for t in r.verdict())
    assert r.coverage()[0].low > r.coverage()[0].expected
    # Slopes far smaller than σ predicts are no "systematic accumulation".
    assert all(t.consistent and t.mean_z2 < 0.05 for t in r.trend())
    assert not any("systematic" in t for t in r.verdict())


def test_sigma_too_small_does_not_cover(normal):
    """Rung 3: σ 0.7× the true errors leaves ~52 % within 1σ: under-coverage,
    seen over all stations at 1σ; Wong's test does not see it."""
    r = rescaled(normal, sigma=0.7)
    head = r.headline
    assert head.startswith("σ does NOT cover the true errors"), head
    assert re.search(r"within 1σ against the law's 6\d", head)
    assert not any(COVERS in t for t in r.verdict())
    assert any("fails undetected" in t for t in r.verdict())
    # 0.25×: stations named from their own 3σ coverage, and the trend fires.
    worse = rescaled(normal, sigma=0.25)
    assert re.match(r"σ does NOT cover the true errors of stations \d", worse.headline), worse.headline
    assert not all(t.consistent for t in worse.trend())


def test_sigma0_far_from_a_priori_is_the_headline(normal):
    """Rung 2: m0 30× σ0 in every case (the weights do not describe the
    data): the headline says so; a posteriori σ, scaled by that m0, are not
    said to cover anything — their over-statement follows as a warning."""
    r = rescaled(normal, sigma0=30.0)
    s0 = r.sigma0_test()
    assert s0.gross and s0.outside == s0.above == 30 and s0.median_ratio == pytest.approx(30, rel=0.1)
    head = r.headline
    assert re.match(r"σ0 is (29|30|31)\.?\d*× the a-priori value", head), head
    assert "outside its 95 % χ² interval in 30 of 30 converged cases" in head
    assert "model or data error" in head
    texts = r.verdict()
    assert not any(COVERS in t for t in texts)
    assert any(t.startswith("σ over-states the errors") for t in texts[1:])
    # A few cases off (more than the 5 % of chance) is said, not the headline.
    few = dataclasses.replace(normal, cases=[dataclasses.replace(c, sigma0=c.sigma0 * 30) if c.case < 8 else c
                                             for c in normal.cases])
    assert few.headline.startswith("σ covers") and not few.sigma0_test().gross
    assert any(t.startswith("m0/σ0 outside its 95 % χ² interval in 1") for t in few.verdict())


def test_iteration_cap_no_case_converges():
    """Rung 1: max_iterations = 1 stops every case unconverged: no case
    counts, the headline says why, and there are no statistics."""
    r = run_study(close_range(cases=4, max_iterations=1), workers=1, progress=False)
    assert r.n_converged == 0 and not r.impossible
    assert {f.status for f in r.failures()} == {"max_iterations"}
    assert sum(len(f.cases) for f in r.failures()) == 4
    head = r.headline
    assert head.startswith("no case converged: 4 max iterations: ") and head.endswith("; no statistics")
    assert r.verdict() == [head]


def test_no_datum_is_impossible():
    """Rung 1, every case raising: no control and no photo fixed leaves the
    datum free; the study is impossible, each reason is kept."""
    r = run_study(close_range(cases=3, errors=ObservationErrors(image_sigma=2e-6, fixed_photos=())), workers=1,
                  progress=False)
    assert r.impossible and r.n_converged == 0
    assert all(f.status == "failed" and "datum" in f.message for f in r.failures())
    assert sorted(c for f in r.failures() for c in f.cases) == [0, 1, 2]
    head = r.headline
    assert head.startswith("no case converged — the study is impossible as configured: 3 failed: ")
    assert "datum" in head and "free" in head
    # The whole report is made, with the reasons in text, JSON and cases.csv.
    summary = rep.study_summary(r)
    doc = json.loads(to_json(summary))
    assert doc["impossible"] is True and doc["converged"] == 0 and doc["headline"] == head
    assert doc["failures"] and all(f["status"] == "failed" and "datum" in f["message"] for f in doc["failures"])
    text = rep.study_text_report(summary)
    listed = text.split("CASES THAT DID NOT CONVERGE, by reason\n")[1].split("\n\n")[0].splitlines()
    assert listed == [f"  {len(f['cases'])} failed: {f['message']} — case{'s' if len(f['cases']) > 1 else ''} "
                      + ", ".join(map(str, f["cases"])) for f in doc["failures"]]
    assert "WARNING: no case converged — the study is impossible" in text and "no statistics" in text
    assert "altitude 5 m" in text
    rows = list(csv.DictReader(io.StringIO(rep.study_csv_tables(r, summary)["cases.csv"])))
    assert rows and all(row["status"] == "failed" and "datum" in row["message"] for row in rows)


def test_hinged_block_of_the_report():
    """The report's 5 × 5 block (5 strips of 5 photos, 3 × 3 pattern, 30 %
    side overlap, four corner control points: strips hinged): its free
    motion is named; unconverged cases are not counted; converged ones whose
    σ0 is thousands of times its a-priori value are not said to be covered."""
    config = FlightConfiguration(focal_length=0.153, format_size=0.23, altitude=1500.0, photos_per_strip=5,
                                 strips=5, side_overlap=0.3, grid=3)
    r = run_study(Study(config, ObservationErrors(image_sigma=5e-6, control="corners", fixed_photos=()), cases=4,
                        seed=0), workers=1, progress=False)
    words = r.verdict()
    # sapgo.bundle.weak_geometry: the outer strips rotate about their hinges.
    assert any(t.startswith("weak geometry in ") and "rotation about" in t for t in words)
    if not r.n_converged:
        assert r.headline.startswith("no case converged")
    elif r.sigma0_test().gross:
        assert r.headline.startswith("σ0 is ") and not any(COVERS in t for t in words)
    assert r.n_converged == sum(c.status == "converged" for c in r.cases)
    text = rep.study_text_report(rep.study_summary(r))
    for f in r.failures():
        assert f.message and f.message in text


# ---------------------------------------------------------------------------
# reasons, reports and the command line


def test_reasons_in_text_json_and_csv(normal):
    """Non-converged cases keep their status and message: counted by reason
    in the verdict, listed in the text, in the JSON and in cases.csv."""
    cases = list(normal.cases)
    for k in (3, 7):
        cases[k] = dataclasses.replace(cases[k], status="diverging", message="the cost grew (simulated)")
    cases[5] = dataclasses.replace(cases[5], status="failed", message="the datum of the block is incomplete: "
                                   "rotation about Z is free (simulated)")
    r = dataclasses.replace(normal, cases=cases)
    assert [(f.status, f.message, f.cases) for f in r.failures()] == [
        ("diverging", "the cost grew (simulated)", (3, 7)),
        ("failed", "the datum of the block is incomplete: rotation about Z is free (simulated)", (5,))]
    second = r.verdict()[1]
    assert second.startswith("3 of 30 cases did not converge — 2 diverging: the cost grew (simulated); 1 failed: "
                             "the datum of the block is incomplete: rotation about Z is free (simulated)")
    summary = rep.study_summary(r)
    assert summary["failures"] == [{"status": "diverging", "message": "the cost grew (simulated)", "cases": [3, 7]},
                                   {"status": "failed", "message": "the datum of the block is incomplete: rotation "
                                    "about Z is free (simulated)", "cases": [5]}]
    text = rep.study_text_report(summary)
    assert "  2 diverging: the cost grew (simulated) — cases 3, 7\n" in text
    assert "  1 failed: the datum of the block is incomplete: rotation about Z is free (simulated) — case 5\n" in text
    rows = list(csv.DictReader(io.StringIO(rep.study_csv_tables(r, summary)["cases.csv"])))
    by_case = {int(row["case"]): row["message"] for row in rows}
    assert by_case[5].endswith("(simulated)") and by_case[3] == "the cost grew (simulated)"
    assert by_case[0].startswith("all corrections below")  # the engine's words for converged cases too


def test_sigma0_count_and_stopping_rule_reported(normal):
    summary = rep.study_summary(normal)
    s0 = summary["sigma0_test"]
    assert s0["cases"] == 30 and s0["outside"] == s0["above"] + s0["below"] and s0["confidence"] == 0.95
    assert summary["stopping"] == {"stop": "corrections", "max_iterations": 30, "correction_tol": 1e-3,
                                   "sigma0_rtol": 0.01}
    assert summary["headline"] == summary["verdict"]["words"] == summary["findings"][0]["text"]
    assert [r["text"] for r in summary["verdict"]["reasons"]] == [f["text"] for f in summary["findings"]]
    text = rep.study_text_report(summary)
    assert f"σ0 test: m0/σ0 outside its 95 % χ² interval in {s0['outside']} of 30 converged cases" in text
    assert "stopping rule corrections: every correction below 0.001·σ, at most 30 iterations" in text


def test_millimetre_sigma_print_with_their_digits(normal):
    """Station σ of 0.4–2 mm print with two significant digits, not as 0."""
    summary = rep.study_summary(normal)
    text = rep.study_text_report(summary)
    table = text.split("IN X-COORDINATES OF EXPOSURE STATIONS [m]\n")[1].split("\n\n")[0].splitlines()[2:]
    assert len(table) == 5
    for line, row in zip(table, summary["stations"]):
        station, exp = line.split()[:2]
        assert station == row["station"]
        assert float(exp) == pytest.approx(row["expected_X"], rel=0.06) and float(exp) > 0
        assert len(exp.split(".")[1].lstrip("0")) >= 2  # two significant digits
    centre = text.split("CENTRE PASS POINTS")[1].split("\n\n")[0].splitlines()[2:]
    assert all(float(v) > 0 for line in centre for v in line.split()[2:])


def test_trend_is_one_sided(normal):
    """Slopes far below their predicted σ give p ≈ 1 (no accumulation);
    slopes far above give p ≈ 0."""
    small = rescaled(normal, sigma=10.0).trend()
    large = rescaled(normal, sigma=0.1).trend()
    assert all(t.p_value > 0.99 and t.consistent for t in small)
    assert all(t.p_value < 1e-6 and not t.consistent and t.mean_z2 > 1 for t in large)


def test_no_converged_case_report_and_cli(tmp_path, capsys):
    """The report's crash: no case converges (a cap of 1 iteration; or a start
    perturbation of 5 km and 5°) — the text says so, the JSON is written,
    the command exits 0."""
    manifest = tmp_path / "capped.toml"
    manifest.write_text('[study]\nname = "capped"\ncases = 3\nmax_iterations = 1\n\n'
                        '[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 5\nstrips = 2\n'
                        'relief_m = 20\n\n[errors]\nimage_um = 4\ncontrol = "corners"\ncontrol_m = 0.05\n'
                        'fixed_photos = []\n')
    js, out = tmp_path / "s.json", tmp_path / "out"
    rc = main(["simulate", str(manifest), "--workers", "1", "--no-plots", "--json", str(js), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    doc = json.loads(js.read_text())
    assert doc["converged"] == 0 and doc["headline"].startswith("no case converged: 3 max iterations: ")
    assert doc["stopping"]["max_iterations"] == 1 and doc["coverage_stations"] == []
    assert "WARNING: no case converged" in captured.out and "no statistics" in captured.out
    assert "message" in (out / "cases.csv").read_text().splitlines()[0].split(",")
    # A start far off: whatever the cases do, the report is made.
    far = tmp_path / "far.toml"
    far.write_text(manifest.read_text().replace("max_iterations = 1\n", "")
                   + "\n[start]\nposition_m = 5000\nattitude_deg = 5\n")
    r = run_study(load_study(far), workers=1, progress=False)
    summary = rep.study_summary(r)
    json.loads(to_json(summary))
    assert summary["headline"] in rep.study_text_report(summary)


# ---------------------------------------------------------------------------
# the stopping rule: Study, adjust, manifest


def test_stop_rule_reaches_adjust(monkeypatch):
    seen = []
    real = _study.adjust

    def adjust(block, **kwargs):
        seen.append({k: kwargs[k] for k in ("stop", "max_iterations", "correction_tol", "sigma0_rtol")})
        return real(block, **kwargs)

    monkeypatch.setattr(_study, "adjust", adjust)
    st = close_range(cases=1, stop="wong1974", max_iterations=12, correction_tol=1e-4, sigma0_rtol=0.02)
    case = _study.run_case(st, 0)
    assert seen == [{"stop": "wong1974", "max_iterations": 12, "correction_tol": 1e-4, "sigma0_rtol": 0.02}]
    assert case.status == "converged" and case.sigma0_apriori == pytest.approx(2e-6)
    for bad in ({"stop": "sigma0"}, {"max_iterations": 0}, {"correction_tol": 0.0}, {"sigma0_rtol": -1.0},
                {"correction_tol": math.nan}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            close_range(**bad)


MANIFEST = ('[study]\ncases = 2\n{extra}\n[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\n'
            'photos = 5\n')


def test_manifest_takes_the_stopping_rule(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(MANIFEST.format(extra='stop = "wong1974"\ncorrection_tol = 1e-4\nsigma0_rtol = 0.02\n'
                                          'max_iterations = 7\n'))
    st = load_study(path)
    assert (st.stop, st.correction_tol, st.sigma0_rtol, st.max_iterations) == ("wong1974", 1e-4, 0.02, 7)
    path.write_text(MANIFEST.format(extra=""))
    st = load_study(path)
    assert (st.stop, st.correction_tol, st.sigma0_rtol, st.max_iterations) == ("corrections", 1e-3, 0.01, 30)
    for extra, field in (('stop = "never"', "study.stop"), ("stop = 1", "study.stop"),
                         ("correction_tol = 0", "study.correction_tol"),
                         ('correction_tol = "x"', "study.correction_tol"),
                         ("sigma0_rtol = -0.1", "study.sigma0_rtol"), ("max_iterations = 0", "study.max_iterations")):
        path.write_text(MANIFEST.format(extra=extra))
        with pytest.raises(InputError) as info:
            load_study(path)
        assert info.value.field == field and info.value.file == str(path), (extra, info.value)


def test_impossible_study_exits_2_with_its_report(tmp_path, capsys):
    """No control, no photo fixed: every case fails on the datum. The command
    writes the report and JSON saying why, and exits 2."""
    manifest = tmp_path / "free.toml"
    manifest.write_text('[study]\nname = "free"\ncases = 2\n\n'
                        '[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 4\n\n'
                        '[errors]\nimage_um = 4\nfixed_photos = []\n')
    js = tmp_path / "s.json"
    rc = main(["simulate", str(manifest), "--workers", "1", "--no-plots", "--json", str(js)])
    captured = capsys.readouterr()
    assert rc == 2
    doc = json.loads(js.read_text())
    assert doc["impossible"] is True and "datum" in doc["headline"]
    assert "the study is impossible as configured" in captured.out


def test_cli_stopping_options_reach_the_study(tmp_path, capsys):
    manifest = tmp_path / "capped.toml"
    manifest.write_text('[study]\nname = "opts"\ncases = 2\n\n'
                        '[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 4\n'
                        'relief_m = 20\n\n[errors]\nimage_um = 4\ncontrol = "corners"\ncontrol_m = 0.05\n'
                        'fixed_photos = []\n')
    js = tmp_path / "s.json"
    assert main(["simulate", str(manifest), "--workers", "1", "--no-plots", "--json", str(js),
                 "--stop", "wong1974", "--tolerance", "0.5", "--max-iterations", "7"]) == 0
    capsys.readouterr()
    stopping = json.loads(js.read_text())["stopping"]
    assert stopping["stop"] == "wong1974" and stopping["sigma0_rtol"] == 0.5 and stopping["max_iterations"] == 7
