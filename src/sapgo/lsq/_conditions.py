"""Hard conditions between parameters (restrictions): ``g(p) = 0`` exactly.

A condition reads a few parameters ``p`` (components of blocks of any sets)
and must hold exactly at the solution. Linearised at the current values it is
``∇g · Δ = −g``, one more row of the constraint system that the inner
constraints of :mod:`._datum` already use: the correction is split into a
particular part meeting every constraint and a free part in their null space,
and the covariance is ``Z (Zᵀ N Z)⁻¹ Zᵀ`` — that of the least-squares
estimate under the conditions (not a heavily weighted pseudo-observation).
Each condition adds one to the redundancy.

Unlike the datum constraints, conditions carry information: they need not be
(and should not be) directions the observations leave undetermined.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ._problem import Problem

#: ``function(values) -> (g, gradient)``: the condition's value and its
#: derivatives with respect to the parameters it reads, shape (k,).
ConditionFunction = Callable[[np.ndarray], tuple[float, np.ndarray]]


@dataclass
class Condition:
    """A hard condition ``g(p) = 0``.

    Attributes
    ----------
    name : str
        Label used in reports and errors, e.g. ``"restriction (line 60)"``.
    parameters : list of (str, int, int)
        ``(set name, block index, component index)`` of each parameter the
        condition reads, in the order ``function`` takes them. Fixed
        components are constants of the condition.
    function : callable
        ``values (k,) -> (g, ∂g/∂p (k,))`` in the parameters' units.
    """

    name: str
    parameters: Sequence[tuple[str, int, int]]
    function: ConditionFunction

    def values(self, problem: "Problem") -> np.ndarray:
        """Current values of the parameters read, shape (k,)."""
        return np.array([problem.parameter_sets[s].values[b, c] for s, b, c in self.parameters], dtype=float)

    def evaluate(self, problem: "Problem") -> tuple[float, np.ndarray]:
        """``g`` and its gradient at the current values."""
        g, grad = self.function(self.values(problem))
        return float(g), np.asarray(grad, dtype=float).reshape(len(self.parameters))

    def row(self, problem: "Problem", index: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, float]:
        """The linearised condition ``a · Δ = c`` over the unknowns.

        Returns
        -------
        a : ndarray, shape (n_unknowns,)
            ``∇g`` over the free parameters, scaled to unit length (the scale
            of a condition is arbitrary; unit rows keep the factorisation of
            several constraints balanced).
        c : float
            ``−g`` on the same scale.
        """
        index = problem.unknown_index() if index is None else index
        g, grad = self.evaluate(problem)
        a = np.zeros(problem.n_unknowns())
        for (s, b, comp), d in zip(self.parameters, grad):
            col = index[s][b, comp]
            if col >= 0:
                a[col] += d
        norm = float(np.linalg.norm(a))
        if not norm > 0:
            return a, -g
        return a / norm, -g / norm
