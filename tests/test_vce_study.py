"""The Apollo question answered by VCE: wrong tracking and attitude weights
recovered, and what that does to σ and coverage (sapgo simulate vce)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.simulate import apollo15_vce_study


@pytest.fixture(scope="module")
def study():
    return apollo15_vce_study(cases=40, seed=3)


def test_the_tracking_factor_is_recovered_within_its_standard_error(study):
    assert study.n_ok >= 38
    rec = {r["group"]: r for r in study.recovery()}
    tr = rec["station positions"]
    assert tr["true"] == pytest.approx(1 / 9)
    # The mean of 40 estimates against the truth, within 3 standard errors of the mean.
    assert abs(tr["mean"] - tr["true"]) < 3 * tr["mean_se"]
    # Förstner's σ is a lower bound, close here: the spread over the cases is
    # within the sampling error of a standard deviation from 40 cases (≈ 11 %)
    # of it, times 3, above it.
    assert 0.75 < tr["spread"] / tr["reported_std"] < 1.35
    im = rec["image coordinates"]
    assert abs(im["mean"] - 1.0) < 3 * im["mean_se"]
    # The attitudes are weakly determined (redundancy share ≈ 5 of 30): their
    # estimate is skewed and Förstner's σ is a lower bound, so even the
    # scaled-χ² interval misses the truth more often than stated (0.84 over
    # 500 cases); the mean is still unbiased.
    at = rec["attitudes"]
    assert at["true"] == pytest.approx(9.0)
    assert at["within_interval"] >= 0.7
    assert abs(at["mean"] - 9.0) < 3 * at["mean_se"]


def test_estimated_weights_give_sigma_that_cover_and_wrong_weights_do_not(study):
    wrong = {c.k: c for c in study.coverage("stations", "wrong")}
    right = {c.k: c for c in study.coverage("stations", "estimated")}
    # With the tracking told 3× worse and the attitudes 3× better than they
    # are, the station σ are too small: 1σ and 2σ coverage are rejected.
    assert not wrong[1.0].consistent and not wrong[2.0].consistent
    assert wrong[2.0].observed < 0.9
    assert right[1.0].consistent and right[2.0].consistent
    known = {c.k: c for c in study.coverage("stations", "true")}
    assert known[1.0].consistent and known[2.0].consistent
    sigma, error = study.rms("stations")
    # Y (across the strip) was most understated; the estimated weights bring
    # its σ within 20 % of the RMS true error.
    assert sigma[0, 1] < 0.7 * error[0, 1]
    assert abs(sigma[1, 1] / error[1, 1] - 1) < 0.2


def test_helmert_and_foerstner_reach_the_same_factors():
    f = apollo15_vce_study(cases=3, seed=1, method="foerstner")
    h = apollo15_vce_study(cases=3, seed=1, method="helmert")
    ok = f.ok & h.ok
    assert ok.sum() >= 2
    np.testing.assert_allclose(f.estimates[ok], h.estimates[ok], rtol=1e-3)
    # Helmert's σ is never below Förstner's (the module text of sapgo.statistics._vce).
    assert np.all(h.stds[ok] >= f.stds[ok] * (1 - 1e-6))


def test_cli_writes_report_cases_and_json(tmp_path):
    out = tmp_path / "vce"
    assert main(["simulate", "vce", "--cases", "3", "--seed", "2", "--out", str(out), "--quiet"]) == 0
    report = (out / "report.txt").read_text()
    assert "variance factors" in report and "station positions" in report
    rows = (out / "vce_cases.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("case,status,image coordinates factor")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "simulate vce" and summary["cases"] == 3
    tr = next(r for r in summary["recovery"] if r["group"] == "station positions")
    assert math.isclose(tr["true"], 1 / 9)


@pytest.mark.parametrize("args", [["--tracking-factor", "0"], ["--attitude-factor", "nan"],
                                  ["--vce-method", "minque"]])
def test_cli_refuses_bad_options(tmp_path, capsys, args):
    out = tmp_path / "x"
    assert main(["simulate", "vce", "--cases", "2", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sapgo: error" in err
    assert not out.exists()


@pytest.mark.parametrize("args", [["--workers", "2"], ["--a-priori"], ["--stop", "wong1974"]])
def test_cli_refuses_options_the_vce_study_does_not_use(tmp_path, capsys, args):
    out = tmp_path / "x"
    assert main(["simulate", "vce", "--cases", "2", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not used by the vce experiment" in err
    assert not out.exists()
