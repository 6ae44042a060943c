"""THREED's simulation mode (Wong 1974 §4.1 function 2, §4.3; 1975, "Coordinate
transformation"): predicted orientation accuracy, checked by true errors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..statistics import SimulatedCases
from ._transform import PARAMETERS, ParameterSpec, _as_cov, threed, transformation_model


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
    """
    bad = set(solver_options) - {"method", "max_iterations", "stop", "sigma0_rtol", "correction_tol"}
    if bad:
        raise TypeError(f"unexpected keyword argument(s) {sorted(bad)}")
    ground = np.asarray(ground, dtype=float)
    n = ground.shape[0]
    mcov = _as_cov(model_cov, n, "model coordinates")
    gcov = None if ground_cov is None else _as_cov(ground_cov, n, "ground coordinates")
    T = ground.mean(axis=0) if translation is None else np.asarray(translation, dtype=float)
    truth = np.concatenate([T, np.asarray(rotation, dtype=float), [float(scale)]])
    specs = dict(parameters or {})
    s0 = float(np.sqrt(mcov[0, 0, 0])) if sigma0 is None else float(sigma0)
    x_true, _ = transformation_model(np.broadcast_to(truth, (n, 7)), ground)
    Lm = np.linalg.cholesky(mcov)
    Lg = None if gcov is None else np.linalg.cholesky(gcov)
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
        status.append(r.lsq.status)
        redundancy = r.lsq.redundancy
    return ThreedSimulation(truth, out["est"], out["std"], out["std0"], out["err"], out["last"],
                            sig0, status, seed, s0, redundancy)
