"""The statistics options every adjusting command shares (``network``,
``adjust``, ``threed``, ``aicon``): variance components, reliability and data
snooping, appended to the command's report and JSON."""

from __future__ import annotations

import argparse
from typing import Any

from .options import float_range

#: Levels the options accept: far enough from 0 and 1 that the quantiles exist.
ALPHA_RANGE = (1e-9, 0.5)
POWER_RANGE = (0.05, 0.9999)


def add_statistics_arguments(p: argparse.ArgumentParser, *, reliability: bool = True) -> None:
    """Add ``--vce``, ``--snooping``, ``--alpha``, ``--power`` and (unless the
    command always reports it) ``--reliability``."""
    g = p.add_argument_group("statistics")
    g.add_argument("--vce", choices=("foerstner", "helmert"),
                   help="estimate a variance factor per observation group (Förstner: any size; Helmert: "
                   "rigorous σ, dense) and report it with its σ and the test that it differs from 1")
    if reliability:
        g.add_argument("--reliability", action="store_true",
                       help="redundancy numbers, minimal detectable biases and their largest effect on a point "
                       "(Baarda's internal and external reliability, at --alpha and --power)")
    g.add_argument("--snooping", action="store_true",
                   help="iterative data snooping: remove the worst flagged observation, re-adjust, repeat until "
                   "none is flagged; the sequence is reported (the results above are of all observations)")
    g.add_argument("--alpha", type=float_range(*ALPHA_RANGE), default=0.001,
                   help="two-sided level per observation of --reliability and --snooping (default 0.001: |w| > 3.29)")
    g.add_argument("--power", type=float_range(*POWER_RANGE), default=0.80,
                   help="power of the test the minimal detectable bias is stated for (default 0.80)")


def statistics_sections(result, args: argparse.Namespace, **solve_options: Any) -> tuple[str, dict[str, Any]]:
    """The sections asked for by ``args``, as report text and a JSON-ready dict.

    Parameters
    ----------
    result : LeastSquaresResult
        The command's adjustment; its problem is left untouched (VCE and
        snooping adjust copies).
    args : argparse.Namespace
        With the options of :func:`add_statistics_arguments`.
    **solve_options
        The command's stopping rule (``stop``, ``correction_tol``,
        ``sigma0_rtol``, ``max_iterations``), for the re-adjustments.
    """
    solve_options = dict(solve_options)
    # The VCE has an iteration count of its own; the stopping rule's cap is that of each adjustment.
    vce_options = {("solve_max_iterations" if k == "max_iterations" else k): v for k, v in solve_options.items()}
    parts: list[str] = []
    out: dict[str, Any] = {}
    if getattr(args, "vce", None):
        from ..statistics import variance_components
        vc = variance_components(result.problem, method=args.vce, **vce_options)
        parts.append("\n" + _indent(vc.summary()) + "\n" + _indent(vc.table()) + "\n")
        out["variance_components"] = vc.as_dict()
    if getattr(args, "reliability", False):
        from ..statistics import reliability
        rel = reliability(result, alpha=args.alpha, power=args.power)
        parts.append("\n" + _indent(rel.summary()) + "\n" + _indent(rel.table()) + "\n")
        out["reliability"] = rel.as_dict()
    if getattr(args, "snooping", False):
        from ..statistics import data_snooping
        sn = data_snooping(result.problem, alpha=args.alpha, **solve_options)
        parts.append("\n" + _indent(sn.summary()) + "\n" + _indent(sn.table()) + "\n")
        out["data_snooping"] = sn.as_dict()
    return "".join(parts), out


def _indent(text: str) -> str:
    return "\n".join(("  " + line) if line else line for line in text.rstrip("\n").split("\n"))
