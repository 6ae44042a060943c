"""Parameters and observations of a weighted least-squares problem.

The problem is Eq. (2.29) of Wong (1974): ``V + B Δ = ε`` with weights
``W = σ0² Σ⁻¹``. Parameters come in *sets* of equal-sized blocks (all exposure
stations, all ground points, the seven THREED parameters); observations come in
*groups* whose members each touch one block of some sets. Everything is held as
arrays so that a group's model is evaluated once, vectorised over its members.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from ._conditions import Condition
    from ._datum import InnerConstraints

#: A group's model: given, for every set the group uses, the gathered block
#: values (shape ``(n, k_s)``), return the predicted observations ``(n, m)`` and
#: the Jacobian of the prediction with respect to each gathered block
#: ``(n, m, k_s)``, in the same order.
Model = Callable[..., tuple[np.ndarray, Sequence[np.ndarray]]]


@dataclass
class ParameterSet:
    """A family of parameter blocks of equal size.

    Attributes
    ----------
    name : str
        Name of the set, e.g. ``"ground"``.
    values : ndarray, shape (n_blocks, size)
        Current (initially: approximate) values.
    ids : list of str
        One label per block (point id, photo id).
    components : tuple of str
        One label per component (``"X", "Y", "Z"``).
    fixed : ndarray of bool, shape (n_blocks, size)
        Components held at their values (not unknowns).
    """

    name: str
    values: np.ndarray
    ids: list[str]
    components: tuple[str, ...]
    fixed: np.ndarray

    @property
    def size(self) -> int:
        return self.values.shape[1]

    def labels(self) -> list[str]:
        """``"name[id].component"`` for every element, in C order."""
        return [f"{self.name}[{i}].{c}" for i in self.ids for c in self.components]


@dataclass
class ObservationGroup:
    """Observations of one type, each touching one block of some parameter sets.

    The residual of member ``i`` is ``v_i = f_i(x) − l_i`` (computed minus
    observed), weighted with the inverse of its covariance ``Σ_i``.

    Attributes
    ----------
    name : str
        Name of the group, used in reports (e.g. ``"model coordinates"``).
    observed : ndarray, shape (n, m)
        Observed values ``l``.
    covariance : ndarray, shape (n, m, m)
        Covariance of each member's m observed components, in the units of
        ``observed`` squared. Must be symmetric positive definite.
    uses : list of (str, ndarray of int, shape (n,))
        For each parameter set the model reads, the block of that set each
        member touches.
    model : callable
        See :data:`Model`.
    ids : list of str
        One label per member.
    components : tuple of str
        One label per observed component.
    """

    name: str
    observed: np.ndarray
    covariance: np.ndarray
    uses: list[tuple[str, np.ndarray]]
    model: Model
    ids: list[str]
    components: tuple[str, ...]
    _whitener: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        obs = np.asarray(self.observed, dtype=float)
        # A 1-D array is n scalar observations, not one observation of n components.
        self.observed = obs.reshape(-1, 1) if obs.ndim == 1 else np.atleast_2d(obs)
        n, m = self.observed.shape
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (n, m, m):
            raise ValueError(f"{self.name}: covariance has shape {cov.shape}, expected {(n, m, m)}")
        self.covariance = cov
        self.uses = [(s, np.asarray(idx, dtype=np.intp).reshape(n)) for s, idx in self.uses]
        if len(self.ids) != n:
            raise ValueError(f"{self.name}: {len(self.ids)} ids for {n} observations")
        if len(self.components) != m:
            raise ValueError(f"{self.name}: {len(self.components)} component names for {m} components")
        self._whitener = whitener(cov, what=self.name, ids=self.ids)

    @property
    def whitener(self) -> np.ndarray:
        """``L⁻¹`` per member, with ``Σ_i = L Lᵀ``: ``L⁻¹ v`` has unit covariance."""
        assert self._whitener is not None
        return self._whitener

    def scaled(self, factor: float) -> "ObservationGroup":
        """The same group with every covariance multiplied by ``factor`` (> 0):
        a variance component, σ scaled by ``√factor``."""
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"{self.name}: a covariance factor must be positive and finite, got {factor!r}")
        g = ObservationGroup.__new__(ObservationGroup)
        g.__dict__.update(self.__dict__)
        g.covariance = self.covariance * factor
        g._whitener = self.whitener / np.sqrt(factor)
        return g

    def subset(self, keep: np.ndarray, values: "dict[str, np.ndarray]") -> "ObservationGroup":
        """The group without some members (``keep``: boolean mask or indices).

        Models may hold per-member data (instrument heights, image ids), so
        the subset's model evaluates the original one on all members — the
        dropped ones at their blocks' ``values`` (parameter set name → block
        values, e.g. the adjusted ones) — and returns the kept rows: exact for
        the kept members whatever the dropped ones' blocks are.
        """
        n = self.observed.shape[0]
        keep = np.asarray(keep)
        mask = keep.reshape(n).astype(bool) if keep.dtype == bool else np.isin(np.arange(n), keep)
        if mask.all():
            return self
        rows = np.flatnonzero(mask)
        original = self.model
        frozen = [np.array(values[s][idx], dtype=float) for s, idx in self.uses]

        def model(*gathered: np.ndarray):
            full = []
            for f, x in zip(frozen, gathered):
                f = f.copy()
                f[rows] = x
                full.append(f)
            pred, jacs = original(*full)
            return np.asarray(pred)[rows], [np.asarray(j)[rows] for j in jacs]

        return ObservationGroup(name=self.name, observed=self.observed[rows], covariance=self.covariance[rows],
                                uses=[(s, idx[rows]) for s, idx in self.uses], model=model,
                                ids=[self.ids[i] for i in rows], components=self.components)


def whitener(cov: np.ndarray, what: str = "covariance", ids: Sequence[str] | None = None) -> np.ndarray:
    """Inverse Cholesky factors of a stack of covariance matrices.

    Parameters
    ----------
    cov : ndarray, shape (n, m, m)

    Returns
    -------
    ndarray, shape (n, m, m)
        ``L⁻¹`` with ``cov[i] = L Lᵀ``; an empty stack (a group of no
        members, or of members with no components) gives an empty array of
        the same shape.

    Raises
    ------
    InputError
        If a matrix is not symmetric positive definite; names the first one.
    """
    cov = np.asarray(cov, dtype=float)
    n, m, _ = cov.shape
    if cov.size == 0:
        # Nothing to factor (and ``reshape(0, -1)`` cannot infer a size).
        return np.zeros(cov.shape)
    bad = ~np.all(np.isfinite(cov.reshape(n, -1)), axis=1)
    # Symmetry to rounding, judged on each matrix's own scale.
    scale = np.abs(np.diagonal(cov, axis1=1, axis2=2)).max(axis=1, initial=0.0)
    with np.errstate(invalid="ignore"):
        asym = ~(np.abs(cov - np.swapaxes(cov, 1, 2)).reshape(n, -1).max(axis=1, initial=0.0) <= 1e-10 * scale)
    L = None
    if not (bad.any() or asym.any()):
        try:
            L = np.linalg.cholesky(0.5 * (cov + np.swapaxes(cov, 1, 2)))
        except np.linalg.LinAlgError:
            pass
    if L is None:
        # The Cholesky of a stack fails as a whole; find the culprit with eigvalsh.
        eig = np.full((n, m), np.nan)
        eig[~bad] = np.linalg.eigvalsh(cov[~bad])
        notpd = bad | asym | ~(eig.min(axis=1) > 0.0)
        i = int(np.flatnonzero(notpd)[0]) if notpd.any() else int(np.argmin(eig.min(axis=1)))
        label = ids[i] if ids is not None else str(i)
        why = ("has non-finite entries" if bad[i] else "is not symmetric" if asym[i]
               else f"is not positive definite (smallest eigenvalue {eig[i].min():.3g})")
        raise InputError(f"{what}: the covariance of '{label}' {why}")
    eye = np.broadcast_to(np.eye(m), cov.shape)
    return np.linalg.solve(L, eye)


class Problem:
    """A weighted nonlinear least-squares problem.

    Parameters
    ----------
    sigma0 : float
        A priori standard error of unit weight σ0, in the units the
        observations' covariances are scaled to (``W = σ0² Σ⁻¹``). The
        computed σ0 (``m0``) is reported in the same units.
    """

    def __init__(self, sigma0: float = 1.0) -> None:
        if not (np.isfinite(sigma0) and sigma0 > 0):
            raise InputError(f"a priori sigma0 must be positive, got {sigma0!r}")
        self.sigma0 = float(sigma0)
        self.parameter_sets: dict[str, ParameterSet] = {}
        self.groups: list[ObservationGroup] = []
        #: Name of the parameter set eliminated by Schur reduction, if any.
        self.eliminated: str | None = None
        #: Inner constraints (free-network datum), if any; see :meth:`set_inner_constraints`.
        self.datum: "InnerConstraints | None" = None
        #: Hard conditions between parameters; see :meth:`add_condition`.
        self.conditions: "list[Condition]" = []

    # -- building -----------------------------------------------------------
    def add_parameters(self, name: str, values: np.ndarray, *, ids: Sequence[str] | None = None,
                       components: Sequence[str] | None = None,
                       fixed: np.ndarray | bool = False, eliminate: bool = False) -> ParameterSet:
        """Add a set of parameter blocks; ``values`` has shape (n_blocks, size).

        ``eliminate=True`` marks a point-like set (many small blocks, each
        observation member touching at most one of them): its blocks are
        eliminated from the normal equations by Brown's reduction, so the cost
        grows linearly with the number of blocks. Blocks that some member
        touches twice (a distance between two points) stay among the reduced
        unknowns. At most one set per problem.
        """
        if name in self.parameter_sets:
            raise ValueError(f"parameter set '{name}' already exists")
        if eliminate:
            if self.eliminated is not None:
                raise ValueError(f"set '{self.eliminated}' is already eliminated; only one set can be")
            self.eliminated = name
        values = np.atleast_2d(np.array(values, dtype=float))
        n, k = values.shape
        ids = [str(i) for i in (ids if ids is not None else range(n))]
        components = tuple(components if components is not None else (str(j) for j in range(k)))
        fixed_arr = np.broadcast_to(np.asarray(fixed, dtype=bool), (n, k)).copy()
        ps = ParameterSet(name, values, ids, components, fixed_arr)
        self.parameter_sets[name] = ps
        return ps

    def add_observations(self, group: ObservationGroup) -> ObservationGroup:
        if any(g.name == group.name for g in self.groups):
            raise ValueError(f"observation group '{group.name}' already exists")
        for s, idx in group.uses:
            if s not in self.parameter_sets:
                raise ValueError(f"{group.name}: unknown parameter set '{s}'")
            nb = self.parameter_sets[s].values.shape[0]
            if idx.size and (idx.min() < 0 or idx.max() >= nb):
                raise ValueError(f"{group.name}: block index out of range for set '{s}'")
        self.groups.append(group)
        return group

    def add_prior(self, set_name: str, index: Sequence[int] | np.ndarray, value: np.ndarray,
                  covariance: np.ndarray, *, components: Sequence[int] | None = None,
                  name: str | None = None, ids: Sequence[str] | None = None) -> ObservationGroup:
        """Weight blocks of a set towards measured values (Eqs. 2.26, 4.4, 4.5).

        Parameters
        ----------
        set_name : str
        index : array of int, shape (n,)
            Blocks observed.
        value : ndarray, shape (n, c)
            Measured values (superscript ``oo`` in the seeds) of the ``c``
            observed components.
        covariance : ndarray, shape (n, c, c)
        components : sequence of int, optional
            Which components of each block are observed (default: all).
        """
        ps = self.parameter_sets[set_name]
        comp = np.arange(ps.size) if components is None else np.asarray(components, dtype=np.intp)
        index = np.asarray(index, dtype=np.intp).reshape(-1)
        value = np.asarray(value, dtype=float).reshape(index.size, comp.size)
        n, c = value.shape
        select = np.zeros((c, ps.size))
        select[np.arange(c), comp] = 1.0
        jac = np.broadcast_to(select, (n, c, ps.size))

        def identity(x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
            return x[:, comp], [jac]

        return self.add_observations(ObservationGroup(
            name=name or f"prior {set_name}", observed=value, covariance=covariance,
            uses=[(set_name, index)], model=identity,
            ids=list(ids) if ids is not None else [ps.ids[i] for i in index],
            components=tuple(ps.components[j] for j in comp)))

    def set_inner_constraints(self, set_name: str, *, components: Sequence[int] | None = None,
                              points: Sequence[int] | Sequence[str] | None = None,
                              translation: bool | Sequence[int] = True,
                              rotation: bool | Sequence[int] = True, scale: bool = False,
                              reference: np.ndarray | None = None) -> "InnerConstraints":
        """Define the datum by inner constraints (a free network, minimum trace).

        The adjusted coordinates of the datum points are those, among all
        least-squares solutions, closest to the reference coordinates (by
        default the values at the time of this call: the approximations), and
        the covariance is the minimum-trace one over the datum points. See
        :mod:`sapgo.lsq._datum`. The redundancy grows by the number of
        constraints. With an eliminated set, constrain that set (the
        S-transformation of :mod:`sapgo.lsq._datum_schur`).

        Parameters
        ----------
        set_name : str
            The point set.
        components : sequence of int, optional
            Coordinate components of the blocks, in axis order (default the
            first min(size, 3)): ``(0,)`` for heights, ``(0, 1)`` for plane
            X, Y, ``(0, 1, 2)`` for X, Y, Z.
        points : sequence of int or str, optional
            Datum points, by block index or id (default all blocks).
        translation : bool or sequence of int
            Axes (positions within ``components``) of the translation defect;
            True: all.
        rotation : bool or sequence of int
            Rotation defect: True is the rotation about the vertical in 2-D and
            all three in 3-D; or axes among 0, 1, 2 (X, Y, Z), e.g. ``(2,)``
            for a 3-D network whose zenith angles fix the vertical; none for
            1-D.
        scale : bool
            Whether the scale is undetermined (no distances observed).
        reference : ndarray, shape (n_points, len(components)), optional
            Reference coordinates (default the current values).

        Raises
        ------
        ValueError
            For an unknown set, components or points. Whether the constraints
            are the network's datum defect is checked when solving.
        """
        from ._datum import make_inner_constraints

        self.datum = make_inner_constraints(self, set_name, components=components, points=points,
                                            translation=translation, rotation=rotation, scale=scale,
                                            reference=reference)
        return self.datum

    def add_condition(self, condition: "Condition") -> "Condition":
        """Add a hard condition ``g(p) = 0`` (a restriction between
        parameters, :class:`sapgo.lsq.Condition`). It holds exactly at the
        solution, the covariance is that of the constrained estimate, and the
        redundancy grows by one. Not with an eliminated (Schur) set."""
        for s, b, c in condition.parameters:
            if s not in self.parameter_sets:
                raise ValueError(f"{condition.name}: unknown parameter set '{s}'")
            ps = self.parameter_sets[s]
            if not (0 <= b < ps.values.shape[0] and 0 <= c < ps.size):
                raise ValueError(f"{condition.name}: parameter ({s}, {b}, {c}) out of range")
        self.conditions.append(condition)
        return condition

    def n_constraints(self) -> int:
        """Number of datum constraints and conditions (each adds one to the redundancy)."""
        return (0 if self.datum is None else self.datum.n_constraints) + len(self.conditions)

    def copy(self, groups: Sequence[ObservationGroup] | None = None) -> "Problem":
        """An independent copy (own parameter values) with the same datum and
        elimination, and ``groups`` instead of this problem's if given (e.g.
        :meth:`ObservationGroup.scaled` or :meth:`ObservationGroup.subset`
        of them). Solving the copy leaves this problem untouched."""
        p = Problem(self.sigma0)
        for name, ps in self.parameter_sets.items():
            p.parameter_sets[name] = ParameterSet(ps.name, ps.values.copy(), list(ps.ids), ps.components,
                                                  ps.fixed.copy())
        p.eliminated, p.datum = self.eliminated, self.datum
        p.conditions = list(self.conditions)
        for g in (self.groups if groups is None else groups):
            p.add_observations(g)
        return p

    # -- the unknown vector -------------------------------------------------
    def unknown_index(self) -> dict[str, np.ndarray]:
        """Column of every free parameter in the unknown vector, −1 if fixed."""
        out, col = {}, 0
        for name, ps in self.parameter_sets.items():
            idx = np.full(ps.values.shape, -1, dtype=np.intp)
            free = ~ps.fixed
            nfree = int(free.sum())
            idx[free] = np.arange(col, col + nfree)
            col += nfree
            out[name] = idx
        return out

    def n_unknowns(self) -> int:
        return sum(int((~ps.fixed).sum()) for ps in self.parameter_sets.values())

    def n_observations(self) -> int:
        return sum(g.observed.size for g in self.groups)

    def unknown_labels(self) -> list[str]:
        labels = []
        for ps in self.parameter_sets.values():
            lab = np.array(ps.labels(), dtype=object).reshape(ps.values.shape)
            labels.extend(lab[~ps.fixed].tolist())
        return labels

    def get_vector(self) -> np.ndarray:
        return np.concatenate([ps.values[~ps.fixed] for ps in self.parameter_sets.values()]
                              or [np.zeros(0)])

    def set_vector(self, x: np.ndarray) -> None:
        col = 0
        for ps in self.parameter_sets.values():
            free = ~ps.fixed
            nfree = int(free.sum())
            ps.values[free] = x[col:col + nfree]
            col += nfree

    # -- evaluation ---------------------------------------------------------
    def linearize(self, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Whitened residuals and Jacobian at the current values.

        Returns
        -------
        r : ndarray, shape (n_obs,)
            ``L⁻¹ (f(x) − l)`` stacked over groups and members.
        J : ndarray, shape (n_obs, n_unknowns) or None
            ``L⁻¹ ∂f/∂x`` over the free parameters (dense).
        """
        index = self.unknown_index()
        n_obs, n_unk = self.n_observations(), self.n_unknowns()
        r = np.empty(n_obs)
        J = np.zeros((n_obs, n_unk)) if jacobian else None
        row = 0
        for g in self.groups:
            n, m = g.observed.shape
            gathered = [self.parameter_sets[s].values[idx] for s, idx in g.uses]
            pred, jacs = g.model(*gathered)
            v = np.asarray(pred, dtype=float).reshape(n, m) - g.observed
            Linv = g.whitener
            r[row:row + n * m] = np.einsum("nij,nj->ni", Linv, v).ravel()
            if J is not None:
                rows = row + np.arange(n * m).reshape(n, m)
                for (s, idx), Jb in zip(g.uses, jacs):
                    Jw = np.einsum("nij,njk->nik", Linv, np.asarray(Jb, dtype=float).reshape(n, m, -1))
                    cols = index[s][idx]  # (n, k)
                    k = cols.shape[1]
                    rr = np.broadcast_to(rows[:, :, None], (n, m, k))
                    cc = np.broadcast_to(cols[:, None, :], (n, m, k))
                    keep = cc >= 0
                    # np.add.at: one block may appear twice for the same member.
                    np.add.at(J, (rr[keep], cc[keep]), Jw[keep])
            row += n * m
        return r, J

    def weighted_cost(self, residuals: dict[str, np.ndarray]) -> float:
        """``vᵀ Σ⁻¹ v`` of residuals as returned by :meth:`residuals`."""
        return float(sum(np.sum(np.einsum("nij,nj->ni", g.whitener, residuals[g.name]) ** 2)
                         for g in self.groups))

    def residuals(self) -> dict[str, np.ndarray]:
        """Unwhitened residuals ``f(x) − l`` per group, shape (n, m) each."""
        out = {}
        for g in self.groups:
            gathered = [self.parameter_sets[s].values[idx] for s, idx in g.uses]
            pred, _ = g.model(*gathered)
            out[g.name] = np.asarray(pred, dtype=float).reshape(g.observed.shape) - g.observed
        return out
