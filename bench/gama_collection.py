"""Adjust every gama-local input under a directory with sapgo and compare with
GNU Gama's own results.

Usage::

    python bench/gama_collection.py DIR [--results DIR] [--verbose]

Every ``*.gkf`` and ``*.xml`` under DIR (GNU Gama's
``tests/gama-local/input/``) is read with
:func:`sapgo.io.gama_xml.read_network`, turned into a problem with
:func:`~sapgo.io.krumm.krumm_problem` and adjusted with
:func:`sapgo.lsq.solve`. In Gama's test tree the ``.gkf`` files are the
inputs and an ``.xml`` of the same name is *Gama's adjustment result*
(``<gama-local-adjustment>``, see the tree's README): such a file is not an
input but the reference of its ``.gkf``. The references are looked up beside
the input, or under ``--results`` at the same relative path (``NAME.xml``).

One line per input: status, m0/σ0 (the a posteriori over the a priori unit
weight σ), redundancy and, with a reference, the largest difference of an
adjusted coordinate from Gama's [mm] and Gama's m0 over sapgo's. Statuses:
``adjusted``, ``refused`` (the reader's or the problem builder's one-line
message), ``failed`` (a :class:`~sapgo.errors.SapgoError` from the solver)
and ``TRACEBACK`` (any other exception: a bug). A summary counts statuses
and refusal reasons (the message with ids, numbers and quoted text blanked).

Exit status 0 when there is no TRACEBACK.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import traceback
import xml.etree.ElementTree as ET
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sapgo.errors import InputError, SapgoError
from sapgo.io.gama_xml import read_network
from sapgo.io.krumm import krumm_problem
from sapgo.lsq import solve

#: axes-xy code → (east, north) as (index into (x, y), sign).
AXES = {
    "ne": ((1, 1), (0, 1)), "sw": ((1, -1), (0, -1)), "es": ((0, 1), (1, -1)), "wn": ((0, -1), (1, 1)),
    "en": ((0, 1), (1, 1)), "nw": ((1, -1), (0, 1)), "se": ((1, 1), (0, -1)), "ws": ((0, -1), (1, -1)),
}


@dataclass
class Outcome:
    name: str
    status: str
    message: str = ""
    m0_ratio: float = math.nan
    redundancy: int | None = None
    coord_mm: float = math.nan
    sigma_ratio: float = math.nan
    notes: list[str] = field(default_factory=list)


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def is_result(path: Path) -> bool:
    """Whether an XML file is a Gama adjustment result, not an input."""
    try:
        for _, elem in ET.iterparse(path, events=("start",)):
            return _local(elem.tag) == "gama-local-adjustment"
    except ET.ParseError:
        return False
    return False


def read_reference(path: Path) -> tuple[dict[str, dict[str, float]], float, float, int | None]:
    """Gama's adjusted coordinates (id → {"e","n","z"} [m]), its a priori and
    a posteriori σ0 and its degrees of freedom."""
    root = ET.parse(path).getroot()
    axes = "ne"
    apriori = aposteriori = math.nan
    dof = None
    pts: dict[str, dict[str, float]] = {}
    for elem in root.iter():
        tag = _local(elem.tag)
        if tag == "network-general-parameters":
            axes = elem.get("axes-xy", "ne").strip()
        elif tag == "standard-deviation":
            for c in elem:
                if _local(c.tag) == "apriori":
                    apriori = float(c.text)
                elif _local(c.tag) == "aposteriori":
                    aposteriori = float(c.text)
        elif tag == "degrees-of-freedom":
            dof = int(elem.text)
        elif tag == "adjusted":
            for p in elem:
                if _local(p.tag) != "point":
                    continue
                vals = {_local(c.tag).lower(): (c.text or "").strip() for c in p}
                pid = vals.pop("id")
                xy = [float(vals[k]) if k in vals else math.nan for k in ("x", "y")]
                (ie, se), (in_, sn) = AXES[axes]
                d = {}
                if "x" in vals or "y" in vals:
                    d["e"], d["n"] = se * xy[ie], sn * xy[in_]
                if "z" in vals:
                    d["z"] = float(vals["z"])
                pts[pid] = d
    return pts, apriori, aposteriori, dof


def reference_for(path: Path, root: Path, results: Path | None) -> Path | None:
    cands = [path.with_suffix(".xml")]
    if results is not None:
        cands.append(results / path.relative_to(root).with_suffix(".xml"))
    for c in cands:
        if c.exists() and c != path and is_result(c):
            return c
    return None


def run_one(path: Path, root: Path, results: Path | None) -> Outcome:
    name = str(path.relative_to(root))
    try:
        try:
            net = read_network(path)
            problem = krumm_problem(net)
        except InputError as exc:
            return Outcome(name, "refused", exc.reason)
        try:
            result = solve(problem)
        except SapgoError as exc:
            return Outcome(name, "failed", f"{type(exc).__name__}: {exc}")
        out = Outcome(name, "adjusted", m0_ratio=result.sigma0 / net.sigma0, redundancy=int(result.redundancy))
        if not result.converged:
            out.notes.append(f"not converged: {result.message}")
        ref = reference_for(path, root, results)
        if ref is None:
            return out
        pts, apriori, aposteriori, dof = read_reference(ref)
        ps = problem.parameter_sets["points"]
        values = result.values["points"]
        col = {"x": "e", "y": "n", "z": "z", "H": "z"}
        worst = 0.0
        compared = 0
        missing = []
        for i, pid in enumerate(ps.ids):
            if pid not in pts:
                if not ps.fixed[i].all():
                    missing.append(pid)
                continue
            for k, c in enumerate(ps.components):
                g = pts[pid].get(col[c])
                if g is None or math.isnan(g):
                    continue
                compared += 1
                worst = max(worst, abs(values[i, k] - g))
        if compared:
            out.coord_mm = 1e3 * worst
        if math.isfinite(aposteriori) and result.sigma0 > 0:
            out.sigma_ratio = aposteriori / result.sigma0
        if dof is not None and dof != out.redundancy:
            out.notes.append(f"Gama's degrees of freedom {dof}")
        if math.isfinite(apriori) and not math.isclose(apriori, net.sigma0, rel_tol=1e-9):
            out.notes.append(f"Gama's a priori σ0 {apriori:g} vs {net.sigma0:g}")
        if missing:
            out.notes.append(f"{len(missing)} point(s) not in Gama's adjusted list")
        return out
    except Exception as exc:  # noqa: BLE001 - any other exception is a bug to report
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return Outcome(name, "TRACEBACK", f"{type(exc).__name__}: {exc} "
                                          f"({Path(tb.filename).name}:{tb.lineno} in {tb.name})")


def reason_key(message: str) -> str:
    s = re.sub(r"'[^']*'|\"[^\"]*\"|«[^»]*»", "'…'", message)
    s = re.sub(r"\b\d+(\.\d+)?\b", "N", s)
    return s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("--results", type=Path, default=None, help="directory of Gama's result XML (same relative paths)")
    ap.add_argument("--verbose", action="store_true", help="print the full traceback of a TRACEBACK")
    args = ap.parse_args(argv)
    root = args.directory
    paths = sorted(p for p in root.rglob("*") if p.suffix in (".gkf", ".xml") and p.is_file())
    inputs = [p for p in paths if not (p.suffix == ".xml" and is_result(p))]
    if not inputs:
        print(f"no .gkf/.xml inputs under {root}", file=sys.stderr)
        return 2
    outcomes = [run_one(p, root, args.results) for p in inputs]
    width = max(len(o.name) for o in outcomes)
    print(f"{'input':<{width}}  {'status':<9}  {'m0/σ0':>8}  {'r':>4}  {'Δ [mm]':>9}  {'m0 G/s':>7}  message / notes")
    for o in outcomes:
        m0 = f"{o.m0_ratio:.4g}" if math.isfinite(o.m0_ratio) else "-"
        r = str(o.redundancy) if o.redundancy is not None else "-"
        c = f"{o.coord_mm:.4f}" if math.isfinite(o.coord_mm) else "-"
        s = f"{o.sigma_ratio:.4f}" if math.isfinite(o.sigma_ratio) else "-"
        print(f"{o.name:<{width}}  {o.status:<9}  {m0:>8}  {r:>4}  {c:>9}  {s:>7}  {'; '.join([o.message] + o.notes if o.message else o.notes)}")
    print()
    counts = Counter(o.status for o in outcomes)
    print("summary: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + f" (of {len(outcomes)})")
    with_ref = [o for o in outcomes if math.isfinite(o.coord_mm)]
    if with_ref:
        print(f"compared with Gama: {len(with_ref)}; largest coordinate difference "
              f"{max(o.coord_mm for o in with_ref):.4f} mm")
    reasons: dict[str, list[str]] = defaultdict(list)
    for o in outcomes:
        if o.status in ("refused", "failed", "TRACEBACK"):
            reasons[f"{o.status}: {reason_key(o.message)}"].append(o.name)
    for k, names in sorted(reasons.items(), key=lambda kv: -len(kv[1])):
        print(f"  {len(names):3d}  {k}\n       {', '.join(names)}")
    return 1 if counts.get("TRACEBACK") else 0


if __name__ == "__main__":
    sys.exit(main())
