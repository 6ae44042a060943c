"""Datum diagnosis: why the normal equations of a block are singular.

Image coordinates do not change when the whole block — every exposure
station, every ground point — is moved by a similarity transformation. The
seven generators of that motion (translations along X, Y, Z; rotations about
X, Y, Z; scale, the last four about the centroid) are evaluated on every
parameter: a point moves by ``t + ω × (X − X̄) + s (X − X̄)``, an exposure
station's position likewise, its attitude turns with the block (the change of
ω, φ, κ that turns M into ``(I + [ω]×) M``), cameras do not change. A
combination of generators that no observation sees and that moves no fixed
parameter is a free datum direction. Each is named in words, the centre of a
rotation or scale located ("about photo 1's exposure station", "about the line
through points 3 and 7"). What else is singular is found in the null space of
the Jacobian and named by the photos, points and cameras it moves.
"""

from __future__ import annotations

import re
from typing import Callable, Sequence

import numpy as np

from ..errors import DatumError, RankDeficiencyError
from ..geometry import rotation_matrix_derivatives
from ..lsq import Problem

GENERATORS = ("translation X", "translation Y", "translation Z",
              "rotation about X", "rotation about Y", "rotation about Z", "scale")
_AXES = "XYZ"
#: A generator combination is free when the Jacobian moves it by less than
#: this (columns and generators equilibrated to unit norm).
FREE_TOL = 1e-7
#: Largest problem whose full null space is computed densely.
DENSE_LIMIT = 3000


def _names(points: str | Sequence[str]) -> list[str]:
    return [points] if isinstance(points, str) else list(points)


def similarity_generators(problem: Problem, stations: str, points: str | Sequence[str], centre: np.ndarray
                          ) -> dict[str, np.ndarray]:
    """The seven generators on every parameter set, shape (n_blocks, size, 7) each.

    ``points`` names the ground-point set(s) (X, Y, Z first), ``stations``
    the exposure-station set (X_c, Y_c, Z_c, ω, φ, κ); other sets do not move.
    """
    out = {name: np.zeros(ps.values.shape + (7,)) for name, ps in problem.parameter_sets.items()}

    def positions(X: np.ndarray, g: np.ndarray) -> None:
        d = X - centre
        g[:, :3, :3] = np.eye(3)
        for a in range(3):
            g[:, :3, 3 + a] = np.cross(np.eye(3)[a], d)
        g[:, :3, 6] = d

    for name in _names(points):
        if name in out:
            positions(problem.parameter_sets[name].values[:, :3], out[name])
    if stations in out:
        st = problem.parameter_sets[stations].values
        g = out[stations]
        positions(st[:, :3], g)
        M, dM = rotation_matrix_derivatives(st[:, 3], st[:, 4], st[:, 5])
        A = dM.reshape(len(st), 3, 9).transpose(0, 2, 1)          # ∂vec(M)/∂(ω, φ, κ)
        Ainv = np.linalg.pinv(A)                                   # (n, 3, 9)
        for a in range(3):
            K = _skew(np.eye(3)[a])                                # [e_a]×
            g[:, 3:6, 3 + a] = np.einsum("nkq,nq->nk", Ainv, (K @ M).reshape(len(st), 9))
    return out


def jacobian_products(problem: Problem, vectors: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Whitened ``J v`` for q vectors given per set (n_blocks, size, q), over all
    components as given, and the Jacobian column norms of every component
    (fixed ones included), without forming J."""
    q = next(iter(vectors.values())).shape[2]
    norms = {name: np.zeros(ps.values.shape) for name, ps in problem.parameter_sets.items()}
    rows = []
    for g in problem.groups:
        n, m = g.observed.shape
        gathered = [problem.parameter_sets[s].values[idx] for s, idx in g.uses]
        _, jacs = g.model(*gathered)
        acc = np.zeros((n, m, q))
        for (s, idx), Jb in zip(g.uses, jacs):
            Jw = np.einsum("nij,njk->nik", g.whitener, np.asarray(Jb, dtype=float).reshape(n, m, -1))
            acc += np.einsum("nmk,nkq->nmq", Jw, vectors[s][idx])
            np.add.at(norms[s], idx, np.sum(Jw ** 2, axis=1))
        rows.append(acc.reshape(n * m, q))
    return np.vstack(rows) if rows else np.zeros((0, q)), {k: np.sqrt(v) for k, v in norms.items()}


def free_similarities(problem: Problem, stations: str, points: str | Sequence[str], centre: np.ndarray
                      ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Combinations of the seven generators that are free.

    Returns
    -------
    basis : ndarray, shape (d, 7)
        Orthonormal (in equilibrated terms) combinations, as coefficients of
        the physical generators (metres per unit translation, radians,
        unit scale).
    generators : dict of set to (n_blocks, size, 7)
    norms : dict of set to (n_blocks, size), Jacobian column norms
    """
    gens = similarity_generators(problem, stations, points, centre)
    free_only = {s: g * (~problem.parameter_sets[s].fixed)[:, :, None] for s, g in gens.items()}
    JG, norms = jacobian_products(problem, free_only)
    scale = {s: np.where(c > 0, c, 1.0) for s, c in norms.items()}
    fixed_rows = [(scale[s][:, :, None] * g)[problem.parameter_sets[s].fixed] for s, g in gens.items()]
    eq = np.concatenate([(scale[s][:, :, None] * g).reshape(-1, 7) for s, g in gens.items()])
    size = np.linalg.norm(eq, axis=0)
    use = size > 0
    Mx = np.vstack([JG] + fixed_rows)[:, use] / size[use]
    if Mx.shape[0] < Mx.shape[1]:
        Mx = np.vstack([Mx, np.zeros((Mx.shape[1] - Mx.shape[0], Mx.shape[1]))])
    _, s, Vt = np.linalg.svd(Mx, full_matrices=False)
    null = Vt[s < FREE_TOL]
    basis = np.zeros((null.shape[0], 7))
    basis[:, use] = null / size[use]
    return basis, gens, norms


def _orth(A: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """Orthonormal basis of the row space of A (rows of unit scale; absolute tolerance)."""
    if A.size == 0:
        return np.zeros((0, A.shape[-1]))
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    return Vt[s > tol]


def _null(A: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """Orthonormal basis (rows) of {a : A a = 0}, A of shape (r, k) with entries of unit scale."""
    k = A.shape[1]
    if A.shape[0] == 0 or k == 0:
        return np.eye(k)
    _, s, Vt = np.linalg.svd(A)
    s_full = np.zeros(k)
    s_full[:s.size] = s
    return Vt[s_full <= tol]


def _join(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _direction(u: np.ndarray) -> str:
    az = np.degrees(np.arctan2(u[0], u[1])) % 360.0
    el = np.degrees(np.arcsin(np.clip(u[2], -1, 1)))
    return f"azimuth {az:.1f}°, elevation {el:.1f}°"


def _positive(u: np.ndarray) -> np.ndarray:
    return u if u[np.argmax(np.abs(u))] > 0 else -u


class _Places:
    """Named positions in the block (exposure stations, points) to locate centres and axes."""

    def __init__(self, named: list[tuple[str, str, np.ndarray]], extent: float) -> None:
        self.kinds = [k for k, _, _ in named]
        self.ids = [i for _, i, _ in named]
        self.xyz = np.array([x for _, _, x in named], dtype=float).reshape(-1, 3)
        self.tol = 1e-6 * max(extent, 1.0)

    def _name(self, k: int) -> str:
        return f"photo {self.ids[k]}'s exposure station" if self.kinds[k] == "photo" else f"point {self.ids[k]}"

    def at(self, p: np.ndarray) -> str | None:
        if not len(self.xyz):
            return None
        d = np.linalg.norm(self.xyz - p, axis=1)
        k = int(np.argmin(d))
        return self._name(k) if d[k] <= self.tol else None

    def on_line(self, p: np.ndarray, u: np.ndarray) -> str | None:
        """Words for the line through p along u if it passes through two named places."""
        if not len(self.xyz):
            return None
        d = self.xyz - p
        dist = np.linalg.norm(d - np.outer(d @ u, u), axis=1)
        on = np.flatnonzero(dist <= self.tol)
        if on.size < 2:
            return None
        pts = [self.ids[k] for k in on if self.kinds[k] == "point"][:3]
        sts = [self._name(k) for k in on if self.kinds[k] == "photo"][:3]
        words = ([("points " if len(pts) > 1 else "point ") + _join(pts)] if pts else []) + sts
        return "the line through " + _join(words)


def describe_free(basis: np.ndarray, centre: np.ndarray, extent: float, places: _Places) -> list[str]:
    """Name the free datum subspace spanned by ``basis``.

    Rows of ``basis`` are (t, ω, s): a translation [m], a rotation vector
    [rad] and a scale change, rotation and scale about ``centre``.
    """
    if basis.shape[0] == 0:
        return []
    L = max(extent, 1.0)
    Bn = basis.copy()
    Bn[:, :3] /= L                                  # motions of comparable size
    Bn = _orth(Bn / np.linalg.norm(Bn, axis=1, keepdims=True))
    names: list[str] = []
    # Pure translations within the free subspace.
    a = _null(Bn[:, 3:].T)
    T = _orth(a @ Bn[:, :3]) if a.shape[0] else np.zeros((0, 3))
    dimT = T.shape[0]
    canon = [i for i in range(3) if np.linalg.norm(np.eye(3)[i] - T.T @ (T @ np.eye(3)[i])) < 1e-6]
    names += [f"translation {_AXES[i]}" for i in canon]
    E = np.eye(3)[canon]
    for u in (_orth(T - (T @ E.T) @ E) if dimT > len(canon) else []):
        names.append(f"translation along {_direction(_positive(u))}")
    # The rest: rotations and scale, modulo the free translations.
    tr = np.hstack([T, np.zeros((dimT, 4))])
    Q = _orth(Bn - (Bn @ tr.T) @ tr)
    if Q.shape[0] == 0:
        return names
    # Their centre p: for every element, t + ω×(p−X̄) + s(p−X̄) is a free translation.
    Pperp = np.eye(3) - T.T @ T
    A = np.vstack([Pperp @ (_skew(q[3:6]) + q[6] * np.eye(3)) for q in Q])
    b = np.concatenate([-Pperp @ q[:3] for q in Q])
    y, *_ = np.linalg.lstsq(A, b, rcond=None)
    if np.linalg.norm(A @ y - b) > 1e-6:
        return names + ["a combination of translation, rotation and scale"]
    p = centre + L * y
    matters = dimT < 3
    W = Q[:, 3:]
    S = _null(W[:, :3].T)                          # scale-only combinations
    R = _null(W[:, 3:4].T)                         # rotation-only combinations
    rot = _orth(R @ W[:, :3]) if R.shape[0] else np.zeros((0, 3))
    where = places.at(p) if matters else None
    centre_words = (where or f"X {p[0]:.3f}, Y {p[1]:.3f}, Z {p[2]:.3f}") if matters else None
    group: list[str] = []                          # rotations and scale about p
    if rot.shape[0] == 3:
        group += ["rotation about X", "rotation about Y", "rotation about Z"]
    elif rot.shape[0] == 2:
        n = np.cross(rot[0], rot[1])
        group.append(f"rotation about any axis normal to {_direction(_positive(n / np.linalg.norm(n)))}")
    elif rot.shape[0] == 1:
        u = _positive(rot[0])
        axis = next((_AXES[i] for i in range(3) if abs(u[i]) > 1 - 1e-9), None)
        line = places.on_line(p, u) if matters else None
        if line:
            names.append(f"rotation about {line}")
        else:
            group.append(f"rotation about {axis}" if axis else f"rotation about the axis at {_direction(u)}")
    if S.shape[0]:
        group.append("scale")
    if rot.shape[0] + S.shape[0] < Q.shape[0]:
        group.append("a combination of rotation and scale")
    if group and centre_words:
        group[-1] += f" ({'all ' if len(group) > 1 else ''}about {centre_words})"
    names += group
    return names


def _skew(w: np.ndarray) -> np.ndarray:
    """[w]×: ``_skew(w) @ v == w × v``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _hint(free: list[str]) -> str:
    tr = any(f.startswith(("translation", "rotation", "a combination")) for f in free)
    sc = any(f.startswith("scale") or "scale" in f for f in free)
    line = any("the line through" in f for f in free)
    if line and not sc and len(free) == 1:
        return "add a control point off that line"
    if tr and sc:
        return "add control points, or fix a photo and add ranges or station positions"
    if tr:
        return "add control points or fix a photo"
    return "add a camera range, station positions or control points"


def diagnose(problem: Problem, error: RankDeficiencyError, *, stations: str, points: str | Sequence[str],
             places: list[tuple[str, str, np.ndarray]],
             describe_block: Callable[[str, int, list[str]], str]) -> DatumError:
    """Explain a rank defect of a block.

    Parameters
    ----------
    problem : Problem
        At the values where the defect was found.
    error : RankDeficiencyError
        What the engine raised.
    stations : str
        Name of the exposure-station set.
    points : str or sequence of str
        Name(s) of the ground-point set(s).
    places : list of (kind, id, xyz)
        Named positions, kind ``"photo"`` (an exposure station) or ``"point"``,
        to locate centres of rotation and scale.
    describe_block : callable (set name, block index, component names) -> str
        Words for a parameter block that takes part in a non-datum direction.
    """
    xyz = [problem.parameter_sets[s].values[:, :3] for s in [stations] + _names(points)
           if s in problem.parameter_sets]
    allxyz = np.vstack(xyz) if xyz else np.zeros((1, 3))
    centre = allxyz.mean(axis=0)
    extent = float(np.max(np.linalg.norm(allxyz - centre, axis=1))) if len(allxyz) else 1.0
    basis, gens, norms = free_similarities(problem, stations, points, centre)
    free = describe_free(basis, centre, extent, _Places(places, extent))

    undetermined: list[str] = []
    index = problem.unknown_index()
    where = []  # (set, block, component) of every unknown, in unknown order
    for name, ps in problem.parameter_sets.items():
        b, c = np.nonzero(~ps.fixed)
        order = np.argsort(index[name][b, c])
        where += [(name, int(bb), int(cc)) for bb, cc in zip(b[order], c[order])]
    p = problem.n_unknowns()
    extra_dirs = 0
    # The engine counted the undetermined directions; when the free datum
    # directions account for all of them there is nothing else to find.
    if len(error.null_space) == basis.shape[0]:
        pass
    elif p <= DENSE_LIMIT:
        _, J = problem.linearize()
        colnorm = np.linalg.norm(J, axis=0)
        touched = colnorm > 0
        blocks: dict[tuple[str, int], set[int]] = {}
        for k in np.flatnonzero(~touched):
            s, b, c = where[k]
            blocks.setdefault((s, b), set()).add(c)
        JD = J[:, touched] / colnorm[touched]
        n, pt = JD.shape
        if n >= pt and pt:
            _, R = np.linalg.qr(JD)
            _, sv, Vt = np.linalg.svd(R)
        elif pt:
            _, sv, Vt = np.linalg.svd(JD, full_matrices=True)
        else:
            sv, Vt = np.zeros(0), np.zeros((0, 0))
        s_full = np.zeros(pt)
        s_full[:sv.size] = sv
        V0 = Vt[s_full <= 1e-12 * (s_full[0] if pt else 1.0)] if pt else np.zeros((0, 0))
        # The free datum directions in the same (equilibrated) coordinates.
        if basis.shape[0] and V0.shape[0]:
            cols = np.flatnonzero(touched)
            G = np.zeros((basis.shape[0], p))
            for k, (s, b, c) in enumerate(where):
                G[:, k] = (gens[s][b, c] @ basis.T) * colnorm[k]
            B = _orth(G[:, cols])
            Rest = V0 - (V0 @ B.T) @ B
        else:
            Rest = V0
        if Rest.shape[0]:
            _, sr, Wt = np.linalg.svd(Rest, full_matrices=False)
            dirs = Wt[sr > 0.5]
            cols = np.flatnonzero(touched)
            for v in dirs:
                big = np.abs(v).max()
                for j in np.flatnonzero(np.abs(v) >= 0.1 * big):
                    s, b, c = where[cols[j]]
                    blocks.setdefault((s, b), set()).add(c)
        for (s, b), comps in blocks.items():
            ps = problem.parameter_sets[s]
            undetermined.append(describe_block(s, b, [ps.components[c] for c in sorted(comps)]))
    else:
        # Too large for a dense null space: name the directions the engine
        # found within one block (a point not determined by its rays); count
        # the others beyond the datum.
        pos = {name: {i: k for k, i in enumerate(ps.ids)} for name, ps in problem.parameter_sets.items()}
        single: dict[tuple[str, int], set[str]] = {}
        other = 0
        for d in error.null_space:
            parsed = [re.match(r"^(.*)\[(.*)\]\.([^.]*)$", lab) for lab, _ in d]
            keys = {(m[1], m[2]) for m in parsed if m}
            if len(keys) == 1 and all(parsed):
                (set_name, bid), = keys
                if set_name in pos and bid in pos[set_name]:
                    single.setdefault((set_name, pos[set_name][bid]), set()).update(m[3] for m in parsed)
                    continue
            other += 1
        for (set_name, b), comps in single.items():
            order = problem.parameter_sets[set_name].components
            undetermined.append(describe_block(set_name, b, [c for c in order if c in comps]))
        extra_dirs = max(other - basis.shape[0], 0)

    parts = []
    if free:
        head = "the block has no datum" if basis.shape[0] == 7 else "the datum of the block is incomplete"
        parts.append(f"{head}: {_join(free)} {'is' if len(free) == 1 else 'are'} free ({_hint(free)})")
    if undetermined:
        parts.append(("also not determined: " if free else "the normal equations are singular: not determined: ")
                     + "; ".join(undetermined))
    if extra_dirs:
        parts.append(f"{extra_dirs} further undetermined direction(s) (the engine reports: {error})")
    if not parts:
        parts.append(str(error))
    return DatumError("; ".join(parts), error.null_space, free, undetermined)
