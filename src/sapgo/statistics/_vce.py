"""Variance-component estimation (VCE) per observation group.

The stated covariances of the observation groups of a :class:`~sapgo.lsq.Problem`
are rarely all right: image coordinates, tracking, attitudes, ranges, priors
come from different instruments, each with its own σ. VCE estimates, for each
*component* k (one group, or several pooled), a dimensionless **variance
factor** ``f_k`` such that the covariance of the component's observations is
``f_k · Σ_k`` (``Σ_k`` the stated, a priori covariance): ``√f_k`` multiplies the
stated σ. ``f_k = 1`` says the stated covariance is right.

Notation (whitened form, as the engine holds it). The problem is adjusted with
the current factors, ``Σ_k ← F_k Σ_k``; ``e = L⁻¹ v`` are the whitened
residuals (``v = f(x) − l``), ``J`` the whitened Jacobian, ``N = JᵀJ``,
``N⁻¹`` the engine's inverse (under inner constraints the minimum-trace
generalised inverse: ``J N⁻¹ Jᵀ`` is the projector onto the column space of J
for it as for every generalised inverse) and, for component k with ``n_k``
scalar observations (rows ``E_k``),

* ``q_k = e_kᵀ e_k = v_kᵀ P_k v_k / σ0²`` (``P = σ0² Σ⁻¹``), dimensionless;
* ``N_k = J_kᵀ J_k`` and the **redundancy share**
  ``r_k = n_k − tr(N⁻¹ N_k) = Σ_i tr(I − H_i)``, the sum of the redundancy
  numbers of the component's observations (``H_i`` the hat-matrix block of
  member i, :func:`sapgo.lsq._outliers.member_hat`; the trace of
  ``L (I − H_i) L⁻¹`` is that of ``I − H_i``, so correlated components need
  nothing more). ``Σ_k r_k`` is the redundancy.

Each iteration solves the re-weighted problem (from the previous solution)
and estimates the multipliers ``ρ_k`` of the current factors:

**Förstner** (1979; the simplified, "approximate" estimator)::

    ρ_k = q_k / r_k

costs one :func:`~sapgo.lsq.solve` and one ``member_hat`` per group, for
every solver (dense, Schur-eliminated points, inner constraints). Its σ is
taken as ``σ(f̂_k) = f̂_k √(2 / r_k)``: the variance of ``q_k / r_k`` if
``q_k`` were χ²(r_k) (exact when the hat-matrix block of the component has
eigenvalues 0 or 1 only). For the iterated estimate the exact variance (at the
true factors, normal errors, linear model) is ``2 (H⁻¹)_kk`` with the Helmert
matrix H below, which is never smaller: H = diag(r) − (a positive
semi-definite Laplacian of the couplings ``tr(N⁻¹N_k N⁻¹N_l)``, k ≠ l), so
``(H⁻¹)_kk ≥ 1/r_k``. The Förstner σ is therefore a lower bound, close when
the components share little of the hat matrix (redundancy large against the
number of unknowns they determine jointly); use Helmert's σ where that is not
so.

**Helmert** (rigorous: the best invariant quadratic unbiased estimate at the
true factors; iterated, the REML estimate under normality)::

    H ρ = q,   H_kl = δ_kl (n_k − 2 tr(N⁻¹N_k)) + tr(N⁻¹N_k N⁻¹N_l)

with covariance ``Cov(ρ̂) = 2 H⁻¹`` at the true factors, hence
``σ(f̂_k) = f̂_k √(2 (H⁻¹)_kk)`` at convergence. It needs the dense Jacobian
and the dense ``N⁻¹`` (of the Schur solver too, as long as they fit
:data:`HELMERT_MAX_UNKNOWNS` and :data:`HELMERT_MAX_ELEMENTS`).

Both iterations have the same fixed point: the rows of H sum to ``r_k``
(``Σ_l tr(N⁻¹N_k N⁻¹N_l) = tr(N⁻¹N_k)``), so ``ρ = 1`` solves Helmert's
equations exactly where ``q_k = r_k`` for every k, i.e. where Förstner's
estimates are 1.

**The test that a component differs from 1** (two-sided, at ``alpha``). The
statistic is the estimate itself, ``T_k = f̂_k``, taken under H0 (``f_k = 1``)
as ``χ²(ν_k)/ν_k`` — an F(ν_k, ∞) variable, fractional ν allowed — with ν_k
matched to the variance of the estimate (Satterthwaite):
``ν_k = r_k`` for Förstner (the χ²(r_k) assumption of its σ),
``ν_k = 1/(H⁻¹)_kk`` for Helmert. The p-value is
``2 min(F(ν_k T_k), 1 − F(ν_k T_k))`` (F the χ²(ν_k) distribution function),
and ``[χ²_{α/2}(ν_k), χ²_{1−α/2}(ν_k)] / ν_k`` is the acceptance interval of
f̂_k. With a single component (all groups pooled) this is the χ² test of the
variance factor, :func:`sapgo.statistics.variance_factor_test`.

Estimability. A component whose redundancy share is below ``min_redundancy``
at the stated weights (its observations are not controlled by the others: a
lone prior, one distance in a net of directions) cannot be estimated; it is
held at its stated covariances (f = 1) and flagged ``"not estimable"`` (its σ
and test are NaN). A component heading for the boundary is flagged
``"degenerate"``: its factor staying at the lower bound of ``bounds``, or its
redundancy share vanishing as its weight grows (the data cannot tell its
variance from zero), puts it back to f = 1 (the others are then estimated
given its stated covariances); its factor staying at the upper bound (it
absorbs a gross error, or its σ are understated by orders of magnitude) holds
it there, its observations barely counting. A single step beyond a bound is
clipped to it, not yet flagged. Helmert's solution can be negative far from
the fixed point (stated weights far off, little redundancy); that iteration
then takes Förstner's step, which is positive and has the same fixed point
(said in ``warnings``).
Groups not named in ``components`` are held at their stated covariances.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Literal, Mapping, Sequence

import numpy as np
from scipy import special

from ..errors import InputError, SapgoError
from ..lsq._outliers import member_hat
from ..lsq._problem import ObservationGroup, Problem
from ..lsq._solver import LeastSquaresResult, solve

VCEMethod = Literal["foerstner", "helmert"]
#: The estimators of :func:`variance_components`.
VCE_METHODS = ("foerstner", "helmert")

#: Largest number of unknowns for Helmert's estimator: it holds the dense N⁻¹
#: and one product N⁻¹N_k per component (K·u² numbers, K·u³ operations per
#: iteration).
HELMERT_MAX_UNKNOWNS = 3000
#: Largest dense Jacobian (observations × unknowns) for Helmert's estimator.
HELMERT_MAX_ELEMENTS = 25_000_000

#: Per-component statuses.
STATUSES = ("estimated", "not estimable", "degenerate")


# -- the result -------------------------------------------------------------------

@dataclass(frozen=True)
class VarianceComponent:
    """One estimated variance component.

    Attributes
    ----------
    name : str
    groups : tuple of str
        The observation groups pooled into it.
    factor : float
        f̂: the estimated factor of the stated (a priori) covariances of its
        observations, dimensionless. Their covariance is ``f̂ · Σ``.
    std : float
        σ of f̂ (see the module text: ``f̂ √(2/r_k)`` for Förstner, a lower
        bound; ``f̂ √(2 (H⁻¹)_kk)`` for Helmert); NaN unless estimated.
    redundancy : float
        Redundancy share ``r_k`` at the final weights: the sum of the
        redundancy numbers of its observations.
    n_observations : int
        Scalar observations (members × components).
    quadratic_form : float
        ``v_kᵀ Σ_k⁻¹ v_k`` of the final residuals with the *stated*
        covariances (dimensionless); ``f̂ ≈ quadratic_form / redundancy``.
    dof : float
        ν_k of the test (fractional), NaN unless estimated.
    statistic : float
        The test statistic, f̂ (F(ν_k, ∞) under H0: f = 1); NaN unless estimated.
    p_value : float
        Two-sided.
    low, high : float
        Acceptance interval of f̂ at the level ``alpha`` of the estimation.
    differs : bool
        H0 (the stated covariance is right, f = 1) rejected at ``alpha``.
    status : {"estimated", "not estimable", "degenerate"}
    note : str
        Why a component is not estimated (empty otherwise).
    """

    name: str
    groups: tuple[str, ...]
    factor: float
    std: float
    redundancy: float
    n_observations: int
    quadratic_form: float
    dof: float
    statistic: float
    p_value: float
    low: float
    high: float
    differs: bool
    status: str
    note: str = ""

    @property
    def estimated(self) -> bool:
        return self.status == "estimated"

    @property
    def sigma_scale(self) -> float:
        """``√f̂``: the factor of the stated σ (a posteriori σ = √f̂ · stated σ)."""
        return float(np.sqrt(self.factor))

    @property
    def sigma_scale_std(self) -> float:
        """σ of ``√f̂`` by linear propagation, ``σ(f̂) / (2 √f̂)``."""
        return float(self.std / (2.0 * np.sqrt(self.factor)))

    @property
    def redundancy_fraction(self) -> float:
        """``r_k / n_k``: the mean redundancy number of its observations."""
        return self.redundancy / self.n_observations if self.n_observations else float("nan")

    def as_dict(self) -> dict:
        return {"name": self.name, "groups": list(self.groups), "factor": self.factor, "std": self.std,
                "sigma_scale": self.sigma_scale, "sigma_scale_std": self.sigma_scale_std,
                "redundancy": self.redundancy, "n_observations": self.n_observations,
                "quadratic_form": self.quadratic_form, "dof": self.dof, "statistic": self.statistic,
                "p_value": self.p_value, "low": self.low, "high": self.high, "differs": self.differs,
                "status": self.status, "note": self.note}


@dataclass
class VarianceComponents:
    """Outcome of :func:`variance_components`.

    Attributes
    ----------
    method : {"foerstner", "helmert"}
    components : list of VarianceComponent
        In the order of the ``components`` argument (or of the groups).
    held_groups : list of str
        Groups named by no component: held at their stated covariances.
    history : ndarray, shape (iterations + 1, n_components)
        Row t: the factors adjustment t + 1 was made with (row 0: 1, the
        stated covariances; extrapolated ones included, see ``accelerate``);
        the last row: the final estimates.
    converged : bool
        Every estimated factor changed by less than ``tolerance`` (relative)
        in the last iteration, and every adjustment converged.
    iterations : int
        Adjustments made (one per iteration).
    message : str
        Why the iteration stopped, in one sentence.
    warnings : list of str
        Components held (not estimable, degenerate) and why.
    tolerance, alpha : float
    result : LeastSquaresResult
        The last adjustment: of the problem weighted with ``history[-2]``,
        whose residuals gave the final estimates (``history[-1]``, which
        differ from them by less than ``tolerance`` when converged).
        ``result.problem`` is that problem.
    problem : Problem
        The re-weighted problem with the final factors (a copy: the input
        problem is untouched), its values at the adjusted ones.
    helmert_matrix : ndarray, shape (n_components, n_components) or None
        H of the last iteration (Helmert only), dimensionless.
    """

    method: str
    components: list[VarianceComponent]
    held_groups: list[str]
    history: np.ndarray
    converged: bool
    iterations: int
    message: str
    warnings: list[str]
    tolerance: float
    alpha: float
    result: LeastSquaresResult
    problem: Problem
    helmert_matrix: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.components)

    def __iter__(self) -> Iterator[VarianceComponent]:
        return iter(self.components)

    def __getitem__(self, name: str) -> VarianceComponent:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"no variance component {name!r}; there are {[c.name for c in self.components]}")

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.components]

    @property
    def factors(self) -> np.ndarray:
        """f̂ of every component, shape (n_components,)."""
        return np.array([c.factor for c in self.components])

    @property
    def stds(self) -> np.ndarray:
        """σ(f̂) of every component, shape (n_components,)."""
        return np.array([c.std for c in self.components])

    @property
    def method_name(self) -> str:
        return "Förstner" if self.method == "foerstner" else "Helmert"

    def summary(self) -> str:
        """One sentence for the top of a report."""
        est = [c for c in self.components if c.estimated]
        diff = [c.name for c in est if c.differs]
        held = [c.name for c in self.components if not c.estimated]
        how = f"VARIANCE COMPONENTS ({self.method_name}, iterated): "
        state = (f"converged in {self.iterations} iterations" if self.converged
                 else "NOT CONVERGED: " + self.message.removeprefix("not converged: "))
        test = (f"; {len(diff)} of {len(est)} differ from the stated covariances at α = {self.alpha:g} "
                f"({', '.join(diff)})" if diff else
                f"; none of {len(est)} differs from the stated covariances at α = {self.alpha:g}")
        tail = f"; not estimated: {', '.join(held)}" if held else ""
        return how + state + test + tail

    def table(self) -> str:
        """Fixed-width table. f̂ multiplies the stated variances, √f̂ the
        stated σ (both dimensionless); r the redundancy share; ν and p of the
        two-sided test of f = 1 (F(ν, ∞))."""
        head = (f"{'component':<24} {'n':>6} {'r':>9} {'f':>11} {'σ(f)':>10} {'√f':>9} "
                f"{'ν':>8} {'p':>8}  ")
        lines = [head, "-" * len(head)]
        for c in self.components:
            if c.estimated:
                tail = f"{c.dof:8.1f} {c.p_value:8.4f}  {'*' if c.differs else ''}"
                sd = f"{c.std:10.4g}"
            else:
                tail = f"{'—':>8} {'—':>8}  {c.status}"
                sd = f"{'—':>10}"
            lines.append(f"{c.name[:24]:<24} {c.n_observations:6d} {c.redundancy:9.3f} {c.factor:11.5g} {sd} "
                         f"{c.sigma_scale:9.4g} {tail}")
        lines.append(f"n: observations; r: redundancy share; f: estimated factor of the stated variances, √f of "
                     f"the stated σ (dimensionless); ν, p: two-sided test of f = 1 against F(ν, ∞); * differs "
                     f"at α = {self.alpha:g} ({self.method_name})")
        if self.held_groups:
            lines.append("held at the stated covariances: " + ", ".join(self.held_groups))
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """Plain types for JSON outputs (NaN where a value does not exist)."""
        return {"method": self.method, "converged": self.converged, "iterations": self.iterations,
                "message": self.message, "warnings": list(self.warnings), "tolerance": self.tolerance,
                "alpha": self.alpha, "held_groups": list(self.held_groups),
                "components": [c.as_dict() for c in self.components],
                "history": self.history.tolist(),
                "sigma0": float(self.result.sigma0), "sigma0_apriori": float(self.result.sigma0_apriori)}


# -- the estimation ----------------------------------------------------------------

def _parse_components(problem: Problem, components: Mapping[str, Sequence[str] | str] | None
                      ) -> tuple[list[str], list[list[int]], list[int]]:
    """Component names, the group indices of each, and the held groups."""
    names = [g.name for g in problem.groups]
    if not names:
        raise InputError("variance components: the problem has no observation groups")
    if components is None:
        return list(names), [[i] for i in range(len(names))], []
    if not isinstance(components, Mapping):
        raise InputError("variance components: 'components' must map component names to lists of group "
                         f"names, got {type(components).__name__}")
    if not components:
        raise InputError("variance components: 'components' is empty; leave it out for one component per "
                         f"group ({', '.join(names)})")
    pos = {n: i for i, n in enumerate(names)}
    owner: dict[str, str] = {}
    comp_names, comp_groups = [], []
    for cname, groups in components.items():
        groups = [groups] if isinstance(groups, str) else list(groups)
        if not groups:
            raise InputError(f"variance component {cname!r} names no observation group")
        unknown = [g for g in groups if g not in pos]
        if unknown:
            raise InputError(f"variance component {cname!r}: unknown observation group(s) "
                             f"{', '.join(map(repr, unknown))}; the problem has {', '.join(map(repr, names))}")
        if len(set(groups)) < len(groups):
            raise InputError(f"variance component {cname!r} names an observation group twice")
        for g in groups:
            if g in owner:
                raise InputError(f"observation group {g!r} is in two variance components "
                                 f"({owner[g]!r} and {cname!r})")
            owner[g] = str(cname)
        comp_names.append(str(cname))
        comp_groups.append([pos[g] for g in groups])
    held = [i for i, n in enumerate(names) if n not in owner]
    return comp_names, comp_groups, held


def _check_helmert_size(problem: Problem) -> None:
    n, p = problem.n_observations(), problem.n_unknowns()
    if p > HELMERT_MAX_UNKNOWNS or n * p > HELMERT_MAX_ELEMENTS:
        raise SapgoError(
            f"Helmert's variance-component estimation needs the dense Jacobian and N⁻¹ "
            f"({n} observations × {p} unknowns; limits {HELMERT_MAX_UNKNOWNS} unknowns and "
            f"{HELMERT_MAX_ELEMENTS:.3g} Jacobian elements): too large for this problem"
            + (" with eliminated points" if problem.eliminated else "")
            + "; use method='foerstner', which needs only the hat-matrix blocks of the members "
              "(any solver, any size)")


def _reweighted(base: Problem, factors: np.ndarray, values: Mapping[str, np.ndarray] | None) -> Problem:
    """A copy of ``base`` with group g's covariances times ``factors[g]``,
    started from ``values`` (parameter set → block values)."""
    groups = [g if f == 1.0 else g.scaled(float(f)) for g, f in zip(base.groups, factors)]
    q = base.copy(groups)
    if values is not None:
        for name, ps in q.parameter_sets.items():
            ps.values[...] = values[name]
    return q


def _group_q(result: LeastSquaresResult, g: ObservationGroup) -> float:
    """``vᵀ Σ⁻¹ v`` of a group with the covariances it was adjusted with."""
    e = np.einsum("nij,nj->ni", g.whitener, np.asarray(result.residuals[g.name], dtype=float))
    return float(np.sum(e * e))


def _group_redundancy(result: LeastSquaresResult, g: ObservationGroup) -> float:
    """Sum of the redundancy numbers of a group: ``Σ_i tr(I − H_i)``."""
    H = member_hat(result, g)
    return float(g.observed.size - np.einsum("nii->", H))


def _helmert(result: LeastSquaresResult, blocks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Helmert matrix, ``n_k − tr(N⁻¹N_k)`` and q of row blocks of the dense system."""
    r, J = result.problem.linearize()
    assert J is not None
    Ninv = result.N_inv
    # T_k = N⁻¹ N_k; tr(T_k T_l) = Σ_ij (T_k)_ij (T_l)_ji.
    T = np.stack([Ninv @ (J[rows].T @ J[rows]) for rows in blocks])
    t = np.einsum("kii->k", T)
    n_k = np.array([rows.size for rows in blocks], dtype=float)
    H = np.einsum("kij,lji->kl", T, T)
    H = 0.5 * (H + H.T)
    H[np.diag_indices_from(H)] += n_k - 2.0 * t
    q = np.array([float(r[rows] @ r[rows]) for rows in blocks])
    return H, n_k - t, q


@dataclass
class _Evaluation:
    """One adjustment at given factors and the estimate made from it."""

    result: LeastSquaresResult
    rho: np.ndarray             # step: multipliers of the current factors (1 where held)
    rho_plain: np.ndarray       # the estimate itself, before shortening to the bounds
    r_k: np.ndarray             # redundancy shares of the components
    cov_rho: np.ndarray | None  # 2 H⁻¹ over the estimated components (Helmert)
    H: np.ndarray | None
    held_now: bool              # some component was held in this evaluation


def variance_components(problem: Problem, *, components: Mapping[str, Sequence[str] | str] | None = None,
                        method: VCEMethod = "foerstner", max_iterations: int = 100, tolerance: float = 1e-5,
                        alpha: float = 0.05, min_redundancy: float = 1e-3,
                        bounds: tuple[float, float] = (1e-8, 1e8), accelerate: bool = True,
                        **solve_options) -> VarianceComponents:
    """Estimate a variance factor per observation group (or pooled groups).

    Parameters
    ----------
    problem : Problem
        Left untouched: every adjustment is made on a re-weighted copy
        (:meth:`Problem.copy`, :meth:`ObservationGroup.scaled`), the first
        from the problem's values, every later one from the previous solution.
    components : mapping of str to sequence of str, optional
        Component name → the observation groups pooled into it (one group
        name as a string is accepted). Default: one component per group,
        named as the group. Groups named by no component are held at their
        stated covariances.
    method : {"foerstner", "helmert"}
        ``"foerstner"``: ``ρ_k = q_k / r_k``, any solver and size.
        ``"helmert"``: ``H ρ = q`` with the rigorous σ ``2 H⁻¹``; needs the
        dense Jacobian and N⁻¹ (see the module text).
    max_iterations : int
        Adjustments at most (≥ 1), one per iteration. ``1`` gives the
        non-iterated estimate from the stated weights (``converged`` only if
        it is 1 to ``tolerance``).
    tolerance : float
        Stop when the estimate from the last adjustment changes every
        estimated factor by less than this, relative (``|ρ_k − 1| <
        tolerance``), > 0. The σ of the estimates are usually several
        percent: the default is far below them.
    alpha : float
        Two-sided level of the test of f = 1 per component, in (0, 1).
    min_redundancy : float
        Components with a smaller redundancy share r_k at the stated weights
        are not estimable (held at f = 1, flagged); one whose share falls
        below it as its weight grows is degenerate. ≥ 0.
    bounds : (float, float)
        Admissible range of a factor (relative to the stated covariance).
        A step that would leave it is shortened (for all components alike);
        a factor that stays at a bound is flagged ``"degenerate"`` (see the
        module text).
    accelerate : bool
        Extrapolate the iteration (SQUAREM, Varadhan & Roland 2008, on the
        logarithms x of the factors: after two plain steps x0 → x1 → x2, with
        ``r = x1 − x0``, ``v = x2 − 2 x1 + x0``, ``a = min(−‖r‖/‖v‖, −1)``, the
        next factors are ``exp(x0 − 2 a r + a² v)``; x2 is taken instead if
        that leaves ``bounds``, or after it if the step from it is longer
        than ‖r‖). Förstner's iteration converges linearly, slowly for
        components that share most of their redundancy with others (ranges
        in a bundle: about 100 iterations for 10⁻⁵), Helmert's slowly where
        it falls back to Förstner's step; the extrapolation changes the path
        only — convergence is always judged by a plain estimate, so the fixed
        point is the same. ``history`` holds the extrapolated factors too.
    **solve_options
        Passed to :func:`sapgo.lsq.solve` (``correction_tol``, ``stop``, …;
        its ``method`` and ``max_iterations``, which this function's own
        shadow, as ``solve_method`` and ``solve_max_iterations``). Every
        adjustment must converge, else the estimation stops there
        (``converged`` False, the message says why).

    Returns
    -------
    VarianceComponents

    Raises
    ------
    InputError
        Unknown group names, empty components, a group in two components,
        invalid parameters.
    SapgoError
        Helmert on a problem too large for the dense matrices, or whose
        components cannot be separated (singular H); no component estimable
        (every redundancy share below ``min_redundancy``).
    RankDeficiencyError
        From :func:`sapgo.lsq.solve`.
    """
    if not isinstance(problem, Problem):
        raise InputError(f"variance components: expected a Problem, got {type(problem).__name__}")
    if method not in VCE_METHODS:
        raise InputError(f"variance components: method must be one of {VCE_METHODS}, got {method!r}")
    if isinstance(max_iterations, bool) or not (isinstance(max_iterations, (int, np.integer)) and max_iterations >= 1):
        raise InputError(f"variance components: max_iterations must be an integer ≥ 1, got {max_iterations!r}")
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise InputError(f"variance components: tolerance must be > 0, got {tolerance!r}")
    if not (0.0 < alpha < 1.0):
        raise InputError(f"variance components: alpha must lie in (0, 1), got {alpha!r}")
    if not (np.isfinite(min_redundancy) and min_redundancy >= 0):
        raise InputError(f"variance components: min_redundancy must be ≥ 0, got {min_redundancy!r}")
    lo_b, hi_b = (float(b) for b in bounds)
    if not (0.0 < lo_b < 1.0 < hi_b < np.inf):
        raise InputError(f"variance components: bounds must satisfy 0 < low < 1 < high < ∞, got {bounds!r}")
    names, comp_groups, held = _parse_components(problem, components)
    helmert = method == "helmert"
    if helmert:
        _check_helmert_size(problem)
    accelerate = bool(accelerate)
    for ours, theirs in (("solve_method", "method"), ("solve_max_iterations", "max_iterations")):
        if ours in solve_options:
            solve_options[theirs] = solve_options.pop(ours)

    K, G = len(names), len(problem.groups)
    comp_of = np.full(G, -1, dtype=np.intp)
    for k, gs in enumerate(comp_groups):
        comp_of[gs] = k
    n_obs = np.array([sum(problem.groups[i].observed.size for i in gs) for gs in comp_groups])
    blocks: list[np.ndarray] = []
    if helmert:
        # Row blocks of the stacked system: the components, then each held group.
        offs = np.concatenate([[0], np.cumsum([g.observed.size for g in problem.groups])])
        rows_of = [np.arange(offs[i], offs[i + 1]) for i in range(G)]
        blocks = [np.concatenate([rows_of[i] for i in gs]) for gs in comp_groups] + [rows_of[i] for i in held]

    log_lo, log_hi = np.log(lo_b), np.log(hi_b)
    status = ["estimated"] * K
    notes = [""] * K
    warnings: list[str] = []
    fallback = 0
    values: dict[str, np.ndarray] | None = None

    def is_active() -> np.ndarray:
        return np.array([s == "estimated" for s in status])

    def hold(k: int, kind: str, note: str) -> None:
        status[k], notes[k] = kind, note
        warnings.append(f"variance component {names[k]!r} is {kind} ({note})")

    def evaluate(F: np.ndarray) -> _Evaluation:
        """Adjust at the factors F and estimate their multipliers."""
        nonlocal values, fallback
        gfac = np.where(comp_of >= 0, F[np.maximum(comp_of, 0)], 1.0)
        q_problem = _reweighted(problem, gfac, values)
        result = solve(q_problem, **solve_options)
        rho = np.ones(K)
        if not result.converged:
            return _Evaluation(result, rho, rho.copy(), np.full(K, np.nan), None, None, False)
        values = result.values
        held_before = int((~is_active()).sum())
        reset = np.zeros(K, dtype=bool)
        if helmert:
            H, r_blocks, q_blocks = _helmert(result, blocks)
            r_k = r_blocks[:K]
        else:
            q_g = np.array([_group_q(result, g) if comp_of[i] >= 0 else 0.0
                            for i, g in enumerate(q_problem.groups)])
            r_g = np.array([_group_redundancy(result, g) if comp_of[i] >= 0 else 0.0
                            for i, g in enumerate(q_problem.groups)])
            q_k = np.array([q_g[gs].sum() for gs in comp_groups])
            r_k = np.array([r_g[gs].sum() for gs in comp_groups])
        # Redundancy numbers lie in [0, 1]; a negative sum is rounding.
        r_k = np.maximum(r_k, 0.0)
        for k in np.flatnonzero(is_active() & ~(r_k >= min_redundancy)):
            if F[k] == 1.0:
                hold(k, "not estimable", f"redundancy share r = {r_k[k]:.3g} < {min_redundancy:g}: its "
                                         "observations are not controlled by the others; held at the stated "
                                         "covariances (f = 1)")
            else:
                # Its weight grew until the others no longer control it: the
                # estimate heads for the boundary f = 0.
                hold(k, "degenerate", f"redundancy share fell to r = {r_k[k]:.3g} < {min_redundancy:g} at "
                                      f"f = {F[k]:.3g}: its variance cannot be told from zero; held at the "
                                      "stated covariances (f = 1)")
                reset[k] = True
        active = is_active()
        if not active.any():
            shares = ", ".join(f"{n}: r = {r:.3g}" for n, r in zip(names, r_k))
            raise SapgoError(f"no variance component is estimable: every redundancy share is below "
                             f"{min_redundancy:g} ({shares})")
        cov_rho = Hk = None
        if helmert:
            e = np.flatnonzero(active)
            fixed = np.setdiff1d(np.arange(H.shape[0]), e)
            # Held components and groups keep ρ = 1: their columns go to the right.
            rhs = q_blocks[e] - H[np.ix_(e, fixed)].sum(axis=1)
            He = H[np.ix_(e, e)]
            d = np.sqrt(np.abs(np.diag(He)))
            d = np.where(d > 0, d, 1.0)
            lam = np.linalg.eigvalsh(He / d[:, None] / d[None, :])
            if not lam[0] > 1e-10 * lam[-1]:
                # E.g. two groups in one levelling loop: H = r rᵀ, the data
                # cannot say which group the misclosure belongs to.
                raise SapgoError("Helmert's equations are singular: the components "
                                 f"{', '.join(names[k] for k in e)} cannot be separated (they share the same "
                                 "redundancy); pool them, or use method='foerstner' (which then gives them "
                                 "one common factor)")
            Hinv = np.linalg.inv(He)
            rho[e] = Hinv @ rhs
            Hk = H[:K, :K]
            cov_rho = np.full((K, K), np.nan)
            cov_rho[np.ix_(e, e)] = 2.0 * Hinv
            if not np.all(rho[e] > 0):
                # Far from the fixed point (stated weights far off, little
                # redundancy) Helmert's solution can be negative; Förstner's
                # step is positive and has the same fixed point.
                fallback += 1
                rho[active] = q_blocks[:K][active] / r_k[active]
        else:
            rho[active] = q_k[active] / r_k[active]
        rho_plain = rho.copy()
        for k in np.flatnonzero(active & ~(rho > 0)):
            # Förstner with q_k = 0: residuals exactly zero.
            hold(k, "degenerate", "its residuals vanish (q = 0): its variance cannot be told from zero; held at "
                                  "the stated covariances (f = 1)")
            reset[k] = True
        # A step that would leave the bounds is shortened, for every component
        # alike (in log F, so that their ratios still move the right way: one
        # step from far-off stated weights can overshoot for all of them); a
        # component already at a bound that the estimate pushes further out is
        # degenerate.
        x = np.log(F)
        while True:
            active = is_active()
            d = np.where(active, np.log(np.where(active, rho, 1.0)), 0.0)
            t = np.ones(K)
            up, down = active & (x + d > log_hi), active & (x + d < log_lo)
            t[up] = (log_hi - x[up]) / d[up]
            t[down] = (log_lo - x[down]) / d[down]
            stuck = (up | down) & (t <= 1e-9)
            if not stuck.any():
                break
            for k in np.flatnonzero(stuck & down):
                hold(k, "degenerate", f"its factor stays at the lower bound {lo_b:g}: its variance cannot be told "
                                      "from zero; held at the stated covariances (f = 1)")
                reset[k] = True
            for k in np.flatnonzero(stuck & up):
                hold(k, "degenerate", f"its factor stays at the upper bound {hi_b:g}: it absorbs a gross error, "
                                      f"or its stated σ are far too small; held at f = {hi_b:g} (its "
                                      "observations barely count)")
        active = is_active()
        step = float(t[active].min()) if active.any() else 1.0
        x_new = x + step * d
        # Land exactly on a bound (exp(log) does not), so "at the bound" is exact.
        x_new = np.where(np.abs(x_new - log_hi) < 1e-12, log_hi, np.where(np.abs(x_new - log_lo) < 1e-12, log_lo,
                                                                           x_new))
        F_to = np.where(x_new == log_hi, hi_b, np.where(x_new == log_lo, lo_b, np.exp(x_new)))
        rho = np.where(active, F_to / F, 1.0)
        # A component put back to its stated covariances: ρ = 1/F.
        rho[reset] = 1.0 / F[reset]
        held_now = int((~is_active()).sum()) > held_before
        return _Evaluation(result, rho, rho_plain, r_k, cov_rho, Hk, held_now)

    F = np.ones(K)
    history = [F.copy()]
    converged, message = False, ""
    pending = None   # (x0, x1) of a SQUAREM cycle, logarithms of the factors
    guard = None     # (x2, ‖r‖) after an extrapolation
    ev = None
    it = 0
    while it < max_iterations:
        it += 1
        ev = evaluate(F)
        if not ev.result.converged:
            message = (f"not converged: the adjustment of iteration {it} stopped as '{ev.result.status}' "
                       f"({ev.result.message})")
            history.append(F.copy())
            break
        active = is_active()
        if not active.any():
            message = "no component is left to estimate: every one is held (see the warnings)"
            F = F * ev.rho
            history.append(F.copy())
            break
        step = np.where(active, np.log(ev.rho), 0.0)
        # Converged is judged by the estimate itself, not by a shortened step.
        change = np.where(active, np.abs(ev.rho_plain - 1.0), 0.0)
        worst = int(np.argmax(np.where(active, change, -1.0)))
        F_plain = F * ev.rho
        if change[worst] < tolerance and not ev.held_now:
            converged = True
            message = (f"converged in {it} iteration{'s' if it > 1 else ''}: every estimated factor changed by "
                       f"less than {tolerance:g} (relative) in the last one")
            F = F_plain
            history.append(F.copy())
            break
        if it == max_iterations:
            message = (f"not converged: after {it} iteration{'s' if it > 1 else ''} the factor of "
                       f"{names[worst]!r} still changes by {change[worst]:.3g} (relative; tolerance {tolerance:g})")
            F = F_plain
            history.append(F.copy())
            break
        F_next = F_plain
        if not accelerate or ev.held_now:
            pending = guard = None
        elif guard is not None and np.linalg.norm(step) > guard[1]:
            # The extrapolated point is worse than the start of its cycle.
            F_next = np.where(active, np.exp(guard[0]), F)
            pending = guard = None
        elif pending is None:
            guard = None
            pending = (np.log(F), np.log(F_plain))
        else:
            x0, x1 = pending
            x2 = np.log(F_plain)
            r, v = np.where(active, x1 - x0, 0.0), np.where(active, x2 - 2.0 * x1 + x0, 0.0)
            nr, nv = np.linalg.norm(r), np.linalg.norm(v)
            a = min(-nr / nv, -1.0) if nv > 0 else -1.0
            x_new = x0 - 2.0 * a * r + a * a * v
            if np.all(np.isfinite(x_new)) and np.all((x_new[active] > log_lo) & (x_new[active] < log_hi)):
                F_next = np.where(active, np.exp(x_new), F_plain)
                guard = (x2, nr)
            pending = None
        F = F_next
        history.append(F.copy())
    assert ev is not None
    result = ev.result
    if fallback:
        warnings.append(f"Helmert's estimates were not all positive in {fallback} iteration(s); Förstner's step "
                        "(same fixed point) was taken there")

    # Final quantities: q with the stated covariances, and σ of the estimates.
    gfac = np.where(comp_of >= 0, F[np.maximum(comp_of, 0)], 1.0)
    final_problem = _reweighted(problem, gfac, result.values)
    q_stated = np.array([sum(_group_q(result, problem.groups[i]) for i in gs) for gs in comp_groups])
    est = np.array([s_ == "estimated" for s_ in status]) & result.converged
    var_rel = np.full(K, np.nan)
    if helmert and ev.cov_rho is not None:
        var_rel[est] = np.diag(ev.cov_rho)[est]
    else:
        var_rel[est] = 2.0 / ev.r_k[est]
    est &= var_rel > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(est, 2.0 / var_rel, np.nan)
    # χ²(ν) through the regularised incomplete gamma function (fractional ν).
    half = nu / 2.0
    cdf, sf = special.gammainc(half, half * F), special.gammaincc(half, half * F)
    p_val = np.minimum(1.0, 2.0 * np.minimum(cdf, sf))
    low = special.gammaincinv(half, alpha / 2.0) / half
    high = special.gammainccinv(half, alpha / 2.0) / half
    comps = []
    for k in range(K):
        group_names = tuple(problem.groups[i].name for i in comp_groups[k])
        nan = float("nan")
        if est[k]:
            comps.append(VarianceComponent(
                names[k], group_names, float(F[k]), float(F[k] * np.sqrt(var_rel[k])), float(ev.r_k[k]),
                int(n_obs[k]), float(q_stated[k]), float(nu[k]), float(F[k]), float(p_val[k]), float(low[k]),
                float(high[k]), bool(p_val[k] < alpha), "estimated", notes[k]))
        else:
            note = notes[k] or ("" if result.converged else "the last adjustment did not converge")
            comps.append(VarianceComponent(
                names[k], group_names, float(F[k]), nan, float(ev.r_k[k]), int(n_obs[k]), float(q_stated[k]),
                nan, nan, nan, nan, nan, False, status[k], note))
    return VarianceComponents(
        method=method, components=comps, held_groups=[problem.groups[i].name for i in held],
        history=np.array(history), converged=converged, iterations=it, message=message, warnings=warnings,
        tolerance=float(tolerance), alpha=float(alpha), result=result, problem=final_problem,
        helmert_matrix=ev.H)
