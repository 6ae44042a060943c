"""Inner constraints with eliminated points: the S-transformation from a
minimal datum.

The dense solver imposes the inner constraints ``Gᵀ Δ = c`` (:mod:`._datum`)
on the whole Jacobian, which a large block cannot afford. With the points
eliminated, the constrained solution is found in two steps that keep Brown's
reduction intact:

1. *A minimal datum.* Hold d coordinates F of the datum points (as many as
   constraints, chosen by column-pivoted QR of the points' datum directions,
   so that they fix the similarity well) and solve the regular reduced
   system: Δ_f, with Δ_f = 0 on F, and its covariance Q_f (zero on F).
2. *The S-transformation.* Every least-squares solution is ``Δ_f + Γ t``
   with Γ (p × d) the null space of N. With Γ normalised to ``Γ_F = I``, its
   other rows are ``Γ_U = −N_UU⁻¹ N_UF``: d solves with the factor of step 1
   and the columns of N for F (from the observations touching those points).
   The constraints give ``t = (Gᵀ Γ)⁻¹ (c − Gᵀ Δ_f)``, so ``Δ = S Δ_f + Γ (Gᵀ
   Γ)⁻¹ c`` with ``S = I − H Gᵀ``, ``H = Γ (Gᵀ Γ)⁻¹``, and the covariance in
   the minimum-trace datum is ``S Q_f Sᵀ = Q_f − H Wᵀ − W Hᵀ + H M Hᵀ`` with
   ``W = Q_f G`` (d more solves) and ``M = Gᵀ W``: a rank-2d correction of
   every block the solver asks for (Baarda; Illner 1985).

That the constraints are exactly the datum defect is checked on the
conditional normal matrix of F (it vanishes for a defect) and by the
minimal-datum system being regular. In normal-equation precision this
catches datum parameters the observations determine clearly (a distance, an
azimuth, a position with a σ near the points'); one determined only very
weakly goes unnoticed here, where the dense solver's SVD would see it. Residuals, σ0 and the hat matrix do not
depend on the datum (``J Γ = 0``), so they come from the minimal datum.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import SapgoError
from ._linear import SchurSystem

if TYPE_CHECKING:  # pragma: no cover
    from ._problem import Problem


def minimal_datum(G: np.ndarray) -> np.ndarray:
    """The d unknowns (rows of G, the datum directions over the unknowns,
    shape (p, d)) to hold for a minimal datum: column-pivoted QR of Gᵀ picks
    the rows that span the directions best."""
    from scipy.linalg import qr
    rows = np.flatnonzero(np.any(G != 0, axis=1))
    d = G.shape[1]
    _, R, piv = qr(G[rows].T, mode="economic", pivoting=True)
    if rows.size < d or abs(R[d - 1, d - 1]) <= 1e-10 * abs(R[0, 0]):
        raise SapgoError("inner constraints: the datum points do not fix the datum (too few, or collinear)")
    return np.sort(rows[piv[:d]])


def normal_columns(problem: "Problem", set_name: str, blocks: np.ndarray, comps: np.ndarray) -> np.ndarray:
    """Columns of the whitened normal matrix ``N = Jᵀ J`` for the unknowns
    (``blocks[j]``, ``comps[j]``) of ``set_name``, shape (n_unknowns, d): from
    the members of every group that touch those blocks, evaluated afresh."""
    index = problem.unknown_index()
    out = np.zeros((problem.n_unknowns(), blocks.size))
    for g in problem.groups:
        m = g.observed.shape[1]
        jacs = None
        for pos, (s, idx) in enumerate(g.uses):
            if s != set_name:
                continue
            members = np.flatnonzero(np.isin(idx, blocks))
            if not members.size:
                continue
            if jacs is None:
                # A model may hold per-member data (a subset group, instrument
                # heights): it is evaluated on all its members, never on a selection.
                _, jacs = g.model(*[problem.parameter_sets[s2].values[i2] for s2, i2 in g.uses])
            W = g.whitener[members]
            Jw = [np.matmul(W, np.asarray(J, dtype=float)[members].reshape(members.size, m, -1)) for J in jacs]
            for j, (b, c) in enumerate(zip(blocks, comps)):
                sel = np.flatnonzero(idx[members] == b)
                if not sel.size:
                    continue
                jf = Jw[pos][sel, :, c]                                  # (ns, m)
                for (s2, i2), J2 in zip(g.uses, Jw):
                    cols = index[s2][i2[members[sel]]]
                    vals = np.einsum("nmk,nm->nk", J2[sel], jf)
                    ok = cols >= 0
                    np.add.at(out[:, j], cols[ok], vals[ok])
    return out


class TransformedCovariance:
    """``S Q_f Sᵀ``: the covariance of a minimal datum (``inner``, over the
    unknowns ``keep``) carried to the inner-constraint datum by a rank-2d
    correction (see the module text)."""

    def __init__(self, inner, keep: np.ndarray, H: np.ndarray, W: np.ndarray, M: np.ndarray) -> None:
        self.inner, self.keep, self.H, self.W, self.M = inner, keep, H, W, M
        self.inner_of = np.where(keep, np.cumsum(keep) - 1, -1)

    def _correction(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(−H Wᵀ − W Hᵀ + H M Hᵀ)[a, b]`` for index arrays of one shape
        family (broadcast)."""
        Ha, Hb, Wa, Wb = self.H[a], self.H[b], self.W[a], self.W[b]
        return (-np.einsum("...d,...d->...", Ha, Wb) - np.einsum("...d,...d->...", Wa, Hb)
                + np.einsum("...d,de,...e->...", Ha, self.M, Hb))

    def diag(self) -> np.ndarray:
        d = np.zeros(self.keep.size)
        d[self.keep] = self.inner.diag()
        H, W = self.H, self.W
        return d - 2.0 * np.sum(H * W, axis=1) + np.einsum("id,de,ie->i", H, self.M, H)

    def sub(self, cols: np.ndarray) -> np.ndarray:
        cols = np.asarray(cols, dtype=np.intp)
        ic = self.inner_of[cols]
        Q = np.zeros((cols.size, cols.size))
        ok = ic >= 0
        if ok.any():
            Q[np.ix_(ok, ok)] = self.inner.sub(ic[ok])
        return Q + self._correction(cols[:, None], cols[None, :])

    def full(self) -> np.ndarray:
        return self.sub(np.arange(self.keep.size))

    def blocks(self, cols: np.ndarray) -> np.ndarray:
        """Covariance of each row of ``cols`` (shape (n, k), −1 = fixed → 0)."""
        free = cols >= 0
        safe = np.where(free, cols, 0)
        Q = self.inner.blocks(np.where(free, self.inner_of[safe], -1))
        Q = Q + self._correction(safe[:, :, None], safe[:, None, :])
        return Q * (free[:, :, None] & free[:, None, :])


class ConstrainedSchurSystem:
    """:class:`~sapgo.lsq._linear.SchurSystem` under inner constraints on the
    eliminated set, by the S-transformation from a minimal datum."""

    def __init__(self, problem: "Problem", labels: list[str], rcond: float, strict: bool = True) -> None:
        datum, E = problem.datum, problem.eliminated
        assert datum is not None and E is not None
        if datum.set_name != E:
            raise NotImplementedError(f"inner constraints on '{datum.set_name}' with '{E}' eliminated: "
                                      "constrain the eliminated set, or eliminate none")
        G, c = datum.matrix(problem)
        p, d = G.shape
        held = _held_datum(problem, G)
        keep = np.ones(p, dtype=bool)
        keep[held] = False
        ps = problem.parameter_sets[E]
        index = problem.unknown_index()[E]
        blocks, comps = np.nonzero(np.isin(index, held))
        order = np.argsort(index[blocks, comps])          # in the order of `held`
        blocks, comps = blocks[order], comps[order]
        saved = ps.fixed.copy()
        ps.fixed[blocks, comps] = True
        try:
            self.inner = SchurSystem(problem, [lab for lab, k in zip(labels, keep) if k], rcond, strict)
        finally:
            ps.fixed[:] = saved
        inner = self.inner
        self.r, self.cost, self.finite, self.deficient = inner.r, inner.cost, inner.finite, inner.deficient
        if not self.finite:
            return
        self.keep, self.held, self.G, self.c = keep, held, G, c
        self.condition, self.eig_max, self.eig_min = inner.condition, inner.eig_max, inner.eig_min
        # The null space Γ of N with Γ_F = I.
        NF = normal_columns(problem, E, blocks, comps)
        Gam = np.zeros((p, d))
        Gam[held, np.arange(d)] = 1.0
        Gam[keep] = -self._solve(NF[keep])
        # Holding F must remove nothing the observations determine: the
        # conditional normal matrix of F, N_FF − N_FU N_UU⁻¹ N_UF = N_FF + N_FU Γ_U,
        # vanishes for a datum defect. Equilibrated, its rounding is ~cond·ε
        # (1e-4 seen), so only a datum parameter determined to better than
        # a tenth of one held coordinate's own weight is caught here.
        cond = NF[held] + NF[keep].T @ Gam[keep]
        w = np.sqrt(np.diag(NF[held]))
        determined = np.abs(np.diag(cond)) / w ** 2
        if strict and np.any(determined > 1e-2):
            raise SapgoError(
                f"the inner constraints ({', '.join(datum.names())}) are not the datum defect of the "
                f"network: {int(np.sum(determined > 1e-2))} of the {d} datum directions are determined by "
                "the observations; drop the datum parameters the observations determine (the scale when "
                "distances are observed, the rotation when azimuths are, the translation when positions are)")
        A = G.T @ Gam
        self.Gam, self.H = Gam, Gam @ np.linalg.inv(A)

    @property
    def cheap_covariance(self) -> bool:
        return self.inner.cheap_covariance

    def _solve(self, V: np.ndarray) -> np.ndarray:
        """``N_UU⁻¹ V`` over the kept unknowns, V of shape (p − d,) or (p − d, k)."""
        V2 = V.reshape(V.shape[0], -1)
        out = np.column_stack([self.inner.solve(V2[:, j]) for j in range(V2.shape[1])])
        return out.reshape(V.shape)

    def _expand(self, v_inner: np.ndarray) -> np.ndarray:
        out = np.zeros((self.keep.size,) + v_inner.shape[1:])
        out[self.keep] = v_inner
        return out

    def step(self, lam: float = 0.0) -> np.ndarray:
        """Correction with ``Gᵀ Δ = c`` exactly."""
        df = self._expand(self.inner.step(lam))
        return df + self.H @ (self.c - self.G.T @ df)

    def predicted_reduction(self, dx: np.ndarray) -> float:
        # Datum directions cost nothing (J Γ = 0): remove them where dx is held.
        df = dx - self.Gam @ dx[self.held]
        return self.inner.predicted_reduction(df[self.keep])

    def variance_lower_bound(self) -> np.ndarray:
        # Only an estimate for judging far-off ratios (every stopping decision
        # uses the exact σ): the minimal datum's bound; the held coordinates,
        # which it lacks, are left out of the estimate (infinite σ).
        lb = self._expand(self.inner.variance_lower_bound())
        lb[self.held] = np.inf
        return lb

    def covariance(self) -> TransformedCovariance:
        if getattr(self, "_cov", None) is None:
            W = self._expand(self._solve(self.G[self.keep]))
            self._cov = TransformedCovariance(self.inner.covariance(), self.keep, self.H, W, self.G.T @ W)
        return self._cov


def _held_datum(problem: "Problem", G: np.ndarray) -> np.ndarray:
    """The minimal datum, chosen once per problem and datum (stable across
    iterations, so that the reduced system's cached structure holds).

    Chosen among *all* points of the set, not only the datum points: the
    null space is a similarity of every point, and the best-spread points
    make the minimal datum's normal equations the best conditioned (three
    close datum points would hinge the whole block on them)."""
    datum = problem.datum
    key = (id(datum), G.shape)
    cache = getattr(problem, "_schur_datum", None)
    if cache is None or cache[0] != key:
        ps = problem.parameter_sets[datum.set_name]
        comp = np.asarray(datum.components, dtype=np.intp)
        B = datum.basis(ps.values[:, comp])                          # (n, dim, d) at every point
        cols = problem.unknown_index()[datum.set_name][:, comp]
        free = cols >= 0
        Gall = np.zeros_like(G)
        Gall[cols[free]] = B[free]
        cache = (key, minimal_datum(Gall))
        problem._schur_datum = cache
    return cache[1]
