"""Brown's reduced normal equations (Schur elimination of a point-like set)
against the dense solution of the same problem."""

from __future__ import annotations

import numpy as np
import pytest

from sapgo.errors import RankDeficiencyError
from sapgo.lsq import ObservationGroup, Problem, solve
from sapgo.threed import transformation_model


def threed_like(eliminate: bool, rng_seed: int = 0, fixed_ground: bool = False, weighted_scale: bool = False):
    """Model coordinates of n points by Eq. (4.1), ground weighted, some fixed."""
    rng = np.random.default_rng(rng_seed)
    n = 12
    ground = rng.uniform(-2000, 2000, (n, 3))
    truth = np.array([10.0, -20.0, 5.0, 0.2, -0.1, 1.1, 0.5])
    model, _ = transformation_model(np.tile(truth, (n, 1)), ground)
    model += rng.normal(0, 0.01, model.shape)
    X = ground + rng.normal(0, 1.0, ground.shape)
    A = rng.normal(size=(n, 3, 3)) * 0.3 + np.eye(3)
    mcov = 1e-4 * A @ np.swapaxes(A, 1, 2)
    p = Problem(sigma0=0.01)
    p.add_parameters("t", (truth + [1, -1, 2, 0.01, -0.01, 0.02, 0.001])[None], components=tuple("abcdefg"))
    fixed = np.zeros((n, 3), bool)
    if fixed_ground:
        fixed[0] = True
        fixed[3, 2] = True
    p.add_parameters("g", X.copy(), fixed=fixed, eliminate=eliminate)
    p.add_observations(ObservationGroup("model", model, mcov, [("t", np.zeros(n, int)), ("g", np.arange(n))],
                                        transformation_model, [str(i) for i in range(n)], ("x", "y", "z")))
    p.add_prior("g", np.arange(n), X, np.broadcast_to(np.eye(3), (n, 3, 3)), name="ground")
    if weighted_scale:
        p.add_prior("t", [0], [[0.5]], [[[1e-6]]], components=[6], name="scale prior")
    return p


@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
@pytest.mark.parametrize("variant", [{}, {"fixed_ground": True}, {"weighted_scale": True, "fixed_ground": True}])
def test_schur_equals_dense(method, variant):
    kw = dict(method=method, correction_tol=1e-10, max_iterations=100)
    dense = solve(threed_like(False, **variant), **kw)
    schur = solve(threed_like(True, **variant), **kw)
    assert dense.converged and schur.converged
    assert schur.labels == dense.labels
    Cd, Cs = dense.covariance(), schur.covariance()
    if method == "gauss-newton":
        np.testing.assert_allclose(schur.x, dense.x, rtol=1e-9, atol=1e-9)
    else:
        # Damped paths differ and stop where the cost no longer resolves a
        # step: the two minima agree far inside σ.
        assert np.all(np.abs(schur.x - dense.x) <= 1e-4 * np.sqrt(np.diag(Cd)))
        dense = solve(threed_like(False, **variant), method="gauss-newton",
                      correction_tol=1e-10, max_iterations=100)
        schur = solve(threed_like(True, **variant), method="gauss-newton",
                      correction_tol=1e-10, max_iterations=100)
        Cd, Cs = dense.covariance(), schur.covariance()
    np.testing.assert_allclose(Cs, Cd, rtol=1e-9, atol=1e-9 * np.abs(Cd).max())
    np.testing.assert_allclose(schur.std("g"), dense.std("g"), rtol=1e-9, atol=0)
    np.testing.assert_allclose(schur.block_covariances("g"), dense.block_covariances("g"),
                               rtol=1e-9, atol=1e-12 * np.abs(Cd).max())
    np.testing.assert_allclose(schur.variances(), np.diag(Cd), rtol=1e-9)
    sel = [("t", 0), ("g", 3), ("g", 7)]
    np.testing.assert_allclose(schur.covariance_of(sel), dense.covariance_of(sel), rtol=1e-9,
                               atol=1e-12 * np.abs(Cd).max())
    if method == "gauss-newton":
        # Undamped steps are the same steps; Levenberg–Marquardt's damping is
        # scaled by each system's own largest eigenvalue, so its path differs.
        np.testing.assert_allclose([h.sigma0 for h in schur.history], [h.sigma0 for h in dense.history], rtol=1e-9)
        assert np.array_equal(schur.validity(), dense.validity())


def test_schur_names_an_undetermined_point_and_a_datum_defect():
    p = threed_like(True)
    p.add_parameters("h", np.zeros((2, 3)), ids=["u", "v"], components=("X", "Y", "Z"))
    with pytest.raises(RankDeficiencyError, match=r"h\[u\]\.X"):
        solve(p)
    # Without the ground prior the seven transformation parameters are free
    # to move with the points: the error names both.
    q = threed_like(True)
    q.groups = [g for g in q.groups if g.name != "ground"]
    with pytest.raises(RankDeficiencyError) as err:
        solve(q)
    named = {nm for d in err.value.null_space for nm, _ in d}
    assert any(nm.startswith("t[") for nm in named) and any(nm.startswith("g[") for nm in named)
    assert len(err.value.null_space) == 7


def test_blocks_touched_twice_per_member_stay_reduced():
    """Distances between eliminated points (scale bars): those points stay
    among the reduced unknowns, and the solution, σ, every kind of
    covariance query and the hat matrix equal the dense solver's."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from blocks import block_problem, make_block

    from sapgo.observations.slope_distance import slope_distance, slope_distance_group
    b = make_block(strips=2, photos=5, spacing_px=4)
    pairs = np.array([[5, 40], [12, 33]])
    length = slope_distance(b.points[pairs[:, 0]], b.points[pairs[:, 1]])[0][:, 0]
    res = []
    for elim in (False, True):
        p = block_problem(b, seed=4, eliminate=elim)[0]
        p.add_observations(slope_distance_group(pairs[:, 0], pairs[:, 1], length, np.array([0.01, 0.01]),
                                                name="scale bars", ids=["a", "b"]))
        res.append(solve(p, correction_tol=1e-8))
    dense, schur = res
    assert dense.converged and schur.converged and schur.redundancy == dense.redundancy
    sd = np.sqrt(dense.variances())
    assert np.max(np.abs(schur.x - dense.x) / sd) < 1e-6
    np.testing.assert_allclose(np.sqrt(schur.variances()), sd, rtol=1e-8)
    Bd = dense.block_covariances("points")
    np.testing.assert_allclose(schur.block_covariances("points"), Bd, rtol=1e-8, atol=1e-10 * np.abs(Bd).max())
    sel = [("points", 5), ("points", 40), ("points", 7), ("stations", 1)]
    Cd = dense.covariance_of(sel)
    np.testing.assert_allclose(schur.covariance_of(sel), Cd, rtol=1e-8, atol=1e-10 * np.abs(Cd).max())
    np.testing.assert_allclose(schur.outlier_test().redundancy_number, dense.outlier_test().redundancy_number,
                               rtol=1e-7, atol=1e-9)


def test_only_one_set_can_be_eliminated():
    p = Problem()
    p.add_parameters("a", np.zeros((2, 3)), eliminate=True)
    with pytest.raises(ValueError, match="only one"):
        p.add_parameters("b", np.zeros((2, 3)), eliminate=True)


def test_cholesky_and_eigendecomposition_paths_agree(monkeypatch):
    """Large reduced systems are factored by Cholesky, small ones by eigh:
    on the same block both give the same solution and σ."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from blocks import block_problem, make_block

    from sapgo.lsq import _linear
    b = make_block(strips=2, photos=6)
    kw = dict(correction_tol=1e-9)
    monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", 10 ** 6)
    by_eigh = solve(block_problem(b, seed=2)[0], **kw)
    monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", 0)
    by_chol = solve(block_problem(b, seed=2)[0], **kw)
    np.testing.assert_allclose(by_chol.x, by_eigh.x, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(by_chol.std("stations"), by_eigh.std("stations"), rtol=1e-8)
    np.testing.assert_allclose(by_chol.std("points"), by_eigh.std("points"), rtol=1e-8)
    sel = [("stations", 0), ("points", 5)]
    np.testing.assert_allclose(by_chol.covariance_of(sel), by_eigh.covariance_of(sel), rtol=1e-7, atol=1e-18)


def test_banded_reduced_system_agrees_with_eigendecomposition(monkeypatch):
    """Blocks large enough for the banded Cholesky of the reduced system
    (reverse Cuthill–McKee order) and its selected inverse by Takahashi's
    recurrence: same solution and σ as the eigendecomposition."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from blocks import block_problem, make_block

    from sapgo.lsq import _linear
    b = make_block(strips=6, photos=20, spacing_px=4)
    kw = dict(correction_tol=1e-9)
    monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", 10 ** 6)
    ref = solve(block_problem(b, seed=5)[0], **kw)
    monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", 0)
    p = block_problem(b, seed=5)[0]
    system = _linear.SchurSystem(p, p.unknown_labels(), 1e-12)
    assert system._band is not None and system._band[1] < system.nR // 4
    res = solve(block_problem(b, seed=5)[0], **kw)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(res.std("stations"), ref.std("stations"), rtol=1e-8)
    np.testing.assert_allclose(res.std("points"), ref.std("points"), rtol=1e-8)
    sel = [("stations", 0), ("points", 7), ("stations", 100)]   # the last pair lies outside the band
    np.testing.assert_allclose(res.covariance_of(sel), ref.covariance_of(sel), rtol=1e-7,
                               atol=1e-12 * np.abs(ref.covariance_of(sel)).max())


def test_band_inverse_is_the_inverse_inside_the_band():
    from scipy.linalg import cholesky_banded

    from sapgo.lsq._linear import _band_inverse
    n, b = 60, 7
    rng = np.random.default_rng(1)
    A = np.eye(n) * 4.0
    for k in range(1, b + 1):
        v = rng.normal(0, 0.2, n - k)
        A[np.arange(k, n), np.arange(n - k)] = v
        A[np.arange(n - k), np.arange(k, n)] = v
    ab = np.array([np.concatenate([np.diag(A, -k), np.zeros(k)]) for k in range(b + 1)])
    Z = np.linalg.inv(A)
    for block in (1, 4, 7, 16, 256):  # narrower, equal to and wider than the band; one block
        zc = _band_inverse(np.ascontiguousarray(cholesky_banded(ab, lower=True).T), block=block)
        for k in range(b + 1):
            np.testing.assert_allclose(zc[:n - k, k], np.diag(Z, -k), rtol=1e-12, atol=1e-15)
        # Padding past the last column is never read as data.
        assert np.all(zc[n - b:, :][np.arange(b)[:, None] + np.arange(b + 1)[None, :] >= b] == 0)


def test_sigma_reused_far_from_convergence_and_exact_where_it_decides(monkeypatch):
    """Large reduced systems estimate σ (a lower bound at first, then σ of
    the last iteration that computed it) while the corrections are far from
    negligible, and take σ from the last normal equations once the
    corrections are negligible: the steps, the solution and σ are those of
    recomputing σ in every iteration, every ratio that could stop the
    iteration is exact, and the estimated ones (recomputed with σ at the
    solution) are close to the exact ones."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from blocks import block_problem, make_block

    from sapgo.lsq import _linear
    b = make_block(strips=6, photos=20, spacing_px=4)
    kw = dict(correction_tol=1e-6)
    monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", 0)
    lazy = solve(block_problem(b, seed=3, start_noise=2.0)[0], **kw)
    monkeypatch.setattr(_linear.SchurSystem, "cheap_covariance", True)
    exact = solve(block_problem(b, seed=3, start_noise=2.0)[0], **kw)
    assert lazy.status == exact.status == "converged"
    assert len(lazy.history) == len(exact.history)
    np.testing.assert_allclose(lazy.x, exact.x, rtol=1e-12, atol=1e-9)  # the same steps
    np.testing.assert_allclose(lazy.std("points"), exact.std("points"), rtol=1e-9)
    flags = [it.ratio_estimated for it in lazy.history[1:]]
    assert flags[0] and not flags[-1]
    assert not any(it.ratio_estimated for it in exact.history)
    for a, e in zip(lazy.history[1:], exact.history[1:]):
        if a.ratio_estimated:
            assert a.max_correction_ratio == pytest.approx(e.max_correction_ratio, rel=0.1)
        else:
            # corrections near 1e-6 σ carry rounding from threaded BLAS
            assert a.max_correction_ratio == pytest.approx(e.max_correction_ratio, rel=1e-6, abs=1e-6)


def test_variance_lower_bound_is_a_lower_bound(monkeypatch):
    """The bound the lazy σ starts from (1/S_ii, (N_ee⁻¹)_cc) never exceeds
    diag N⁻¹, on the banded and on the dense reduced path."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from blocks import block_problem, make_block

    from sapgo.lsq import _linear
    b = make_block(strips=4, photos=12, spacing_px=4)
    for limit in (0, 10 ** 6):
        monkeypatch.setattr(_linear.SchurSystem, "EIGH_LIMIT", limit)
        problem = block_problem(b, seed=1)[0]
        system = _linear.linear_system(problem, problem.unknown_labels(), 1e-12)
        bound, exact = system.variance_lower_bound(), system.covariance().diag()
        assert np.all(bound > 0) and np.all(bound <= exact * (1 + 1e-12))
        assert np.median(bound / exact) < 0.9  # a bound, not the value
