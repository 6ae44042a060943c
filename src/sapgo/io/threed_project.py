"""THREED project files: a TOML manifest naming a model table and a ground table.

Example (``examples/apollo15/model_18-23.toml``)::

    title = "Apollo 15 panoramic model 18/23"

    [units]
    model = "mm"        # model coordinates and their σ
    ground = "m"        # ground coordinates and their σ
    angles = "deg"      # values and σ of weighted/fixed angle parameters

    [adjustment]
    sigma0 = 0.010      # predefined σ0, in model units
    scale = "a posteriori"

    [model]
    file = "model_18-23.csv"   # point, [role], x, y, z, [sx, sy, sz], [rxy, rxz, ryz]
    sigma = [0.010, 0.010, 0.010]

    [ground]
    file = "ground_control.csv"  # point, X, Y, Z, [sX, sY, sZ], [rXY, rXZ, rYZ]
    sigma = [15.0, 10.0, 25.0]   # or: fixed = true

    [parameters]                 # optional, each free unless stated
    scale = { fixed = 0.0066694 }  # model units per ground unit
    kappa = { value = 52.86, sigma = 0.05 }
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..threed import PARAMETERS, ParameterSpec, ThreedResult, threed
from .manifest import check_keys as _check_keys
from .manifest import number as _number
from .manifest import adjustment_options, read_toml, sigmas
from .manifest import section as _section
from .manifest import unit as _unit
from .tables import Table, read_table
from .units import DeclaredUnits, angle_factor, length_factor

ROLES = ("control", "pass", "check")
_TOP_KEYS = {"title", "units", "adjustment", "model", "ground", "parameters", "simulation"}


@dataclass
class ThreedProject(DeclaredUnits):
    """A THREED project, read and converted to SI units.

    Attributes
    ----------
    path : Path
    title : str
    units : dict with keys model, ground, angles
    control_ids : list of str
    point_ids : list of str
        Pass and check points, in table order.
    roles : dict of point id to "pass" or "check"
    model_control, model_points : ndarray (n, 3), (k, 3) [m]
    model_control_cov, model_points_cov : ndarray (n, 3, 3), (k, 3, 3) [m²]
    ground_control : ndarray (n, 3) [m]
    ground_control_cov : ndarray (n, 3, 3) or None (fixed)
    check_ground : dict of id to ndarray (3,) [m]
    check_cov : dict of id to ndarray (3, 3) [m²] (empty if the ground is fixed)
    parameters : dict of name to ParameterSpec (SI)
    sigma0 : float [m]
    options : dict passed to :func:`sapgo.threed.threed`
    """

    path: Path
    title: str
    units: dict[str, str]
    control_ids: list[str]
    point_ids: list[str]
    roles: dict[str, str]
    model_control: np.ndarray
    model_control_cov: np.ndarray
    model_points: np.ndarray
    model_points_cov: np.ndarray
    ground_control: np.ndarray
    ground_control_cov: np.ndarray | None
    check_ground: dict[str, np.ndarray]
    check_cov: dict[str, np.ndarray]
    parameters: dict[str, ParameterSpec]
    sigma0: float
    options: dict[str, Any] = field(default_factory=dict)


def _sigma3(value: Any, path: Path, where: str) -> list[float] | None:
    return sigmas(value, 3, path, where)


def _read_toml(path: Path) -> dict:
    return read_toml(path, _TOP_KEYS)


def _read_units(doc: dict, path: Path) -> tuple[dict[str, str], float, float, float]:
    units_sec = _section(doc, "units", path, required=False)
    _check_keys(units_sec, {"model", "ground", "angles"}, path, "units")
    units = {"model": units_sec.get("model", "m"), "ground": units_sec.get("ground", "m"),
             "angles": units_sec.get("angles", "deg")}
    fm = _unit(length_factor, units["model"], path, "units.model")
    fg = _unit(length_factor, units["ground"], path, "units.ground")
    fa = _unit(angle_factor, units["angles"], path, "units.angles")
    return units, fm, fg, fa


def _read_ground(gsec: dict, path: Path, fg: float) -> tuple[Table, list[str], np.ndarray, np.ndarray | None]:
    """The ground table: ids, coordinates [m] and covariances [m²] (None if fixed)."""
    if "file" not in gsec or not isinstance(gsec["file"], str):
        raise InputError("needs file = \"TABLE.csv\"", file=str(path), field="ground.file")
    gt = read_table(path.parent / gsec["file"], required=("point", "X", "Y", "Z"),
                    optional=("sX", "sY", "sZ", "rXY", "rXZ", "rYZ"), what="ground table")
    g_ids = gt.ids("point")
    g_xyz = gt.coordinates(("X", "Y", "Z"), fg)
    return gt, g_ids, g_xyz, _ground_cov(gsec, path, fg, gt)


def _ground_cov(gsec: dict, path: Path, fg: float, gt: Table | None, n: int = 0) -> np.ndarray | None:
    g_fixed = gsec.get("fixed", False)
    if not isinstance(g_fixed, bool):
        raise InputError(f"expected true or false, got {g_fixed!r}", file=str(path), field="ground.fixed")
    g_sigma = _sigma3(gsec.get("sigma"), path, "ground.sigma")
    has_sigma_cols = gt is not None and any(gt.has(c) for c in ("sX", "sY", "sZ"))
    if not g_fixed and g_sigma is None and not has_sigma_cols:
        raise InputError("give the ground σ (sigma = [sX, sY, sZ] or columns sX, sY, sZ) or fixed = true",
                         file=str(path), field="ground.sigma")
    if g_fixed:
        return None
    if gt is None:
        return np.broadcast_to(np.diag((np.array(g_sigma) * fg) ** 2), (n, 3, 3)).copy()
    return gt.covariances(("sX", "sY", "sZ"), ("rXY", "rXZ", "rYZ"), g_sigma, scale=fg)


def _read_adjustment(doc: dict, path: Path, fm: float) -> tuple[float | None, dict[str, Any]]:
    asec = _section(doc, "adjustment", path, required=False)
    _check_keys(asec, {"sigma0", "scale", "max_iterations", "stop", "sigma0_rtol", "correction_tol", "method"},
                path, "adjustment")
    sigma0 = _number(asec["sigma0"], path, "adjustment.sigma0", sigma=True) * fm if "sigma0" in asec else None
    return sigma0, adjustment_options(asec, path)


def _units_name(doc: dict, key: str) -> str:
    u = doc.get("units", {})
    return str(u.get(key, "deg")) if isinstance(u, dict) else "deg"


def _read_parameters(doc: dict, path: Path, fm: float, fg: float, fa: float) -> dict[str, ParameterSpec]:
    params = {}
    for name, spec in _section(doc, "parameters", path, required=False).items():
        where = f"parameters.{name}"
        if name not in PARAMETERS:
            raise InputError(f"unknown parameter; expected one of {', '.join(PARAMETERS)}", file=str(path), field=where)
        # The scale is given in model units per ground unit, as it is reported.
        unit = fg if name in ("X_T", "Y_T", "Z_T") else fa if name in ("omega", "phi", "kappa") else fm / fg
        if spec == "free":
            params[name] = ParameterSpec()
            continue
        if not isinstance(spec, dict) or not (set(spec) <= {"fixed", "value", "sigma"}) or not spec:
            raise InputError("expected \"free\", { fixed = V }, or { value = V, sigma = S }", file=str(path), field=where)
        if "fixed" in spec and len(spec) > 1:
            raise InputError("a fixed parameter takes no value or sigma; give { fixed = V } or "
                             "{ value = V, sigma = S }", file=str(path), field=where)
        if "sigma" in spec and "value" not in spec:
            raise InputError("a weighted parameter needs its measured value: { value = V, sigma = S }",
                             file=str(path), field=where + ".value")
        pos = name == "scale"  # model units per ground unit: a negative or zero scale is no similarity
        if name in ("omega", "phi", "kappa"):
            for key in ("fixed", "value"):
                if key in spec and abs(_number(spec[key], path, f"{where}.{key}") * unit) > 4 * np.pi:
                    raise InputError(f"{_number(spec[key], path, where)} {_units_name(doc, 'angles')} is more than two "
                                     "turns: not an angle (check the unit)", file=str(path), field=f"{where}.{key}")
        if "fixed" in spec:
            params[name] = ParameterSpec("fixed", _number(spec["fixed"], path, where + ".fixed", pos) * unit)
        elif "sigma" in spec:
            params[name] = ParameterSpec("weighted", _number(spec.get("value"), path, where + ".value", pos) * unit,
                                         _number(spec["sigma"], path, where + ".sigma", sigma=True) * unit)
        else:
            params[name] = ParameterSpec("free", _number(spec["value"], path, where + ".value", pos) * unit)
    return params


def load_threed_project(path: str | Path) -> ThreedProject:
    """Read and check a THREED project file.

    Raises
    ------
    InputError
        For any problem in the manifest or its tables, naming file, line and
        field: unknown point ids, duplicate ids, non-numeric or missing fields,
        σ ≤ 0, correlations that make a covariance not positive definite,
        fewer than three control points.
    """
    path = Path(path)
    doc = _read_toml(path)
    if "simulation" in doc:
        raise InputError("this is a simulation project ([simulation]); run it with sapgo threed-simulate",
                         file=str(path), field="simulation")
    units, fm, fg, fa = _read_units(doc, path)
    msec = _section(doc, "model", path)
    gsec = _section(doc, "ground", path)
    _check_keys(msec, {"file", "sigma", "check"}, path, "model")
    _check_keys(gsec, {"file", "sigma", "fixed"}, path, "ground")
    if "file" not in msec or not isinstance(msec["file"], str):
        raise InputError("needs file = \"TABLE.csv\"", file=str(path), field="model.file")
    mt = read_table(path.parent / msec["file"], required=("point", "x", "y", "z"),
                    optional=("role", "sx", "sy", "sz", "rxy", "rxz", "ryz"), what="model table")
    gt, g_ids, g_xyz, g_cov = _read_ground(gsec, path, fg)
    m_ids = mt.ids("point")
    g_pos = {i: k for k, i in enumerate(g_ids)}
    m_xyz = mt.coordinates(("x", "y", "z"), fm)
    m_sigma = _sigma3(msec.get("sigma"), path, "model.sigma")
    m_cov = mt.covariances(("sx", "sy", "sz"), ("rxy", "rxz", "ryz"), m_sigma, scale=fm)
    as_check = msec.get("check", [])
    if not isinstance(as_check, list) or not all(isinstance(c, (str, int)) for c in as_check):
        raise InputError(f"expected a list of point ids, got {as_check!r}", file=str(path), field="model.check")
    as_check = {str(c) for c in as_check}
    missing = as_check - set(m_ids)
    if missing:
        raise InputError(f"check point(s) {sorted(missing)} are not in the model table {mt.path}",
                         file=str(path), field="model.check")

    roles = []
    for i, pid in enumerate(m_ids):
        role = mt.rows[i].get("role", "").lower() if mt.has("role") else ""
        if role == "":
            role = "control" if pid in g_pos else "pass"
        if role not in ROLES:
            raise mt.error(i, "role", f"'{role}' is not a role; expected one of {', '.join(ROLES)}")
        if pid in as_check:
            role = "check"
        if role in ("control", "check") and pid not in g_pos:
            raise mt.error(i, "point", f"unknown point id '{pid}': a {role} point must be in the ground table {gt.path}")
        roles.append(role)
    ctrl = [i for i, r in enumerate(roles) if r == "control"]
    others = [i for i, r in enumerate(roles) if r != "control"]
    if len(ctrl) < 3:
        raise InputError(f"{len(ctrl)} control point(s) common to the model and ground tables; "
                         "at least three are needed", file=str(mt.path), field="point")
    gi = [g_pos[m_ids[i]] for i in ctrl]
    ctrl_model, ctrl_ground = m_xyz[ctrl], g_xyz[gi]
    _check_not_collinear(ctrl_ground, gt, gi, "ground")
    _check_not_collinear(ctrl_model, mt, ctrl, "model")

    sigma0, options = _read_adjustment(doc, path, fm)
    if sigma0 is None:
        sigma0 = float(np.sqrt(m_cov[ctrl[0], 0, 0]))
    params = _read_parameters(doc, path, fm, fg, fa)
    title = doc.get("title", path.stem)
    check = [i for i in others if roles[i] == "check"]
    return ThreedProject(
        path=path, title=str(title), units=units,
        control_ids=[m_ids[i] for i in ctrl], point_ids=[m_ids[i] for i in others],
        roles={m_ids[i]: roles[i] for i in others}, model_control=ctrl_model, model_control_cov=m_cov[ctrl],
        model_points=m_xyz[others], model_points_cov=m_cov[others], ground_control=ctrl_ground,
        ground_control_cov=None if g_cov is None else g_cov[gi],
        check_ground={m_ids[i]: g_xyz[g_pos[m_ids[i]]] for i in check},
        check_cov={} if g_cov is None else {m_ids[i]: g_cov[g_pos[m_ids[i]]] for i in check}, parameters=params,
        sigma0=sigma0, options=options)


def _check_not_collinear(xyz: np.ndarray, table: Table, rows: list[int], what: str) -> None:
    d = xyz - xyz.mean(axis=0)
    sv = np.linalg.svd(d, compute_uv=False)
    if sv[0] == 0 or sv[1] < 1e-6 * sv[0]:
        lines = ", ".join(str(table.lines[r]) for r in rows)
        raise InputError(f"the control points (lines {lines}) are collinear in the {what} system; "
                         "three points not on one line are needed", file=str(table.path), field="point")


def run_threed_project(project: ThreedProject | str | Path, **overrides: Any) -> ThreedResult:
    """Adjust a THREED project: the Python twin of ``sapgo threed PROJECT``.

    ``overrides`` are keyword arguments of :func:`sapgo.threed.threed`
    (``scale``, ``method``, ``max_iterations``, ``sigma0_rtol``).
    """
    if not isinstance(project, ThreedProject):
        project = load_threed_project(project)
    return threed(project.model_control, project.ground_control, model_cov=project.model_control_cov,
                  ground_cov=project.ground_control_cov, ids=project.control_ids,
                  points=project.model_points, points_cov=project.model_points_cov,
                  points_ids=project.point_ids, check_ground=project.check_ground,
                  check_cov=project.check_cov,
                  parameters=project.parameters, sigma0=project.sigma0,
                  **{**project.options, **overrides})
