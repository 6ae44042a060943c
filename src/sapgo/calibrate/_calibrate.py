"""Camera calibration from directional angles (Wong 1975, "Camera calibration").

The interior orientation (principal point x_p, y_p, principal distance f,
optionally Brown's radial distortion k1, k2) and the camera's orientation
relative to the goniometer (ω, φ, κ) are adjusted from the horizontal and
vertical angles α_j, β_j of the rays through the reseau points and the
measured reseau coordinates, which observe the true reseau coordinates
(unknowns, one block of two per point, eliminated by Brown's reduction). The
observation model and the frames are defined in :mod:`sapgo.calibrate._model`.
SI units throughout: metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping, Sequence

import numpy as np

from ..errors import InputError, RankDeficiencyError
from ..geometry import angles_from_matrix
from ..lsq import Iteration, LeastSquaresResult, ObservationGroup, Problem, Scale, Stop, solve
from ..threed import ParameterSpec
from ._model import DISTORTION, ORIENTATION, angle_model, interior_components, unit_vector

#: Symbols used in reports and messages.
SYMBOL = {"x_p": "x_p", "y_p": "y_p", "f": "f", "k1": "k1", "k2": "k2", "omega": "ω", "phi": "φ", "kappa": "κ"}


class CalibrationGeometryError(RankDeficiencyError):
    """The reseau points and rays do not determine the camera: the geometric
    reason in words (e.g. all reseau points on one line), or the parameters
    of each undetermined combination by name.

    Attributes
    ----------
    reason : str
        The message without the list of parameters.
    parameters : list of list of str
        Per undetermined direction, the camera parameters involved (empty
        when the reason is purely geometric).
    """

    def __init__(self, message: str, null_space: list, parameters: list[list[str]]) -> None:
        super().__init__(message, null_space)
        self.reason = message
        self.parameters = parameters


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`. SI units: metres, radians, k1 in m⁻², k2 in m⁻⁴.

    Standard errors, covariance and correlation are in the scaling ``scale``
    (a posteriori — scaled by the computed σ0 — unless asked otherwise);
    ``std_apriori`` is always from the stated σ alone.

    Attributes
    ----------
    parameter_names : tuple of str
        ``("x_p", "y_p", "f"[, "k1"[, "k2"]], "omega", "phi", "kappa")``.
    parameters, std, std_apriori : ndarray, shape (p,)
        Adjusted values and their σ (0 for fixed parameters).
    modes : tuple of str
        ``"free"``, ``"fixed"`` or ``"weighted"`` per parameter.
    covariance : ndarray, shape (p, p)
        Joint covariance of the camera parameters (zero rows for fixed ones).
    correlation : ndarray, shape (p, p)
        Correlation matrix (NaN in the rows and columns of fixed parameters).
    reseau_ids : list of str
    reseau, reseau_std : ndarray, shape (n, 2)
        Adjusted reseau coordinates and their σ.
    angle_residuals : ndarray, shape (n, 2)
        Computed minus observed α, β [rad].
    coordinate_residuals : ndarray, shape (n, 2)
        Adjusted minus measured reseau coordinates [m].
    approximations : ndarray, shape (p,)
        The initial values the iteration started from.
    lsq : LeastSquaresResult
        Everything the engine knows (iteration history, full covariance).
    scale : str
    notes : list of str
    """

    parameter_names: tuple[str, ...]
    parameters: np.ndarray
    std: np.ndarray
    std_apriori: np.ndarray
    modes: tuple[str, ...]
    covariance: np.ndarray
    correlation: np.ndarray
    reseau_ids: list[str]
    reseau: np.ndarray
    reseau_std: np.ndarray
    angle_residuals: np.ndarray
    coordinate_residuals: np.ndarray
    approximations: np.ndarray
    lsq: LeastSquaresResult
    scale: str = "a posteriori"
    notes: list[str] = field(default_factory=list)

    # -- access by name ----------------------------------------------------
    def index(self, name: str) -> int:
        try:
            return self.parameter_names.index(name)
        except ValueError:
            raise KeyError(f"no parameter {name!r}; the parameters are {', '.join(self.parameter_names)}") from None

    def value(self, name: str) -> float:
        return float(self.parameters[self.index(name)])

    def sigma(self, name: str) -> float:
        return float(self.std[self.index(name)])

    def correlation_of(self, a: str, b: str) -> float:
        return float(self.correlation[self.index(a), self.index(b)])

    @property
    def distortion(self) -> tuple[str, ...]:
        return tuple(n for n in self.parameter_names if n in DISTORTION)

    # -- the engine's numbers ----------------------------------------------
    @property
    def sigma0(self) -> float:
        """Computed standard error of unit weight m0 (dimensionless)."""
        return self.lsq.sigma0

    @property
    def sigma0_apriori(self) -> float:
        return self.lsq.sigma0_apriori

    @property
    def redundancy(self) -> int:
        return self.lsq.redundancy

    @property
    def history(self) -> list[Iteration]:
        return self.lsq.history

    @property
    def converged(self) -> bool:
        return self.lsq.converged

    @property
    def last_corrections(self) -> np.ndarray:
        """Corrections of the last iteration per camera parameter, shape (p,) (0 if fixed)."""
        return self._per_parameter(self.lsq.last_correction)

    def corrections(self, iteration: Iteration) -> np.ndarray:
        """One iteration's corrections per camera parameter, shape (p,)."""
        if iteration.corrections is None:
            return np.zeros(len(self.parameter_names))
        return self._per_parameter(iteration.corrections)

    def _per_parameter(self, vec: np.ndarray) -> np.ndarray:
        idx = self.lsq.problem.unknown_index()
        cols = np.concatenate([idx["interior"][0], idx["orientation"][0]])
        out = np.zeros(cols.size)
        out[cols >= 0] = vec[cols[cols >= 0]]
        return out

    def flagged(self) -> list[str]:
        """Unknowns whose last correction exceeds σ (Wong's test), by readable name."""
        return [readable_label(self.lsq.labels[i]) for i in np.flatnonzero(self.lsq.validity(self.scale))]

    def verdict(self, **kw):
        """The verdict ladder (:func:`sapgo.lsq.verdict`), Wong's test in this report's names."""
        v = self.lsq.verdict(self.scale, **kw)
        from dataclasses import replace
        return replace(v, reasons=tuple(replace(r, text=self.validity_summary()) if r.rung == "wong" else r
                                        for r in v.reasons))

    @property
    def reliable(self) -> bool:
        """Every rung of the verdict ladder passed."""
        return self.verdict().reliable

    def validity_summary(self) -> str:
        """Wong's test in one sentence, naming parameters as the report does."""
        lsq = self.lsq
        names = self.flagged()
        if not names:
            return lsq.validity_summary(self.scale)
        shown = ", ".join(names[:12]) + (f", … ({len(names) - 12} more)" if len(names) > 12 else "")
        return (f"Wong's test failed for {len(names)} of {lsq.n_unknowns} unknowns (last correction exceeds σ): "
                + shown)


def readable_label(label: str) -> str:
    """Engine label to report name: ``interior[camera].x_p`` → ``x_p``,
    ``orientation[camera].omega`` → ``ω``, ``reseau[17].x`` → ``reseau 17 x``."""
    set_name, _, rest = label.partition("[")
    block, _, comp = rest.partition("].")
    if set_name in ("interior", "orientation"):
        return SYMBOL.get(comp, comp)
    if set_name == "reseau":
        return f"reseau {block} {comp}"
    return label


def _stack_cov(value, n: int, what: str, unit: str) -> np.ndarray:
    """σ (scalar, (2,), (n, 2)) or covariance ((2, 2), (n, 2, 2)) → (n, 2, 2), checked."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full((n, 2), float(a))
    if a.shape == (2,):
        a = np.broadcast_to(a, (n, 2))
    if a.shape == (n, 2):  # σ per point (n = 2, ambiguous with a 2×2 covariance, is refused later)
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            i, j = np.argwhere(~(np.isfinite(a) & (a > 0)))[0]
            raise InputError(f"{what}: σ must be a positive number, got {a[i, j]!r} (row {i + 1})",
                             field=f"{what} sigma")
        var = a ** 2
        if not np.all(np.isfinite(var) & (var > 0)):
            raise InputError(f"{what}: σ too small or too large ({unit})", field=f"{what} sigma")
        cov = np.zeros((n, 2, 2))
        cov[:, 0, 0], cov[:, 1, 1] = var[:, 0], var[:, 1]
        return cov
    if a.shape == (2, 2):
        a = np.broadcast_to(a, (n, 2, 2))
    if a.shape != (n, 2, 2):
        raise InputError(f"{what}: σ must be a number, (2,), ({n}, 2), or a covariance (2, 2) or ({n}, 2, 2); "
                         f"got shape {np.shape(value)}")
    return np.array(a)


def approximate(reseau: np.ndarray, angles: np.ndarray, *, f: float | None = None,
                principal_point: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Initial x_p, y_p, f and ω, φ, κ from the measured reseau coordinates and angles.

    The rays are projected onto the plane perpendicular to their mean
    direction; a 2-D similarity from these tangent coordinates to the reseau
    coordinates gives f (its scale) and the image of the mean ray (taken as
    the principal point); the rotation follows in closed form (Kabsch) from
    the camera rays ``(x − x_p, y − y_p, −f)`` and the observed instrument
    rays. Given values of f or the principal point replace the estimates.

    Returns
    -------
    interior : ndarray (3,)
        x_p, y_p, f [m].
    orientation : ndarray (3,)
        ω, φ, κ [rad].
    """
    u = unit_vector(angles[:, 0], angles[:, 1])
    mean = u.sum(axis=0)
    e3 = -mean / np.linalg.norm(mean)
    ref = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ e3) * e3
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    depth = -(u @ e3)
    if np.any(depth <= 0.05):
        raise InputError("the rays spread over more than about 87° from their mean direction; "
                         "a frame camera's reseau cannot be sighted so")
    w = (u @ e1 + 1j * (u @ e2)) / depth
    z = reseau[:, 0] + 1j * reseau[:, 1]
    A = np.stack([np.ones_like(w), w], axis=1)
    (c, a), *_ = np.linalg.lstsq(A, z, rcond=None)
    f0 = float(abs(a)) if f is None else float(f)
    pp = np.array([c.real, c.imag]) if principal_point is None else np.asarray(principal_point, dtype=float)
    r = np.column_stack([reseau - pp, np.full(len(reseau), -f0)])
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(u.T @ r)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    M = U @ np.diag([1.0, 1.0, d]) @ Vt
    return np.array([pp[0], pp[1], f0]), angles_from_matrix(M)


def _check_array(a: np.ndarray, ids: list[str], names: tuple[str, str], what: str) -> None:
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise InputError(f"{what} of reseau point '{ids[i]}': {names[j]} is not a finite number ({a[i, j]!r})",
                         field=names[j])


def on_one_line(xy: np.ndarray, cov: np.ndarray | None = None) -> tuple[bool, np.ndarray, float]:
    """Whether reseau points lie on one line, to rounding or within their measuring error.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
    cov : ndarray, shape (n, 2, 2), optional
        Covariance of the coordinates: points whose rms distance from their
        best-fitting line is below 10 times their rms σ count as collinear
        (their spread off the line is measuring error, not geometry).

    Returns
    -------
    collinear : bool
    direction : ndarray (2,)
        Unit direction of the best-fitting line.
    offset : float
        Rms distance of the points from that line [units of xy].
    """
    n = len(xy)
    if n < 2:
        return True, np.array([1.0, 0.0]), 0.0
    _, sv, Vt = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)
    offset = float(sv[-1] / np.sqrt(n))
    sigma = 0.0 if cov is None else float(np.sqrt(np.mean(np.trace(cov, axis1=1, axis2=2) / 2.0)))
    return bool(sv[0] == 0 or sv[-1] <= 1e-6 * sv[0] or offset <= 10.0 * sigma), Vt[0], offset


def calibrate(reseau: np.ndarray, angles: np.ndarray, *, reseau_sigma, angle_sigma,
              ids: Sequence[str] | None = None, distortion: Sequence[str] = (),
              parameters: Mapping[str, ParameterSpec] | None = None, sigma0: float = 1.0,
              scale: Scale = "a posteriori",
              method: Literal["gauss-newton", "levenberg-marquardt"] = "gauss-newton",
              max_iterations: int = 50, stop: Stop = "corrections", correction_tol: float = 1e-3,
              sigma0_rtol: float = 0.01, eliminate: bool = True) -> CalibrationResult:
    """Calibrate a camera from goniometer directions to its reseau points.

    Parameters
    ----------
    reseau : ndarray, shape (n, 2)
        Measured reseau coordinates x, y [m] in the camera frame.
    angles : ndarray, shape (n, 2)
        Observed horizontal and vertical angles α, β [rad] of the ray through
        each reseau point (definitions in :mod:`sapgo.calibrate._model`).
    reseau_sigma : float, (2,), (n, 2), or covariance (2, 2), (n, 2, 2)
        σ of the reseau coordinates [m].
    angle_sigma : same shapes
        σ of α, β [rad].
    ids : sequence of str, optional
        Reseau point ids (default 1 … n); must be unique.
    distortion : sequence of str
        Radial distortion terms to adjust: ``()`` (none, the default),
        ``("k1",)`` or ``("k1", "k2")``.
    parameters : mapping of name to ParameterSpec, optional
        Per camera parameter (``x_p, y_p, f, k1, k2, omega, phi, kappa``):
        free (optionally with an approximation as ``value``), fixed, or
        weighted by a measured value and σ (SI units). Unnamed ones are free.
    sigma0 : float
        Predefined standard error of unit weight. The covariances given are
        the observations' own, so σ0 is dimensionless and 1 by default; the
        computed m0 is then the ratio of the actual scatter to the stated σ.
    scale : {"a posteriori", "a priori"}
        Scaling of the reported σ (the seeds' programs: a posteriori).
    method, max_iterations, stop, correction_tol, sigma0_rtol
        Passed to :func:`sapgo.lsq.solve` (by default: every correction below
        0.001 σ; ``stop="wong1974"``: σ0 changes by less than 0.01 σ0).
    eliminate : bool
        Eliminate the reseau coordinates block by block (Brown's reduction;
        default) or solve the full system densely (identical results).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        Shapes, non-finite values, σ ≤ 0, duplicate ids, unknown parameter or
        distortion names, or fewer reseau points than the camera unknowns
        need (two angles per point).
    CalibrationGeometryError
        All reseau points on one line, or another configuration that does not
        determine the camera (the undetermined parameters named).
    """
    reseau = np.array(reseau, dtype=float)
    angles = np.array(angles, dtype=float)
    if reseau.ndim != 2 or reseau.shape[1] != 2:
        raise InputError(f"reseau coordinates must have shape (n, 2), got {reseau.shape}")
    n = reseau.shape[0]
    if angles.shape != (n, 2):
        raise InputError(f"angles must have shape ({n}, 2) like the reseau coordinates, got {angles.shape}")
    ids = [str(i) for i in (ids if ids is not None else range(1, n + 1))]
    if len(ids) != n:
        raise InputError(f"{len(ids)} ids for {n} reseau points")
    seen: dict[str, int] = {}
    for k, i in enumerate(ids):
        if i in seen:
            raise InputError(f"duplicate reseau point id '{i}' (rows {seen[i] + 1} and {k + 1})", field="id")
        seen[i] = k
    distortion = tuple(distortion)
    if distortion not in ((), ("k1",), ("k1", "k2")):
        raise InputError(f"distortion must be (), ('k1',) or ('k1', 'k2'), got {distortion!r}", field="distortion")
    _check_array(reseau, ids, ("x", "y"), "coordinates")
    _check_array(angles, ids, ("alpha", "beta"), "angles")
    xy_cov = _stack_cov(reseau_sigma, n, "reseau coordinates", "m")
    ang_cov = _stack_cov(angle_sigma, n, "angles", "rad")

    int_names = interior_components(distortion)
    names = int_names + ORIENTATION
    specs = dict(parameters or {})
    unknown = set(specs) - set(names)
    if unknown:
        extra = (" (add it to distortion to adjust it)" if unknown & set(DISTORTION) else "")
        raise InputError(f"unknown camera parameter(s) {sorted(unknown)}; expected {', '.join(names)}{extra}",
                         field="parameters")
    spec = [specs.get(p, ParameterSpec()) for p in names]
    modes = tuple(s.mode for s in spec)
    n_cam = sum(m != "fixed" for m in modes)
    n_weighted = sum(m == "weighted" for m in modes)
    if 2 * n + n_weighted < n_cam:
        need = -(-(n_cam - n_weighted) // 2)
        free = [p for p, m in zip(names, modes) if m != "fixed"]
        raise InputError(f"{n} reseau point(s) give {2 * n} directional angles for {n_cam} unknowns of the camera "
                         f"({', '.join(free)}); at least {need} reseau points are needed", field="reseau")
    collinear, direction, offset = on_one_line(reseau, xy_cov)
    if collinear:
        raise CalibrationGeometryError(
            f"all {n} reseau points lie on one line (direction ({direction[0]:.3f}, {direction[1]:.3f}) in the "
            f"focal plane, rms distance from it {offset * 1e6:.3g} um, less than 10 times their σ): the perspective "
            "centre may turn about that line, moving the principal point, the principal distance and the "
            "camera's orientation together; sight reseau points off the line",
            [], [["x_p", "y_p", "f", "ω", "φ", "κ"]])

    # Initial values: closed form, then the given values.
    given = {p: s.value for p, s in zip(names, spec) if s.value is not None}
    pp = (given.get("x_p", None), given.get("y_p", None))
    interior0, orientation0 = approximate(
        reseau, angles, f=given.get("f"),
        principal_point=None if pp == (None, None) else (pp[0] if pp[0] is not None else 0.0,
                                                          pp[1] if pp[1] is not None else 0.0))
    p0 = np.concatenate([interior0, np.zeros(len(distortion)), orientation0])
    for k, p in enumerate(names):
        if p in given:
            p0[k] = given[p]
    if abs(np.cos(p0[len(int_names) + 1])) < 1e-3:
        raise InputError("φ (camera orientation) is within 0.06° of ±90°, where ω and κ are not separable; "
                         "choose the instrument frame so that the camera faces along −Z")
    if not p0[2] > 0:
        raise InputError(f"the principal distance must be positive, got {p0[2]!r}", field="f")
    ni = len(int_names)
    fixed = np.array([m == "fixed" for m in modes])

    problem = Problem(sigma0=sigma0)
    problem.add_parameters("interior", p0[None, :ni], ids=["camera"], components=int_names, fixed=fixed[None, :ni])
    problem.add_parameters("orientation", p0[None, ni:], ids=["camera"], components=ORIENTATION,
                           fixed=fixed[None, ni:])
    problem.add_parameters("reseau", reseau.copy(), ids=ids, components=("x", "y"), eliminate=eliminate)
    zeros = np.zeros(n, dtype=np.intp)
    problem.add_observations(ObservationGroup(
        name="directional angles", observed=angles, covariance=ang_cov,
        uses=[("interior", zeros), ("orientation", zeros), ("reseau", np.arange(n))],
        model=angle_model(angles), ids=ids, components=("alpha", "beta")))
    problem.add_prior("reseau", np.arange(n), reseau, xy_cov, name="reseau coordinates")
    for set_name, lo, hi in (("interior", 0, ni), ("orientation", ni, len(names))):
        w = [k - lo for k in range(lo, hi) if modes[k] == "weighted"]
        if w:
            problem.add_prior(set_name, [0], np.array([[spec[lo + k].value for k in w]]),
                              np.diag([spec[lo + k].sigma ** 2 for k in w])[None], components=w,
                              name=f"{set_name} parameters")
    try:
        res = solve(problem, method=method, max_iterations=max_iterations,
                    stop=stop, sigma0_rtol=sigma0_rtol, correction_tol=correction_tol)
    except RankDeficiencyError as exc:
        groups = []
        for direction_ in exc.null_space:
            groups.append(sorted({readable_label(lbl) for lbl, _ in direction_}, key=_order))
        text = "; ".join(", ".join(g) for g in groups)
        hint = ""
        if any(set(g) <= {"f", "k1", "k2"} and "f" in g for g in groups):
            hint = ("; this happens when the reseau points are at one distance from the principal point, where "
                    "radial distortion is a mere change of scale")
        raise CalibrationGeometryError(
            f"the reseau points and rays do not determine the camera: {len(groups)} undetermined "
            f"combination(s) of {text} (fix or weight one of them, or add reseau points spread over the "
            f"format){hint}", exc.null_space, groups) from None

    C = res.covariance_of([("interior", 0), ("orientation", 0)], scale)
    C0 = res.covariance_of([("interior", 0), ("orientation", 0)], "a priori")
    sd = np.sqrt(np.diag(C))
    with np.errstate(invalid="ignore", divide="ignore"):
        R = C / np.outer(sd, sd)
    R[fixed, :] = np.nan
    R[:, fixed] = np.nan
    par = np.concatenate([res.values["interior"][0], res.values["orientation"][0]])
    notes = list(res.warnings)
    if not res.converged:
        notes.append(res.message)
    return CalibrationResult(
        parameter_names=names, parameters=par, std=sd, std_apriori=np.sqrt(np.diag(C0)), modes=modes,
        covariance=C, correlation=R, reseau_ids=ids, reseau=res.values["reseau"].copy(),
        reseau_std=res.std("reseau", scale), angle_residuals=res.residuals["directional angles"],
        coordinate_residuals=res.residuals["reseau coordinates"], approximations=p0, lsq=res,
        scale=scale, notes=notes)


def _order(name: str) -> tuple[int, str]:
    order = ("x_p", "y_p", "f", "k1", "k2", "ω", "φ", "κ")
    return (order.index(name), "") if name in order else (len(order), name)
