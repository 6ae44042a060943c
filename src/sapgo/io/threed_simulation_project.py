"""THREED simulation set-ups: the configuration a mission designer studies.

Either a THREED project (its control points' ground coordinates are taken as
the truth, its σ as stated, its model scale as the truth), or a manifest with
a ``[simulation]`` section, e.g. the 1975 paper's coordinate-transformation
case (``examples/threed-simulation/wong1975_case2.toml``)::

    title = "Wong (1975) Table 1, case 2"

    [units]
    model = "m"
    ground = "m"
    angles = "deg"

    [simulation]
    grid = [5, 5]                  # control points in a rectangular array ...
    extent = [125000.0, 125000.0]  # ... over this area, ground units
    scale = 1.0                    # true scale, model units per ground unit
    rotation = [0.0, 0.0, 0.0]     # true ω, φ, κ in [units].angles
    cases = 200
    seed = 1975

    [model]
    sigma = [0.1, 0.1, 0.1]        # model units

    [ground]
    sigma = [10.0, 10.0, 10.0]     # ground units; or file = "control.csv"

Bounds, so that a set-up runs on a laptop and every σ means something: a grid
of 2 to 100 points per axis (at most 10 000 control points, about a second a
case), at most 10⁶ cases, seeds from 0 to 2⁶³ − 1, extent, origin and
translation at most 10⁹ m, a true scale from 10⁻⁹ to 10⁹, and σ from 10⁻¹²
to 10³ × the control's extent (the model's times the scale). A value outside
is an :class:`sapgo.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.similarity import similarity_from_points
from ..threed import ParameterSpec, ThreedSimulation, simulate
from ..threed._simulate import MAX_CASES, MAX_COORDINATE, MAX_POINTS, MAX_SEED, SCALE_RANGE
from .manifest import short
from .threed_project import (_check_keys, _ground_cov, _number, _read_adjustment, _read_ground,
                             _read_parameters, _read_toml, _read_units, _section, _sigma3,
                             load_threed_project)
from .units import DeclaredUnits

#: Most control points along each axis of a ``grid`` (100 × 100 = MAX_POINTS).
MAX_GRID = 100
#: σ relative to the control's extent L: above 10³·L the control says nothing
#: about the orientation; below 10⁻¹²·L it is finer than the rounding of the
#: coordinates (the bounds of ``sapgo simulate`` too).
SIGMA_RELATIVE = (1e-12, 1e3)


@dataclass
class ThreedSimulationSetup(DeclaredUnits):
    """Everything :func:`sapgo.threed.simulate` needs, in SI units.

    Attributes
    ----------
    control_ids : list of str
    ground : ndarray, shape (n, 3)
        True ground coordinates of the control points [m].
    ground_cov : ndarray (n, 3, 3) or None
    model_cov : ndarray (n, 3, 3)
    scale : float
        True λ (model metres per ground metre).
    rotation : ndarray (3,) [rad]
    translation : ndarray (3,) or None [m] (None: the centroid)
    cases, seed : int
    options : dict
        Solver options from ``[adjustment]`` (method, max_iterations, sigma0_rtol).
    """

    path: Path
    title: str
    units: dict[str, str]
    control_ids: list[str]
    ground: np.ndarray
    ground_cov: np.ndarray | None
    model_cov: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray | None
    cases: int
    seed: int
    parameters: dict[str, ParameterSpec]
    sigma0: float
    options: dict = field(default_factory=dict)


def _vector(value, n: int, path: Path, where: str, positive: bool = False) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"expected a list of {n} numbers, got {short(value)}", file=str(path), field=where)
    return np.array([_number(v, path, where, positive) for v in value])


def _integer(value, path: Path, where: str, minimum: int, maximum: int) -> int:
    """A TOML integer in [minimum, maximum]; a huge one is named by its
    length, never converted to text."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise InputError(f"expected an integer, got {short(value)}", file=str(path), field=where)
    if not minimum <= value <= maximum:
        raise InputError(f"expected an integer from {minimum} to {maximum}, got {short(value)}", file=str(path),
                         field=where)
    return value


def _check_scale(path: Path, ground: np.ndarray, gcov: np.ndarray | None, mcov: np.ndarray, scale: float,
                 ground_file: str | None) -> None:
    """σ of the ground and model coordinates against the control's extent
    L (the largest side of its bounding box; :data:`SIGMA_RELATIVE`), the
    model's scaled by λ; the number of points and their coordinates
    (:data:`MAX_POINTS`, :data:`MAX_COORDINATE`)."""
    where = "ground.file" if ground_file else "simulation.grid"
    if len(ground) > MAX_POINTS:
        raise InputError(f"{len(ground)} control points; at most {MAX_POINTS} (a case of that many takes about "
                         "a second)", file=ground_file or str(path), field=None if ground_file else where)
    if np.max(np.abs(ground)) > MAX_COORDINATE:
        raise InputError(f"ground coordinates reach {np.max(np.abs(ground)):.4g} m; at most {MAX_COORDINATE:g} m",
                         file=ground_file or str(path), field=None if ground_file else "simulation.origin")
    sv = np.linalg.svd(ground - ground.mean(axis=0), compute_uv=False)
    if not sv[0] > 0 or sv[1] < 1e-5 * sv[0]:
        # The model coordinates, drawn with noise, must stay clear of the
        # adjustment's own collinearity test (10⁻⁶): a margin of ten.
        raise InputError("the control points are (nearly) collinear; a 3D transformation needs three points "
                         "well off one line", file=ground_file or str(path),
                         field=None if ground_file else "simulation.extent")
    L = float(np.max(np.ptp(ground, axis=0)))
    lo, hi = SIGMA_RELATIVE
    for what, cov, unit_scale, key in (("ground", gcov, 1.0, "ground.sigma"), ("model", mcov, scale, "model.sigma")):
        if cov is None:
            continue
        sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
        if not np.all(np.isfinite(sd)):
            raise InputError(f"the {what} σ are not finite", file=str(path), field=key)
        big, small = float(np.max(sd)), float(np.min(sd))
        if big > hi * L * unit_scale:
            raise InputError(f"a {what} σ of {big:.4g} m is more than {hi:g}× the control's extent "
                             f"({L * unit_scale:.4g} m{' in the model' if what == 'model' else ''}): such "
                             f"coordinates say nothing about the orientation; at most {hi * L * unit_scale:.4g} m",
                             file=str(path), field=key)
        if small < lo * L * unit_scale:
            raise InputError(f"a {what} σ of {small:.4g} m is less than {lo:g}× the control's extent, finer than "
                             f"the rounding of its coordinates; at least {lo * L * unit_scale:.4g} m",
                             file=str(path), field=key)


def load_threed_simulation(path: str | Path) -> ThreedSimulationSetup:
    """Read a simulation set-up (a ``[simulation]`` manifest or a THREED project)."""
    path = Path(path)
    doc = _read_toml(path)
    if "simulation" not in doc:
        p = load_threed_project(path)
        lam = similarity_from_points(p.ground_control, p.model_control)[0]
        return ThreedSimulationSetup(p.path, p.title, p.units, p.control_ids, p.ground_control,
                                     p.ground_control_cov, p.model_control_cov, lam, np.zeros(3), None,
                                     100, 0, p.parameters, p.sigma0,
                                     {k: v for k, v in p.options.items() if k != "scale"})
    units, fm, fg, fa = _read_units(doc, path)
    sim = _section(doc, "simulation", path)
    _check_keys(sim, {"grid", "extent", "origin", "scale", "rotation", "translation", "cases", "seed"},
                path, "simulation")
    msec = _section(doc, "model", path)
    gsec = _section(doc, "ground", path)
    _check_keys(msec, {"sigma"}, path, "model")
    _check_keys(gsec, {"file", "sigma", "fixed"}, path, "ground")
    if ("grid" in sim) == ("file" in gsec):
        raise InputError("give the control either as [simulation] grid = [nx, ny] with extent, "
                         "or as [ground] file = \"TABLE.csv\" (one of the two)", file=str(path), field="simulation.grid")
    ground_file = None
    if "grid" in sim:
        nx, ny = (_integer(v, path, "simulation.grid", 2, MAX_GRID) for v in _vector_raw(sim["grid"], path))
        if "extent" not in sim:
            raise InputError("a grid needs extent = [width, height] in ground units", file=str(path),
                             field="simulation.extent")
        ex = _vector(sim["extent"], 2, path, "simulation.extent", positive=True) * fg
        origin = _vector(sim.get("origin", [0.0, 0.0, 0.0]), 3, path, "simulation.origin") * fg
        for key, v in (("simulation.extent", ex), ("simulation.origin", origin)):
            if not np.all(np.abs(v) <= MAX_COORDINATE):  # inf after the unit too
                raise InputError(f"at most {MAX_COORDINATE:g} m, got {short([float(x) for x in v])}",
                                 file=str(path), field=key)
        xs, ys = np.linspace(0.0, ex[0], nx), np.linspace(0.0, ex[1], ny)
        # Row by row from the origin (y outer, x inner), as the example tables.
        ground = np.column_stack([np.tile(xs, ny), np.repeat(ys, nx), np.zeros(nx * ny)]) + origin
        ids = [str(i + 1) for i in range(len(ground))]
        gcov = _ground_cov(gsec, path, fg, None, len(ground))
    else:
        gt, ids, ground, gcov = _read_ground(gsec, path, fg)
        ground_file = str(gt.path)
        if len(ids) < 3:
            raise InputError(f"{len(ids)} control point(s); at least three are needed", file=str(gt.path))
    m_sigma = _sigma3(msec.get("sigma"), path, "model.sigma")
    if m_sigma is None:
        raise InputError("give the model σ: sigma = [sx, sy, sz]", file=str(path), field="model.sigma")
    mcov = np.broadcast_to(np.diag((np.array(m_sigma) * fm) ** 2), (len(ground), 3, 3)).copy()
    if "scale" not in sim:
        raise InputError("give the true model scale (model units per ground unit)", file=str(path),
                         field="simulation.scale")
    scale = _number(sim["scale"], path, "simulation.scale", positive=True) * fm / fg
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        raise InputError(f"the true scale is {scale:.4g} model metres per ground metre; it must lie between "
                         f"{SCALE_RANGE[0]:g} and {SCALE_RANGE[1]:g}", file=str(path), field="simulation.scale")
    rotation = _vector(sim.get("rotation", [0.0, 0.0, 0.0]), 3, path, "simulation.rotation") * fa
    if np.max(np.abs(rotation)) > 4 * np.pi:
        raise InputError(f"{short([float(x) for x in rotation / fa])}: an angle of more than two turns is no "
                         "angle (check the unit)", file=str(path), field="simulation.rotation")
    translation = (_vector(sim["translation"], 3, path, "simulation.translation") * fg
                   if "translation" in sim else None)
    if translation is not None and not np.all(np.abs(translation) <= MAX_COORDINATE):
        raise InputError(f"at most {MAX_COORDINATE:g} m, got {short([float(x) for x in translation])}",
                         file=str(path), field="simulation.translation")
    _check_scale(path, ground, gcov, mcov, scale, ground_file)
    sigma0, options = _read_adjustment(doc, path, fm)
    if "scale" in options:
        raise InputError("a simulation reports both scalings of σ; remove scale from [adjustment]",
                         file=str(path), field="adjustment.scale")
    title = doc.get("title", path.stem)
    if not isinstance(title, str):
        raise InputError(f"expected a string, got {short(title)}", file=str(path), field="title")
    return ThreedSimulationSetup(
        path, title, units, ids, ground, gcov, mcov, scale, rotation, translation,
        _integer(sim.get("cases", 100), path, "simulation.cases", 1, MAX_CASES),
        _integer(sim.get("seed", 0), path, "simulation.seed", 0, MAX_SEED),
        _read_parameters(doc, path, fm, fg, fa), sigma0 if sigma0 is not None else m_sigma[0] * fm, options)


def _vector_raw(value, path: Path) -> list:
    if not isinstance(value, list) or len(value) != 2:
        raise InputError(f"expected [nx, ny], got {short(value)}", file=str(path), field="simulation.grid")
    return value


def run_threed_simulation(setup: ThreedSimulationSetup | str | Path, **overrides) -> ThreedSimulation:
    """Run a simulation set-up: the Python twin of ``sapgo threed-simulate``.

    ``overrides``: ``cases``, ``seed``, ``scale`` [SI], ``rotation`` [rad],
    and the solver options (``stop``, ``correction_tol``, ``sigma0_rtol``,
    ``max_iterations``, ``method``), which replace the set-up's.
    """
    if not isinstance(setup, ThreedSimulationSetup):
        setup = load_threed_simulation(setup)
    kw = dict(scale=setup.scale, rotation=setup.rotation, cases=setup.cases, seed=setup.seed)
    options = dict(setup.options)
    for k, v in overrides.items():
        if v is not None:
            (kw if k in kw else options)[k] = v
    return simulate(setup.ground, ground_cov=setup.ground_cov, model_cov=setup.model_cov,
                    translation=setup.translation, parameters=setup.parameters, sigma0=setup.sigma0,
                    **kw, **options)
