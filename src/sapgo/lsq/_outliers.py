"""Outlier tests on observations: redundancy numbers, standardized residuals,
Baarda's data snooping and Pope's τ test — for every observation group.

Notation (whitened form, as the engine holds it). Member ``i`` of a group has
the residual ``v_i = f_i(x) − l_i`` (m components, computed minus observed),
the covariance ``Σ_i = L_i L_iᵀ`` and the whitened Jacobian ``J_i = L_i⁻¹ B_i``
over its free unknowns. With ``N⁻¹ = (Bᵀ Σ⁻¹ B)⁻¹`` (the a priori covariance of
the unknowns, :attr:`LeastSquaresResult.cov`) the member's block of the hat
matrix is ``H_i = J_i N⁻¹ J_iᵀ`` (m × m) and

* covariance of the residuals (a priori): ``C_vv,i = Σ_i − B_i N⁻¹ B_iᵀ =
  L_i (I − H_i) L_iᵀ``;
* redundancy numbers: ``r = diag((C_vv Σ⁻¹)_i) = diag(L_i (I − H_i) L_i⁻¹)``,
  which is ``1 − (H_i)_jj`` for uncorrelated components; ``Σ r = n − rank``
  (the redundancy, inner constraints included: ``J N⁻¹ Jᵀ`` is the projector
  onto the column space of J for any generalised inverse);
* standardized residual (Baarda's w, σ0 a priori): ``w = v / σ_v`` with
  ``σ_v = √(C_vv)_jj`` — the covariances already carry σ0 (``W = σ0² Σ⁻¹``);
* Pope's τ (σ0 estimated): ``τ = v / ((m0/σ0) σ_v) = w σ0/m0``. Under H0,
  ``τ = t √r / √(r − 1 + t²)`` with t Student's t of r − 1 degrees of
  freedom (r the redundancy), so ``τ² / r ~ Beta(1/2, (r − 1)/2)`` and
  ``|τ| ≤ √r``.

Per member of a group of m ≥ 2 components (image coordinates) there is also
the m-dimensional test ``T = v_iᵀ C_vv,i⁻¹ v_i = e_iᵀ (I − H_i)⁻¹ e_i``
(``e_i = L_i⁻¹ v_i``): the likelihood-ratio test of a bias in all components of
that one member, χ²(m) under H0 with σ0 a priori; with m0 the statistic is
``T σ0²/m0²`` and ``T σ0²/m0² / r ~ Beta(m/2, (r − m)/2)``. Where ``I − H_i``
is singular (a component not controlled) the test is made in the controlled
directions only, with that many degrees of freedom.

Significance: ``alpha`` is the two-sided level **per observation** (the
probability that one good observation is flagged); default 0.001, i.e. a test
value of 3.29 for |w|. This is the convention of data snooping (Baarda) and of
GNU Gama; the member test uses the same α. No adjustment for the number of
observations is made unless asked for with ``family_alpha`` (Šidák/Bonferroni
style: ``α = family_alpha / n_testable``, the level at which some good
observation of the whole adjustment is flagged). A ``test_value`` (e.g. the
one a report states) overrides α; the α it implies is used for the member test.

Cost: ``H_i`` needs only the joint covariance of the member's own blocks. For
the dense solver that is gathered from ``N⁻¹``; for the Schur solver (points
eliminated) it is written through the point's coupling: with
``x_e = −G_e x_R[c_e] + ξ_e`` (``Cov ξ_e = N_ee⁻¹``) the member's prediction is
``A_i x_R[c_e] + J_E ξ_e`` with ``A_i = J_R (scattered into c_e) − J_E G_e``,
so ``H_i = A_i Q[c_e, c_e] A_iᵀ + J_E N_ee⁻¹ J_Eᵀ`` — the point's clique of the
reduced inverse, never the full covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from ._datum_schur import TransformedCovariance
from ._linear import DenseCovariance, SchurCovariance, _DenseQ


def _stats():
    # scipy.stats takes about a second to import: only when a test value is needed.
    from scipy import stats
    return stats

if TYPE_CHECKING:  # pragma: no cover
    from ._problem import ObservationGroup, Problem
    from ._solver import LeastSquaresResult

OutlierScale = Literal["a priori", "a posteriori"]

#: Redundancy numbers below this are "not testable" (uncontrolled observations:
#: a blunder ∇ shows in the residual as −r ∇ and in w as √r ∇/σ).
MIN_REDUNDANCY = 1e-3


# -- critical values ---------------------------------------------------------

def normal_test_value(alpha: float) -> float:
    """Two-sided critical value of |w| (standard normal): 3.29 for α = 0.001."""
    return float(_stats().norm.isf(alpha / 2))


def tau_test_value(alpha: float, redundancy: int) -> float:
    """Two-sided critical value of |τ| with r = ``redundancy``: from Student's t
    with r − 1 degrees of freedom, ``τ = t √r / √(r − 1 + t²)``; NaN for r < 2."""
    r = int(redundancy)
    if r < 2:
        return float("nan")
    t = float(_stats().t.isf(alpha / 2, r - 1))
    return float(t * np.sqrt(r) / np.sqrt(r - 1 + t * t))


def _alpha_of_normal(c: float) -> float:
    return float(2 * _stats().norm.sf(c))


def _alpha_of_tau(c: float, r: int) -> float:
    if r < 2 or not c < np.sqrt(r):
        return float("nan") if r < 2 else 0.0
    t = c * np.sqrt(r - 1) / np.sqrt(r - c * c)
    return float(2 * _stats().t.sf(t, r - 1))


def _member_critical(alpha: float, dof: np.ndarray, scale: str, r: int) -> np.ndarray:
    """Critical value of the member statistic T (a priori) or T σ0²/m0²."""
    out = np.full(dof.shape, np.nan)
    for d in np.unique(dof[dof > 0]):
        if scale == "a priori":
            out[dof == d] = _stats().chi2.isf(alpha, d)
        elif r > d:
            out[dof == d] = r * _stats().beta.isf(alpha, d / 2, (r - d) / 2)
    return out


# -- the result ----------------------------------------------------------------

@dataclass
class OutlierTest:
    """Outlier test of every scalar observation (and every 2-D/3-D member).

    Per scalar observation (arrays of length ``n_observations``, in the order
    of the groups and of their members' components — the engine's stacking):

    Attributes
    ----------
    scale : {"a priori", "a posteriori"}
        ``"a priori"``: Baarda's w with the assumed σ0; ``"a posteriori"``:
        Pope's τ with the computed m0.
    alpha : float
        Two-sided level per observation (the one implied, if ``test_value``
        was given).
    test_value : float
        Critical value of |w| or |τ| (NaN when it does not exist: τ with r < 2).
    redundancy : int
        Of the adjustment; ``redundancy_number.sum()`` equals it.
    sigma0_apriori, sigma0 : float
    group : ndarray of str
    id : list of str
        The member's label (point/photo etc.).
    component : ndarray of str
    member : ndarray of int
        Index of the member within its group.
    residual : ndarray
        ``v = f(x) − l``, units of the observation.
    sigma_residual : ndarray
        σ of the residual under ``scale`` (``√(C_vv)_jj``, times m0/σ0 a
        posteriori).
    redundancy_number : ndarray
        ``r_i`` in [0, 1].
    statistic : ndarray
        w (a priori) or τ (a posteriori); NaN where not testable.
    testable : ndarray of bool
        ``r_i ≥ min_redundancy``.
    flagged : ndarray of bool
        ``|statistic| > test_value``.
    members : dict
        The member tests of every group with m ≥ 2 components, by group name:
        a dict with ``"id"``, ``"statistic"`` (T or T σ0²/m0²), ``"dof"``,
        ``"test_value"``, ``"flagged"`` (arrays over the members).
    min_redundancy : float
        Redundancy numbers below it are not testable.
    """

    scale: str
    alpha: float
    test_value: float
    redundancy: int
    sigma0_apriori: float
    sigma0: float
    group: np.ndarray
    id: list[str]
    component: np.ndarray
    member: np.ndarray
    residual: np.ndarray
    sigma_residual: np.ndarray
    redundancy_number: np.ndarray
    statistic: np.ndarray
    testable: np.ndarray
    flagged: np.ndarray
    members: dict = field(default_factory=dict)
    min_redundancy: float = MIN_REDUNDANCY

    @property
    def name(self) -> str:
        return "w" if self.scale == "a priori" else "τ"

    @property
    def count(self) -> int:
        """Number of flagged observations."""
        return int(self.flagged.sum())

    @property
    def n_testable(self) -> int:
        return int(self.testable.sum())

    @property
    def expected_false(self) -> float:
        """Expected number flagged among good observations, ``α · n_testable``."""
        return self.alpha * self.n_testable

    @property
    def argmax(self) -> int | None:
        """Index of the largest |statistic| (None if nothing is testable)."""
        s = np.where(self.testable, np.abs(self.statistic), -np.inf)
        return int(np.argmax(s)) if self.testable.any() else None

    @property
    def max_abs(self) -> float:
        i = self.argmax
        return float("nan") if i is None else float(abs(self.statistic[i]))

    def label(self, i: int) -> str:
        return f"{self.group[i]} {self.id[i]}.{self.component[i]}"

    def summary(self) -> str:
        """One sentence for the top of a report."""
        how = ("data snooping (Baarda w, σ0 a priori)" if self.scale == "a priori"
               else "τ test (Pope, σ0 estimated)")
        untested = self.testable.size - self.n_testable
        tail = f"; {untested} not testable (redundancy number < {self.min_redundancy:g})" if untested else ""
        if not np.isfinite(self.test_value):
            return f"OUTLIERS: {how}: no test value (redundancy {self.redundancy}){tail}"
        i = self.argmax
        worst = "" if i is None else f"; max |{self.name}| = {self.max_abs:.2f} at {self.label(i)}"
        n_mem = sum(int(np.sum(m["flagged"])) for m in self.members.values())
        mem = f"; {n_mem} member(s) flagged by the joint test" if self.members else ""
        found = (f"{self.count} of {self.n_testable} observations flagged" if self.count
                 else f"none of {self.n_testable} observations flagged")
        return (f"OUTLIERS: {how}, test value {self.test_value:.3f} (α = {self.alpha:.3g} two-sided per "
                f"observation; {self.expected_false:.1f} expected by chance): {found}{worst}{mem}{tail}")

    def order(self, only_flagged: bool = False) -> np.ndarray:
        """Observation indices by decreasing |statistic|, untestable last."""
        key = np.where(self.testable, -np.abs(np.nan_to_num(self.statistic)), np.inf)
        idx = np.argsort(key, kind="stable")
        return idx[self.flagged[idx]] if only_flagged else idx

    def table(self, limit: int | None = 20, only_flagged: bool = False) -> str:
        """Fixed-width table, worst first: group, id, component, v, σ_v, r, w/τ."""
        idx = self.order(only_flagged)
        if limit is not None:
            idx = idx[:limit]
        head = (f"{'group':>20} {'id':>16} {'comp':>5} {'v':>13} {'σv':>11} {'r':>6} "
                f"{'|' + self.name + '|':>8}  ")
        lines = [head, "-" * len(head)]
        for i in idx:
            stat = f"{abs(self.statistic[i]):8.2f}" if self.testable[i] else "     n/t"
            mark = " *" if self.flagged[i] else ("  (not testable)" if not self.testable[i] else "")
            lines.append(f"{str(self.group[i])[:20]:>20} {str(self.id[i])[:16]:>16} {str(self.component[i])[:5]:>5} "
                         f"{self.residual[i]:13.6g} {self.sigma_residual[i]:11.4g} {self.redundancy_number[i]:6.3f} "
                         f"{stat}{mark}")
        lines.append(f"test value {self.test_value:.3f}; * flagged; n/t not testable")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """Summary for JSON outputs."""
        i = self.argmax
        return {"scale": self.scale, "statistic": self.name, "alpha": self.alpha, "test_value": self.test_value,
                "flagged": self.count, "testable": self.n_testable, "expected_by_chance": self.expected_false,
                "max_abs": self.max_abs, "max_at": None if i is None else self.label(i),
                "members_flagged": {g: int(np.sum(m["flagged"])) for g, m in self.members.items()}}


# -- the hat matrix per member ---------------------------------------------------

def _group_jacobian(problem: "Problem", g: "ObservationGroup", values: dict, index: dict):
    """Whitened Jacobian per use: list of (set name, block idx (n,), cols (n, k), Jw (n, m, k))."""
    n, m = g.observed.shape
    gathered = [values[s][idx] for s, idx in g.uses]
    _, jacs = g.model(*gathered)
    out = []
    for (s, idx), Jb in zip(g.uses, jacs):
        Jw = np.matmul(g.whitener, np.asarray(Jb, dtype=float).reshape(n, m, -1))
        cols = index[s][idx]
        out.append((s, idx, cols, Jw * (cols >= 0)[:, None, :]))
    return out


def _hat_dense(cov: DenseCovariance, uses, n: int, m: int, chunk: int = 20000) -> np.ndarray:
    cols = np.concatenate([c for _, _, c, _ in uses], axis=1) if uses else np.zeros((n, 0), np.intp)
    J = np.concatenate([j for _, _, _, j in uses], axis=2) if uses else np.zeros((n, m, 0))
    H = np.zeros((n, m, m))
    for s in range(0, n, chunk):
        sl = slice(s, s + chunk)
        Q = cov.blocks(cols[sl])
        H[sl] = J[sl] @ Q @ np.swapaxes(J[sl], 1, 2)
    return H


def _hat_generic(cov, uses, n: int, m: int) -> np.ndarray:
    """Any provider with ``sub(cols)``: one member at a time (slow; fallback)."""
    cols = np.concatenate([c for _, _, c, _ in uses], axis=1) if uses else np.zeros((n, 0), np.intp)
    J = np.concatenate([j for _, _, _, j in uses], axis=2) if uses else np.zeros((n, m, 0))
    H = np.zeros((n, m, m))
    for i in range(n):
        free = cols[i] >= 0
        if free.any():
            Ji = J[i][:, free]
            H[i] = Ji @ cov.sub(cols[i][free]) @ Ji.T
    return H


def _q_take(Q, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    return Q.take(*np.broadcast_arrays(rows, cols))


def _hat_schur(cov: SchurCovariance, uses, eliminated: str, n: int, m: int,
               budget: int = 4_000_000) -> np.ndarray:
    H = np.zeros((n, m, m))
    # Blocks of the eliminated set that stay reduced (touched twice by one
    # member, as by a scale bar) count with the reduced unknowns.
    split = []
    for s_, idx, c, J in uses:
        if s_ != eliminated:
            split.append((s_, idx, c, J))
            continue
        elim = (c >= 0) & (cov.epos[np.maximum(c, 0), 0] >= 0)
        red = (c >= 0) & ~elim
        if red.any():
            split.append((None, idx, np.where(red, c, -1), J * red[:, None, :]))
        if elim.any() or not red.any():
            split.append((s_, idx, np.where(elim, c, -1), J * elim[:, None, :]))
    uses = split
    e_use = [u for u in uses if u[0] == eliminated]
    r_use = [u for u in uses if u[0] != eliminated]
    if r_use:
        cR = np.concatenate([c for _, _, c, _ in r_use], axis=1)
        JR = np.concatenate([j for _, _, _, j in r_use], axis=2)
        rc = np.where(cR >= 0, cov.rpos[np.maximum(cR, 0)], -1)
        JR = JR * (rc >= 0)[:, None, :]
    else:
        rc, JR = np.zeros((n, 0), np.intp), np.zeros((n, m, 0))
    if not e_use:
        safe = np.maximum(rc, 0)
        try:
            step = max(1, budget // max(1, rc.shape[1] ** 2))
            for s in range(0, n, step):
                sl = slice(s, s + step)
                Q = _q_take(cov.Q, safe[sl][:, :, None], safe[sl][:, None, :])
                H[sl] = JR[sl] @ Q @ np.swapaxes(JR[sl], 1, 2)
            return H
        except ValueError:  # outside the band of the reduced inverse
            return _hat_generic(cov, uses, n, m)
    (_, eidx, cE, JE), = e_use  # at most one block of the eliminated set per member (SchurSystem)
    JE = JE * (cE >= 0)[:, None, :]
    if isinstance(cov.Q, _DenseQ) and max((c.shape[1] for _, c, _ in cov.coupling), default=0) > PER_POINT_WIDTH:
        # Points coupled to many reduced unknowns: per point, not per member
        # (the per-member form below rounds better where it is affordable).
        return _hat_schur_dense(cov, eidx, cE, JE, rc, JR, n, m, budget)
    # The point part, N_ee⁻¹ (fixed components already zero in NEE_inv).
    H += JE @ cov.NEE_inv[eidx] @ np.swapaxes(JE, 1, 2)
    g_of = cov.group_of[eidx]
    lone = np.flatnonzero((g_of < 0) & np.any(cE >= 0, axis=1))
    if lone.size and rc.shape[1] and np.any(rc[lone] >= 0):
        # A point coupled to no reduced unknown must have all its members' reduced columns fixed.
        raise AssertionError("a member couples a point to reduced unknowns its coupling lacks")
    # Members whose point stays reduced (no coupling of its own): J_R Q_RR J_Rᵀ alone.
    alone = np.flatnonzero((g_of < 0) & ~np.any(cE >= 0, axis=1) & np.any(rc >= 0, axis=1)) if rc.shape[1] else []
    if len(alone):
        safe = np.maximum(rc[alone], 0)
        Q = _q_take(cov.Q, safe[:, :, None], safe[:, None, :])
        H[alone] += JR[alone] @ Q @ np.swapaxes(JR[alone], 1, 2)
    for g, (P, pcs_all, G_all) in enumerate(cov.coupling):
        sel = np.flatnonzero(g_of == g)
        if not sel.size:
            continue
        w = pcs_all.shape[1]
        step = max(1, budget // (w * w))
        for s in range(0, sel.size, step):
            ch = sel[s:s + step]
            pos = cov.pos_in[eidx[ch]]
            pcs = pcs_all[pos]                                  # (c, w)
            A = -JE[ch] @ G_all[pos]                            # (c, m, w)
            if rc.shape[1]:
                hit = rc[ch][:, :, None] == pcs[:, None, :]     # (c, KR, w)
                ok = hit.any(axis=2) | (rc[ch] < 0)
                if not ok.all():
                    raise AssertionError("a member's reduced column is missing from its point's coupling")
                A += np.einsum("cmr,crw->cmw", JR[ch], hit.astype(float))
            if hasattr(cov.Q, "quadratic"):
                H[ch] += cov.Q.quadratic(pcs, A)
            else:
                H[ch] += A @ _q_take(cov.Q, pcs[:, :, None], pcs[:, None, :]) @ np.swapaxes(A, 1, 2)
    return H


#: Reduced columns per point beyond which the hat matrix of a dense Q_RR is
#: formed per point (close-range blocks: a point in 70 images couples to 420).
PER_POINT_WIDTH = 64


def _hat_schur_dense(cov: SchurCovariance, eidx, cE, JE, rc, JR, n: int, m: int, budget: int) -> np.ndarray:
    """The hat matrix from a dense Q_RR (small reduced systems, where a point
    may couple to hundreds of reduced unknowns, as in close range): per
    member ``J_E C_ee J_Eᵀ + J_R C_Re J_Eᵀ + J_E C_eR J_Rᵀ + J_R Q_RR J_Rᵀ``
    with the point's covariance C_ee and its cross covariance with every
    reduced unknown ``C_Re = −Q_RR[:, cols] G_eᵀ`` (Eq. 2.4's off-diagonal
    block), formed per point rather than per member."""
    Q = cov.Q.Q
    nR = Q.shape[0]
    C = cov._all_point_blocks()
    has_e = np.any(cE >= 0, axis=1)
    H = np.zeros((n, m, m))
    H[has_e] = JE[has_e] @ C[eidx[has_e]] @ np.swapaxes(JE[has_e], 1, 2)
    if not rc.shape[1]:
        return H
    safe = np.maximum(rc, 0)
    Qrr = Q[safe[:, :, None], safe[:, None, :]]
    H += JR @ Qrr @ np.swapaxes(JR, 1, 2)
    # Cross terms of members whose point is eliminated and coupled.
    g_of = cov.group_of[eidx]
    order = np.argsort(eidx, kind="stable")
    sorted_e = eidx[order]
    for g, (P, pcs_all, G_all) in enumerate(cov.coupling):
        w = pcs_all.shape[1]
        per = max(1, budget // max(1, nR * w))
        for s in range(0, P.size, per):
            pts = P[s:s + per]
            X = -np.einsum("rpw,pkw->prk", Q[:, pcs_all[s:s + per]], G_all[s:s + per])   # (c, nR, k)
            mem = order[np.searchsorted(sorted_e, pts[0], side="left"):np.searchsorted(sorted_e, pts[-1], side="right")]
            mem = mem[(g_of[mem] == g) & has_e[mem]]
            if not mem.size:
                continue
            loc = np.searchsorted(pts, eidx[mem])
            CRe = X[loc[:, None], safe[mem], :] * (rc[mem] >= 0)[:, :, None]               # (nm, KR, k)
            cross = JR[mem] @ CRe @ np.swapaxes(JE[mem], 1, 2)
            H[mem] += cross + np.swapaxes(cross, 1, 2)
    return H


def member_hat(result: "LeastSquaresResult", group: "ObservationGroup") -> np.ndarray:
    """``H_i = J_i N⁻¹ J_iᵀ`` (whitened, a priori) of every member, shape (n, m, m)."""
    problem = result.problem
    index = problem.unknown_index()
    n, m = group.observed.shape
    uses = _group_jacobian(problem, group, result.values, index)
    cov = result.cov
    if isinstance(cov, TransformedCovariance):
        # The hat matrix does not depend on the datum (J Γ = 0): that of the
        # minimal datum, whose held coordinates drop out.
        uses = [(s, idx, np.where(c >= 0, cov.inner_of[np.maximum(c, 0)], -1),
                 Jw * (cov.inner_of[np.maximum(c, 0)] >= 0)[:, None, :]) for s, idx, c, Jw in uses]
        cov = cov.inner
    if isinstance(cov, SchurCovariance) and problem.eliminated is not None:
        return _hat_schur(cov, uses, problem.eliminated, n, m)
    if isinstance(cov, DenseCovariance):
        return _hat_dense(cov, uses, n, m)
    return _hat_generic(cov, uses, n, m)


# -- the test ---------------------------------------------------------------------

def outlier_test(result: "LeastSquaresResult", *, alpha: float = 0.001, test_value: float | None = None,
                 scale: OutlierScale = "a priori", family_alpha: float | None = None,
                 min_redundancy: float = MIN_REDUNDANCY) -> OutlierTest:
    """Redundancy numbers, standardized residuals and the outlier test of every
    observation of an adjustment.

    Parameters
    ----------
    result : LeastSquaresResult
    alpha : float
        Two-sided significance level per observation (default 0.001: |w| >
        3.29). Ignored when ``test_value`` or ``family_alpha`` is given.
    test_value : float, optional
        Critical value of |w| (a priori) or |τ| (a posteriori), e.g. the one
        another program states.
    scale : {"a priori", "a posteriori"}
        Baarda's w with the assumed σ0, or Pope's τ with the computed m0
        (critical value from the τ distribution with the redundancy r).
    family_alpha : float, optional
        Level for the adjustment as a whole: ``α = family_alpha / n_testable``.
    min_redundancy : float
        Observations with a smaller redundancy number are not testable
        (statistic NaN, never flagged).

    Returns
    -------
    OutlierTest
    """
    if scale not in ("a priori", "a posteriori"):
        raise ValueError(f"scale must be 'a priori' or 'a posteriori', got {scale!r}")
    if not (0.0 < alpha < 1.0):
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    problem = result.problem
    r_tot = int(result.redundancy)
    factor = 1.0
    if scale == "a posteriori":
        factor = float(np.sqrt(result.variance_factor)) if r_tot > 0 else float("nan")

    groups, ids, comps, members, v_all, sv_all, rn_all = [], [], [], [], [], [], []
    joint = []  # (group name, ids, e (n,m), R (n,m,m))
    for g in problem.groups:
        n, m = g.observed.shape
        v = np.asarray(result.residuals[g.name], dtype=float).reshape(n, m)
        Winv = g.whitener                              # L⁻¹
        L = np.linalg.inv(Winv)                        # L (lower triangular)
        H = member_hat(result, g)
        R = np.eye(m) - H
        R = 0.5 * (R + np.swapaxes(R, 1, 2))
        Cvv = L @ R @ np.swapaxes(L, 1, 2)
        rn = np.einsum("nij,nji->ni", L @ R, Winv)     # diag(L R L⁻¹)
        var = np.diagonal(Cvv, axis1=1, axis2=2)
        groups.append(np.repeat(np.array([g.name], dtype=object), n * m))
        ids.extend(np.repeat(np.array(g.ids, dtype=object), m).tolist())
        comps.append(np.tile(np.array(g.components, dtype=object), n))
        members.append(np.repeat(np.arange(n), m))
        v_all.append(v.ravel())
        sv_all.append(np.sqrt(np.maximum(var, 0.0)).ravel())
        rn_all.append(rn.ravel())
        if m >= 2:
            joint.append((g.name, list(g.ids), np.einsum("nij,nj->ni", Winv, v), R))

    v = np.concatenate(v_all) if v_all else np.zeros(0)
    sv0 = np.concatenate(sv_all) if sv_all else np.zeros(0)
    rn = np.concatenate(rn_all) if rn_all else np.zeros(0)
    testable = rn >= min_redundancy
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(testable, v / sv0, np.nan)
    stat = w / factor
    n_test = int(testable.sum())

    if test_value is not None:
        crit = float(test_value)
        a = _alpha_of_normal(crit) if scale == "a priori" else _alpha_of_tau(crit, r_tot)
    else:
        a = family_alpha / max(n_test, 1) if family_alpha is not None else float(alpha)
        crit = normal_test_value(a) if scale == "a priori" else tau_test_value(a, r_tot)
    flagged = testable & (np.abs(np.nan_to_num(stat)) > crit) if np.isfinite(crit) else np.zeros(v.size, bool)

    mem = {}
    for name, gid, e, R in joint:
        lam, U = np.linalg.eigh(R)
        ctrl = lam >= min_redundancy
        proj = np.einsum("nij,ni->nj", U, e)              # Uᵀ e
        with np.errstate(divide="ignore", invalid="ignore"):
            T = np.sum(np.where(ctrl, proj ** 2 / lam, 0.0), axis=1)
        dof = ctrl.sum(axis=1)
        T = np.where(dof > 0, T / factor ** 2, np.nan)
        tv = _member_critical(a, dof, scale, r_tot) if np.isfinite(a) else np.full(dof.shape, np.nan)
        mem[name] = {"id": gid, "statistic": T, "dof": dof, "test_value": tv,
                     "flagged": np.nan_to_num(T) > np.where(np.isfinite(tv), tv, np.inf)}

    return OutlierTest(
        scale=scale, alpha=a, test_value=crit, redundancy=r_tot, sigma0_apriori=result.sigma0_apriori,
        sigma0=result.sigma0, group=np.concatenate(groups) if groups else np.zeros(0, object), id=ids,
        component=np.concatenate(comps) if comps else np.zeros(0, object),
        member=np.concatenate(members) if members else np.zeros(0, np.intp),
        residual=v, sigma_residual=sv0 * factor, redundancy_number=rn, statistic=stat, testable=testable,
        flagged=flagged, members=mem, min_redundancy=float(min_redundancy))
