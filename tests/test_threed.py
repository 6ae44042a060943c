"""THREED: conventions, Jacobians, closed-form cases, the Apollo 15 result,
simulation coverage and surface orientation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sapgo.geometry import angles_from_matrix, rotation_matrix, rotation_matrix_derivatives
from sapgo.io.threed_project import load_threed_project, run_threed_project
from sapgo.lsq import check_group_jacobian, numerical_jacobian
from sapgo.threed import ParameterSpec, inverse_transformation, simulate, surface_orientation, threed, transformation_model

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "apollo15"
SHARED = ROOT.parent / "shared" / "data" / "apollo15"
ARCSEC = np.pi / 180 / 3600


def eq41_elements(o: float, p: float, k: float) -> np.ndarray:
    """The nine elements exactly as printed under Eq. (4.1) of Wong (1974)."""
    s, c = np.sin, np.cos
    return np.array([
        [c(p) * c(k), c(o) * s(k) + s(o) * s(p) * c(k), s(o) * s(k) - c(o) * s(p) * c(k)],
        [-c(p) * s(k), c(o) * c(k) - s(o) * s(p) * s(k), s(o) * c(k) + c(o) * s(p) * s(k)],
        [s(p), -s(o) * c(p), c(o) * c(p)],
    ])


@pytest.mark.parametrize("angles", [(0.1, -0.2, 0.3), (2.9, 1.2, -2.5), (-1.0, -1.4, 3.1)])
def test_rotation_matrix_is_eq_4_1(angles):
    assert np.allclose(rotation_matrix(*angles), eq41_elements(*angles), atol=1e-15)
    assert np.allclose(angles_from_matrix(rotation_matrix(*angles)), angles, atol=1e-12)


def test_rotation_derivatives_match_finite_differences():
    a = np.array([0.3, -0.7, 1.9])
    _, dM = rotation_matrix_derivatives(*a)
    fd = numerical_jacobian(lambda v: rotation_matrix(*v).ravel(), a).reshape(3, 3, 3)
    assert np.allclose(np.moveaxis(fd, -1, 0), dM, atol=1e-9)


def test_rotation_derivatives_vectorised_are_eq_4_1_and_its_derivatives():
    """The element-by-element M and ∂M against Eq. (4.1) written out, the
    product of the elementary rotations R3 R2 R1 and finite differences."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-np.pi, np.pi, (50, 3))
    a[:, 1] /= 2
    M, dM = rotation_matrix_derivatives(a[:, 0], a[:, 1], a[:, 2])
    assert M.shape == (50, 3, 3) and dM.shape == (50, 3, 3, 3)
    def R(axis, t):          # the elementary rotations of M = R3(κ) R2(φ) R1(ω)
        c, s_ = np.cos(t), np.sin(t)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        out = np.zeros(t.shape + (3, 3))
        out[..., axis, axis] = 1.0
        out[..., i, i] = out[..., j, j] = c
        out[..., i, j], out[..., j, i] = s_, -s_
        return out
    np.testing.assert_allclose(M, R(2, a[:, 2]) @ R(1, a[:, 1]) @ R(0, a[:, 0]), atol=1e-15)
    for i in range(0, 50, 7):
        np.testing.assert_allclose(M[i], eq41_elements(*a[i]), atol=1e-15)
        fd = numerical_jacobian(lambda v: rotation_matrix(*v).ravel(), a[i]).reshape(3, 3, 3)
        np.testing.assert_allclose(dM[i], np.moveaxis(fd, -1, 0), atol=1e-9)


def test_transformation_jacobians_match_finite_differences():
    rng = np.random.default_rng(5)
    n = 6
    par = np.tile([100.0, -50.0, 20.0, 0.4, -0.3, 2.0, 0.7], (n, 1))
    ground = rng.normal(0, 1000, (n, 3))
    assert check_group_jacobian(transformation_model, par, ground, rel_step=1e-7) < 1e-6

    model = rng.normal(0, 1, (n, 3))
    p = par[0]
    X, Jp, Jx = inverse_transformation(p, model)
    fd_p = numerical_jacobian(lambda q: inverse_transformation(q, model)[0].ravel(), p).reshape(n, 3, 7)
    assert np.allclose(Jp, fd_p, rtol=1e-6, atol=1e-6)
    fd_x = numerical_jacobian(lambda x: inverse_transformation(p, x.reshape(n, 3))[0].ravel(), model.ravel())
    assert np.allclose(np.kron(np.eye(n), Jx), fd_x, atol=1e-7)
    # The inverse really inverts Eq. (4.1).
    back, _ = transformation_model(np.tile(p, (n, 1)), X)
    assert np.allclose(back, model, atol=1e-12)


@pytest.mark.parametrize("rotation", [(0.01, 0.02, 0.03), (3.0, -1.2, -2.1), (-2.5, 0.9, 1.7)])
def test_error_free_data_recovers_any_rotation(rotation):
    rng = np.random.default_rng(1)
    ground = rng.uniform(-5000, 5000, (8, 3))
    truth = np.array([120.0, -340.0, 55.0, *rotation, 2.5e-5])
    model, _ = transformation_model(np.tile(truth, (8, 1)), ground)
    r = threed(model, ground, model_cov=np.full(3, 1e-5), ground_cov=np.full(3, 1.0), sigma0=1e-5)
    assert r.lsq.converged
    assert np.allclose(r.parameters[:3], truth[:3], atol=1e-6)
    assert np.allclose(rotation_matrix(*r.parameters[3:6]), rotation_matrix(*truth[3:6]), atol=1e-12)
    assert r.parameters[6] == pytest.approx(truth[6], rel=1e-12)


@pytest.fixture(scope="module")
def apollo_18_23():
    project = load_threed_project(EXAMPLE / "model_18-23.toml")
    return project, run_threed_project(project)


def test_apollo_18_23_reproduces_table_13(apollo_18_23):
    path = SHARED / "expected_18-23.json"
    if not path.exists():
        pytest.skip(f"published THREED result not found: {path} (../shared/data is absent)")
    exp = json.loads(path.read_text())
    project, r = apollo_18_23
    assert r.lsq.converged
    assert len(r.control_ids) == exp["control_points_used"]
    assert r.sigma0_apriori * 1e3 == pytest.approx(exp["sigma0_predefined_mm"])
    assert abs(r.sigma0 * 1e3 - exp["sigma0_computed_mm"]) <= 0.0005
    for k, key in enumerate(("sigma_XT_m", "sigma_YT_m", "sigma_ZT_m")):
        assert abs(r.parameters_std[k] - exp[key]) <= 0.5, key
    for k, key in zip((3, 4, 5), ("sigma_omega_arcsec", "sigma_phi_arcsec", "sigma_kappa_arcsec")):
        assert r.parameters_std[k] / ARCSEC == pytest.approx(exp[key], rel=0.01), key
    # "Transformed model coordinates": the largest σ over the pass points by
    # the program's own Eq. (4.10) matches the printed row to its digits.
    largest = r.points_std_eq410.max(axis=0)
    for c, v in zip("XYZ", largest):
        assert round(v) == exp["transformed_model_sigma_m"][c]
    assert not r.lsq.validity().any()


def test_eq_4_10_is_the_printed_formula(apollo_18_23):
    """Evaluate Eq. (4.10) term by term as printed and compare."""
    project, r = apollo_18_23
    o, p, k, lam = r.parameters[3:7]
    m = eq41_elements(o, p, k)
    sd = r.parameters_std
    s_x = np.sqrt(np.diagonal(project.model_points_cov, axis1=1, axis2=2))  # stated model σ, as printed
    s, c = np.sin, np.cos
    for j, (x, y, z) in enumerate(project.model_points):
        sxj, syj, szj = s_x[j]
        vx = ((m[0, 0] * x + m[1, 0] * y + m[2, 0] * z) ** 2 * lam ** -4 * sd[6] ** 2
              + (-(s(p) * c(k)) * x + (s(p) * s(k)) * y + c(p) * z) ** 2 * lam ** -2 * sd[4] ** 2
              + (-c(p) * s(k) * x - c(p) * c(k) * y) ** 2 * lam ** -2 * sd[5] ** 2
              + (m[0, 0] ** 2 * sxj ** 2 + m[1, 0] ** 2 * syj ** 2 + m[2, 0] ** 2 * szj ** 2) * lam ** -2 + sd[0] ** 2)
        vy = ((m[0, 1] * x + m[1, 1] * y + m[2, 1] * z) ** 2 * lam ** -4 * sd[6] ** 2
              + ((-s(o) * s(k) + c(o) * s(p) * c(k)) * x + (-s(o) * c(k) - c(o) * s(p) * s(k)) * y
                 - c(o) * c(p) * z) ** 2 * lam ** -2 * sd[3] ** 2
              + ((s(o) * c(p) * c(k)) * x - (s(o) * c(p) * s(k)) * y + s(o) * s(p) * z) ** 2 * lam ** -2 * sd[4] ** 2
              + ((c(o) * c(k) - s(o) * s(p) * s(k)) * x - (c(o) * s(k) + s(o) * s(p) * c(k)) * y) ** 2
              * lam ** -2 * sd[5] ** 2
              + (m[0, 1] ** 2 * sxj ** 2 + m[1, 1] ** 2 * syj ** 2 + m[2, 1] ** 2 * szj ** 2) * lam ** -2 + sd[1] ** 2)
        vz = ((m[0, 2] * x + m[1, 2] * y + m[2, 2] * z) ** 2 * lam ** -4 * sd[6] ** 2
              + ((c(o) * s(k) + s(o) * s(p) * c(k)) * x + (c(o) * c(k) - s(o) * s(p) * s(k)) * y
                 - s(o) * c(p) * z) ** 2 * lam ** -2 * sd[3] ** 2
              + ((-c(o) * c(p) * c(k)) * x + (c(o) * c(p) * s(k)) * y - c(o) * s(p) * z) ** 2 * lam ** -2 * sd[4] ** 2
              + ((s(o) * c(k) + c(o) * s(p) * s(k)) * x + (-s(o) * s(k) + c(o) * s(p) * c(k)) * y) ** 2
              * lam ** -2 * sd[5] ** 2
              + (m[0, 2] ** 2 * sxj ** 2 + m[1, 2] ** 2 * syj ** 2 + m[2, 2] ** 2 * szj ** 2) * lam ** -2 + sd[2] ** 2)
        assert np.allclose(np.sqrt([vx, vy, vz]), r.points_std_eq410[j], rtol=1e-9)


def test_rigorous_point_sigma_matches_monte_carlo(apollo_18_23):
    """Propagated σ of transformed points = scatter of re-transformed points
    when parameters and model coordinates are drawn from their covariance."""
    project, r = apollo_18_23
    rng = np.random.default_rng(11)
    K = 4000
    P = rng.multivariate_normal(r.parameters, r.parameters_covariance, K)
    L = np.linalg.cholesky(r.lsq.variance_factor * project.model_points_cov[:3])
    draws = np.empty((K, 3, 3))
    for i in range(K):
        x = project.model_points[:3] + np.einsum("nij,nj->ni", L, rng.standard_normal((3, 3)))
        draws[i] = inverse_transformation(P[i], x)[0]
    mc = draws.std(axis=0, ddof=1)
    # σ of a sample σ is about σ/sqrt(2K) = 1.1 %; allow 4.5 %.
    assert np.allclose(mc, r.points_std[:3], rtol=0.045)


def test_fixed_and_weighted_parameters():
    rng = np.random.default_rng(2)
    ground = rng.uniform(-1000, 1000, (6, 3))
    truth = np.array([10.0, 20.0, 30.0, 0.1, 0.2, 0.3, 0.01])
    model, _ = transformation_model(np.tile(truth, (6, 1)), ground)
    model += rng.normal(0, 1e-4, model.shape)
    kw = dict(model_cov=np.full(3, 1e-4), ground_cov=np.full(3, 0.5), sigma0=1e-4, scale="a priori")
    free = threed(model, ground, **kw)
    fixed = threed(model, ground, parameters={"scale": ParameterSpec("fixed", 0.01)}, **kw)
    assert fixed.parameters[6] == 0.01 and fixed.parameters_std[6] == 0.0
    assert fixed.lsq.redundancy == free.lsq.redundancy + 1
    assert fixed.lsq.n_unknowns == free.lsq.n_unknowns - 1
    tight = threed(model, ground, parameters={"scale": ParameterSpec("weighted", 0.01, 1e-12)}, **kw)
    assert np.allclose(tight.parameters, fixed.parameters, rtol=1e-8, atol=1e-8)
    assert np.allclose(tight.parameters_std[:6], fixed.parameters_std[:6], rtol=1e-6)
    loose = threed(model, ground, parameters={"scale": ParameterSpec("weighted", 0.02, 1e3)}, **kw)
    assert np.allclose(loose.parameters_std, free.parameters_std, rtol=1e-6)


def test_fixed_ground_and_check_points():
    rng = np.random.default_rng(3)
    ground = rng.uniform(-1000, 1000, (7, 3))
    truth = np.array([0.0, 0.0, 0.0, 0.05, -0.02, 1.0, 0.5])
    model, _ = transformation_model(np.tile(truth, (7, 1)), ground)
    model += rng.normal(0, 1e-3, model.shape)
    r = threed(model[:5], ground[:5], model_cov=np.full(3, 1e-3), ground_cov=None, sigma0=1e-3,
               points=model[5:], points_ids=["c1", "c2"], check_ground={"c1": ground[5], "c2": ground[6]})
    assert np.all(r.control_std == 0)
    assert r.lsq.redundancy == 15 - 7
    assert r.check_ids == ["c1", "c2"]
    assert np.allclose(r.check_errors, r.points_ground - ground[5:])
    assert np.all(np.abs(r.check_errors) < 5 * r.check_std)


def test_simulation_coverage_and_reproducibility():
    """The 1975 paper's case: 25 control points, 5×5 over 125 km × 125 km,
    model σ 0.1 m, ground σ 10 m."""
    g = np.array([[x, y, 0.0] for x in np.linspace(0, 125e3, 5) for y in np.linspace(0, 125e3, 5)])
    sim = simulate(g, ground_cov=np.full(3, 10.0), model_cov=np.full(3, 0.1), scale=1.0,
                   rotation=(0.02, -0.01, 0.5), cases=300, seed=7)
    assert all(s == "converged" for s in sim.status)
    # With 300 cases × 7 parameters the pooled 1σ/2σ/3σ fractions must agree
    # with the normal law inside a 99.9 % binomial interval.
    from sapgo.statistics import coverage
    for c in coverage(sim.true_errors, sim.std, confidence=0.999):
        assert c.consistent, c
    # Expected RMS from the stated σ: translations ≈ 10/√25 = 2 m (plus model part).
    assert np.allclose(sim.expected_rms()[:3], np.sqrt(4 + 0.1 ** 2 / 25), rtol=0.01)
    one = simulate(g, ground_cov=np.full(3, 10.0), model_cov=np.full(3, 0.1), scale=1.0,
                   rotation=(0.02, -0.01, 0.5), cases=1, seed=7)
    assert np.array_equal(one.estimates[0], sim.estimates[0])


def test_surface_orientation_closed_form():
    """iid σ per axis: σ of the translations is σ/√n, of ω and φ is
    σ_Z/sqrt(Σ y²) and σ_Z/sqrt(Σ x²) for a level grid (small-angle form)."""
    g = np.array([[x, y, 0.0] for x in np.linspace(-2e3, 2e3, 5) for y in np.linspace(-1e3, 1e3, 3)])
    sig = np.array([2.0, 3.0, 5.0])
    res = surface_orientation(g, np.broadcast_to(np.diag(sig ** 2), (15, 3, 3)))
    assert np.allclose(res.std[:3], sig / np.sqrt(15))
    sum_x2, sum_y2 = np.sum(g[:, 0] ** 2), np.sum(g[:, 1] ** 2)
    assert res.std[3] == pytest.approx(sig[2] / np.sqrt(sum_y2), rel=1e-9)
    assert res.std[4] == pytest.approx(sig[2] / np.sqrt(sum_x2), rel=1e-9)
    # κ from X residuals against y and Y against x.
    assert res.std[5] == pytest.approx(1 / np.sqrt(sum_y2 / sig[0] ** 2 + sum_x2 / sig[1] ** 2), rel=1e-9)


def test_threed_rejects_too_few_and_collinear_points():
    from sapgo.errors import InputError
    ground = np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]])
    with pytest.raises(InputError, match="collinear"):
        threed(ground * 1e-3, ground, model_cov=np.full(3, 1e-5), ground_cov=np.full(3, 1.0))
    with pytest.raises(InputError, match="three"):
        threed(ground[:2], ground[:2], model_cov=np.full(3, 1e-5), ground_cov=np.full(3, 1.0))


def test_variance_factor_test_rejects_at_its_level():
    """Under correct σ the χ² test of m0 rejects in about α of the cases;
    with σ stated twice too small it rejects nearly always."""
    from sapgo.statistics import variance_factor_test
    g = np.array([[x, y, 0.0] for x in np.linspace(0, 1e4, 3) for y in np.linspace(0, 1e4, 3)])
    sim = simulate(g, ground_cov=np.full(3, 1.0), model_cov=np.full(3, 1e-3), scale=1e-4, cases=400, seed=3)
    r = 3 * 9 + 3 * 9 - (7 + 3 * 9)
    rejected = [not variance_factor_test(s, sim.sigma0_apriori, r).consistent for s in sim.sigma0]
    # Binomial(400, 0.05): mean 20, sd 4.4; accept 5..38 (beyond ±3.4 sd).
    assert 5 <= sum(rejected) <= 38
    too_small = [not variance_factor_test(2 * s, sim.sigma0_apriori, r).consistent for s in sim.sigma0]
    assert np.mean(too_small) > 0.95
    assert variance_factor_test(1.0, 1.0, 0) is None


@pytest.mark.parametrize("attitude", ["level", "wall"])
def test_surface_tilt_sigma_matches_monte_carlo_for_any_attitude(attitude):
    """σ of the normal's direction against the scatter of the best-fitting
    plane's normal through perturbed points (4000 draws: ±1.1 % per σ)."""
    g = np.array([[x, y, 0.0] for x in np.linspace(-2e3, 2e3, 5) for y in np.linspace(-1e3, 1e3, 3)])
    C = np.broadcast_to(np.diag([4.0, 9.0, 25.0]), (15, 3, 3))
    if attitude == "wall":
        R = np.array([[0.0, 0, 1], [0, 1, 0], [1, 0, 0]])
        g, C = g @ R.T, R @ C @ R.T
    res = surface_orientation(g, C)
    rng = np.random.default_rng(8)
    L = np.linalg.cholesky(C[0])

    def normal(P):
        return np.linalg.svd(P - P.mean(axis=0))[2][2]
    n0 = normal(g)
    d = []
    for _ in range(4000):
        n = normal(g + rng.standard_normal(g.shape) @ L.T)
        d.append(n * np.sign(n @ n0) - n0)
    mc = np.sqrt(np.linalg.eigvalsh(np.cov(np.array(d).T)).max())
    assert mc == pytest.approx(res.tilt_std_max, rel=0.045)


def test_weak_control_falls_back_to_the_dense_solver(apollo_18_23):
    """With ground σ of 10⁷ m the reduced system loses the digits to see full
    rank; the dense Jacobian decides, and both give the same σ."""
    project, _ = apollo_18_23
    kw = dict(model_cov=project.model_control_cov, ground_cov=np.full(3, 1e7), sigma0=project.sigma0)
    r = threed(project.model_control, project.ground_control, **kw)
    assert r.lsq.converged
    assert r.parameters_std[5] / ARCSEC == pytest.approx(118.9, abs=0.1)


def test_simulation_wraps_angle_errors_and_threads_solver_options():
    g = np.array([[x, y, 0.0] for x in np.linspace(0, 1e4, 3) for y in np.linspace(0, 1e4, 3)])
    kw = dict(ground_cov=np.full(3, 1.0), model_cov=np.full(3, 1e-3), scale=1e-3, cases=20, seed=2)
    sim = simulate(g, rotation=np.radians([10.0, 20.0, 200.0]), **kw)
    assert np.all(np.abs(sim.true_errors[:, 3:6]) < 5 * sim.std[:, 3:6])
    capped = simulate(g, rotation=np.radians([10.0, 20.0, 200.0]), max_iterations=1, **kw)
    assert set(capped.status) == {"max_iterations"}
    assert np.all(np.isnan(capped.true_rms()))  # no converged case to take statistics over
    with pytest.raises(TypeError):
        simulate(g, bogus=1, **kw)


def test_negative_scale_is_reported(apollo_18_23):
    # All three angles held, ω 180° off the data: the best fit is a
    # reflection (λ < 0), which must not pass silently.
    project, _ = apollo_18_23
    fixed = {"omega": ParameterSpec("fixed", np.pi), "phi": ParameterSpec("fixed", 0.0),
             "kappa": ParameterSpec("fixed", np.radians(0.94))}
    r = threed(project.model_control, project.ground_control, model_cov=project.model_control_cov,
               ground_cov=project.ground_control_cov, sigma0=project.sigma0, parameters=fixed)
    assert r.parameters[6] < 0
    assert any("reflection" in note for note in r.notes)
