"""THREED: the weighted 7-parameter 3D conformal transformation (Wong 1974, §4).

Model coordinates of point j are related to its ground coordinates by
Eq. (4.1)::

    x_j = λ · M(ω, φ, κ) · (X_j − T)

Both the model coordinates (observations, Eq. 4.2) and the ground coordinates
of the control points (weighted parameters, Eq. 4.5) carry full 3×3
covariances; each of the seven parameters may be free, fixed or weighted
(Eq. 4.4). Units are SI throughout this module: metres and radians, λ
dimensionless (model metres per ground metre).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping, Sequence

import numpy as np

from ..errors import InputError, NumericalError
from ..geometry import angles_from_matrix, rotation_matrix, rotation_matrix_derivatives
from ..geometry.similarity import similarity_from_points
from ..lsq import LeastSquaresResult, ObservationGroup, Problem, Scale, Stop, solve

#: Names of the seven parameters, in the order of Eq. (4.2).
PARAMETERS = ("X_T", "Y_T", "Z_T", "omega", "phi", "kappa", "scale")


@dataclass(frozen=True)
class ParameterSpec:
    """How one transformation parameter enters the adjustment (Eq. 4.4).

    Attributes
    ----------
    mode : {"free", "fixed", "weighted"}
    value : float or None
        Held value (fixed) or measured value (weighted), SI units. For a free
        parameter an optional initial approximation.
    sigma : float or None
        Standard error of a weighted parameter, SI units.
    """

    mode: Literal["free", "fixed", "weighted"] = "free"
    value: float | None = None
    sigma: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("free", "fixed", "weighted"):
            raise InputError(f"parameter mode must be free, fixed or weighted, got {self.mode!r}")
        if self.mode in ("fixed", "weighted") and (self.value is None or not np.isfinite(self.value)):
            raise InputError(f"a {self.mode} parameter needs a finite value")
        if self.mode == "weighted" and not (self.sigma is not None and np.isfinite(self.sigma) and self.sigma > 0):
            raise InputError(f"a weighted parameter needs sigma > 0, got {self.sigma!r}")


def transformation_model(params: np.ndarray, ground: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Eq. (4.1) and its Jacobian, vectorised over points.

    Parameters
    ----------
    params : ndarray, shape (n, 7)
        (X_T, Y_T, Z_T, ω, φ, κ, λ) per point (the same row repeated).
    ground : ndarray, shape (n, 3)

    Returns
    -------
    model : ndarray, shape (n, 3)
    jacobians : [ndarray (n, 3, 7), ndarray (n, 3, 3)]
        With respect to the parameters and to the ground coordinates.
    """
    T, ang, lam = params[:, :3], params[:, 3:6], params[:, 6]
    M, dM = rotation_matrix_derivatives(ang[:, 0], ang[:, 1], ang[:, 2])
    d = ground - T
    Md = np.einsum("nij,nj->ni", M, d)
    model = lam[:, None] * Md
    J_ground = lam[:, None, None] * M
    J_par = np.empty(model.shape + (7,))
    J_par[:, :, :3] = -J_ground
    J_par[:, :, 3:6] = lam[:, None, None] * np.einsum("naij,nj->nia", dM, d)
    J_par[:, :, 6] = Md
    return model, [J_par, J_ground]


def inverse_transformation(params: np.ndarray, model: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground coordinates of model points, ``X = T + λ⁻¹ Mᵀ x`` (§4.2), with Jacobians.

    Parameters
    ----------
    params : ndarray, shape (7,)
    model : ndarray, shape (n, 3)

    Returns
    -------
    ground : ndarray, shape (n, 3)
    J_params : ndarray, shape (n, 3, 7)
    J_model : ndarray, shape (3, 3)
        ``λ⁻¹ Mᵀ``, the same for every point.
    """
    lam = params[6]
    M, dM = rotation_matrix_derivatives(*params[3:6])
    MtX = model @ M  # rows: Mᵀ x
    ground = params[:3] + MtX / lam
    J = np.empty(model.shape + (7,))
    J[:, :, :3] = np.eye(3)
    J[:, :, 3:6] = np.einsum("aji,nj->nia", dM, model) / lam
    J[:, :, 6] = -MtX / lam ** 2
    return ground, J, M.T / lam


@dataclass
class ThreedResult:
    """Outcome of :func:`threed`. SI units; angles in radians.

    Standard errors are a posteriori (scaled by the computed σ0, as THREED
    printed them) unless named ``*_apriori``.

    Attributes
    ----------
    parameters, parameters_std, parameters_std_apriori : ndarray, shape (7,)
        In the order of :data:`PARAMETERS`.
    parameter_modes : tuple of str
    parameters_covariance : ndarray, shape (7, 7), a posteriori
    control_ids : list of str
    control_adjusted, control_std : ndarray, shape (n, 3)
        Adjusted ground coordinates of the control points and their σ.
    model_residuals, ground_residuals : ndarray, shape (n, 3)
        Computed minus observed model coordinates, and adjusted minus measured
        ground coordinates (zero where the ground is fixed).
    points_ids : list of str
        Points transformed into the ground system (pass and check points).
    points_ground, points_std : ndarray, shape (k, 3)
    points_covariance : ndarray, shape (k, 3, 3)
    points_std_eq410 : ndarray, shape (k, 3)
        The same σ by Eq. (4.10): the parameters' variances (in the chosen
        scaling) and the stated model-coordinate variances, no covariances,
        as the 1974 program did.
    check_ids : list of str
    check_errors : ndarray, shape (c, 3)
        Transformed minus known ground coordinates of the check points.
    check_std : ndarray, shape (c, 3)
        σ of those differences: transformed σ and the known coordinates' σ.
    lsq : LeastSquaresResult
        Everything the engine knows (history, validity, full covariance).
        With a free translation its parameters refer to ``model_centre``:
        the adjustment runs on model coordinates reduced to their centroid,
        and its translation is ``T̃ = T + λ⁻¹ Mᵀ c`` (``parameters`` and their
        covariance are converted back to the user's model origin).
    model_centre : ndarray, shape (3,)
        The centroid c of the control points' model coordinates [m] (zeros
        when the translation is fixed or weighted).
    """

    parameters: np.ndarray
    parameters_std: np.ndarray
    parameters_std_apriori: np.ndarray
    parameter_modes: tuple[str, ...]
    parameters_covariance: np.ndarray
    control_ids: list[str]
    control_adjusted: np.ndarray
    control_std: np.ndarray
    model_residuals: np.ndarray
    ground_residuals: np.ndarray
    points_ids: list[str]
    points_ground: np.ndarray
    points_std: np.ndarray
    points_covariance: np.ndarray
    points_std_eq410: np.ndarray
    check_ids: list[str]
    check_errors: np.ndarray
    check_std: np.ndarray
    lsq: LeastSquaresResult
    scale: str = "a posteriori"
    notes: list[str] = field(default_factory=list)
    model_centre: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def sigma0(self) -> float:
        return self.lsq.sigma0

    @property
    def sigma0_apriori(self) -> float:
        return self.lsq.sigma0_apriori

    @property
    def rotation(self) -> np.ndarray:
        return rotation_matrix(*self.parameters[3:6])


def _uncentred(par_c: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameters for the user's model origin from those for the centroid
    ``centre``, ``T = T̃ − λ⁻¹ Mᵀ c`` (angles and scale unchanged), and the
    Jacobian ∂p/∂p̃ (7×7) that carries the covariance over exactly."""
    G = np.eye(7)
    par = par_c.copy()
    if not np.any(centre):
        return par, G
    lam = par_c[6]
    M, dM = rotation_matrix_derivatives(*par_c[3:6])
    par[:3] = par_c[:3] - M.T @ centre / lam
    G[:3, 3:6] = -np.einsum("aji,j->ia", dM, centre) / lam
    G[:3, 6] = M.T @ centre / lam ** 2
    return par, G


def _as_cov(cov: np.ndarray | None, n: int, what: str) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.shape == (3,):
        cov = np.diag(cov ** 2)
    if cov.shape == (3, 3):
        cov = np.broadcast_to(cov, (n, 3, 3))
    if cov.shape != (n, 3, 3):
        raise InputError(f"{what}: covariance must have shape (3,), (3, 3) or ({n}, 3, 3), got {cov.shape}")
    return np.array(cov)


def threed(model: np.ndarray, ground: np.ndarray, *, model_cov: np.ndarray,
           ground_cov: np.ndarray | None, ids: Sequence[str] | None = None,
           points: np.ndarray | None = None, points_cov: np.ndarray | None = None,
           points_ids: Sequence[str] | None = None, check_ground: Mapping[str, np.ndarray] | None = None,
           check_cov: Mapping[str, np.ndarray] | None = None,
           parameters: Mapping[str, ParameterSpec] | None = None, sigma0: float = 1.0,
           scale: Scale = "a posteriori", method: Literal["gauss-newton", "levenberg-marquardt"] = "gauss-newton",
           max_iterations: int = 50, stop: Stop = "corrections", correction_tol: float = 1e-3,
           sigma0_rtol: float = 0.01) -> ThreedResult:
    """Absolute orientation by the weighted 3D conformal transformation.

    Parameters
    ----------
    model : ndarray, shape (n, 3)
        Model coordinates of the control points [m].
    ground : ndarray, shape (n, 3)
        Measured ground coordinates of the same points [m].
    model_cov : ndarray, shape (3,), (3, 3) or (n, 3, 3)
        σ per axis, or covariance, of the model coordinates [m, m²].
    ground_cov : same shapes, or None
        Of the ground coordinates; None holds them fixed (error-free control).
    ids : sequence of str, optional
        Control point ids.
    points, points_cov, points_ids : optional
        Model coordinates (and covariance) of further points to transform into
        the ground system (pass points, check points).
    check_ground : mapping of id to ndarray (3,), optional
        Known ground coordinates of some of ``points``: their true errors are
        reported (check points).
    check_cov : mapping of id to ndarray (3, 3), optional
        Covariance of those known coordinates [m²]: the σ of a check point's
        error combines it with the transformed point's σ (default: known
        coordinates error-free).
    parameters : mapping of name to ParameterSpec, optional
        Per parameter of :data:`PARAMETERS`; unnamed ones are free. Values in
        SI units (radians for angles, dimensionless scale).
    sigma0 : float
        Predefined standard error of unit weight [m], e.g. the model σ.
    scale : {"a posteriori", "a priori"}
        Scaling of the reported standard errors (THREED: a posteriori).
    method, max_iterations, stop, correction_tol, sigma0_rtol
        Passed to :func:`sapgo.lsq.solve` (by default: every correction below
        0.001 σ; ``stop="wong1974"``: the seeds' σ0 rule).

    Returns
    -------
    ThreedResult

    Raises
    ------
    InputError
        Fewer than three control points (or too few to determine the free
        parameters), collinear control, non-positive-definite covariances.
    sapgo.errors.RankDeficiencyError
        If the configuration does not determine the free parameters.
    """
    model = np.atleast_2d(np.asarray(model, dtype=float))
    ground = np.atleast_2d(np.asarray(ground, dtype=float))
    n = model.shape[0]
    if model.shape != (n, 3) or ground.shape != (n, 3):
        raise InputError(f"model and ground coordinates must both have shape (n, 3); got {model.shape} and {ground.shape}")
    ids = [str(i) for i in (ids if ids is not None else range(1, n + 1))]
    specs = dict(parameters or {})
    unknown = set(specs) - set(PARAMETERS)
    if unknown:
        raise InputError(f"unknown transformation parameter(s) {sorted(unknown)}; expected {PARAMETERS}")
    spec = [specs.get(p, ParameterSpec()) for p in PARAMETERS]
    model_cov = _as_cov(model_cov, n, "model coordinates")

    # With a free translation the adjustment runs on model coordinates
    # reduced to their centroid c: x − c = λ M (X − T̃), T̃ = T + λ⁻¹ Mᵀ c. A
    # model origin far from the points (coordinates of 10⁹ mm) otherwise
    # couples T to the rotation by that lever arm and ruins the conditioning.
    # A fixed or weighted translation refers to the user's origin: no reduction.
    centre = model.mean(axis=0) if all(s.mode == "free" for s in spec[:3]) else np.zeros(3)
    model = model - centre

    # Initial values: closed-form similarity, then the held/measured values.
    lam0, M0, T0 = similarity_from_points(ground, model)
    p0 = np.concatenate([T0, angles_from_matrix(M0), [lam0]])
    for k, s in enumerate(spec):
        if s.value is not None:
            p0[k] = s.value
    if abs(np.cos(p0[4])) < 1e-3:
        raise InputError("φ is within 0.06° of ±90°, where ω and κ are not separable; "
                         "rotate the model or ground axes so that φ is small")

    problem = Problem(sigma0=sigma0)
    problem.add_parameters("transformation", p0[None, :], ids=["T"], components=PARAMETERS,
                           fixed=np.array([[s.mode == "fixed" for s in spec]]))
    # The control points are eliminated point by point (Brown's reduction):
    # the cost stays linear in their number.
    problem.add_parameters("ground", ground.copy(), ids=ids, components=("X", "Y", "Z"),
                           fixed=ground_cov is None, eliminate=True)
    problem.add_observations(ObservationGroup(
        name="model coordinates", observed=model, covariance=model_cov,
        uses=[("transformation", np.zeros(n, dtype=np.intp)), ("ground", np.arange(n))],
        model=transformation_model, ids=ids, components=("x", "y", "z")))
    if ground_cov is not None:
        problem.add_prior("ground", np.arange(n), ground, _as_cov(ground_cov, n, "ground coordinates"),
                          name="ground coordinates")
    weighted = [k for k, s in enumerate(spec) if s.mode == "weighted"]
    if weighted:
        problem.add_prior("transformation", [0], np.array([[spec[k].value for k in weighted]]),
                          np.diag([spec[k].sigma ** 2 for k in weighted])[None],
                          components=weighted, name="transformation parameters")
    res = solve(problem, method=method, max_iterations=max_iterations,
                stop=stop, sigma0_rtol=sigma0_rtol, correction_tol=correction_tol)

    par_c = res.values["transformation"][0]
    Cp_c = res.covariance_of([("transformation", 0)], scale)
    par, G = _uncentred(par_c, centre)
    Cp = G @ Cp_c @ G.T
    Cp_apriori = G @ res.covariance_of([("transformation", 0)], "a priori") @ G.T
    factor = res.variance_factor if scale == "a posteriori" else 1.0
    control_std = res.std("ground", scale)
    ground_res = res.residuals.get("ground coordinates", np.zeros((n, 3)))

    if points is None:
        points = np.zeros((0, 3))
    points = np.atleast_2d(np.asarray(points, dtype=float)).reshape(-1, 3)
    k = points.shape[0]
    points_ids = [str(i) for i in (points_ids if points_ids is not None else range(1, k + 1))]
    pcov = _as_cov(points_cov if points_cov is not None else model_cov[0], k, "points") if k else np.zeros((0, 3, 3))
    Xp, Jp, Jx = inverse_transformation(par_c, points - centre)
    Cp_points = Cp_c
    # Full propagation: parameter covariance plus model-coordinate covariance,
    # the latter scaled like everything else a posteriori.
    Cpts = np.einsum("nia,ab,njb->nij", Jp, Cp_points, Jp) + factor * np.einsum("ia,nab,jb->nij", Jx, pcov, Jx)
    # Eq. (4.10) as printed: parameter variances and the stated model
    # variances, no covariances.
    # The 1974 program's parameters referred to the user's model origin.
    _, Jp_user, _ = inverse_transformation(par, points)
    Ceq = (np.einsum("nia,a,nia->ni", Jp_user, np.diag(Cp), Jp_user)
           + np.einsum("ia,na,ia->ni", Jx, np.diagonal(pcov, axis1=1, axis2=2), Jx))
    bad = ~(np.isfinite(Xp).all(axis=1) & np.isfinite(Cpts).all(axis=(1, 2)))
    if bad.any():
        names = ", ".join(points_ids[i] for i in np.flatnonzero(bad)[:5])
        raise NumericalError(f"numerical failure: the ground coordinates or σ of {int(bad.sum())} transformed "
                             f"point(s) are not finite ({names}); check their model coordinates for values of "
                             "absurd size")
    check_ground = dict(check_ground or {})
    missing = set(check_ground) - set(points_ids)
    if missing:
        raise InputError(f"check point(s) {sorted(missing)} have no model coordinates")
    check_ids = [i for i in points_ids if i in check_ground]
    pos = {i: j for j, i in enumerate(points_ids)}
    check_err = np.array([Xp[pos[i]] - np.asarray(check_ground[i], dtype=float) for i in check_ids]).reshape(-1, 3)
    check_cov = dict(check_cov or {})
    check_std = np.array([np.sqrt(np.diag(Cpts[pos[i]] + np.asarray(check_cov.get(i, np.zeros((3, 3))))))
                          for i in check_ids]).reshape(-1, 3)

    notes = list(res.warnings)
    if par[6] <= 0:
        notes.append(f"the adjusted scale is {par[6]:.3g} ≤ 0: the solution is a reflection, not a similarity; "
                     "check the fixed or weighted angles")
    return ThreedResult(
        parameters=par.copy(), parameters_std=np.sqrt(np.diag(Cp)),
        parameters_std_apriori=np.sqrt(np.diag(Cp_apriori)),
        parameter_modes=tuple(s.mode for s in spec), parameters_covariance=Cp,
        control_ids=ids, control_adjusted=res.values["ground"].copy(), control_std=control_std,
        model_residuals=res.residuals["model coordinates"], ground_residuals=ground_res,
        points_ids=points_ids, points_ground=Xp, points_std=np.sqrt(np.diagonal(Cpts, axis1=1, axis2=2)),
        points_covariance=Cpts, points_std_eq410=np.sqrt(Ceq), check_ids=check_ids,
        check_errors=check_err, check_std=check_std, lsq=res, scale=scale, notes=notes, model_centre=centre)
