"""Report of the VCE study (``sapgo simulate vce``): the variance factors
recovered from deliberately wrong weights, and σ and coverage before and after."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from .. import __version__
from ..simulate._vce_study import WEIGHTS, VceStudy


def vce_study_summary(st: VceStudy) -> dict[str, Any]:
    """Everything the report prints, JSON-ready (σ and errors in m)."""
    cov = {which: {w: [{"k": c.k, "observed": c.observed, "expected": c.expected, "low": c.low, "high": c.high,
                        "count": c.count, "consistent": c.consistent} for c in st.coverage(which, w)]
                   for w in WEIGHTS} for which in ("stations", "points")}
    rms = {which: dict(zip(("sigma", "true_error"), (a.tolist() for a in st.rms(which))))
           for which in ("stations", "points")}
    failed = [(i, s) for i, s in enumerate(st.status) if s != "ok"]
    s0 = st.sigma0[st.ok]
    return {
        "sapgo_version": __version__, "command": "simulate vce",
        "name": (f"Apollo 15 strip, all controls, σ_V {st.sigma_v:g} m/s; adjusted with tracking σ × "
                 f"{st.tracking_factor:g} and attitude σ × {st.attitude_factor:.4g}"),
        "method": st.method, "cases": st.cases, "seed": st.seed, "counted": st.n_ok,
        "failed": [{"case": i, "why": s} for i, s in failed],
        "recovery": st.recovery(),
        "mean_iterations": float(np.mean(st.iterations[st.ok])) if st.n_ok else math.nan,
        "sigma0_ratio": {w: float(np.median(s0[:, k])) if st.n_ok else math.nan for k, w in enumerate(WEIGHTS)},
        "coverage": cov, "rms": rms,
    }


def vce_study_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — variance-component estimation on the Apollo 15 strip\n")
    w(f"  {summary['name']}\n")
    w(f"  {'Förstner' if summary['method'] == 'foerstner' else 'Helmert'} VCE per observation group; {summary['counted']} of "
      f"{summary['cases']} cases counted (seed {summary['seed']}), "
      f"{summary['mean_iterations']:.1f} adjustments per case on average\n")
    for f in summary["failed"][:5]:
        w(f"  case {f['case']} not counted: {f['why']}\n")
    if len(summary["failed"]) > 5:
        w(f"  … and {len(summary['failed']) - 5} more cases not counted\n")
    w("\n  variance factors (multiply the stated variances; truth = what makes the stated σ right)\n")
    w(f"  {'group':<20}{'truth':>9}{'mean':>10}{'± s.e.':>9}{'σ reported':>12}{'spread':>9}"
      f"{'truth ±1σ':>11}{'±2σ':>7}{'95 % int.':>11}\n")
    for r in summary["recovery"]:
        w(f"  {r['group']:<20}{r['true']:>9.4g}{r['mean']:>10.4g}{r['mean_se']:>9.2g}{r['reported_std']:>12.3g}"
          f"{r['spread']:>9.3g}{r['within_1sigma']:>11.3f}{r['within_2sigma']:>7.3f}{r['within_interval']:>11.3f}\n")
    w("  (σ reported: RMS over the cases of each estimate's σ; spread: standard deviation of the estimates;\n"
      "   truth ±1σ/±2σ: fraction of cases whose true factor lies within 1σ/2σ of the estimate, 0.683/0.954 if\n"
      "   the estimate were normal with its reported σ; 95 % int.: fraction inside the scaled-χ² interval, 0.95)\n")
    w("\n  median m0/σ0: " + ", ".join(f"{wt} weights {summary['sigma0_ratio'][wt]:.4f}" for wt in WEIGHTS) + "\n")
    for which, label in (("stations", "exposure-station positions"), ("points", "ground points")):
        rms = summary["rms"][which]
        w(f"\n  {label}: RMS over cases and {which} [m]\n")
        w(f"    {'weights':<12}{'σX':>8}{'σY':>8}{'σZ':>8}{'error X':>10}{'error Y':>9}{'error Z':>9}\n")
        for k, wt in enumerate(WEIGHTS):
            sg, er = rms["sigma"][k], rms["true_error"][k]
            w(f"    {wt:<12}{sg[0]:8.2f}{sg[1]:8.2f}{sg[2]:8.2f}{er[0]:10.2f}{er[1]:9.2f}{er[2]:9.2f}\n")
        w("    coverage of the true errors by kσ (a posteriori σ; 99 % cluster-robust interval)\n")
        for wt in WEIGHTS:
            cells = "  ".join(f"{c['k']:g}σ {c['observed']:.3f} [{c['low']:.3f}, {c['high']:.3f}] "
                              f"(expect {c['expected']:.3f}){'' if c['consistent'] else ' ✗'}"
                              for c in summary["coverage"][which][wt])
            w(f"    {wt + ' weights':<20}{cells}\n")
    return out.getvalue()


def vce_study_csv(st: VceStudy) -> str:
    """One row per case: status, estimated factor and σ per group, m0/σ0 before and after."""
    head = ["case", "status"] + [f"{g} {q}" for g in st.groups for q in ("factor", "sigma")] + [
        f"m0/sigma0 {w}" for w in WEIGHTS] + ["adjustments"]
    rows = [",".join(head)]
    for c in range(st.cases):
        cells = [str(c), '"' + st.status[c].replace('"', "'") + '"']
        for k in range(len(st.groups)):
            cells += [repr(float(st.estimates[c, k])), repr(float(st.stds[c, k]))]
        cells += [repr(float(v)) for v in st.sigma0[c]] + [str(int(st.iterations[c]))]
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"
