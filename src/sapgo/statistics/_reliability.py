"""Reliability after Baarda: minimal detectable bias (internal reliability)
and its effect on the unknowns (external reliability), for every observation
of an adjustment and every solver.

Notation as in :mod:`sapgo.lsq._outliers`: observation i is component j of a
member with covariance ``Σ = L Lᵀ`` (its own unit squared, σ0 already carried:
``W = σ0² Σ⁻¹``), ``P = Σ⁻¹``, ``N = Bᵀ P B`` and ``Q_vv = Σ − B N⁻¹ Bᵀ``
(a priori). With ``e_i`` the unit vector of observation i:

* **redundancy number** ``r_i = (Q_vv P)_ii`` (from :func:`outlier_test`);
* **test of a bias in observation i** (Baarda's w, generalised to correlated
  observations): ``w_i = e_iᵀ P v / √(e_iᵀ P Q_vv P e_i)``. A bias ∇ in the
  observed value shifts ``E w_i`` by ``∇ √q_i`` with ``q_i = e_iᵀ P Q_vv P
  e_i``. For an uncorrelated observation ``q_i = r_i/σ_i²`` and ``w_i = v_i /
  σ_vi``: exactly the standardized residual of :func:`outlier_test`. For a
  component of a correlated member (a 3-D model point with a full covariance)
  the standardized residual ``v_i/σ_vi`` is a different, less powerful test of
  that bias; :attr:`Reliability.statistic` is the generalised one.
* **non-centrality** ``δ0(α, β)``: the shift of a unit normal statistic that
  the two-sided test at level α detects with probability ``1 − β`` (the
  *power*): the root of ``Φ(δ − c) + Φ(−δ − c) = 1 − β``, ``c = Φ⁻¹(1 − α/2)``
  (4.13 for α = 0.001, β = 0.20; Baarda's ``c + Φ⁻¹(1 − β)`` to 10⁻¹⁰ there);
* **minimal detectable bias** (MDB, internal reliability): ``∇_i = δ0 /
  √q_i``, i.e. ``δ0 σ_i / √r_i`` for uncorrelated observations, in the
  observation's unit;
* **external reliability**: the effect of that bias on the unknowns, ``∇x_i =
  N⁻¹ Bᵀ P e_i ∇_i`` (the estimate moves by ∇x_i when observation i is off by
  ∇_i; a generalised inverse of the inner-constraint datum gives the shift
  in that datum). Reported per observation: the largest shift of any point
  ``max_P ‖∇x_P‖`` (the norm over the point's coordinates) and that point;
  and Baarda's bias-to-noise ratio ``δ̄0_i = √(∇x_iᵀ N ∇x_i)`` =
  ``δ0 √((P_ii − q_i)/q_i)`` = ``δ0 √((1 − r_i)/r_i)`` for uncorrelated
  observations, which bounds the effect on any function f of the unknowns by
  ``δ̄0_i σ_f``.

``scale="a posteriori"`` replaces the stated σ by the estimated ones (times
m0/σ0) and keeps δ0 of the normal test: MDB and shifts scale by m0/σ0 (the
τ-test's exact power at that bias is slightly lower for small redundancy).

Observations with ``r_i`` below ``min_redundancy`` (the engine's
:data:`~sapgo.lsq._outliers.MIN_REDUNDANCY`) are not testable: a bias there
does not show in the residuals; their MDB and δ̄0 are infinite.

Cost: ``r_i`` and ``q_i`` need only each member's hat block (as the outlier
test). The external reliability needs ``N⁻¹`` times one right-hand side per
observation: ``N⁻¹ G`` for G (unknowns × observations) in chunks — a matrix
product with the dense ``N⁻¹``; with eliminated points, ``A Q_RR Aᵀ G +
N_ee⁻¹ G_e``: the reduced unknowns' shift from the reduced inverse, the
points' by back-substitution through their coupling (never the full
covariance). It costs O(observations × unknowns) and is skipped by default
above :data:`EXTERNAL_LIMIT`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..lsq._outliers import MIN_REDUNDANCY, _group_jacobian, member_hat, outlier_test

if TYPE_CHECKING:  # pragma: no cover
    from ..lsq import LeastSquaresResult

#: External reliability is computed by default when observations × unknowns
#: is at most this (about 10 s of matrix products; it is O(n · p)).
EXTERNAL_LIMIT = 5e7


def noncentrality(alpha: float = 0.001, power: float = 0.80) -> float:
    """Baarda's δ0: the mean shift of a unit normal test statistic that the
    two-sided test at level ``alpha`` detects with probability ``power``.

    Solves ``Φ(δ − c) + Φ(−δ − c) = power`` with ``c = Φ⁻¹(1 − α/2)``
    (both tails; the second is negligible for usual α). 4.132 for α = 0.001,
    power 0.80; 2.802 for α = 0.05, power 0.80.
    """
    from scipy import optimize, stats
    if not (0.0 < alpha < 1.0):
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    if not (alpha < power < 1.0):
        raise ValueError(f"power must lie in (alpha, 1), got {power!r}")
    c = float(stats.norm.isf(alpha / 2))

    def f(d: float) -> float:
        return float(stats.norm.sf(c - d) + stats.norm.cdf(-c - d)) - power

    hi = c + float(stats.norm.isf(1 - power)) + 10.0
    return float(optimize.brentq(f, 0.0, hi, xtol=1e-14, rtol=1e-14))


def _default_point_set(problem) -> str | None:
    if problem.eliminated is not None:
        return problem.eliminated
    for name in ("points", "ground"):
        if name in problem.parameter_sets:
            return name
    return None


def normal_solve(cov, G: np.ndarray) -> np.ndarray:
    """``N⁻¹ G`` for the covariance provider of any solver, G shape (p, c).

    Dense: one product. Schur (points eliminated): every unknown is a row
    ``a_u`` over the reduced unknowns plus the point's own part, so ``N⁻¹ G =
    A Q_RR (Aᵀ G) + D G`` with D the points' ``N_ee⁻¹`` (back-substitution);
    the reduced inverse is used as the solver holds it (dense or banded).
    Inner constraints on eliminated points: the minimal datum's product, then
    the rank-2d S-transformation.
    """
    from ..lsq._datum_schur import TransformedCovariance
    from ..lsq._linear import DenseCovariance, SchurCovariance
    G = np.asarray(G, dtype=float)
    if isinstance(cov, DenseCovariance):
        return cov.N_inv @ G
    if isinstance(cov, TransformedCovariance):
        out = np.zeros_like(G)
        out[cov.keep] = normal_solve(cov.inner, G[cov.keep])
        HtG, WtG = cov.H.T @ G, cov.W.T @ G
        return out - cov.H @ WtG - cov.W @ HtG + cov.H @ (cov.M @ HtG)
    if isinstance(cov, SchurCovariance):
        p = cov.rpos.size
        A, e, c = cov._rows(np.arange(p))
        out = np.asarray(A @ cov.Q.times(np.asarray(A.T @ G)))
        isE = np.flatnonzero(e >= 0)
        if isE.size:
            nE, k = cov.NEE_inv.shape[:2]
            cols = np.full((nE, k), -1, dtype=np.intp)
            cols[e[isE], c[isE]] = isE
            ok = cols >= 0
            Ge = G[np.maximum(cols, 0)] * ok[:, :, None]           # (nE, k, c)
            DG = cov.NEE_inv @ Ge
            out[cols[ok]] += DG[ok]
        return out
    return cov.full() @ G


@dataclass
class Reliability:
    """Internal and external reliability of every scalar observation.

    Arrays have length ``n_observations``, in the engine's stacking order (that
    of :class:`~sapgo.lsq.OutlierTest`: groups, members, components).

    Attributes
    ----------
    scale : {"a priori", "a posteriori"}
        σ as stated, or scaled by m0/σ0.
    alpha, power : float
        Two-sided level of the test per observation, and its power 1 − β.
    delta0 : float
        Non-centrality δ0(α, β) (:func:`noncentrality`).
    min_redundancy : float
    sigma0_apriori, sigma0 : float
    group : ndarray of str
    id : list of str
    component : ndarray of str
    member : ndarray of int
        Index of the member within its group.
    sigma : ndarray
        σ of the observation (``√Σ_ii``, times m0/σ0 a posteriori), its unit.
    redundancy_number : ndarray
        ``r_i``.
    mdb : ndarray
        Minimal detectable bias ∇_i, the observation's unit; inf where not
        testable.
    delta_bar : ndarray
        Baarda's δ̄0_i (dimensionless); inf where not testable.
    statistic : ndarray
        Generalised w (a priori) or w·σ0/m0 (a posteriori) of every
        observation: the test whose power the MDB states; equals
        :attr:`OutlierTest.statistic` for uncorrelated observations. NaN where
        not testable.
    testable : ndarray of bool
        ``r_i ≥ min_redundancy`` (and ``q_i`` positive).
    correlated : ndarray of bool
        The observation's member has correlated components.
    point_set : str or None
        Parameter set whose blocks the external reliability is reported for.
    point_shift : ndarray
        ``max_P ‖∇x_P‖`` over the blocks of ``point_set``, in their unit; NaN
        where not computed or not testable.
    point : ndarray of str
        Id of the block with that shift ("" where none).
    external : str
        How the external reliability was obtained, or why it was not.
    """

    scale: str
    alpha: float
    power: float
    delta0: float
    min_redundancy: float
    sigma0_apriori: float
    sigma0: float
    group: np.ndarray
    id: list[str]
    component: np.ndarray
    member: np.ndarray
    sigma: np.ndarray
    redundancy_number: np.ndarray
    mdb: np.ndarray
    delta_bar: np.ndarray
    statistic: np.ndarray
    testable: np.ndarray
    correlated: np.ndarray
    point_set: str | None
    point_shift: np.ndarray
    point: np.ndarray
    external: str
    _result: Any = field(default=None, repr=False)
    _rhs: Any = field(default=None, repr=False)

    @property
    def n_testable(self) -> int:
        return int(self.testable.sum())

    @property
    def mdb_ratio(self) -> np.ndarray:
        """``∇_i / σ_i`` (``δ0/√r_i`` for uncorrelated observations)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.mdb / self.sigma

    def label(self, i: int) -> str:
        return f"{self.group[i]} {self.id[i]}.{self.component[i]}"

    @property
    def weakest(self) -> int | None:
        """Testable observation with the largest ∇/σ (None if none is testable)."""
        if not self.testable.any():
            return None
        return int(np.argmax(np.where(self.testable, self.mdb_ratio, -np.inf)))

    @property
    def worst_external(self) -> int | None:
        """Testable observation with the largest δ̄0."""
        if not self.testable.any():
            return None
        return int(np.argmax(np.where(self.testable, self.delta_bar, -np.inf)))

    def shift(self, i: int) -> np.ndarray:
        """``∇x_i``: the change of every unknown (order of
        :attr:`LeastSquaresResult.labels`) caused by the MDB in observation
        i; NaN if it is not testable."""
        if not self.testable[i]:
            return np.full(self._result.n_unknowns, np.nan)
        G = self._rhs(np.array([i]))
        return normal_solve(self._result.cov, G)[:, 0] * self.mdb[i]

    def summary(self) -> str:
        """One sentence for a report."""
        head = (f"RELIABILITY: δ0 = {self.delta0:.2f} (α = {self.alpha:g} two-sided, power {self.power:.0%}, "
                f"σ {self.scale})")
        if not self.testable.any():
            return head + ": no observation is testable"
        i, j = self.weakest, self.worst_external
        untested = self.testable.size - self.n_testable
        tail = (f"; {untested} not testable (redundancy number < {self.min_redundancy:g}): a blunder there "
                f"does not show" if untested else "")
        ext = ""
        if j is not None and np.isfinite(self.point_shift[j]):
            ext = f", moving point {self.point[j]} by {self.point_shift[j]:.3g} (its coordinates' unit)"
        return (f"{head}: largest MDB/σ = {self.mdb_ratio[i]:.2f} at {self.label(i)} (r = "
                f"{self.redundancy_number[i]:.3f}); largest δ̄0 = {self.delta_bar[j]:.2f} at {self.label(j)}"
                f"{ext}{tail}")

    def table(self, limit: int | None = 20) -> str:
        """Fixed-width table, weakest (largest ∇/σ) first, untestable last:
        group, id, component, σ, r, MDB, MDB/σ, δ̄0, largest point shift."""
        key = np.where(self.testable, -np.nan_to_num(self.mdb_ratio, posinf=1e300), np.inf)
        idx = np.argsort(key, kind="stable")
        if limit is not None:
            idx = idx[:limit]
        head = (f"{'group':>20} {'id':>16} {'comp':>9} {'σ':>11} {'r':>6} {'MDB':>11} {'MDB/σ':>7} "
                f"{'δ̄0':>7} {'shift':>11} {'at':>10}")
        lines = [head, "-" * len(head)]
        for i in idx:
            if self.testable[i]:
                cells = f"{self.mdb[i]:11.4g} {self.mdb_ratio[i]:7.2f} {self.delta_bar[i]:7.2f}"
            else:
                cells = f"{'inf':>11} {'n/t':>7} {'n/t':>7}"
            shift = f"{self.point_shift[i]:11.4g}" if np.isfinite(self.point_shift[i]) else f"{'-':>11}"
            lines.append(f"{str(self.group[i])[:20]:>20} {str(self.id[i])[:16]:>16} {str(self.component[i])[:9]:>9} "
                         f"{self.sigma[i]:11.4g} {self.redundancy_number[i]:6.3f} {cells} {shift} "
                         f"{str(self.point[i])[:10]:>10}")
        lines.append(f"δ0 = {self.delta0:.3f}; MDB, σ and shift in the observations' and points' units; "
                     "n/t not testable")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """Summary for JSON outputs."""
        i, j = self.weakest, self.worst_external
        return {"scale": self.scale, "alpha": self.alpha, "power": self.power, "delta0": self.delta0,
                "testable": self.n_testable, "not_testable": int(self.testable.size - self.n_testable),
                "max_mdb_ratio": None if i is None else float(self.mdb_ratio[i]),
                "max_mdb_ratio_at": None if i is None else self.label(i),
                "max_delta_bar": None if j is None else float(self.delta_bar[j]),
                "max_delta_bar_at": None if j is None else self.label(j),
                "point_set": self.point_set, "external": self.external}


def reliability(result: "LeastSquaresResult", *, alpha: float = 0.001, power: float = 0.80,
                scale: str = "a priori", min_redundancy: float = MIN_REDUNDANCY,
                external: bool | None = None, point_set: str | None = None) -> Reliability:
    """Minimal detectable biases and their effect on the unknowns.

    Parameters
    ----------
    result : LeastSquaresResult
        Any solver: dense, Schur-eliminated points, inner-constraint datum.
    alpha : float
        Two-sided level of the test per observation (default 0.001, the one
        of :func:`~sapgo.lsq.outlier_test`).
    power : float
        Probability ``1 − β`` of detecting a bias of the MDB's size (default
        0.80).
    scale : {"a priori", "a posteriori"}
        σ of the observations as stated, or scaled by m0/σ0.
    min_redundancy : float
        Observations with a smaller redundancy number are not testable.
    external : bool, optional
        Compute the external reliability (point shifts). Default: when
        observations × unknowns ≤ :data:`EXTERNAL_LIMIT`.
    point_set : str, optional
        Set whose blocks the shift is reported for (default: the eliminated
        set, else ``"points"``, else ``"ground"``).

    Returns
    -------
    Reliability
    """
    if scale not in ("a priori", "a posteriori"):
        raise ValueError(f"scale must be 'a priori' or 'a posteriori', got {scale!r}")
    d0 = noncentrality(alpha, power)
    ot = outlier_test(result, alpha=alpha, scale="a priori", min_redundancy=min_redundancy)
    problem = result.problem
    # With zero redundancy the a posteriori σ are the a priori ones (the
    # engine's convention: variance_factor is 1 there).
    factor = float(np.sqrt(result.variance_factor)) if scale == "a posteriori" else 1.0

    sig_all, q_all, p_all, pv_all, corr_all = [], [], [], [], []
    for g in problem.groups:
        n, m = g.observed.shape
        Winv = g.whitener
        cov = g.covariance
        corr = np.any(cov * (1.0 - np.eye(m)) != 0.0, axis=(1, 2))
        var = np.diagonal(cov, axis1=1, axis2=2)
        pjj = np.sum(Winv ** 2, axis=1)                       # diag(L⁻ᵀ L⁻¹) = diag(Σ⁻¹)
        v = np.asarray(result.residuals[g.name], dtype=float).reshape(n, m)
        Pv = np.einsum("nai,na->ni", Winv, np.einsum("nij,nj->ni", Winv, v))
        # Uncorrelated members: q = r/σ² from the outlier test's redundancy
        # numbers; correlated ones need their hat block.
        q = np.zeros((n, m))
        if corr.any():
            H = member_hat(result, g)
            R = np.eye(m) - H
            R = 0.5 * (R + np.swapaxes(R, 1, 2))
            q = np.einsum("naj,nab,nbj->nj", Winv, R, Winv)
        sig_all.append(np.sqrt(var).ravel())
        q_all.append(q.ravel())
        p_all.append(pjj.ravel())
        pv_all.append(Pv.ravel())
        corr_all.append(np.repeat(corr, m))
    sigma = np.concatenate(sig_all) if sig_all else np.zeros(0)
    qv = np.concatenate(q_all) if q_all else np.zeros(0)
    pjj = np.concatenate(p_all) if p_all else np.zeros(0)
    Pv = np.concatenate(pv_all) if pv_all else np.zeros(0)
    correlated = np.concatenate(corr_all) if corr_all else np.zeros(0, bool)
    rn = ot.redundancy_number
    qv = np.where(correlated, qv, rn / sigma ** 2)
    # q σ² is the redundancy number for an uncorrelated observation; the
    # same threshold keeps a correlated one with q ≈ 0 out of the test.
    testable = ot.testable & (qv * sigma ** 2 >= min_redundancy)
    with np.errstate(divide="ignore", invalid="ignore"):
        mdb = np.where(testable, d0 / np.sqrt(qv), np.inf) * factor
        dbar = np.where(testable, d0 * np.sqrt(np.maximum(pjj - qv, 0.0) / qv), np.inf)
        stat = np.where(testable, Pv / np.sqrt(qv), np.nan) / factor

    n_obs, p = sigma.size, result.n_unknowns
    pset = point_set if point_set is not None else _default_point_set(problem)
    if point_set is not None and point_set not in problem.parameter_sets:
        raise ValueError(f"no parameter set '{point_set}'")
    rhs = _rhs_builder(result)
    shift = np.full(n_obs, np.nan)
    at = np.full(n_obs, "", dtype=object)
    if external is None:
        external = n_obs * p <= EXTERNAL_LIMIT
    if pset is None:
        how = "not computed: no point set (give point_set)"
    elif not external:
        how = (f"not computed ({n_obs} observations × {p} unknowns > {EXTERNAL_LIMIT:.0e}; "
               "ask with external=True)")
    else:
        shift, at = _point_shifts(result, rhs, mdb, testable, pset)
        how = f"largest shift of a '{pset}' block by the MDB (∇x = N⁻¹ Bᵀ P e ∇)"

    return Reliability(
        scale=scale, alpha=float(alpha), power=float(power), delta0=d0, min_redundancy=float(min_redundancy),
        sigma0_apriori=result.sigma0_apriori, sigma0=result.sigma0, group=ot.group, id=ot.id,
        component=ot.component, member=ot.member, sigma=sigma * factor, redundancy_number=rn, mdb=mdb,
        delta_bar=dbar, statistic=stat, testable=testable, correlated=correlated, point_set=pset,
        point_shift=shift, point=at, external=how, _result=result, _rhs=rhs)


def _rhs_builder(result: "LeastSquaresResult"):
    """A function giving ``Bᵀ P e_i`` (columns, shape (p, len(obs))) for
    scalar observations ``obs`` (global indices in stacking order)."""
    problem = result.problem
    index = problem.unknown_index()
    p = result.n_unknowns
    parts = []
    start = 0
    for g in problem.groups:
        n, m = g.observed.shape
        parts.append((g, start, n, m))
        start += n * m
    cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def of_group(g):
        if g.name not in cache:
            uses = _group_jacobian(problem, g, result.values, index)
            n, m = g.observed.shape
            cols = np.concatenate([c for _, _, c, _ in uses], axis=1) if uses else np.zeros((n, 0), np.intp)
            J = np.concatenate([j for _, _, _, j in uses], axis=2) if uses else np.zeros((n, m, 0))
            # Row j of M_i: Bᵀ P e_j over the member's columns, J_iᵀ L⁻¹ e_j.
            M = np.einsum("nak,naj->njk", J, g.whitener)
            cache[g.name] = (cols, M)
        return cache[g.name]

    def build(obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.intp)
        G = np.zeros((p, obs.size))
        for g, s, n, m in parts:
            sel = np.flatnonzero((obs >= s) & (obs < s + n * m))
            if not sel.size:
                continue
            loc = obs[sel] - s
            mem, comp = loc // m, loc % m
            cols, M = of_group(g)
            c = cols[mem]                                    # (k, K)
            vals = M[mem, comp]                              # (k, K)
            ok = c >= 0
            colidx = np.broadcast_to(sel[:, None], c.shape)
            np.add.at(G, (c[ok], colidx[ok]), vals[ok])
        return G

    return build


def _point_shifts(result, rhs, mdb: np.ndarray, testable: np.ndarray, pset: str):
    problem = result.problem
    idx = problem.unknown_index()[pset]                      # (nb, k)
    ids = problem.parameter_sets[pset].ids
    free = idx >= 0
    safe = np.maximum(idx, 0)
    n_obs, p = mdb.size, result.n_unknowns
    shift = np.full(n_obs, np.nan)
    at = np.full(n_obs, "", dtype=object)
    todo = np.flatnonzero(testable)
    if not todo.size or not free.any():
        return shift, at
    chunk = int(max(1, min(todo.size, 8_000_000 // max(p, 1))))
    best = np.zeros(todo.size, dtype=np.intp)
    for s in range(0, todo.size, chunk):
        obs = todo[s:s + chunk]
        X = normal_solve(result.cov, rhs(obs)) * mdb[obs]    # (p, c)
        Xp = X[safe] * free[:, :, None]                      # (nb, k, c)
        norm = np.sqrt(np.sum(Xp ** 2, axis=1))              # (nb, c)
        b = np.argmax(norm, axis=0)
        shift[obs] = norm[b, np.arange(obs.size)]
        best[s:s + chunk] = b
    # A shift of exactly zero (an observation between fixed points) has no point.
    at[todo] = np.where(shift[todo] > 0, np.asarray(ids, dtype=object)[best], "")
    return shift, at
