"""Iterative data snooping (Baarda): adjust, test, remove the worst flagged
observation, adjust again, until nothing is flagged.

Each round tests every scalar observation with :func:`~sapgo.lsq.outlier_test`
(Baarda's w with σ0 a priori, or Pope's τ with m0), takes the one with the
largest |statistic| among those flagged, and removes **its whole member**: a
2-D image point or a 3-D model point goes with both or all three of its
coordinates (its components share one measurement; a blunder in one of them
makes the others suspect, and a member cannot be split without changing its
covariance). The reduced problem is built with :meth:`Problem.copy` and
:meth:`ObservationGroup.subset` (the original stays untouched) and adjusted
from the current solution. The ranking is by the scalar test alone: the
member tests of :class:`~sapgo.lsq.OutlierTest` (χ² over a member's
components) have other distributions, so their values are not compared with
w.

It stops when

* nothing is flagged (``"clean"``),
* ``max_removals`` observations were removed (``"max_removals"``),
* removing the next would leave no redundancy (``"no redundancy"``) or make
  the problem singular — the observation alone determines some unknown, e.g.
  the last direction of a station (``"singular"``); it is then kept and named,
* an adjustment did not converge (``"not converged"``) or no test value exists
  (τ with a redundancy below 2: ``"no test value"``).

Observations whose redundancy number is below ``min_redundancy`` are never
flagged whatever their error: :attr:`Snooping.untestable` names them (a blunder
there is absorbed by the unknowns and moves them instead).

Each test is at level α per observation; over the rounds the probability of
removing some good observation grows with the number of observations
(``≈ α · n_testable`` per round, the ``expected_false`` of the test).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SapgoError
from ..lsq._outliers import MIN_REDUNDANCY, OutlierTest, outlier_test

if TYPE_CHECKING:  # pragma: no cover
    from ..lsq import LeastSquaresResult, Problem


@dataclass(frozen=True)
class SnoopingStep:
    """One removal.

    Attributes
    ----------
    step : int
        1, 2, …
    group : str
    member : int
        Index of the removed member in the group **of the original problem**.
    id : str
        The member's label.
    component : str
        The component with the largest |statistic| (the whole member is
        removed).
    components : int
        Number of scalar observations removed (the member's size).
    statistic : float
        w or τ of that component before the removal.
    test_value : float
        Critical value it exceeded.
    sigma0_before, sigma0_after : float
        m0 of the adjustment with and without it (σ0's unit).
    redundancy_after : int
    """

    step: int
    group: str
    member: int
    id: str
    component: str
    components: int
    statistic: float
    test_value: float
    sigma0_before: float
    sigma0_after: float
    redundancy_after: int

    @property
    def label(self) -> str:
        return f"{self.group} {self.id}"

    def as_dict(self) -> dict:
        return {"step": self.step, "group": self.group, "member": self.member, "id": self.id,
                "component": self.component, "components": self.components, "statistic": self.statistic,
                "test_value": self.test_value, "sigma0_before": self.sigma0_before,
                "sigma0_after": self.sigma0_after, "redundancy_after": self.redundancy_after}


@dataclass
class Snooping:
    """Outcome of :func:`data_snooping`.

    Attributes
    ----------
    scale : {"a priori", "a posteriori"}
    alpha : float
        Level per observation of every test.
    steps : list of SnoopingStep
        The removals, in order.
    status : str
        Why it stopped: ``"clean"``, ``"max_removals"``, ``"no redundancy"``,
        ``"singular"``, ``"not converged"``, ``"no test value"``.
    message : str
        The same in a sentence (naming the observation that could not be
        removed, if any).
    initial : LeastSquaresResult
        The adjustment with every observation.
    result : LeastSquaresResult
        The final adjustment (without the removed members).
    test : OutlierTest
        The last test made (of ``result``).
    removed : dict of str to ndarray of int
        Removed member indices per group, in the original problem.
    untestable : list of str
        Labels of the scalar observations of the final adjustment that are not
        testable (redundancy number below ``min_redundancy``).
    """

    scale: str
    alpha: float
    steps: list[SnoopingStep]
    status: str
    message: str
    initial: "LeastSquaresResult"
    result: "LeastSquaresResult"
    test: OutlierTest
    removed: dict[str, np.ndarray] = field(default_factory=dict)
    untestable: list[str] = field(default_factory=list)

    @property
    def count(self) -> int:
        """Number of members removed."""
        return len(self.steps)

    @property
    def clean(self) -> bool:
        """Whether the final adjustment has no flagged observation."""
        return self.status == "clean"

    def summary(self) -> str:
        """One sentence for a report."""
        how = "Baarda w, σ0 a priori" if self.scale == "a priori" else "Pope τ, σ0 estimated"
        head = f"DATA SNOOPING ({how}, α = {self.alpha:g} per observation)"
        if self.steps:
            names = ", ".join(f"{s.label} (|{'w' if self.scale == 'a priori' else 'τ'}| = {abs(s.statistic):.2f})"
                              for s in self.steps[:6])
            more = f" and {len(self.steps) - 6} more" if len(self.steps) > 6 else ""
            found = (f"removed {self.count} member(s): {names}{more}; m0 {self.initial.sigma0:.4g} → "
                     f"{self.result.sigma0:.4g}")
        else:
            found = "removed nothing"
        tail = (f"; {len(self.untestable)} observation(s) not testable (a blunder there cannot be detected)"
                if self.untestable else "")
        return f"{head}: {found}; {self.message}{tail}"

    def table(self) -> str:
        """The sequence, fixed width."""
        name = "w" if self.scale == "a priori" else "τ"
        head = (f"{'step':>4} {'group':>20} {'member':>24} {'comp':>9} {'|' + name + '|':>8} {'crit':>7} "
                f"{'m0 before':>11} {'m0 after':>11} {'r after':>7}")
        lines = [head, "-" * len(head)]
        for s in self.steps:
            lines.append(f"{s.step:4d} {s.group[:20]:>20} {s.id[:24]:>24} {s.component[:9]:>9} "
                         f"{abs(s.statistic):8.2f} {s.test_value:7.3f} {s.sigma0_before:11.4g} "
                         f"{s.sigma0_after:11.4g} {s.redundancy_after:7d}")
        if not self.steps:
            lines.append("  (nothing removed)")
        lines.append(f"stopped: {self.message}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """Summary for JSON outputs."""
        return {"scale": self.scale, "alpha": self.alpha, "status": self.status, "message": self.message,
                "removed": self.count, "steps": [s.as_dict() for s in self.steps],
                "sigma0_initial": self.initial.sigma0, "sigma0_final": self.result.sigma0,
                "redundancy_final": self.result.redundancy, "untestable": list(self.untestable),
                "final_test": self.test.as_dict()}


def data_snooping(problem: "Problem", *, alpha: float = 0.001, scale: str = "a priori",
                  max_removals: int | None = None, test_value: float | None = None,
                  min_redundancy: float = MIN_REDUNDANCY, **solve_options: Any) -> Snooping:
    """Iterative data snooping: remove flagged observations one member at a
    time, the worst first, re-adjusting after each.

    Parameters
    ----------
    problem : Problem
        Not modified (every adjustment is made on a copy; the first starts
        from its current values, later ones from the previous solution).
    alpha : float
        Two-sided level per observation of each test (default 0.001: |w| >
        3.29).
    scale : {"a priori", "a posteriori"}
        Baarda's w with σ0 a priori, or Pope's τ with m0.
    max_removals : int, optional
        Stop after this many removals (default: no limit but the redundancy).
    test_value : float, optional
        Critical value instead of α (see :func:`~sapgo.lsq.outlier_test`).
    min_redundancy : float
        Observations below it are not testable.
    **solve_options
        Passed to :func:`~sapgo.lsq.solve` (method, stop, correction_tol, …).

    Returns
    -------
    Snooping

    Raises
    ------
    SapgoError
        If the first adjustment fails (the problem itself is singular).
    """
    from ..lsq import solve
    if scale not in ("a priori", "a posteriori"):
        raise ValueError(f"scale must be 'a priori' or 'a posteriori', got {scale!r}")
    if max_removals is not None and max_removals < 0:
        raise ValueError(f"max_removals must be >= 0, got {max_removals!r}")

    def test_of(res: "LeastSquaresResult") -> OutlierTest:
        return outlier_test(res, alpha=alpha, scale=scale, test_value=test_value, min_redundancy=min_redundancy)

    result = solve(problem.copy(), **solve_options)
    initial = result
    original = {g.name: np.arange(g.observed.shape[0]) for g in problem.groups}
    steps: list[SnoopingStep] = []
    while True:
        test = test_of(result)
        if not result.converged:
            status, message = "not converged", f"the adjustment did not converge ({result.message})"
            break
        if not np.isfinite(test.test_value):
            status, message = "no test value", f"no test value (redundancy {result.redundancy})"
            break
        flagged = test.order(only_flagged=True)
        if not flagged.size:
            status, message = "clean", "no observation is flagged"
            break
        if max_removals is not None and len(steps) >= max_removals:
            status, message = "max_removals", (f"stopped after {max_removals} removal(s) with {flagged.size} "
                                               "observation(s) still flagged")
            break
        k = int(flagged[0])
        gname, mem = str(test.group[k]), int(test.member[k])
        groups = result.problem.groups
        g = next(h for h in groups if h.name == gname)
        n, m = g.observed.shape
        label = f"{gname} {g.ids[mem]}"
        if result.redundancy - m < 1:
            status, message = "no redundancy", (f"removing {label} (|{test.name}| = {abs(test.statistic[k]):.2f}) "
                                                f"would leave a redundancy of {result.redundancy - m}: kept")
            break
        keep = np.ones(n, dtype=bool)
        keep[mem] = False
        # The last member of a group takes the group with it (a group of no
        # members is not a group the engine accepts).
        new_groups = [h.subset(keep, result.values) if h is g else h for h in groups if h is not g or n > 1]
        try:
            new = solve(result.problem.copy(new_groups), **solve_options)
        except SapgoError as exc:
            status, message = "singular", f"removing {label} would make the problem singular ({exc}): kept"
            break
        steps.append(SnoopingStep(
            step=len(steps) + 1, group=gname, member=int(original[gname][mem]), id=str(g.ids[mem]),
            component=str(test.component[k]), components=m, statistic=float(test.statistic[k]),
            test_value=float(test.test_value), sigma0_before=float(result.sigma0), sigma0_after=float(new.sigma0),
            redundancy_after=int(new.redundancy)))
        original[gname] = np.delete(original[gname], mem)
        result = new

    full = {g.name: g.observed.shape[0] for g in problem.groups}
    removed = {name: np.setdiff1d(np.arange(full[name]), original[name]) for name in full}
    removed = {k: v for k, v in removed.items() if v.size}
    untestable = [test.label(i) for i in np.flatnonzero(~test.testable)]
    return Snooping(scale=scale, alpha=float(test.alpha), steps=steps, status=status, message=message,
                    initial=initial, result=result, test=test, removed=removed, untestable=untestable)
