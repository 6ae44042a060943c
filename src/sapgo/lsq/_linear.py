"""The linearised system of one iteration, and the covariance it implies.

Two implementations share one interface:

* :class:`DenseSystem` — the whitened Jacobian of all unknowns, column
  equilibrated and factored by QR and SVD. Keeps every digit the data carry
  (the NIST problems) and reveals rank defects exactly. For problems up to a
  few thousand unknowns.
* :class:`SchurSystem` — Brown's reduced normal equations (Wong 1974,
  Eqs. 2.1–2.4): the blocks of one point-like parameter set (ground points)
  are eliminated block by block, the reduced system of the other unknowns is
  factored, and the points are back-substituted. The point covariances are
  ``N_jj⁻¹ + G_j Q_RR G_jᵀ`` (Eq. 2.4), available without forming the full
  covariance.

Both accept Marquardt damping ``N + λ diag(N)`` and report the same quantities,
so the iteration loop does not know which one it drives.
"""

from __future__ import annotations

import numpy as np

from ..errors import RankDeficiencyError
from ._problem import Problem


def _short(names: list[str], limit: int = 12) -> str:
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", … ({len(names) - limit} more)"


def _directions(null: np.ndarray, labels: list[str]) -> list[list[tuple[str, float]]]:
    """Describe null-space vectors (rows, equilibrated coordinates) by parameter."""
    out = []
    for v in null:
        big = np.abs(v).max()
        order = np.argsort(-np.abs(v))
        out.append([(labels[i], float(v[i] / big)) for i in order if abs(v[i]) >= 0.1 * big])
    return out


def _rank_error(directions: list[list[tuple[str, float]]], rcond: float) -> RankDeficiencyError:
    text = "; ".join(_short([nm for nm, _ in d]) for d in directions)
    return RankDeficiencyError(
        f"normal equations singular: {len(directions)} undetermined direction(s) "
        f"(condition limit {rcond:g}); parameters involved: {text}", directions)


def _untouched_error(names: list[str]) -> RankDeficiencyError:
    return RankDeficiencyError(f"{len(names)} unknown(s) not touched by any observation: " + _short(names),
                               [[(nm, 1.0)] for nm in names])


class DenseCovariance:
    """``N⁻¹`` held as a dense matrix."""

    def __init__(self, N_inv: np.ndarray) -> None:
        self.N_inv = N_inv

    def diag(self) -> np.ndarray:
        return np.diag(self.N_inv).copy()

    def sub(self, cols: np.ndarray) -> np.ndarray:
        return self.N_inv[np.ix_(cols, cols)]

    def full(self) -> np.ndarray:
        return self.N_inv

    def blocks(self, cols: np.ndarray) -> np.ndarray:
        """Covariance of each row of ``cols`` (shape (n, k), −1 = fixed → 0)."""
        free = cols >= 0
        safe = np.where(free, cols, 0)
        return self.N_inv[safe[:, :, None], safe[:, None, :]] * (free[:, :, None] & free[:, None, :])


class SchurCovariance:
    """``N⁻¹`` of a system with eliminated point blocks, kept in factored form.

    Every unknown ``u`` is written as ``a_uᵀ`` acting on the reduced unknowns
    plus, for point unknowns, the point's own block: the covariance of any
    selection is ``A Q_RR Aᵀ + D`` with ``D`` the ``N_jj⁻¹`` of points
    selected together.
    """

    def __init__(self, Q: np.ndarray, G: np.ndarray, NEE_inv: np.ndarray, rpos: np.ndarray,
                 epos: np.ndarray) -> None:
        self.Q, self.G, self.NEE_inv = Q, G, NEE_inv
        self.rpos, self.epos = rpos, epos  # per unknown: reduced index or -1; (block, comp) or -1

    def _rows(self, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cols = np.asarray(cols, dtype=np.intp)
        nR = self.Q.shape[0]
        A = np.zeros(cols.shape + (nR,))
        r = self.rpos[cols]
        isR = r >= 0
        A[isR, r[isR]] = 1.0
        e, c = self.epos[cols, 0], self.epos[cols, 1]
        isE = e >= 0
        A[isE] = -self.G[e[isE], c[isE]]
        return A, e, c

    def sub(self, cols: np.ndarray) -> np.ndarray:
        A, e, c = self._rows(cols)
        C = A @ self.Q @ A.T
        same = (e[:, None] == e[None, :]) & (e[:, None] >= 0)
        ei, ci, cj = np.maximum(e, 0)[:, None], np.maximum(c, 0)[:, None], np.maximum(c, 0)[None, :]
        return C + np.where(same, self.NEE_inv[ei, ci, cj], 0.0)

    def diag(self) -> np.ndarray:
        p = self.rpos.size
        A, e, c = self._rows(np.arange(p))
        d = np.einsum("ur,rs,us->u", A, self.Q, A)
        isE = e >= 0
        d[isE] += self.NEE_inv[e[isE], c[isE], c[isE]]
        return d

    def full(self) -> np.ndarray:
        return self.sub(np.arange(self.rpos.size))

    def blocks(self, cols: np.ndarray) -> np.ndarray:
        """Covariance of each row of ``cols`` (shape (n, k), −1 = fixed → 0)."""
        n, k = cols.shape
        free = cols >= 0
        A, e, c = self._rows(np.where(free, cols, 0).ravel())
        A, e, c = A.reshape(n, k, -1), e.reshape(n, k), c.reshape(n, k)
        C = np.einsum("nkr,rs,nls->nkl", A, self.Q, A)
        same = (e[:, :, None] == e[:, None, :]) & (e[:, :, None] >= 0)
        ee, cc = np.maximum(e, 0), np.maximum(c, 0)
        C += np.where(same, self.NEE_inv[ee[:, :, None], cc[:, :, None], cc[:, None, :]], 0.0)
        return C * (free[:, :, None] & free[:, None, :])


class DenseSystem:
    """The whitened Jacobian ``J D = U S Vᵀ`` (equilibrated, QR then SVD).

    ``strict=False`` (Levenberg–Marquardt between iterates) records a rank
    defect instead of raising it, since the damped step is defined anyway;
    the system at the solution is always built strictly.
    """

    def __init__(self, problem: Problem, labels: list[str], rcond: float, strict: bool = True) -> None:
        self.r, J = problem.linearize()
        self.J = J
        self.cost = float(self.r @ self.r)
        self.finite = bool(np.all(np.isfinite(self.r)) and np.all(np.isfinite(J)))
        self.deficient = False
        if not self.finite:
            return
        n, p = J.shape
        norms = np.linalg.norm(J, axis=0)
        untouched = np.flatnonzero(~(norms > 0))
        if untouched.size and strict:
            raise _untouched_error([labels[i] for i in untouched])
        if untouched.size:
            norms = np.where(norms > 0, norms, 1.0)
            self.deficient = True
        self.D = 1.0 / norms
        JD = J * self.D
        if n > p:
            # QR first: the SVD of the p×p triangle costs far less than that of
            # the tall Jacobian, and has the same singular values.
            Q, R = np.linalg.qr(JD)
            Ur, s, Vt = np.linalg.svd(R)
            U = Q @ Ur
        else:
            U, s, Vt = np.linalg.svd(JD, full_matrices=True)
        s_full = np.zeros(p)
        s_full[:s.size] = s
        small = s_full <= rcond * s_full[0]
        if np.any(small) and strict:
            raise _rank_error(_directions(Vt[small], labels), rcond)
        self.deficient |= bool(np.any(small))
        self.U = U[:, :p] if U.shape[1] > p else U
        self.s = s
        self.Vt = Vt[:s.size]
        # Condition of the equilibrated Jacobian; eigenvalue range of the
        # equilibrated N (they scale the Levenberg–Marquardt damping).
        self.condition = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        self.eig_max, self.eig_min = float(s[0] ** 2), float(s[-1] ** 2)

    def step(self, lam: float = 0.0) -> np.ndarray:
        """Correction solving ``(N + λ diag N) Δ = −Jᵀ r``."""
        g = self.U.T @ self.r
        # Exactly zero singular values occur only at rank-deficient LM iterates;
        # the damped step ignores them, the plain one must not divide by them.
        with np.errstate(divide="ignore", invalid="ignore"):
            coef = np.where(self.s > 0, g / self.s, 0.0) if lam == 0.0 else self.s * g / (self.s ** 2 + lam)
        return -self.D * (self.Vt.T @ coef)

    def predicted_reduction(self, dx: np.ndarray) -> float:
        return self.cost - float(np.sum((self.r + self.J @ dx) ** 2))

    def covariance(self) -> DenseCovariance:
        A = (self.Vt.T / self.s) * self.D[:, None]
        return DenseCovariance(A @ A.T)


class SchurSystem:
    """Brown's reduced normal equations with one eliminated parameter set.

    Every observation group may touch at most one block of the eliminated set
    per member, so that its part of N is block diagonal.
    """

    def __init__(self, problem: Problem, labels: list[str], rcond: float, strict: bool = True) -> None:
        E = problem.eliminated
        ps = problem.parameter_sets[E]
        index = problem.unknown_index()
        nE, k = ps.values.shape
        p = problem.n_unknowns()
        colE = index[E]
        freeE = colE >= 0
        isE = np.zeros(p, dtype=bool)
        isE[colE[freeE]] = True
        Rcols = np.flatnonzero(~isE)
        nR = Rcols.size
        rpos = np.full(p, -1, dtype=np.intp)
        rpos[Rcols] = np.arange(nR)
        epos = np.full((p, 2), -1, dtype=np.intp)
        bi, ci = np.nonzero(freeE)
        epos[colE[freeE], 0], epos[colE[freeE], 1] = bi, ci
        self.rpos, self.epos, self.colE, self.freeE = rpos, epos, colE, freeE

        n_obs = problem.n_observations()
        r = np.empty(n_obs)
        JR = np.zeros((n_obs, nR))
        NEE = np.zeros((nE, k, k))
        bE = np.zeros((nE, k))
        e_uses = []
        row = 0
        for g in problem.groups:
            n, m = g.observed.shape
            names = [s for s, _ in g.uses]
            if names.count(E) > 1:
                raise ValueError(f"group '{g.name}' touches two blocks of the eliminated set '{E}' per "
                                 "member; it cannot be eliminated block by block")
            gathered = [problem.parameter_sets[s].values[idx] for s, idx in g.uses]
            pred, jacs = g.model(*gathered)
            rw = np.einsum("nij,nj->ni", g.whitener, np.asarray(pred, dtype=float).reshape(n, m) - g.observed)
            r[row:row + n * m] = rw.ravel()
            rows = row + np.arange(n * m).reshape(n, m)
            for (s, idx), Jb in zip(g.uses, jacs):
                Jw = np.einsum("nij,njk->nik", g.whitener, np.asarray(Jb, dtype=float).reshape(n, m, -1))
                if s == E:
                    Jw = Jw * freeE[idx][:, None, :]
                    np.add.at(NEE, idx, np.einsum("nmk,nml->nkl", Jw, Jw))
                    np.add.at(bE, idx, np.einsum("nmk,nm->nk", Jw, rw))
                    e_uses.append((rows, idx, Jw))
                    continue
                cols = rpos[np.where(index[s][idx] >= 0, index[s][idx], 0)]
                cols = np.where(index[s][idx] >= 0, cols, -1)
                kk = cols.shape[1]
                rr = np.broadcast_to(rows[:, :, None], (n, m, kk))
                cc = np.broadcast_to(cols[:, None, :], (n, m, kk))
                keep = cc >= 0
                np.add.at(JR, (rr[keep], cc[keep]), Jw[keep])
            row += n * m
        self.r, self.cost = r, float(r @ r)
        self.finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(JR)) and np.all(np.isfinite(NEE)))
        self.deficient = False
        if not self.finite:
            return
        NER = np.zeros((nE, k, nR))
        for rows, idx, Jw in e_uses:
            np.add.at(NER, idx, np.einsum("nmk,nmr->nkr", Jw, JR[rows]))
        # Fixed point components: a unit pivot keeps the block invertible and
        # their correction zero (their rows of b and N_ER are zero).
        fb, fc = np.nonzero(~freeE)
        NEE[fb, fc, fc] = 1.0
        self.NEE, self.NER, self.bE = NEE, NER, bE
        self.NRR, self.bR, self.JR = JR.T @ JR, JR.T @ r, JR

        # Rank: each point block, then the reduced system.
        dE = np.sqrt(np.diagonal(NEE, axis1=1, axis2=2))
        untouchedE = freeE & ~(dE > 0)
        dR = np.sqrt(np.diag(self.NRR))
        untouchedR = ~(dR > 0)
        if (untouchedE.any() or untouchedR.any()):
            names = [labels[i] for i in np.concatenate([colE[untouchedE], Rcols[untouchedR]])]
            if strict:
                raise _untouched_error(sorted(names, key=labels.index))
            self.deficient = True
        dE = np.where(dE > 0, dE, 1.0)
        dR = np.where(dR > 0, dR, 1.0)
        self.dE, self.dR = dE, dR
        eigE = np.linalg.eigvalsh(NEE / dE[:, :, None] / dE[:, None, :])
        badE = eigE[:, 0] <= max(rcond ** 2, 100 * k * np.finfo(float).eps) * eigE[:, -1]
        if badE.any():
            if strict:
                blocks = np.flatnonzero(badE)
                names = [f"{E}[{ps.ids[b]}]" for b in blocks]
                raise RankDeficiencyError(f"{len(names)} block(s) of '{E}' not determined by their "
                                          f"observations: " + _short(names),
                                          [[(f"{E}[{ps.ids[b]}].{c}", 1.0) for c in ps.components] for b in blocks])
            self.deficient = True
        self.labels, self.rcond = labels, rcond
        self._factor(0.0, strict)

    def _factor(self, lam: float, strict: bool = False) -> None:
        """Reduce and factor for damping λ (cached for the last λ)."""
        NEE, NRR = self.NEE, self.NRR
        if lam:
            k = NEE.shape[1]
            NEE = NEE + lam * np.einsum("nkk->nk", NEE)[:, :, None] * np.eye(k)
            NRR = NRR + lam * np.diag(np.diag(NRR))
        with np.errstate(all="ignore"):
            NEE_inv = np.linalg.inv(NEE)
        G = NEE_inv @ self.NER
        S = NRR - np.einsum("ekr,eks->rs", self.NER, G)
        S = 0.5 * (S + S.T)
        d = 1.0 / self.dR
        w, V = np.linalg.eigh(S * d[:, None] * d[None, :])
        if lam == 0.0:
            # Eigenvalues of a formed N carry rounding of about n·eps of the
            # largest, far above rcond² (the singular-value limit squared).
            # Relative to the unit diagonal of the equilibrated N_RR, not to the
            # largest eigenvalue of S, which is itself rounding when every
            # reduced direction is free.
            small = w <= max(self.rcond ** 2, 100 * w.size * np.finfo(float).eps)
            if small.any():
                if strict:
                    # Extend each undetermined reduced direction to the points
                    # (Δ_E = −G Δ_R), in equilibrated coordinates.
                    vR = (V[:, small] * d[:, None]).T
                    vE = -np.einsum("ekr,nr->nek", G, vR) * self.dE
                    p = self.rpos.size
                    full = np.zeros((vR.shape[0], p))
                    full[:, self.rpos >= 0] = (vR / d)[:, self.rpos[self.rpos >= 0]]
                    full[:, self.colE[self.freeE]] = vE[:, self.freeE]
                    raise _rank_error(_directions(full, self.labels), self.rcond)
                self.deficient = True
            # Of the reduced system only: sqrt of the eigenvalue ratio of the
            # equilibrated S, the Jacobian-like condition of the reduced unknowns.
            self.condition = float(np.sqrt(w[-1] / w[0])) if w[0] > 0 else float("inf")
            self.eig_max, self.eig_min = float(max(w[-1], 0.0)), float(max(w[0], 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            winv = np.where(w > 0.0, 1.0 / w, 0.0)
        Q = (V * winv) @ V.T * d[:, None] * d[None, :]
        self._lam, self._Q, self._G, self._NEE_inv = lam, Q, G, NEE_inv

    def step(self, lam: float = 0.0) -> np.ndarray:
        if lam != self._lam:
            self._factor(lam)
        rhs = self.bR - np.einsum("ekr,ek->r", self.NER, np.einsum("ekl,el->ek", self._NEE_inv, self.bE))
        dR = -self._Q @ rhs
        dE = -np.einsum("ekl,el->ek", self._NEE_inv, self.bE + self.NER @ dR)
        dx = np.empty(self.rpos.size)
        dx[self.rpos >= 0] = dR[self.rpos[self.rpos >= 0]]
        dx[self.colE[self.freeE]] = dE[self.freeE]
        return dx

    def predicted_reduction(self, dx: np.ndarray) -> float:
        dR = dx[self.rpos >= 0]
        dE = np.zeros(self.bE.shape)
        dE[self.freeE] = dx[self.colE[self.freeE]]
        quad = (np.einsum("ek,ekl,el->", dE, self.NEE * self.freeE[:, :, None] * self.freeE[:, None, :], dE)
                + 2.0 * np.einsum("ek,ekr,r->", dE, self.NER, dR) + dR @ self.NRR @ dR)
        lin = float(self.bR @ dR + np.sum(self.bE * dE))
        return -2.0 * lin - float(quad)

    def covariance(self) -> SchurCovariance:
        if self._lam != 0.0:
            self._factor(0.0)
        NEE_inv = self._NEE_inv * self.freeE[:, :, None] * self.freeE[:, None, :]
        return SchurCovariance(self._Q, self._G, NEE_inv, self.rpos, self.epos)


#: Largest problem for which a rank defect found by the reduced system is
#: confirmed on the dense Jacobian before it is reported.
DENSE_CHECK_LIMIT = 3000


def linear_system(problem: Problem, labels: list[str], rcond: float, strict: bool = True):
    """The system for the current values: Schur if the problem eliminates a set.

    Forming S = N_RR − N_RE N_EE⁻¹ N_ER cancels digits when the eliminated
    points are weakly observed, so a rank defect of S may be numerical only;
    for problems of moderate size the dense Jacobian then decides (and is
    used for this iteration when it finds full rank).
    """
    if problem.eliminated is None:
        return DenseSystem(problem, labels, rcond, strict)
    try:
        return SchurSystem(problem, labels, rcond, strict)
    except RankDeficiencyError:
        if problem.n_unknowns() > DENSE_CHECK_LIMIT:
            raise
        return DenseSystem(problem, labels, rcond, strict)
