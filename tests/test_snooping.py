"""Iterative data snooping: two planted blunders in a redundant synthetic
network are removed, and only they; a clean network loses nothing; a
blunder in an observation with redundancy number 0 is reported as not
testable; a member is removed whole; removals that would make the problem
singular or leave no redundancy stop the sequence; the input problem is not
modified. The seeds are fixed (a clean network at α = 0.001 per observation
has a chance of about α·n ≈ 10 % of a false alarm somewhere; these seeds
have none, which the clean-network test checks)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from blocks import block_problem, make_block

from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import Problem, outlier_test, solve
from sapgo.observations import height_difference_group, horizontal_distance_group
from sapgo.statistics._snooping import data_snooping

GON = math.pi / 200
SIGMA_S = 0.003          # m
SIGMA_R = 5e-4           # gon (5 cc)


def synthetic_network(tmp_path: Path, *, blunders: dict | None = None, seed: int = 3,
                      name: str = "synthetic.dat", extra: str = "") -> tuple[Path, dict]:
    """A 3 × 4 grid of points 400 m apart (jittered), two of them fixed,
    distances between neighbours (diagonals included) in mm-σ and direction
    sets at every station in cc-σ, each perturbed by its σ. ``blunders``
    maps ("s", from, to) or ("r", station, target) to an error added to the
    written value [m or gon]. Returns the file and the line of every
    observation."""
    rng = np.random.default_rng(seed)
    ids = [f"P{k}" for k in range(1, 13)]
    xy = np.array([(400.0 * (k % 4), 400.0 * (k // 4)) for k in range(12)]) + rng.normal(0, 30, (12, 2))
    xy += [5000.0, 3000.0]
    approx = xy + rng.normal(0, 0.05, xy.shape)
    approx[[0, 11]] = xy[[0, 11]]
    blunders = blunders or {}
    lines = ["[Project]", "synthetic grid network (sapgo tests)", "", "[Coordinates]"]
    lines += [f"{p} {x:.4f} {y:.4f}" for p, (x, y) in zip(ids, approx)]
    lines += ["", "[Datum]", "fix xP1 yP1 xP12 yP12", "", "[Sigma0]", "1", "", "[Distances,m,mm]"]
    where = {}
    pairs = [(i, j) for i in range(12) for j in range(i + 1, 12) if np.linalg.norm(xy[i] - xy[j]) < 650]
    for i, j in pairs:
        s = np.linalg.norm(xy[j] - xy[i]) + rng.normal(0, SIGMA_S) + blunders.get(("s", ids[i], ids[j]), 0.0)
        lines.append(f"{ids[i]} {ids[j]} {s:.4f} {1e3 * SIGMA_S:g}")
        where[("s", ids[i], ids[j])] = len(lines)
    lines += ["", "[Directions,gon,cc]"]
    for i in range(12):
        o = rng.uniform(0, 400)
        for j in range(12):
            if j == i or np.linalg.norm(xy[j] - xy[i]) >= 650:
                continue
            az = math.atan2(xy[j, 0] - xy[i, 0], xy[j, 1] - xy[i, 1]) / GON
            r = (az - o + rng.normal(0, SIGMA_R) + blunders.get(("r", ids[i], ids[j]), 0.0)) % 400.0
            lines.append(f"{ids[i]} {ids[j]} {r:.5f} {1e4 * SIGMA_R:g}")
            where[("r", ids[i], ids[j])] = len(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n" + extra, encoding="utf-8")
    return path, where


def line_of(step) -> int:
    return int(step.id.rsplit("(line ", 1)[1].rstrip(")"))


def test_clean_network_removes_nothing(tmp_path):
    path, _ = synthetic_network(tmp_path)
    problem = krumm_problem(read_krumm(path))
    sn = data_snooping(problem)
    assert sn.status == "clean" and sn.count == 0 and not sn.removed
    assert sn.result is sn.initial and sn.test.count == 0
    assert "removed nothing" in sn.summary() and "(nothing removed)" in sn.table()
    assert sn.result.redundancy > 40


def test_two_planted_blunders_are_removed_and_only_they(tmp_path):
    planted = {("s", "P6", "P7"): 0.030, ("r", "P10", "P11"): 0.0060}       # 10 σ and 12 σ
    path, where = synthetic_network(tmp_path, blunders=planted)
    problem = krumm_problem(read_krumm(path))
    n0 = problem.n_observations()
    before = [g.observed.copy() for g in problem.groups]
    sn = data_snooping(problem)
    assert sn.status == "clean", sn.table()
    assert sorted(line_of(s) for s in sn.steps) == sorted(where[k] for k in planted)
    assert sn.result.n_observations == n0 - 2
    # Each step's statistic exceeded its critical value, m0 fell, and at the
    # end it is consistent with σ0 = 1 again.
    for s in sn.steps:
        assert abs(s.statistic) > s.test_value and s.sigma0_after < s.sigma0_before
        assert s.redundancy_after == sn.initial.redundancy - s.step
    assert sn.initial.sigma0 > 1.5 and 0.7 < sn.result.sigma0 < 1.3
    # Removed indices refer to the original groups.
    dist = next(g for g in problem.groups if g.name == "distances")
    k = sn.removed["distances"][0]
    assert f"(line {where[('s', 'P6', 'P7')]})" in dist.ids[k]
    # The input problem is not modified.
    assert problem.n_observations() == n0
    for g, obs in zip(problem.groups, before):
        np.testing.assert_array_equal(g.observed, obs)
    d = sn.as_dict()
    assert d["removed"] == 2 and d["status"] == "clean" and len(d["steps"]) == 2
    # τ with m0 finds the same two.
    tau = data_snooping(problem, scale="a posteriori")
    assert sorted(line_of(s) for s in tau.steps) == sorted(where[k] for k in planted)
    # Stopped after one removal: the larger blunder first.
    one = data_snooping(problem, max_removals=1)
    assert one.status == "max_removals" and one.count == 1
    assert line_of(one.steps[0]) == line_of(sn.steps[0])


def test_blunder_in_a_non_testable_observation_is_reported(tmp_path):
    # Point W determined by exactly two distances: a 0.2 m blunder is absorbed.
    extra = "\n[Distances]\nP1 W 300.2000 0.003\nP2 W 310.0000 0.003\n"
    path, _ = synthetic_network(tmp_path, extra=extra)
    text = path.read_text().replace("[Datum]", "W 5100.0 3250.0\n\n[Datum]", 1)
    path.write_text(text)
    net = read_krumm(path)
    sn = data_snooping(krumm_problem(net))
    assert sn.status == "clean" and sn.count == 0
    assert len(sn.untestable) == 2 and all("W" in u for u in sn.untestable)
    assert "2 observation(s) not testable" in sn.summary()


def _prior_network(with_x_control: bool, blunder: float = 0.05):
    """Fixed A (0, 0), B (500, 0); Q near (0, 400): three distances A–Q (its
    north), optionally two B–Q; and a 2-D observed position of Q (one
    member, x and y) whose y is off by ``blunder``."""
    A, B, Q = np.array([0.0, 0.0]), np.array([500.0, 0.0]), np.array([0.0, 400.0])
    rng = np.random.default_rng(5)
    p = Problem(sigma0=1.0)
    p.add_parameters("points", np.array([A, B, Q + 0.05]), ids=["A", "B", "Q"], components=("x", "y"),
                     fixed=np.array([[True, True], [True, True], [False, False]]))
    frm, to = [0, 0, 0], [2, 2, 2]
    if with_x_control:
        frm, to = frm + [1, 1], to + [2, 2]
    pts = np.array([A, B, Q])
    s = np.linalg.norm(pts[to] - pts[frm], axis=1) + rng.normal(0, 0.002, len(frm))
    p.add_observations(horizontal_distance_group(np.array(frm), np.array(to), s, 0.002, name="distances"))
    p.add_prior("points", [2], (Q + [0.0, blunder] + rng.normal(0, 0.002, 2))[None],
                np.eye(2)[None] * 0.002 ** 2, name="observed coordinates", ids=["Q"])
    return p


def test_a_member_is_removed_whole():
    sn = data_snooping(_prior_network(True))
    assert sn.status == "clean" and sn.count == 1, sn.table()
    s = sn.steps[0]
    assert (s.group, s.id, s.component, s.components) == ("observed coordinates", "Q", "y", 2)
    assert sn.result.n_observations == sn.initial.n_observations - 2
    assert "observed coordinates" not in [g.name for g in sn.result.problem.groups]


def test_removal_that_would_make_the_problem_singular_stops():
    # Without the distances from B only the observed x of Q fixes Q's x:
    # removing the member would leave it undetermined.
    p = _prior_network(False)
    ot = outlier_test(solve(p.copy()))
    assert ot.flagged.any()
    sn = data_snooping(p)
    assert sn.status == "singular" and sn.count == 0
    assert "observed coordinates Q" in sn.message and "kept" in sn.message
    assert not sn.clean and sn.test.count >= 1


def test_no_redundancy_left_stops():
    # A levelling loop (redundancy 1) with a 2 cm blunder: every |w| is the
    # same, and removing any difference leaves nothing to test it by.
    H = np.array([[100.0], [102.5], [99.0], [101.0]])
    i, j = np.array([0, 1, 2, 3]), np.array([1, 2, 3, 0])
    dh = (H[j] - H[i])[:, 0] + [0.02, 0.0, 0.0, 0.0]
    p = Problem(sigma0=0.001)
    p.add_parameters("points", H + 0.01, fixed=np.array([[True], [False], [False], [False]]))
    p.add_observations(height_difference_group(i, j, dh, 0.001))
    sn = data_snooping(p)
    assert sn.status == "no redundancy" and sn.count == 0
    assert "redundancy of 0" in sn.message
    # τ has no test value with r = 1.
    assert data_snooping(p, scale="a posteriori").status == "no test value"


def test_blunders_in_an_image_block_with_eliminated_points():
    """Two 12σ blunders in well-controlled image coordinates of a block
    (points eliminated): both image points removed, whole."""
    b = make_block()
    clean_problem = block_problem(b, seed=3)[0]
    clean = outlier_test(solve(clean_problem.copy()))
    assert clean.count == 0
    cand = np.flatnonzero((clean.component == "x") & (clean.redundancy_number > 0.6)
                          & (np.abs(np.nan_to_num(clean.statistic)) < 1))
    members = clean.member[cand[[0, len(cand) // 2]]]
    p = block_problem(b, seed=3)[0]
    p.groups[0].observed[members[0], 0] += 12 * 5e-6
    p.groups[0].observed[members[1], 1] -= 12 * 5e-6
    sn = data_snooping(p)
    assert sn.status == "clean", sn.table()
    assert sorted(s.member for s in sn.steps) == sorted(members.tolist())
    assert all(s.components == 2 for s in sn.steps)
    assert sn.result.problem.eliminated == "points"
