"""Adjust every Krumm-format network under a directory and compare with its
published result.

Usage::

    python bench/krumm_collection.py DIR [--verbose]

Every ``*.dat`` under DIR (GNU Gama's ``tests/krumm/input/{1D,2D,3D}``, F.
Krumm's *Geodetic Network Adjustment Examples*) is read with
:func:`sapgo.io.krumm.read_krumm`, adjusted, and compared with the ``.adj``
file beside it where there is one. One line per network: name, status, the
largest difference of an adjusted coordinate from the published one in units
of the last printed digit (≤ 0.5: it rounds to the printed value), the
largest deviation of a standard deviation from the published one (where that
is printed to at least 50 units of its last digit, so that its rounding is
below 1 %) and notes; then a summary.

The ``.adj`` files: ``id H correction σ`` (1-D), ``id x c σ y c σ σ_P``
(2-D), ``id x c σ y c σ z c σ σ_P`` (3-D); lines starting with ``#`` are
comments; σ in mm (1-D) or cm (2-D, 3-D); the published σ are a posteriori
(``m0² N⁻¹`` with the computed m0), so those are compared. A network
*reproduces* its result when every coordinate rounds to the printed digits,
every σ so printed is within 2 %, and every σ printed to fewer digits rounds
to it within one unit of its last digit.

Each network is iterated until every correction is below ``--correction-tol``
(default 10⁻⁶) times its σ: the published digits reach 10⁻⁴ σ, below the
solver's default stopping rule (10⁻³ σ), which leaves a slowly (linearly)
converging network with blunders (BlankenbachWillert3D) 0.7 of a printed digit
from its limit. Published ids that are not points of the network are matched
to the one point whose adjusted coordinates agree with every printed digit,
and reported.

Statuses: ``reproduced``, ``differs``, ``adjusted`` (no published
coordinates to compare), ``refused`` (the reader's one-line reason) and
``failed`` (the adjustment raised: the reason).

Exit status 0 when no network ``differs`` or ``failed``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sapgo.errors import InputError, SapgoError
from sapgo.io.krumm import krumm_problem, read_krumm
from sapgo.lsq import solve

#: Unit of the published σ [m], by dimension.
SIGMA_UNIT = {1: 1e-3, 2: 1e-2, 3: 1e-2}
#: Tokens of an .adj line, by dimension.
ADJ_TOKENS = {1: 4, 2: 8, 3: 11}


@dataclass
class Outcome:
    name: str
    status: str
    coord_units: float = math.nan
    sigma_dev: float = math.nan
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0


def decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


def read_adj(path: Path, dim: int) -> tuple[dict[str, list[tuple[str, str]]], list[str]]:
    """Point id → per coordinate (value, σ) as printed; and notes on what
    could not be read."""
    out: dict[str, list[tuple[str, str]]] = {}
    notes: list[str] = []
    text = path.read_text(encoding="utf-8")
    if text.lstrip().startswith("<"):
        return out, [".adj holds no published coordinates (XML)"]
    bad = 0
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].replace("\u2212", "-").strip()
        if not line:
            continue
        tok = line.split()
        if len(tok) != ADJ_TOKENS[dim]:
            bad += 1
            continue
        out[tok[0]] = [(tok[1 + 3 * k], tok[3 + 3 * k]) for k in range(dim)]
    if bad:
        notes.append(f"{bad} .adj line(s) of unexpected form")
    return out, notes


def rounds_to(value: float, text: str) -> bool:
    """Whether ``value`` agrees with the printed ``text`` to its last digit."""
    return abs(value - float(text)) <= 0.5 * 10.0 ** -decimals(text) + 1e-9


def match_by_coordinates(coords: list[tuple[str, str]], values: np.ndarray, taken: set[int]) -> int | None:
    """The one point whose adjusted coordinates all round to the printed ones."""
    hits = [i for i in range(values.shape[0]) if i not in taken
            and all(rounds_to(values[i, k], v) for k, (v, _) in enumerate(coords))]
    return hits[0] if len(hits) == 1 else None


def compare(path: Path, correction_tol: float) -> Outcome:
    name = f"{path.parent.name}/{path.stem}"
    t0 = time.perf_counter()
    try:
        net = read_krumm(path)
    except InputError as exc:
        return Outcome(name, "refused", notes=[exc.reason if exc.line is None and exc.field is None
                                               else str(exc).split(": ", 1)[-1]])
    try:
        problem = krumm_problem(net)
        result = solve(problem, correction_tol=correction_tol)
    except SapgoError as exc:
        return Outcome(name, "failed", notes=[str(exc)], seconds=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    notes = [] if result.converged else [f"not converged: {result.message}"]
    adj_path = path.with_suffix(".adj")
    if not adj_path.exists():
        return Outcome(name, "adjusted", notes=notes + [f"no .adj; m0/σ0 = {result.sigma0 / net.sigma0:.3g}, "
                                                        f"{result.iterations} iterations"], seconds=seconds)
    dim = net.dimension
    adj, adj_notes = read_adj(adj_path, dim)
    notes += adj_notes
    if not adj:
        return Outcome(name, "adjusted", notes=notes, seconds=seconds)
    ps = problem.parameter_sets["points"]
    pos = {p: i for i, p in enumerate(ps.ids)}
    values = result.values["points"]
    post = result.std("points", "a posteriori")
    unit = SIGMA_UNIT[dim]
    # An .adj id that is not a point of the network (Ghilani21_1's are cut
    # short: "10" for 102) is matched to the one point whose adjusted
    # coordinates agree with every printed digit, and said so.
    rows: list[tuple[int, list[tuple[str, str]]]] = []
    missing, renamed = [], []
    taken = {pos[pid] for pid in adj if pid in pos}
    for pid, coords in adj.items():
        if pid in pos:
            rows.append((pos[pid], coords))
            continue
        i = match_by_coordinates(coords, values, taken)
        if i is None:
            missing.append(pid)
        else:
            taken.add(i)
            renamed.append(f"'{pid}' = {ps.ids[i]}")
            rows.append((i, coords))
    if renamed:
        notes.append(".adj ids not in the network, matched by their coordinates (every printed digit): "
                     + ", ".join(renamed))
    if missing:
        notes.append(f".adj ids not in the network: {', '.join(missing)}")
    worst_c, worst_s, sigma_ok = 0.0, 0.0, True
    compared = 0
    for i, coords in rows:
        for k, (val, sig) in enumerate(coords):
            compared += 1
            step = 10.0 ** -decimals(val)
            worst_c = max(worst_c, abs(values[i, k] - float(val)) / step)
            s_pub, s_step = float(sig), 10.0 ** -decimals(sig)
            s_cmp = post[i, k] / unit
            if s_pub >= 50 * s_step:
                dev = abs(s_cmp / s_pub - 1.0)
                worst_s = max(worst_s, dev)
                sigma_ok &= dev <= 0.02
            else:
                sigma_ok &= abs(s_cmp - s_pub) <= s_step * (1 + 1e-9)
    if not compared:
        return Outcome(name, "adjusted", notes=notes, seconds=seconds)
    ok = worst_c <= 0.5 + 1e-6 and sigma_ok and result.converged and not missing
    return Outcome(name, "reproduced" if ok else "differs", worst_c, worst_s, notes, seconds)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("--correction-tol", type=float, default=1e-6,
                    help="stop when every correction is below this times its σ (default 1e-6: the printed digits "
                         "reach 1e-4 σ, finer than the solver's default 1e-3)")
    args = ap.parse_args(argv)
    paths = sorted(args.directory.rglob("*.dat"))
    if not paths:
        print(f"no .dat files under {args.directory}", file=sys.stderr)
        return 2
    outcomes = [compare(p, args.correction_tol) for p in paths]
    width = max(len(o.name) for o in outcomes)
    print(f"{'network':<{width}}  {'status':<10}  {'coord [digit]':>13}  {'σ dev':>7}  notes")
    for o in outcomes:
        c = f"{o.coord_units:.3f}" if math.isfinite(o.coord_units) else "-"
        s = f"{100 * o.sigma_dev:.2f}%" if math.isfinite(o.sigma_dev) else "-"
        print(f"{o.name:<{width}}  {o.status:<10}  {c:>13}  {s:>7}  {'; '.join(o.notes)}")
    counts: dict[str, int] = {}
    for o in outcomes:
        counts[o.status] = counts.get(o.status, 0) + 1
    print(f"\n{len(outcomes)} networks: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) +
          f"; {sum(o.seconds for o in outcomes):.1f} s in all")
    return 0 if not (counts.get("differs") or counts.get("failed")) else 1


if __name__ == "__main__":
    raise SystemExit(main())
