"""The stopping-rule options every adjusting command takes on the command line.

``--stop corrections`` (the default: every correction below ``--tolerance``·σ)
or ``--stop wong1974`` (the seeds' rule, σ0 changed by less than
``--tolerance``·σ0), and ``--max-iterations``. They override a project's
``[adjustment]`` section.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..errors import InputError
from .options import int_range, positive_float

#: No adjustment needs more; a larger cap only postpones 'not converged'.
MAX_ITERATIONS = 10_000


def add_stopping_arguments(p: argparse.ArgumentParser, max_iterations: int | None = None) -> None:
    """Add ``--stop``, ``--tolerance`` and ``--max-iterations`` to a command."""
    g = p.add_argument_group("stopping rule")
    g.add_argument("--stop", choices=("corrections", "wong1974"),
                   help="corrections (default): stop when every correction is below TOL·σ; wong1974: the "
                   "seeds' rule, stop when σ0 changed by less than TOL·σ0 (reproduces the papers)")
    g.add_argument("--tolerance", type=positive_float, metavar="TOL",
                   help="tolerance of the stopping rule in force (default 0.001 for corrections, 0.01 for wong1974)")
    g.add_argument("--max-iterations", type=int_range(1, MAX_ITERATIONS), metavar="N",
                   help="iteration cap (default: the project's, else "
                   f"{max_iterations if max_iterations is not None else 50}); reaching it is 'not converged'")


def stopping_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of the adjustment from the command line (only those given)."""
    out: dict[str, Any] = {}
    stop = getattr(args, "stop", None)
    tol = getattr(args, "tolerance", None)
    mi = getattr(args, "max_iterations", None)
    if stop is not None:
        out["stop"] = stop
    if tol is not None:
        if not tol > 0:
            raise InputError(f"expected a positive number, got {tol!r}", field="--tolerance")
        # Only the active rule reads its tolerance; without --stop the rule is
        # the project's, so both are set.
        if stop != "wong1974":
            out["correction_tol"] = tol
        if stop != "corrections":
            out["sigma0_rtol"] = tol
    if mi is not None:
        if mi < 1:
            raise InputError(f"expected a positive integer, got {mi!r}", field="--max-iterations")
        out["max_iterations"] = mi
    return out
