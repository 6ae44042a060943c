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


def _cholesky_inverse(L: np.ndarray) -> np.ndarray:
    """Inverse of L Lᵀ from its lower Cholesky factor (LAPACK potri)."""
    from scipy.linalg import lapack
    inv, info = lapack.dpotri(L, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"potri failed (info {info})")
    inv = np.tril(inv)
    return inv + np.tril(inv, -1).T


class _DenseQ:
    """Q_RR = S⁻¹ held densely."""

    def __init__(self, Q: np.ndarray) -> None:
        self.Q = Q
        self.shape = Q.shape

    def take(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return self.Q[rows, cols]

    def diag(self) -> np.ndarray:
        return np.diag(self.Q).copy()

    def times(self, B: np.ndarray) -> np.ndarray:
        return self.Q @ B


class _BandIndex:
    """Band positions in the permuted order, column-major band storage:
    entry (i, j) at ``min(i, j)·(b + 1) + |i − j| = min(i + b·j, j + b·i)``.

    The positions of the lower triangle of every point's clique, scattered
    into S in every iteration, are kept per coupling group; those of whole
    cliques, gathered once for the point covariances, are computed where
    they are used.
    """

    def __init__(self, perm: np.ndarray, b: int) -> None:
        # 32-bit where the band's flat size allows.
        itype = np.int32 if (b + 1) * perm.size < 2 ** 31 else np.intp
        self.pos = np.empty(perm.size, dtype=itype)
        self.pos[perm] = np.arange(perm.size, dtype=itype)
        self.b = itype(b)
        self._lower: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def lower(self, g: int, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Band positions of the lower triangle (i ≥ j) of the cliques of
        coupling group g, whose columns are ``cols`` (n, w): shape (n, t),
        and the triangle's positions in the flattened w×w clique, shape (t,).
        Computed once, in cache-sized chunks."""
        if g not in self._lower:
            n, w = cols.shape
            i, j = np.tril_indices(w)
            out = np.empty((n, i.size), dtype=self.pos.dtype)
            per = max(1, 2 ** 18 // w ** 2)
            for s in range(0, n, per):
                q = self.pos[cols[s:s + per]]
                a, c = q[:, i], q[:, j]
                np.minimum(a + self.b * c, c + self.b * a, out=out[s:s + per])
            self._lower[g] = (out, (i * w + j).astype(np.intp))
        return self._lower[g]

    def of(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Flat positions of entries (rows, cols) (reduced indices, any shape)."""
        i, j = self.pos[rows], self.pos[cols]
        return np.minimum(i + self.b * j, j + self.b * i)

    def cliques(self, cols: np.ndarray) -> np.ndarray:
        """Flat positions of the cliques of ``cols`` (n, w), shape (n, w, w)."""
        q = self.pos[cols]
        A = q[:, :, None] + self.b * q[:, None, :]
        return np.minimum(A, np.swapaxes(A, 1, 2))


class _BandQ:
    """Q_RR = S⁻¹ from a banded Cholesky factor of the permuted, equilibrated S.

    Entries inside the band (all a point's cameras, every camera's own
    block) come from the selected inverse computed by Takahashi's recurrence
    in O(n b²); any other product through banded solves. Band arrays are
    held column by column, ``Xc[j, d] = X[j + d, j]`` (LAPACK's lower band
    storage transposed), so entry (i, j) sits at flat position
    ``min(i, j)·(b + 1) + |i − j|``.
    """

    def __init__(self, cb: np.ndarray, perm: np.ndarray, d: np.ndarray, index: _BandIndex) -> None:
        from scipy.linalg import cho_solve_banded
        self.perm, self.d, self.index = perm, d, index
        self.pos = np.empty_like(perm)
        self.pos[perm] = np.arange(perm.size)
        self.shape = (perm.size, perm.size)
        self.b = cb.shape[0] - 1
        self.zc = _band_inverse(np.ascontiguousarray(cb.T))
        self._solve = lambda B: cho_solve_banded((cb, True), B, check_finite=False)

    def take(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        pr, pc = self.pos[rows], self.pos[cols]
        off = np.abs(pr - pc)
        if np.any(off > self.b):
            raise ValueError("entry outside the band of the reduced system")
        return self.zc[np.minimum(pr, pc), off] * self.d[rows] * self.d[cols]

    def diag(self) -> np.ndarray:
        return self.zc[self.pos, 0] * self.d ** 2

    def quadratic(self, cols: np.ndarray, G: np.ndarray) -> np.ndarray:
        """``G Q Gᵀ`` per row, for rows whose reduced columns are ``cols``
        (n, w) and ``G`` (n, k, w) — Q among the columns by one gather from
        the band, the equilibration folded into G."""
        Z = self.zc.reshape(-1)[self.index.cliques(cols)]
        Gd = G * self.d[cols][:, None, :]
        return (Gd @ Z) @ np.swapaxes(Gd, 1, 2)

    def times(self, B: np.ndarray) -> np.ndarray:
        B = np.asarray(B, dtype=float)
        X = np.empty_like(B)
        Bp = (B * (self.d if B.ndim == 1 else self.d[:, None]))[self.perm]
        X[self.perm] = self._solve(Bp)
        return X * (self.d if B.ndim == 1 else self.d[:, None])


def _band_inverse(Lc: np.ndarray, block: int = 128) -> np.ndarray:
    """Band of A⁻¹ from the banded Cholesky factor L of A (Takahashi).

    ``Lc[j, d] = L[j + d, j]``, shape (n, b + 1); returns ``Zc[j, d] =
    (A⁻¹)[j + d, j]``. From ``Lᵀ Z = L⁻¹``, for a block of columns J with
    the band rows K below it, ``Z_KJ = −Z_KK L_KJ L_JJ⁻¹`` and
    ``Z_JJ = L_JJ⁻ᵀ (L_JJ⁻¹ − L_KJᵀ Z_KJ)``: only entries inside the band are
    needed, and blocks make it matrix products (O(n b²) in BLAS).

    Entry (r, j) of the band lies at flat position ``j·b + r`` of the
    column-major storage, so every window of rows and columns is a strided
    view (strides 1 and b) — valid inside the band, aliasing other entries
    outside it, which are masked.
    """
    from numpy.lib.stride_tricks import as_strided
    from scipy.linalg.lapack import dtrtri
    n, b = Lc.shape[0], Lc.shape[1] - 1
    size = n * (b + 1)
    Lf = np.zeros(size + b + 1)   # padding: windows may end past the last column
    Lf[:size] = Lc.ravel()
    Zf = np.zeros_like(Lf)
    step = Lf.itemsize

    def window(buf: np.ndarray, r0: int, j0: int, rows: int, cols: int) -> np.ndarray:
        return as_strided(buf[j0 * b + r0:], shape=(rows, cols), strides=(step, step * b))

    def in_band(r0: int, j0: int, rows: int, cols: int) -> np.ndarray:
        dd = np.arange(r0, r0 + rows)[:, None] - np.arange(j0, j0 + cols)[None, :]
        return (dd >= 0) & (dd <= b)

    for j1 in range(n, 0, -block):
        j0 = max(0, j1 - block)
        nJ, nK = j1 - j0, min(n, j1 + b) - j1
        mJJ = in_band(j0, j0, nJ, nJ)
        # dtrtri on the transpose: an upper triangle in Fortran order, no copy.
        UJJ_inv, info = dtrtri(np.where(mJJ, window(Lf, j0, j0, nJ, nJ), 0.0).T, lower=0)
        if info:
            raise np.linalg.LinAlgError(f"trtri failed (info {info})")
        LJJ_inv = UJJ_inv.T
        if nK:
            mKJ = in_band(j1, j0, nK, nJ)
            LKJ = np.where(mKJ, window(Lf, j1, j0, nK, nJ), 0.0)
            low = np.tril(window(Zf, j1, j1, nK, nK))  # nK ≤ b: all of K×K is in the band
            ZKK = low + np.tril(low, -1).T
            ZKJ = -(ZKK @ LKJ) @ LJJ_inv
            ZJJ = UJJ_inv @ (LJJ_inv - LKJ.T @ ZKJ)
            np.copyto(window(Zf, j1, j0, nK, nJ), ZKJ, where=mKJ)
        else:
            ZJJ = UJJ_inv @ LJJ_inv
        np.copyto(window(Zf, j0, j0, nJ, nJ), ZJJ, where=mJJ)
    return Zf[:size].reshape(n, b + 1)


def _spectral_order(pattern) -> np.ndarray | None:
    """Order by the Fiedler vector of the pattern's graph Laplacian.

    For a block of strips its level sets run across the strips, so the band
    spans a few photos of every strip — far narrower than reverse
    Cuthill–McKee's diagonal level sets on an elongated block. None when the
    eigenproblem does not converge or the graph is disconnected.
    """
    from scipy import sparse
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import eigsh
    n = pattern.shape[0]
    if n < 3 or connected_components(pattern, directed=False)[0] != 1:
        return None
    A = pattern - sparse.diags(pattern.diagonal())
    lap = (sparse.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsc()
    try:
        w, V = eigsh(lap, k=2, sigma=-1e-3, which="LM", tol=1e-6, maxiter=2000)
    except Exception:  # ARPACK or the shift-invert factorisation failed: keep RCM
        return None
    return np.argsort(V[:, np.argsort(w)[1]], kind="stable").astype(np.intp)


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

    Every unknown ``u`` is written as a row ``a_u`` acting on the reduced
    unknowns — a unit vector for a reduced unknown, ``−G_e[c]`` (non-zero only
    on the reduced columns point e couples to) for component c of point e —
    so the covariance of any selection is ``A Q_RR Aᵀ + D``, ``D`` holding the
    ``N_ee⁻¹`` of points selected together (Brown; Wong 1974 Eq. 2.4).
    """

    #: Largest full covariance :meth:`full` will form (unknowns).
    FULL_LIMIT = 20000

    def __init__(self, Q: "_DenseQ | _BandQ", NEE_inv: np.ndarray, coupling: list, rpos: np.ndarray,
                 epos: np.ndarray) -> None:
        self.Q, self.NEE_inv, self.rpos, self.epos = Q, NEE_inv, rpos, epos
        nE = NEE_inv.shape[0]
        # coupling: per width group (points P, reduced columns (nP, w), G (nP, k, w))
        self.coupling = coupling
        self.group_of = np.full(nE, -1, dtype=np.intp)
        self.pos_in = np.zeros(nE, dtype=np.intp)
        for g, (P, _, _) in enumerate(coupling):
            self.group_of[P] = g
            self.pos_in[P] = np.arange(P.size)

    def _rows(self, cols: np.ndarray):
        """Sparse rows a_u (CSR, len × nR) and the (block, comp) of point unknowns."""
        from scipy import sparse
        cols = np.asarray(cols, dtype=np.intp)
        nR = self.Q.shape[0]
        r = self.rpos[cols]
        e, c = self.epos[cols, 0], self.epos[cols, 1]
        ri, ci, vi = [np.flatnonzero(r >= 0)], [r[r >= 0]], [np.ones(int(np.sum(r >= 0)))]
        for g, (P, pc, G) in enumerate(self.coupling):
            sel = np.flatnonzero((e >= 0) & (self.group_of[np.maximum(e, 0)] == g))
            if sel.size:
                pos = self.pos_in[e[sel]]
                ri.append(np.repeat(sel, pc.shape[1]))
                ci.append(pc[pos].ravel())
                vi.append(-G[pos, c[sel]].ravel())
        A = sparse.csr_matrix((np.concatenate(vi), (np.concatenate(ri), np.concatenate(ci))),
                              shape=(cols.size, nR))
        return A, e, c

    def sub(self, cols: np.ndarray) -> np.ndarray:
        A, e, c = self._rows(cols)
        C = np.asarray(A @ self.Q.times(A.T.toarray())) if A.shape[0] else np.zeros((0, 0))
        same = (e[:, None] == e[None, :]) & (e[:, None] >= 0)
        ei, ci, cj = np.maximum(e, 0)[:, None], np.maximum(c, 0)[:, None], np.maximum(c, 0)[None, :]
        return C + np.where(same, self.NEE_inv[ei, ci, cj], 0.0)

    def _point_blocks(self, points: np.ndarray) -> np.ndarray:
        """``N_ee⁻¹ + G_e Q G_eᵀ`` for the given points, shape (n, k, k)."""
        out = self.NEE_inv[points].copy()
        g_of = self.group_of[points]
        banded = isinstance(self.Q, _BandQ)
        for g, (P, pc, G) in enumerate(self.coupling):
            sel = np.flatnonzero(g_of == g)
            # Chunks of about 2²⁰ clique entries: bounded memory, cache-sized.
            per = max(1, 2 ** 20 // pc.shape[1] ** 2)
            for start in range(0, sel.size, per):
                chunk = sel[start:start + per]
                pos = self.pos_in[points[chunk]]
                if banded:
                    out[chunk] += self.Q.quadratic(pc[pos], G[pos])
                else:
                    cc = pc[pos]
                    Gp = G[pos]
                    Qs = self.Q.take(*np.broadcast_arrays(cc[:, :, None], cc[:, None, :]))
                    out[chunk] += (Gp @ Qs) @ np.swapaxes(Gp, 1, 2)
        return out

    def _all_point_blocks(self) -> np.ndarray:
        """Covariance of every point, shape (nE, k, k), computed once."""
        if getattr(self, "_blocks", None) is None:
            self._blocks = self._point_blocks(np.arange(self.NEE_inv.shape[0]))
        return self._blocks

    def diag(self) -> np.ndarray:
        p = self.rpos.size
        d = np.zeros(p)
        isR = self.rpos >= 0
        d[isR] = self.Q.diag()[self.rpos[isR]]
        isE = self.epos[:, 0] >= 0
        if isE.any():
            blocks = self._all_point_blocks()
            d[isE] = blocks[self.epos[isE, 0], self.epos[isE, 1], self.epos[isE, 1]]
        return d

    def full(self) -> np.ndarray:
        p = self.rpos.size
        if p > self.FULL_LIMIT:
            from ..errors import SapgoError
            raise SapgoError(f"the full covariance of {p} unknowns would need {p * p * 8 / 2**30:.1f} GiB; "
                             "ask for blocks (block_covariances, covariance_of, variances) instead")
        return self.sub(np.arange(p))

    def blocks(self, cols: np.ndarray) -> np.ndarray:
        """Covariance of each row of ``cols`` (shape (n, k), −1 = fixed → 0):
        rows of one eliminated point from its point block, rows of reduced
        unknowns from Q_RR, any other row from the general product."""
        n, k = cols.shape
        free = cols >= 0
        safe = np.where(free, cols, 0)
        e = np.where(free, self.epos[safe, 0], -1)
        mask = free[:, :, None] & free[:, None, :]
        out = np.zeros((n, k, k))
        rows_e = e.max(axis=1)
        point = (rows_e >= 0) & np.all((e == rows_e[:, None]) | ~free, axis=1)
        reduced = ~point & np.all((self.rpos[safe] >= 0) | ~free, axis=1)
        if point.any():
            comp = self.epos[safe, 1][point]
            blocks = self._all_point_blocks()[rows_e[point]]
            out[point] = blocks[np.arange(point.sum())[:, None, None], comp[:, :, None], comp[:, None, :]]
        if reduced.any():
            r = self.rpos[safe[reduced]]
            out[reduced] = self.Q.take(*np.broadcast_arrays(r[:, :, None], r[:, None, :]))
        for i in np.flatnonzero(~point & ~reduced):
            f = np.flatnonzero(free[i])
            out[i][np.ix_(f, f)] = self.sub(cols[i, f])
        return out * mask


def _gram(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``Aᵀ B`` per member, A (n, m, p) and B (n, m, q) → (n, p, q). Aᵀ is
    made contiguous first: NumPy's stacked matmul on the transposed view of
    such small matrices costs several times more than the copy."""
    return np.matmul(np.ascontiguousarray(np.swapaxes(A, 1, 2)), B)


def _member_tuples(blocks: list[tuple[np.ndarray, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Members by the tuple of blocks they touch: the tuple number of every
    member and the first member of every tuple. ``blocks`` holds per
    parameter set the block index of every member and the number of blocks."""
    key, size = np.zeros(blocks[0][0].size, dtype=np.int64), 1
    for idx, nb in blocks:
        if size * max(nb, 1) >= 2 ** 62:   # too many combinations for one integer key
            _, first, tuple_of = np.unique(np.stack([i for i, _ in blocks], axis=1), axis=0,
                                           return_index=True, return_inverse=True)
            return tuple_of.ravel(), first
        key, size = key * max(nb, 1) + idx, size * max(nb, 1)
    _, first, tuple_of = np.unique(key, return_index=True, return_inverse=True)
    return tuple_of.ravel(), first


class DenseSystem:
    """The whitened Jacobian ``J D = U S Vᵀ`` (equilibrated, QR then SVD).

    ``strict=False`` (Levenberg–Marquardt between iterates) records a rank
    defect instead of raising it, since the damped step is defined anyway;
    the system at the solution is always built strictly.
    """

    #: The covariance costs little beside the factorisation (it is formed
    #: from the SVD): the solver recomputes σ in every iteration.
    cheap_covariance = True

    def __init__(self, problem: Problem, labels: list[str], rcond: float, strict: bool = True) -> None:
        if not self._linearize(problem, labels, strict):
            return
        J = self.J
        n, p = J.shape
        JD = J * self.D
        if n > p:
            # QR first: the SVD of the p×p triangle costs far less than that of
            # the tall Jacobian, and has the same singular values. Q is never
            # formed: the step needs only Qᵀ r, applied by the reflectors.
            from scipy.linalg import qr_multiply
            qtr, R = qr_multiply(JD, self.r, mode="right")
            Ur, s, Vt = np.linalg.svd(R)
            g = Ur.T @ qtr
        else:
            U, s, Vt = np.linalg.svd(JD, full_matrices=True)
            g = U.T @ self.r
        s_full = np.zeros(p)
        s_full[:s.size] = s
        small = s_full <= rcond * s_full[0]
        if np.any(small) and strict:
            raise _rank_error(_directions(Vt[small], labels), rcond)
        self.deficient |= bool(np.any(small))
        self._g = g[:s.size]   # Uᵀ r, U the left singular vectors of J D
        self.s = s
        self.Vt = Vt[:s.size]
        # Condition of the equilibrated Jacobian; eigenvalue range of the
        # equilibrated N (they scale the Levenberg–Marquardt damping).
        self.condition = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        self.eig_max, self.eig_min = float(s[0] ** 2), float(s[-1] ** 2)

    def _linearize(self, problem: Problem, labels: list[str], strict: bool) -> bool:
        """Whitened r and J, the column equilibration D; False if not finite."""
        self.r, self.J = problem.linearize()
        self.cost = float(self.r @ self.r)
        self.finite = bool(np.all(np.isfinite(self.r)) and np.all(np.isfinite(self.J)))
        self.deficient = False
        if not self.finite:
            return False
        norms = np.linalg.norm(self.J, axis=0)
        untouched = np.flatnonzero(~(norms > 0))
        if untouched.size and strict:
            raise _untouched_error([labels[i] for i in untouched])
        if untouched.size:
            norms = np.where(norms > 0, norms, 1.0)
            self.deficient = True
        self.D = 1.0 / norms
        return True

    def step(self, lam: float = 0.0) -> np.ndarray:
        """Correction solving ``(N + λ diag N) Δ = −Jᵀ r``."""
        g = self._g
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

    Blocks of the eliminated set that one member touches twice stay among
    the reduced unknowns, so that the rest of N_EE is block diagonal. N_ER is held block
    sparse (each point with the reduced columns it couples to), the reduced
    system S densely: memory grows as points × couplings + reduced².
    """

    #: Reduced systems up to this size are factored by a symmetric
    #: eigendecomposition (exact rank and condition); larger ones by Cholesky.
    EIGH_LIMIT = 600

    @property
    def cheap_covariance(self) -> bool:
        """σ of every camera and point cost about as much as the step itself
        beyond the eigendecomposition's size: the solver then reuses σ from
        an estimate while the corrections are far from negligible."""
        return self.nR <= self.EIGH_LIMIT

    def __init__(self, problem: Problem, labels: list[str], rcond: float, strict: bool = True) -> None:
        from scipy import sparse
        E = problem.eliminated
        ps = problem.parameter_sets[E]
        index = problem.unknown_index()
        nE, k = ps.values.shape
        p = problem.n_unknowns()
        colE = index[E]
        # Blocks of the set that a group touches twice per member (a scale bar
        # between two points) cannot be eliminated block by block: they stay
        # among the reduced unknowns. ``freeE`` marks the eliminated ones.
        kept = np.zeros(nE, dtype=bool)
        for g in problem.groups:
            idx_E = [idx for s, idx in g.uses if s == E]
            if len(idx_E) > 1:
                kept[np.concatenate(idx_E)] = True
        freeE = (colE >= 0) & ~kept[:, None]
        isE = np.zeros(p, dtype=bool)
        isE[colE[freeE]] = True
        Rcols = np.flatnonzero(~isE)
        nR = Rcols.size
        rpos = np.full(p, -1, dtype=np.intp)
        rpos[Rcols] = np.arange(nR)
        epos = np.full((p, 2), -1, dtype=np.intp)
        bi, ci = np.nonzero(freeE)
        epos[colE[freeE], 0], epos[colE[freeE], 1] = bi, ci
        self.rpos, self.epos, self.colE, self.freeE, self.nR = rpos, epos, colE, freeE, nR
        # Parameter block (set and row) of every reduced unknown, for the ordering.
        blk, nb = np.empty(nR, dtype=np.intp), 0
        for s, u in index.items():
            u = u.reshape(u.shape[0], -1)
            rows, comps = np.nonzero((u >= 0) & kept[:, None] if s == E else u >= 0)
            blk[rpos[u[rows, comps]]] = nb + rows
            nb += u.shape[0]
        used, blk = np.unique(blk, return_inverse=True)
        self._reduced_blocks, self.NEE_shape = (blk.astype(np.intp), used.size), nE

        n_obs = problem.n_observations()
        r = np.empty(n_obs)
        NEE = np.zeros((nE, k, k))
        bE = np.zeros((nE, k))
        nrr, br, coupled = [], [], []
        finite, row = True, 0
        for g in problem.groups:
            n, m = g.observed.shape
            twice = [s for s, _ in g.uses].count(E) > 1
            gathered = [problem.parameter_sets[s].values[idx] for s, idx in g.uses]
            pred, jacs = g.model(*gathered)
            rw = np.einsum("nij,nj->ni", g.whitener, np.asarray(pred, dtype=float).reshape(n, m) - g.observed)
            r[row:row + n * m] = rw.ravel()
            JwE, eidx, JwR, colsR, blocksR = None, None, [], [], []
            for (s, idx), Jb in zip(g.uses, jacs):
                u = index[s][idx]
                if s != E and not np.any(u >= 0):   # a set held fixed (the interior orientation, say)
                    continue
                Jw = np.matmul(g.whitener, np.asarray(Jb, dtype=float).reshape(n, m, -1))
                if s == E and kept[idx].any():
                    # The members' kept blocks act as reduced unknowns (a dummy
                    # block nE for the others, so that members still group).
                    on = kept[idx][:, None] & (u >= 0)
                    JwR.append(Jw * on[:, None, :])
                    colsR.append(np.where(on, rpos[np.maximum(u, 0)], -1))
                    blocksR.append((np.where(kept[idx], idx, nE), nE + 1))
                    if twice:
                        continue
                if s == E:
                    JwE, eidx = Jw * freeE[idx][:, None, :], idx
                    # Summed over the members of each point by a sparse
                    # indicator product (np.add.at is slow).
                    to_point = sparse.csr_matrix((np.ones(n), (idx, np.arange(n))), shape=(nE, n))
                    NEE += (to_point @ _gram(JwE, JwE).reshape(n, k * k)).reshape(nE, k, k)
                    bE += to_point @ np.einsum("nmk,nm->nk", JwE, rw)
                    continue
                JwR.append(Jw)
                colsR.append(np.where(u >= 0, rpos[np.maximum(u, 0)], -1))
                blocksR.append((idx, problem.parameter_sets[s].values.shape[0]))
            if JwR:
                # N_RR and b_R: products of each member's reduced Jacobian
                # block, summed first over members touching the same blocks
                # (one exposure station, say), then by column pair.
                JwR = np.concatenate(JwR, axis=2) if len(JwR) > 1 else JwR[0]   # (n, m, KR)
                cols = np.concatenate(colsR, axis=1) if len(colsR) > 1 else colsR[0]
                keep = cols >= 0
                finite &= bool(np.all(np.isfinite(JwR)))
                tuple_of, first = _member_tuples(blocksR)
                KR = cols.shape[1]
                prod = _gram(JwR, JwR).reshape(n, KR * KR)
                member_sum = sparse.csr_matrix((np.ones(n), (tuple_of, np.arange(n))), shape=(first.size, n))
                summed = (member_sum @ prod).reshape(-1, KR, KR)
                tc = cols[first]
                tk = tc >= 0
                pair = tk[:, :, None] & tk[:, None, :]
                nrr.append((np.broadcast_to(tc[:, :, None], pair.shape)[pair],
                            np.broadcast_to(tc[:, None, :], pair.shape)[pair], summed[pair]))
                br.append((cols[keep], np.einsum("nmk,nm->nk", JwR, rw)[keep]))
            if JwE is not None and len(JwR):
                own = ~kept[eidx]                                 # members whose point is eliminated
                if own.all():
                    coupled.append((eidx, cols, _gram(JwR, JwE)))   # N_eR per member, (n, KR, k)
                elif own.any():
                    coupled.append((eidx[own], cols[own], _gram(JwR[own], JwE[own])))
            row += n * m
        self.r, self.cost = r, float(r @ r)
        self.finite = bool(finite and np.all(np.isfinite(r)) and np.all(np.isfinite(NEE))
                           and all(np.all(np.isfinite(w)) for _, _, w in coupled))
        self.deficient = False
        if not self.finite:
            return
        self.coupling = self._couple(coupled, nE, k, problem, (rpos, freeE))
        fb, fc = np.nonzero(~freeE)
        NEE[fb, fc, fc] = 1.0
        self.NEE, self.bE = NEE, bE
        NRR = self._normal_RR(nrr, nR)
        self.bR = (np.bincount(np.concatenate([c for c, _ in br]), weights=np.concatenate([v for _, v in br]),
                               minlength=nR) if br else np.zeros(nR))
        self._band = self._cached_ordering(problem, NRR) if nR > self.EIGH_LIMIT else None
        # Kept sparse for the banded factor (aerial blocks: cameras couple to
        # their neighbours only), dense otherwise.
        self.NRR = NRR if self._band is not None else NRR.toarray()

        # Rank: each point block, then the reduced system.
        dE = np.sqrt(np.diagonal(NEE, axis1=1, axis2=2))
        untouchedE = freeE & ~(dE > 0)
        dR = np.sqrt(self.NRR.diagonal())
        untouchedR = ~(dR > 0)
        if untouchedE.any() or untouchedR.any():
            names = [labels[i] for i in np.concatenate([colE[untouchedE], Rcols[untouchedR]])]
            if strict:
                raise _untouched_error(sorted(names, key=labels.index))
            self.deficient = True
        self.dE, self.dR = np.where(dE > 0, dE, 1.0), np.where(dR > 0, dR, 1.0)
        # λ_min/λ_max ≥ det/trᵏ for a positive semi-definite block: only the
        # blocks this bound does not clear need their eigenvalues.
        NEEs = NEE / self.dE[:, :, None] / self.dE[:, None, :]
        limit = max(rcond ** 2, 100 * k * np.finfo(float).eps)
        badE = ~(np.linalg.det(NEEs) > limit * np.trace(NEEs, axis1=1, axis2=2) ** k)
        if badE.any():
            eigE = np.linalg.eigvalsh(NEEs[badE])
            badE[badE] = eigE[:, 0] <= limit * eigE[:, -1]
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

    @staticmethod
    def _normal_RR(parts: list, nR: int):
        """N_RR as CSR (sorted, no repeats) from (row, col, value) parts,
        repeated pairs summed."""
        from scipy import sparse
        if not parts:
            return sparse.csr_matrix((nR, nR))
        key = np.concatenate([i for i, _, _ in parts]) * nR + np.concatenate([j for _, j, _ in parts])
        uniq, inverse = np.unique(key, return_inverse=True)
        data = np.bincount(inverse.ravel(), weights=np.concatenate([v for _, _, v in parts]), minlength=uniq.size)
        return sparse.csr_matrix((data, uniq % nR, np.searchsorted(uniq, np.arange(nR + 1) * nR)), shape=(nR, nR))

    @staticmethod
    def _couple(parts: list, nE: int, k: int, problem: Problem | None = None, layout_of: tuple = ()) -> list:
        """N_ER per point, grouped by the number of reduced columns it couples to.

        ``parts`` holds per observation group the point of every member, its
        reduced columns (n, KR; −1 fixed) and N_eR of the member (n, KR, k).
        Which points and columns are coupled depends only on the groups and
        on which unknowns are free (``layout_of``), the same in every
        iteration: the grouping is kept on the problem and each iteration
        only gathers (and, where a point meets a column twice, sums) values.
        """
        if not parts:
            return []
        key = (tuple(id(g) for g in problem.groups) if problem is not None else None, nE,
               tuple(hash(a.tobytes()) for a in layout_of),
               tuple((e.shape, hash(e.tobytes()), c.shape, hash(c.tobytes())) for e, c, _ in parts))
        cache = getattr(problem, "_schur_coupling", None)
        if cache is None or cache[0] != key or problem is None:
            es, cs, raw, offset = [], [], [], 0
            for e, c, _ in parts:
                keep = c >= 0
                es.append(np.broadcast_to(e[:, None], c.shape)[keep])
                cs.append(c[keep])
                raw.append(offset + np.flatnonzero(keep.ravel()))   # row in the stacked N_eR
                offset += c.size
            e, c, raw = np.concatenate(es), np.concatenate(cs), np.concatenate(raw)
            order = np.lexsort((c, e))
            es, cs = e[order], c[order]
            new = np.ones(es.size, dtype=bool)
            new[1:] = (es[1:] != es[:-1]) | (cs[1:] != cs[:-1])
            starts = np.flatnonzero(new)
            repeated = starts.size < e.size
            pair = np.empty(e.size, dtype=np.intp)   # unique (point, column) of every entry
            pair[order] = np.cumsum(new) - 1
            es, cs = es[starts], cs[starts]
            counts = np.bincount(es, minlength=nE)
            offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
            layout = []
            for width in np.unique(counts[counts > 0]):
                P = np.flatnonzero(counts == width)
                at = offsets[P][:, None] + np.arange(width)
                # Where every pair occurs once, its row is gathered directly.
                layout.append((P, cs[at], at if repeated else raw[order[at]]))
            cache = (key, (raw, pair, starts.size) if repeated else None, layout)
            if problem is not None:
                problem._schur_coupling = cache
        _, repeated, layout = cache
        w = np.concatenate([W.reshape(-1, k) for _, _, W in parts]) if len(parts) > 1 else parts[0][2].reshape(-1, k)
        if repeated is not None:  # sum the rows of repeated pairs
            raw, pair, n_pairs = repeated
            w = w[raw]
            w = np.stack([np.bincount(pair, weights=w[:, j], minlength=n_pairs) for j in range(k)], axis=1)
        return [(P, cols, np.swapaxes(w[at], 1, 2)) for P, cols, at in layout]  # (nP,), (nP, w), (nP, k, w)

    def _cached_ordering(self, problem: Problem, NRR) -> tuple[np.ndarray, int] | None:
        """The ordering depends only on which blocks observations touch, the
        same in every iteration: computed once per problem."""
        key = (tuple(id(g) for g in problem.groups), self.nR, hash(NRR.indptr.tobytes()),
               hash(NRR.indices.tobytes()), tuple(hash(c.tobytes()) for _, c, _ in self.coupling))
        cache = getattr(problem, "_schur_ordering", None)
        if cache is None or cache[0] != key:
            cache = [key, self._ordering(NRR)]
            problem._schur_ordering = cache
        self._problem_cache = cache
        return cache[1]

    def _ordering(self, NRR) -> tuple[np.ndarray, int] | None:
        """The narrowest of the given, the reverse Cuthill–McKee and the
        Fiedler order of S's pattern, and its bandwidth, when the band is
        narrow enough to pay (a quarter of the reduced size).

        Ordered by parameter block (an exposure station's six unknowns stay
        together), on the block graph: a point couples every pair of its
        blocks, so that graph is Bᵀ B for the point–block incidence B — far
        smaller than the unknown-level pattern.
        """
        from scipy import sparse
        from scipy.sparse.csgraph import reverse_cuthill_mckee
        blk, nb = self._reduced_blocks
        coo = NRR.tocoo()
        inc = [sparse.csr_matrix((np.ones(c.size), (np.repeat(P, c.shape[1]), blk[c].ravel())),
                                 shape=(self.NEE_shape, nb)) for P, c, _ in self.coupling]
        pattern = sparse.csr_matrix((np.ones(coo.nnz), (blk[coo.row], blk[coo.col])), shape=(nb, nb))
        for B in inc:
            pattern = pattern + (B.T @ B)
        pattern = pattern.tocoo()
        pattern = sparse.csr_matrix((np.ones(pattern.nnz), (pattern.row, pattern.col)), shape=(nb, nb))
        pr, pc = pattern.nonzero()
        size = np.bincount(blk, minlength=nb)

        def bandwidth(order: np.ndarray) -> int:
            start = np.empty(nb, dtype=np.intp)
            start[order] = np.cumsum(size[order]) - size[order]
            hi, lo = np.where(start[pr] >= start[pc], pr, pc), np.where(start[pr] >= start[pc], pc, pr)
            return int(np.max(start[hi] + size[hi] - 1 - start[lo])) if pr.size else 0
        # The order the parameters were given in (a flight plan's, often)
        # competes with the two graph orderings.
        orders = [np.arange(nb, dtype=np.intp),
                  np.asarray(reverse_cuthill_mckee(pattern.astype(np.int8), symmetric_mode=True), dtype=np.intp)]
        fiedler = _spectral_order(pattern)
        if fiedler is not None:
            orders.append(fiedler)
        widths = [bandwidth(o) for o in orders]
        k = int(np.argmin(widths))
        if widths[k] > self.nR // 4:
            return None
        rank = np.empty(nb, dtype=np.intp)
        rank[orders[k]] = np.arange(nb)
        return np.argsort(rank[blk], kind="stable").astype(np.intp), widths[k]

    def _band_index(self) -> _BandIndex:
        """Band positions in the permuted order; cached with the ordering."""
        cache = self._problem_cache
        if len(cache) == 2:
            cache.append(_BandIndex(*self._band))
        return cache[2]

    def _reduce_band(self, NEE_inv: np.ndarray, lam: float) -> tuple[np.ndarray, list]:
        """Lower band storage of the permuted, equilibrated S, and the G_e.

        N_RR and every clique ``−N_eRᵀ N_ee⁻¹ N_eR`` are symmetric: only
        their lower triangles are scattered.
        """
        _, b = self._band
        index = self._band_index()
        coo = self.NRR.tocoo()
        d = 1.0 / self.dR
        Sb = np.zeros((b + 1) * self.nR)
        low = coo.row >= coo.col
        r, c = coo.row[low], coo.col[low]
        np.add.at(Sb, index.of(r, c), coo.data[low] * d[r] * d[c] * np.where(r == c, 1.0 + lam, 1.0))
        G = []
        for g, (P, cc, W) in enumerate(self.coupling):
            Gp = NEE_inv[P] @ W
            G.append((P, cc, Gp))
            flat, tri = index.lower(g, cc)
            # Chunks of about 2¹⁸ clique entries stay in cache (np.add.at is
            # as fast as np.bincount here and needs no index-sized temporaries).
            per = max(1, 2 ** 18 // cc.shape[1] ** 2)
            for i in range(0, P.size, per):
                dc = d[cc[i:i + per]][:, None, :]
                T = np.matmul(np.swapaxes(W[i:i + per] * -dc, 1, 2), Gp[i:i + per] * dc)
                np.add.at(Sb, flat[i:i + per].ravel(), T.reshape(T.shape[0], -1)[:, tri].ravel())
        return Sb.reshape(self.nR, b + 1).T, G  # LAPACK's lower band storage, in Fortran order

    def _reduce(self, NEE_inv: np.ndarray, NRR: np.ndarray) -> tuple[np.ndarray, list]:
        """S = N_RR − Σ N_eRᵀ N_ee⁻¹ N_eR, and G_e = N_ee⁻¹ N_eR per width group."""
        nR = self.nR
        S = NRR.copy()
        flat, vals, G = [], [], []
        for P, cols, W in self.coupling:
            Gp = NEE_inv[P] @ W
            G.append((P, cols, Gp))
            T = np.einsum("pkw,pkv->pwv", W, Gp)
            flat.append((cols[:, :, None] * nR + cols[:, None, :]).ravel())
            vals.append(T.ravel())
        if flat:
            S -= np.bincount(np.concatenate(flat), weights=np.concatenate(vals),
                             minlength=nR * nR).reshape(nR, nR)
        return 0.5 * (S + S.T), G

    def _factor(self, lam: float, strict: bool = False) -> None:
        """Reduce and factor for damping λ (cached for the last λ)."""
        import scipy.linalg as sl
        NEE, NRR = self.NEE, self.NRR
        if lam:
            k = NEE.shape[1]
            NEE = NEE + lam * np.einsum("nkk->nk", NEE)[:, :, None] * np.eye(k)
            NRR = NRR + lam * np.diag(np.diag(NRR)) if self._band is None else NRR
        with np.errstate(all="ignore"):
            NEE_inv = np.linalg.inv(NEE)
        if lam == 0.0:
            self._NEE_inv0 = NEE_inv
        tol = max(self.rcond ** 2, 100 * max(self.nR, 1) * np.finfo(float).eps)
        if self._band is not None and self._factor_band(NEE_inv, lam, tol):
            return
        if self._band is not None:  # not positive definite: the dense path diagnoses it
            NRR = self.NRR.toarray() + (lam * np.diag(self.NRR.diagonal()) if lam else 0.0)
        S, G = self._reduce(NEE_inv, NRR)
        if lam == 0.0:
            self._S_diag = np.diag(S).copy()
        d = 1.0 / self.dR
        Ss = S * d[:, None] * d[None, :]
        chol = None
        if self.nR > self.EIGH_LIMIT:
            try:
                chol = sl.cho_factor(Ss, lower=True, check_finite=False)
                piv = np.diag(chol[0]) ** 2
                if piv.min() <= tol:
                    chol = None
            except np.linalg.LinAlgError:
                chol = None
        if chol is None:
            w, V = np.linalg.eigh(Ss)
            if lam == 0.0:
                # Relative to the unit diagonal of the equilibrated N_RR, not
                # to the largest eigenvalue of S, which is itself rounding when
                # every reduced direction is free.
                small = w <= tol
                if small.any():
                    if strict:
                        vR = (V[:, small] * d[:, None]).T
                        full = np.zeros((vR.shape[0], self.rpos.size))
                        full[:, self.rpos >= 0] = (vR / d)[:, self.rpos[self.rpos >= 0]]
                        vE = np.zeros((vR.shape[0],) + self.bE.shape)
                        for P, cols, Gp in G:
                            vE[:, P] = -np.einsum("pkw,npw->npk", Gp, vR[:, cols])
                        vE *= self.dE
                        full[:, self.colE[self.freeE]] = vE[:, self.freeE]
                        raise _rank_error(_directions(full, self.labels), self.rcond)
                    self.deficient = True
                self.condition = float(np.sqrt(w[-1] / w[0])) if w[0] > 0 else float("inf")
                self.eig_max, self.eig_min = float(max(w[-1], 0.0)), float(max(w[0], 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                winv = np.where(w > 0.0, 1.0 / w, 0.0)
            self._solve = lambda b, V=V, winv=winv, d=d: d * (V @ (winv * (V.T @ (d * b))))
            self._inverse = lambda V=V, winv=winv, d=d: _DenseQ((V * winv) @ V.T * d[:, None] * d[None, :])
        else:
            if lam == 0.0:
                piv = np.diag(chol[0]) ** 2
                self.condition = float(np.sqrt(piv.max() / piv.min()))
                self.eig_max, self.eig_min = float(piv.max()), float(piv.min())
            self._solve = lambda b, chol=chol, d=d: d * sl.cho_solve(chol, d * b, check_finite=False)
            self._inverse = lambda chol=chol, d=d: _DenseQ(_cholesky_inverse(chol[0]) * d[:, None] * d[None, :])
        self._lam, self._G, self._NEE_inv, self._cov = lam, G, NEE_inv, None

    def _factor_band(self, NEE_inv: np.ndarray, lam: float, tol: float) -> bool:
        """Banded Cholesky of the reduced system; False if it is not (safely)
        positive definite, for the dense path to diagnose."""
        from scipy.linalg import cho_solve_banded, cholesky_banded
        Sb, G = self._reduce_band(NEE_inv, lam)
        S_diag = Sb[0].copy()  # the factor overwrites Sb
        try:
            cb = cholesky_banded(Sb, overwrite_ab=True, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return False
        piv = cb[0] ** 2
        if piv.min() <= tol:
            return False
        perm, d = self._band[0], 1.0 / self.dR
        if lam == 0.0:
            self._S_diag = np.empty(self.nR)
            self._S_diag[perm] = S_diag
            self._S_diag *= self.dR ** 2

        def solve(b: np.ndarray) -> np.ndarray:
            x = np.empty_like(b)
            x[perm] = cho_solve_banded((cb, True), (d * b)[perm], check_finite=False)
            return d * x
        if lam == 0.0:
            # Estimates from the Cholesky pivots (no eigendecomposition).
            self.condition = float(np.sqrt(piv.max() / piv.min()))
            self.eig_max, self.eig_min = float(piv.max()), float(piv.min())
        self._solve = solve
        self._inverse = lambda: _BandQ(cb, perm, d, self._band_index())
        self._lam, self._G, self._NEE_inv, self._cov = lam, G, NEE_inv, None
        return True

    def variance_lower_bound(self) -> np.ndarray:
        """A lower bound of diag N⁻¹, shape (n_unknowns,), at no cost beyond the
        reduction: ``1/S_ii`` for a reduced unknown, ``(N_ee⁻¹)_cc`` for a
        component of a point (the inverse of a positive definite matrix
        dominates the inverse of any of its diagonal blocks, and
        ``(S⁻¹)_ii ≥ 1/S_ii``)."""
        out = np.empty(self.rpos.size)
        isR = self.rpos >= 0
        out[isR] = 1.0 / self._S_diag[self.rpos[isR]]
        isE = self.epos[:, 0] >= 0
        out[isE] = self._NEE_inv0[self.epos[isE, 0], self.epos[isE, 1], self.epos[isE, 1]]
        return out

    def _NER_times(self, dR: np.ndarray) -> np.ndarray:
        """N_ER Δ_R per point, shape (nE, k)."""
        out = np.zeros(self.bE.shape)
        for P, cols, W in self.coupling:
            out[P] = np.einsum("pkw,pw->pk", W, dR[cols])
        return out

    def _NER_T_times(self, y: np.ndarray) -> np.ndarray:
        """N_ERᵀ y for y of shape (nE, k), shape (nR,)."""
        out = np.zeros(self.nR)
        for P, cols, W in self.coupling:
            out += np.bincount(cols.ravel(), weights=np.einsum("pkw,pk->pw", W, y[P]).ravel(), minlength=self.nR)
        return out

    def step(self, lam: float = 0.0) -> np.ndarray:
        if lam != self._lam:
            self._factor(lam)
        return self._back_substitute(self.bR, self.bE)

    def _back_substitute(self, bR: np.ndarray, bE: np.ndarray) -> np.ndarray:
        """Δ with ``N Δ = −b`` for b split into its reduced and point parts."""
        y = np.einsum("ekl,el->ek", self._NEE_inv, bE)
        dR = -self._solve(bR - self._NER_T_times(y))
        dE = -np.einsum("ekl,el->ek", self._NEE_inv, bE + self._NER_times(dR))
        dx = np.empty(self.rpos.size)
        dx[self.rpos >= 0] = dR[self.rpos[self.rpos >= 0]]
        dx[self.colE[self.freeE]] = dE[self.freeE]
        return dx

    def solve(self, v: np.ndarray) -> np.ndarray:
        """``N⁻¹ v`` for a vector over the unknowns (undamped)."""
        if self._lam != 0.0:
            self._factor(0.0)
        isR = self.rpos >= 0
        vR = np.empty(self.nR)
        vR[self.rpos[isR]] = v[isR]
        vE = np.zeros(self.bE.shape)
        vE[self.freeE] = v[self.colE[self.freeE]]
        return self._back_substitute(-vR, -vE)

    def predicted_reduction(self, dx: np.ndarray) -> float:
        dR = dx[self.rpos >= 0]
        dE = np.zeros(self.bE.shape)
        dE[self.freeE] = dx[self.colE[self.freeE]]
        NEEm = self.NEE * self.freeE[:, :, None] * self.freeE[:, None, :]
        quad = (np.einsum("ek,ekl,el->", dE, NEEm, dE) + 2.0 * float(np.sum(dE * self._NER_times(dR)))
                + dR @ self.NRR @ dR)
        lin = float(self.bR @ dR + np.sum(self.bE * dE))
        return -2.0 * lin - float(quad)

    def covariance(self) -> SchurCovariance:
        if self._lam != 0.0:
            self._factor(0.0)
        if getattr(self, "_cov", None) is None:
            NEE_inv = self._NEE_inv * self.freeE[:, :, None] * self.freeE[:, None, :]
            G = [(P, cols, Gp * self.freeE[P][:, :, None]) for P, cols, Gp in self._G]
            self._cov = SchurCovariance(self._inverse(), NEE_inv, G, self.rpos, self.epos)
        return self._cov


#: Largest problem for which a rank defect found by the reduced system is
#: confirmed on the dense Jacobian before it is reported.
DENSE_CHECK_LIMIT = 3000


def linear_system(problem: Problem, labels: list[str], rcond: float, strict: bool = True):
    """The system for the current values: Schur if the problem eliminates a set,
    the constrained dense system under inner constraints (:mod:`._datum`) or
    conditions (:mod:`._conditions`).

    Forming S = N_RR − N_RE N_EE⁻¹ N_ER cancels digits when the eliminated
    points are weakly observed, so a rank defect of S may be numerical only;
    for problems of moderate size the dense Jacobian then decides (and is
    used for this iteration when it finds full rank).
    """
    if problem.conditions and problem.eliminated is not None:
        from ..errors import SapgoError
        raise SapgoError("conditions between parameters are not supported with an eliminated (Schur) "
                         "parameter set")
    if problem.datum is not None or problem.conditions:
        if problem.eliminated is not None:
            from ._datum_schur import ConstrainedSchurSystem  # imports this module
            return ConstrainedSchurSystem(problem, labels, rcond, strict)
        from ._datum import ConstrainedDenseSystem  # imports this module
        return ConstrainedDenseSystem(problem, labels, rcond, strict)
    if problem.eliminated is None:
        return DenseSystem(problem, labels, rcond, strict)
    try:
        return SchurSystem(problem, labels, rcond, strict)
    except RankDeficiencyError:
        if problem.n_unknowns() > DENSE_CHECK_LIMIT:
            raise
        return DenseSystem(problem, labels, rcond, strict)
