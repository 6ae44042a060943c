"""Reports of Monte Carlo studies of SAPGO-A (``sapgo simulate``): expected RMS
against true errors and last corrections in the layout of Wong (1974)
Tables 2–7, coverage, χ² (NEES) and trend tests, and every case's numbers;
and the control-effectiveness table behind Figs 9–11.

Lengths in metres, angles in arc-seconds.
"""

from __future__ import annotations

import io
import math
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
    """Everything the report shows, as plain data (metres; JSON-ready).

    Besides the statistics: ``headline`` (the verdict's first rung that
    fails), ``findings`` (``{"level", "text"}``, the headline first),
    ``verdict`` (as every command's: ``level`` — "not reliable" when the
    headline is a warning, "caution" when a later finding is, else
    "reliable" — ``reliable``, ``words`` (the headline), ``reasons``),
    ``failures`` (``{"status", "message", "cases"}``
    per distinct reason a case did not converge), ``impossible`` (every
    case failed), ``sigma0_test`` (how many converged cases have m0/σ0
    outside its 95 % χ² interval), ``overstatement`` (expected RMS / true RMS
    of the station positions), ``stopping`` (the rule the cases ran under)
    and ``nonfinite_cases`` (converged cases holding inf or NaN, for which
    nothing is judged; NaN and inf become null in the JSON).
    """
    st, truth = result.study, result.truth
    cfg = st.config
    ids = list(truth.photo_ids)
    K, ok = len(result.cases), result.n_converged
    exp, true, corr = result.expected_rms(), result.true_rms(), result.correction_rms()
    flag = result.flagged_fraction()
    nees = {n.station: n for n in result.nees()}
    by_station = result.station_coverage() if ok else {}
    stations = []
    for k, sid in enumerate(ids):
        row: dict[str, Any] = {"station": sid}
        for a, ax in enumerate(AXES):
            row[f"expected_{ax}"] = float(exp[k, a]) if ok else None
            row[f"true_rms_{ax}"] = float(true[k, a]) if ok else None
            row[f"last_correction_rms_{ax}"] = float(corr[k, a]) if ok else None
            row[f"flagged_{ax}"] = float(flag[k, a]) if ok else None
        if k in by_station:
            c1, c3 = by_station[k][0], by_station[k][2]
            row["within_1sigma"], row["within_1sigma_consistent"] = c1.observed, c1.consistent
            row["within_3sigma"], row["within_3sigma_consistent"] = c3.observed, c3.consistent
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
    histories = [{"case": c.case, "status": c.status, "message": c.message,
                  "sigma0_um": (c.history_sigma0 * 1e6).tolist(),
                  "max_correction_ratio": c.history_ratio.tolist()} for c in shown]
    findings = result.findings()
    s0 = result.sigma0_test()
    return {
        "sapgo_version": __version__, "command": "simulate", "study": st.name,
        "configuration": {"photos": truth.n_photos, "strips": cfg.strips, "focal_length_mm": cfg.focal_length * 1e3,
                          "format_mm": [f * 1e3 for f in np.atleast_1d(cfg.format_size).tolist()],
                          "altitude_km": cfg.altitude / 1e3, "forward_overlap": cfg.forward_overlap,
                          "side_overlap": cfg.side_overlap,
                          "pass_points": truth.n_points, "image_points": int(truth.obs_photo.size),
                          "pattern": f"{cfg.grid}×{cfg.grid}"},
        "errors": _errors(result),
        "stopping": {"stop": st.stop, "max_iterations": st.max_iterations, "correction_tol": st.correction_tol,
                     "sigma0_rtol": st.sigma0_rtol},
        "cases": K, "seed": st.seed, "converged": ok, "impossible": result.impossible, "seconds": result.seconds,
        # Converged cases with inf/NaN: the verdict judges nothing, the text shows no statistics.
        "nonfinite_cases": [c for c, _ in result.nonfinite_cases()],
        "scale": st.scale,
        "status_counts": {s: result.status.count(s) for s in sorted(set(result.status))},
        "failures": [{"status": f.status, "message": f.message, "cases": list(f.cases)} for f in result.failures()],
        "iterations": {"min": int(min(iterations)), "max": int(max(iterations)),
                       "mean": float(np.mean(iterations))},
        "headline": findings[0].text,
        "findings": [{"level": f.level, "text": f.text} for f in findings],
        # The shape of every other command's verdict: the worst level, the
        # headline, and each finding as a reason.
        "verdict": {"level": ("not reliable" if findings[0].level == "warning" else
                              "caution" if any(f.level == "warning" for f in findings) else "reliable"),
                    "reliable": all(f.level == "finding" for f in findings),
                    "words": findings[0].text,
                    "reasons": [{"level": f.level, "passed": f.level == "finding", "text": f.text}
                                for f in findings]},
        "sigma0_test": {"cases": s0.cases, "outside": s0.outside, "above": s0.above, "below": s0.below,
                        "median_ratio": s0.median_ratio, "confidence": s0.confidence, "p_value": s0.p_value,
                        "gross": s0.gross, "significant": s0.significant},
        "overstatement": result.overstatement() if ok else None,
        "coverage_stations": _coverage(result.coverage()) if ok else [],
        "coverage_centre_points": _coverage(result.coverage("points")) if ok else [],
        "trend": [{"axis": t.axis, "slope_rms": t.slope_rms, "predicted_rms": t.predicted_rms,
                   "mean_z2": t.mean_z2, "p_value": t.p_value, "consistent": t.consistent} for t in result.trend()],
        "stations": stations, "centre_points": centre, "first_cases": first, "iteration_histories": histories,
    }


def _finite(v) -> bool:
    return v is not None and bool(np.isfinite(v))


def _n(v, spec: str) -> str:
    """``v`` in ``spec``, or "–" where there is no finite number: no nan or
    inf is printed as if it were a result."""
    return format(v, spec) if _finite(v) else "–"


def _f(v, fmt: str = ".0f", width: int = 6) -> str:
    if not _finite(v):
        return f"{'–':>{width}}"
    s = format(v, fmt)
    if s.startswith("-") and float(s) == 0:  # no "-0"
        s = s[1:]
    return f"{s:>{width}}"


def _pct(v, width: int = 6, decimals: int = 1) -> str:
    """A fraction as a percentage; "–" where there is none."""
    return _f(100 * v if _finite(v) else None, f".{decimals}f", width)


def _ratio(v, width: int = 6) -> str:
    # A ratio of 2·10⁻⁵ (σ over-stated 50 000×) must not print as 0.00.
    return _f(v, ".2f" if not _finite(v) or v == 0 or abs(v) >= 0.01 else ".1e", width)


def _decimals(values, digits: int = 2, most: int = 9) -> int:
    """Decimals that show the smallest positive |value| to ``digits``
    significant digits: 0 for σ of metres and more, 4 for the millimetres of
    a close-range block (0.0012), at most ``most``."""
    v = np.abs(np.array([x for x in values if _finite(x)], dtype=float))
    v = v[v > 0]
    if not v.size:
        return 0
    return int(min(most, max(0, digits - 1 - math.floor(math.log10(float(v.min()))))))


def _width(values, fmt: str, least: int) -> int:
    """Column width that holds every value in ``fmt`` with a space before it."""
    return max([least] + [len(format(float(x), fmt)) + 1 for x in values if _finite(x)])


def _case_list(cases, most: int = 12) -> str:
    cases = list(cases)
    shown = ", ".join(str(c) for c in cases[:most])
    more = f", … ({len(cases)} in all)" if len(cases) > most else ""
    return f"case{'s' if len(cases) > 1 else ''} {shown}{more}"


def _stopping_words(stop: dict[str, Any]) -> str:
    rule = (f"every correction below {stop['correction_tol']:g}·σ" if stop["stop"] == "corrections" else
            f"|Δm0| < {stop['sigma0_rtol']:g}·σ0 (the seeds' rule)")
    n = stop["max_iterations"]
    return f"stopping rule {stop['stop']}: {rule}, at most {n} iteration{'s' if n != 1 else ''}"


def study_text_report(summary: dict[str, Any]) -> str:
    """The study as text: verdict first (the headline, then the findings and
    the reasons cases did not converge), then Tables 2–7 and the statistics
    (left out when no case converged)."""
    out = io.StringIO()
    w = out.write
    c, e = summary["configuration"], summary["errors"]
    w(f"sapgo {summary['sapgo_version']} — Monte Carlo study of SAPGO-A\n{summary['study']}\n\n")
    altitude = (f"{c['altitude_km']:.1f} km" if c["altitude_km"] >= 1 else f"{1e3 * c['altitude_km']:.3g} m")
    side = (f", {100 * c['side_overlap']:.0f} % side overlap" if c["strips"] > 1 and c.get("side_overlap") is not None
            else "")
    w(f"  {c['photos']} photos ({c['strips']} strip{'s' if c['strips'] != 1 else ''}), f {c['focal_length_mm']:.1f} mm, "
      f"altitude {altitude}, {100 * c['forward_overlap']:.0f} % overlap{side}, "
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
        f"{summary['seconds']:.1f} s\n")
    if "stopping" in summary:
        w(f"  {_stopping_words(summary['stopping'])}\n")
    s0 = summary.get("sigma0_test")
    if s0 and s0["cases"]:
        w(f"  σ0 test: m0/σ0 outside its {100 * s0['confidence']:g} % χ² interval in {s0['outside']} of "
          f"{s0['cases']} converged cases ({s0['above']} above, {s0['below']} below; median m0/σ0 "
          f"{_n(s0['median_ratio'], '.3g')})\n")
    w("\n")
    for f in summary["findings"]:
        w(("FINDING: " if f["level"] == "finding" else "WARNING: ") + f["text"] + "\n")
    if summary["failures"]:
        w("\nCASES THAT DID NOT CONVERGE, by reason\n")
        most = 20
        for f in summary["failures"][:most]:
            w(f"  {len(f['cases'])} {f['status'].replace('_', ' ')}: {f['message']} — {_case_list(f['cases'])}\n")
        if len(summary["failures"]) > most:
            w(f"  … and {len(summary['failures']) - most} other reasons (every case's message: cases.csv)\n")
    if summary["converged"] and not summary.get("nonfinite_cases"):
        _station_tables(summary, w)
        _statistics(summary, w)
    elif summary["converged"]:
        w(f"\nConverged {_case_list(summary['nonfinite_cases'])} hold numbers that are not finite: no expected "
          "RMS, no coverage, no trend — no statistics.\n")
    else:
        w("\nNo case converged: no expected RMS, no coverage, no trend — no statistics.\n")
    hist = summary.get("iteration_histories", [])
    if hist:
        w("\nITERATIONS of the first cases: σ0 [µm] and max |Δ|/σ after each iteration\n")
        for h in hist:
            if h["status"] == "failed":
                w(f"  case {h['case']}: failed — {h.get('message', '')}\n")
                continue
            steps = "  ".join(f"{i}: {_n(s0, '.4g')}" + ("" if i == 0 or not _finite(r) else f" ({r:.2g})")
                              for i, (s0, r) in enumerate(zip(h["sigma0_um"], h["max_correction_ratio"])))
            w(f"  case {h['case']}: {steps} — {h['status'].replace('_', ' ')}\n")
    w("\n(cases are numbered as drawn: case c from default_rng([seed, c]); ratio = true RMS / expected RMS; "
      "≤1σ, ≤3σ: fraction of the station's X, Y, Z true errors within 1σ, 3σ (law 68 %, 99.7 %); "
      "|Δ|>σ: cases whose last correction exceeded σ — Wong's validity test)\n")
    return out.getvalue()


def _station_tables(summary: dict[str, Any], w) -> None:
    """Tables 2–7: expected RMS, the first cases' true errors and last
    corrections, and the statistics over all converged cases, per axis; the
    centre pass points. Decimals follow the σ's magnitude."""
    first = summary["first_cases"]
    n_shown = len(first["X"]["true_error"])
    rows = summary["stations"]
    for a, ax in enumerate(AXES):
        te = [[first[ax]["true_error"][j][k] for j in range(n_shown)] for k in range(len(rows))]
        lc = [[first[ax]["last_correction"][j][k] for j in range(n_shown)] for k in range(len(rows))]
        sd = [[first[ax]["sigma"][j][k] for j in range(n_shown)] for k in range(len(rows))]
        ex = [r[f"expected_{ax}"] for r in rows]
        tru = [r[f"true_rms_{ax}"] for r in rows]
        fmt = f".{_decimals(ex)}f"
        cw = _width(ex + tru + [v for vs in te + lc for v in vs], fmt, 6)
        w(f"\nEXPECTED RMS ERROR VS TRUE ERROR IN {ax}-COORDINATES OF EXPOSURE STATIONS [m]\n")
        head = "".join(f"{k:>{cw}}" for k in range(n_shown))
        w(f"  {'station':>7}  {'exp.':>{cw}} |{'true error in case':^{cw * n_shown}} |"
          f"{'last correction in case':^{cw * n_shown}} |\n")
        w(f"  {'':>7}  {'RMS':>{cw}} |{head} |{head}"
          f" | {'over all cases:':<15} {'exp.':>{cw}} {'true':>{cw}} {'ratio':>7} {'≤1σ':>6}  {'≤3σ':>6}  "
          f"{'|Δ|>σ':>6}\n")
        for k, row in enumerate(rows):
            fixed = not any(_finite(s) and s > 0 for s in sd[k]) and not (_finite(ex[k]) and ex[k] > 0)
            if fixed:
                w(f"  {row['station']:>7}  {'–':>{cw}} |" + f"{'–':>{cw}}" * n_shown + " |"
                  + f"{'–':>{cw}}" * n_shown + " | held fixed\n")
                continue
            ratio = tru[k] / ex[k] if _finite(ex[k]) and ex[k] > 0 and _finite(tru[k]) else None
            w(f"  {row['station']:>7}  {_f(ex[k], fmt, cw)} |" + "".join(_f(v, fmt, cw) for v in te[k]) + " |"
              + "".join(_f(v, fmt, cw) for v in lc[k])
              + f" | {'':<15} {_f(ex[k], fmt, cw)} {_f(tru[k], fmt, cw)} {_ratio(ratio, 7)} "
                f"{_pct(row.get('within_1sigma'))}% {_pct(row.get('within_3sigma'))}% "
                f"{_pct(row.get(f'flagged_{ax}'), 6, 0)}%\n")
    centre = summary["centre_points"]
    vals = [r[f"{p}_{ax}"] for r in centre for p in ("expected", "true_rms") for ax in AXES]
    fmt = f".{_decimals([r[f'expected_{ax}'] for r in centre for ax in AXES])}f"
    cw = _width(vals, fmt, 9)
    w("\nCENTRE PASS POINTS [m] (the point nearest each photo centre, over all converged cases)\n")
    w(f"  {'photo':>7} {'point':>7} " + "".join(f"{'exp. ' + ax:>{cw}}{'true ' + ax:>{cw}}" for ax in AXES) + "\n")
    for row in centre:
        w(f"  {row['photo']:>7} {row['point']:>7} "
          + "".join(f"{_f(row[f'expected_{ax}'], fmt, cw)}{_f(row[f'true_rms_{ax}'], fmt, cw)}" for ax in AXES)
          + "\n")


def _statistics(summary: dict[str, Any], w) -> None:
    """Coverage, trend and NEES over the converged cases."""
    for name, key in (("station positions", "coverage_stations"), ("pass points", "coverage_centre_points")):
        cov = summary[key]
        if cov and cov[0]["count"]:
            w(f"\nCOVERAGE of true errors by σ, {name}: "
              + "; ".join(f"{c['k']:g}σ {_pct(c['observed'], 0)} % (law {_pct(c['expected'], 0)} %, 99 % interval "
                          f"{_pct(c['low'], 0)}–{_pct(c['high'], 0)})"
                          + ("" if c["consistent"] else
                             " ✗ too few" if c["high"] < c["expected"] else " ✗ too many")
                          for c in cov) + f" — {cov[0]['count']} errors\n")
    if _finite(summary.get("overstatement")):
        w(f"  expected RMS / true RMS of the station positions: {summary['overstatement']:.3g} (1 if σ is right)\n")
    if summary["trend"]:
        w("\nTREND along the strip (per case, slope of true error against station number vs. its σ from "
          "the joint covariance; one-sided: only growth beyond σ is accumulation):\n")
        for t in summary["trend"]:
            w(f"  {t['axis']}: slope RMS {_n(t['slope_rms'], '.3g')} m/station, predicted "
              f"{_n(t['predicted_rms'], '.3g')}; mean z² {_n(t['mean_z2'], '.2f')} (1 if σ is right), "
              f"p = {_n(t['p_value'], '.2g')}"
              f"{'' if t['consistent'] else '  ✗ systematic accumulation σ does not show'}\n")
    nees = [(r["station"], r["nees_mean"], r["nees_p"]) for r in summary["stations"] if "nees_mean" in r]
    if nees:
        w("\nNEES (χ² of each station's position error; mean 3 if σ is right):\n  "
          + "  ".join(f"{s}: {_n(m, '.2f')}{'' if _finite(p) and p >= 0.01 else '✗'}" for s, m, p in nees) + "\n")


def study_csv_tables(result: StudyResult, summary: dict[str, Any]) -> dict[str, str]:
    """``stations.csv`` (statistics per station), ``centre_points.csv``,
    ``cases.csv`` (every case, station and component, with the case's status
    and the engine's message), ``cases_points.csv`` (every case, point and
    axis)."""
    scols = ["station"] + [f"{p}_{ax}" for p in ("expected", "true_rms", "last_correction_rms", "flagged")
                           for ax in AXES] + ["within_1sigma", "within_3sigma", "nees_mean", "nees_p"]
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
            w(f"  {combo:<22} " + "  ".join(f"σ_V {sv}: " + " ".join(f"{ax} {_n(v, '.2f')}" for ax, v in r.items())
                                           for sv, r in by.items()) + "\n")
    w("\nFIRST STEREO MODEL (photos 1–2): RMS of σ over all its pass points [m]\n")
    for sv, by in summary["first_model_pass_points"].items():
        w(f"  σ_V ±{sv} m/s  " + "   ".join(f"{combo}: " + " ".join(f"{ax} {_n(v, '.1f')}" for ax, v in r.items())
                                         for combo, r in by.items()) + "\n")
    return out.getvalue()


def effectiveness_csv(summary: dict[str, Any]) -> str:
    return csv_table(summary["centre_points"], ["sigma_v", "controls", "photo", "point"]
                     + [f"sigma_{ax}" for ax in AXES])
