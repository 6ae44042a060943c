"""THREED reports: text in the style of Wong (1974) Tables 13 and 14, CSV and JSON."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from .. import __version__
from ..geometry import format_dms, rad_to_arcsec
from ..statistics import variance_factor_test
from ..threed import PARAMETERS, ThreedResult
from .report import csv_table as _csv
from .report import verdict_lines
from .threed_project import ThreedProject

_ANGLES = ("omega", "phi", "kappa")
_SYMBOL = {"X_T": "X_T", "Y_T": "Y_T", "Z_T": "Z_T", "omega": "ω", "phi": "φ", "kappa": "κ", "scale": "λ"}


def _aggregates(std: np.ndarray) -> dict[str, dict[str, float]]:
    if std.size == 0:
        return {"rms": {}, "max": {}}
    return {"rms": dict(zip("XYZ", np.sqrt(np.mean(std ** 2, axis=0)).tolist())),
            "max": dict(zip("XYZ", np.max(std, axis=0).tolist()))}


def threed_summary(project: ThreedProject, result: ThreedResult) -> dict[str, Any]:
    """Everything the report shows, in the project's declared units.

    Keys are documented in the README ("THREED JSON output").
    """
    fm, fg = project.model_factor, project.ground_factor
    lsq = result.lsq
    par = {}
    for k, name in enumerate(PARAMETERS):
        if name in _ANGLES:
            conv, unit, sunit = np.degrees, "deg", "arcsec"
            v, s, s0 = conv(result.parameters[k]), rad_to_arcsec(result.parameters_std[k]), rad_to_arcsec(result.parameters_std_apriori[k])
        elif name == "scale":
            f = fg / fm
            unit = sunit = f"{project.units['model']}/{project.units['ground']}"
            v, s, s0 = result.parameters[k] * f, result.parameters_std[k] * f, result.parameters_std_apriori[k] * f
        else:
            unit = sunit = project.units["ground"]
            v, s, s0 = result.parameters[k] / fg, result.parameters_std[k] / fg, result.parameters_std_apriori[k] / fg
        par[name] = {"value": float(v), "unit": unit, "sigma": float(s), "sigma_apriori": float(s0),
                     "sigma_unit": sunit, "mode": result.parameter_modes[k]}
    free_idx = lsq.problem.unknown_index()["transformation"][0]
    flagged = lsq.validity(result.scale)
    history = []
    for it in lsq.history:
        entry = {"iteration": it.number, "sigma0": it.sigma0 / fm,
                 "max_correction_ratio": None if it.corrections is None else it.max_correction_ratio}
        if it.corrections is not None:
            corr = {}
            for k, name in enumerate(PARAMETERS):
                if free_idx[k] >= 0:
                    c = it.corrections[free_idx[k]]
                    corr[name] = float(rad_to_arcsec(c) if name in _ANGLES else c * fg / fm if name == "scale" else c / fg)
            entry["corrections"] = corr
        history.append(entry)
    ctrl = []
    for i, pid in enumerate(result.control_ids):
        X, s = result.control_adjusted[i] / fg, result.control_std[i] / fg
        v, vg = result.model_residuals[i] / fm, result.ground_residuals[i] / fg
        ctrl.append({"point": pid, "X": X[0], "Y": X[1], "Z": X[2], "sX": s[0], "sY": s[1], "sZ": s[2],
                     "vx": v[0], "vy": v[1], "vz": v[2], "vX": vg[0], "vY": vg[1], "vZ": vg[2]})
    pts = []
    for i, pid in enumerate(result.points_ids):
        X, s, e = result.points_ground[i] / fg, result.points_std[i] / fg, result.points_std_eq410[i] / fg
        pts.append({"point": pid, "role": project.roles.get(pid, "pass"), "X": X[0], "Y": X[1], "Z": X[2],
                    "sX": s[0], "sY": s[1], "sZ": s[2], "sX_eq410": e[0], "sY_eq410": e[1], "sZ_eq410": e[2]})
    checks = []
    for i, pid in enumerate(result.check_ids):
        d, s = result.check_errors[i] / fg, result.check_std[i] / fg
        checks.append({"point": pid, "dX": d[0], "dY": d[1], "dZ": d[2], "sX": s[0], "sY": s[1], "sZ": s[2],
                       "zX": d[0] / s[0], "zY": d[1] / s[1], "zZ": d[2] / s[2]})
    pass_std = np.array([[p["sX"], p["sY"], p["sZ"]] for p in pts if p["role"] == "pass"]).reshape(-1, 3)
    pass_eq = np.array([[p["sX_eq410"], p["sY_eq410"], p["sZ_eq410"]]
                        for p in pts if p["role"] == "pass"]).reshape(-1, 3)
    vt = variance_factor_test(lsq.sigma0, lsq.sigma0_apriori, lsq.redundancy)
    return {
        "sapgo_version": __version__, "command": "threed", "project": str(project.path), "title": project.title,
        "units": dict(project.units), "scale": result.scale,
        "status": lsq.status, "message": lsq.message, "converged": lsq.converged,
        "sigma0_predefined": lsq.sigma0_apriori / fm, "sigma0_computed": lsq.sigma0 / fm,
        "sigma0_test": None if vt is None else vt.as_dict(),
        "redundancy": lsq.redundancy, "n_observations": lsq.n_observations, "n_unknowns": lsq.n_unknowns,
        "control_points_used": len(result.control_ids),
        "verdict": lsq.verdict(result.scale).as_dict(),
        "validity": {"reliable": bool(not flagged.any()) and lsq.converged,
                     "summary": lsq.validity_summary(result.scale),
                     "flagged": [lsq.labels[i] for i in np.flatnonzero(flagged)]},
        "iterations": history, "parameters": par,
        "aggregates": {"adjusted_control_sigma": _aggregates(result.control_std / fg),
                       "transformed_pass_sigma": _aggregates(pass_std),
                       "transformed_pass_sigma_eq410": _aggregates(pass_eq)},
        "control_points": ctrl, "transformed_points": pts, "check_points": checks,
        "warnings": list(result.notes),
    }


def _f(x: float, nd: int) -> str:
    return f"{x:.{nd}f}"


def threed_text_report(summary: dict[str, Any], corrections: bool = False) -> str:
    """The text report: iteration log, Table 13 block, control and pass points."""
    u = summary["units"]
    mu, gu = u["model"], u["ground"]
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — THREED absolute orientation\n")
    w(f"{summary['title']}\nproject: {summary['project']}\n")
    w(f"units: model {mu}, ground {gu}; standard errors {summary['scale']} "
      f"({'scaled by the computed σ0' if summary['scale'] == 'a posteriori' else 'from the stated σ alone'})\n\n")
    w(verdict_lines(summary))
    w("\nITERATIONS\n")
    w(f"  {'iter':>4}  {'σ0 [' + mu + ']':>12}  {'max |Δ|/σ':>10}\n")
    for it in summary["iterations"]:
        r = it["max_correction_ratio"]
        w(f"  {it['iteration']:>4}  {it['sigma0']:>12.6f}  {'' if r is None else f'{r:10.3g}':>10}\n")
        if corrections and "corrections" in it:
            w("        Δ " + "  ".join(f"{_SYMBOL[k]} {v:+.4g}" for k, v in it["corrections"].items()) + "\n")
    w(f"  {summary['status'].replace('_', ' ')}: {summary['message']}\n")
    if corrections:
        w(f"  (corrections: X_T, Y_T, Z_T in {gu}; ω, φ, κ in arc-seconds; λ in {mu}/{gu})\n")

    w("\nACCURACY IN THE ABSOLUTE ORIENTATION (cf. Wong 1974, Table 13)\n")
    w(f"  {'Predefined σ0':<36}± {summary['sigma0_predefined']:.3f} {mu}\n")
    w(f"  {'Computed σ0':<36}  {summary['sigma0_computed']:.3f} {mu}\n")
    w(f"  {'Redundancy':<36}  {summary['redundancy']}\n")
    w(f"  {'No. of control points used':<36}  {summary['control_points_used']}\n\n")
    w(f"  {'parameter':<10} {'mode':<9} {'value':>22} {'σ':>18} {'σ a priori':>14}\n")
    for name, p in summary["parameters"].items():
        if name in _ANGLES:
            val = format_dms(np.radians(p["value"]), 1, degrees=True)
            sig = f"{format_dms(np.radians(p['sigma'] / 3600))} ({p['sigma']:.1f}\")"
            sig0 = f"{p['sigma_apriori']:.1f}\""
        elif name == "scale":
            val, sig, sig0 = f"{p['value']:.8f}", f"{p['sigma']:.3g}", f"{p['sigma_apriori']:.3g}"
        else:
            val, sig, sig0 = f"{p['value']:.3f} {gu}", f"{p['sigma']:.1f} {gu}", f"{p['sigma_apriori']:.1f} {gu}"
        if p["mode"] == "fixed":
            sig, sig0 = "fixed", ""
        w(f"  {_SYMBOL[name]:<10} {p['mode']:<9} {val:>22} {sig:>18} {sig0:>14}\n")
    if "scale" in summary["parameters"]:
        w(f"  (λ in {mu} per {gu})\n")
    agg = summary["aggregates"]
    w(f"\n  {'σ [' + gu + ']':<8} {'adjusted control':>22} {'transformed pass points':>34}\n")
    w(f"  {'':<8} {'largest':>10} {'rms':>10} {'largest':>10} {'rms':>10} {'largest (4.10)':>15}\n")
    for c in "XYZ":
        cells = [agg["adjusted_control_sigma"]["max"].get(c), agg["adjusted_control_sigma"]["rms"].get(c),
                 agg["transformed_pass_sigma"]["max"].get(c), agg["transformed_pass_sigma"]["rms"].get(c),
                 agg["transformed_pass_sigma_eq410"]["max"].get(c)]
        w(f"  {'σ' + c:<8} " + " ".join(f"{'—' if v is None else f'{v:.1f}':>10}" for v in cells[:4])
          + f" {'—' if cells[4] is None else f'{cells[4]:.1f}':>15}\n")

    w(f"\nCONTROL POINTS: adjusted ground coordinates ± σ [{gu}], residuals (computed − measured)\n")
    w(f"  {'point':>8} {'X':>12} {'Y':>12} {'Z':>10} {'σX':>7} {'σY':>7} {'σZ':>7}"
      f" {'vx':>8} {'vy':>8} {'vz':>8} [{mu}] {'vX':>7} {'vY':>7} {'vZ':>7} [{gu}]\n")
    for c in summary["control_points"]:
        w(f"  {c['point']:>8} {c['X']:12.2f} {c['Y']:12.2f} {c['Z']:10.2f} {c['sX']:7.1f} {c['sY']:7.1f} {c['sZ']:7.1f}"
          f" {c['vx']:8.4f} {c['vy']:8.4f} {c['vz']:8.4f}      {c['vX']:7.1f} {c['vY']:7.1f} {c['vZ']:7.1f}\n")
    if summary["transformed_points"]:
        w(f"\nGROUND COORDINATES OF PASS POINTS (cf. Wong 1974, Table 14) ± σ [{gu}]; σ by Eq. (4.10) in brackets\n")
        w(f"  {'point':>8} {'role':<6} {'X':>12} {'Y':>12} {'Z':>10} {'σX':>7} {'σY':>7} {'σZ':>7}   "
          f"{'(4.10)':>21}\n")
        for p in summary["transformed_points"]:
            w(f"  {p['point']:>8} {p['role']:<6} {p['X']:12.2f} {p['Y']:12.2f} {p['Z']:10.2f} {p['sX']:7.1f} {p['sY']:7.1f} {p['sZ']:7.1f}"
              f"   ({p['sX_eq410']:5.1f} {p['sY_eq410']:5.1f} {p['sZ_eq410']:5.1f})\n")
    if summary["check_points"]:
        w(f"\nCHECK POINTS: true error (transformed − known) [{gu}] and error/σ\n")
        for c in summary["check_points"]:
            w(f"  {c['point']:>8} {c['dX']:8.1f} {c['dY']:8.1f} {c['dZ']:8.1f}   {c['zX']:6.2f} {c['zY']:6.2f} {c['zZ']:6.2f}\n")
    return out.getvalue()


def threed_csv_tables(summary: dict[str, Any]) -> dict[str, str]:
    """CSV tables by file name: parameters, control points, transformed points, iterations."""
    par_rows = [{"parameter": k, **{c: v[c] for c in ("mode", "value", "unit", "sigma", "sigma_apriori", "sigma_unit")}}
                for k, v in summary["parameters"].items()]
    tables = {
        "parameters.csv": _csv(par_rows, ["parameter", "mode", "value", "unit", "sigma", "sigma_apriori", "sigma_unit"]),
        "control_points.csv": _csv(summary["control_points"],
                                   ["point", "X", "Y", "Z", "sX", "sY", "sZ", "vx", "vy", "vz", "vX", "vY", "vZ"]),
        "transformed_points.csv": _csv(summary["transformed_points"],
                                       ["point", "role", "X", "Y", "Z", "sX", "sY", "sZ", "sX_eq410", "sY_eq410", "sZ_eq410"]),
        "iterations.csv": _csv([{"iteration": i["iteration"], "sigma0": i["sigma0"],
                                 "max_correction_ratio": "" if i["max_correction_ratio"] is None else i["max_correction_ratio"]}
                                for i in summary["iterations"]], ["iteration", "sigma0", "max_correction_ratio"]),
    }
    # Always written (header only without check points), so a directory never
    # mixes this run's tables with an earlier run's.
    tables["check_points.csv"] = _csv(summary["check_points"],
                                      ["point", "dX", "dY", "dZ", "sX", "sY", "sZ", "zX", "zY", "zZ"])
    return tables
