"""THREED's simulation mode (Wong 1974 §4.1 function 2, §4.3; 1975, "Coordinate
transformation"): predicted orientation accuracy, checked by true errors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..statistics import SimulatedCases
from ._transform import PARAMETERS, ParameterSpec, _as_cov, threed, transformation_model

#: Most cases of one simulation (as the command line's ``--cases``): a case of
#: 25 control points takes about 10 ms, so a million run for hours.
MAX_CASES = 1_000_000
#: Most control points: a case of 10 000 takes about a second.
MAX_POINTS = 10_000
#: Largest seed: NumPy's generators take non-negative integers (``--seed``
#: stops there too).
MAX_SEED = 2**63 - 1
#: True scale λ (model metres per ground metre): 10⁻⁹ to 10⁹, beyond any
#: photogrammetric model (1:50 000 is 2·10⁻⁵); outside, λ·X over- or
#: underflows the model coordinates' digits.
SCALE_RANGE = (1e-9, 1e9)
#: Largest ground coordinate, translation or extent [m]: 10⁹ m, a hundred
#: Earth diameters; beyond, squares of the coordinates approach overflow and
#: the similarity's sums lose the block's own digits.
MAX_COORDINATE = 1e9


def _integer(value, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        shown = (f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
                 if isinstance(value, int) and value.bit_length() > 200 else repr(value)[:40])
        raise InputError(f"threed simulation: {name} must be an integer from {low} to {high}, got {shown}")
    return int(value)


@dataclass
class ThreedSimulation(SimulatedCases):
    """K independent simulated absolute orientations of the same configuration.

    Arrays have shape (K, 7) in the order of :data:`PARAMETERS` (SI units,
    radians) unless stated.

    Attributes
    ----------
    truth : ndarray, shape (7,)
    estimates, std, true_errors, last_corrections : ndarray, shape (K, 7)
        ``std`` a posteriori (as THREED printed), ``std_apriori`` from the
        stated σ alone — the prediction a mission designer uses.
    std_apriori : ndarray, shape (K, 7)
    sigma0 : ndarray, shape (K,)
    status : list of str
        The iteration's status per case; ``"non-finite"`` where it converged
        but an estimate, σ or σ0 is not finite (left out of the statistics).
    seed : int
    """

    truth: np.ndarray
    estimates: np.ndarray
    std: np.ndarray
    std_apriori: np.ndarray
    true_errors: np.ndarray
    last_corrections: np.ndarray
    sigma0: np.ndarray
    status: list[str]
    seed: int
    sigma0_apriori: float
    redundancy: int

    #: The order of the arrays' columns.
    parameter_names = PARAMETERS


def simulate(ground: np.ndarray, *, ground_cov: np.ndarray | None, model_cov: np.ndarray,
             scale: float, rotation: Sequence[float] = (0.0, 0.0, 0.0),
             translation: Sequence[float] | None = None, cases: int = 1, seed: int = 0,
             parameters: Mapping[str, ParameterSpec] | None = None,
             sigma0: float | None = None, **solver_options) -> ThreedSimulation:
    """Simulate absolute orientations and compare σ with true errors.

    From true ground coordinates of the control points, their σ, the model σ
    and the model scale, generate error-free model coordinates by Eq. (4.1),
    perturb model and ground coordinates by their stated covariances, adjust,
    and keep σ, true errors and last corrections of the seven parameters.
    Case ``c`` draws from ``numpy.random.default_rng([seed, c])``, so any case
    can be reproduced alone, in any order.

    Parameters
    ----------
    ground : ndarray, shape (n, 3)
        True ground coordinates [m].
    ground_cov : (3,), (3, 3), (n, 3, 3) or None
        σ per axis or covariance of the ground control [m]; None: error-free,
        held fixed.
    model_cov : (3,), (3, 3) or (n, 3, 3)
        σ or covariance of the model coordinates [model m].
    scale : float
        Model scale λ (model metres per ground metre).
    rotation : (ω, φ, κ) [rad]
    translation : (X_T, Y_T, Z_T) [m], default the centroid of ``ground``.
    cases : int
    seed : int
    parameters : optional ParameterSpec per parameter
        A fixed parameter is held at its true value; a weighted one is
        measured as its true value perturbed by its σ, in every case (the
        values given in the specs are not used: the truth is ``rotation``,
        ``translation`` and ``scale``).
    sigma0 : float, optional
        Predefined σ0; default the first model σ.
    **solver_options
        ``method``, ``max_iterations``, ``stop``, ``sigma0_rtol``, ``correction_tol`` of
        :func:`threed`.

    Statistics (expected and true RMS, coverage) are taken over the cases
    whose iteration converged; the others are counted in ``status``.

    Raises
    ------
    InputError
        Cases outside [1, :data:`MAX_CASES`], a seed outside [0, 2⁶³ − 1];
        fewer than 3 or more than :data:`MAX_POINTS` points; coordinates or a
        translation beyond :data:`MAX_COORDINATE`; a scale outside
        :data:`SCALE_RANGE`; a covariance that is not finite and positive
        definite.
    """
    bad = set(solver_options) - {"method", "max_iterations", "stop", "sigma0_rtol", "correction_tol"}
    if bad:
        raise TypeError(f"unexpected keyword argument(s) {sorted(bad)}")
    cases = _integer(cases, "cases", 1, MAX_CASES)
    seed = _integer(seed, "seed", 0, MAX_SEED)
    ground = np.asarray(ground, dtype=float)
    if ground.ndim != 2 or ground.shape[1] != 3 or not 3 <= ground.shape[0] <= MAX_POINTS:
        raise InputError(f"threed simulation: ground must be 3 to {MAX_POINTS} points of X, Y, Z, got shape "
                         f"{ground.shape}")
    if not (np.all(np.isfinite(ground)) and np.max(np.abs(ground)) <= MAX_COORDINATE):
        raise InputError(f"threed simulation: ground coordinates must be finite and at most {MAX_COORDINATE:g} m")
    n = ground.shape[0]
    mcov = _as_cov(model_cov, n, "model coordinates")
    gcov = None if ground_cov is None else _as_cov(ground_cov, n, "ground coordinates")
    for what, c in (("model", mcov), ("ground", gcov)):
        if c is not None and not np.all(np.isfinite(c)):
            raise InputError(f"threed simulation: the {what} covariance has non-finite entries")
    T = ground.mean(axis=0) if translation is None else np.asarray(translation, dtype=float)
    if T.shape != (3,) or not (np.all(np.isfinite(T)) and np.max(np.abs(T)) <= MAX_COORDINATE):
        raise InputError(f"threed simulation: the translation must be three finite values of at most "
                         f"{MAX_COORDINATE:g} m")
    rot = np.asarray(rotation, dtype=float)
    if rot.shape != (3,) or not np.all(np.isfinite(rot)):
        raise InputError("threed simulation: the rotation must be three finite angles")
    if np.max(np.abs(rot)) > 4 * np.pi:
        raise InputError("threed simulation: a rotation angle of more than two turns is no angle (check the unit)",
                         field="rotation")
    if isinstance(scale, bool) or not np.isfinite(scale) or not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        raise InputError(f"threed simulation: the true scale must lie between {SCALE_RANGE[0]:g} and "
                         f"{SCALE_RANGE[1]:g} (model metres per ground metre), got {scale!r}")
    truth = np.concatenate([T, rot, [float(scale)]])
    specs = dict(parameters or {})
    s0 = float(np.sqrt(mcov[0, 0, 0])) if sigma0 is None else float(sigma0)
    if not (np.isfinite(s0) and s0 > 0):
        raise InputError(f"threed simulation: σ0 must be positive and finite, got {s0!r}")
    x_true, _ = transformation_model(np.broadcast_to(truth, (n, 7)), ground)
    try:
        Lm = np.linalg.cholesky(mcov)
        Lg = None if gcov is None else np.linalg.cholesky(gcov)
    except np.linalg.LinAlgError:
        raise InputError("threed simulation: a model or ground covariance is not positive definite") from None
    out = {k: np.zeros((cases, 7)) for k in ("est", "std", "std0", "err", "last")}
    sig0, status, redundancy = np.zeros(cases), [], 0
    for c in range(cases):
        rng = np.random.default_rng([seed, c])
        x_obs = x_true + np.einsum("nij,nj->ni", Lm, rng.standard_normal((n, 3)))
        X_obs = ground if Lg is None else ground + np.einsum("nij,nj->ni", Lg, rng.standard_normal((n, 3)))
        case_specs = {}
        for name, sp in specs.items():
            k = PARAMETERS.index(name)
            if sp.mode == "weighted":
                case_specs[name] = ParameterSpec("weighted", truth[k] + sp.sigma * rng.standard_normal(), sp.sigma)
            elif sp.mode == "fixed":
                case_specs[name] = ParameterSpec("fixed", truth[k])
            else:
                case_specs[name] = sp
        r = threed(x_obs, X_obs, model_cov=mcov, ground_cov=gcov, parameters=case_specs, sigma0=s0,
                   **solver_options)
        idx = r.lsq.problem.unknown_index()["transformation"][0]
        last = np.zeros(7)
        free = idx >= 0
        last[free] = r.lsq.last_correction[idx[free]]
        out["est"][c], out["std"][c], out["std0"][c] = r.parameters, r.parameters_std, r.parameters_std_apriori
        err = r.parameters - truth
        # Angles are defined modulo 2π: a true κ of 200° comes back as −160°.
        err[3:6] = (err[3:6] + np.pi) % (2 * np.pi) - np.pi
        out["err"][c], out["last"][c] = err, last
        sig0[c] = r.sigma0
        finite = all(np.all(np.isfinite(v)) for v in (r.parameters, r.parameters_std, r.parameters_std_apriori,
                                                       last, r.sigma0))
        # A converged case whose numbers overflowed is no evidence about σ:
        # the statistics, which take converged cases only, must not see it.
        status.append(r.lsq.status if finite or r.lsq.status != "converged" else "non-finite")
        redundancy = r.lsq.redundancy
    return ThreedSimulation(truth, out["est"], out["std"], out["std0"], out["err"], out["last"],
                            sig0, status, seed, s0, redundancy)
