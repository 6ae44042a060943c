"""The verdict ladder: may the σ of an adjustment be trusted?

One function, :func:`verdict`, decides for every command what the first line
of its report says, from the engine's result alone (plus, optionally, what
the problem-specific layer found about the geometry). The rungs, in order:

1. **convergence** — the stopping rule fired. An iteration stopped at the cap,
   diverging, oscillating or stalled is not a solution: σ not reliable.
2. **redundancy** — with zero redundancy σ0 cannot be estimated: σ are those
   the stated σ imply (a priori) and nothing in the data checks them.
3. **σ0 test** — χ² test of the computed σ0 against the a-priori one. Too
   large: a model or data error, σ not reliable; the largest standardized
   residuals are named. Too small: the stated σ are pessimistic (caution).
4. **Wong's test** — every last correction below its σ (Wong 1974 §3.3.3).
5. **geometry** — no weak (near-singular) direction: the condition of the
   equilibrated system, and whatever the caller found (σ far beyond the
   block's size, a hinge, a point on a line).

"Reliable" only when every rung passes; the level is the worst rung's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..statistics import variance_factor_test

if TYPE_CHECKING:  # pragma: no cover
    from ._solver import LeastSquaresResult

#: Levels, best first.
LEVELS = ("reliable", "caution", "not reliable")
#: Condition number (equilibrated Jacobian) above which the geometry is weak:
#: the least determined direction is then 10⁻¹⁰ of the best one, and its σ
#: rests on digits that rounding and the linearisation do not support.
CONDITION_LIMIT = 1e10
_STATUS_WORDS = {"max_iterations": "stopped at the iteration cap", "diverging": "diverging",
                 "oscillating": "oscillating", "stalled": "stalled (no correction lowers the cost)"}


@dataclass(frozen=True)
class Reason:
    """One rung of the ladder.

    Attributes
    ----------
    rung : str
        ``"convergence"``, ``"redundancy"``, ``"sigma0"``, ``"wong"`` or ``"geometry"``.
    level : str
        ``"reliable"`` if the rung passed, else ``"caution"`` or ``"not reliable"``.
    text : str
        What was found, in words.
    """

    rung: str
    level: str
    text: str

    @property
    def passed(self) -> bool:
        return self.level == "reliable"


@dataclass(frozen=True)
class Verdict:
    """The ladder's outcome.

    Attributes
    ----------
    level : {"reliable", "caution", "not reliable"}
        The worst rung's level.
    words : str
        The headline sentence.
    reasons : tuple of Reason
        Every rung, in ladder order.
    """

    level: str
    words: str
    reasons: tuple[Reason, ...] = field(default_factory=tuple)

    @property
    def reliable(self) -> bool:
        return self.level == "reliable"

    def failed(self) -> list[Reason]:
        return [r for r in self.reasons if not r.passed]

    def as_dict(self) -> dict[str, Any]:
        """The ``verdict`` key of every JSON output."""
        return {"level": self.level, "reliable": self.reliable, "words": self.words,
                "reasons": [{"rung": r.rung, "level": r.level, "passed": r.passed, "text": r.text}
                            for r in self.reasons]}

    def __str__(self) -> str:
        return self.words


def _worst_residuals(result: "LeastSquaresResult", outliers: Any, k: int = 3) -> str:
    """The k largest standardized residuals (Baarda's w), or normalized ones
    (v/σ) where the redundancy numbers cannot be had."""
    try:
        ot = outliers if outliers is not None else result.outlier_test(scale="a priori")
        idx = [i for i in ot.order()[:k] if ot.testable[i]]
        if idx:
            return "; largest standardized residuals: " + ", ".join(
                f"{ot.group[i]} {ot.id[i]}.{ot.component[i]} ({ot.name} = {ot.statistic[i]:+.1f})" for i in idx)
    except Exception:  # noqa: BLE001 - the verdict must not fail for want of a residual table
        pass
    best: list[tuple[float, str]] = []
    for g in result.problem.groups:
        v = result.residuals.get(g.name)
        if v is None or not len(v):
            continue
        z = np.einsum("nij,nj->ni", g.whitener, v)   # v/σ: the whitener is L⁻¹ of Σ = L Lᵀ
        a = np.abs(z).ravel()
        for j in np.argsort(-a)[:k]:
            best.append((float(a[j]), f"{g.name} {g.ids[j // z.shape[1]]}.{g.components[j % z.shape[1]]} "
                                      f"(v/σ = {z.ravel()[j]:+.1f})"))
    best.sort(key=lambda t: -t[0])
    return ("; largest normalized residuals: " + ", ".join(t for _, t in best[:k])) if best else ""


def verdict(result: "LeastSquaresResult", *, scale: str = "a posteriori", geometry: Sequence[str] = (),
            outliers: Any = None, alpha: float = 0.05, condition_limit: float = CONDITION_LIMIT) -> Verdict:
    """Judge an adjustment rung by rung.

    Parameters
    ----------
    result : LeastSquaresResult
    scale : {"a posteriori", "a priori"}
        The σ that Wong's test compares the last corrections with.
    geometry : sequence of str
        Weak directions found by the problem-specific layer (e.g.
        :func:`sapgo.bundle.weak_geometry`), each a sentence; any makes the
        geometry rung fail.
    outliers : OutlierTest, optional
        An outlier test already made (Baarda's w or Pope's τ), to name the
        largest standardized residuals when σ0 is too large; else one is made
        (a priori) only then.
    alpha : float
        Level of the two-sided χ² test of σ0.
    condition_limit : float
        Condition number of the equilibrated system above which the geometry
        is weak.
    """
    reasons: list[Reason] = []
    if result.converged:
        reasons.append(Reason("convergence", "reliable", f"converged: {result.message}"))
    else:
        what = _STATUS_WORDS.get(result.status, result.status.replace("_", " "))
        reasons.append(Reason("convergence", "not reliable", f"not converged ({what}): {result.message}"))

    test = None
    if result.redundancy <= 0 or not np.isfinite(result.sigma0):
        reasons.append(Reason("redundancy", "caution", f"σ0 not estimable (redundancy {result.redundancy}): "
                              "σ are a priori only, from the stated σ; nothing in the data checks them"))
    else:
        reasons.append(Reason("redundancy", "reliable", f"redundancy {result.redundancy}"))
        test = variance_factor_test(result.sigma0, result.sigma0_apriori, result.redundancy, alpha=alpha)
        ratio = result.sigma0 / result.sigma0_apriori
        if test is None:
            pass
        elif test.consistent:
            reasons.append(Reason("sigma0", "reliable", test.verdict))
        elif ratio > test.high:
            reasons.append(Reason("sigma0", "not reliable",
                                  f"model or data error: σ0 is {ratio:.3g}× the a-priori value ({100 * (1 - alpha):g} % "
                                  f"interval of m0/σ0 [{test.low:.3f}, {test.high:.3f}], r = {result.redundancy})"
                                  + _worst_residuals(result, outliers)))
        else:
            reasons.append(Reason("sigma0", "caution",
                                  f"σ0 is {ratio:.3g}× the a-priori value (below the {100 * (1 - alpha):g} % "
                                  f"interval [{test.low:.3f}, {test.high:.3f}], r = {result.redundancy}): the stated "
                                  "σ are too pessimistic, or the observations are not independent"))

    if result.iterations:
        flagged = result.validity(scale)
        reasons.append(Reason("wong", "not reliable" if flagged.any() else "reliable",
                              result.validity_summary(scale)))

    weak = list(geometry)
    if np.isfinite(result.condition) and result.condition > condition_limit:
        weak.insert(0, f"weak geometry: the normal equations are near-singular (condition {result.condition:.2g} "
                       f"> {condition_limit:.0e})")
    if weak:
        reasons.append(Reason("geometry", "not reliable", "; ".join(weak)))
    else:
        reasons.append(Reason("geometry", "reliable", f"no weak direction found (condition {result.condition:.2g})"))

    level = max((r.level for r in reasons), key=LEVELS.index)
    failed = [r for r in reasons if r.level == level and not r.passed]
    if level == "reliable":
        ratio_words = f", m0/σ0 = {result.sigma0 / result.sigma0_apriori:.3g}" if test is not None else ""
        words = f"σ reliable: converged ({result.message}){ratio_words}; every rung passed"
    elif level == "caution":
        words = "σ usable with caution: " + "; ".join(r.text for r in failed)
    else:
        words = "σ NOT reliable: " + "; ".join(r.text for r in failed)
    return Verdict(level, words, tuple(reasons))


__all__ = ["CONDITION_LIMIT", "LEVELS", "Reason", "Verdict", "verdict"]
