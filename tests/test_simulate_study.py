"""Monte Carlo studies of SAPGO-A on the Apollo 15 strip against the seeds
(Wong 1974, Tables 2–7 and §3.4; Wong 1975), the statistics' own behaviour,
and the `sapgo simulate` command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.simulate import apollo15_study, cantilever_study, control_effectiveness, run_case, run_study

#: Expected RMS errors of stations 2–11 [m], Tables 2, 3, 4 (all controls, σ_V = 0.5 m/s).
TABLE_2_4 = np.array([
    [10, 11, 12, 13, 13, 14, 15, 15, 16, 18],
    [7, 7, 8, 8, 8, 9, 9, 10, 11, 11],
    [6, 8, 9, 9, 10, 11, 11, 12, 14, 16]], dtype=float)


@pytest.fixture(scope="module")
def all_controls():
    return run_study(apollo15_study("all", 0.5, cases=200, seed=1974), workers=1)


@pytest.fixture(scope="module")
def cantilever():
    return run_study(cantilever_study(cases=200, seed=1975), workers=1)


def test_all_controls_expected_rms_agrees_with_tables_2_to_4(all_controls):
    r = all_controls
    assert r.n_converged == 200
    exp = r.expected_rms()[1:, :3].T          # stations 2–11, X Y Z
    rel = exp / TABLE_2_4 - 1
    assert np.all(np.abs(rel.mean(axis=1)) <= 0.25), rel.mean(axis=1)
    assert np.all(np.abs(rel) <= 0.40), rel


def test_all_controls_true_errors_within_3_sigma(all_controls):
    """≥ 99 % of the stations' and of the pass points' true errors within 3σ
    over 200 cases; the 1σ/2σ/3σ fractions agree with Student's t within
    their binomial intervals (σ0 estimated with the redundancy)."""
    for which in ("stations", "points"):
        cov = all_controls.coverage(which)
        assert cov[2].observed >= 0.99
        assert all(c.consistent for c in cov), cov
    assert all(n.consistent for n in all_controls.nees())
    assert all(t.consistent for t in all_controls.trend())
    assert "covers the true errors of every station" in " ".join(all_controls.verdict())


def test_control_effectiveness_reproduces_the_seeds_findings():
    """§3.4: the altimeter mainly improves X, the attitude mainly Y, both
    improve Z; a stereo model's pass points come to about ±7 m in X and Y
    and ±15 m in Z with all controls."""
    ce = control_effectiveness(sigma_v=(0.5,), cases=2)
    alt, att, both = (ce.improvement(c)[0] for c in ("tracking + altimeter", "tracking + attitude", "all"))
    assert alt[0] > 1.5 and alt[1] == pytest.approx(1.0, abs=0.02)          # X, not Y
    assert att[1] > 2.0 and att[0] < 1.2                                    # Y, hardly X
    assert alt[2] > 1.2 and att[2] > 1.2 and both[2] > max(alt[2], att[2])  # both improve Z
    first = ce.model_std[0, ce.combinations.index("all"), 0]
    assert 5 <= first[0] <= 9 and 5 <= first[1] <= 10 and 12 <= first[2] <= 19


def test_cantilever_sigma_grows_with_the_true_errors(cantilever):
    """Photo 1 and station 2's position fixed, nothing else: the true errors
    grow to hundreds of metres along the strip (Tables 5–7). sapgo's
    Gauss–Newton converges in a few iterations with last corrections far
    below σ, and σ grows with the true errors and covers them — unlike the
    seeds' σ of 31–59 m, whose last corrections exceeded σ beyond station 7."""
    r = cantilever
    assert r.n_converged == 200
    exp, true = r.expected_rms()[2:, :3], r.true_rms()[2:, :3]
    assert np.all(np.diff(exp, axis=0) > 0)            # σ grows along the strip
    assert exp[-1, 0] > 150 and true[-1, 0] > 150       # to hundreds of metres
    np.testing.assert_allclose(true / exp, 1.0, atol=0.25)
    assert r.coverage()[2].observed >= 0.99
    assert np.all(r.correction_rms()[2:, :3] < 0.1 * exp)
    assert not r.flagged_fraction().any()
    assert max(c.iterations for c in r.cases) <= 5


def test_sigma_that_fails_is_said_in_words():
    """The same cases with every σ (and covariance) claimed 4× too small: the
    verdict must say σ does not cover, name the stations, and say that
    Wong's test did not fire (the last corrections stay small)."""
    r = run_study(apollo15_study("all", 0.5, cases=40, seed=3, scale="a priori"), workers=1)
    assert "covers the true errors of every station" in r.verdict()[0]
    for c in r.cases:
        c.eo_std /= 4.0
        c.position_cov /= 16.0
    words = " ".join(r.verdict())
    assert "does NOT cover the true errors of stations 2, 3" in words and "fails undetected" in words
    assert not any(n.consistent for n in r.nees())
    assert not any(t.consistent for t in r.trend())


def test_cases_are_pure_functions_of_seed_and_case():
    st = apollo15_study("tracking", 1.0, cases=4, seed=9)
    a, b = run_case(st, 2), run_case(st, 2)
    assert np.array_equal(a.eo_error, b.eo_error) and np.array_equal(a.position_cov, b.position_cov)
    other = run_case(replace(st, cases=10), 2)
    assert np.array_equal(a.eo_error, other.eo_error)
    assert not np.array_equal(a.eo_error, run_case(st, 3).eo_error)


def test_simulate_cli_writes_every_output(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "s.json"
    rc = main(["simulate", "apollo15", "--controls", "tracking+altimeter", "--sigma-v", "1.0", "--cases", "12",
               "--workers", "1", "--out", str(out), "--json", str(js)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "EXPECTED RMS ERROR VS TRUE ERROR IN X-COORDINATES OF EXPOSURE STATIONS" in text
    assert "tracking σ_V ±1 m/s" in text and "altimeter ±3 m" in text and "attitude" not in text.split("\n")[4]
    names = {p.name for p in out.iterdir()}
    assert {"report.txt", "stations.csv", "centre_points.csv", "cases.csv", "cases_points.csv", "summary.json",
            "stations.png", "centre_points.png", "normalized_errors.png", "iterations.png"} <= names
    doc = json.loads(js.read_text())
    assert doc["cases"] == 12 and doc["converged"] == 12 and len(doc["stations"]) == 11
    assert doc["errors"]["tracking"]["sigma_v"] == 1.0 and doc["errors"]["attitude_sigma_arcsec"] is None
    rows = (out / "cases.csv").read_text().splitlines()
    assert len(rows) == 1 + 12 * 11 * 6
    assert len((out / "cases_points.csv").read_text().splitlines()) == 1 + 12 * 105 * 3


def test_simulate_cli_study_manifest_and_bad_input(tmp_path, capsys):
    good = tmp_path / "study.toml"
    good.write_text('[study]\nname = "two strips"\ncases = 3\n\n'
                    '[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 5\nstrips = 2\n'
                    'relief_m = 20\n\n[errors]\nimage_um = 4\ncontrol = "corners"\ncontrol_m = 0.05\n'
                    'fixed_photos = []\n')
    rc = main(["simulate", str(good), "--workers", "1", "--no-plots", "--json", str(tmp_path / "j.json")])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "j.json").read_text())
    assert doc["study"] == "two strips" and doc["configuration"]["photos"] == 10 and doc["converged"] == 3
    capsys.readouterr()
    for text, field in (("[flight]\nfocal_length_mm = -1\nformat_mm = 230\naltitude_km = 1.5\nphotos = 5\n",
                         "flight.focal_length_mm"),
                        ("[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 5\n"
                         "forward_overlap = 1.2\n", "flight"),
                        ("[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\nphotos = 5\n"
                         "[errors]\ntracking_m = 1\nwind = 3\n", "errors"),
                        ("[flight]\nfocal_length_mm = 153\nformat_mm = 230\naltitude_km = 1.5\n", "flight.photos")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        out = tmp_path / "nothing"
        assert main(["simulate", str(bad), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "bad.toml" in err and field in err, err
        assert not out.exists()
    assert main(["simulate", "apollo15", "--cases", "0"]) == 2
    assert "--cases" in capsys.readouterr().err


def test_weighting_tracking_as_independent_when_the_orbit_shares_one_velocity_error():
    """Errors from one velocity error shared along the orbit, weighted with
    the seeds' independent per-station σ: σ fails, the trend test sees the
    systematic drift, and the report says Wong's test stayed silent."""
    r = run_study(apollo15_study("all", 0.5, cases=40, seed=4, truth_correlation="velocity"), workers=1)
    assert r.study.errors.tracking.correlation == "independent"
    assert r.study.errors.tracking_truth.correlation == "velocity"
    assert r.coverage()[2].observed < 0.9
    assert not any(t.consistent for t in r.trend()[:2])
    words = " ".join(r.verdict())
    assert "does NOT cover" in words and "fails undetected" in words
    matched = run_study(apollo15_study("all", 0.5, cases=40, seed=4, correlation="velocity"), workers=1)
    assert matched.coverage()[2].observed >= 0.99
