"""Reports of Monte Carlo studies of SAPGO-A (``sapgo simulate``): expected RMS
against true errors and last corrections in the layout of Wong (1974)
Tables 2–7, coverage, χ² (NEES) and trend tests, and every case's numbers;
and the control-effectiveness table behind Figs 9–11.

Lengths in metres, angles in arc-seconds.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from .. import __version__
from ..geometry import rad_to_arcsec
from ..simulate import AXES, ControlEffectiveness, StudyResult, TrackingModel, cases_table, points_table
from .report import csv_table

#: Cases shown individually, as the seeds' tables show five.
SHOWN = 5


def _coverage(cov) -> list[dict[str, Any]]:
    return [{"k": c.k, "observed": c.observed, "expected": c.expected, "low": c.low, "high": c.high,
             "count": c.count, "consistent": c.consistent} for c in cov]


def _errors(result: StudyResult) -> dict[str, Any]:
    e = result.study.errors
    t = e.tracking
    if isinstance(t, TrackingModel):
        tracking = {"sigma_v": t.sigma_v, "interval_s": t.interval, "timing_sigma_s": t.sigma_t,
                    "correlation": t.correlation}
    else:
        tracking = None if t is None else {"sigma_m": t}
    if e.tracking_truth is not None and tracking is not None:
        tracking["errors_drawn_from"] = e.tracking_truth.correlation
    att = None if e.attitude_sigma is None else [float(rad_to_arcsec(a)) for a in e.attitude_sigma]
    return {"image_sigma_um": e.image_sigma * 1e6, "tracking": tracking, "altimeter_sigma_m": e.altimeter_sigma,
            "attitude_sigma_arcsec": att, "fixed_photos": list(e.fixed_photos),
            "fixed_components": {k: list(v) for k, v in e.fixed_components},
            "control": e.control if isinstance(e.control, str) else list(e.control),
            "check": e.check if isinstance(e.check, str) else list(e.check)}


def study_summary(result: StudyResult) -> dict[str, Any]:
    """Everything the report shows, as plain data (metres; JSON-ready)."""
    st, truth = result.study, result.truth
    cfg = st.config
    ids = list(truth.photo_ids)
    K, ok = len(result.cases), result.n_converged
    exp, true, corr = result.expected_rms(), result.true_rms(), result.correction_rms()
    flag = result.flagged_fraction()
    nees = {n.station: n for n in result.nees()}
    stations = []
    for k, sid in enumerate(ids):
        row: dict[str, Any] = {"station": sid}
        free = bool(np.any(exp[k, :3] > 0)) if ok else False
        for a, ax in enumerate(AXES):
            row[f"expected_{ax}"] = float(exp[k, a]) if ok else None
            row[f"true_rms_{ax}"] = float(true[k, a]) if ok else None
            row[f"last_correction_rms_{ax}"] = float(corr[k, a]) if ok else None
            row[f"flagged_{ax}"] = float(flag[k, a]) if ok else None
        if free:
            c3 = result.coverage(station=k)[2]
            row["within_3sigma"] = c3.observed
            row["within_3sigma_consistent"] = c3.consistent
            if sid in nees:
                row["nees_mean"], row["nees_p"] = nees[sid].mean, nees[sid].p_value
        stations.append(row)
    cp = truth.centre_point
    pexp, ptrue = result.expected_rms("points"), result.true_rms("points")
    centre = [{"photo": sid, "point": truth.point_ids[cp[k]],
               **{f"expected_{ax}": float(pexp[cp[k], a]) if ok else None for a, ax in enumerate(AXES)},
               **{f"true_rms_{ax}": float(ptrue[cp[k], a]) if ok else None for a, ax in enumerate(AXES)}}
              for k, sid in enumerate(ids)]
    shown = result.cases[:SHOWN]
    first = {ax: {"true_error": [c.eo_error[:, a].tolist() for c in shown],
                  "last_correction": [c.eo_correction[:, a].tolist() for c in shown],
                  "sigma": [c.eo_std[:, a].tolist() for c in shown]} for a, ax in enumerate(AXES)}
    iterations = [c.iterations for c in result.cases]
    histories = [{"case": c.case, "status": c.status, "sigma0_um": (c.history_sigma0 * 1e6).tolist(),
                  "max_correction_ratio": c.history_ratio.tolist()} for c in shown]
    return {
        "sapgo_version": __version__, "command": "simulate", "study": st.name,
        "configuration": {"photos": truth.n_photos, "strips": cfg.strips, "focal_length_mm": cfg.focal_length * 1e3,
                          "format_mm": [f * 1e3 for f in np.atleast_1d(cfg.format_size).tolist()],
                          "altitude_km": cfg.altitude / 1e3, "forward_overlap": cfg.forward_overlap,
                          "pass_points": truth.n_points, "image_points": int(truth.obs_photo.size),
                          "pattern": f"{cfg.grid}×{cfg.grid}"},
        "errors": _errors(result),
        "cases": K, "seed": st.seed, "converged": ok, "seconds": result.seconds, "scale": st.scale,
        "status_counts": {s: result.status.count(s) for s in sorted(set(result.status))},
        "iterations": {"min": int(min(iterations)), "max": int(max(iterations)),
                       "mean": float(np.mean(iterations))},
        "verdict": result.verdict(),
        "coverage_stations": _coverage(result.coverage()) if ok else [],
        "coverage_centre_points": _coverage(result.coverage("points")) if ok else [],
        "trend": [{"axis": t.axis, "slope_rms": t.slope_rms, "predicted_rms": t.predicted_rms,
                   "mean_z2": t.mean_z2, "p_value": t.p_value, "consistent": t.consistent} for t in result.trend()],
        "stations": stations, "centre_points": centre, "first_cases": first, "iteration_histories": histories,
    }


def _f(v, fmt: str = ".0f", width: int = 6) -> str:
    if v is None or not np.isfinite(v):
        return f"{'–':>{width}}"
    s = format(v, fmt)
    if s.startswith("-") and float(s) == 0:  # no "-0"
        s = s[1:]
    return f"{s:>{width}}"


def study_text_report(summary: dict[str, Any]) -> str:
    """The study as text: verdict first, then Tables 2–7 and the statistics."""
    out = io.StringIO()
    w = out.write
    c, e = summary["configuration"], summary["errors"]
    w(f"sapgo {summary['sapgo_version']} — Monte Carlo study of SAPGO-A\n{summary['study']}\n\n")
    w(f"  {c['photos']} photos ({c['strips']} strip{'s' if c['strips'] != 1 else ''}), f {c['focal_length_mm']:.1f} mm, "
      f"altitude {c['altitude_km']:.1f} km, {100 * c['forward_overlap']:.0f} % overlap, "
      f"{c['pattern']} pass-point pattern: {c['pass_points']} pass points, {c['image_points']} image points\n")
    tr = e["tracking"]
    ctl = [f"image ±{e['image_sigma_um']:g} µm"]
    if tr is not None:
        ctl.append((f"tracking σ_V ±{tr['sigma_v']:g} m/s (weighted {tr['correlation']}"
                    + (f", errors drawn {tr['errors_drawn_from']})" if "errors_drawn_from" in tr else ")"))
                   if "sigma_v" in tr else f"tracking ±{tr['sigma_m']:g} m")
    if e["altimeter_sigma_m"] is not None:
        ctl.append(f"altimeter ±{e['altimeter_sigma_m']:g} m")
    if e["attitude_sigma_arcsec"] is not None:
        ctl.append("attitude ±" + "/".join(f"{a:g}" for a in e["attitude_sigma_arcsec"]) + "″ (ω/φ/κ)")
    held = ", ".join([f"photo {p}" for p in e["fixed_photos"]]
                     + [f"photo {p} ({'/'.join(n for n, m in zip(('X_c', 'Y_c', 'Z_c', 'ω', 'φ', 'κ'), mask) if m)})"
                        for p, mask in e["fixed_components"].items()])
    w(f"  observations: {', '.join(ctl)}; held fixed: {held or 'nothing'}\n")
    sc = summary["status_counts"]
    w(f"  {summary['cases']} cases (seed {summary['seed']}), {summary['converged']} converged"
      + (" (" + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in sc.items() if k != "converged") + ")"
         if summary["converged"] < summary["cases"] else "")
      + f"; iterations {summary['iterations']['min']}–{summary['iterations']['max']}; σ {summary['scale']}; "
        f"{summary['seconds']:.1f} s\n\n")
    for line in summary["verdict"]:
        w(("FINDING: " if "NOT" not in line and "undetected" not in line and "systematic" not in line
           else "WARNING: ") + line + "\n")
    first = summary["first_cases"]
    n_shown = len(first["X"]["true_error"])
    for a, ax in enumerate(AXES):
        w(f"\nEXPECTED RMS ERROR VS TRUE ERROR IN {ax}-COORDINATES OF EXPOSURE STATIONS [m]\n")
        head = "".join(f"{k:>6}" for k in range(n_shown))
        w(f"  {'station':>7}  {'exp.':>6} |{'true error in case':^{6 * n_shown}} |{'last correction in case':^{6 * n_shown}} |\n")
        w(f"  {'':>7}  {'RMS':>6} |{head} |{head}"
          f" | {'over all cases:':<15} {'exp.':>6} {'true':>6} {'ratio':>6} {'≤3σ':>6} {'|Δ|>σ':>6}\n")
        for k, row in enumerate(summary["stations"]):
            te = [first[ax]["true_error"][j][k] for j in range(n_shown)]
            lc = [first[ax]["last_correction"][j][k] for j in range(n_shown)]
            sd = [first[ax]["sigma"][j][k] for j in range(n_shown)]
            fixed = not any(s > 0 for s in sd if s is not None and np.isfinite(s))
            ex, tru = row[f"expected_{ax}"], row[f"true_rms_{ax}"]
            if fixed:
                w(f"  {row['station']:>7}  {'–':>6} |" + f"{'–':>6}" * n_shown + " |" + f"{'–':>6}" * n_shown
                  + " | held fixed\n")
                continue
            ratio = tru / ex if ex else None
            w(f"  {row['station']:>7}  {_f(ex)} |" + "".join(_f(v) for v in te) + " |" + "".join(_f(v) for v in lc)
              + f" | {'':<15} {_f(ex)} {_f(tru)} {_f(ratio, '.2f')} {_f(100 * row.get('within_3sigma', np.nan), '.1f')}"
              f"% {_f(100 * row[f'flagged_{ax}'], '.0f', 5)}%\n")
    w("\nCENTRE PASS POINTS [m] (the point nearest each photo centre, over all converged cases)\n")
    w(f"  {'photo':>7} {'point':>7} " + "".join(f"{'exp. ' + ax:>9}{'true ' + ax:>9}" for ax in AXES) + "\n")
    for row in summary["centre_points"]:
        w(f"  {row['photo']:>7} {row['point']:>7} "
          + "".join(f"{_f(row[f'expected_{ax}'], '.1f', 9)}{_f(row[f'true_rms_{ax}'], '.1f', 9)}" for ax in AXES)
          + "\n")
    for name, key in (("station positions", "coverage_stations"), ("pass points", "coverage_centre_points")):
        cov = summary[key]
        if cov:
            w(f"\nCOVERAGE of true errors by σ, {name}: "
              + "; ".join(f"{c['k']:g}σ {100 * c['observed']:.1f} % (law {100 * c['expected']:.1f} %, 99 % interval "
                          f"{100 * c['low']:.1f}–{100 * c['high']:.1f}){'' if c['consistent'] else ' ✗'}"
                          for c in cov) + f" — {cov[0]['count']} errors\n")
    if summary["trend"]:
        w("\nTREND along the strip (per case, slope of true error against station number vs. its σ from "
          "the joint covariance):\n")
        for t in summary["trend"]:
            w(f"  {t['axis']}: slope RMS {t['slope_rms']:.3g} m/station, predicted {t['predicted_rms']:.3g}; "
              f"mean z² {t['mean_z2']:.2f} (1 if σ is right), p = {t['p_value']:.2g}"
              f"{'' if t['consistent'] else '  ✗ systematic accumulation σ does not show'}\n")
    nees = [(r["station"], r["nees_mean"], r["nees_p"]) for r in summary["stations"] if "nees_mean" in r]
    if nees:
        w("\nNEES (χ² of each station's position error; mean 3 if σ is right):\n  "
          + "  ".join(f"{s}: {m:.2f}{'' if p >= 0.01 else '✗'}" for s, m, p in nees) + "\n")
    hist = summary.get("iteration_histories", [])
    if hist:
        w("\nITERATIONS of the first cases: σ0 [µm] and max |Δ|/σ after each iteration\n")
        for h in hist:
            steps = "  ".join(f"{i}: {s0:.3f}" + ("" if i == 0 or r is None or not np.isfinite(r) else f" ({r:.2g})")
                              for i, (s0, r) in enumerate(zip(h["sigma0_um"], h["max_correction_ratio"])))
            w(f"  case {h['case']}: {steps} — {h['status'].replace('_', ' ')}\n")
    w("\n(cases are numbered as drawn: case c from default_rng([seed, c]); ratio = true RMS / expected RMS; ≤3σ: fraction of the station's X, Y, Z true errors within 3σ; "
      "|Δ|>σ: cases whose last correction exceeded σ — Wong's validity test)\n")
    return out.getvalue()


def study_csv_tables(result: StudyResult, summary: dict[str, Any]) -> dict[str, str]:
    """``stations.csv`` (statistics per station), ``centre_points.csv``,
    ``cases.csv`` (every case, station and component), ``cases_points.csv``
    (every case, point and axis)."""
    scols = ["station"] + [f"{p}_{ax}" for p in ("expected", "true_rms", "last_correction_rms", "flagged")
                           for ax in AXES] + ["within_3sigma", "nees_mean", "nees_p"]
    ccols = ["photo", "point"] + [f"{p}_{ax}" for p in ("expected", "true_rms") for ax in AXES]
    header, rows = cases_table(result)
    ph, prow = points_table(result)
    return {"stations.csv": csv_table(summary["stations"], scols),
            "centre_points.csv": csv_table(summary["centre_points"], ccols),
            "cases.csv": csv_table([dict(zip(header, r)) for r in rows], header),
            "cases_points.csv": csv_table([dict(zip(ph, r)) for r in prow], ph)}


# ---------------------------------------------------------------------------
# control effectiveness (Figs 9–11)


def effectiveness_summary(ce: ControlEffectiveness) -> dict[str, Any]:
    table = []
    for i, sv in enumerate(ce.sigma_v):
        for j, combo in enumerate(ce.combinations):
            for k, pid in enumerate(ce.photo_ids):
                table.append({"sigma_v": sv, "controls": combo, "photo": pid, "point": ce.centre_ids[k],
                              **{f"sigma_{ax}": float(ce.centre_std[i, j, k, a]) for a, ax in enumerate(AXES)}})
    improvement = {combo: {str(sv): dict(zip(AXES, ce.improvement(combo)[i].tolist()))
                           for i, sv in enumerate(ce.sigma_v)}
                   for combo in ce.combinations if combo != "tracking" and "tracking" in ce.combinations}
    first_model = {}
    for i, sv in enumerate(ce.sigma_v):
        for j, combo in enumerate(ce.combinations):
            first_model.setdefault(str(sv), {})[combo] = dict(zip(AXES, ce.model_std[i, j, 0].tolist()))
    return {"sapgo_version": __version__, "command": "simulate controls", "scale": ce.scale, "cases": ce.cases,
            "sigma_v": list(ce.sigma_v), "combinations": list(ce.combinations), "centre_points": table,
            "improvement_over_tracking": improvement, "first_model_pass_points": first_model}


def effectiveness_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — effectiveness of the control data (Wong 1974 §3.4, Figs 9–11)\n")
    w(f"σ of the centre pass points [m], {summary['scale']}, RMS over {summary['cases']} case(s)\n")
    rows = summary["centre_points"]
    for sv in summary["sigma_v"]:
        w(f"\nTRACKING σ_V ±{sv:g} m/s\n")
        photos = [r["photo"] for r in rows if r["sigma_v"] == sv and r["controls"] == summary["combinations"][0]]
        w(f"  {'controls':<22} {'':>2} " + "".join(f"{p:>6}" for p in photos) + "\n")
        for combo in summary["combinations"]:
            these = [r for r in rows if r["sigma_v"] == sv and r["controls"] == combo]
            for ax in AXES:
                w(f"  {combo if ax == 'X' else '':<22} {ax:>2} " + "".join(_f(r[f'sigma_{ax}'], '.1f') for r in these)
                  + "\n")
    imp = summary["improvement_over_tracking"]
    if imp:
        w("\nIMPROVEMENT over tracking alone (mean σ ratio over the photos; > 1 helps)\n")
        for combo, by in imp.items():
            w(f"  {combo:<22} " + "  ".join(f"σ_V {sv}: " + " ".join(f"{ax} {v:.2f}" for ax, v in r.items())
                                           for sv, r in by.items()) + "\n")
    w("\nFIRST STEREO MODEL (photos 1–2): RMS of σ over all its pass points [m]\n")
    for sv, by in summary["first_model_pass_points"].items():
        w(f"  σ_V ±{sv} m/s  " + "   ".join(f"{combo}: " + " ".join(f"{ax} {v:.1f}" for ax, v in r.items())
                                         for combo, r in by.items()) + "\n")
    return out.getvalue()


def effectiveness_csv(summary: dict[str, Any]) -> str:
    return csv_table(summary["centre_points"], ["sigma_v", "controls", "photo", "point"]
                     + [f"sigma_{ax}" for ax in AXES])
