"""The Krumm-format features beyond plain fixed networks, each on a synthetic
network with known truth written by the test itself: GNSS baselines with
their 3×3 covariance, a weighted (dyn) datum, scale and additive constant of
distances, restrictions (hard conditions), correlated distances, position
angles, trigonometric height differences, angles to reference points oriented
by errorless azimuths, unit marks, ``#`` in ids and comments; the new
observation models' Jacobians against central differences; and hostile input
per new section (one line with file, line and field, every problem listed).

Where the problem is linear (baselines, levelling, observed coordinates,
linear restrictions) the adjustment is compared with the weighted
least-squares solution computed here directly; where it is not, error-free
observations must return the truth exactly and noisy ones the estimates
within their σ.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from sapgo.errors import InputError
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import check_group_jacobian, solve
from sapgo.observations import (
    baseline,
    calibrated_group,
    coordinate,
    coordinate_difference,
    horizontal_angle_group,
    horizontal_distance_group,
    position_angle,
    stack_groups,
)

GON = math.pi / 200
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "krumm-networks"
BENCH = Path(__file__).resolve().parents[1] / "bench" / "krumm_collection.py"


def write(tmp_path: Path, text: str, name: str = "net.dat") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def adjust(path: Path, **kw):
    net = read_krumm(path)
    problem = krumm_problem(net)
    return net, problem, solve(problem, **kw)


def coords_block(points: dict[str, tuple[float, ...]]) -> str:
    return "\n".join(f"{p} " + " ".join(repr(float(v)) for v in xyz) for p, xyz in points.items())


def azimuth(a, b) -> float:
    return math.atan2(b[0] - a[0], b[1] - a[1]) % (2 * math.pi)


def spd(rng: np.random.Generator, k: int, scale: float) -> np.ndarray:
    """A random symmetric positive definite k×k matrix of size ~scale²."""
    A = rng.normal(size=(k, k))
    return scale ** 2 * (A @ A.T / k + 0.3 * np.eye(k))


def gls(A: np.ndarray, l: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares ``min (l − A x)ᵀ C⁻¹ (l − A x)``: x and (AᵀC⁻¹A)⁻¹."""
    W = np.linalg.inv(C)
    N = A.T @ W @ A
    Q = np.linalg.inv(N)
    return Q @ A.T @ W @ l, Q


# -- Jacobians of the new observation models --------------------------------------

rng = np.random.default_rng(20250101)


def test_jacobian_position_angle_all_directions():
    s = rng.uniform(-1000, 1000, (60, 3)) + 3000
    a = s + rng.uniform(-800, 800, (60, 3))
    b = s + rng.uniform(-800, 800, (60, 3))
    pred = position_angle(s, a, b)[0][:, 0]
    u, v = a - s, b - s
    cos = np.einsum("ij,ij->i", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(pred, np.arccos(cos), atol=1e-12)
    assert check_group_jacobian(position_angle, s, a, b, rel_step=1e-7) < 1e-6
    # extra components beyond X, Y, Z have zero derivatives
    s4, a4, b4 = (np.hstack([x, rng.normal(size=(60, 1))]) for x in (s, a, b))
    _, jac = position_angle(s4, a4, b4)
    assert all(np.all(J[:, :, 3] == 0) for J in jac)


def test_jacobian_baseline_coordinate_models():
    a, b = rng.normal(size=(10, 3)) * 1e3, rng.normal(size=(10, 3)) * 1e3
    assert check_group_jacobian(baseline, a, b) < 1e-8
    comp = rng.integers(0, 3, 10)
    assert check_group_jacobian(lambda x, y: coordinate_difference(x, y, comp), a, b) < 1e-8
    assert check_group_jacobian(lambda x: coordinate(x, comp), a) < 1e-8
    np.testing.assert_array_equal(baseline(a, b)[0], b - a)


def test_jacobian_calibrated_and_stacked_groups():
    pts = rng.uniform(0, 2000, (6, 2)) + 1000
    frm, to = np.array([0, 1, 2, 3]), np.array([4, 5, 4, 5])
    s = np.hypot(*(pts[to] - pts[frm]).T)
    g = horizontal_distance_group(frm, to, s, 0.001)
    cal = calibrated_group(g, scale=("calibration", 0), constant=("calibration", 1))
    m = np.full((4, 1), 1.0001)
    c = np.full((4, 1), 0.02)
    assert check_group_jacobian(cal.model, pts[frm], pts[to], m, c, rel_step=1e-7) < 1e-6
    pred, _ = cal.model(pts[frm], pts[to], m, c)
    np.testing.assert_allclose(pred[:, 0], (s - 0.02) / 1.0001, rtol=1e-14)
    # a stack of a distance and an angle: each row is its part, zero elsewhere
    ang = horizontal_angle_group(frm, to, np.array([1, 2, 3, 4]), np.ones(4), 1e-5)
    st = stack_groups([g, ang], np.broadcast_to(np.eye(2) * 1e-6, (4, 2, 2)), name="mix")
    blocks = [pts[idx] for _, idx in st.uses]
    assert check_group_jacobian(st.model, *blocks, rel_step=1e-7) < 1e-6
    pred, jac = st.model(*blocks)
    assert pred.shape == (4, 2) and np.all(jac[0][:, 1, :] == 0) and np.all(jac[2][:, 0, :] == 0)


@pytest.mark.parametrize("text", [
    "(xG-xH)^2+(yG-yH)^2-1440.6^2",
    "sqrt((xG-xH)^2 + (yG-yH)^2) - 1440.6",
    "atan2(xH-xG, yH-yG) - 1.2 + sin(xG/1000)*cos(yH/1000) - exp(-xH/2000) + log(yG) * tan(0.1)",
    "-xG^2/yH**-1 + 2*(xH - -yG)",
])
def test_restriction_gradient_is_exact(tmp_path, text):
    p = write(tmp_path, "[Coordinates]\nG 1234.5 876.5\nH 2100.25 1500.75\n[Datum]\nfix xG\n[Distances]\n"
                        f"G H 1000 0.01\n[Restrictions]\n{text}\n")
    cond = read_krumm(p).conditions[0]
    x = np.array([{"xG": 1234.5, "xH": 2100.25, "yG": 876.5, "yH": 1500.75}[n] for n in cond.names])
    v, g = cond.evaluate(x)
    h = 1e-4
    fd = np.array([(cond.evaluate(x + h * e)[0] - cond.evaluate(x - h * e)[0]) / (2 * h) for e in np.eye(x.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9 * max(1.0, abs(v)))


# -- GNSS baselines ---------------------------------------------------------------

GNSS_TRUTH = {"A": (402.35087, -4652995.30109, 4349760.77753), "B": (8086.03178, -4642712.84739, 4360439.08326),
              "C": (12046.5808, -4649394.0824, 4353160.0645), "D": (-3081.5831, -4643107.3692, 4359531.1234),
              "E": (-4919.3388, -4649361.2199, 4352934.4548), "F": (1518.8012, -4648399.1454, 4354116.6914)}
PAIRS = [("A", "C"), ("A", "E"), ("B", "C"), ("B", "D"), ("D", "C"), ("D", "E"), ("F", "A"), ("F", "C"),
         ("F", "E"), ("F", "D"), ("F", "B"), ("B", "F")]


def gnss_file(r: np.random.Generator, diagonal: bool = False) -> tuple[str, list[np.ndarray], np.ndarray]:
    lines, covs, obs = [], [], []
    for a, b in PAIRS:
        C = np.diag(np.diag(spd(r, 3, 0.005))) if diagonal else spd(r, 3, 0.005)
        d = np.subtract(GNSS_TRUTH[b], GNSS_TRUTH[a]) + np.linalg.cholesky(C) @ r.normal(size=3)
        covs.append(C)
        obs.append(d)
        cov = (" ".join(repr(float(np.sqrt(C[k, k]))) for k in range(3)) if diagonal else
               " ".join(repr(float(C[i, j])) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))))
        lines.append(f"{a} {b} " + " ".join(repr(float(v)) for v in d) + " " + cov)
    approx = {p: tuple(np.add(x, 0.0 if p in "AB" else 0.37)) for p, x in GNSS_TRUTH.items()}
    text = (f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix xA yA zA xB yB zB\n[Sigma0]\n1\n"
            "% GNSS baselines: dx dy dz [m] and the covariance, upper triangle row-wise [m^2]\n"
            "[3DBaseline]\n" + "\n".join(lines) + "\n")
    return text, covs, np.array(obs)


def test_gnss_baselines_equal_the_direct_weighted_solution(tmp_path):
    """Baselines are linear: the adjustment must be the GLS solution with the
    full 3×3 covariances exactly, values and covariance."""
    text, covs, obs = gnss_file(np.random.default_rng(7))
    net, problem, res = adjust(write(tmp_path, text))
    assert net.dimension == 3 and len(net.clusters) == len(PAIRS)
    assert [o.kind for o in net.observations[:3]] == ["vector dx", "vector dy", "vector dz"]
    np.testing.assert_array_equal(net.clusters[0].covariance, covs[0])
    free = ["C", "D", "E", "F"]
    col = {p: 3 * k for k, p in enumerate(free)}
    A = np.zeros((3 * len(PAIRS), 12))
    l = obs.reshape(-1).copy()
    for i, (a, b) in enumerate(PAIRS):
        for p, sgn in ((a, -1.0), (b, 1.0)):
            if p in col:
                A[3 * i:3 * i + 3, col[p]:col[p] + 3] += sgn * np.eye(3)
            else:
                l[3 * i:3 * i + 3] -= sgn * np.asarray(GNSS_TRUTH[p])
    C = np.zeros((3 * len(PAIRS),) * 2)
    for i, Ci in enumerate(covs):
        C[3 * i:3 * i + 3, 3 * i:3 * i + 3] = Ci
    x, Q = gls(A, l, C)
    ids = problem.parameter_sets["points"].ids
    got = np.concatenate([res.values["points"][ids.index(p)] for p in free])
    np.testing.assert_allclose(got, x, atol=2e-7)
    order = [res.labels.index(f"points[{p}].{c}") for p in free for c in "xyz"]
    np.testing.assert_allclose(res.covariance("a priori")[np.ix_(order, order)], Q, rtol=1e-8, atol=1e-14)
    # and the truth within its covariance (χ² with 12 degrees of freedom, p = 0.999: 32.9)
    e = got - np.concatenate([GNSS_TRUTH[p] for p in free])
    assert e @ np.linalg.solve(Q, e) < 32.9


def test_gnss_three_sigmas_equal_a_diagonal_covariance(tmp_path):
    text, covs, _ = gnss_file(np.random.default_rng(11), diagonal=True)
    _, _, r1 = adjust(write(tmp_path, text, "a.dat"))
    six = []
    for ln in text.splitlines():
        tok = ln.split()
        if len(tok) == 8 and tok[0] in GNSS_TRUTH:
            s = [float(t) for t in tok[5:]]
            ln = " ".join(tok[:5] + [repr(s[0] ** 2), "0", "0", repr(s[1] ** 2), "0", repr(s[2] ** 2)])
        six.append(ln)
    _, _, r2 = adjust(write(tmp_path, "\n".join(six) + "\n", "b.dat"))
    np.testing.assert_allclose(r1.values["points"], r2.values["points"], atol=1e-9)
    np.testing.assert_allclose(r1.std("points"), r2.std("points"), rtol=1e-9)


# -- weighted (dyn) datum -----------------------------------------------------------

LEVEL_TRUTH = {"1": 100.0, "2": 103.217, "3": 101.554, "4": 99.871, "5": 104.912, "6": 102.003}
LINES = [("1", "2", 800), ("2", "3", 650), ("3", "4", 900), ("4", "1", 1200), ("1", "5", 700), ("5", "6", 500),
         ("6", "3", 1100), ("2", "5", 950), ("4", "6", 1300)]


def levelling(r: np.random.Generator, datum: str, observed_heights: dict[str, float]) -> str:
    approx = {p: float(observed_heights.get(p, h + 0.02)) for p, h in LEVEL_TRUTH.items()}
    obs = "\n".join(f"{a} {b} {LEVEL_TRUTH[b] - LEVEL_TRUTH[a] + r.normal(0, 0.001 * math.sqrt(L / 1000))!r} {L}"
                    + (" 0.001" if k == 0 else "") for k, (a, b, L) in enumerate(LINES))
    return (f"[Coordinates]\n" + "\n".join(f"{p} {h!r}" for p, h in approx.items()) + f"\n[Datum]\n{datum}\n"
            f"[Sigma0]\n1 mm\n[LevelledHeightDifferences]\n{obs}\n")


def test_dyn_datum_with_covariance_equals_the_direct_weighted_solution(tmp_path):
    r = np.random.default_rng(3)
    C = spd(r, 3, 0.004)
    dpts = ["1", "3", "5"]
    measured = np.array([LEVEL_TRUTH[p] for p in dpts]) + np.linalg.cholesky(C) @ r.normal(size=3)
    lower = "\n".join(f"{p} " + " ".join(repr(float(C[k, j])) for j in range(k + 1)) for k, p in enumerate(dpts))
    text = levelling(r, "dyn\n" + lower, dict(zip(dpts, measured)))
    net, problem, res = adjust(write(tmp_path, text))
    assert [o.kind for o in net.observations[-3:]] == ["coordinate z"] * 3 and len(net.clusters) == 1
    np.testing.assert_allclose(net.clusters[0].covariance, C, rtol=1e-15)
    # direct: unknowns all six heights; levelling and the three observed heights
    ids = list(LEVEL_TRUTH)
    A, l, var = [], [], []
    for o in net.observations[:len(LINES)]:
        row = np.zeros(6)
        row[ids.index(o.points[1])], row[ids.index(o.points[0])] = 1.0, -1.0
        A.append(row), l.append(o.value), var.append(o.sigma ** 2)
    for p in dpts:
        row = np.zeros(6)
        row[ids.index(p)] = 1.0
        A.append(row)
    l = np.concatenate([l, measured])
    Cfull = np.zeros((len(l),) * 2)
    Cfull[:len(LINES), :len(LINES)] = np.diag(var)
    Cfull[len(LINES):, len(LINES):] = C
    x, Q = gls(np.array(A), l, Cfull)
    np.testing.assert_allclose(res.values["points"][:, 0], x, atol=1e-9)
    np.testing.assert_allclose(res.covariance("a priori"), Q, rtol=1e-8, atol=1e-16)
    assert res.redundancy == len(LINES) + 3 - 6
    # the same matrix as the upper triangle and in full gives the same network
    upper = "\n".join(f"{p} " + " ".join(repr(float(C[k, j])) for j in range(k, 3)) for k, p in enumerate(dpts))
    full = "\n".join(f"{p} " + " ".join(repr(float(C[k, j])) for j in range(3)) for k, p in enumerate(dpts))
    for i, form in enumerate((upper, full)):
        t2 = text.replace(lower, form)
        _, _, r2 = adjust(write(tmp_path, t2, f"f{i}.dat"))
        np.testing.assert_allclose(r2.values["points"], res.values["points"], atol=1e-12)


def test_dyn_sigma_zero_is_fixed_and_sigmas_weight(tmp_path):
    r = np.random.default_rng(5)
    heights = {"1": LEVEL_TRUTH["1"], "4": LEVEL_TRUTH["4"]}
    t_fix = levelling(np.random.default_rng(9), "fix 1 4", heights)
    t_dyn0 = levelling(np.random.default_rng(9), "dyn\n1 0\n4 0", heights)
    net0, _, r0 = adjust(write(tmp_path, t_dyn0, "a.dat"))
    _, _, rf = adjust(write(tmp_path, t_fix, "b.dat"))
    assert net0.fixed == {"1": {"z"}, "4": {"z"}} and not net0.clusters
    np.testing.assert_allclose(r0.values["points"], rf.values["points"], atol=1e-12)
    np.testing.assert_allclose(r0.std("points"), rf.std("points"), rtol=1e-12)
    # σ per point: uncorrelated observed heights; the weighted mean moves with σ
    t_s = levelling(r, "dyn\n1 0.002\n4 0.002", {"1": LEVEL_TRUTH["1"] + 0.003, "4": LEVEL_TRUTH["4"]})
    net_s, _, rs = adjust(write(tmp_path, t_s, "c.dat"))
    assert [o.sigma for o in net_s.observations if o.kind == "coordinate z"] == [0.002, 0.002]
    assert 0 < rs.std("points")[0, 0] < 0.002


def test_dyn_in_a_plane_network_names_components(tmp_path):
    """``xB 0.01`` rows and a bare id (both components) give the same datum."""
    base = ("[Coordinates]\nB 0 0\nC 1000 10\nD 1990 -5\n[Datum]\ndyn\n{dyn}\n[Distances]\nB C 1000.06 0.005\n"
            "C D 990.2 0.005\nB D 1990.0\n[Angles]\nC B D 199.5 0.002\n")
    _, _, r1 = adjust(write(tmp_path, base.format(dyn="xB 0.01\nyB 0.01\nxD 0.02\nyD 0.02"), "a.dat"))
    _, _, r2 = adjust(write(tmp_path, base.format(dyn="B 0.01\nD 0.02"), "b.dat"))
    np.testing.assert_allclose(r1.values["points"], r2.values["points"], atol=1e-12)


# -- scale and additive constant (EDM calibration) -------------------------------------

EDM_TRUTH = {"P1": (1000.0, 1000.0), "P2": (3120.5, 1210.3), "P3": (2480.2, 2890.6), "P4": (1210.7, 2610.4),
             "P5": (2010.1, 1905.2), "P6": (3350.8, 2410.9), "P7": (780.3, 1890.4)}


def edm_file(m: float, c: float, noise: float, r: np.random.Generator) -> str:
    pts = list(EDM_TRUTH)
    lines = []
    for i, a in enumerate(pts):
        for b in pts[i + 1:]:
            s = math.dist(EDM_TRUTH[a], EDM_TRUTH[b])
            ell = (s - c) / m + r.normal(0, noise)     # m·ℓ + c = s
            lines.append(f"{a} {b} {ell!r}" + (" 0.001" if not lines else ""))
    approx = {p: (x + (0.03 if p not in ("P1", "P2", "P3") else 0), y - 0.02 * (p not in ("P1", "P2", "P3")))
              for p, (x, y) in EDM_TRUTH.items()}
    return (f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix P1 P2 P3\n[Sigma0]\n1 mm\n[Distances]\n"
            + "\n".join(lines) + "\n[ApproximateScale]\n1\n[ApproximateAdditiveConstant]\n0\n")


def test_edm_scale_and_constant_exact_from_error_free_distances(tmp_path):
    net, problem, res = adjust(write(tmp_path, edm_file(1.000083, 0.0125, 0.0, np.random.default_rng(0))))
    assert [e.name for e in net.extra_unknowns] == ["scale", "additive constant"]
    m, c = res.values["calibration"][:, 0]
    assert m == pytest.approx(1.000083, abs=1e-11) and c == pytest.approx(0.0125, abs=1e-8)
    ids = problem.parameter_sets["points"].ids
    for p, xy in EDM_TRUTH.items():
        np.testing.assert_allclose(res.values["points"][ids.index(p)], xy, atol=1e-7)
    assert res.redundancy == 21 - 2 * 4 - 2


def test_edm_scale_and_constant_recovered_within_sigma(tmp_path):
    _, _, res = adjust(write(tmp_path, edm_file(0.999952, -0.0083, 0.001, np.random.default_rng(42))))
    (m, c), (sm, sc) = res.values["calibration"][:, 0], res.std("calibration", "a priori")[:, 0]
    assert abs(m - 0.999952) < 3 * sm and abs(c + 0.0083) < 3 * sc
    assert sm < 2e-5 and sc < 0.003                   # determined, not merely bounded


def test_additive_constant_of_signed_differences_along_a_line(tmp_path):
    """Positions along a calibration line written as height differences (the
    Mittermayer layout): the constant lengthens the magnitude, sign(ℓ)·c."""
    pos = {"1": 0.0, "2": 86.81, "3": 14.85, "4": 25.71, "5": 31.22, "6": 42.63}
    m, c = 0.99953, 0.0419
    pairs = [("1", "2"), ("1", "4"), ("1", "5"), ("2", "3"), ("2", "4"), ("2", "6"), ("3", "4"), ("3", "5"),
             ("5", "6"), ("4", "6")]
    obs = []
    for a, b in pairs:
        d = pos[b] - pos[a]
        obs.append(f"{a} {b} {(d - c * math.copysign(1, d)) / m!r} 1000" + (" 0.001" if not obs else ""))
    approx = "\n".join(f"{p} {v + (0.01 if p in '456' else 0)!r}" for p, v in pos.items())
    text = (f"[Coordinates]\n{approx}\n[Datum]\nfix 1 2 3\n[LevelledHeightDifferences]\n" + "\n".join(obs)
            + "\n[ApproximateScale]\n1\n[ApproximateAdditiveConstant]\n0.04\n")
    _, problem, res = adjust(write(tmp_path, text))
    np.testing.assert_allclose(res.values["calibration"][:, 0], [m, c], atol=1e-10)
    np.testing.assert_allclose(res.values["points"][:, 0], list(pos.values()), atol=1e-9)


# -- restrictions --------------------------------------------------------------------

def test_linear_restriction_equals_the_constrained_least_squares_solution(tmp_path):
    r = np.random.default_rng(13)
    text = levelling(r, "fix 1", {"1": LEVEL_TRUTH["1"]}) + "[Restrictions]\nh5 - h3 - 3.36\n"
    net, problem, res = adjust(write(tmp_path, text))
    assert net.conditions[0].names == ("h5", "h3") and net.conditions[0].targets == (("5", "z"), ("3", "z"))
    ids = list(LEVEL_TRUTH)[1:]
    A = np.zeros((len(LINES), 5))
    l = np.zeros(len(LINES))
    var = np.zeros(len(LINES))
    for i, o in enumerate(net.observations):
        l[i], var[i] = o.value, o.sigma ** 2
        for p, sgn in ((o.points[0], -1.0), (o.points[1], 1.0)):
            if p == "1":
                l[i] -= sgn * LEVEL_TRUTH["1"]
            else:
                A[i, ids.index(p)] += sgn
    x_u, Q_u = gls(A, l, np.diag(var))
    Cr = np.zeros((1, 5))
    Cr[0, ids.index("5")], Cr[0, ids.index("3")] = 1.0, -1.0
    K = Q_u @ Cr.T @ np.linalg.inv(Cr @ Q_u @ Cr.T)
    x = x_u - K @ (Cr @ x_u - 3.36)
    Q = Q_u - K @ Cr @ Q_u
    np.testing.assert_allclose(res.values["points"][1:, 0], x, atol=1e-9)
    np.testing.assert_allclose(res.covariance("a priori"), Q, atol=1e-16)
    assert res.redundancy == len(LINES) - 5 + 1
    h = res.values["points"][:, 0]
    assert h[4] - h[2] == pytest.approx(3.36, abs=1e-10)


def test_nonlinear_restriction_holds_exactly_with_a_constrained_covariance(tmp_path):
    truth = {"A": (0.0, 0.0), "B": (2000.0, 0.0), "G": (610.0, 820.0), "H": (1550.0, 950.0)}
    d_gh = math.dist(truth["G"], truth["H"])
    r = np.random.default_rng(17)
    dist = "\n".join(f"{a} {b} {math.dist(truth[a], truth[b]) + r.normal(0, 0.005)!r}" + (" 0.005" if k == 0 else "")
                     for k, (a, b) in enumerate([("A", "G"), ("B", "G"), ("A", "H"), ("B", "H"), ("G", "H")]))
    ang = (azimuth(truth["G"], truth["H"]) - azimuth(truth["G"], truth["A"])) % (2 * math.pi) / GON
    approx = {p: (x + 0.2, y - 0.1) if p in "GH" else (x, y) for p, (x, y) in truth.items()}
    base = (f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix A B\n[Distances]\n{dist}\n[Angles]\n"
            f"G A H {ang + 0.002!r} 0.001\n")
    _, _, free = adjust(write(tmp_path, base, "free.dat"))
    restricted = base + f"[Restrictions]\n(xG-xH)^2+(yG-yH)^2-{d_gh!r}^2\n"
    net, problem, res = adjust(write(tmp_path, restricted, "r.dat"))
    ids = problem.parameter_sets["points"].ids
    G, H = res.values["points"][ids.index("G")], res.values["points"][ids.index("H")]
    assert math.dist(G, H) == pytest.approx(d_gh, abs=1e-9)
    assert abs(math.dist(free.values["points"][2], free.values["points"][3]) - d_gh) > 1e-4   # it did constrain
    assert res.redundancy == free.redundancy + 1
    # no variance along the restriction's gradient; some across it
    cond = net.conditions[0]
    vals = {"xG": G[0], "yG": G[1], "xH": H[0], "yH": H[1]}
    _, grad = cond.evaluate([vals[n] for n in cond.names])
    g = np.zeros(res.n_unknowns)
    for n, d in zip(cond.names, grad):
        g[res.labels.index(f"points[{n[1:]}].{n[0]}")] = d
    Q = res.covariance("a priori")
    assert g @ Q @ g < 1e-12 * np.linalg.norm(g) ** 2 * np.trace(Q)
    assert np.all(np.diag(Q) > 0)
    # the same condition written as a distance gives the same adjustment
    root = base + f"[Restrictions]\nsqrt((xG - xH)^2 + (yG - yH)^2) - {d_gh!r}\n"
    _, _, res2 = adjust(write(tmp_path, root, "root.dat"))
    np.testing.assert_allclose(res2.values["points"], res.values["points"], atol=1e-9)
    np.testing.assert_allclose(res2.covariance(), res.covariance(), rtol=1e-7, atol=1e-15)


def test_restriction_in_a_free_network_keeps_the_minimum_trace_datum(tmp_path):
    """Inner constraints and a restriction together: both hold exactly."""
    pts = {"A": (0.0, 0.0), "B": (1000.0, 30.0), "C": (980.0, 1010.0), "D": (-20.0, 990.0)}
    r = np.random.default_rng(23)
    pairs = [("A", "B"), ("B", "C"), ("C", "D"), ("D", "A"), ("A", "C"), ("B", "D")]
    dist = "\n".join(f"{a} {b} {math.dist(pts[a], pts[b]) + r.normal(0, 0.003)!r}" + (" 0.003" if k == 0 else "")
                     for k, (a, b) in enumerate(pairs))
    approx = {p: (x + r.normal(0, 0.05), y + r.normal(0, 0.05)) for p, (x, y) in pts.items()}
    text = (f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfree A B C D\n[Distances]\n{dist}\n"
            "[Restrictions]\n(xA-xC)^2 + (yA-yC)^2 - 1400.0^2\n")
    net, problem, res = adjust(write(tmp_path, text))
    assert problem.datum is not None and len(problem.conditions) == 1
    v = res.values["points"]
    assert math.dist(v[0], v[2]) == pytest.approx(1400.0, abs=1e-9)
    corr = v - net.coordinates[:, :2]
    np.testing.assert_allclose(corr.sum(axis=0), 0.0, atol=1e-9)          # the translation constraints
    assert res.redundancy == 6 - 8 + 3 + 1


# -- correlated distances --------------------------------------------------------------

def test_correlated_distances_are_whitened_jointly(tmp_path):
    pts = {"A": (0.0, 0.0), "B": (1500.0, 100.0), "C": (700.0, 1300.0), "D": (800.0, 500.0)}
    lines = [("A", "D"), ("B", "D"), ("C", "D"), ("A", "B")]
    obs = {k: math.dist(pts[a], pts[b]) + e for k, ((a, b), e) in enumerate(zip(lines, (0.004, -0.006, 0.003, 0.0)))}
    approx = {p: (x + 0.05, y + 0.04) if p == "D" else (x, y) for p, (x, y) in pts.items()}
    head = f"[Coordinates]\n{coords_block(approx)}\n[Datum]\nfix A B C\n[Angles]\nD A B 80.0 0.01\n"
    corr = ("[CorrelatedDistances]\n"
            f"A D {obs[0]!r} 0.0004\nB D {obs[1]!r} 0.0002 0.0009\nC D {obs[2]!r} -0.0001 0.0003 0.0004\n")
    net, problem, res = adjust(write(tmp_path, head + corr))
    C = np.array([[4, 2, -1], [2, 9, 3], [-1, 3, 4]]) * 1e-4
    assert len(net.clusters) == 1 and net.clusters[0].members == (1, 2, 3)
    np.testing.assert_allclose(net.clusters[0].covariance, C)
    assert [o.sigma for o in net.observations[1:]] == pytest.approx([0.02, 0.03, 0.02])
    v = res.residuals["correlated distances"][0]
    va = res.residuals["angles"][0, 0]
    cost = v @ np.linalg.solve(C, v) + (va / (0.01 * GON)) ** 2
    assert res.cost == pytest.approx(cost, rel=1e-9)
    # a diagonal matrix is the same as plain distances
    diag = ("[CorrelatedDistances]\n"
            f"A D {obs[0]!r} 0.0004\nB D {obs[1]!r} 0 0.0009\nC D {obs[2]!r} 0 0 0.0004\n")
    plain = f"[Distances]\nA D {obs[0]!r} 0.02\nB D {obs[1]!r} 0.03\nC D {obs[2]!r} 0.02\n"
    _, _, r1 = adjust(write(tmp_path, head + diag, "d.dat"))
    _, _, r2 = adjust(write(tmp_path, head + plain, "p.dat"))
    np.testing.assert_allclose(r1.values["points"], r2.values["points"], atol=1e-12)
    np.testing.assert_allclose(r1.std("points"), r2.std("points"), rtol=1e-10)


# -- position angles, trigonometric height differences ------------------------------------

def test_position_angles_and_slope_distances_return_the_truth(tmp_path):
    fixed = {"A": (500.0, 500.0, 500.0), "B": (1000.0, 1000.0, 500.0), "C": (1200.0, 1700.0, 520.0),
             "D": (750.0, 2000.0, 480.0)}
    N = np.array([900.0, 1200.0, 1500.0])
    angs = []
    for s, a, b in (("N", "B", "A"), ("N", "C", "B"), ("N", "D", "C"), ("N", "A", "D")):
        th = position_angle(N[None], np.array([fixed[a]]), np.array([fixed[b]]))[0][0, 0]
        angs.append(f"{s} {a} {b} {float(th / GON)!r}" + (" 0.001" if not angs else ""))
    dists = [f"N {p} {math.dist(N, x)!r}" + (" 0.01" if p == "A" else "") for p, x in fixed.items()]
    pts = {**fixed, "N": tuple(N + [0.4, -0.3, 0.2])}
    text = (f"[Coordinates]\n{coords_block(pts)}\n[Datum]\nfix A B C D\n[PositionAngles]\n" + "\n".join(angs)
            + "\n[SpatialDistances]\n" + "\n".join(dists) + "\n")
    net, problem, res = adjust(write(tmp_path, text))
    assert net.dimension == 3 and {o.kind for o in net.observations} == {"position angle", "slope distance"}
    np.testing.assert_allclose(res.values["points"][-1], N, atol=1e-8)


def test_trigonometric_height_differences_with_instrument_heights(tmp_path):
    H = {"1": 510.369, "2": 508.762, "3": 526.174}
    hi, ht = 1.55, 1.30
    text = ("[Coordinates]\n1 510.369\n2 508.7\n3 526.2\n[Datum]\nfix 1\n[LevelledHeightDifferences]\n"
            f"1 2 {H['2'] - H['1']!r} 1000 0.001\n[TrigonometricHeightDifferences]\n"
            f"1 3 {H['3'] + ht - H['1'] - hi!r} 0.003 {hi} {ht}\n2 3 {H['3'] - H['2']!r} 0.003 0 0\n")
    net, _, res = adjust(write(tmp_path, text))
    trig = [o for o in net.observations if o.kind == "trigonometric height difference"]
    assert len(trig) == 2 and trig[0].from_dh == hi and trig[0].to_dh == ht and trig[1].sigma == 0.003
    np.testing.assert_allclose(res.values["points"][:, 0], list(H.values()), atol=1e-10)


# -- reference points oriented by errorless azimuths ------------------------------------------

TRAVERSE = {"A": (8700.0, 3040.0), "B": (8478.139, 2483.826), "C": (8231.27, 2347.82), "D": (7982.42, 2239.72),
            "E": (7709.336, 2263.411), "F": (7300.0, 2500.0)}


def test_angles_to_reference_points_become_azimuths(tmp_path):
    """B→A and E→F are errorless azimuths to points without coordinates; the
    angles at B and E that use them equal azimuth observations B→C, E→D."""
    t = TRAVERSE

    def ang(s, b, f):
        return (azimuth(t[s], t[f]) - azimuth(t[s], t[b])) % (2 * math.pi)

    dist = "\n".join(f"{a} {b} {math.dist(t[a], t[b])!r}" + (" 0.016" if a == "B" else "")
                     for a, b in (("B", "C"), ("C", "D"), ("D", "E")))
    angles = [("C", "B", "D"), ("D", "C", "E"), ("B", "A", "C"), ("E", "D", "F")]
    coords = {p: (x + 0.02, y - 0.01) if p in "CD" else (x, y) for p, (x, y) in t.items() if p not in "AF"}
    head = (f"[Coordinates]\n{coords_block(coords)}\n[Datum]\nfix xB yB xE yE\n[Sigma0]\n1.6 cm\n"
            f"[Distances]\n{dist}\n")
    ref = (head + "[Angles]\n" + "\n".join(f"{s} {b} {f} {ang(s, b, f) / GON!r}" + (" 0.003" if k == 0 else "")
                                          for k, (s, b, f) in enumerate(angles))
           + f"\n[Azimuth]\nB A {azimuth(t['B'], t['A']) / GON!r}\nE F {azimuth(t['E'], t['F']) / GON!r}\n")
    net, problem, res = adjust(write(tmp_path, ref, "ref.dat"))
    conv = [o for o in net.observations if o.note]
    assert [(o.kind, o.points) for o in conv] == [("azimuth", ("B", "C")), ("azimuth", ("E", "D"))]
    assert "reference point A" in conv[0].note and "errorless azimuth B→A" in conv[0].note
    assert conv[0].value == pytest.approx(azimuth(t["B"], t["C"]), abs=1e-12)
    assert conv[1].value == pytest.approx(azimuth(t["E"], t["D"]), abs=1e-12)
    direct = (head + "[Angles]\n" + "\n".join(f"{s} {b} {f} {ang(s, b, f) / GON!r}" + (" 0.003" if k == 0 else "")
                                             for k, (s, b, f) in enumerate(angles[:2]))
              + f"\n[Azimuth]\nB C {azimuth(t['B'], t['C']) / GON!r} 0.003\nE D {azimuth(t['E'], t['D']) / GON!r}\n")
    _, _, r2 = adjust(write(tmp_path, direct, "direct.dat"))
    np.testing.assert_allclose(res.values["points"], r2.values["points"], atol=1e-12)
    np.testing.assert_allclose(res.covariance("a priori"), r2.covariance("a priori"), rtol=1e-9, atol=1e-18)
    ids = problem.parameter_sets["points"].ids
    for p in "CD":
        np.testing.assert_allclose(res.values["points"][ids.index(p)], t[p], atol=1e-8)
    # and in a free network the azimuths remove the rotation from the defect
    free = ref.replace("fix xB yB xE yE", "free B C D E")
    net3, prob3, r3 = adjust(write(tmp_path, free, "free.dat"))
    assert prob3.datum.rotation == () and r3.converged


# -- units, comments, names ---------------------------------------------------------------------

def test_unit_marks_equal_their_sections(tmp_path):
    head = "[Coordinates]\nA 0 0 10\nB 1000 0 10\nC 0 1000 11\n[Datum]\nfix A\n"
    a = read_krumm(write(tmp_path, head + "[Sigma0]\n1 mm\n[Angles,dms,s]\nA B C 270°00'00\" 3\n"
                                          "[Directions,gon,cc]\nB A 0.0 20\nB C 50.0\n"
                                          "[Distances,mm]\nA B 1000002 3\n[Azimuth,gon,mgon]\nA B 100 0.5\n"
                                          "[ZenithAngles,gon,mgon]\nA C 99.9 0.3 1.5 1.6\n", "a.dat"))
    b = read_krumm(write(tmp_path, head + "[Sigma0]\n1mm\n[Angles,dms]\nA B C 270°00'00\" 3\"\n"
                                          "[Directions]\nB A 0.0 20cc\nB C 50.0gon\n"
                                          "[Distances]\nA B 1000.002 3mm\n[Azimuth]\nA B 90°00'00\" 0.5mgon\n"
                                          "[ZenithAngles]\nA C 0.0999e3 0.3mgon 150cm 1.6\n", "b.dat"))
    assert a.sigma0 == b.sigma0 == pytest.approx(1e-3)
    assert len(a.observations) == len(b.observations) == 6
    for o, p in zip(a.observations, b.observations):
        assert (o.kind, o.points) == (p.kind, p.points)
        assert o.value == pytest.approx(p.value, rel=1e-14, abs=1e-14)
        assert o.sigma == pytest.approx(p.sigma, rel=1e-14)
        assert o.from_dh == pytest.approx(p.from_dh) and o.to_dh == pytest.approx(p.to_dh)
    assert b.observations[0].sigma_unit == "s" and b.observations[4].unit == "dms"
    assert b.observations[3].sigma == pytest.approx(0.003) and b.observations[0].sigma == pytest.approx(
        3 * math.pi / 648000)
    # a mark of the wrong kind is refused
    with pytest.raises(InputError, match="unit mark") as exc:
        read_krumm(write(tmp_path, head + "[Distances]\nA B 1000 3cc\n", "c.dat"))
    assert exc.value.line == 8 and exc.value.field == "sigma_c"


def test_hash_is_a_comment_only_where_a_word_begins(tmp_path):
    text = ("# a citation header, as GNU Gama's copies have\n[Project]\nAus#glei#chungs#rech#nung\n"
            "[Coordinates]\nSix#Mile 0 0\nB 1000 0   # a comment after data\nC 0 1000\n"
            "[Datum]\nfix xSix#Mile, ySix#Mile, yB\n[Distances]\nSix#Mile B 1000.01 0.01\n"
            "# Six#Mile C 2000.0   (a commented-out line)\nSix#Mile C 999.99\nB C 1414.2\n")
    net = read_krumm(write(tmp_path, text))
    assert net.ids == ["Six#Mile", "B", "C"] and net.project == "Aus#glei#chungs#rech#nung"
    assert len(net.observations) == 3 and net.fixed == {"Six#Mile": {"x", "y"}, "B": {"y"}}


def test_bare_point_ids_fix_every_component(tmp_path):
    text = ("[Coordinates]\nA 0 0 100\nB 1000 0 101\nC 0 1000 102\n[Datum]\nfix A B\n[Distances]\n"
            "A C 1000.0 0.01\nB C 1414.2\n[LevelledHeightDifferences]\nA C 2.0 1000 0.001\n")
    net = read_krumm(write(tmp_path, text))
    assert net.components == ("x", "y", "H") and net.fixed == {"A": {"x", "y", "z"}, "B": {"x", "y", "z"}}
    assert krumm_problem(net).parameter_sets["points"].fixed.tolist() == [[True] * 3, [True] * 3, [False] * 3]


# -- hostile input ---------------------------------------------------------------------------------

BASE = "[Coordinates]\nA 0 0 0\nB 1000 0 10\nC 0 1000 20\nD 1000 1000 30\n[Datum]\nfix A B\n"   # 7 lines
BASE1 = "[Coordinates]\nA 100\nB 101\nC 102\n[LevelledHeightDifferences]\nA B 1.0 1000 0.001\nB C 1.0 1000\n"


@pytest.mark.parametrize("text, line, field, words", [
    # weighted datum
    (BASE1 + "[Datum]\ndyn\nA 0.0025 -0.0015\nB -0.0015 0.0036 0.1\n", 10, "covariance", "fit no covariance"),
    (BASE1 + "[Datum]\ndyn\nA 0.0025 -0.0015\nB -0.0015\n", 10, "covariance", "variance that is not positive"),
    (BASE1 + "[Datum]\ndyn\nA 0.0025 0.001\nB -0.0015 0.0036\n", 11, "covariance", "not symmetric"),
    (BASE1 + "[Datum]\ndyn\nA 0.0025\nB 0.0030 0.0025\n", 10, "covariance", "not positive definite"),
    (BASE1 + "[Datum]\ndyn\nA -0.001\n", 10, "sigma", "must not be negative"),
    (BASE1 + "[Datum]\ndyn\nQ 0.001\n", 10, "Q", "names no point"),
    (BASE1 + "[Datum]\nfix A\ndyn\nA 0.001\n", 11, "A", "both fix"),
    (BASE1 + "[Datum]\nfree A B C\ndyn\nA 0.001\n", 11, "dyn", "cannot be combined"),
    (BASE + "[Datum]\ndyn\nxC 0.01\n0.01\n[Distances]\nA C 1000 0.01\n", 11, None, "dyn: expected"),
    (BASE + "[Datum]\ndyn\nC 0.0001 0\n[Distances]\nA C 1000 0.01\n", 10, "C", "must name one component"),
    # baselines
    (BASE + "[3DBaseline]\nA C 0 1000 20 1e-6 0 0 1e-6 0\n", 9, None, "5, 8 or 11 fields"),
    (BASE + "[3DBaseline]\nA C 0 1000 20 1e-6 2e-6 0 1e-6 0 1e-6\n", 9, "covariance", "not positive definite"),
    (BASE + "[3DBaseline]\nA C 0 1000 20 1e-6 0 0 -1e-6 0 1e-6\n", 9, "covariance", "not positive"),
    (BASE + "[3DBaseline]\nA E 0 1000 20 0.001 0.001 0.001\n", 9, "to", "not in [Coordinates]"),
    (BASE + "[3DBaseline]\nA C 0 1000 20 0.001 0.001 -0.001\n", 9, "sigma_dz", "positive"),
    # correlated distances
    (BASE + "[CorrelatedDistances]\nA C 1000 0.0009 0.0001\nB C 1414 0.0009 0.0001\nD C 1000 0.0009\n", 9,
     "covariance", "fit no"),
    (BASE + "[CorrelatedDistances]\nA C 1000 0.0009\nB C 1414 0.0009 0.0009\n", 9, "covariance",
     "not positive definite"),
    (BASE + "[CorrelatedDistances]\nA C 1000\n", 9, None, "row of the covariance"),
    # restrictions
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxC^2 + yQ^2 - 4\n", 11, "expression", "names no point"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxC == 3\n", 11, "expression", "unexpected character '='"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxC + \n", 11, "expression", "ends too early"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxC + yC) \n", 11, "expression", "after a complete"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\n__import__(1)\n", 11, "expression",
     "after a complete expression"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nsqrt(xC, yC)\n", 11, "expression", "1 argument"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxC; yC\n", 11, "expression", "unexpected character"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nC - 3\n", 11, "expression", "not a coordinate"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\n12 + 3\n", 11, "expression", "names no coordinate"),
    (BASE + "[Distances]\nA C 1000 0.01\n[Restrictions]\nxA - xB + 1000\n", 11, "expression", "only fixed"),
    # reference azimuths, position angles, extra unknowns, refused sections
    (BASE + "[Azimuth]\nA C 0.0\n[Distances]\nA C 1000 0.01\n", 9, "sigma", "errorless"),
    (BASE + "[Directions]\nA R 0.0 0.001\nA C 100\n[Azimuth]\nA R 50.0\n", 9, "target", "reference point"),
    (BASE + "[PositionAngles]\nC A B 250.0 0.001\n", 9, "value", "between 0 and 180"),
    (BASE + "[Distances]\nA C 1000 0.01\n[ApproximateScale]\n-1\n", 11, "scale", "positive"),
    (BASE1 + "[ApproximateScale]\n1 2\n", 9, None, "one number"),
    (BASE + "[Coordinates,Bdms,Ldms]\nP 44°51'42.44\" 291°10'03.11\"\n", 8, None, "ellipsoidal"),
])
def test_hostile_new_sections_name_file_line_field(tmp_path, text, line, field, words):
    p = write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        krumm_problem(read_krumm(p))
    e = exc.value
    assert e.file == str(p) and e.line == line and e.field == field, str(e)
    assert words in str(e) and "\n" not in str(e)


def test_every_problem_of_a_file_is_listed(tmp_path):
    text = ("[Coordinates]\nA 0 0\nB 1000 0\nC 0 1000\n[Datum]\nfix xA yA yB\n[Distances]\nA B 10x0 0.01\n"
            "A C 1000 0.01\n[Angles]\nA B Q 50.0 0.001\n[Foo]\nbar\n[Restrictions]\nxA +* 2\n")
    with pytest.raises(InputError) as exc:
        read_krumm(write(tmp_path, text))
    msg = str(exc.value)
    assert msg.count("line ") == 4 and "4 problems" in msg and "\n" not in msg
    for words in ("line 8, field 'value'", "line 11, field 'foresight'", "line 12: section [Foo]",
                  "line 15, field 'expression'"):
        assert words in msg, msg
    assert exc.value.line == 8 and exc.value.field == "value"


# -- the published networks through the benchmark script -----------------------------------------------

@pytest.mark.skipif(not DATA.is_dir(), reason=f"Krumm network data not found at {DATA}")
def test_benchmark_reproduces_the_shared_networks():
    spec = importlib.util.spec_from_file_location("krumm_collection", BENCH)
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench          # dataclasses look their module up there
    try:
        spec.loader.exec_module(bench)
    finally:
        del sys.modules[spec.name]
    outcomes = [bench.compare(p, 1e-6) for p in sorted(DATA.glob("*/*.dat"))]
    assert len(outcomes) == 8
    assert all(o.status == "reproduced" for o in outcomes), [(o.name, o.status, o.notes) for o in outcomes]
    assert max(o.coord_units for o in outcomes) <= 0.5 and max(o.sigma_dev for o in outcomes) <= 0.02


@pytest.mark.parametrize("line", ["A B 858.4272 1e308 0.005", "A B 1e300 0.005", "A B 858.4272 0.005 1e200",
                                  "A B 858.4272 99999999999"])
def test_absurd_magnitudes_are_one_line(tmp_path, line):
    # Found by bench/fuzz.py: σ_c = 1e308 overflowed σ² = σ_c² + s·σ_s² (OverflowError).
    from sapgo.errors import InputError
    from sapgo.io.krumm import read_krumm
    f = tmp_path / "net.dat"
    f.write_text("[Coordinates]\nA 0 0\nB 858 0\nC 0 500\n[Datum]\nfix xA yA yB\n[Distances]\n" + line +
                 "\nA C 500 0.005\nB C 991.3 0.005\n")
    with pytest.raises(InputError, match=r"net\.dat:8.*beyond"):
        read_krumm(f)
