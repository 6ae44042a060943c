"""Camera-calibration projects, their reports, and the ``sapgo calibrate`` command.

A project is a TOML manifest naming a CSV table of reseau points
(``examples/calibration/project.toml``)::

    title = "RBV camera on the goniometer"

    [units]
    image = "mm"            # reseau coordinates x, y; x_p, y_p, f (default mm)
    image_sigma = "um"      # σ of reseau coordinates (default: units.image)
    angles = "dms"          # α, β in the table: "dms" (D:M:S text, e.g. -8:05:41.25) or
                            # deg, rad, gon, arcmin, arcsec, mgon (default deg)
    angle_sigma = "arcsec"  # σ of α, β (default: units.angles; arcsec when angles are dms)

    [adjustment]            # all optional
    sigma0 = 1.0            # predefined σ0, dimensionless (the table's σ are the observations' own)
    scale = "a posteriori"  # or "a priori"
    max_iterations = 50
    stop = "corrections"    # every correction below correction_tol·σ; "wong1974": the seeds' rule
    correction_tol = 0.001
    sigma0_rtol = 0.01      # stop = "wong1974": σ0 changed by less than 0.01·σ0
    method = "gauss-newton" # or "levenberg-marquardt"

    [camera]
    distortion = ["k1"]     # radial terms to adjust: [] (default), ["k1"] or ["k1", "k2"]

    [parameters]            # optional; each free unless stated
    f = { value = 126.0 }                 # free, with an approximation
    x_p = { value = 0.0, sigma = 0.050 }  # weighted by a measured value
    kappa = { fixed = 0.0 }               # held

    [reseau]
    file = "reseau.csv"     # id, x, y, alpha, beta, [sx, sy, salpha, sbeta]
    sigma = 2.0             # default σ of x, y (units.image_sigma): one number or [sx, sy]
    angle_sigma = 2.0       # default σ of α, β (units.angle_sigma): one number or [sα, sβ]

Values of x_p, y_p, f and their σ in ``[parameters]`` are in ``units.image``;
k1 in ``units.image``⁻², k2 in ``units.image``⁻⁴; ω, φ, κ in
``units.angles`` (numbers in degrees, or D:M:S text, when angles are dms)
and their σ in ``units.angle_sigma``. The angles α, β and the frames are
defined in :mod:`sapgo.calibrate._model`.

Every bad input raises :class:`sapgo.errors.InputError` naming the file,
the line and the field.
"""

from __future__ import annotations

import argparse
import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .options import case_count, float_range, seed
from .stopping import add_stopping_arguments, stopping_overrides
from .. import __version__
from ..errors import InputError, SapgoError
from ..geometry import arcsec_to_rad, format_dms, rad_to_arcsec
from .manifest import adjustment_options, check_keys, number, read_toml, section, short, sigmas, unit
from .report import csv_table, to_json, verdict_lines
from .tables import IMAGE_LIMIT, Table, read_table
from .units import ANGLE, DeclaredUnits, angle_factor, length_factor

if TYPE_CHECKING:  # pragma: no cover
    from ..calibrate import CalibrationResult, CalibrationSimulation, ParameterSpec

# sapgo.calibrate (through sapgo.threed and sapgo.statistics) imports SciPy's
# statistics, 0.6 s that every start of the command line would pay for when
# build_parser() calls add_parser(): it is imported where it is used. These
# names mirror sapgo.calibrate's (a test checks that they agree).
INTERIOR = ("x_p", "y_p", "f", "k1", "k2")
ORIENTATION = ("omega", "phi", "kappa")
DISTORTION = ("k1", "k2")
WONG1975_ANGLE_SIGMA = (2.0, 4.0, 10.0)
SYMBOL = {"x_p": "x_p", "y_p": "y_p", "f": "f", "k1": "k1", "k2": "k2", "omega": "ω", "phi": "φ", "kappa": "κ"}


def _spec(*args):
    from ..calibrate import ParameterSpec
    return ParameterSpec(*args)

_TOP_KEYS = {"title", "units", "adjustment", "camera", "parameters", "reseau"}
_REQUIRED = ("id", "x", "y", "alpha", "beta")
_OPTIONAL = ("sx", "sy", "salpha", "sbeta")
_DMS = re.compile(r"""^([+-]?)(\d+)(?::|°\s*)(\d+)(?::|['′]\s*)(\d+(?:\.\d*)?|\.\d+)["″]?$""")
_PARAMS = INTERIOR + ORIENTATION


def parse_dms(text: str) -> float:
    """Radians of ``D:M:S`` text (``-8:05:41.25``; also ``-8°05'41.25"``); the sign
    applies to the whole angle. Raises ValueError if the text is not of that form."""
    m = _DMS.match(text.strip())
    if not m:
        raise ValueError(f"'{text}' is not D:M:S (e.g. -8:05:41.25)")
    sign, d, mi, s = m.group(1), int(m.group(2)), int(m.group(3)), float(m.group(4))
    if mi >= 60 or s >= 60:
        raise ValueError(f"'{text}': minutes and seconds must be below 60")
    v = np.radians(d + mi / 60.0 + s / 3600.0)
    return float(-v if sign == "-" else v)


def format_dms_colon(angle_rad: float, decimals: int = 2) -> str:
    """``D:MM:SS.ss`` text of an angle (the table format of ``units.angles = "dms"``)."""
    total = round(abs(float(angle_rad)) * 180 / np.pi * 3600, decimals)
    d, rem = divmod(total, 3600.0)
    m, s = divmod(rem, 60.0)
    s = round(s, decimals)
    if s >= 60:
        s -= 60
        m += 1
    if m >= 60:
        m -= 60
        d += 1
    sign = "-" if angle_rad < 0 and total > 0 else ""
    return f"{sign}{int(d)}:{int(m):02d}:{s:0{3 + decimals if decimals else 2}.{decimals}f}"


@dataclass
class CalibrationProject(DeclaredUnits):
    """A calibration project, read, checked and converted to SI units.

    Attributes
    ----------
    path : Path
    title : str
    units : dict with keys image, image_sigma, angles, angle_sigma
    table : Path
        The reseau table.
    ids : list of str
    reseau : ndarray (n, 2) [m]
    angles : ndarray (n, 2) [rad]
    reseau_cov, angle_cov : ndarray (n, 2, 2) [m², rad²]
    distortion : tuple of str
    parameters : dict of name to ParameterSpec (SI)
    sigma0 : float
    options : dict of keyword arguments of :func:`sapgo.calibrate.calibrate`
    lines : list of int
        Line of every reseau point in the table.
    """

    path: Path
    title: str
    units: dict[str, str]
    table: Path
    ids: list[str]
    reseau: np.ndarray
    angles: np.ndarray
    reseau_cov: np.ndarray
    angle_cov: np.ndarray
    distortion: tuple[str, ...]
    parameters: dict[str, ParameterSpec]
    sigma0: float
    options: dict[str, Any] = field(default_factory=dict)
    lines: list[int] = field(default_factory=list)


def _angle_unit(name: Any, path: Path, where: str, dms: bool) -> float | None:
    """Radians per unit; None for dms (text cells)."""
    if dms and name == "dms":
        return None
    return unit(angle_factor, name, path, where)


def _read_units(doc: dict, path: Path) -> dict[str, str]:
    sec = section(doc, "units", path, required=False)
    check_keys(sec, {"image", "image_sigma", "angles", "angle_sigma"}, path, "units")
    units = {"image": sec.get("image", "mm"), "angles": sec.get("angles", "deg")}
    units["image_sigma"] = sec.get("image_sigma", units["image"])
    units["angle_sigma"] = sec.get("angle_sigma", "arcsec" if units["angles"] == "dms" else units["angles"])
    for k in ("image", "image_sigma"):
        unit(length_factor, units[k], path, f"units.{k}")
    if units["angles"] != "dms" and (not isinstance(units["angles"], str) or units["angles"] not in ANGLE):
        raise InputError(f"unknown angle unit {short(units['angles'])}; expected dms or one of {sorted(ANGLE)}",
                         file=str(path), field="units.angles")
    unit(angle_factor, units["angle_sigma"], path, "units.angle_sigma")
    return {k: units[k] for k in ("image", "image_sigma", "angles", "angle_sigma")}


def _read_adjustment(doc: dict, path: Path) -> tuple[float, dict[str, Any]]:
    sec = section(doc, "adjustment", path, required=False)
    check_keys(sec, {"sigma0", "scale", "max_iterations", "stop", "sigma0_rtol", "correction_tol", "method"}, path,
               "adjustment")
    sigma0 = number(sec["sigma0"], path, "adjustment.sigma0", sigma=True) if "sigma0" in sec else 1.0
    return sigma0, adjustment_options(sec, path)


def _read_distortion(doc: dict, path: Path) -> tuple[str, ...]:
    sec = section(doc, "camera", path, required=False)
    check_keys(sec, {"distortion"}, path, "camera")
    d = sec.get("distortion", [])
    if not isinstance(d, list) or tuple(d) not in ((), ("k1",), ("k1", "k2")):
        raise InputError(f'expected [], ["k1"] or ["k1", "k2"], got {d!r}', file=str(path), field="camera.distortion")
    return tuple(d)


def _param_factor(name: str, fi: float, fa: float | None) -> float:
    if name in ("x_p", "y_p", "f"):
        return fi
    if name == "k1":
        return fi ** -2
    if name == "k2":
        return fi ** -4
    return fa if fa is not None else np.pi / 180  # dms: numbers are degrees


def _param_value(value: Any, name: str, path: Path, where: str, fi: float, fa: float | None) -> float:
    if isinstance(value, str) and name in ORIENTATION and fa is None:
        try:
            return parse_dms(value)
        except ValueError as exc:
            raise InputError(str(exc), file=str(path), field=where) from None
    return number(value, path, where, positive=name == "f") * _param_factor(name, fi, fa)


def _read_parameters(doc: dict, path: Path, units: dict[str, str], distortion: tuple[str, ...]
                     ) -> dict[str, ParameterSpec]:
    fi = length_factor(units["image"])
    fa = None if units["angles"] == "dms" else angle_factor(units["angles"])
    fs = angle_factor(units["angle_sigma"])
    allowed = INTERIOR[:3] + distortion + ORIENTATION
    params = {}
    for name, spec in section(doc, "parameters", path, required=False).items():
        where = f"parameters.{name}"
        if name not in _PARAMS:
            raise InputError(f"unknown parameter; expected one of {', '.join(_PARAMS)}", file=str(path), field=where)
        if name not in allowed:
            raise InputError(f"{name} is not adjusted: add it to [camera] distortion", file=str(path), field=where)
        if spec == "free":
            params[name] = _spec()
            continue
        if not isinstance(spec, dict) or not spec or not set(spec) <= {"fixed", "value", "sigma"}:
            raise InputError('expected "free", { fixed = V }, { value = V } or { value = V, sigma = S }',
                             file=str(path), field=where)
        if "fixed" in spec and len(spec) > 1:
            raise InputError("a fixed parameter takes no value or sigma; give { fixed = V } or "
                             "{ value = V, sigma = S }", file=str(path), field=where)
        if "sigma" in spec and "value" not in spec:
            raise InputError("a weighted parameter needs its measured value: { value = V, sigma = S }",
                             file=str(path), field=where + ".value")
        if "fixed" in spec:
            params[name] = _spec("fixed", _param_value(spec["fixed"], name, path, where + ".fixed", fi, fa))
            continue
        value = _param_value(spec["value"], name, path, where + ".value", fi, fa)
        if "sigma" in spec:
            sf = fs if name in ORIENTATION else _param_factor(name, fi, fa)
            params[name] = _spec("weighted", value, number(spec["sigma"], path, where + ".sigma",
                                                                   positive=True) * sf)
        else:
            params[name] = _spec("free", value)
    return params


def _angles(t: Table, factor: float | None) -> np.ndarray:
    if factor is not None:
        return t.numbers(("alpha", "beta")) * factor
    out = np.empty((len(t), 2))
    for i, row in enumerate(t.rows):
        for j, col in enumerate(("alpha", "beta")):
            text = row[col]
            if text == "":
                raise t.error(i, col, "empty cell; an angle D:M:S was expected")
            try:
                out[i, j] = parse_dms(text)
            except ValueError as exc:
                raise t.error(i, col, str(exc)) from None
    return out


def _diag_cov(t: Table, cols: tuple[str, str], default: list[float] | None, scale: float, what: str) -> np.ndarray:
    if default is None:
        for c in cols:
            if not t.has(c):
                raise InputError(f"missing column '{c}' (no default σ of the {what} in the manifest)",
                                 file=str(t.path), line=t.header_line, field=c)
            for i, row in enumerate(t.rows):
                if row[c] == "":
                    raise t.error(i, c, f"empty cell, and the manifest gives no default σ of the {what}")
    sig = t.numbers(cols, default=default, positive=True) * scale
    with np.errstate(over="ignore", under="ignore"):
        var = sig ** 2
    bad = np.argwhere(~(np.isfinite(var) & (var > 0)))
    if bad.size:
        i, j = (int(k) for k in bad[0])
        raise t.error(i, cols[j], f"{sig[i, j] / scale:g} is too small or too large for a standard error")
    cov = np.zeros((len(t), 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = var[:, 0], var[:, 1]
    return cov


def load_calibration_project(path: str | Path) -> CalibrationProject:
    """Read and check a calibration project.

    Raises
    ------
    InputError
        For any problem in the manifest or its table, naming file, line and
        field: missing or unknown columns, duplicate or empty ids,
        non-numeric, NaN or infinite cells, bad D:M:S, σ ≤ 0, unknown
        parameters or units, fewer reseau points than the camera's unknowns
        need, all reseau points on one line.
    """
    path = Path(path)
    doc = read_toml(path, _TOP_KEYS)
    units = _read_units(doc, path)
    sigma0, options = _read_adjustment(doc, path)
    distortion = _read_distortion(doc, path)
    params = _read_parameters(doc, path, units, distortion)
    sec = section(doc, "reseau", path)
    check_keys(sec, {"file", "sigma", "angle_sigma"}, path, "reseau")
    if "file" not in sec or not isinstance(sec["file"], str):
        raise InputError('needs file = "TABLE.csv"', file=str(path), field="reseau.file")
    t = read_table(path.parent / sec["file"], required=_REQUIRED, optional=_OPTIONAL, what="reseau table")
    ids = t.ids("id")
    fi = length_factor(units["image"])
    fa = None if units["angles"] == "dms" else angle_factor(units["angles"])
    xy = t.coordinates(("x", "y"), fi, IMAGE_LIMIT)
    ang = _angles(t, fa)
    xy_cov = _diag_cov(t, ("sx", "sy"), sigmas(sec.get("sigma"), 2, path, "reseau.sigma"),
                       length_factor(units["image_sigma"]), "reseau coordinates")
    ang_cov = _diag_cov(t, ("salpha", "sbeta"), sigmas(sec.get("angle_sigma"), 2, path, "reseau.angle_sigma"),
                        angle_factor(units["angle_sigma"]), "angles")
    project = CalibrationProject(path, str(doc.get("title", path.stem)), units, t.path, ids, xy, ang, xy_cov,
                                 ang_cov, distortion, params, sigma0, options, list(t.lines))
    _check_counts(project, t)
    return project


def _check_counts(project: CalibrationProject, t: Table) -> None:
    """The checks :func:`calibrate` makes on the configuration, made here to name the table."""
    names = INTERIOR[:3] + project.distortion + ORIENTATION
    modes = [project.parameters[p].mode if p in project.parameters else "free" for p in names]
    n_cam = sum(m != "fixed" for m in modes)
    n_w = sum(m == "weighted" for m in modes)
    n = len(project.ids)
    if 2 * n + n_w < n_cam:
        need = -(-(n_cam - n_w) // 2)
        free = [p for p, m in zip(names, modes) if m != "fixed"]
        raise InputError(f"{n} reseau point(s) give {2 * n} directional angles for {n_cam} unknowns of the camera "
                         f"({', '.join(free)}); at least {need} reseau points are needed",
                         file=str(t.path), field="id")
    from ..calibrate._calibrate import on_one_line

    collinear, _, offset = on_one_line(project.reseau, project.reseau_cov)
    if collinear:
        fi = length_factor(project.units["image_sigma"])
        raise InputError(f"all {n} reseau points (lines {t.lines[0]}–{t.lines[-1]}) lie on one line (rms distance "
                         f"from it {offset / fi:.3g} {project.units['image_sigma']}, less than 10 times their σ): the "
                         "perspective centre may turn about it, moving the principal point, the principal "
                         "distance and the camera's orientation together; sight reseau points off the line",
                         file=str(t.path), field="x, y")


def run_calibration_project(project: CalibrationProject | str | Path, **overrides: Any) -> CalibrationResult:
    """Calibrate a project: the Python twin of ``sapgo calibrate PROJECT``.

    ``overrides`` are keyword arguments of :func:`sapgo.calibrate.calibrate`
    (``scale``, ``method``, ``max_iterations``, ``sigma0_rtol``, ``correction_tol``).
    Errors raised by the adjustment name the reseau table.
    """
    from ..calibrate import CalibrationGeometryError, calibrate

    if not isinstance(project, CalibrationProject):
        project = load_calibration_project(project)
    try:
        return calibrate(project.reseau, project.angles, reseau_sigma=project.reseau_cov,
                         angle_sigma=project.angle_cov, ids=project.ids, distortion=project.distortion,
                         parameters=project.parameters, sigma0=project.sigma0, **{**project.options, **overrides})
    except CalibrationGeometryError as exc:
        raise CalibrationGeometryError(f"{project.table}: {exc.reason}", exc.null_space, exc.parameters) from None
    except InputError as exc:
        if exc.file is not None:
            raise
        raise InputError(exc.reason, file=str(project.table), field=exc.field) from None


# -- reports of a calibration -------------------------------------------------

def _units_of(name: str, units: dict[str, str]) -> tuple[float, str, float, str]:
    """(value factor, value unit, σ factor, σ unit) from SI, for one parameter."""
    fi, fs = length_factor(units["image"]), length_factor(units["image_sigma"])
    iu, su = units["image"], units["image_sigma"]
    if name in ("x_p", "y_p", "f"):
        return 1 / fi, iu, 1 / fs, su
    if name in DISTORTION:
        p = 2 if name == "k1" else 4
        return fi ** p, f"{iu}^-{p}", fi ** p, f"{iu}^-{p}"
    return 180 / np.pi, "deg", float(rad_to_arcsec(1.0)), "arcsec"


def calibration_summary(project: CalibrationProject, result: CalibrationResult) -> dict[str, Any]:
    """Everything the report shows, in the project's declared units (keys in the README)."""
    u = project.units
    lsq = result.lsq
    fs, fas = project.image_sigma_factor, project.angle_sigma_factor
    last = result.last_corrections
    par = {}
    for k, name in enumerate(result.parameter_names):
        fv, vu, fsg, sgu = _units_of(name, u)
        par[name] = {"value": float(result.parameters[k] * fv), "unit": vu, "sigma": float(result.std[k] * fsg),
                     "sigma_apriori": float(result.std_apriori[k] * fsg), "sigma_unit": sgu, "mode": result.modes[k],
                     "last_correction": float(last[k] * fsg)}
    history = []
    for it in lsq.history:
        entry = {"iteration": it.number, "sigma0": it.sigma0,
                 "max_correction_ratio": None if it.corrections is None else it.max_correction_ratio}
        if it.corrections is not None:
            c = result.corrections(it)
            entry["corrections"] = {n: float(c[k] * _units_of(n, u)[2]) for k, n in enumerate(result.parameter_names)
                                    if result.modes[k] != "fixed"}
        history.append(entry)
    va, vx = result.angle_residuals / fas, result.coordinate_residuals / fs
    reseau = []
    for i, pid in enumerate(result.reseau_ids):
        X, s = result.reseau[i] / project.image_factor, result.reseau_std[i] / fs
        reseau.append({"id": pid, "x": X[0], "y": X[1], "sx": s[0], "sy": s[1], "vx": vx[i, 0], "vy": vx[i, 1],
                       "valpha": va[i, 0], "vbeta": va[i, 1],
                       "zalpha": result.angle_residuals[i, 0] / np.sqrt(project.angle_cov[i, 0, 0]),
                       "zbeta": result.angle_residuals[i, 1] / np.sqrt(project.angle_cov[i, 1, 1])})
    flagged = result.flagged()
    from ..statistics import variance_factor_test

    vt = variance_factor_test(lsq.sigma0, lsq.sigma0_apriori, lsq.redundancy)
    names = list(result.parameter_names)
    R = result.correlation
    pairs = {}
    for a, b in (("x_p", "phi"), ("y_p", "omega"), ("x_p", "kappa"), ("y_p", "kappa"), ("f", "k1")):
        if a in names and b in names:
            pairs[f"{a}-{b}"] = float(R[names.index(a), names.index(b)])
    rms = lambda a: float(np.sqrt(np.mean(a ** 2))) if a.size else None  # noqa: E731
    return {
        "sapgo_version": __version__, "command": "calibrate", "project": str(project.path), "title": project.title,
        "units": dict(u), "scale": result.scale, "status": lsq.status, "message": lsq.message,
        "converged": lsq.converged, "sigma0_predefined": lsq.sigma0_apriori, "sigma0_computed": lsq.sigma0,
        "sigma0_test": None if vt is None else vt.as_dict(), "redundancy": lsq.redundancy,
        "n_observations": lsq.n_observations, "n_unknowns": lsq.n_unknowns, "reseau_points": len(result.reseau_ids),
        "distortion": list(result.distortion), "condition": lsq.condition,
        "verdict": result.verdict().as_dict(),
        "validity": {"reliable": bool(lsq.converged and not flagged), "summary": result.validity_summary(),
                     "flagged": flagged},
        "iterations": history, "parameters": par,
        "correlation": {"parameters": names, "matrix": R.tolist(), "pairs": pairs},
        "residuals_rms": {"x": rms(vx[:, 0]), "y": rms(vx[:, 1]), "alpha": rms(va[:, 0]), "beta": rms(va[:, 1])},
        "reseau": reseau, "warnings": list(result.notes),
    }


def _value_text(name: str, p: dict[str, Any]) -> str:
    if p["unit"] == "deg":
        return format_dms(np.radians(p["value"]), 1, degrees=True)
    if name in DISTORTION:
        return f"{p['value']:.4g} {p['unit']}"
    return f"{p['value']:.4f} {p['unit']}"


def _sigma_text(p: dict[str, Any], key: str = "sigma") -> str:
    if p["mode"] == "fixed":
        return "fixed"
    if p["sigma_unit"] == "arcsec":
        return f"{p[key]:.1f}\""
    if p["sigma_unit"].startswith(("mm^", "m^", "um^", "µm^", "cm^", "km^", "ft^")):
        return f"{p[key]:.3g}"
    return f"{p[key]:.2f} {p['sigma_unit']}"


def calibration_text_report(summary: dict[str, Any], corrections: bool = False) -> str:
    """The text report: verdicts, iterations, parameters ± σ, correlations, reseau residuals."""
    u = summary["units"]
    su, asu = u["image_sigma"], u["angle_sigma"]
    out = io.StringIO()
    w = out.write
    w(f"sapgo {summary['sapgo_version']} — camera calibration from directional angles\n")
    w(f"{summary['title']}\nproject: {summary['project']}\n")
    w(f"units: image {u['image']} (σ {su}), angles {u['angles']} (σ {asu}); standard errors {summary['scale']} "
      f"({'scaled by the computed σ0' if summary['scale'] == 'a posteriori' else 'from the stated σ alone'})\n\n")
    w(verdict_lines(summary))
    w("\nCALIBRATION\n")
    d = summary["distortion"]
    w(f"  reseau points {summary['reseau_points']}, observations {summary['n_observations']}, unknowns "
      f"{summary['n_unknowns']}, redundancy {summary['redundancy']}; radial distortion "
      f"{', '.join(d) if d else 'none'}\n")
    s0c = summary["sigma0_computed"]
    w(f"  σ0 predefined {summary['sigma0_predefined']:g}, computed {'—' if s0c is None else f'{s0c:.3f}'} "
      "(dimensionless: the stated σ are the observations' own)\n")
    w("\nITERATIONS\n")
    w(f"  {'iter':>4}  {'σ0':>10}  {'max |Δ|/σ':>10}\n")
    for it in summary["iterations"]:
        r = it["max_correction_ratio"]
        s0 = it["sigma0"]
        w(f"  {it['iteration']:>4}  {'—' if s0 is None else f'{s0:10.4f}':>10}  {'' if r is None else f'{r:10.3g}':>10}\n")
        if corrections and "corrections" in it:
            w("        Δ " + "  ".join(f"{SYMBOL[k]} {v:+.4g}" for k, v in it["corrections"].items()) + "\n")
    w(f"  {summary['status'].replace('_', ' ')}: {summary['message']}\n")
    if corrections:
        w(f"  (corrections: x_p, y_p, f in {su}; ω, φ, κ in arc-seconds; k in {u['image']}^-2, ^-4)\n")

    w("\nINTERIOR ORIENTATION, AND THE CAMERA'S ORIENTATION IN THE INSTRUMENT FRAME ± σ\n")
    w(f"  {'parameter':<10} {'mode':<9} {'value':>20} {'σ':>12} {'σ a priori':>12} {'last Δ':>10}\n")
    for name, p in summary["parameters"].items():
        lastc = "" if p["mode"] == "fixed" else (f"{p['last_correction']:.2g}")
        w(f"  {SYMBOL[name]:<10} {p['mode']:<9} {_value_text(name, p):>20} {_sigma_text(p):>12} "
          f"{'' if p['mode'] == 'fixed' else _sigma_text(p, 'sigma_apriori'):>12} {lastc:>10}\n")
    w("  (last Δ: the last iteration's correction, in the unit of σ)\n")

    c = summary["correlation"]
    names = c["parameters"]
    w("\nCORRELATIONS\n")
    w("  " + " " * 8 + "".join(f"{SYMBOL[n]:>9}" for n in names) + "\n")
    for i, a in enumerate(names):
        cells = []
        for j in range(len(names)):
            v = c["matrix"][i][j]
            cells.append(f"{'—' if v is None or not np.isfinite(v) else f'{v:+.4f}':>9}" if j <= i else f"{'':>9}")
        w(f"  {SYMBOL[a]:<8}" + "".join(cells) + "\n")
    if "x_p-phi" in c["pairs"] or "y_p-omega" in c["pairs"]:
        txt = []
        if "x_p-phi" in c["pairs"]:
            txt.append(f"x_p–φ {c['pairs']['x_p-phi']:+.6f}")
        if "y_p-omega" in c["pairs"]:
            txt.append(f"y_p–ω {c['pairs']['y_p-omega']:+.6f}")
        w(f"  {', '.join(txt)}: with a narrow field a shift of the principal point and a rotation of the\n"
          "  camera move all rays nearly alike; only the spread of the field separates them.\n")

    rr = summary["residuals_rms"]
    w(f"\nRESEAU POINTS: adjusted coordinates ± σ, residuals (computed − observed); rms vx {rr['x']:.2f}, "
      f"vy {rr['y']:.2f} {su}, vα {rr['alpha']:.2f}, vβ {rr['beta']:.2f} {asu}\n")
    w(f"  {'id':>6} {'x':>10} {'y':>10} {'σx':>6} {'σy':>6}   {'vx':>6} {'vy':>6} [{su}]   "
      f"{'vα':>6} {'vβ':>6} [{asu}]\n")
    for r in summary["reseau"]:
        w(f"  {r['id']:>6} {r['x']:10.4f} {r['y']:10.4f} {r['sx']:6.2f} {r['sy']:6.2f}   {r['vx']:6.2f} {r['vy']:6.2f}"
          f"{'':>{len(su) + 5}}{r['valpha']:6.2f} {r['vbeta']:6.2f}\n")
    return out.getvalue()


def calibration_csv_tables(summary: dict[str, Any]) -> dict[str, str]:
    """CSV tables by file name: parameters, correlation, reseau, iterations."""
    par_rows = [{"parameter": k, **{c: v[c] for c in ("mode", "value", "unit", "sigma", "sigma_apriori",
                                                        "sigma_unit", "last_correction")}}
                for k, v in summary["parameters"].items()]
    names = summary["correlation"]["parameters"]
    corr_rows = [{"parameter": a, **{b: summary["correlation"]["matrix"][i][j] for j, b in enumerate(names)}}
                 for i, a in enumerate(names)]
    for row in corr_rows:
        for b in names:
            if row[b] is not None and not np.isfinite(row[b]):
                row[b] = None
    return {
        "parameters.csv": csv_table(par_rows, ["parameter", "mode", "value", "unit", "sigma", "sigma_apriori",
                                               "sigma_unit", "last_correction"]),
        "correlation.csv": csv_table(corr_rows, ["parameter", *names]),
        "reseau.csv": csv_table(summary["reseau"], ["id", "x", "y", "sx", "sy", "vx", "vy", "valpha", "vbeta",
                                                    "zalpha", "zbeta"]),
        "iterations.csv": csv_table([{"iteration": i["iteration"], "sigma0": i["sigma0"],
                                      "max_correction_ratio": i["max_correction_ratio"]}
                                     for i in summary["iterations"]], ["iteration", "sigma0", "max_correction_ratio"]),
    }


# -- reports of simulations ---------------------------------------------------

_SIM_UNITS = {"x_p": (1e6, "um"), "y_p": (1e6, "um"), "f": (1e6, "um"), "k1": (1e-6, "mm^-2"),
              "k2": (1e-12, "mm^-4"), "omega": (float(rad_to_arcsec(1.0)), "arcsec"),
              "phi": (float(rad_to_arcsec(1.0)), "arcsec"), "kappa": (float(rad_to_arcsec(1.0)), "arcsec")}


def simulation_summary(sims: Sequence[CalibrationSimulation], *, f: float, field_of_view: float,
                       grid: Sequence[int]) -> dict[str, Any]:
    """Summary of simulated calibrations, one entry per angle σ (cases 1, 2, …), in µm and arc-seconds."""
    from ..calibrate import format_side

    setups = []
    for number_, sim in enumerate(sims, start=1):
        cov = sim.coverage("a posteriori")
        within = sim.within(3.0)
        rows = {}
        for k, name in enumerate(sim.parameter_names):
            fct, unit_ = _SIM_UNITS[name]
            entry = {"unit": unit_, "true_value": float(sim.truth[k] * (1e3 if name in ("x_p", "y_p", "f") else
                                                                     fct)),
                     "expected_rms_apriori": float(sim.expected_rms("a priori")[k] * fct),
                     "expected_rms_aposteriori": float(sim.expected_rms("a posteriori")[k] * fct),
                     "true_rms": float(sim.true_rms()[k] * fct),
                     "max_abs_last_correction": float(sim.max_last_correction()[k] * fct),
                     "within_3sigma": float(within[k])}
            if name in ("x_p", "y_p", "f"):
                entry["true_value_unit"] = "mm"
            if name in cov:
                entry["coverage"] = [{"k": c.k, "observed": c.observed, "expected": c.expected, "low": c.low,
                                      "high": c.high, "consistent": c.consistent} for c in cov[name]]
            rows[name] = entry
        shown = min(sim.cases, 5)
        first = {}
        for k, name in enumerate(sim.parameter_names):
            fct, _ = _SIM_UNITS[name]
            first[name] = {"sigma": (sim.std[:shown, k] * fct).tolist(),
                           "true_error": (sim.true_errors[:shown, k] * fct).tolist(),
                           "last_correction": (sim.last_corrections[:shown, k] * fct).tolist()}
        corr = {}
        for a, b in (("x_p", "phi"), ("y_p", "omega"), ("x_p", "kappa"), ("f", "k1")):
            if a in sim.parameter_names and b in sim.parameter_names:
                corr[f"{a}-{b}"] = sim.mean_correlation(a, b)
        setups.append({
            "setup": number_, "angle_sigma_arcsec": float(rad_to_arcsec(sim.angle_sigma)),
            "reseau_sigma_um": sim.reseau_sigma * 1e6, "cases": sim.cases, "seed": sim.seed,
            "redundancy": sim.redundancy,
            "status_counts": {s: sim.status.count(s) for s in sorted(set(sim.status))},
            "sigma0_mean": float(np.mean(sim.sigma0)), "all_within_3sigma": sim.all_within(3.0),
            "mean_correlation": corr, "parameters": rows, "first_cases": first})
    return {"sapgo_version": __version__, "command": "calibrate --simulate",
            "camera": {"f_mm": f * 1e3, "field_of_view_deg": float(np.degrees(field_of_view)),
                       "format_side_mm": format_side(f, field_of_view) * 1e3, "grid": list(grid),
                       "reseau_points": int(np.prod(grid))},
            "setups": setups}


def simulation_text_report(summary: dict[str, Any]) -> str:
    out = io.StringIO()
    w = out.write
    cam = summary["camera"]
    w(f"sapgo {summary['sapgo_version']} — simulated camera calibration: expected RMS errors against true errors\n")
    w(f"camera: f {cam['f_mm']:g} mm, field of view {cam['field_of_view_deg']:g}° across the diagonal of a square "
      f"format of {cam['format_side_mm']:.2f} mm; reseau {cam['grid'][0]}×{cam['grid'][1]} over the format\n")
    sig = [(s["angle_sigma_arcsec"], s["reseau_sigma_um"]) for s in summary["setups"]]
    if sig == [(a, 2.0) for a in WONG1975_ANGLE_SIGMA]:
        w("set-ups 1, 2, 3 are cases 1, 2, 3 of Wong (1975), Table 2\n")
    for s in summary["setups"]:
        w(f"\nSET-UP {s['setup']}: directional angles ±{s['angle_sigma_arcsec']:g}\", reseau coordinates "
          f"±{s['reseau_sigma_um']:g} um\n")
        w(f"{s['cases']} independent cases (seed {s['seed']}; case c draws from default_rng([seed, c])); "
          "iteration status: " + ", ".join(f"{k} {v}" for k, v in s["status_counts"].items()) + "\n")
        left = s["cases"] - s["status_counts"].get("converged", 0)
        if left == s["cases"]:
            w("NOT RELIABLE: no case converged, so there are no statistics to compare σ with true errors "
              "(raise --max-iterations, or check the set-up)\n")
            continue
        if left:
            w(f"WARNING: {left} case(s) did not converge and are left out of the statistics below\n")
        w(f"mean computed σ0 {s['sigma0_mean']:.4f} (predefined 1); all parameters within 3σ in "
          f"{100 * s['all_within_3sigma']:.1f} % of the cases\n")
        corr = s["mean_correlation"]
        w("mean correlation " + ", ".join(f"{k.replace('-', '–').replace('omega', 'ω').replace('phi', 'φ').replace('kappa', 'κ')} "
                                          f"{v:+.6f}" for k, v in corr.items()) + "\n\n")
        exp = next((p["coverage"] for p in s["parameters"].values() if "coverage" in p), None)
        exp_text = "" if exp is None else " / ".join(f"{100 * c['expected']:.1f}" for c in exp)
        w(f"  {'parameter':<9} {'unit':<7} {'expected RMS':>13} {'(a post.)':>10} {'true RMS':>10} "
          f"{'max |last Δ|':>13}   within 1σ / 2σ / 3σ (expected {exp_text} %)\n")
        for name, p in s["parameters"].items():
            cov = p.get("coverage")
            ctext = "fixed" if cov is None else " / ".join(
                f"{100 * c['observed']:5.1f}{'' if c['consistent'] else '*'}" for c in cov)
            w(f"  {SYMBOL[name]:<9} {p['unit']:<7} {p['expected_rms_apriori']:13.4g} {p['expected_rms_aposteriori']:10.4g} "
              f"{p['true_rms']:10.4g} {p['max_abs_last_correction']:13.3g}   {ctext}\n")
        first = s["first_cases"]
        shown = len(next(iter(first.values()))["sigma"])
        w(f"\n  TRUE ERRORS VS. RMS ERRORS IN THE FIRST {shown} SIMULATED CASES (layout of Wong 1975, Table 2)\n")
        head = "".join(f"{'case ' + str(c + 1):>10}" for c in range(shown))
        w(f"  {'parameter':<9} {'':<18}{head}\n")
        for name, dd in first.items():
            unit_ = s["parameters"][name]["unit"]
            for label, key in (("RMS error", "sigma"), ("true error", "true_error"), ("last corr.", "last_correction")):
                lab = f"{label} [{unit_}]" if key == "sigma" else label
                w(f"  {SYMBOL[name] if key == 'sigma' else '':<9} {lab:<18}" + "".join(f"{v:10.3g}" for v in dd[key])
                  + "\n")
    w("\n  expected RMS: σ predicted from the stated σ (a priori); (a post.): scaled by each case's computed σ0;\n"
      "  RMS error in the first cases: that case's a posteriori σ. Coverage uses the a posteriori σ against\n"
      "  Student's t with the redundancy as degrees of freedom; * marks a fraction whose 99 % binomial\n"
      "  interval excludes that expectation.\n")
    return out.getvalue()


def simulation_csv(sims: Sequence[CalibrationSimulation]) -> str:
    """One row per set-up, case and parameter: estimate, σ, true error, last correction (µm, arc-seconds)."""
    rows = []
    for number_, sim in enumerate(sims, start=1):
        for c in range(sim.cases):
            for k, name in enumerate(sim.parameter_names):
                fct, unit_ = _SIM_UNITS[name]
                est = sim.estimates[c, k] * (1e3 if name in ("x_p", "y_p", "f") else
                                             180 / np.pi if name in ORIENTATION else fct)
                rows.append({"setup": number_, "angle_sigma_arcsec": float(rad_to_arcsec(sim.angle_sigma)),
                             "case": c, "parameter": name,
                             "estimate": float(est), "estimate_unit": "mm" if name in ("x_p", "y_p", "f") else
                             "deg" if name in ORIENTATION else unit_, "unit": unit_,
                             "sigma": float(sim.std[c, k] * fct), "sigma_apriori": float(sim.std_apriori[c, k] * fct),
                             "true_error": float(sim.true_errors[c, k] * fct),
                             "last_correction": float(sim.last_corrections[c, k] * fct),
                             "sigma0": float(sim.sigma0[c]), "status": sim.status[c]})
    return csv_table(rows, ["setup", "angle_sigma_arcsec", "case", "parameter", "estimate", "estimate_unit", "unit",
                            "sigma", "sigma_apriori", "true_error", "last_correction", "sigma0", "status"])


# -- the command line -----------------------------------------------------------

def _write(args: argparse.Namespace, report: str, json_text: str, tables: dict[str, str]) -> int:
    from .atomic import deliver
    return deliver(report, json_text, tables, out=args.out, json_path=args.json, quiet=args.quiet)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    if args.simulate:
        if args.project is not None:
            raise SapgoError("give either a PROJECT or --simulate, not both")
        from ..calibrate import RBV_FIELD_OF_VIEW, RBV_FOCAL_LENGTH, RBV_GRID, simulate_calibration
        sims = [simulate_calibration(angle_sigma=float(arcsec_to_rad(s)), reseau_sigma=args.reseau_sigma * 1e-6,
                                     cases=args.cases, seed=args.seed, **stopping_overrides(args))
                for s in args.angle_sigma]
        summary = simulation_summary(sims, f=RBV_FOCAL_LENGTH, field_of_view=RBV_FIELD_OF_VIEW, grid=RBV_GRID)
        report = simulation_text_report(summary)
        tables = {"simulation_report.txt": report, "simulation_cases.csv": simulation_csv(sims)}
        rc = _write(args, report, to_json(summary), tables)
        # A set-up without a converged case is impossible as configured (its
        # report says so), as with `sapgo simulate`.
        if rc == 0 and any("converged" not in sim.status for sim in sims):
            import sys
            print("sapgo: error: calibrate --simulate: a set-up without a converged case: impossible as "
                  "configured (the report says why)", file=sys.stderr)
            return 2
        return rc
    if args.project is None:
        raise SapgoError("give a calibration PROJECT (TOML), or --simulate")
    project = load_calibration_project(args.project)
    overrides = {"scale": "a priori"} if args.a_priori else {}
    result = run_calibration_project(project, **overrides, **stopping_overrides(args))
    summary = calibration_summary(project, result)
    report = calibration_text_report(summary, corrections=args.corrections)
    tables = {"report.txt": report, **calibration_csv_tables(summary)}
    return _write(args, report, to_json(summary), tables)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sapgo calibrate`` on the command line's sub-parsers."""
    c = subparsers.add_parser("calibrate", help="camera calibration from goniometer directions to the reseau "
                              "(interior orientation with σ and correlations), or its simulation")
    c.add_argument("project", nargs="?", help="calibration project (TOML naming a CSV table of reseau points)")
    c.add_argument("--simulate", action="store_true", help="simulate the seeds' RBV camera calibration "
                   "(f 126 mm, 16.2° field, 9×9 reseau) instead of adjusting a project")
    c.add_argument("--angle-sigma", type=float_range(1e-6, 36000, name="arcsec"), nargs="+", default=list(WONG1975_ANGLE_SIGMA), metavar="ARCSEC",
                   help="--simulate: σ of the directional angles, one set-up each (default 2 4 10)")
    c.add_argument("--reseau-sigma", type=float_range(1e-6, 1e4, name="µm"), default=2.0, metavar="UM",
                   help="--simulate: σ of the reseau coordinates in µm (default 2)")
    c.add_argument("--cases", type=case_count, default=500, help="--simulate: independent cases per set-up (default 500)")
    c.add_argument("--seed", type=seed, default=1975, help="--simulate: case c draws from default_rng([seed, c]) "
                   "(default 1975)")
    c.add_argument("--out", metavar="DIR", help="write report.txt and CSV tables (simulation_report.txt, "
                   "simulation_cases.csv) into DIR")
    c.add_argument("--json", metavar="PATH", help="write the results as JSON")
    c.add_argument("--corrections", action="store_true", help="print every parameter's correction per iteration")
    c.add_argument("--a-priori", action="store_true", help="report σ from the stated σ alone instead of scaled "
                   "by the computed σ0")
    c.add_argument("--quiet", action="store_true", help="do not print the report")
    add_stopping_arguments(c)
    c.set_defaults(func=_cmd_calibrate)
    return c
