"""Propagation of variance to derived quantities (sapgo.derived): analytic
Jacobians against differences, and the joint covariance of adjusted points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sapgo.derived import (QUANTITIES, derived, pair_derived, plane_angle, point_covariance, point_ids,
                           slope_angle)
from sapgo.errors import InputError
from sapgo.io.bundle_project import run_bundle_project
from sapgo.io.threed_project import load_threed_project, run_threed_project
from sapgo.lsq._derivatives import numerical_jacobian
from sapgo.threed import inverse_transformation

ROOT = Path(__file__).resolve().parents[1]
MODEL_22_27 = ROOT / "examples" / "apollo15" / "model_22-27.toml"
BLOCK = ROOT / "examples" / "block" / "project.toml"


@pytest.fixture(scope="module")
def threed_22_27():
    project = load_threed_project(MODEL_22_27)
    return project, run_threed_project(project)


@pytest.fixture(scope="module")
def block():
    return run_bundle_project(BLOCK)


def _pairs(rng: np.random.Generator, n: int = 7) -> tuple[np.ndarray, np.ndarray]:
    p = rng.uniform(-5000.0, 5000.0, (n, 3)) * [1, 1, 0.1]
    q = p + rng.uniform(-3000.0, 3000.0, (n, 3)) * [1, 1, 0.2]
    return p, q


# ---------------------------------------------------------------------------
# derived()

def _slope_f(v: np.ndarray):
    # Written with sqrt and arctan only, so that the complex step applies.
    d = v[3:] - v[:3]
    return np.arctan(d[2] / np.sqrt(d[0] ** 2 + d[1] ** 2))


def test_derived_analytic_and_numerical_jacobians_agree():
    rng = np.random.default_rng(3)
    x = np.concatenate(_pairs(rng, 1), axis=1).ravel()
    A = rng.normal(size=(6, 6))
    cov = A @ A.T * 25.0
    J = lambda v: slope_angle(v[:3], v[3:])[1]  # noqa: E731
    ana = derived(_slope_f, x, cov, jacobian=J)
    num = derived(_slope_f, x, cov)
    cs = derived(_slope_f, x, cov, method="complex-step")
    assert (ana.method, num.method, cs.method) == ("analytic", "central", "complex-step")
    assert np.allclose(ana.value, slope_angle(x[:3], x[3:])[0])
    assert num.jacobian == pytest.approx(ana.jacobian, rel=1e-7, abs=1e-14)
    assert cs.jacobian == pytest.approx(ana.jacobian, rel=1e-12, abs=1e-18)
    assert num.std[0] == pytest.approx(ana.std[0], rel=1e-7)
    assert cs.covariance[0, 0] == pytest.approx(ana.covariance[0, 0], rel=1e-12)


def test_derived_vector_function_labels_and_linear_case():
    # A linear map: J C Jᵀ exactly, whatever the step.
    L = np.array([[1.0, -1.0, 0.0], [0.5, 0.5, 2.0]])
    x = np.array([1e4, -3.0, 0.0])
    cov = np.diag([4.0, 1.0, 0.25])
    d = derived(lambda v: L @ v, x, cov, labels=["a", "b"])
    assert d.labels == ["a", "b"] and len(d) == 2
    # Central differences: rounding of f ≈ 10⁴ over a step scaled to |x_k| = 3.
    assert d.covariance == pytest.approx(L @ cov @ L.T, rel=1e-6)
    assert d.std == pytest.approx(np.sqrt(np.diag(L @ cov @ L.T)), rel=1e-6)
    assert d.correlation[0, 0] == pytest.approx(1.0)
    # A fixed unknown (zero variance) and a component exactly 0 take a sane step.
    d0 = derived(lambda v: v[0] * v[2], np.array([2.0, 0.0, 0.0]), np.diag([0.0, 0.0, 1.0]))
    assert d0.jacobian[0] == pytest.approx([0.0, 0.0, 2.0], abs=1e-9)
    assert d0.std[0] == pytest.approx(2.0, rel=1e-9)


def test_derived_refuses_bad_shapes():
    with pytest.raises(InputError, match="shape"):
        derived(lambda v: v.sum(), np.zeros(3), np.eye(2))
    with pytest.raises(InputError, match="symmetric"):
        derived(lambda v: v.sum(), np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(InputError, match="jacobian"):
        derived(lambda v: v.sum(), np.zeros(2), np.eye(2), jacobian=np.ones((1, 3)))


# ---------------------------------------------------------------------------
# two-point quantities and the plane angle: analytic Jacobian vs differences

@pytest.mark.parametrize("name", sorted(QUANTITIES))
def test_pair_quantity_jacobians_match_central_differences(name):
    fn = QUANTITIES[name]
    p, q = _pairs(np.random.default_rng(11))
    val, J = fn(p, q)
    assert val.shape == (7,) and J.shape == (7, 6)
    for k in range(len(val)):
        x = np.concatenate([p[k], q[k]])
        fd = numerical_jacobian(lambda v: fn(v[:3], v[3:])[0], x, rel_step=1e-7)[0]
        assert J[k] == pytest.approx(fd, rel=1e-5, abs=1e-9 * np.abs(J[k]).max())


def test_pair_quantities_values():
    p = np.array([[0.0, 0.0, 10.0]])
    q = np.array([[300.0, 400.0, 60.0]])
    v = {name: fn(p, q)[0][0] for name, fn in QUANTITIES.items()}
    assert v["horizontal_distance"] == pytest.approx(500.0)
    assert v["height_difference"] == pytest.approx(50.0)
    assert v["slope_distance"] == pytest.approx(np.sqrt(500.0 ** 2 + 50.0 ** 2))
    assert v["slope"] == pytest.approx(np.arctan(0.1))
    assert v["azimuth"] == pytest.approx(np.arctan2(300.0, 400.0))  # clockwise from north


def test_plane_angle_value_and_jacobian():
    rng = np.random.default_rng(5)
    horiz = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0]])
    tilted = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 100.0]])  # 45° about X
    theta, J = plane_angle(horiz, tilted)
    assert theta[0] == pytest.approx(np.pi / 4)
    faces = rng.uniform(-1000.0, 1000.0, (4, 2, 3, 3))
    theta, J = plane_angle(faces[:, 0], faces[:, 1])
    assert J.shape == (4, 18)
    for k in range(4):
        x = faces[k].ravel()
        fd = numerical_jacobian(lambda v: plane_angle(v[:9].reshape(3, 3), v[9:].reshape(3, 3))[0], x,
                                rel_step=1e-7)[0]
        assert J[k] == pytest.approx(fd, rel=1e-5, abs=1e-7 * np.abs(J[k]).max())


def test_pair_derived_scatters_and_correlates_pairs():
    rng = np.random.default_rng(2)
    values = rng.uniform(-1e3, 1e3, (4, 3))
    A = rng.normal(size=(12, 12))
    cov = A @ A.T
    pairs = np.array([[0, 1], [1, 2], [3, 0]])
    res = pair_derived(values, cov, pairs, "height_difference")
    # Δh is linear: the exact covariance from the differences of Z.
    L = np.zeros((3, 12))
    for r, (i, j) in enumerate(pairs):
        L[r, 3 * i + 2] -= 1.0
        L[r, 3 * j + 2] += 1.0
    assert res.covariance == pytest.approx(L @ cov @ L.T, rel=1e-10)
    assert res.jacobian.shape == (3, 12)
    # The same through derived() with a numerical Jacobian of all three at once.
    f = lambda v: np.array([v[3 * j + 2] - v[3 * i + 2] for i, j in pairs])  # noqa: E731
    num = derived(f, values.ravel(), cov)
    assert num.covariance == pytest.approx(res.covariance, rel=1e-8)


# ---------------------------------------------------------------------------
# joint covariance of the points of a THREED result

def test_threed_joint_covariance_reproduces_the_reported_blocks(threed_22_27):
    project, r = threed_22_27
    ids = ["126", "118", "110", "103", "8", "24"]   # pass points and control points
    values, C = point_covariance(r, ids)
    assert C.shape == (18, 18)
    assert np.allclose(C, C.T, rtol=1e-14, atol=0)
    assert np.linalg.eigvalsh(C).min() > 0
    for a, pid in enumerate(ids):
        block = C[3 * a:3 * a + 3, 3 * a:3 * a + 3]
        if pid in r.points_ids:
            k = r.points_ids.index(pid)
            assert np.array_equal(values[a], r.points_ground[k])
            assert np.array_equal(block, r.points_covariance[k])   # bit for bit
        else:
            k = r.control_ids.index(pid)
            assert np.array_equal(values[a], r.control_adjusted[k])
            assert np.sqrt(np.diag(block)) == pytest.approx(r.control_std[k], rel=1e-12)
    # Cross blocks of two transformed points: J_θ,i C_θ J_θ,jᵀ, with J_θ from
    # the project's own model coordinates.
    mp = project.model_points[[project.point_ids.index(i) for i in ids[:4]]]
    _, Jt, _ = inverse_transformation(r.parameters, mp)
    for a in range(4):
        for b in range(4):
            if a != b:
                expect = Jt[a] @ r.parameters_covariance @ Jt[b].T
                assert C[3 * a:3 * a + 3, 3 * b:3 * b + 3] == pytest.approx(expect, rel=1e-9, abs=1e-9)
    # The shared transformation errors: neighbouring heights strongly correlated.
    s = np.sqrt(np.diag(C))
    assert C[2, 5] / (s[2] * s[5]) > 0.8


def test_threed_a_priori_scaling_and_errors(threed_22_27):
    project, r = threed_22_27
    r0 = run_threed_project(project, scale="a priori")
    _, C = point_covariance(r, ["126", "118"])
    _, C0 = point_covariance(r0, ["126", "118"])
    assert C == pytest.approx(C0 * r.lsq.variance_factor, rel=1e-9)
    assert point_ids(r)[:len(r.points_ids)] == r.points_ids
    with pytest.raises(InputError, match="unknown point '999'"):
        point_covariance(r, ["126", "999"])
    with pytest.raises(InputError, match="twice"):
        point_covariance(r, ["126", "126"])


def test_threed_height_difference_by_derived_and_pair_derived_agree(threed_22_27):
    _, r = threed_22_27
    values, C = point_covariance(r, ["126", "118"])
    d = derived(lambda v: v[5] - v[2], values.ravel(), C)
    pd = pair_derived(values, C, [[0, 1]], "height_difference")
    assert d.std[0] == pytest.approx(pd.std[0], rel=1e-8)
    # Far below √(σ₁² + σ₂²): the two heights share the tilt errors.
    s1, s2 = np.sqrt(C[2, 2]), np.sqrt(C[5, 5])
    assert pd.std[0] < 0.7 * np.hypot(s1, s2)


# ---------------------------------------------------------------------------
# joint covariance of the points of a SAPGO-A block

def test_bundle_joint_covariance(block):
    ids = ["1", "2", "3", "10"]
    values, C = point_covariance(block, ids)
    for a, pid in enumerate(ids):
        k = block.point_ids.index(pid)
        assert np.array_equal(values[a], block.points[k])
        assert C[3 * a:3 * a + 3, 3 * a:3 * a + 3] == pytest.approx(block.points_covariance[k], rel=1e-9,
                                                                     abs=1e-15)
    assert np.linalg.eigvalsh(C).min() > 0
    assert np.abs(C[0:3, 3:6]).max() > 0.1 * np.sqrt(C[0, 0] * C[3, 3])   # neighbours: cross terms
    with pytest.raises(InputError, match="check point"):
        point_covariance(block, ["1", "20"])
