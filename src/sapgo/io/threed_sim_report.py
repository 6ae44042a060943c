"""Reports of THREED simulations: expected RMS against true errors
(in the layout of Wong 1975, Table 1), coverage, and every case's numbers."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np

from .. import __version__
from ..geometry import rad_to_arcsec
from ..threed import PARAMETERS, ThreedSimulation
from .threed_simulation_project import ThreedSimulationSetup

_ANGLES = ("omega", "phi", "kappa")


def _g(v, spec: str) -> str:
    """``v`` formatted by ``spec`` ("13.4g"), or "–" in its width where there
    is no finite number (no converged case; an overflow): a report prints no
    nan or inf as if it were a result."""
    width = int("".join(ch for ch in spec.split(".")[0] if ch.isdigit()) or 0)
    if v is None or not np.isfinite(v):
        return f"{'–':>{width}}"
    return format(v, spec)


def _converter(project: ThreedSimulationSetup, name: str) -> tuple[float, str]:
    """Factor from SI and unit label for one parameter's errors and σ."""
    if name in _ANGLES:
        return float(rad_to_arcsec(1.0)), "arcsec"
    if name == "scale":
        return project.ground_factor / project.model_factor, f"{project.units['model']}/{project.units['ground']}"
    return 1.0 / project.ground_factor, project.units["ground"]


def simulation_summary(project: ThreedSimulationSetup, sim: ThreedSimulation) -> dict[str, Any]:
    """Summary in declared units: per parameter expected RMS, true RMS, coverage."""
    cov = sim.coverage("a posteriori")
    rows = {}
    for k, name in enumerate(PARAMETERS):
        f, unit = _converter(project, name)
        entry = {"unit": unit, "true_value": float(sim.truth[k] * f),
                 "expected_rms_apriori": float(sim.expected_rms("a priori")[k] * f),
                 "expected_rms_aposteriori": float(sim.expected_rms("a posteriori")[k] * f),
                 "true_rms": float(sim.true_rms()[k] * f),
                 "max_abs_last_correction": float(np.max(np.abs(sim.last_corrections[:, k])) * f)}
        if name in cov:
            entry["coverage"] = [{"k": c.k, "observed": c.observed, "expected": c.expected, "low": c.low,
                                  "high": c.high, "consistent": c.consistent} for c in cov[name]]
        rows[name] = entry
    statuses = {s: sim.status.count(s) for s in sorted(set(sim.status))}
    shown = min(sim.cases, 5)
    first = {}
    for k, name in enumerate(PARAMETERS):
        f, _ = _converter(project, name)
        first[name] = {"sigma": (sim.std[:shown, k] * f).tolist(), "true_error": (sim.true_errors[:shown, k] * f).tolist(),
                       "last_correction": (sim.last_corrections[:shown, k] * f).tolist()}
    ok = sim.converged
    s0 = sim.sigma0[ok]
    return {"sapgo_version": __version__, "command": "threed-simulate", "project": str(project.path),
            "title": project.title, "units": dict(project.units), "cases": sim.cases, "seed": sim.seed,
            "control_points": len(project.control_ids), "redundancy": sim.redundancy, "status_counts": statuses,
            "converged": int(ok.sum()),
            "sigma0_predefined": sim.sigma0_apriori / project.model_factor,
            # Over the converged cases, as every other statistic (None when none converged).
            "sigma0_mean": float(np.mean(s0)) / project.model_factor if s0.size else None, "parameters": rows,
            "first_cases": first}


def simulation_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — THREED simulation: expected RMS errors against true errors\n")
    w(f"{summary['title']}\nproject: {summary['project']}\n")
    w(f"{summary['cases']} independent cases (seed {summary['seed']}), {summary['control_points']} control points; "
      f"iteration status: " + ", ".join(f"{k} {v}" for k, v in summary["status_counts"].items()) + "\n")
    converged = summary["status_counts"].get("converged", 0)
    left = summary["cases"] - converged
    if not converged:
        w(f"WARNING: no case converged ({', '.join(f'{v} {k}' for k, v in summary['status_counts'].items())}): "
          "no expected RMS, no true RMS, no coverage — no statistics (every case's numbers are in the cases "
          "table)\n")
    elif left:
        w(f"WARNING: {left} case(s) did not converge and are left out of the statistics below "
          "(their numbers are in the cases table)\n")
    s0 = summary.get("sigma0_mean")
    w(f"mean computed σ0 {_g(s0, '.4f').strip()} (predefined {summary['sigma0_predefined']:.4f}) "
      f"{summary['units']['model']}{' (over the converged cases)' if left and converged else ''}\n\n")
    exp = next((p["coverage"] for p in summary["parameters"].values() if "coverage" in p), None)
    exp_text = "" if exp is None else " / ".join(f"{100 * c['expected']:.1f}" for c in exp)
    w(f"  {'parameter':<8} {'unit':<7} {'expected RMS':>13} {'(a post.)':>11} {'true RMS':>11} {'max |last Δ|':>13}"
      f"   within 1σ / 2σ / 3σ (expected {exp_text} %)\n")
    for name, p in summary["parameters"].items():
        cov = p.get("coverage")
        ctext = "fixed" if cov is None else " / ".join(
            f"{_g(100 * c['observed'] if np.isfinite(c['observed']) else None, '5.1f')}"
            f"{'' if c['consistent'] or not converged else '*'}" for c in cov)
        w(f"  {name:<8} {p['unit']:<7} {_g(p['expected_rms_apriori'], '13.4g')} "
          f"{_g(p['expected_rms_aposteriori'], '11.4g')} {_g(p['true_rms'], '11.4g')} "
          f"{_g(p['max_abs_last_correction'], '13.3g')}   {ctext}\n")
    w("\n  expected RMS: σ predicted from the stated σ (a priori); (a post.): scaled by each case's computed σ0.\n"
      f"  coverage uses the a posteriori σ, as THREED printed it, against Student's t with the redundancy\n"
      f"  ({summary['redundancy']}) as degrees of freedom; * marks a fraction whose 99 % binomial interval\n"
      f"  excludes that expectation.\n")
    first = summary["first_cases"]
    shown = len(next(iter(first.values()))["sigma"])
    w(f"\nTRUE ERRORS AGAINST σ IN THE FIRST {shown} CASES (cf. Wong 1975, Table 1)\n")
    head = "".join(f"{'case ' + str(c + 1):>10}" for c in range(shown))
    w(f"  {'parameter':<8} {'':<15}{head}\n")
    for name, d in first.items():
        unit = summary["parameters"][name]["unit"]
        for label, key in (("σ", "sigma"), ("true error", "true_error"), ("last corr.", "last_correction")):
            w(f"  {name if key == 'sigma' else '':<8} {label + ' [' + unit + ']' if key == 'sigma' else label:<15}"
              + "".join(_g(v, "10.3g") for v in d[key]) + "\n")
    return out.getvalue()


def simulation_csv(project: ThreedSimulationSetup, sim: ThreedSimulation) -> str:
    """One row per case and parameter: estimate, σ, true error, last correction."""
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(["case", "parameter", "unit", "estimate", "sigma", "sigma_apriori", "true_error",
                 "last_correction", "sigma0", "status"])
    for c in range(sim.cases):
        for k, name in enumerate(PARAMETERS):
            f, unit = _converter(project, name)
            if name in _ANGLES:
                est = np.degrees(sim.estimates[c, k])
                unit_est = "deg"
            else:
                est, unit_est = sim.estimates[c, k] * f, unit
            wr.writerow([c, name, f"{unit_est}|{unit}", f"{est:.10g}", f"{sim.std[c, k] * f:.6g}",
                         f"{sim.std_apriori[c, k] * f:.6g}", f"{sim.true_errors[c, k] * f:.6g}",
                         f"{sim.last_corrections[c, k] * f:.6g}", f"{sim.sigma0[c] / project.model_factor:.6g}",
                         sim.status[c]])
    return buf.getvalue()
