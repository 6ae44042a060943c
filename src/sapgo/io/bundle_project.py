"""SAPGO-A project files: a TOML manifest naming CSV tables.

Example (``examples/block/project.toml``)::

    title = "Two strips of four photos"

    [units]
    image = "mm"            # image coordinates, x_p, y_p, f
    image_sigma = "um"      # σ of image coordinates, and σ0 (default: units.image)
    ground = "m"            # ground coordinates, station positions, ranges and their σ
    angles = "deg"          # ω, φ, κ of photos and attitudes
    angle_sigma = "arcsec"  # σ of attitudes (default: units.angles)

    [adjustment]            # all optional
    sigma0 = 5.0            # a priori σ0, units.image_sigma (default: σx of the first image point)
    scale = "a posteriori"  # or "a priori"
    max_iterations = 50
    stop = "corrections"    # every correction below correction_tol·σ; "wong1974": |Δm0| < sigma0_rtol·σ0
    correction_tol = 0.001
    sigma0_rtol = 0.01      # used by stop = "wong1974" only
    method = "gauss-newton" # or "levenberg-marquardt"

    [cameras.rc30]          # one table per camera; the id is the key
    x_p = 0.0
    y_p = 0.0
    f = 153.0
    # fixed (default), or sigma = [sx_p, sy_p, sf] (weighted), or free = true

    [photos]
    file = "photos.csv"     # photo, [camera], X_c, Y_c, Z_c, omega, phi, kappa, [fixed]
    fixed = ["1"]           # photos whose six elements are held fixed

    [points]
    file = "points.csv"     # point, [role], X, Y, Z, [sX, sY, sZ], [rXY, rXZ, rYZ]
    sigma = [0.05, 0.05, 0.05]  # default σ of control coordinates; or fixed = true
    check_sigma = [0.01, 0.01, 0.01]  # optional: σ of the known check coordinates
    # A row's own sX, sY, sZ (and rXY, rXZ, rYZ) take precedence; pass points
    # may leave X, Y, Z empty (approximated by intersection). Role
    # horizontal: X, Y known (sX, sY, rXY), Z may be empty; role vertical:
    # Z known (sZ), X, Y may be empty; sigma applies component-wise.

    [image_coordinates]
    file = "image.csv"      # photo, point, x, y, [sx, sy], [rxy]
    sigma = [5.0, 5.0]      # default σ, units.image_sigma

    [station_positions]     # optional: tracking
    file = "stations.csv"   # photo, X_c, Y_c, Z_c, [sX, sY, sZ], [rXY, rXZ, rYZ]
    sigma = [1.0, 1.0, 1.0]
    cross_covariance = "stations_cov.csv"   # optional: photo_a, photo_b, cXX, cXY, …, cZZ [ground²]

    [attitudes]             # optional: stellar camera
    file = "attitudes.csv"  # photo, omega, phi, kappa, [somega, sphi, skappa], [r_omega_phi, r_omega_kappa, r_phi_kappa]
    sigma = [10.0, 20.0, 10.0]

    [ranges]                # optional: laser altimeter
    file = "ranges.csv"     # photo, point, range, [s]
    sigma = 0.5

    [check_points]          # optional: check points in a table of their own
    file = "check.csv"      # point, X, Y, Z, [sX, sY, sZ], [rXY, rXZ, rYZ]

    [surface]               # optional: distances, angles, azimuths, height differences on the ground
    file = "surface.csv"    # kind, [at], from, to, value, [s]
    sigma = { distance = 0.02, azimuth = 5.0, horizontal_angle = 3.0 }   # default σ per kind

In the surface table, ``kind`` is ``distance`` (horizontal), ``slope_distance``,
``azimuth`` (grid, clockwise from +Y), ``horizontal_angle`` (at ``at``,
clockwise from ``from`` to ``to``), ``height_difference`` (Z_to − Z_from),
``vertical_angle`` (elevation from ``from`` to ``to``, positive up) or
``zenith_angle`` (π/2 − vertical angle), mark to mark;
lengths and their σ in ``units.ground``, angles in ``units.angles`` and their
σ in ``units.angle_sigma``.

Every bad input raises :class:`sapgo.errors.InputError` naming the file, the
line and the field.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import (ANGLE_KINDS, SURFACE_KINDS, AttitudePriors, BlockInput, BundleResult, Camera, ImageObservations, Photo,
                      Point, Ranges, StationPriors, SurfaceObservations, adjust)
from ..bundle._input import CONTROL_ROLES, EO_COMPONENTS, ROLES
from ..errors import DatumError, InputError
from .tables import COORDINATE_LIMIT, IMAGE_LIMIT, Table, read_table
from .manifest import check_keys as _check_keys
from .manifest import number as _number
from .manifest import adjustment_options, read_toml, sigmas
from .manifest import section as _section
from .manifest import unit as _unit
from .units import DeclaredUnits, angle_factor, length_factor

_TOP_KEYS = {"title", "units", "adjustment", "cameras", "photos", "points", "image_coordinates",
             "station_positions", "attitudes", "ranges", "check_points", "surface"}
_FIXED_WORDS = {"": (), "no": (), "none": (), "false": (), "all": EO_COMPONENTS, "yes": EO_COMPONENTS,
                "true": EO_COMPONENTS, "position": EO_COMPONENTS[:3], "attitude": EO_COMPONENTS[3:]}
_FIXED_ALIASES = {"X": "X_c", "Y": "Y_c", "Z": "Z_c", "ω": "omega", "φ": "phi", "κ": "kappa"}


@dataclass
class BundleProject(DeclaredUnits):
    """A SAPGO-A project, read, checked and converted to SI units.

    Attributes
    ----------
    path : Path
    title : str
    units : dict with keys image, image_sigma, ground, angles, angle_sigma
    block : BlockInput
    options : dict
        Keyword arguments of :func:`sapgo.bundle.adjust`.
    files : dict of str to Path
        The tables read, by section.
    """

    path: Path
    title: str
    units: dict[str, str]
    block: BlockInput
    options: dict[str, Any] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)


def _read_toml(path: Path) -> dict:
    return read_toml(path, _TOP_KEYS)


_sigmas = sigmas


_SIG3 = ("sX", "sY", "sZ")
_COR3 = ("rXY", "rXZ", "rYZ")


def _table(sec: dict, path: Path, name: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> Table:
    if "file" not in sec or not isinstance(sec["file"], str):
        raise InputError('needs file = "TABLE.csv"', file=str(path), field=f"{name}.file")
    t = read_table(path.parent / sec["file"], required=required, optional=optional, what=f"{name} table")
    return t


def _row_covariances(t: Table, rows: list[int], sig_cols: tuple[str, ...], corr_cols: tuple[str, ...],
                     default: list[float] | None, scale: float, fallback: str | None = None
                     ) -> list[np.ndarray | None]:
    """Covariance of each listed row [SI²] from σ columns (empty cells take the
    default σ) and correlation columns; None where a row has no σ and there is
    no default. ``fallback`` words the error when neither is given (None: a
    row without σ is allowed and gets None)."""
    m = len(sig_cols)
    pairs = [(a, b) for a in range(m) for b in range(a + 1, m)]
    out: list[np.ndarray | None] = []
    for i in rows:
        row = t.rows[i]
        cells = [row.get(c, "") if t.has(c) else "" for c in sig_cols]
        if all(c == "" for c in cells) and default is None:
            if fallback is not None:
                missing = next((c for c in sig_cols if not t.has(c)), None)
                if missing is not None:
                    raise InputError(f"missing column '{missing}' ({fallback})", file=str(t.path),
                                     line=t.header_line, field=missing)
                raise t.error(i, sig_cols[0], f"empty cell ({fallback})")
            out.append(None)
            continue
        sig = np.empty(m)
        for j, (col, text) in enumerate(zip(sig_cols, cells)):
            if text == "":
                if default is None:
                    raise t.error(i, col, "empty cell; a standard error was expected")
                sig[j] = default[j]
                continue
            try:
                v = float(text)
            except ValueError:
                raise t.error(i, col, f"'{text}' is not a number") from None
            if not np.isfinite(v):
                raise t.error(i, col, f"'{text}' is not a finite number")
            if not v > 0:
                raise t.error(i, col, f"{text} is not > 0 (a standard error must be positive)")
            sig[j] = v
        sig = sig * scale
        with np.errstate(over="ignore", under="ignore"):
            var = sig * sig
        if not np.all(np.isfinite(var) & (var > 0)):
            j = int(np.flatnonzero(~(np.isfinite(var) & (var > 0)))[0])
            raise t.error(i, sig_cols[j], f"{sig[j] / scale:g} is too small or too large for a standard error")
        R = np.eye(m)
        for k, (a, b) in enumerate(pairs):
            col = corr_cols[k]
            text = row.get(col, "") if t.has(col) else ""
            if text == "":
                continue
            try:
                r = float(text)
            except ValueError:
                raise t.error(i, col, f"'{text}' is not a number") from None
            if not (np.isfinite(r) and -1.0 <= r <= 1.0):
                raise t.error(i, col, f"{text} is outside [-1, 1]")
            R[a, b] = R[b, a] = r
        if np.linalg.eigvalsh(R).min() <= 1e-12:
            raise t.error(i, ",".join(corr_cols), f"correlations {[float(R[a, b]) for a, b in pairs]} make the "
                          "covariance not positive definite")
        out.append(sig[:, None] * R * sig[None, :])
    return out


def _lookup(t: Table, i: int, column: str, known: dict[str, int], what: str, where: str) -> str:
    v = t.rows[i].get(column, "")
    if v == "":
        raise t.error(i, column, f"empty {what} id")
    if v not in known:
        raise t.error(i, column, f"unknown {what} id '{v}': not in {where}")
    return v


def _read_units(doc: dict, path: Path) -> dict[str, str]:
    sec = _section(doc, "units", path, required=False)
    _check_keys(sec, {"image", "image_sigma", "ground", "angles", "angle_sigma"}, path, "units")
    units = {"image": sec.get("image", "mm"), "ground": sec.get("ground", "m"), "angles": sec.get("angles", "deg")}
    units["image_sigma"] = sec.get("image_sigma", units["image"])
    units["angle_sigma"] = sec.get("angle_sigma", units["angles"])
    for k in ("image", "image_sigma", "ground"):
        _unit(length_factor, units[k], path, f"units.{k}")
    for k in ("angles", "angle_sigma"):
        _unit(angle_factor, units[k], path, f"units.{k}")
    return {k: units[k] for k in ("image", "image_sigma", "ground", "angles", "angle_sigma")}


def _read_adjustment(doc: dict, path: Path, fs: float) -> tuple[float | None, dict[str, Any]]:
    sec = _section(doc, "adjustment", path, required=False)
    _check_keys(sec, {"sigma0", "scale", "max_iterations", "stop", "sigma0_rtol", "correction_tol", "method"}, path,
                "adjustment")
    sigma0 = _number(sec["sigma0"], path, "adjustment.sigma0", sigma=True) * fs if "sigma0" in sec else None
    return sigma0, adjustment_options(sec, path)


def _read_cameras(doc: dict, path: Path, fi: float) -> list[Camera]:
    sec = _section(doc, "cameras", path)
    if not sec:
        raise InputError("no camera: give [cameras.ID] with x_p, y_p and f", file=str(path), field="cameras")
    cams = []
    for cid, c in sec.items():
        where = f"cameras.{cid}"
        if not isinstance(c, dict):
            raise InputError("expected a table with x_p, y_p, f", file=str(path), field=where)
        _check_keys(c, {"x_p", "y_p", "f", "sigma", "free", "fixed"}, path, where)
        vals = []
        for k in ("x_p", "y_p", "f"):
            if k not in c:
                raise InputError(f"missing {k}", file=str(path), field=f"{where}.{k}")
            vals.append(_number(c[k], path, f"{where}.{k}") * fi)
        if vals[2] == 0:
            raise InputError("the focal length must not be zero", file=str(path), field=f"{where}.f")
        for k in ("free", "fixed"):
            if k in c and not isinstance(c[k], bool):
                raise InputError(f"expected true or false, got {c[k]!r}", file=str(path), field=f"{where}.{k}")
        modes = [m for m, on in (("free", c.get("free", False)), ("weighted", "sigma" in c),
                                 ("fixed", c.get("fixed", False))) if on]
        if len(modes) > 1:
            raise InputError(f"a camera is fixed, weighted (sigma) or free, not {' and '.join(modes)}",
                             file=str(path), field=where)
        mode = modes[0] if modes else "fixed"
        cov = None
        if mode == "weighted":
            cov = np.diag((np.array(_sigmas(c["sigma"], 3, path, f"{where}.sigma")) * fi) ** 2)
        cams.append(Camera(str(cid), vals, mode, cov))
    return cams


def _read_photos(doc: dict, path: Path, cams: list[Camera], fg: float, fa: float) -> tuple[Table, list[Photo]]:
    sec = _section(doc, "photos", path)
    _check_keys(sec, {"file", "fixed"}, path, "photos")
    t = _table(sec, path, "photos", ("photo", "X_c", "Y_c", "Z_c", "omega", "phi", "kappa"), ("camera", "fixed"))
    ids = t.ids("photo")
    # An angle beyond two turns is no attitude but a unit or column mistake
    # (and one of 1e308 rad has no meaningful sine).
    turns = 4 * np.pi / fa
    eo = np.hstack([t.coordinates(EO_COMPONENTS[:3], fg), t.numbers(EO_COMPONENTS[3:], bounds=(-turns, turns)) * fa])
    fixed_all = sec.get("fixed", [])
    if not isinstance(fixed_all, list) or not all(isinstance(x, (str, int)) and not isinstance(x, bool)
                                                  for x in fixed_all):
        raise InputError(f"expected a list of photo ids, got {fixed_all!r}", file=str(path), field="photos.fixed")
    fixed_all = {str(x) for x in fixed_all}
    unknown = fixed_all - set(ids)
    if unknown:
        raise InputError(f"unknown photo id(s) {sorted(unknown)}: not in {t.path}", file=str(path),
                         field="photos.fixed")
    cam_ids = {c.id: k for k, c in enumerate(cams)}
    if not t.has("camera") and len(cams) > 1:
        raise InputError(f"missing column 'camera': the project has {len(cams)} cameras (columns are: "
                         f"{', '.join(t.columns)})", file=str(t.path), line=t.header_line, field="camera")
    photos = []
    for i, pid in enumerate(ids):
        cam = _lookup(t, i, "camera", cam_ids, "camera", f"[cameras] of {path}") if t.has("camera") else cams[0].id
        fx = np.zeros(6, dtype=bool)
        if pid in fixed_all:
            fx[:] = True
        if t.has("fixed"):
            text = t.rows[i]["fixed"]
            words = _FIXED_WORDS.get(text.lower())
            if words is None:
                words = []
                for w in re.split(r"[\s;|/+]+", text.strip()):
                    w = _FIXED_ALIASES.get(w, w)
                    if w not in EO_COMPONENTS:
                        raise t.error(i, "fixed", f"'{text}' is not a list of components; expected 'all', "
                                      f"'none', 'position', 'attitude' or names among {', '.join(EO_COMPONENTS)}")
                    words.append(w)
            for w in words:
                fx[EO_COMPONENTS.index(w)] = True
        photos.append(Photo(pid, cam, eo[i], fx))
    return t, photos


def _read_points(doc: dict, path: Path, fg: float) -> tuple[Table, list[Point], dict[str, int]]:
    sec = _section(doc, "points", path)
    _check_keys(sec, {"file", "sigma", "fixed", "check_sigma"}, path, "points")
    t = _table(sec, path, "points", ("point", "X", "Y", "Z"), ("role",) + _SIG3 + _COR3)
    ids = t.ids("point")
    fixed = sec.get("fixed", False)
    if not isinstance(fixed, bool):
        raise InputError(f"expected true or false, got {fixed!r}", file=str(path), field="points.fixed")
    sigma = _sigmas(sec.get("sigma"), 3, path, "points.sigma")
    if fixed and sigma is not None:
        raise InputError("control points are either fixed or weighted by a default sigma, not both",
                         file=str(path), field="points.fixed")
    check_sigma = _sigmas(sec.get("check_sigma"), 3, path, "points.check_sigma")
    roles = []
    for i in range(len(t)):
        role = t.rows[i].get("role", "").lower() if t.has("role") else ""
        role = role or "pass"
        if role not in ROLES:
            raise t.error(i, "role", f"'{role}' is not a role; expected one of {', '.join(ROLES)}")
        roles.append(role)
    xyz = np.full((len(t), 3), np.nan)
    for i, role in enumerate(roles):
        cells = [t.rows[i][c] for c in ("X", "Y", "Z")]
        if role == "pass" and all(c == "" for c in cells):
            continue                                   # approximated by intersection
        known = CONTROL_ROLES.get(role, (0, 1, 2))
        for j, c in enumerate(("X", "Y", "Z")):
            if cells[j] == "" and j in known:
                raise t.error(i, c, "empty cell; a number was expected" + (
                    " (leave X, Y and Z all empty to have a pass point intersected)" if role == "pass" else
                    f" (a {role} control point needs its known {', '.join('XYZ'[k] for k in known)})"
                    if role in ("horizontal", "vertical") else ""))
        cols = tuple(c for c, text in zip(("X", "Y", "Z"), cells) if text != "")
        xyz[i, ["XYZ".index(c) for c in cols]] = _row_numbers(t, i, cols, COORDINATE_LIMIT / fg)
    xyz *= fg
    chk = [i for i, r in enumerate(roles) if r == "check"]
    why = "give the control σ (sigma = [sX, sY, sZ] in [points], or columns {}) or fixed = true"
    cov: dict[int, np.ndarray | None] = {}
    for role, known in CONTROL_ROLES.items():
        rows = [i for i, r in enumerate(roles) if r == role]
        if not rows:
            continue
        sig_cols = tuple(_SIG3[j] for j in known)
        corr_cols = tuple(_COR3[k] for k, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))) if a in known and b in known)
        for i in rows:
            for col in _SIG3 + _COR3:
                if col not in sig_cols + corr_cols and t.has(col) and t.rows[i].get(col, "") != "":
                    raise t.error(i, col, f"a {role} control point knows only "
                                  f"{', '.join('XYZ'[j] for j in known)}; leave {col} empty")
        got = _row_covariances(t, rows, sig_cols, corr_cols,
                               None if sigma is None else [sigma[j] for j in known], fg,
                               fallback=None if fixed else why.format(", ".join(sig_cols)))
        cov.update(zip(rows, got))
    kcov = _row_covariances(t, chk, ("sX", "sY", "sZ"), ("rXY", "rXZ", "rYZ"), check_sigma, fg)
    cov |= dict(zip(chk, kcov))
    points = [Point(pid, None if np.all(np.isnan(xyz[i])) else xyz[i], roles[i], cov.get(i)) for i, pid in enumerate(ids)]
    return t, points, {pid: i for i, pid in enumerate(ids)}


def _row_numbers(t: Table, i: int, cols: tuple[str, ...], limit: float = np.inf) -> np.ndarray:
    out = np.empty(len(cols))
    for j, c in enumerate(cols):
        text = t.rows[i][c]
        try:
            v = float(text)
        except ValueError:
            raise t.error(i, c, f"'{text}' is not a number") from None
        if not np.isfinite(v):
            raise t.error(i, c, f"'{text}' is not a finite number")
        if abs(v) > limit:
            raise t.error(i, c, f"{text} is outside [{-limit:g}, {limit:g}] (more than 10⁷ km: a unit or "
                          "column mistake?)")
        out[j] = v
    return out


def _read_check_table(doc: dict, path: Path, fg: float, points: list[Point], pt_line: dict[str, int],
                      pt_table: Table) -> Table | None:
    sec = _section(doc, "check_points", path, required=False)
    if not sec:
        return None
    _check_keys(sec, {"file", "sigma"}, path, "check_points")
    t = _table(sec, path, "check_points", ("point", "X", "Y", "Z"), _SIG3 + _COR3)
    ids = t.ids("point")
    xyz = t.coordinates(("X", "Y", "Z"), fg)
    cov = _row_covariances(t, list(range(len(t))), ("sX", "sY", "sZ"), ("rXY", "rXZ", "rYZ"),
                           _sigmas(sec.get("sigma"), 3, path, "check_points.sigma"), fg)
    for i, pid in enumerate(ids):
        if pid in pt_line:
            raise t.error(i, "point", f"point '{pid}' is also in {pt_table.path} "
                          f"(line {pt_table.lines[pt_line[pid]]}); a check point is listed once")
        points.append(Point(pid, xyz[i], "check", cov[i]))
        pt_line[pid] = -1 - i
    return t


def load_bundle_project(path: str | Path) -> BundleProject:
    """Read and check a SAPGO-A project.

    Raises
    ------
    InputError
        For any problem in the manifest or its tables, naming file, line and
        field: unknown or duplicate ids, an image point on a photo that does
        not exist, a photo without image observations, non-numeric, NaN or
        missing values and columns, σ ≤ 0, covariances not positive definite,
        a range to an unknown point or to a check point.
    """
    path = Path(path)
    doc = _read_toml(path)
    units = _read_units(doc, path)
    fi, fs, fg = (length_factor(units[k]) for k in ("image", "image_sigma", "ground"))
    fa, fas = angle_factor(units["angles"]), angle_factor(units["angle_sigma"])
    sigma0, options = _read_adjustment(doc, path, fs)
    cams = _read_cameras(doc, path, fi)
    pt_, photos = _read_photos(doc, path, cams, fg, fa)
    qt, points, pt_row = _read_points(doc, path, fg)
    ct = _read_check_table(doc, path, fg, points, pt_row, qt)
    ph_row = {p.id: i for i, p in enumerate(photos)}
    pt_ids = {p.id: k for k, p in enumerate(points)}
    roles = {p.id: p.role for p in points}
    files = {"photos": pt_.path, "points": qt.path}
    if ct is not None:
        files["check_points"] = ct.path

    # Image coordinates.
    isec = _section(doc, "image_coordinates", path)
    _check_keys(isec, {"file", "sigma"}, path, "image_coordinates")
    it = _table(isec, path, "image_coordinates", ("photo", "point", "x", "y"), ("sx", "sy", "rxy"))
    files["image_coordinates"] = it.path
    isig = _sigmas(isec.get("sigma"), 2, path, "image_coordinates.sigma")
    o_ph, o_pt, seen = [], [], {}
    for i in range(len(it)):
        ph = _lookup(it, i, "photo", ph_row, "photo", str(pt_.path))
        pt = _lookup(it, i, "point", pt_ids, "point", str(qt.path) + (f" or {ct.path}" if ct is not None else ""))
        if (ph, pt) in seen:
            raise it.error(i, "point", f"point '{pt}' is measured twice on photo '{ph}' (first on line {seen[ph, pt]})")
        seen[ph, pt] = it.lines[i]
        o_ph.append(ph)
        o_pt.append(pt)
    xy = it.coordinates(("x", "y"), fi, IMAGE_LIMIT)
    icov = _row_covariances(it, list(range(len(it))), ("sx", "sy"), ("rxy",), isig, fs,
                            fallback="give the image σ (sigma = [sx, sy] in [image_coordinates], or columns sx, sy)")
    observed = set(o_ph)
    for i, p in enumerate(photos):
        if p.id not in observed:
            raise pt_.error(i, "photo", f"photo '{p.id}' has no image observations in {it.path}")
    image = ImageObservations(o_ph, o_pt, xy, np.array(icov).reshape(-1, 2, 2))
    if sigma0 is None and len(it):
        sigma0 = float(np.sqrt(image.covariance[0, 0, 0]))

    def priors(name: str, cols: tuple[str, ...], sig_cols: tuple[str, ...], corr_cols: tuple[str, ...],
               fv: float, fsig: float, cross: bool = False):
        sec = _section(doc, name, path, required=False)
        if not sec:
            return None
        _check_keys(sec, {"file", "sigma"} | ({"cross_covariance"} if cross else set()), path, name)
        t = _table(sec, path, name, ("photo",) + cols, sig_cols + corr_cols)
        files[name] = t.path
        phs, first = [], {}
        for i in range(len(t)):
            ph = _lookup(t, i, "photo", ph_row, "photo", str(pt_.path))
            if ph in first:
                raise t.error(i, "photo", f"photo '{ph}' is given twice (first on line {first[ph]})")
            first[ph] = t.lines[i]
            phs.append(ph)
        vals = (t.coordinates(cols, fv) if name == "station_positions" else
                t.numbers(cols, bounds=(-4 * np.pi / fv, 4 * np.pi / fv)) * fv)
        cov = _row_covariances(t, list(range(len(t))), sig_cols, corr_cols,
                               _sigmas(sec.get("sigma"), 3, path, f"{name}.sigma"), fsig,
                               fallback=f"give the σ (sigma = [...] in [{name}], or columns {', '.join(sig_cols)})")
        cov = np.array(cov).reshape(-1, 3, 3)
        if cross and "cross_covariance" in sec:
            cov = _cross_covariance(sec, path, name, phs, cov, fsig)
        return phs, vals, cov

    st = priors("station_positions", ("X_c", "Y_c", "Z_c"), ("sX_c", "sY_c", "sZ_c"), ("rXY", "rXZ", "rYZ"), fg, fg,
                cross=True)
    at = priors("attitudes", ("omega", "phi", "kappa"), ("somega", "sphi", "skappa"),
                ("r_omega_phi", "r_omega_kappa", "r_phi_kappa"), fa, fas)

    ranges = None
    rsec = _section(doc, "ranges", path, required=False)
    if rsec:
        _check_keys(rsec, {"file", "sigma"}, path, "ranges")
        rt = _table(rsec, path, "ranges", ("photo", "point", "range"), ("s",))
        files["ranges"] = rt.path
        rsig = _sigmas(rsec.get("sigma"), 1, path, "ranges.sigma")
        r_ph, r_pt = [], []
        for i in range(len(rt)):
            r_ph.append(_lookup(rt, i, "photo", ph_row, "photo", str(pt_.path)))
            pt = _lookup(rt, i, "point", pt_ids, "point", str(qt.path))
            if roles[pt] == "check":
                raise rt.error(i, "point", f"'{pt}' is a check point; check points are not in the adjustment, "
                               "so a range to one cannot be used")
            r_pt.append(pt)
        dist = rt.numbers(("range",))[:, 0] * fg
        bad = np.flatnonzero(~(dist > 0))
        if bad.size:
            raise rt.error(int(bad[0]), "range", f"{rt.rows[int(bad[0])]['range']} is not > 0 (a distance must be positive)")
        if not rt.has("s") and rsig is None:
            raise InputError("missing column 's' (give the range σ: sigma = S in [ranges], or a column s)",
                             file=str(rt.path), line=rt.header_line, field="s")
        s = rt.numbers(("s",), default=rsig, positive=True)[:, 0] * fg
        ranges = Ranges(r_ph, r_pt, dist, s)

    surface = _read_surface(doc, path, files, pt_ids, roles, fg, fa, fas)
    block = BlockInput(
        cameras=cams, photos=photos, points=points, image=image,
        stations=None if st is None else StationPriors(*st), attitudes=None if at is None else AttitudePriors(*at),
        ranges=ranges, surface=surface, sigma0=sigma0)
    return BundleProject(path=path, title=str(doc.get("title", path.stem)), units=units, block=block,
                         options=options, files=files)


#: Entries of one 3×3 cross-covariance block between two stations.
_CROSS = tuple(f"c{a}{b}" for a in "XYZ" for b in "XYZ")


def _cross_covariance(sec: dict, path: Path, name: str, photos: list[str], blocks: np.ndarray,
                      scale: float) -> np.ndarray:
    """The joint (3n × 3n) covariance of the tracked stations: their own 3×3
    blocks from the station table, the cross blocks from a table
    ``photo_a, photo_b, cXX, cXY, …, cZZ`` (Cov(station a, station b) [ground
    units²], rows X_c, Y_c, Z_c of a, columns of b); pairs not listed are
    uncorrelated. Orbit tracking correlates all stations of a pass."""
    file = sec["cross_covariance"]
    if not isinstance(file, str):
        raise InputError('expected cross_covariance = "TABLE.csv"', file=str(path), field=f"{name}.cross_covariance")
    t = read_table(path.parent / file, required=("photo_a", "photo_b") + _CROSS)
    at = {p: k for k, p in enumerate(photos)}
    n = len(photos)
    full = np.zeros((3 * n, 3 * n))
    for k in range(n):
        full[3 * k:3 * k + 3, 3 * k:3 * k + 3] = blocks[k]
    seen: dict[tuple[int, int], int] = {}
    values = t.numbers(_CROSS) * scale ** 2
    for i in range(len(t)):
        ab = []
        for col in ("photo_a", "photo_b"):
            ph = t.rows[i][col]
            if ph not in at:
                raise t.error(i, col, f"photo '{ph}' has no station position in the [{name}] table")
            ab.append(at[ph])
        a, b = ab
        if a == b:
            raise t.error(i, "photo_b", "a station's own covariance comes from the station table (σ and "
                          "correlation columns); list pairs of different stations here")
        key = (min(a, b), max(a, b))
        if key in seen:
            raise t.error(i, "photo_b", f"the pair is given twice (first on line {seen[key]})")
        seen[key] = t.lines[i]
        C = values[i].reshape(3, 3)
        full[3 * a:3 * a + 3, 3 * b:3 * b + 3] = C
        full[3 * b:3 * b + 3, 3 * a:3 * a + 3] = C.T
    if np.linalg.eigvalsh(full).min() <= 0:
        raise InputError("the joint covariance of the station positions (station table with these cross blocks) "
                         "is not positive definite", file=str(t.path))
    return full


def _read_surface(doc: dict, path: Path, files: dict[str, Path], pt_ids: dict[str, int], roles: dict[str, str],
                  fg: float, fa: float, fas: float) -> list[SurfaceObservations]:
    sec = _section(doc, "surface", path, required=False)
    if not sec:
        return []
    _check_keys(sec, {"file", "sigma"}, path, "surface")
    defaults = sec.get("sigma", {})
    if not isinstance(defaults, dict):
        raise InputError("expected a table of σ by kind, e.g. { distance = 0.02, azimuth = 5.0 }",
                         file=str(path), field="surface.sigma")
    for kind, v in defaults.items():
        if kind not in SURFACE_KINDS:
            raise InputError(f"unknown kind '{kind}'; expected one of {', '.join(SURFACE_KINDS)}",
                             file=str(path), field=f"surface.sigma.{kind}")
        _number(v, path, f"surface.sigma.{kind}", positive=True)
    t = _table(sec, path, "surface", ("kind", "from", "to", "value"), ("at", "s"))
    files["surface"] = t.path
    by_kind: dict[str, tuple[list, list, list]] = {}
    values = t.numbers(("value",))[:, 0]
    for i in range(len(t)):
        kind = t.rows[i]["kind"].lower()
        if kind not in SURFACE_KINDS:
            raise t.error(i, "kind", f"'{t.rows[i]['kind']}' is not a kind; expected one of {', '.join(SURFACE_KINDS)}")
        angle = kind in ANGLE_KINDS
        cols = SURFACE_KINDS[kind]
        pts = []
        for c in cols:
            if not t.has(c):
                raise t.error(i, c, f"a {kind} needs the column '{c}'")
            pt = _lookup(t, i, c, pt_ids, "point", "the points")
            if roles[pt] == "check":
                raise t.error(i, c, f"'{pt}' is a check point; check points are not in the adjustment")
            if pt in pts:
                raise t.error(i, c, f"point '{pt}' is named twice in one {kind}")
            pts.append(pt)
        text = t.rows[i].get("s", "") if t.has("s") else ""
        if text == "":
            if kind not in defaults:
                raise t.error(i, "s", f"no σ: give a column s or a default sigma.{kind} in [surface]")
            sig = float(defaults[kind])
        else:
            try:
                sig = float(text)
            except ValueError:
                raise t.error(i, "s", f"'{text}' is not a number") from None
            if not (np.isfinite(sig) and sig > 0):
                raise t.error(i, "s", f"{text} is not > 0 (a standard error must be positive)")
        if kind in ("distance", "slope_distance") and not values[i] > 0:
            raise t.error(i, "value", f"{t.rows[i]['value']} is not > 0 (a distance must be positive)")
        entry = by_kind.setdefault(kind, ([], [], []))
        entry[0].append(tuple(pts))
        entry[1].append(values[i] * (fa if angle else fg))
        entry[2].append(sig * (fas if angle else fg))
    return [SurfaceObservations(k, p, np.array(v), np.array(sg)) for k, (p, v, sg) in by_kind.items()]


def run_bundle_project(project: BundleProject | str | Path, **overrides: Any) -> BundleResult:
    """Adjust a SAPGO-A project: the Python twin of ``sapgo adjust PROJECT``.

    ``overrides`` are keyword arguments of :func:`sapgo.bundle.adjust`
    (``scale``, ``method``, ``max_iterations``, ``sigma0_rtol``, ``correction_tol``).
    A singular block raises :class:`sapgo.errors.DatumError` with the project
    named.
    """
    if not isinstance(project, BundleProject):
        project = load_bundle_project(project)
    try:
        return adjust(project.block, **{**project.options, **overrides})
    except DatumError as exc:
        raise DatumError(f"{project.path}: {exc}", exc.null_space, exc.free, exc.undetermined) from None
