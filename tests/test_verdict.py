"""The verdict ladder: every rung made to fail by a case built for it.

A verdict line is a claim; each test here builds data where one claim is
false (not converged, σ0 not estimable, σ0 far from its a-priori value, a
last correction above σ, a near-singular system) and checks that no report
says "converged" or "reliable" for it — and that a correct adjustment is not
a false alarm.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import ObservationGroup, Problem, solve, verdict

ROOT = Path(__file__).resolve().parents[1]
QUAD = ROOT / "examples" / "network" / "quadrilateral.dat"


# -- networks built for the purpose -------------------------------------------------------

def _blunder_network(tmp_path: Path, blunder: float = 2.0) -> Path:
    """The example quadrilateral plus point W, 20 m from A and 1° off the line
    A→B, observed by three distances (from A, B, E), the one from A carrying
    a blunder. Gauss–Newton then converges linearly: σ0 settles after two
    iterations while the corrections still move W by millimetres."""
    A, B, E = np.array([1000.0, 1000.0]), np.array([1850.0, 1120.0]), np.array([1400.0, 1450.0])
    u = (B - A) / np.linalg.norm(B - A)
    W = A + 20.0 * (math.cos(math.radians(1.0)) * u + math.sin(math.radians(1.0)) * np.array([-u[1], u[0]]))
    d = lambda p: float(np.hypot(*(p - W)))  # noqa: E731
    text = QUAD.read_text(encoding="utf-8")
    text = text.replace("E 1400.32 1449.85", f"E 1400.32 1449.85\nW {W[0] + 0.3:.3f} {W[1] - 0.3:.3f}")
    text = text.replace("A C 1213.7965 0.005\n", f"A C 1213.7965 0.005\nA W {d(A) + blunder:.4f} 0.005\n"
                        f"B W {d(B):.4f} 0.005\nE W {d(E):.4f} 0.005\n")
    path = tmp_path / "blunder.dat"
    path.write_text(text, encoding="utf-8")
    return path


def _run(args: list[str], tmp_path: Path, capsys) -> tuple[int, str, dict]:
    js = tmp_path / "out.json"
    rc = main(args + ["--json", str(js)])
    printed = capsys.readouterr().out
    return rc, printed, json.loads(js.read_text()) if js.exists() else {}


def _headline(printed: str) -> str:
    return next(line for line in printed.splitlines() if line.startswith("VERDICT: "))


def test_blunder_network_default_rule_reaches_the_solution(tmp_path, capsys):
    net = read_krumm(_blunder_network(tmp_path))
    ref = solve(krumm_problem(net), correction_tol=1e-10, max_iterations=500)
    assert ref.converged
    seeds = solve(krumm_problem(net), stop="wong1974")
    default = solve(krumm_problem(net))
    # The seeds' rule fires while W is still millimetres off, with a last
    # correction above its a priori σ; the default reaches the solution to far
    # below the 0.1 mm a network listing prints.
    assert seeds.converged and "wong1974" in seeds.message
    assert np.abs(seeds.values["points"] - ref.values["points"]).max() > 1e-3
    assert seeds.history[-1].max_correction_ratio > 1
    assert default.converged and default.iterations > seeds.iterations
    assert np.abs(default.values["points"] - ref.values["points"]).max() < 1e-5
    for res in (seeds, default):
        v = res.verdict()
        assert v.level == "not reliable" and not v.reliable
        assert "model or data error: σ0 is" in v.words and "A→W" in v.words
        assert [r.rung for r in v.failed()] == ["sigma0"]

    rc, printed, doc = _run(["network", str(tmp_path / "blunder.dat")], tmp_path, capsys)
    assert rc == 0 and _headline(printed).startswith("VERDICT: σ NOT reliable: model or data error: σ0 is 81")
    assert "σ reliable" not in printed
    assert doc["verdict"]["level"] == "not reliable" and doc["status"] == "converged"
    rc, printed, doc = _run(["network", str(tmp_path / "blunder.dat"), "--stop", "wong1974"], tmp_path, capsys)
    assert rc == 0 and "the seeds' rule, wong1974" in printed


def test_iteration_cap_is_not_converged(tmp_path, capsys):
    rc, printed, doc = _run(["network", str(_blunder_network(tmp_path)), "--max-iterations", "2"], tmp_path, capsys)
    assert rc == 0 and doc["status"] == "max_iterations" and doc["converged"] is False
    head = _headline(printed)
    assert head.startswith("VERDICT: σ NOT reliable: not converged (stopped at the iteration cap)")
    assert "not converged: stopped at the iteration limit (2)" in printed
    assert "σ reliable" not in printed and "converged: all corrections" not in printed
    # A tolerance the iteration does not reach within the cap: never "converged".
    rc, printed, doc = _run(["network", str(tmp_path / "blunder.dat"), "--tolerance", "1e-9", "--max-iterations", "5"],
                            tmp_path, capsys)
    assert doc["status"] == "max_iterations" and doc["verdict"]["level"] == "not reliable"


def test_redundancy_zero_says_sigma0_not_estimable(tmp_path, capsys):
    """C fixed by exactly two distances from the fixed A and B: nothing to estimate σ0 from."""
    text = ("[Project]\nexactly determined\n[Coordinates]\nA 0 0\nB 100 0\nC 50.3 79.8\n[Datum]\nfix xA yA xB yB\n"
            "[Sigma0]\n1\n[Distances]\nA C 94.3398 0.005\nB C 94.3398 0.005\n")
    path = tmp_path / "exact.dat"
    path.write_text(text, encoding="utf-8")
    rc, printed, doc = _run(["network", str(path)], tmp_path, capsys)
    assert rc == 0 and doc["redundancy"] == 0 and doc["converged"] is True
    v = doc["verdict"]
    assert v["level"] == "caution" and not v["reliable"]
    assert "σ0 not estimable (redundancy 0): σ are a priori only" in v["words"]
    assert "σ reliable" not in printed and _headline(printed).startswith("VERDICT: σ usable with caution")
    assert [r["rung"] for r in v["reasons"] if not r["passed"]] == ["redundancy"]


def test_truncated_number_is_a_model_or_data_error(tmp_path, capsys):
    """A file cut in the middle of the number 1213.7965: the 12 that is left
    is read as a distance; the verdict must not call that reliable."""
    text = QUAD.read_text(encoding="utf-8")
    path = tmp_path / "cut.dat"
    path.write_text(text[:text.index("A C 1213.7965") + len("A C 12")], encoding="utf-8")
    rc, printed, doc = _run(["network", str(path)], tmp_path, capsys)
    assert rc == 0 and doc["verdict"]["level"] == "not reliable"
    assert "σ reliable" not in printed
    failed = {r["rung"]: r["text"] for r in doc["verdict"]["reasons"] if not r["passed"]}
    assert "model or data error: σ0 is" in failed["sigma0"] and "A→C" in failed["sigma0"].split(";")[1]


def test_correct_network_is_not_a_false_alarm(tmp_path, capsys):
    rc, printed, doc = _run(["network", str(QUAD)], tmp_path, capsys)
    assert rc == 0 and doc["verdict"]["level"] == "reliable" and doc["verdict"]["reliable"]
    lines = printed.splitlines()
    assert lines[4].startswith("VERDICT: σ reliable: converged (all corrections below 0.001·σ")
    assert [r["rung"] for r in doc["verdict"]["reasons"]] == ["convergence", "redundancy", "sigma0", "wong",
                                                              "geometry"]


# -- the engine alone -----------------------------------------------------------------------

def _line_fit(n: int = 30, sigma_stated: float = 0.1, sigma_true: float = 0.1, slope_col=None, seed: int = 0):
    """y = a + b·t (+ c·slope_col) observed with σ_true, weighted by σ_stated."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    cols = [np.ones(n), t] + ([] if slope_col is None else [slope_col(t)])
    X = np.stack(cols, axis=1)
    y = X @ np.arange(1.0, X.shape[1] + 1) + rng.normal(0.0, sigma_true, n)
    m = X.shape[1]

    def model(p):  # p: (n, m), every observation reads the one block
        return np.sum(X * p, axis=1, keepdims=True), [X[:, None, :].copy()]

    prob = Problem(sigma0=1.0)
    prob.add_parameters("p", np.zeros((1, m)), ids=["line"], components=tuple(f"c{k}" for k in range(m)))
    prob.add_observations(ObservationGroup("y", y, np.full((n, 1, 1), sigma_stated ** 2), [("p", np.zeros(n, int))],
                                           model, [str(i) for i in range(n)], ("y",)))
    return prob, y


def test_engine_correct_fit_is_reliable():
    res = solve(_line_fit()[0])
    v = verdict(res)
    assert res.converged and v.reliable and v.words.startswith("σ reliable: converged")


def test_stated_sigma_too_optimistic_names_the_largest_residual():
    prob, y = _line_fit(sigma_stated=0.01, sigma_true=0.1)
    v = solve(prob).verdict()
    assert v.level == "not reliable"
    text = {r.rung: r.text for r in v.reasons}["sigma0"]
    assert text.startswith("model or data error: σ0 is") and "largest standardized residuals: y " in text
    ratio = float(text.split("σ0 is ")[1].split("×")[0])
    assert 7 < ratio < 14          # the truth: 10


def test_stated_sigma_too_pessimistic_is_caution():
    v = solve(_line_fit(sigma_stated=1.0, sigma_true=0.1)[0]).verdict()
    assert v.level == "caution" and "too pessimistic" in v.words and "σ reliable" not in v.words


def test_near_singular_system_is_weak_geometry():
    # A third column equal to the second but for 1e-11: weak, not rank
    # deficient (rcond below the condition).
    res = solve(_line_fit(slope_col=lambda t: t + 1e-11 * np.cos(7 * t))[0], rcond=1e-16)
    v = res.verdict()
    geo = {r.rung: r for r in v.reasons}["geometry"]
    assert res.condition > 1e10 and not geo.passed and "near-singular" in geo.text
    assert v.level == "not reliable"
    ok = {r.rung: r for r in solve(_line_fit()[0]).verdict().reasons}["geometry"]
    assert ok.passed and "no weak direction found" in ok.text


def test_caller_geometry_fails_the_rung():
    res = solve(_line_fit()[0])
    v = res.verdict(geometry=["weak geometry: photos 3–5 swing about the line through points 8 and 18"])
    assert v.level == "not reliable" and "photos 3–5 swing" in v.words


def test_wong_rung_fails_when_the_seeds_rule_stops_early():
    """The seeds' rule with a loose tolerance stops after one real step from a
    poor start on a nonlinear fit: the last correction exceeds σ."""
    T = np.linspace(0.0, 2.0, 12)
    rng = np.random.default_rng(2)
    y = 2.0 * np.exp(-0.7 * T) + rng.normal(0.0, 0.01, T.size)

    def model(ab):
        e = np.exp(ab[:, 1:] * T)
        return ab[:, :1] * e, [np.stack([e, ab[:, :1] * T * e], axis=2)]

    def build():
        p = Problem(0.01)
        p.add_parameters("ab", np.array([[1.0, -0.1]]), ids=["c"], components=("a", "b"))
        p.add_observations(ObservationGroup("y", y[None], np.diag(np.full(T.size, 1e-4))[None], [("ab", [0])],
                                            model, ["curve"], tuple(f"t{i}" for i in range(T.size))))
        return p

    early = solve(build(), stop="wong1974", sigma0_rtol=1e3)
    assert early.converged and early.iterations == 1
    v = early.verdict()
    assert {r.rung: r.passed for r in v.reasons}["wong"] is False and v.level == "not reliable"
    good = solve(build())
    assert good.converged and good.verdict().reliable


@pytest.mark.parametrize("stop, key", [("corrections", "correction_tol"), ("wong1974", "sigma0_rtol")])
def test_stop_options_reach_the_engine(stop, key, tmp_path, capsys):
    rc, printed, doc = _run(["network", str(QUAD), "--stop", stop, "--tolerance", "0.5"], tmp_path, capsys)
    assert rc == 0 and doc["converged"]
    assert ("0.5·σ0" if stop == "wong1974" else "0.5·σ") in doc["message"]


def test_bad_stop_options_are_one_line_errors(tmp_path, capsys):
    assert main(["network", str(QUAD), "--tolerance", "-1"]) == 2
    assert "--tolerance" in capsys.readouterr().err
    assert main(["network", str(QUAD), "--max-iterations", "0"]) == 2
    assert "--max-iterations" in capsys.readouterr().err
    bad = tmp_path / "p.toml"
    src = (ROOT / "examples" / "block" / "project.toml").read_text(encoding="utf-8")
    bad.write_text(src.replace("[adjustment]", '[adjustment]\nstop = "sigma0"'), encoding="utf-8")
    for f in (ROOT / "examples" / "block").glob("*.csv"):
        (tmp_path / f.name).write_text(f.read_text(encoding="utf-8"), encoding="utf-8")
    assert main(["adjust", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "adjustment.stop" in err and "wong1974" in err


def test_hinged_block_fails_the_geometry_rung():
    """The reported 5 × 5 block with a 3 × 3 pattern and four corner control
    points: strips hinged on one row of pass points. Whether the iteration
    oscillates (Gauss–Newton) or reaches the minimum (Levenberg–Marquardt),
    the verdict is "not reliable" and the geometry rung names the hinge."""
    from sapgo.bundle import adjust
    from sapgo.simulate import FlightConfiguration, ObservationErrors, generate, true_block

    config = FlightConfiguration(0.153, 0.23, 1500.0, 5, strips=5, side_overlap=0.3, grid=3)
    sim = generate(config, ObservationErrors(control="corners"), 1, truth=true_block(config))
    for method in ("gauss-newton", "levenberg-marquardt"):
        r = adjust(sim.block, method=method)
        v = r.verdict()
        geo = {x.rung: x for x in v.reasons}["geometry"]
        assert v.level == "not reliable" and not r.reliable
        assert not geo.passed and geo.text.startswith("weak geometry: σ of the positions of photos")
        assert "rotation about the line through points" in geo.text
        assert r.geometry and all(s in geo.text for s in r.geometry)
    # The same flight with a 5 × 5 pattern (strips overlap by three rows): no weak direction.
    sound = FlightConfiguration(0.153, 0.23, 1500.0, 5, strips=5, side_overlap=0.3, grid=5)
    r = adjust(generate(sound, ObservationErrors(control="corners"), 1, truth=true_block(sound)).block)
    assert r.geometry == [] and {x.rung: x.passed for x in r.verdict().reasons}["geometry"]


@pytest.mark.parametrize("status, words", [("max_iterations", "stopped at the iteration cap"),
                                           ("diverging", "diverging"), ("oscillating", "oscillating"),
                                           ("stalled", "stalled (no correction lowers the cost)")])
def test_every_unconverged_status_is_not_reliable(status, words):
    import dataclasses
    res = dataclasses.replace(solve(_line_fit()[0]), status=status, message="the engine's reason")
    v = verdict(res)
    assert v.level == "not reliable" and v.words.startswith(f"σ NOT reliable: not converged ({words})")
    assert "the engine's reason" in v.words and not v.reliable


def test_seeds_rule_without_redundancy_falls_back_on_the_corrections():
    """m0 does not exist with zero redundancy: the σ0 rule cannot fire, the
    correction rule stops the iteration instead, and says so."""
    prob, _ = _line_fit(n=2)
    res = solve(prob, stop="wong1974")
    assert res.redundancy == 0 and res.converged and "all corrections below" in res.message
    assert verdict(res).level == "caution"
