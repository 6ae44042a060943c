"""Inner constraints: the minimum-trace (free-network) datum.

A network of points observed only by distances, angles, directions or height
differences does not fix its own position, orientation or (angles only) scale:
the normal equations have a *datum defect* ``d``, spanned by the similarity
transformations the observations are blind to. Instead of fixing some
coordinates, the inner constraints

    Gᵀ (x − x_ref) = 0

choose, among all least-squares solutions, the one whose selected points
(all points of the set by default) move least from their reference (the
approximate) coordinates: ``‖x_sel − x_ref,sel‖`` minimal. ``G`` holds one
column per datum parameter — translations along the coordinate axes,
rotations, optionally the scale — evaluated at the current coordinates and
restricted to the selected points (rows of other unknowns, including
orientation unknowns of direction sets, are zero). Its covariance is the
*minimum-trace* one: of all datum choices, the trace of the selected points'
covariance is least (Pope 1971; Illner 1985; the S-transformation onto the
selected points).

The columns must be exactly the network's datum defect: a similarity the
observations do determine (the scale of a network with distances, the
rotation of one with an azimuth) would be a real constraint and distort the
adjustment. The dense solver checks this and refuses otherwise.

Solving. With the unknowns equilibrated as ``Δ = D δ``, the constraints read
``(D G)ᵀ δ = c``. A QR factorisation ``D G = [Y Z] [R; 0]`` splits δ into a
particular part ``δ_p = Y R⁻ᵀ c`` and the free part ``Z z``; ``z`` solves the
full-rank least-squares problem ``min ‖r + J D (δ_p + Z z)‖``. This is the
bordered normal system ``[[N, G], [Gᵀ, 0]]`` solved without forming N, and the
covariance ``D Z (Zᵀ D N D Z)⁻¹ Zᵀ D`` is the upper-left block of the bordered
inverse.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..errors import SapgoError
from ._linear import DenseSystem, _directions, _rank_error

if TYPE_CHECKING:  # pragma: no cover
    from ._problem import Problem

_AXES = "XYZ"


@dataclass
class InnerConstraints:
    """Minimum-trace datum over the selected points of one parameter set.

    Attributes
    ----------
    set_name : str
        The point set.
    components : tuple of int
        Which components of each block are the coordinates (1, 2 or 3 of
        them: heights, plane X, Y, or X, Y, Z), in axis order.
    points : ndarray of int
        Blocks whose corrections are minimised (the datum points).
    translation : tuple of int
        Coordinate axes (positions within ``components``) along which the
        network may translate.
    rotation : tuple of int
        Rotation axes: in 2-D ``(2,)`` (about the vertical) or none; in 3-D any
        of 0, 1, 2 (about X, Y, Z).
    scale : bool
        Whether the scale is a datum parameter (networks without distances).
    reference : ndarray, shape (len(points), len(components))
        Reference coordinates ``x_ref`` of the datum points.
    """

    set_name: str
    components: tuple[int, ...]
    points: np.ndarray
    translation: tuple[int, ...]
    rotation: tuple[int, ...]
    scale: bool
    reference: np.ndarray = field(repr=False)

    @property
    def n_constraints(self) -> int:
        return len(self.translation) + len(self.rotation) + int(self.scale)

    def names(self) -> list[str]:
        """One label per constraint, e.g. ``["translation X", "rotation Z"]``."""
        dim = len(self.components)
        out = [f"translation {_AXES[a] if dim > 1 else 'H'}" for a in self.translation]
        out += [f"rotation about {_AXES[a]}" for a in self.rotation]
        return out + (["scale"] if self.scale else [])

    def basis(self, coords: np.ndarray) -> np.ndarray:
        """Datum directions at the datum points, shape (len(points), dim, d).

        Columns: unit translations; rotations ``ω × (x − x̄)`` and the scale
        ``x − x̄`` about the centroid, divided by the RMS distance from it so
        that every column has unit size per point.
        """
        n, dim = coords.shape
        cols = []
        for a in self.translation:
            t = np.zeros((n, dim))
            t[:, a] = 1.0
            cols.append(t)
        r = coords - coords.mean(axis=0)
        rho = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
        rho = rho if rho > 0 else 1.0
        for a in self.rotation:
            w = np.zeros(3)
            w[a] = 1.0
            r3 = np.zeros((n, 3))
            r3[:, :dim] = r
            cols.append(np.cross(w, r3)[:, :dim] / rho)
        if self.scale:
            cols.append(r / rho)
        return np.stack(cols, axis=-1) if cols else np.zeros((n, dim, 0))

    def matrix(self, problem: "Problem") -> tuple[np.ndarray, np.ndarray]:
        """Constraint matrix and right-hand side for the current values.

        Returns
        -------
        G : ndarray, shape (n_unknowns, d)
            Datum directions over the unknowns (zero outside the free
            components of the datum points), in the parameters' own units.
        c : ndarray, shape (d,)
            ``−Gᵀ (x − x_ref)``: the correction Δ must satisfy ``Gᵀ Δ = c`` for
            the corrected values to meet the constraints.
        """
        ps = problem.parameter_sets[self.set_name]
        comp = np.asarray(self.components, dtype=np.intp)
        coords = ps.values[np.ix_(self.points, comp)]
        B = self.basis(coords)                                   # (n, dim, d)
        cols = problem.unknown_index()[self.set_name][np.ix_(self.points, comp)]
        free = cols >= 0
        G = np.zeros((problem.n_unknowns(), B.shape[2]))
        G[cols[free]] = B[free]
        diff = (coords - self.reference)[free]
        c = -(B[free].T @ diff) if diff.size else np.zeros(B.shape[2])
        return G, c


def make_inner_constraints(problem: "Problem", set_name: str, *, components: Sequence[int] | None = None,
                           points: Sequence[int] | Sequence[str] | None = None,
                           translation: bool | Sequence[int] = True,
                           rotation: bool | Sequence[int] = True, scale: bool = False,
                           reference: np.ndarray | None = None) -> InnerConstraints:
    """Validate the arguments of :meth:`Problem.set_inner_constraints`."""
    if set_name not in problem.parameter_sets:
        raise ValueError(f"unknown parameter set '{set_name}'")
    ps = problem.parameter_sets[set_name]
    comp = tuple(range(min(ps.size, 3))) if components is None else tuple(int(c) for c in components)
    dim = len(comp)
    if not 1 <= dim <= 3 or len(set(comp)) != dim or min(comp) < 0 or max(comp) >= ps.size:
        raise ValueError(f"components must be 1 to 3 distinct components of '{set_name}', got {components!r}")
    if points is None:
        idx = np.arange(ps.values.shape[0])
    else:
        pos = {pid: i for i, pid in enumerate(ps.ids)}
        try:
            idx = np.array([pos[p] if isinstance(p, str) else int(p) for p in points], dtype=np.intp)
        except KeyError as e:
            raise ValueError(f"inner constraints: no block {e.args[0]!r} in set '{set_name}'") from None
        if idx.size == 0 or idx.min() < 0 or idx.max() >= ps.values.shape[0] or np.unique(idx).size != idx.size:
            raise ValueError("inner constraints: points must be distinct blocks of the set")
    trans = tuple(range(dim)) if translation is True else () if translation is False else tuple(translation)
    if dim == 1:
        default_rot: tuple[int, ...] = ()
    elif dim == 2:
        default_rot = (2,)
    else:
        default_rot = (0, 1, 2)
    rot = default_rot if rotation is True else () if rotation is False else tuple(rotation)
    if any(a not in range(dim) for a in trans):
        raise ValueError(f"translation axes must be among 0..{dim - 1}, got {translation!r}")
    if dim == 1 and rot or dim == 2 and rot not in ((), (2,)) or any(a not in (0, 1, 2) for a in rot):
        raise ValueError(f"rotation axes {rotation!r} do not fit {dim}-D coordinates")
    ref = (ps.values[np.ix_(idx, comp)].copy() if reference is None
           else np.asarray(reference, dtype=float).reshape(idx.size, dim).copy())
    ic = InnerConstraints(set_name, comp, idx, trans, rot, bool(scale), ref)
    if ic.n_constraints == 0:
        raise ValueError("inner constraints: no datum parameter selected")
    return ic


class ConstrainedDenseSystem(DenseSystem):
    """:class:`~sapgo.lsq._linear.DenseSystem` under inner constraints and/or
    hard conditions (:mod:`._conditions`, further rows of ``Gᵀ``).

    The correction is ``Δ = D (δ_p + Z z)`` (see the module text); the SVD is
    that of ``J D Z``, and ``Vt`` is stored as ``V_zᵀ Zᵀ`` so that the inherited
    covariance ``D V S⁻² Vᵀ D`` is the constrained (minimum-trace) one.

    Built strictly, it checks that the constraints are exactly the datum
    defect: the equilibrated Jacobian must have as many negligible singular
    values (below ``rcond`` times the largest) as there are datum constraints,
    and ``J D Z`` none.
    """

    def __init__(self, problem: "Problem", labels: list[str], rcond: float, strict: bool = True) -> None:
        if not self._linearize(problem, labels, strict):
            return
        J = self.J
        datum = problem.datum
        conditions = problem.conditions
        assert datum is not None or conditions
        n, p = J.shape
        JD = J * self.D
        if datum is not None:
            G, c = datum.matrix(problem)
            Gt = G * self.D[:, None]
        else:
            Gt, c = np.zeros((p, 0)), np.zeros(0)
        d_datum = Gt.shape[1]
        if conditions:
            # Conditions (restrictions) are further rows of the same constraint
            # system; each is scaled to a unit column in the equilibrated
            # unknowns, which leaves the condition itself unchanged.
            index = problem.unknown_index()
            rows = [cond.row(problem, index) for cond in conditions]
            A = np.stack([a for a, _ in rows], axis=1) * self.D[:, None]
            ca = np.array([cc for _, cc in rows])
            norms = np.linalg.norm(A, axis=0)
            if not np.all(norms > 0):
                bad = [cond.name for cond, nm in zip(conditions, norms) if not nm > 0]
                raise SapgoError(f"condition(s) {', '.join(bad)} read no unknown (every parameter they "
                                 "involve is fixed, or their gradient vanishes there)")
            Gt = np.hstack([Gt, A / norms])
            c = np.concatenate([c, ca / norms])
        d = Gt.shape[1]
        Qg, Rg = np.linalg.qr(Gt, mode="complete")
        Rg = Rg[:d]
        rdiag = np.abs(np.diag(Rg))
        if d > p or not np.all(rdiag > 1e-10 * max(rdiag.max(initial=0.0), 1e-300)):
            if not conditions:
                raise SapgoError(f"inner constraints on '{datum.set_name}' are linearly dependent "
                                 f"({', '.join(datum.names())}): too few datum points or free components")
            names = (datum.names() if datum is not None else []) + [cond.name for cond in conditions]
            raise SapgoError(f"the constraints are linearly dependent ({', '.join(names)}): a condition "
                             "repeats another or the datum, or there are more constraints than unknowns")
        Y, Z = Qg[:, :d], Qg[:, d:]
        dp = Y @ np.linalg.solve(Rg.T, c)
        r_eff = self.r + JD @ dp
        # One QR of the tall Jacobian serves everything: J D = Q R, so
        # J D Z = Q (R Z) and Uᵀ r = (SVD of R Z)ᵀ Qᵀ r; Q is never formed.
        if n > p:
            from scipy.linalg import qr_multiply
            qtr, RJ = qr_multiply(JD, r_eff, mode="right")
        else:
            qtr, RJ = r_eff, JD
        if strict and p:
            s_all = np.zeros(p)
            sv = np.linalg.svd(RJ, compute_uv=False)
            s_all[:sv.size] = sv
            n_defect = int(np.sum(s_all <= rcond * s_all[0]))
            # Only the datum constraints must be undetermined directions; the
            # conditions carry information (they may also remove a defect).
            if datum is not None and n_defect < d_datum:
                raise SapgoError(
                    f"the inner constraints ({', '.join(datum.names())}) are not the datum defect of the "
                    f"network: it has {n_defect} undetermined direction(s), the constraints remove {d_datum}; "
                    "drop the datum parameters the observations determine (the scale when distances are "
                    "observed, the rotation when azimuths are)")
        q = p - d
        U, s, Vt = np.linalg.svd(RJ @ Z, full_matrices=True)
        s_full = np.zeros(q)
        s_full[:s.size] = s
        small = s_full <= rcond * (s_full[0] if q else 0.0)
        if np.any(small) and strict:
            raise _rank_error(_directions(Vt[small] @ Z.T, labels), rcond)
        self.deficient |= bool(np.any(small))
        self._g = (U.T @ qtr)[:s.size]
        self.s = s
        self.Vt = Vt[:s.size] @ Z.T
        self.condition = float(s[0] / s[-1]) if s.size and s[-1] > 0 else float("inf")
        self.eig_max = float(s[0] ** 2) if s.size else 0.0
        self.eig_min = float(s[-1] ** 2) if s.size else 0.0
        self._dp = dp

    def step(self, lam: float = 0.0) -> np.ndarray:
        """Correction of the constrained problem, ``Gᵀ Δ = c`` exactly."""
        g = self._g
        with np.errstate(divide="ignore", invalid="ignore"):
            coef = np.where(self.s > 0, g / self.s, 0.0) if lam == 0.0 else self.s * g / (self.s ** 2 + lam)
        return self.D * (self._dp - self.Vt.T @ coef)
