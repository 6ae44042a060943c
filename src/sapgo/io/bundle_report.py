"""SAPGO-A reports: the outputs of Wong (1974) §3.1 as text, CSV and JSON.

The text report carries, in order: Wong's validity test in words by station
and point, the σ0 test, the iteration log (σ0 and the largest correction
ratio per iteration; every parameter's correction on request), the adjusted
exterior orientation ± σ (angles in degrees-minutes-seconds, σ in
arc-seconds), the adjusted ground coordinates ± σ with their error ellipsoids,
and the true errors at the check points.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from .. import __version__
from ..bundle import ANGLE_KINDS, EO_COMPONENTS, IO_COMPONENTS, BundleResult
from ..geometry import format_dms, rad_to_arcsec
from ..statistics import variance_factor_test
from .bundle_project import BundleProject
from .report import csv_table as _csv
from .report import verdict_lines

__all__ = ["bundle_csv_tables", "bundle_summary", "bundle_text_report"]

_ANG = ("omega", "phi", "kappa")
_SYM = {"X_c": "X_c", "Y_c": "Y_c", "Z_c": "Z_c", "omega": "ω", "phi": "φ", "kappa": "κ"}


def _eo_values(project: BundleProject, eo: np.ndarray, kind: str) -> dict[str, float]:
    """X_c, Y_c, Z_c in ground units; angles in degrees (values) or arc-seconds (σ, corrections)."""
    fg = project.ground_factor
    out = {}
    for k, c in enumerate(EO_COMPONENTS):
        if k < 3:
            out[c] = float(eo[k] / fg)
        else:
            out[c] = float(np.degrees(eo[k]) if kind == "value" else rad_to_arcsec(eo[k]))
    return out


def bundle_summary(project: BundleProject, result: BundleResult) -> dict[str, Any]:
    """Everything the report shows, in the project's declared units.

    Keys: see the module docstring of :mod:`sapgo.io.bundle_report` and the README.
    """
    fi, fs, fg = project.image_factor, project.image_sigma_factor, project.ground_factor
    lsq = result.lsq
    photos = []
    res = result.image_residuals
    ph_of = np.array(result.image_photo)
    for i, pid in enumerate(result.photo_ids):
        mine = res[ph_of == pid] if len(ph_of) else np.zeros((0, 2))
        rms = np.sqrt(np.mean(mine ** 2, axis=0)) / fs if len(mine) else np.full(2, np.nan)
        entry = {"photo": pid, "camera": result.photo_cameras[i],
                 **_eo_values(project, result.orientation[i], "value"),
                 **{"s" + k: v for k, v in _eo_values(project, result.orientation_std[i], "sigma").items()},
                 **{"s" + k + "_apriori": v for k, v in
                    _eo_values(project, result.orientation_std_apriori[i], "sigma").items()},
                 "fixed": [c for c, f in zip(EO_COMPONENTS, result.orientation_fixed[i]) if f],
                 "last_correction": {c: v for (c, v), f in zip(
                     _eo_values(project, result.orientation_last_correction[i], "sigma").items(),
                     result.orientation_fixed[i]) if not f},
                 "flagged": [c for c, f in zip(EO_COMPONENTS, result.orientation_flagged[i]) if f],
                 "image_points": int(np.sum(ph_of == pid)), "rms_vx": float(rms[0]), "rms_vy": float(rms[1])}
        photos.append(entry)
    cameras = []
    for m, cid in enumerate(result.camera_ids):
        v, s = result.interior[m] / fi, result.interior_std[m] / fi
        cameras.append({"camera": cid, "mode": result.camera_modes[m],
                        **dict(zip(IO_COMPONENTS, v.tolist())),
                        **{"s" + c: float(x) for c, x in zip(IO_COMPONENTS, s)},
                        "flagged": [c for c, f in zip(IO_COMPONENTS, result.interior_flagged[m]) if f]})
    ctrl_pos = {pid: k for k, pid in enumerate(result.control_ids)}
    points = []
    for j, pid in enumerate(result.point_ids):
        X, s = result.points[j] / fg, result.points_std[j] / fg
        entry = {"point": pid, "role": result.point_roles[j], "X": X[0], "Y": X[1], "Z": X[2],
                 "sX": s[0], "sY": s[1], "sZ": s[2], "fixed": bool(result.points_fixed[j].all()),
                 "covariance": (result.points_covariance[j] / fg ** 2).tolist(),
                 "ellipsoid": {"semi_axes": (result.ellipsoid_axes[j] / fg).tolist(),
                               "axes": result.ellipsoid_vectors[j].tolist(),
                               "azimuth": float(np.degrees(result.ellipsoid_azimuth[j])),
                               "elevation": float(np.degrees(result.ellipsoid_elevation[j]))},
                 "flagged": [c for c, f in zip("XYZ", result.points_flagged[j]) if f]}
        if pid in ctrl_pos:
            # Adjusted − given, for the known components only (None otherwise).
            d = result.control_residuals[ctrl_pos[pid]] / fg
            entry.update({k: float(v) if np.isfinite(v) else None for k, v in zip(("dX", "dY", "dZ"), d)})
        points.append(entry)
    checks = []
    for c, pid in enumerate(result.check_ids):
        X, d, s, z = (result.check_computed[c] / fg, result.check_errors[c] / fg, result.check_std[c] / fg,
                      result.check_z[c])
        checks.append({"point": pid, "rays": int(result.check_rays[c]), "X": X[0], "Y": X[1], "Z": X[2],
                       "dX": d[0], "dY": d[1], "dZ": d[2], "sX": s[0], "sY": s[1], "sZ": s[2],
                       "zX": z[0], "zY": z[1], "zZ": z[2]})

    def corrections(vec: np.ndarray) -> dict[str, Any]:
        st, pt, cm = result.corrections_by_block(vec)
        out: dict[str, Any] = {}
        for set_name, ids, comps, values in (("stations", result.photo_ids, EO_COMPONENTS, st),
                                             ("points", result.point_ids, ("X", "Y", "Z"), pt),
                                             ("cameras", result.camera_ids, IO_COMPONENTS, cm)):
            block = {}
            for bid, row in zip(ids, values):
                vals = {c: float(rad_to_arcsec(v) if c in _ANG else v / (fi if set_name == "cameras" else fg))
                        for c, v in zip(comps, row) if np.isfinite(v)}
                if vals:
                    block[bid] = vals
            out[set_name] = block
        return out

    history = []
    for it in lsq.history:
        entry = {"iteration": it.number, "sigma0": it.sigma0 / fs,
                 "max_correction_ratio": None if it.corrections is None else it.max_correction_ratio}
        if it.corrections is not None:
            entry["max_correction_ratio_estimated"] = it.ratio_estimated
            entry["corrections"] = corrections(it.corrections)
        history.append(entry)
    surface = []
    for kind, sid, val, sig, v in zip(result.surface_kind, result.surface_ids, result.surface_observed,
                                      result.surface_sigma, result.surface_residuals):
        angle = kind in ANGLE_KINDS
        surface.append({"kind": kind, "points": sid,
                        "value": float(np.degrees(val) if angle else val / fg),
                        "unit": "deg" if angle else project.units["ground"],
                        "sigma": float(rad_to_arcsec(sig) if angle else sig / fg),
                        "residual": float(rad_to_arcsec(v) if angle else v / fg),
                        "residual_unit": "arcsec" if angle else project.units["ground"],
                        "normalized": float(v / sig)})
    flagged = lsq.validity(result.scale)
    vt = variance_factor_test(lsq.sigma0, lsq.sigma0_apriori, lsq.redundancy)
    all_v = res.reshape(-1, 2) / fs
    ot = lsq.outlier_test(scale=result.scale)
    outliers = {**ot.as_dict(), "summary": ot.summary(),
                "table": ot.table(limit=20, only_flagged=True) if ot.count else "",
                "worst": [{"group": str(ot.group[i]), "id": str(ot.id[i]), "component": str(ot.component[i]),
                           "statistic": float(ot.statistic[i]), "redundancy_number": float(ot.redundancy_number[i]),
                           "flagged": bool(ot.flagged[i])} for i in ot.order()[:10] if ot.testable[i]]}
    return {
        "sapgo_version": __version__, "command": "adjust", "project": str(project.path), "title": project.title,
        "units": dict(project.units), "scale": result.scale,
        "status": lsq.status, "message": lsq.message, "converged": lsq.converged,
        "sigma0_predefined": lsq.sigma0_apriori / fs, "sigma0_computed": lsq.sigma0 / fs,
        "sigma0_test": None if vt is None else vt.as_dict(),
        "redundancy": lsq.redundancy, "n_observations": lsq.n_observations, "n_unknowns": lsq.n_unknowns,
        "condition": lsq.condition,
        "counts": dict(result.counts),
        "verdict": result.verdict(outliers=ot).as_dict(),
        "validity": {"reliable": bool(lsq.converged and not flagged.any()), "summary": result.validity_text,
                     "flagged": [lsq.labels[i] for i in np.flatnonzero(flagged)],
                     "stations": [p for p, f in zip(result.photo_ids, result.orientation_flagged) if f.any()],
                     "points": [p for p, f in zip(result.point_ids, result.points_flagged) if f.any()],
                     "cameras": [c for c, f in zip(result.camera_ids, result.interior_flagged) if f.any()]},
        "iterations": history,
        "image_residuals_rms": {"x": float(np.sqrt(np.mean(all_v[:, 0] ** 2))) if len(all_v) else None,
                                "y": float(np.sqrt(np.mean(all_v[:, 1] ** 2))) if len(all_v) else None},
        "cameras": cameras, "photos": photos, "points": points, "check_points": checks,
        "surface_observations": surface, "outliers": outliers, "warnings": list(result.notes),
    }


def _sig(v: float, fixed: bool, nd: int = 3) -> str:
    return "fixed" if fixed else f"{v:.{nd}f}"


def bundle_text_report(summary: dict[str, Any], corrections: bool = False) -> str:
    """The text report in the order of SAPGO-A's outputs (Wong 1974, §3.1)."""
    u = summary["units"]
    iu, su, gu = u["image"], u["image_sigma"], u["ground"]
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — SAPGO-A simultaneous adjustment of photogrammetric and geodetic "
      "observations\n")
    w(f"{summary['title']}\nproject: {summary['project']}\n")
    w(f"units: image {iu} (σ {su}), ground {gu}; angles in DMS, their σ in arc-seconds; standard errors "
      f"{summary['scale']} ({'scaled by the computed σ0' if summary['scale'] == 'a posteriori' else 'from the stated σ alone'})\n\n")
    w(verdict_lines(summary))
    w(summary["outliers"]["summary"] + "\n")
    if summary["outliers"]["table"]:
        w(summary["outliers"]["table"] + "\n")

    c = summary["counts"]
    w("\nBLOCK\n")
    w(f"  photos {c['photos']} ({c['photos_fixed']} fixed), cameras {c['cameras']}, control points "
      f"{c['control_points']} ({c['control_points_fixed']} fixed), "
      + (f"horizontal control {c['horizontal_control']}, vertical control {c['vertical_control']}, "
         if c.get("horizontal_control") or c.get("vertical_control") else "")
      + f"pass points {c['pass_points']}, check points {c['check_points']}\n")
    w(f"  image points {c['image_observations']}, station positions {c['station_positions']}, attitudes "
      f"{c['attitudes']}, ranges {c['ranges']}, surface observations {c['surface_observations']}\n")
    w(f"  observations {summary['n_observations']}, unknowns {summary['n_unknowns']}, redundancy "
      f"{summary['redundancy']}; σ0 predefined {summary['sigma0_predefined']:.3f} {su}, computed "
      f"{summary['sigma0_computed']:.3f} {su}\n")

    w("\nITERATIONS\n")
    w(f"  {'iter':>4}  {'σ0 [' + su + ']':>12}  {'max |Δ|/σ':>10}\n")
    for it in summary["iterations"]:
        r = it["max_correction_ratio"]
        rs = "" if r is None else ("≈" if it.get("max_correction_ratio_estimated") else "") + f"{r:.3g}"
        w(f"  {it['iteration']:>4}  {it['sigma0']:>12.4f}  {rs:>10}\n")
        if corrections and "corrections" in it:
            cor = it["corrections"]
            for pid, vals in cor["stations"].items():
                w(f"        photo {pid:<8} " + "  ".join(f"{_SYM[k]} {v:+.4g}" for k, v in vals.items()) + "\n")
            for pid, vals in cor["points"].items():
                w(f"        point {pid:<8} " + "  ".join(f"{k} {v:+.4g}" for k, v in vals.items()) + "\n")
            for cid, vals in cor["cameras"].items():
                w(f"        camera {cid:<7} " + "  ".join(f"{k} {v:+.4g}" for k, v in vals.items()) + "\n")
    w(f"  {summary['status'].replace('_', ' ')}: {summary['message']}\n")
    if any(it.get("max_correction_ratio_estimated") for it in summary["iterations"]):
        w("  (≈: σ not computed in that iteration — a large block — and the ratio shown is against σ at the\n"
          "   solution; σ is computed wherever the ratio could stop the iteration, so every stopping decision\n"
          "   uses the current σ)\n")
    if corrections:
        w(f"  (corrections: X_c, Y_c, Z_c and points in {gu}; ω, φ, κ in arc-seconds; cameras in {iu})\n")

    if any(cm["mode"] != "fixed" for cm in summary["cameras"]):
        w(f"\nCAMERAS ± σ [{iu}]\n")
        for cm in summary["cameras"]:
            fx = cm["mode"] == "fixed"
            w(f"  {cm['camera']:<10} {cm['mode']:<9} x_p {cm['x_p']:.4f} ± {_sig(cm['sx_p'], fx, 4)}   "
              f"y_p {cm['y_p']:.4f} ± {_sig(cm['sy_p'], fx, 4)}   f {cm['f']:.4f} ± {_sig(cm['sf'], fx, 4)}\n")

    w(f"\nEXTERIOR ORIENTATION ± σ (X_c, Y_c, Z_c in {gu}; σ of ω, φ, κ in arc-seconds; * last correction > σ)\n")
    w(f"  {'photo':>8} {'X_c':>12} {'σ':>6}  {'Y_c':>12} {'σ':>6}  {'Z_c':>10} {'σ':>6} "
      f" {'ω':>14} {'σ':>5}  {'φ':>14} {'σ':>5}  {'κ':>15} {'σ':>5}\n")
    for p in summary["photos"]:
        fixed, flag = set(p["fixed"]), set(p["flagged"])

        def cell(k: str, width: int) -> str:
            if k in fixed:
                return f"{'fixed':>{width - 1}} "
            return f"{p['s' + k]:>{width - 1}.{3 if k[0] in 'XYZ' else 1}f}" + ("*" if k in flag else " ")
        w(f"  {p['photo']:>8} {p['X_c']:12.3f} {cell('X_c', 7)} {p['Y_c']:12.3f} {cell('Y_c', 7)}"
          f" {p['Z_c']:10.3f} {cell('Z_c', 7)}"
          f" {format_dms(np.radians(p['omega']), 1, degrees=True):>14} {cell('omega', 6)}"
          f" {format_dms(np.radians(p['phi']), 1, degrees=True):>14} {cell('phi', 6)}"
          f" {format_dms(np.radians(p['kappa']), 1, degrees=True):>15} {cell('kappa', 6)}\n")

    w(f"\nGROUND POINTS ± σ [{gu}] and error ellipsoids (1σ semi-axes a ≥ b ≥ c; azimuth and elevation of a "
      "in degrees)\n")
    rw = max([7] + [len(p["role"]) for p in summary["points"]])
    w(f"  {'point':>8} {'role':<{rw}} {'X':>12} {'Y':>12} {'Z':>10} {'σX':>7} {'σY':>7} {'σZ':>7}"
      f"  {'a':>7} {'b':>7} {'c':>7} {'az':>6} {'el':>5}\n")
    for p in summary["points"]:
        if p["fixed"]:
            w(f"  {p['point']:>8} {p['role']:<{rw}} {p['X']:12.3f} {p['Y']:12.3f} {p['Z']:10.3f} {'fixed':>23}\n")
            continue
        e = p["ellipsoid"]
        mark = "*" if p["flagged"] else " "
        w(f"  {p['point']:>8} {p['role']:<{rw}} {p['X']:12.3f} {p['Y']:12.3f} {p['Z']:10.3f} {p['sX']:7.3f}"
          f" {p['sY']:7.3f} {p['sZ']:7.3f}{mark} {e['semi_axes'][0]:7.3f} {e['semi_axes'][1]:7.3f}"
          f" {e['semi_axes'][2]:7.3f} {e['azimuth']:6.1f} {e['elevation']:5.1f}\n")
    ctrl = [p for p in summary["points"] if "dX" in p]
    if ctrl:
        w(f"\nCONTROL POINTS: adjusted − given [{gu}]\n")
        for p in ctrl:
            w(f"  {p['point']:>8} " + " ".join("        —" if p[k] is None else f"{p[k]:9.3f}"
                                               for k in ("dX", "dY", "dZ")) + "\n")
    if summary["surface_observations"]:
        w(f"\nSURFACE OBSERVATIONS: residuals (computed − observed; angles in arc-seconds, lengths in {gu})\n")
        w(f"  {'kind':<18} {'points':<24} {'value':>14} {'σ':>8} {'residual':>9} {'v/σ':>6}\n")
        for o in summary["surface_observations"]:
            val = (format_dms(np.radians(o["value"]), 1, degrees=True) if o["unit"] == "deg"
                   else f"{o['value']:.4f}")
            w(f"  {o['kind']:<18} {o['points']:<24} {val:>14} {o['sigma']:8.3f} {o['residual']:9.3f}"
              f" {o['normalized']:6.2f}\n")
    if summary["check_points"]:
        w(f"\nCHECK POINTS: true error (intersected − known) [{gu}], its σ (image coordinates, adjusted orientation "
          "and known coordinates), and error/σ\n")
        w(f"  {'point':>8} {'rays':>4} {'dX':>9} {'dY':>9} {'dZ':>9} {'σX':>8} {'σY':>8} {'σZ':>8}"
          f" {'dX/σ':>6} {'dY/σ':>6} {'dZ/σ':>6}\n")
        for p in summary["check_points"]:
            w(f"  {p['point']:>8} {p['rays']:>4} {p['dX']:9.3f} {p['dY']:9.3f} {p['dZ']:9.3f} {p['sX']:8.3f}"
              f" {p['sY']:8.3f} {p['sZ']:8.3f} {p['zX']:6.2f} {p['zY']:6.2f} {p['zZ']:6.2f}\n")
        z = np.array([[p["zX"], p["zY"], p["zZ"]] for p in summary["check_points"]])
        w(f"  rms of error/σ: {np.sqrt(np.mean(z[:, 0] ** 2)):.2f} {np.sqrt(np.mean(z[:, 1] ** 2)):.2f} "
          f"{np.sqrt(np.mean(z[:, 2] ** 2)):.2f} (expected about 1)\n")
    return out.getvalue()


def bundle_csv_tables(summary: dict[str, Any], result: BundleResult, project: BundleProject) -> dict[str, str]:
    """CSV tables by file name: photos, points, check points, cameras, iterations, image and surface
    residuals (every table written, header only when empty)."""
    eo_cols = list(EO_COMPONENTS) + ["s" + c for c in EO_COMPONENTS]
    photos = [{**{k: p[k] for k in ["photo", "camera"] + eo_cols},
               "fixed": " ".join(p["fixed"]), "flagged": " ".join(p["flagged"]),
               **{"d" + c: p["last_correction"].get(c) for c in EO_COMPONENTS},
               "rms_vx": p["rms_vx"], "rms_vy": p["rms_vy"]} for p in summary["photos"]]
    points = [{**p, "a": p["ellipsoid"]["semi_axes"][0], "b": p["ellipsoid"]["semi_axes"][1],
               "c": p["ellipsoid"]["semi_axes"][2], "azimuth": p["ellipsoid"]["azimuth"],
               "elevation": p["ellipsoid"]["elevation"], "flagged": " ".join(p["flagged"]),
               "fixed": "yes" if p["fixed"] else "",
               **{f"c{a}{b}": p["covariance"]["XYZ".index(a)]["XYZ".index(b)] for a, b in ("XY", "XZ", "YZ")}}
              for p in summary["points"]]
    res = result.image_residuals / project.image_sigma_factor
    image = [{"photo": a, "point": b, "vx": float(v[0]), "vy": float(v[1])}
             for a, b, v in zip(result.image_photo, result.image_point, res)]
    cams = [{k: cm[k] for k in ("camera", "mode", "x_p", "y_p", "f", "sx_p", "sy_p", "sf")}
            for cm in summary["cameras"]]
    return {
        "photos.csv": _csv(photos, ["photo", "camera"] + eo_cols + ["fixed", "flagged"]
                           + ["d" + c for c in EO_COMPONENTS] + ["rms_vx", "rms_vy"]),
        "points.csv": _csv(points, ["point", "role", "X", "Y", "Z", "sX", "sY", "sZ", "cXY", "cXZ", "cYZ",
                                    "a", "b", "c", "azimuth", "elevation", "dX", "dY", "dZ", "fixed", "flagged"]),
        "check_points.csv": _csv(summary["check_points"], ["point", "rays", "X", "Y", "Z", "dX", "dY", "dZ",
                                                           "sX", "sY", "sZ", "zX", "zY", "zZ"]),
        "cameras.csv": _csv(cams, ["camera", "mode", "x_p", "y_p", "f", "sx_p", "sy_p", "sf"]),
        "iterations.csv": _csv([{"iteration": i["iteration"], "sigma0": i["sigma0"],
                                 "max_correction_ratio": i["max_correction_ratio"]}
                                for i in summary["iterations"]], ["iteration", "sigma0", "max_correction_ratio"]),
        "image_residuals.csv": _csv(image, ["photo", "point", "vx", "vy"]),
        "surface_residuals.csv": _csv(summary["surface_observations"],
                                      ["kind", "points", "value", "unit", "sigma", "residual", "residual_unit",
                                       "normalized"]),
        "outliers.csv": _outliers_csv(result),
    }


def _outliers_csv(result: BundleResult) -> str:
    """Every observation's redundancy number and standardized residual (w a
    priori, τ a posteriori), worst first."""
    ot = result.lsq.outlier_test(scale=result.scale)
    name = "tau" if ot.scale == "a posteriori" else "w"
    rows = [{"group": str(ot.group[i]), "id": str(ot.id[i]), "component": str(ot.component[i]),
             "redundancy_number": float(ot.redundancy_number[i]),
             name: float(ot.statistic[i]) if ot.testable[i] else None,
             "flagged": "yes" if ot.flagged[i] else ("" if ot.testable[i] else "not testable")}
            for i in ot.order()]
    return _csv(rows, ["group", "id", "component", "redundancy_number", name, "flagged"])
