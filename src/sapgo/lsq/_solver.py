"""Gauss–Newton (optionally damped) with the seeds' iteration report.

The loop is that of Wong (1974) §2.2: solve the normal equations for the
corrections Δ, apply them, recompute σ0. It stops, by default, only when every
correction is below ``correction_tol`` times its standard error — the solution
is then a fixed point to far below its own σ (``stop="corrections"``). The
seeds' rule, σ0 stabilised (``|m0_i − m0_(i−1)| < 0.01 σ0``), stays available
as ``stop="wong1974"`` for reproducing the papers; it can fire while the
corrections still move a coordinate by several σ (a network with a blunder).
Every iteration's corrections and σ0 are kept, and the validity of σ0²N⁻¹ is
judged at the end (:mod:`sapgo.lsq._verdict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import NumericalError, SapgoError
from ._linear import DenseCovariance, SchurCovariance, _short, linear_system
from ._problem import Problem

Scale = Literal["a posteriori", "a priori"]
SCALES = ("a posteriori", "a priori")
Stop = Literal["corrections", "wong1974"]
#: The stopping rules: every correction below ``correction_tol``·σ (the
#: default), or the seeds' |m0_i − m0_(i−1)| < ``sigma0_rtol``·σ0.
STOP_RULES = ("corrections", "wong1974")


@dataclass
class Iteration:
    """One line of the iteration report.

    Attributes
    ----------
    number : int
        0 for the initial values, then 1, 2, …
    sigma0 : float
        Computed standard error of unit weight m0 after this iteration's
        corrections were applied (NaN when the redundancy is zero).
    cost : float
        ``vᵀ Σ⁻¹ v`` after the corrections.
    corrections : ndarray, shape (n_unknowns,) or None
        The corrections Δ applied in this iteration (None for iteration 0).
    max_correction_ratio : float
        ``max_k |Δ_k| / σ_k`` with σ_k the a priori standard error (σ0²N⁻¹,
        from the stated σ), or the a posteriori one where that is smaller
        (not below 10⁻⁶ of the a priori), at the start of the iteration: the
        ratio the correction rule judges.
    damping : float
        Levenberg–Marquardt damping λ used (0 for plain Gauss–Newton).
    ratio_estimated : bool
        True when σ_k were not computed for this iteration (large reduced
        systems, where σ of every unknown costs as much as the step itself,
        and the ratio judged by an estimate of σ was far from the stopping
        tolerance); the ratio is then that against σ at the solution. A
        ratio that stops the iteration is always exact.
    """

    number: int
    sigma0: float
    cost: float
    corrections: np.ndarray | None
    max_correction_ratio: float
    damping: float = 0.0
    ratio_estimated: bool = False


@dataclass
class LeastSquaresResult:
    """Outcome of :func:`solve`.

    Standard errors are available under two scalings, always labelled:

    * ``"a priori"``: ``σ0² N⁻¹`` with the assumed σ0 — what the stated
      observation covariances alone imply;
    * ``"a posteriori"``: ``m0² N⁻¹`` with the computed σ0 — what the seeds'
      programs printed.

    Attributes
    ----------
    status : str
        ``"converged"``, ``"max_iterations"``, ``"oscillating"``, ``"diverging"``
        or (Levenberg–Marquardt) ``"stalled"``: no step lowers the cost
        although the gradient does not vanish.
    message : str
        One sentence saying why the iteration stopped.
    history : list of Iteration
    sigma0_apriori, sigma0 : float
        Assumed and computed standard error of unit weight (same units).
    redundancy : int
        Observations minus unknowns.
    n_observations, n_unknowns : int
    labels : list of str
        ``"set[id].component"`` of every unknown, the order of all vectors.
    x : ndarray, shape (n_unknowns,)
    cov : DenseCovariance or SchurCovariance
        ``(Bᵀ Σ⁻¹ B)⁻¹``, i.e. the a priori covariance, in the form the
        solver produced it (see :attr:`N_inv` for the dense matrix).
    values : dict of str to ndarray
        Adjusted values of every parameter set, fixed components included.
    residuals : dict of str to ndarray
        ``f(x) − l`` per observation group, shape (n, m).
    condition : float
        Condition number at the solution: of the equilibrated Jacobian (dense
        solver), or of the reduced system's unknowns (Schur solver; for
        reduced systems above ``SchurSystem.EIGH_LIMIT`` unknowns only an
        estimate, from the Cholesky pivots).
    warnings : list of str
    stop : {"corrections", "wong1974"}
        The stopping rule the iteration was run under.
    correction_tol, sigma0_rtol : float
        Its tolerances.
    """

    problem: Problem
    status: str
    message: str
    history: list[Iteration]
    sigma0_apriori: float
    sigma0: float
    redundancy: int
    n_observations: int
    n_unknowns: int
    labels: list[str]
    x: np.ndarray
    cov: DenseCovariance | SchurCovariance
    values: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    condition: float
    warnings: list[str] = field(default_factory=list)
    stop: str = "corrections"
    correction_tol: float = 1e-3
    sigma0_rtol: float = 0.01

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def iterations(self) -> int:
        return self.history[-1].number

    @property
    def cost(self) -> float:
        return self.history[-1].cost

    @property
    def variance_factor(self) -> float:
        """``(m0/σ0)²``; 1 when the redundancy is zero (nothing to estimate it from)."""
        if self.redundancy <= 0:
            return 1.0
        return (self.sigma0 / self.sigma0_apriori) ** 2

    def _factor(self, scale: Scale) -> float:
        if scale not in SCALES:
            raise ValueError(f"scale must be one of {SCALES}, got {scale!r}")
        return self.variance_factor if scale == "a posteriori" else 1.0

    @property
    def N_inv(self) -> np.ndarray:
        """``(Bᵀ Σ⁻¹ B)⁻¹`` as a dense matrix, shape (n_unknowns, n_unknowns)."""
        return self.cov.full()

    def covariance(self, scale: Scale = "a posteriori") -> np.ndarray:
        """Covariance of the unknowns, shape (n_unknowns, n_unknowns)."""
        return self._factor(scale) * self.cov.full()

    def variances(self, scale: Scale = "a posteriori") -> np.ndarray:
        """Variances of the unknowns, shape (n_unknowns,), without the full matrix."""
        return self._factor(scale) * self.cov.diag()

    def covariance_of(self, selection: list[tuple[str, int]],
                      scale: Scale = "a posteriori") -> np.ndarray:
        """Joint covariance of whole blocks, fixed components as zero rows.

        Parameters
        ----------
        selection : list of (set name, block index)

        Returns
        -------
        ndarray, shape (K, K) with K the summed block sizes, in selection order.
        """
        index = self.problem.unknown_index()
        cols = np.concatenate([index[s][i] for s, i in selection])
        C = np.zeros((cols.size, cols.size))
        free = cols >= 0
        C[np.ix_(free, free)] = self._factor(scale) * self.cov.sub(cols[free])
        return C

    def outlier_test(self, **kw):
        """Redundancy numbers, standardized residuals, data snooping; see :func:`sapgo.lsq.outlier_test`."""
        from ._outliers import outlier_test
        return outlier_test(self, **kw)

    def block_covariances(self, set_name: str, scale: Scale = "a posteriori") -> np.ndarray:
        """Covariance of every block of a set, shape (n_blocks, size, size)."""
        return self._factor(scale) * self.cov.blocks(self.problem.unknown_index()[set_name])

    def std(self, set_name: str, scale: Scale = "a posteriori") -> np.ndarray:
        """Standard errors of a set, shape (n_blocks, size); 0 for fixed components."""
        return np.sqrt(np.diagonal(self.block_covariances(set_name, scale), axis1=1, axis2=2))

    @property
    def last_correction(self) -> np.ndarray:
        """Corrections of the last iteration, shape (n_unknowns,)."""
        for it in reversed(self.history):
            if it.corrections is not None:
                return it.corrections
        return np.zeros(self.n_unknowns)

    def validity(self, scale: Scale = "a posteriori") -> np.ndarray:
        """Wong's test: True where ``|last correction| > σ`` (σ not trustworthy)."""
        return np.abs(self.last_correction) > np.sqrt(self.variances(scale))

    def validity_summary(self, scale: Scale = "a posteriori") -> str:
        """Wong's test in one sentence (one rung of :meth:`verdict`, which
        alone says whether σ is reliable)."""
        flagged = self.validity(scale)
        if not self.iterations:
            return "Wong's test not made: no iteration was made"
        if not flagged.any():
            return "Wong's test passed: every last correction is below its standard error"
        names = [self.labels[i] for i in np.flatnonzero(flagged)]
        return (f"Wong's test failed for {len(names)} of {self.n_unknowns} unknowns (last correction "
                f"exceeds σ): " + _short(names))

    def verdict(self, scale: Scale = "a posteriori", **kw):
        """The verdict ladder (:func:`sapgo.lsq.verdict`): converged, σ0
        estimable and consistent, Wong's test, geometry — reliable only when
        every rung passes."""
        from ._verdict import verdict
        return verdict(self, scale=scale, **kw)


def solve(problem: Problem, *, method: Literal["gauss-newton", "levenberg-marquardt"] = "gauss-newton",
          max_iterations: int = 50, stop: Stop = "corrections", correction_tol: float = 1e-3,
          sigma0_rtol: float = 0.01, rcond: float = 1e-12,
          oscillation_window: int = 4) -> LeastSquaresResult:
    """Adjust a problem by iterated least squares.

    Parameters
    ----------
    problem : Problem
        Its parameter values are the initial approximations; they are replaced
        by the adjusted values.
    method : {"gauss-newton", "levenberg-marquardt"}
        Plain Gauss–Newton applies every correction, as the seeds' programs
        did, so oscillation and divergence show. Levenberg–Marquardt (Marquardt
        scaling, Nielsen's damping update) accepts only steps that lower the
        cost; use it from poor starting values.
    max_iterations : int
        Reaching it without the stopping rule firing is ``"max_iterations"``:
        not converged.
    stop : {"corrections", "wong1974"}
        ``"corrections"`` (default, today's practice): stop when every
        correction is below ``correction_tol`` times its standard error — the
        a priori one, or the a posteriori one where that is smaller (down to
        10⁻⁶ of the a priori, so error-free data stop): a blunder (m0 ≫ σ0)
        does not loosen the rule. ``"wong1974"``: the seeds' rule, stop when
        ``|m0_i − m0_(i−1)| < sigma0_rtol · σ0`` (σ0 the a priori value); with
        zero redundancy, where m0 does not exist, the correction rule.
        Under either, corrections at rounding level (below 1e-12 of the
        values: error-free data) stop the iteration.
    correction_tol : float
        Of the correction rule, > 0.
    sigma0_rtol : float
        Of the seeds' rule, > 0.
    rcond : float
        Singular values of the equilibrated Jacobian below ``rcond`` times the
        largest are a rank defect, reported with the parameters involved.
        Levenberg–Marquardt steps through rank-deficient iterates (the damped
        step is defined there); the test is then made at the final values.
    oscillation_window : int
        Number of consecutive iterations whose corrections reverse direction
        (and whose cost does not fall, and whose corrections do not shrink to
        under half the previous ones) before Gauss–Newton stops as oscillating.

    Returns
    -------
    LeastSquaresResult

    Raises
    ------
    RankDeficiencyError
        If the normal equations are singular; names the parameters of every
        undetermined direction.
    """
    if method not in ("gauss-newton", "levenberg-marquardt"):
        raise ValueError(f"unknown method {method!r}")
    if max_iterations < 0:
        raise ValueError("max_iterations must be >= 0")
    if stop not in STOP_RULES:
        raise ValueError(f"stop must be one of {STOP_RULES}, got {stop!r}")
    if not (correction_tol > 0 and sigma0_rtol > 0):
        raise ValueError(f"correction_tol and sigma0_rtol must be > 0, got {correction_tol!r}, {sigma0_rtol!r}")
    labels = problem.unknown_labels()
    if not labels:
        raise SapgoError("nothing to adjust: every parameter is fixed (no unknowns); free at least one "
                         "coordinate or parameter")
    x = problem.get_vector()
    strict = method == "gauss-newton"
    system = linear_system(problem, labels, rcond, strict)
    if not system.finite:
        raise NumericalError("the residuals or the Jacobian are not finite at the initial values (check the input for values of absurd size)")
    n, p = problem.n_observations(), problem.n_unknowns()
    # Inner (datum) constraints add one condition each.
    redundancy = n - p + problem.n_constraints()
    s0 = problem.sigma0
    by_corrections = stop == "corrections" or redundancy <= 0

    def m0_of(cost: float) -> float:
        return s0 * np.sqrt(cost / redundancy) if redundancy > 0 else float("nan")

    def scale_of(cost: float) -> float:
        # Corrections are judged against the a priori σ (σ0²N⁻¹), or the a
        # posteriori one where that is smaller: a blunder (m0 ≫ σ0) must not
        # loosen the rule by m0/σ0, nor residuals at rounding level (NIST
        # Lanczos1, m0/σ0 ≈ 1e-13) let it stop before σ0 is. Error-free data
        # (m0 → 0) would never stop: σ is not taken below 10⁻⁶ of the a priori.
        return float(np.clip(cost / redundancy, 1e-12, 1.0)) if redundancy > 0 else 1.0


    cost = system.cost
    history = [Iteration(0, m0_of(cost), cost, None, float("nan"))]
    status, message = "max_iterations", f"stopped after the iteration limit ({max_iterations})"
    warnings: list[str] = []
    lam, nu = None, 2.0
    reversals = 0
    best_cost = cost

    # σ of every unknown (√diag N⁻¹) costs about as much as a step for large
    # reduced systems. There it is computed only where the correction rule
    # could fire: while the ratio judged by an estimate of σ (that of the last
    # iteration that computed it, or at first a lower bound, which can only
    # overstate the ratio) is over 10 × correction_tol, the ratio is estimated
    # and recomputed at the end with σ at the solution. So every stopping
    # decision is exact. The variance factor is always the current one.
    q_last = None
    scales: list[float] = []

    def q_of(system) -> np.ndarray:
        # At a rank-deficient LM iterate there are no standard errors to judge
        # the corrections by (NaN: the correction rule cannot fire there).
        return np.full(p, np.nan) if system.deficient else np.sqrt(system.covariance().diag())

    def q_estimate(system) -> np.ndarray:
        return q_last if q_last is not None else np.sqrt(system.variance_lower_bound())

    residuals_final = None
    for it in range(1, max_iterations + 1):
        estimated = not (system.cheap_covariance or system.deficient)
        q = q_estimate(system) if estimated else q_of(system)
        sd = q * np.sqrt(scale_of(cost))
        if method == "gauss-newton":
            dx = system.step()
            problem.set_vector(x + dx)
            damping = 0.0
        else:
            if lam is None:
                lam = 1e-3 * system.eig_max
            while True:
                dx = system.step(lam)
                problem.set_vector(x + dx)
                r_try, _ = problem.linearize(jacobian=False)
                c_try = float(r_try @ r_try) if np.all(np.isfinite(r_try)) else np.inf
                predicted = system.predicted_reduction(dx)
                rho = (cost - c_try) / predicted if predicted > 0 else -1.0
                if rho > 0:
                    damping = lam
                    lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = 2.0
                    break
                lam *= nu
                nu *= 2.0
                if lam > 1e16 * system.eig_max or not np.isfinite(lam):
                    break
            if rho <= 0:
                problem.set_vector(x)
                # No step lowers the cost: a minimum if the full Gauss–Newton
                # correction is negligible there (against σ or against the
                # value itself, for residuals at rounding level as in NIST
                # Lanczos1), otherwise stuck (e.g. a vanishing Jacobian).
                if estimated:
                    sd = q_of(system) * np.sqrt(scale_of(cost))
                gn = np.abs(system.step())
                tol = np.maximum(1e-4 * np.nan_to_num(sd), 1e-8 * np.abs(x))
                if np.all(gn <= tol):
                    status, message = "converged", "no correction lowers the cost any further (at a minimum to machine precision)"
                else:
                    status, message = "stalled", (f"no correction lowers the cost although the gradient does not "
                                                  f"vanish (iteration {it}): not at a minimum")
                break

        def ratio_of(sd: np.ndarray) -> float:
            return (float("nan") if system.deficient else
                    float(np.max(np.abs(dx) / np.where(sd > 0, sd, np.inf))) if p else 0.0)
        ratio = ratio_of(sd)
        if estimated and ratio < 10.0 * correction_tol:
            q, estimated = q_of(system), False
            ratio = ratio_of(q * np.sqrt(scale_of(cost)))
        if not estimated:
            q_last = q
        rule_dx = by_corrections and not estimated and bool(ratio < correction_tol)
        # Error-free data: the residuals vanish, σ with them, and the
        # corrections become rounding noise that no σ-relative rule catches.
        rule_round = bool(np.all(np.abs(dx) <= 1e-12 * np.abs(x + dx))) and p > 0
        if rule_dx or rule_round:
            # The corrections are negligible against σ: the normal equations at
            # the new values would give the same σ to far below its own
            # precision. Only the residuals are evaluated there.
            residuals_final = problem.residuals()
            new, cost_new = None, problem.weighted_cost(residuals_final)
        else:
            new = linear_system(problem, labels, rcond, strict)
            if not new.finite:
                status, message = "diverging", f"residuals became non-finite in iteration {it}"
                problem.set_vector(x)
                break
            cost_new = new.cost
        scales.append(scale_of(cost))
        history.append(Iteration(it, m0_of(cost_new), cost_new, dx.copy(), ratio, damping, estimated))
        prev_dx = history[-2].corrections
        if prev_dx is not None and method == "gauss-newton":
            cosang = float(dx @ prev_dx) / (np.linalg.norm(dx) * np.linalg.norm(prev_dx) + 1e-300)
            # A reversal whose correction shrank to under half the previous one
            # is convergence, not oscillation: near the minimum of a problem
            # with sizeable residuals Gauss–Newton converges linearly with
            # alternating signs while the cost no longer falls (NIST DanWood,
            # Kirby2, Rat42 were stopped as "oscillating" at the solution).
            shrinking = np.linalg.norm(dx) < 0.5 * np.linalg.norm(prev_dx)
            reversals = (reversals + 1 if (cosang < -0.5 and cost_new >= 0.999 * best_cost
                                           and not shrinking) else 0)
        x, cost = x + dx, cost_new
        if new is not None:
            system = new
        best_cost = min(best_cost, cost)

        # A heavily damped step barely changes σ0 far from the minimum; the σ0
        # rule only counts for steps that are Gauss–Newton steps to 1 %.
        undamped = damping < 0.01 * system.eig_min if method != "gauss-newton" else True
        rule_s0 = (stop == "wong1974" and redundancy > 0 and undamped
                   and abs(history[-1].sigma0 - history[-2].sigma0) < sigma0_rtol * s0)
        if rule_s0 or rule_dx or rule_round:
            status = "converged"
            message = (f"σ0 changed by less than {sigma0_rtol:g}·σ0 in iteration {it} — the seeds' rule, "
                       f"wong1974" if rule_s0 else
                       f"all corrections below {correction_tol:g}·σ in iteration {it}" if rule_dx else
                       f"corrections at rounding level (below 1e-12 of the values) in iteration {it}")
            break
        if method == "gauss-newton":
            if cost > 1e6 * best_cost or (it >= 3 and all(
                    history[-k].cost > 1.5 * history[-k - 1].cost for k in (1, 2, 3))):
                status, message = "diverging", f"the cost grew in every one of the last iterations (iteration {it})"
                break
            if reversals >= oscillation_window:
                status = "oscillating"
                message = (f"corrections reversed direction in {reversals} consecutive iterations "
                           f"without lowering σ0 (iteration {it})")
                break

    if status == "max_iterations":
        last_ratio = history[-1].max_correction_ratio if len(history) > 1 else float("nan")
        message = (f"not converged: stopped at the iteration limit ({max_iterations}) with corrections still "
                   f"up to {last_ratio:.3g}·σ" if np.isfinite(last_ratio) else
                   f"not converged: stopped at the iteration limit ({max_iterations})")
    if any(h.ratio_estimated for h in history):
        q = q_of(system)
        for h, scale in zip(history[1:], scales):
            if h.ratio_estimated:
                sd = q * np.sqrt(scale)
                h.max_correction_ratio = float(np.max(np.abs(h.corrections) / np.where(sd > 0, sd, np.inf)))
    last = history[-1]
    if status == "converged" and len(history) >= 3 and history[-1].corrections is not None:
        a, b = history[-1].corrections, history[-2].corrections
        if b is not None and float(a @ b) < -0.5 * np.linalg.norm(a) * np.linalg.norm(b) and last.max_correction_ratio > 1:
            warnings.append("σ0 settled while the corrections still alternate in sign (oscillation)")
    if redundancy <= 0:
        warnings.append("redundancy is zero: σ0 cannot be estimated; a posteriori σ equal the a priori ones")
    if system.deficient:
        system = linear_system(problem, labels, rcond)  # raises RankDeficiencyError, naming the parameters
    x_final, cov = problem.get_vector(), system.covariance()
    _check_finite(labels, x_final, cov.diag(), m0_of(cost), redundancy)
    return LeastSquaresResult(
        problem=problem, status=status, message=message, history=history,
        sigma0_apriori=s0, sigma0=m0_of(cost), redundancy=redundancy, n_observations=n,
        n_unknowns=p, labels=labels, x=x_final, cov=cov,
        values={k: ps.values.copy() for k, ps in problem.parameter_sets.items()},
        residuals=residuals_final if residuals_final is not None else problem.residuals(),
        condition=system.condition, warnings=warnings, stop=stop, correction_tol=correction_tol,
        sigma0_rtol=sigma0_rtol)


def _check_finite(labels: list[str], x: np.ndarray, var: np.ndarray, sigma0: float, redundancy: int) -> None:
    """Adjusted values, their variances and σ0 must be finite numbers: a value
    or σ of inf or nan is a numerical failure (values or σ of absurd size in
    the input, overflow), never a result."""
    bad = ~np.isfinite(x) | ~np.isfinite(var)
    what = []
    if bad.any():
        idx = np.flatnonzero(bad)
        names = ", ".join(labels[i] for i in idx[:5]) + (f" and {idx.size - 5} more" if idx.size > 5 else "")
        what.append(f"{idx.size} adjusted value(s) or σ are not finite ({names})")
    if redundancy > 0 and not np.isfinite(sigma0):
        what.append(f"σ0 is {sigma0}")
    if what:
        raise NumericalError("numerical failure: " + "; ".join(what) + " — check the input for values or σ "
                             "of absurd size")

