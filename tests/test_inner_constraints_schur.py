"""Inner constraints with the points eliminated (S-transformation from a
minimal datum) against the dense constrained solver on the same networks:
solutions, every kind of covariance query, the hat matrix, and the checks
that the constraints are the datum defect."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sapgo.errors import SapgoError
from sapgo.lsq import Problem, solve
from sapgo.lsq._datum_schur import TransformedCovariance, minimal_datum
from sapgo.observations.image import image_group

from test_brown_camera import convergent_block

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "jaicov-close-range"
needs_data = pytest.mark.skipif(not (DATA / "example.phc").exists(),
                                reason=f"JAICOV close-range data not found at {DATA} (shared data absent)")

SIGMA = 1e-3          # mm
INTERIOR = np.array([0.0, 0.0, 24.0])


def free_network(eliminate: bool, *, points=None, scale=True, seed=2, prior_station=False,
                 control: bool = False) -> Problem:
    """The convergent ring of test_brown_camera as a free network: no
    control, datum by inner constraints over the points (or, ``control``,
    three points held instead)."""
    from sapgo.geometry.camera import collinearity
    st, pts, ph, pt = convergent_block(8, 60)
    xy = collinearity(st[ph], pts[pt], np.tile(INTERIOR, (ph.size, 1)))[0]
    rng = np.random.default_rng(seed)
    xy = xy + rng.normal(0, SIGMA, xy.shape)
    p = Problem(sigma0=SIGMA)
    p.add_parameters("stations", st + np.r_[[3.0] * 3, [1e-3] * 3] * rng.uniform(-1, 1, st.shape))
    pts0 = pts + rng.uniform(-2, 2, pts.shape)
    held = np.zeros(pts.shape, bool)
    if control:
        pts0[[0, 20, 40]] = pts[[0, 20, 40]]
        held[[0, 20, 40]] = True
    p.add_parameters("points", pts0, eliminate=eliminate, fixed=held)
    p.add_parameters("cameras", INTERIOR[None, :], fixed=True)
    p.add_observations(image_group(ph, pt, np.zeros(ph.size, int), xy,
                                   np.broadcast_to(np.eye(2) * SIGMA ** 2, (ph.size, 2, 2)),
                                   ids=[f"{i}/{j}" for i, j in zip(ph, pt)]))
    if prior_station:   # a position to 0.01 mm fixes the translation: the defect is no longer 7
        p.add_prior("stations", [0], st[:1, :3], np.eye(3)[None] * 0.01 ** 2, components=[0, 1, 2])
    if not control:
        p.set_inner_constraints("points", points=points, scale=scale)
    return p


@pytest.mark.parametrize("points, tol", [(None, 1e-4), (list(range(0, 60, 3)), 1e-4), ([0, 5, 10], 1e-3)])
def test_eliminated_points_give_the_dense_solution(points, tol):
    dense = solve(free_network(False, points=points))
    schur = solve(free_network(True, points=points))
    assert dense.converged and schur.converged
    assert isinstance(schur.cov, TransformedCovariance)
    assert (schur.n_unknowns, schur.redundancy) == (dense.n_unknowns, dense.redundancy)
    assert schur.sigma0 == pytest.approx(dense.sigma0, rel=1e-10)
    sd = np.sqrt(dense.variances())
    assert np.max(np.abs(schur.x - dense.x) / sd) < 1e-6
    # A minimal datum makes N_UU ill-conditioned on this weak ring (an
    # independent S N⁺ Sᵀ from the dense Jacobian agrees with the dense solver
    # to 6e-8 and with this path to 3e-5; 2e-4 with three datum points):
    # normal-equation precision, not an error of the transformation
    # (JAICOV: 6e-13, below).
    np.testing.assert_allclose(np.sqrt(schur.variances()), sd, rtol=tol)
    np.testing.assert_allclose(schur.std("points"), dense.std("points"), rtol=tol)
    Bd = dense.block_covariances("stations")
    np.testing.assert_allclose(schur.block_covariances("stations"), Bd, rtol=tol, atol=tol * np.abs(Bd).max())
    sel = [("points", 0), ("points", 7), ("stations", 3)]
    Cd, Cs = dense.covariance_of(sel), schur.covariance_of(sel)
    np.testing.assert_allclose(Cs, Cd, rtol=tol, atol=tol * np.abs(Cd).max())
    np.testing.assert_allclose(schur.N_inv, dense.N_inv, rtol=tol, atol=tol * np.abs(dense.N_inv).max())
    # The hat matrix (redundancy numbers) does not depend on the datum.
    rd = dense.outlier_test().redundancy_number
    np.testing.assert_allclose(schur.outlier_test().redundancy_number, rd, rtol=tol, atol=tol)
    # The constraints hold: the datum points' centroid did not move from the reference.
    ref = free_network(False, points=points).datum.reference
    pts = schur.values["points"][schur.problem.datum.points]
    assert np.allclose(pts.mean(axis=0), ref.mean(axis=0), atol=1e-6)


def test_constraints_must_be_the_datum_defect():
    # Translation fixed by a prior position of one station: the 7 constraints
    # are then more than the defect, on either path.
    with pytest.raises(SapgoError, match="not the datum defect"):
        solve(free_network(True, prior_station=True))
    with pytest.raises(SapgoError, match="not the datum defect"):
        solve(free_network(False, prior_station=True))


def test_minimal_datum_needs_points_that_fix_it():
    G = np.zeros((9, 3))
    G[[0, 3, 6], 0] = 1.0        # translation X only on three points
    G[[1, 4, 7], 1] = 1.0
    with pytest.raises(SapgoError, match="do not fix the datum"):
        minimal_datum(G)          # nothing moves along the third direction
    G[[2, 5, 8], 2] = 1.0
    assert minimal_datum(G).size == 3


@needs_data
@pytest.mark.slow
def test_jaicov_free_network_without_the_scale_bar():
    """The JAICOV block with the scale in the datum (7 inner constraints,
    the scale bar left out): the eliminated-point solution is the dense one."""
    from sapgo.io.aicon import build_problem, read_block
    block = read_block(DATA / "example")
    block.scale_bars.clear()
    res = []
    for elim in (False, True):
        ap = build_problem(block)
        ap.problem.eliminated = "points" if elim else None
        res.append(solve(ap.problem, correction_tol=1e-8))   # both to the same fixed point
    dense, schur = res
    assert schur.converged and schur.redundancy == dense.redundancy == 18804
    assert schur.sigma0 == pytest.approx(dense.sigma0, rel=1e-9)
    sd = np.sqrt(dense.variances())
    assert np.max(np.abs(schur.x - dense.x) / sd) < 1e-8
    np.testing.assert_allclose(np.sqrt(schur.variances()), sd, rtol=1e-9)
