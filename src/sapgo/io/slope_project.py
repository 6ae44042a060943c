"""``sapgo slope``: slope accuracy along profiles of an adjusted THREED or SAPGO-A project.

The project is adjusted as ``sapgo threed`` or ``sapgo adjust`` would, then
the slopes of the given pairs of points and their σ are computed by
:func:`sapgo.slope.slope` — rigorously from the joint covariance of both
points, and by the 1974 formulas, Eqs. (5.3), (5.7) and (5.8) — and reported
in the layout of Wong (1974) Table 15.

Pairs come from a CSV table with a header (``from, to`` and optionally
``profile``, a name grouping the rows), or from one or more chains of points
on the command line (``--chain 126 118 110 103``: the consecutive pairs).

Every bad input raises :class:`sapgo.errors.InputError` naming the file, line
and field (``--chain`` for a chain): an unknown point, a pair from a point to
itself, a point without covariance (a fixed control point), two points on
one vertical, an empty table.
"""

from __future__ import annotations

import argparse
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np

from .stopping import add_stopping_arguments, stopping_overrides
from .. import __version__
from ..errors import InputError
from ..slope import C_PRINTED, PairError, SlopeTable, chain_pairs, format_dm, slope
from .manifest import read_toml
from .report import csv_table, to_json, verdict_lines
from .tables import read_table

Kind = Literal["threed", "adjust"]
KINDS = ("threed", "adjust")


@dataclass
class SlopePairs:
    """Pairs of points to take slopes of, with where each came from.

    Attributes
    ----------
    pairs : list of (from, to)
    profiles : list of str
        Profile name of every pair ("" when none was given).
    file : str or None
        The pairs table, or None for chains given on the command line.
    lines : list of int or None
        Line of every pair in ``file`` (None for chains).
    field : str
        What to name in errors when there is no file (``--chain``).
    """

    pairs: list[tuple[str, str]]
    profiles: list[str]
    file: str | None = None
    lines: list[int | None] | None = None
    field: str = "--chain"


def read_pairs(path: str | Path) -> SlopePairs:
    """Read a pairs table: columns ``from, to`` [, ``profile``], header line, ``#`` comments.

    Raises
    ------
    InputError
        Missing file or column, empty cells, no rows.
    """
    t = read_table(path, required=("from", "to"), optional=("profile",), what="pairs table")
    if len(t) == 0:
        raise InputError("no pairs: the table has a header but no rows", file=str(t.path), line=t.header_line,
                         field="from")
    pairs = []
    for i, row in enumerate(t.rows):
        for col in ("from", "to"):
            if row[col] == "":
                raise t.error(i, col, "empty cell; a point id was expected")
        pairs.append((row["from"], row["to"]))
    profiles = [row.get("profile", "") for row in t.rows]
    return SlopePairs(pairs, profiles, file=str(t.path), lines=list(t.lines))


def chain_profiles(chains: Sequence[Sequence[str]]) -> SlopePairs:
    """Pairs of one or more chains of points (``--chain`` given once per profile)."""
    pairs, profiles = [], []
    for n, ch in enumerate(chains, start=1):
        if len(ch) < 2:
            raise InputError(f"a chain needs at least two points, got {len(ch)} ({' '.join(ch)})", field="--chain")
        cp = chain_pairs(ch)
        pairs += cp
        profiles += [f"profile {n}" if len(chains) > 1 else ""] * len(cp)
    return SlopePairs(pairs, profiles)


def detect_kind(path: str | Path) -> Kind:
    """``"threed"`` for a manifest with [model] and [ground], ``"adjust"`` for one
    with [photos] or [image_coordinates] (a SAPGO-A project)."""
    from .bundle_project import _TOP_KEYS as BUNDLE_KEYS
    from .threed_project import _TOP_KEYS as THREED_KEYS
    path = Path(path)
    doc = read_toml(path, THREED_KEYS | BUNDLE_KEYS)
    if "simulation" in doc:
        raise InputError("this is a simulation set-up ([simulation]); slopes need an adjusted THREED or "
                         "SAPGO-A project", file=str(path), field="simulation")
    if "model" in doc and "ground" in doc:
        return "threed"
    if "photos" in doc or "image_coordinates" in doc:
        return "adjust"
    raise InputError("neither a THREED project ([model] and [ground]) nor a SAPGO-A project ([photos], "
                     "[image_coordinates]); or say which with --kind", file=str(path))


def run_slope_project(project: str | Path, pairs: SlopePairs, *, kind: Kind | None = None,
                      scale: str | None = None, constants: str = "printed",
                      eq410: bool = False, **solver: Any) -> tuple[Any, Any, SlopeTable, str]:
    """Adjust a project and take the slopes: the Python twin of ``sapgo slope``.

    Parameters
    ----------
    project : path of a THREED or SAPGO-A project (TOML)
    pairs : SlopePairs (:func:`read_pairs`, :func:`chain_profiles`)
    kind : {"threed", "adjust"}, optional
        Default: :func:`detect_kind`.
    scale : {"a posteriori", "a priori"}, optional
        Overrides the project's scaling of σ.
    constants : {"printed", "exact"}
        The c of Eqs. (5.7)/(5.8).
    eq410 : bool
        THREED only: feed Eqs. (5.3)–(5.8) the transformed points' σ by
        Eq. (4.10) — what the 1974 program printed in Table 14 and §5.2
        used — instead of the fully propagated σ (control points keep
        their adjusted σ).

    Returns
    -------
    project, result, table, kind
        The loaded project, its ThreedResult or BundleResult, the SlopeTable.
    """
    kind = kind or detect_kind(project)
    if eq410 and kind != "threed":
        raise InputError("--eq410 applies to THREED projects only (Eq. 4.10 is THREED's σ)", field="--eq410")
    overrides = {**solver, **({} if scale is None else {"scale": scale})}
    if kind == "threed":
        from .threed_project import load_threed_project, run_threed_project
        proj = load_threed_project(project)
        result = run_threed_project(proj, **overrides)
    elif kind == "adjust":
        from .bundle_project import load_bundle_project, run_bundle_project
        proj = load_bundle_project(project)
        result = run_bundle_project(proj, **overrides)
    else:
        raise InputError(f"kind must be one of {KINDS}, got {kind!r}", field="--kind")
    formula_sigma = dict(zip(result.points_ids, result.points_std_eq410)) if eq410 else None
    try:
        table = slope(result, pairs.pairs, constants=constants, formula_sigma=formula_sigma)
    except PairError as exc:
        line = pairs.lines[exc.pair] if pairs.lines is not None else None
        if pairs.file is None:
            a, b = pairs.pairs[exc.pair]
            raise InputError(f"pair {a}→{b}: {exc.reason}", field=pairs.field) from None
        raise InputError(exc.reason, file=pairs.file, line=line, field=exc.pair_field) from None
    return proj, result, table, kind


# ---------------------------------------------------------------------------
# reports

_MIN = 180.0 / np.pi * 60.0


def slope_summary(project: Any, result: Any, table: SlopeTable, kind: Kind, pairs: SlopePairs,
                  eq410: bool = False) -> dict[str, Any]:
    """Everything the report shows: lengths in the project's ground unit,
    slopes in degrees, their σ in minutes of arc (Table 15's units)."""
    from ..statistics import variance_factor_test  # SciPy: imported when a report is made, not with the parser
    fg = project.ground_factor
    lsq = result.lsq
    if kind == "threed":
        flagged = lsq.validity(result.scale)
        validity = {"reliable": bool(not flagged.any()) and lsq.converged,
                    "summary": lsq.validity_summary(result.scale)}
    else:
        validity = {"reliable": bool(lsq.converged and not lsq.validity(result.scale).any()),
                    "summary": result.validity_text}
    vt = variance_factor_test(lsq.sigma0, lsq.sigma0_apriori, lsq.redundancy)
    verdict = (lsq.verdict(result.scale) if kind == "threed" else result.verdict()).as_dict()
    eq58 = table.sigma_in("eq58", "min")
    eq57 = table.sigma_in("eq57", "min")
    rows = []
    for k in range(len(table)):
        rows.append({
            "profile": pairs.profiles[k], "from": table.from_ids[k], "to": table.to_ids[k],
            "distance": float(table.distance[k] / fg), "height_difference": float(table.height_difference[k] / fg),
            "slope_deg": float(np.degrees(table.slope[k])), "slope_dm": format_dm(table.slope[k]),
            "sigma_h": float(table.sigma_h[k] / fg), "sigma_xy": float(table.sigma_xy[k] / fg),
            "sigma_dh": float(table.sigma_dh[k] / fg), "sigma_D": float(table.sigma_D[k] / fg),
            "rho_h": float(table.rho_h[k]),
            "sigma_eq58": float(eq58[k]), "sigma_eq57": float(eq57[k]),
            "sigma_eq53": float(table.sigma_eq53[k] * _MIN),
            "sigma_independent": float(table.sigma_independent[k] * _MIN),
            "sigma_rigorous": float(table.sigma[k] * _MIN),
        })
    s = np.sqrt(np.diag(table.covariance))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = table.covariance / np.outer(s, s)
    ratio = table.sigma / table.sigma_eq58
    return {
        "sapgo_version": __version__, "command": "slope", "project": str(project.path), "title": project.title,
        "kind": kind, "units": {"ground": project.units["ground"], "slope": "deg", "sigma_slope": "arcmin"},
        "scale": result.scale, "constants": table.constants,
        "formula_sigma": "eq410" if eq410 else "propagated",
        "c_eq57": C_PRINTED["min"] if table.constants == "printed" else float(np.sqrt(2.0) * _MIN),
        "status": lsq.status, "converged": lsq.converged,
        "sigma0_test": None if vt is None else vt.as_dict(), "validity": validity, "verdict": verdict,
        "warnings": list(result.notes) + list(table.notes),
        "pairs_file": pairs.file,
        "slopes": rows,
        "slope_correlation": corr,
        "ratio_rigorous_to_eq58": {"min": float(ratio.min()), "max": float(ratio.max()),
                                   "mean": float(ratio.mean())},
        "rho_h": {"min": float(table.rho_h.min()), "max": float(table.rho_h.max())},
    }


def slope_text_report(summary: dict[str, Any]) -> str:
    """Text report: the adjustment's verdicts, then Table 15's layout with the rigorous σ beside Eq. (5.8)."""
    gu = summary["units"]["ground"]
    out = io.StringIO()
    w = out.write
    kind = "THREED" if summary["kind"] == "threed" else "SAPGO-A"
    w(f"sapgo {summary['sapgo_version']} — slope accuracy (Wong 1974, §5)\n")
    w(f"{summary['title']}\nproject: {summary['project']} ({kind})\n")
    if summary["pairs_file"]:
        w(f"pairs: {summary['pairs_file']}\n")
    how = "scaled by the computed σ0" if summary["scale"] == "a posteriori" else "from the stated σ alone"
    w(f"units: lengths {gu}; slopes in degrees and minutes, their σ in minutes of arc; standard errors "
      f"{summary['scale']} ({how})\n\n")
    w(verdict_lines(summary))
    w("\nRMS ERRORS IN SLOPE (cf. Wong 1974, Table 15)\n")
    w(f"  {'from':>8} {'to':>8} {'distance':>10} {'Δh':>8} {'slope':>10} {'σ_h':>6}"
      f" {'σ_S (5.8)':>10} {'rigorous':>9}  {'(5.7)':>6} {'indep.':>7} {'ρ_h':>6}\n")
    w(f"  {'':>8} {'':>8} {'[' + gu + ']':>10} {'[' + gu + ']':>8} {'':>10} {'[' + gu + ']':>6}"
      f" {'[′]':>10} {'[′]':>9}  {'[′]':>6} {'[′]':>7}\n")
    last = None
    for r in summary["slopes"]:
        if r["profile"] != last and r["profile"]:
            w(f"  {r['profile']}\n")
        last = r["profile"]
        w(f"  {r['from']:>8} {r['to']:>8} {r['distance']:10.1f} {r['height_difference']:8.1f} {r['slope_dm']:>10}"
          f" {r['sigma_h']:6.3g} {r['sigma_eq58']:10.1f} {r['sigma_rigorous']:9.1f}  {r['sigma_eq57']:6.1f}"
          f" {r['sigma_independent']:7.1f} {r['rho_h']:6.2f}\n")
    rr = summary["ratio_rigorous_to_eq58"]
    rho = summary["rho_h"]
    c = summary["c_eq57"]
    src = " by Eq. (4.10)" if summary.get("formula_sigma") == "eq410" else ""
    w(f"\n  σ_h: mean of the two end points' elevation σ{src} (§5.2). (5.8): c·σ_h / (D [1 + (Δh/D)²]), "
      f"c = {c:g}{' as printed' if summary['constants'] == 'printed' else ''};\n"
      f"  (5.7): with the σ_XY term (σ_XY the mean horizontal σ of the end points). rigorous: from the joint\n"
      f"  covariance of both points, their cross-covariance included; indep.: the same with the cross-covariance\n"
      f"  set to zero. ρ_h: correlation of the two elevations.\n")
    shared = "the transformation parameters" if summary["kind"] == "threed" else "the orientations"
    w(f"\n  rigorous σ / Eq. (5.8) σ: {rr['min']:.2f}–{rr['max']:.2f} (mean {rr['mean']:.2f}); the end points' "
      f"elevations\n  are correlated (ρ_h {rho['min']:.2f} to {rho['max']:.2f}) through the errors of {shared} "
      "they share,\n  which Eqs. (5.3)–(5.8) take as independent.\n")
    return out.getvalue()


_CSV_COLUMNS = ["profile", "from", "to", "distance", "height_difference", "slope_deg", "slope_dm", "sigma_h",
                "sigma_xy", "sigma_dh", "sigma_D", "rho_h", "sigma_eq58", "sigma_eq57", "sigma_eq53",
                "sigma_independent", "sigma_rigorous"]


def slope_csv(summary: dict[str, Any]) -> str:
    """``slopes.csv``: one row per pair; lengths in the ground unit, slope in
    degrees (and as text in degrees and minutes), σ of the slope in minutes."""
    return csv_table(summary["slopes"], _CSV_COLUMNS)


# ---------------------------------------------------------------------------
# command line

def _write(args: argparse.Namespace, report: str, json_text: str, tables: dict[str, str]) -> int:
    from .atomic import deliver
    return deliver(report, json_text, tables, out=args.out, json_path=args.json, quiet=args.quiet)


def cmd_slope(args: argparse.Namespace) -> int:
    """``sapgo slope PROJECT (--pairs PAIRS.csv | --chain ID ID …) …``."""
    pairs = read_pairs(args.pairs) if args.pairs else chain_profiles(args.chain)
    proj, result, table, kind = run_slope_project(args.project, pairs, kind=args.kind,
                                                  scale="a priori" if args.a_priori else None,
                                                  constants="exact" if args.exact_constants else "printed",
                                                  eq410=args.eq410, **stopping_overrides(args))
    summary = slope_summary(proj, result, table, kind, pairs, eq410=args.eq410)
    report = slope_text_report(summary)
    return _write(args, report, to_json(summary), {"report.txt": report, "slopes.csv": slope_csv(summary)})


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``slope`` command to ``sapgo``'s subparsers."""
    s = subparsers.add_parser("slope", help="slope accuracy along profiles (Wong 1974, §5): σ of slopes between "
                              "adjusted points, rigorous and by Eqs. (5.3)–(5.8)")
    s.add_argument("project", help="THREED or SAPGO-A project (TOML); it is adjusted first")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--pairs", metavar="PAIRS.csv", help="CSV table with columns from, to [, profile]")
    src.add_argument("--chain", nargs="+", action="append", metavar="ID",
                     help="a profile through these points (consecutive pairs); repeat for several profiles")
    s.add_argument("--kind", choices=KINDS, help="project kind (default: from its sections)")
    s.add_argument("--a-priori", action="store_true", help="σ from the stated σ alone (σ0²N⁻¹ with the "
                   "predefined σ0) instead of scaled by the computed σ0")
    s.add_argument("--exact-constants", action="store_true", help="Eqs. (5.7)/(5.8) with c = √2·180/π·60 = "
                   "4861.71 instead of the printed 4861")
    s.add_argument("--eq410", action="store_true", help="THREED: σ_h of Eqs. (5.3)–(5.8) from the σ by "
                   "Eq. (4.10), as the 1974 program printed them (Table 14), instead of the fully propagated σ")
    s.add_argument("--out", metavar="DIR", help="write report.txt and slopes.csv into DIR")
    s.add_argument("--json", metavar="PATH", help="write the results as JSON")
    s.add_argument("--quiet", action="store_true", help="do not print the report")
    add_stopping_arguments(s)
    s.set_defaults(func=cmd_slope)
    return s
