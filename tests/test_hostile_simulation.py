"""Hostile input to the simulation commands (``sapgo simulate``,
``sapgo threed-simulate``, simulated calibrations): the defects a fuzzing run
found, each with its oracle.

The oracle of the command line: exit 0 with finite, consistent results and a
truthful verdict, or exit 2 with exactly one line on standard error,
``sapgo: error: FILE, field 'KEY': ...``, naming the manifest and the key —
never a traceback, a hang, a MemoryError, or "σ covers" on numbers that are
not finite. Bounds are stated in the message ("at most N").

Every study here is tiny (a close-range strip of four photos, two cases, one
worker, no plots) or fails while the manifest is read.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.errors import InputError
from sapgo.io import simulation_report as rep
from sapgo.io.report import to_json
from sapgo.io.study_project import load_study
from sapgo.simulate import (Approximations, FlightConfiguration, ObservationErrors, Study, TrackingModel,
                            apollo15_study, run_study)
from sapgo.simulate import _study

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NONFINITE = re.compile(r"(?<![\w.])(nan|inf|-inf|infinity)(?![\w.])", re.IGNORECASE)

#: A small study: a close-range strip of four photos, corner control ±5 cm.
BASE = {
    "study": {"name": '"hostile"', "cases": "2", "seed": "0"},
    "flight": {"focal_length_mm": "153", "format_mm": "230", "altitude_km": "1.5", "photos": "4",
               "relief_m": "20"},
    "errors": {"image_um": "4", "control": '"corners"', "control_m": "0.05", "fixed_photos": "[]"},
}

#: A 4000-digit integer: TOML reads it (Python's limit is 4300 digits), but
#: str() of it is near that limit and no message may print it.
HUGE = "9" * 4000


def manifest(tmp_path: Path, name: str = "study.toml", **changes: dict[str, str | None]) -> Path:
    """BASE with ``changes`` per section (a key set to None is removed), as a file."""
    doc = {s: dict(kv) for s, kv in BASE.items()}
    for sec, kv in changes.items():
        doc.setdefault(sec, {})
        for k, v in kv.items():
            if v is None:
                doc[sec].pop(k, None)
            else:
                doc[sec][k] = v
    path = tmp_path / name
    path.write_text("\n".join(f"[{s}]\n" + "".join(f"{k} = {v}\n" for k, v in kv.items()) for s, kv in doc.items()),
                    encoding="utf-8")
    return path


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def simulate(path: Path, capsys, *opts: str) -> tuple[int, str, str]:
    return run(["simulate", path, "--workers", "1", "--no-plots", *opts], capsys)


def assert_one_line(rc: int, err: str, path: Path | None, field: str | None, *says: str) -> str:
    """Exit 2 and exactly one line ``sapgo: error: ...`` naming the file and the key."""
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sapgo: error: "), err
    if path is not None:
        assert str(path) in lines[0], lines[0]
    if field is not None:
        assert f"field '{field}'" in lines[0], lines[0]
    for s in says:
        assert s in lines[0], (s, lines[0])
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------
# 1. σ of 10⁷ m, and σ whose square overflows


def test_control_sigma_far_beyond_the_block_is_refused_naming_the_bound(tmp_path, capsys):
    """10⁷ m of control σ on a block of 4.5 km: more than 10³ block sizes."""
    path = manifest(tmp_path, errors={"control_m": "1e7"})
    rc, out, err = simulate(path, capsys)
    assert_one_line(rc, err, path, "errors.control_m", "1000×", "at most")
    assert out == ""


@pytest.mark.parametrize("key, value", [("control_m", "1e308"), ("control_m", "1e-308"), ("tracking_m", "1e200"),
                                        ("altimeter_m", "1e-200"), ("image_um", "1e308")])
def test_sigma_whose_square_is_not_a_normal_float_is_refused(tmp_path, capsys, key, value):
    path = manifest(tmp_path, errors={key: value})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, f"errors.{key}")


def test_control_sigma_of_1e7_on_the_apollo_strip_is_reported_honestly(tmp_path, capsys):
    """On the 787 km Apollo strip 10⁷ m is within the bound: the cases run,
    do not converge (or fail), and the report says so — no traceback, no
    statistics, verdict "not reliable", JSON finite."""
    text = (EXAMPLES / "simulation" / "apollo15_ground_control.toml").read_text(encoding="utf-8")
    path = tmp_path / "apollo_1e7.toml"
    path.write_text(text.replace("control_m = 10\n", "control_m = 1e7\n"), encoding="utf-8")
    js = tmp_path / "s.json"
    rc, out, err = simulate(path, capsys, "--cases", "2", "--json", js)
    assert rc in (0, 2) and "Traceback" not in err
    doc = json.loads(js.read_text(encoding="utf-8"))
    assert doc["verdict"]["level"] == "not reliable"
    assert "covers" not in doc["headline"]
    assert rc == 0 or doc["impossible"]
    assert not NONFINITE.search(js.read_text(encoding="utf-8"))


def test_sigma_v_that_overflows_its_square_is_a_one_line_error(tmp_path, capsys):
    """The fuzzer's traceback: ``--sigma-v 1e300`` squared in the tracking
    model (OverflowError); the model now bounds σ_V by the orbital speed."""
    rc, _, err = run(["simulate", "apollo15", "--cases", "2", "--workers", "1", "--no-plots", "--sigma-v", "1e300"],
                     capsys)
    assert_one_line(rc, err, None, None, "sigma_v", "at most 1600")
    path = manifest(tmp_path, errors={"tracking_sigma_v": "1e300"})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, "errors.tracking_sigma_v", "at most")
    for bad in (1e300, math.nan, -1.0, "1", 10 ** 400, True):
        with pytest.raises(InputError, match="sigma_v"):
            TrackingModel(bad)


def test_sigma0_beyond_any_interval_does_not_overflow_the_test(normal):
    """m0/σ0 of 10²⁰⁰ (r² overflows a float): counted above the interval, the
    headline says σ0 is off, nothing raises."""
    r = rescaled(normal, sigma0=1e200)
    s0 = r.sigma0_test()
    assert s0.above == s0.cases == normal.n_converged and s0.gross
    assert re.match(r"σ0 is [0-9.]+e\+(199|200)× the a-priori value", r.headline)


# ---------------------------------------------------------------------------
# 2. sizes: flight pattern, photos, strips, points, cases


@pytest.mark.parametrize("section, key, value, field, says", [
    ("flight", "photos", "1000000", "flight.photos", "from 1 to 200"),
    ("flight", "strips", "1000000", "flight.strips", "from 1 to 200"),
    ("flight", "pattern", "1000000", "flight.pattern", "from 2 to 50"),
    ("flight", "photos", "1", "flight.photos", "at least two"),
    ("flight", "photos", "0", "flight.photos", "from 1 to 200"),
    ("flight", "pattern", "1", "flight.pattern", "from 2 to 50"),
    ("flight", "forward_overlap", "0.999999999999", "flight.forward_overlap", "0.95"),
    ("flight", "focal_length_mm", "1e-300", "flight.focal_length_mm", "between"),
    ("flight", "altitude_km", "1e300", "flight.altitude_km", "between"),
    ("flight", "relief_m", "1e6", "flight.relief_m", "at most 500"),
    ("flight", "radius_km", "1e300", "flight.radius_km", None),
    ("study", "cases", "1000000", "study.cases", "at most"),
    ("study", "cases", "10000000", "study.cases", "from 1 to 1000000"),
    ("study", "max_iterations", "1000000", "study.max_iterations", "from 1 to 10000"),
    ("study", "correction_tol", "1e308", "study.correction_tol", "between 1e-12 and 1"),
    ("study", "sigma0_rtol", "1e-308", "study.sigma0_rtol", "between 1e-12 and 1"),
])
def test_absurd_sizes_are_refused_at_the_manifest(tmp_path, capsys, section, key, value, field, says):
    """Before: IndexError, MemoryError (16 TiB for a 10⁶ pattern), a
    ZeroDivisionError (an overlap that rounds the base to no spacing), or a
    run without end. Now one line, with the bound."""
    path = manifest(tmp_path, **{section: {key: value}})
    rc, out, err = simulate(path, capsys)
    assert_one_line(rc, err, path, field, *([says] if says else []))
    assert out == ""


def test_block_bounds_compound(tmp_path, capsys):
    """Each count within its bound, their product not: 100 photos × 3 strips,
    and 100 photos of a 50 × 50 pattern."""
    path = manifest(tmp_path, flight={"photos": "100", "strips": "3"})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, "flight.photos", "300 photos; at most 200")
    path = manifest(tmp_path, flight={"photos": "100", "pattern": "50"})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, "flight.pattern", "at most 100000")


def test_cases_on_the_command_line_meet_the_memory_bound(capsys):
    """--cases replaces the study's cases; the bound of the kept results
    (2 GiB) applies to it too, as a one-line error."""
    rc, _, err = run(["simulate", "apollo15", "--cases", "1000000", "--workers", "1", "--no-plots"], capsys)
    assert_one_line(rc, err, None, None, "GB of results", "at most")


def test_ids_not_in_the_block_fail_at_the_manifest(tmp_path, capsys):
    """A control point or a fixed photo the block lacks used to fail when the
    cases ran, naming no key; a table where six booleans belong used to hold
    the whole photo silently."""
    for changes, field in (({"control": '["P999"]'}, "errors.control"),
                           ({"fixed_photos": '["99"]'}, "errors.fixed_photos"),
                           ({"fixed_photos": "[{a = 1}]"}, "errors.fixed_photos"),
                           ({"fixed_components": '{ "2" = { a = 1 } }'}, "errors.fixed_components"),
                           ({"fixed_components": '{ "2" = [1, 1, 1, 0, 0, 0] }'}, "errors.fixed_components"),
                           ({"tracking_sigma_v": "0.5", "tracking_correlation": "5"}, "errors.tracking_correlation")):
        path = manifest(tmp_path, errors=changes)
        rc, _, err = simulate(path, capsys)
        assert_one_line(rc, err, path, field)


@pytest.mark.parametrize("key, value, field, says", [
    ("attitude_arcsec", "1e7", "errors.attitude_arcsec", "at most 1 rad"),
    ("altimeter_m", "1e6", "errors.altimeter_m", "a tenth of the flying height"),
    ("image_um", "1e6", "errors.image_um", "0.1× the format side"),
    ("tracking_m", "1e-12", "errors.tracking_m", "at least"),
])
def test_sigma_out_of_proportion_is_refused(tmp_path, capsys, key, value, field, says):
    path = manifest(tmp_path, errors={key: value})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, field, says)


@pytest.mark.parametrize("key, value, field", [("position_m", "1e308", "start.position_m"),
                                               ("point_m", "1e9", "start.point_m"),
                                               ("attitude_deg", "1e300", "start.attitude_deg")])
def test_start_perturbation_far_off_is_refused(tmp_path, capsys, key, value, field):
    path = manifest(tmp_path, start={key: value})
    rc, _, err = simulate(path, capsys)
    assert_one_line(rc, err, path, field, "at most")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-1", '"x"', "[1]", "{ a = 1 }", "true"])
@pytest.mark.parametrize("section, key", [("flight", "focal_length_mm"), ("flight", "altitude_km"),
                                          ("flight", "photos"), ("flight", "pattern"), ("flight", "relief_m"),
                                          ("errors", "image_um"), ("errors", "control_m"),
                                          ("study", "cases"), ("study", "seed"), ("start", "position_m")])
def test_every_hostile_value_is_one_line(tmp_path, capsys, section, key, value):
    """nan, inf, 0, negatives and wrong types in every numeric field: one
    line naming the key (0 is a legal seed and relief, and a legal start)."""
    path = manifest(tmp_path, **{section: {key: value}})
    rc, out, err = simulate(path, capsys)
    if rc == 0:
        assert value in ("0",) and key in ("seed", "relief_m", "position_m"), (key, value)
        return
    assert_one_line(rc, err, path, f"{section}.{key}")


# ---------------------------------------------------------------------------
# 3. seeds and huge integers


@pytest.mark.parametrize("section", ["study", "flight"])
@pytest.mark.parametrize("value, says", [("-1", "from 0 to"), ("9223372036854775808", "from 0 to"),
                                         (HUGE, "digits")])
def test_bad_seeds_are_one_line(tmp_path, capsys, section, value, says):
    """NumPy's default_rng rejects negative seeds; 2⁶³ and beyond are past
    the command line's --seed; a 4000-digit seed is named by its length."""
    path = manifest(tmp_path, **{section: {"seed": value}})
    rc, _, err = simulate(path, capsys)
    line = assert_one_line(rc, err, path, f"{section}.seed", says)
    assert len(line) < 400


@pytest.mark.parametrize("section, key", [("study", "cases"), ("study", "max_iterations"), ("flight", "photos"),
                                          ("flight", "pattern"), ("errors", "control_m"), ("errors", "image_um"),
                                          ("flight", "altitude_km"), ("start", "point_m")])
def test_huge_integers_survive_every_conversion(tmp_path, capsys, section, key):
    path = manifest(tmp_path, **{section: {key: HUGE}})
    rc, _, err = simulate(path, capsys)
    line = assert_one_line(rc, err, path, f"{section}.{key}", "digits")
    assert len(line) < 400 and "9999999999" not in line


def test_integer_beyond_pythons_conversion_limit(tmp_path, capsys):
    """A 5000-digit literal: tomllib itself cannot convert it (Python's
    4300-digit limit); the manifest reader says so in one line."""
    path = manifest(tmp_path, study={"seed": "9" * 5000})
    rc, _, err = simulate(path, capsys)
    line = assert_one_line(rc, err, path, None, "not valid TOML")
    assert len(line) < 400
    path = threed_setup(tmp_path, seed="9" * 5000)
    rc, _, err = run(["threed-simulate", path], capsys)
    assert len(assert_one_line(rc, err, path, None, "not valid TOML")) < 400


def test_huge_seed_and_cases_in_the_library():
    """Study itself refuses what the manifest would (the command line
    replaces cases and seed after reading it)."""
    st = apollo15_study(cases=2)
    for changes, match in (({"seed": -1}, "seed"), ({"seed": 10 ** 4000}, "digits"), ({"cases": 0}, "cases"),
                           ({"max_iterations": 10 ** 6}, "max_iterations"), ({"cases": 2.5}, "integer")):
        with pytest.raises(InputError, match=match):
            dataclasses.replace(st, **changes)


# ---------------------------------------------------------------------------
# 4. non-finite results: the verdict must not judge them


def close_range(**study) -> Study:
    config = FlightConfiguration(focal_length=0.024, format_size=0.036, altitude=5.0, photos_per_strip=4,
                                 grid=5, relief_sigma=0.2)
    kw = {"cases": 4, "seed": 1, "approximations": Approximations(position_sigma=0.05, attitude_sigma=2e-3),
          "name": "close-range strip", **study}
    return Study(config, ObservationErrors(image_sigma=2e-6, control="corners", fixed_photos=()), **kw)


@pytest.fixture(scope="module")
def normal():
    return run_study(close_range(), workers=1, progress=False)


def rescaled(result, sigma: float = 1.0, sigma0: float = 1.0, error: float = 1.0):
    """The same cases with σ, σ0 and true errors scaled (inf and NaN allowed)."""
    with np.errstate(all="ignore"):
        cases = [dataclasses.replace(c, sigma0=c.sigma0 * sigma0, eo_std=c.eo_std * sigma,
                                     point_std=c.point_std * sigma, position_cov=c.position_cov * sigma * sigma,
                                     eo_error=c.eo_error * error, point_error=c.point_error * error)
                 for c in result.cases]
    return dataclasses.replace(result, cases=cases)


@pytest.mark.parametrize("changes", [{"sigma": math.inf}, {"error": math.nan}, {"sigma0": math.inf},
                                     {"sigma": 1e200, "error": 1e200}],
                         ids=["sigma-inf", "error-nan", "sigma0-inf", "covariance-overflows"])
def test_nonfinite_converged_cases_are_not_judged(normal, changes):
    """σ inf, true errors NaN, σ0 inf, or σ so large its covariance
    overflows: the headline says so, no "σ covers", verdict "not
    reliable"; the report prints no nan or inf, the JSON is finite."""
    assert "covers" in normal.headline
    r = rescaled(normal, **changes)
    assert r.nonfinite_cases()
    f = r.findings()
    assert f[0].level == "warning" and "not finite" in f[0].text and "not judged" in f[0].text
    assert not any("covers" in x.text for x in f)
    summary = rep.study_summary(r)
    assert summary["verdict"]["level"] == "not reliable" and not summary["verdict"]["reliable"]
    text = rep.study_text_report(summary)
    assert not NONFINITE.search(text), [ln for ln in text.splitlines() if NONFINITE.search(ln)]
    assert "no statistics" in text
    json.loads(to_json(summary))


def test_sigma_beyond_the_block_or_below_its_rounding_is_not_judged(normal):
    """σ and true errors scaled together still "cover" each other — at 10⁷
    block sizes, or at 10⁻²⁹⁷ m, that says nothing."""
    for scale, words in ((1e7, "do not determine the block"), (1e-300, "finer than the rounding")):
        r = rescaled(normal, sigma=scale, error=scale)
        assert not r.nonfinite_cases()
        assert words in r.headline and r.findings()[0].level == "warning"
        assert not any("covers" in f.text for f in r.findings())


def test_a_case_whose_numbers_overflow_is_not_counted_as_converged(monkeypatch):
    """run_case gives a converged case with inf σ the status "non-finite":
    it is reported by reason and left out of the statistics."""
    from sapgo.simulate import _dtagen
    real = _dtagen.SimulatedBlock.standard_errors

    def overflowed(self, result):
        eo, pts = real(self, result)
        return np.where(eo > 0, np.inf, eo), pts

    monkeypatch.setattr(_dtagen.SimulatedBlock, "standard_errors", overflowed)
    case = _study.run_case(close_range(cases=1), 0)
    assert case.status == "non-finite" and "not finite" in case.message and "σ" in case.message
    r = _study.StudyResult(close_range(cases=1), _study._truth(close_range().config), [case])
    assert r.n_converged == 0 and r.headline.startswith("no case converged: 1 non-finite")


def test_nonfinite_study_through_the_command_line(tmp_path, capsys, monkeypatch):
    """The same overflow in a real run of `sapgo simulate`: exit 0, the
    report and JSON say no case converged, nothing non-finite is printed."""
    from sapgo.simulate import _dtagen
    real = _dtagen.SimulatedBlock.standard_errors
    monkeypatch.setattr(_dtagen.SimulatedBlock, "standard_errors",
                        lambda self, result: (np.where(real(self, result)[0] > 0, np.inf, 0.0),
                                              real(self, result)[1]))
    path = manifest(tmp_path)
    js = tmp_path / "s.json"
    rc, out, err = simulate(path, capsys, "--json", js)
    assert rc == 0, err
    doc = json.loads(js.read_text(encoding="utf-8"))
    assert doc["converged"] == 0 and doc["verdict"]["level"] == "not reliable"
    assert "non-finite" in doc["headline"] and not NONFINITE.search(out)


# ---------------------------------------------------------------------------
# threed-simulate


THREED = """title = "hostile"
[units]
model = "m"
ground = "m"
angles = "deg"
[simulation]
grid = {grid}
extent = {extent}
scale = 1.0
cases = {cases}
seed = {seed}
[model]
sigma = [0.1, 0.1, 0.1]
[ground]
sigma = {ground}
"""


def threed_setup(tmp_path: Path, grid="[5, 5]", extent="[125000.0, 125000.0]", cases="2", seed="1975",
                 ground="[10.0, 10.0, 10.0]") -> Path:
    path = tmp_path / "sim.toml"
    path.write_text(THREED.format(grid=grid, extent=extent, cases=cases, seed=seed, ground=ground), encoding="utf-8")
    return path


@pytest.mark.parametrize("changes, field, says", [
    ({"grid": "[1000000, 5]"}, "simulation.grid", "from 2 to 100"),
    ({"grid": "[1, 5]"}, "simulation.grid", "from 2 to 100"),
    ({"grid": f"[{HUGE}, 5]"}, "simulation.grid", "digits"),
    ({"cases": "10000000"}, "simulation.cases", "from 1 to 1000000"),
    ({"seed": "-1"}, "simulation.seed", "from 0 to"),
    ({"seed": HUGE}, "simulation.seed", "digits"),
    ({"extent": "[1e7, 5.0]"}, "simulation.extent", "collinear"),
    ({"extent": "[1e300, 1e300]"}, "simulation.extent", "at most"),
    ({"ground": "[1e9, 1.0, 1.0]"}, "ground.sigma", "at most"),
])
def test_threed_simulate_bounds(tmp_path, capsys, changes, field, says):
    path = threed_setup(tmp_path, **changes)
    rc, out, err = run(["threed-simulate", path], capsys)
    line = assert_one_line(rc, err, path, field, says)
    assert out == "" and len(line) < 400


def test_threed_simulate_without_a_converged_case_prints_no_nan(tmp_path, capsys):
    """Ground σ of 10⁶ m on 125 km: within the bound, every case diverges.
    The report says there are no statistics and prints "–", not nan."""
    path = threed_setup(tmp_path, ground="1e6")
    js = tmp_path / "s.json"
    rc, out, err = run(["threed-simulate", path, "--json", js], capsys)
    assert not NONFINITE.search(out), [ln for ln in out.splitlines() if NONFINITE.search(ln)]
    doc = json.loads(js.read_text(encoding="utf-8"))
    if doc["converged"] == 0:
        # Impossible as configured: exit 2, one line, the report and JSON written.
        assert rc == 2 and err.count("\n") == 1 and "no case converged" in err
        assert "no case converged" in out and doc["sigma0_mean"] is None
    else:
        assert rc == 0, err


def test_threed_simulate_library_entry_is_checked():
    from sapgo.threed import simulate as threed_simulate
    ground = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [100.0, 100.0, 1.0]])
    ok = dict(ground_cov=None, model_cov=np.array([0.1, 0.1, 0.1]), scale=1.0)
    for bad, match in (({"cases": 0}, "cases"), ({"cases": 10 ** 7}, "cases"), ({"seed": -1}, "seed"),
                       ({"scale": math.inf}, "scale"), ({"scale": 1e300}, "scale"),
                       ({"rotation": (math.nan, 0, 0)}, "rotation"),
                       ({"model_cov": np.array([math.inf, 1, 1])}, "model covariance")):
        with pytest.raises(InputError, match=match):
            threed_simulate(ground, **{**ok, **bad})


# ---------------------------------------------------------------------------
# simulated calibration


@pytest.mark.parametrize("changes, field", [
    ({"cases": 0}, "cases"), ({"cases": 10 ** 7}, "cases"), ({"seed": -1}, "seed"), ({"seed": 10 ** 4000}, "seed"),
    ({"grid": (10 ** 6, 2)}, "grid"), ({"grid": (1, 2)}, "grid"), ({"angle_sigma": math.nan}, "angle_sigma"),
    ({"angle_sigma": 1e300}, "angle_sigma"), ({"reseau_sigma": 1e-300}, "reseau_sigma"),
    ({"reseau_sigma": 1.0}, "reseau_sigma"), ({"f": 1e300}, "f"), ({"field_of_view": math.pi}, "field_of_view"),
    ({"reseau": np.zeros((2, 2))}, "reseau"), ({"principal_point": (math.inf, 0.0)}, "principal_point"),
    ({"distortion": ("k1",), "distortion_truth": (1.0, 2.0)}, "distortion_truth"),
])
def test_simulated_calibration_entry_is_checked(changes, field):
    from sapgo.calibrate import simulate_calibration
    with pytest.raises(InputError) as info:
        simulate_calibration(**{"cases": 2, **changes})
    assert info.value.field == field and len(str(info.value)) < 300


def test_simulated_calibration_without_a_converged_case_is_silent():
    """No case converged (a cap of one iteration): the coverage fractions are
    NaN, without NumPy's "mean of empty slice" warning."""
    from sapgo.calibrate import simulate_calibration
    sim = simulate_calibration(cases=2, max_iterations=1)
    assert not sim.converged.any()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.all(np.isnan(sim.within())) and math.isnan(sim.all_within())


def test_load_study_keeps_good_manifests(tmp_path):
    """The bounds refuse nothing the examples and the seeds use."""
    st = load_study(EXAMPLES / "simulation" / "apollo15_ground_control.toml")
    assert st.cases == 200 and st.config.n_photos == 11
    st = load_study(manifest(tmp_path, study={"seed": "9223372036854775807"}, start={"position_m": "0"}))
    assert st.seed == 2 ** 63 - 1
