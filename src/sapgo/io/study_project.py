"""Monte Carlo study manifests for ``sapgo simulate STUDY.toml``.

A study is a flight configuration (DTAGEN's input), the observations and
their σ, and how many cases to run. Every key names its unit::

    [study]
    name = "Apollo 15 strip with ground control"
    cases = 200             # independent cases
    seed = 0                # case c draws from default_rng([seed, c])
    scale = "a posteriori"  # or "a priori"
    stop = "corrections"    # converged when every correction < correction_tol·σ;
                            # or "wong1974": the seeds' |Δm0| < sigma0_rtol·σ0
    correction_tol = 1e-3   # of the correction rule (fraction of σ)
    sigma0_rtol = 0.01      # of the seeds' rule (fraction of the a-priori σ0)
    max_iterations = 30     # a case still iterating then is not converged

    [flight]
    focal_length_mm = 76.7
    format_mm = 114         # or [x, y]
    altitude_km = 110.3
    photos = 11             # per strip
    strips = 1
    forward_overlap = 0.6
    side_overlap = 0.3
    pattern = 5             # n × n pass points per photo
    relief_m = 0            # σ of random terrain heights
    radius_km = 1737.4      # optional: points on a sphere (the Moon)

    [errors]
    image_um = 5
    tracking_sigma_v = 0.5          # m/s, Table 1 weights; or tracking_m = 20
    tracking_correlation = "independent"   # "random-walk", "velocity"
    altimeter_m = 3
    attitude_arcsec = [10, 20, 10]  # ω, φ, κ
    control = "corners"             # or a list of point ids ("P1", …)
    control_m = 1.0                 # σ of control; absent: held fixed
    check = []
    fixed_photos = ["1"]
    fixed_components = { "2" = "position" }

    [start]                         # optional: how far the approximations start
    position_m = 100
    attitude_deg = 0.06

Unknown sections or keys, wrong types and impossible values are
:class:`sapgo.errors.InputError` naming the file and the key.

Bounds, so that a study runs on a laptop and every σ is a standard error
that carries information (each error message states the bound it broke):

* the block: 2 to 200 photos in all (strips × photos), a pattern of 2 to 50
  points per axis, at most 20 000 ground points and 100 000 image points;
  overlaps up to 95 %; f 1 mm to 10 m, format 1 mm to 2 m, altitude
  0.1 m to 10⁸ m, a radius of 1 km to 10⁹ m; relief σ at most a third of
  the altitude;
* the study: 1 to 10⁶ cases, and no more than 2 GiB of kept results
  (every case keeps the (3n)² joint covariance of its n stations);
  1 to 10 000 iterations; tolerances from 10⁻¹² to 1; seeds from 0 to
  2⁶³ − 1 (NumPy refuses negative seeds);
* σ: lengths (tracking, altimeter, control, start) from 10⁻¹² to 10³ × the
  block's size L (the larger of its ground extent and the altitude;
  above, the observation says nothing about the block, below it is finer
  than the rounding of its coordinates), the altimeter at most a tenth of
  the altitude, the image σ at most a tenth of the format, angles at most
  1 rad, σ_V at most the orbital speed; every σ with a square that is a
  positive normal float.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import arcsec_to_rad
from ..simulate import (CORRELATIONS, Approximations, FlightConfiguration, ObservationErrors, Study, TrackingModel,
                        generate, true_block)
from ..simulate._dtagen import MAX_GRID, MAX_PHOTOS, MAX_SEED
from ..simulate._study import MAX_CASES, MAX_ITERATIONS
from .manifest import check_keys, number, read_toml, section, short

_FLIGHT = {"focal_length_mm", "format_mm", "altitude_km", "photos", "strips", "forward_overlap", "side_overlap",
           "pattern", "relief_m", "radius_km", "seed"}
_ERRORS = {"image_um", "tracking_sigma_v", "tracking_m", "tracking_correlation", "altimeter_m", "attitude_arcsec",
           "control", "control_m", "check", "fixed_photos", "fixed_components"}
_STUDY = {"name", "cases", "seed", "scale", "stop", "correction_tol", "sigma0_rtol", "max_iterations"}
_START = {"position_m", "attitude_deg", "point_m"}

# The manifest key of each attribute the simulation's classes name in their
# errors (InputError.field), per section; an unnamed attribute is the section.
_FLIGHT_KEYS = {"focal_length": "flight.focal_length_mm", "format_size": "flight.format_mm",
                "altitude": "flight.altitude_km", "photos_per_strip": "flight.photos", "strips": "flight.strips",
                "grid": "flight.pattern", "forward_overlap": "flight.forward_overlap",
                "side_overlap": "flight.side_overlap", "relief_sigma": "flight.relief_m",
                "radius": "flight.radius_km", "seed": "flight.seed"}
_ERROR_KEYS = {"image_sigma": "errors.image_um", "altimeter_sigma": "errors.altimeter_m",
               "attitude_sigma": "errors.attitude_arcsec", "control_sigma": "errors.control_m",
               "control": "errors.control", "check": "errors.check", "fixed_photos": "errors.fixed_photos",
               "fixed_components": "errors.fixed_components"}
_START_KEYS = {"position_sigma": "start.position_m", "attitude_sigma": "start.attitude_deg",
               "point_sigma": "start.point_m"}
_STUDY_KEYS = {k: f"study.{k}" for k in ("cases", "seed", "max_iterations", "correction_tol", "sigma0_rtol",
                                         "scale", "stop", "name")}


def _integer(value: Any, path: Path, where: str, minimum: int, maximum: int) -> int:
    """An integer in [minimum, maximum] (TOML integers only; a huge one is
    named by its length, never converted to text)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"expected an integer, got {short(value)}", file=str(path), field=where)
    if not minimum <= value <= maximum:
        raise InputError(f"expected an integer from {minimum} to {maximum}, got {short(value)}", file=str(path),
                         field=where)
    return int(value)


def _ids(value: Any, path: Path, where: str, corners: bool = True) -> tuple[str, ...] | str:
    if corners and value == "corners":
        return "corners"
    if not isinstance(value, list) or not all(isinstance(v, (str, int)) and not isinstance(v, bool) for v in value):
        raise InputError(("expected \"corners\" or a list of point ids" if corners else "expected a list of photo ids")
                         + f", got {short(value)}", file=str(path), field=where)
    return tuple(str(v) for v in value)


def _wrap(path: Path, where: str | dict[str, str], fn, *args, **kwargs):
    """Call a constructor, turning its InputError/ValueError into one naming
    the file and the manifest key: ``where`` is the key, or a map from the
    attribute the error names (:attr:`InputError.field`) to the key, with
    ``""`` the key of errors that name none."""
    try:
        return fn(*args, **kwargs)
    except (InputError, ValueError) as exc:
        attr = getattr(exc, "field", None)
        key = where if isinstance(where, str) else where.get(attr, where[""])
        raise InputError(getattr(exc, "reason", str(exc)), file=str(path), field=key) from None


def load_study(path: str | Path) -> Study:
    """Read a study manifest (see the module docstring).

    Every number is checked where it is read and named by its key: counts
    and sizes within the bounds of :class:`sapgo.simulate.FlightConfiguration`
    and :class:`sapgo.simulate.Study` (at most 200 photos, a 50 × 50 pattern,
    20 000 ground points, 10⁶ cases and 2 GiB of kept results, 10 000
    iterations; seeds from 0 to 2⁶³ − 1), σ within 10⁻¹² to 10³ × the
    block's size (the image σ: up to 0.1 of the format side; angles up to
    1 rad). The flight is then built and one case generated, so that point
    and photo ids that are not in the block fail here, naming their key,
    and not when the cases run.
    """
    path = Path(path)
    doc = read_toml(path, {"study", "flight", "errors", "start"})
    st, fl, er, sa = (section(doc, "study", path, required=False), section(doc, "flight", path),
                      section(doc, "errors", path, required=False), section(doc, "start", path, required=False))
    for sec, allowed, name in ((st, _STUDY, "study"), (fl, _FLIGHT, "flight"), (er, _ERRORS, "errors"),
                               (sa, _START, "start")):
        check_keys(sec, allowed, path, name)
    for key in ("focal_length_mm", "format_mm", "altitude_km", "photos"):
        if key not in fl:
            raise InputError(f"missing key '{key}'", file=str(path), field=f"flight.{key}")
    fmt = fl["format_mm"]
    if isinstance(fmt, list):
        if len(fmt) != 2:
            raise InputError(f"expected one number or [x, y], got {short(fmt)}", file=str(path),
                             field="flight.format_mm")
        fmt_m: Any = tuple(number(v, path, "flight.format_mm", positive=True) / 1e3 for v in fmt)
    else:
        fmt_m = number(fmt, path, "flight.format_mm", positive=True) / 1e3
    config = _wrap(path, {**_FLIGHT_KEYS, "": "flight"}, FlightConfiguration,
                   focal_length=number(fl["focal_length_mm"], path, "flight.focal_length_mm", positive=True) / 1e3,
                   format_size=fmt_m,
                   altitude=number(fl["altitude_km"], path, "flight.altitude_km", positive=True) * 1e3,
                   photos_per_strip=_integer(fl["photos"], path, "flight.photos", 1, MAX_PHOTOS),
                   strips=_integer(fl.get("strips", 1), path, "flight.strips", 1, MAX_PHOTOS),
                   forward_overlap=number(fl.get("forward_overlap", 0.6), path, "flight.forward_overlap"),
                   side_overlap=number(fl.get("side_overlap", 0.3), path, "flight.side_overlap"),
                   grid=_integer(fl.get("pattern", 5), path, "flight.pattern", 2, MAX_GRID),
                   relief_sigma=number(fl.get("relief_m", 0.0), path, "flight.relief_m"),
                   radius=None if "radius_km" not in fl else
                   number(fl["radius_km"], path, "flight.radius_km", positive=True) * 1e3,
                   seed=_integer(fl.get("seed", 0), path, "flight.seed", 0, MAX_SEED))

    tracking: Any = None
    tracking_key = "errors.tracking_m"
    if "tracking_sigma_v" in er and "tracking_m" in er:
        raise InputError("give tracking_sigma_v (m/s, Table 1) or tracking_m, not both", file=str(path),
                         field="errors.tracking_m")
    if "tracking_sigma_v" in er:
        tracking_key = "errors.tracking_sigma_v"
        corr = er.get("tracking_correlation", "independent")
        if corr not in CORRELATIONS:
            raise InputError(f"expected one of {', '.join(map(repr, CORRELATIONS))}, got {short(corr)}",
                             file=str(path), field="errors.tracking_correlation")
        tracking = _wrap(path, "errors.tracking_sigma_v", TrackingModel,
                         number(er["tracking_sigma_v"], path, "errors.tracking_sigma_v", positive=True),
                         correlation=corr)
    elif "tracking_m" in er:
        tracking = number(er["tracking_m"], path, "errors.tracking_m", positive=True)
    elif "tracking_correlation" in er:
        raise InputError("tracking_correlation needs tracking_sigma_v", file=str(path),
                         field="errors.tracking_correlation")
    att = er.get("attitude_arcsec")
    if att is not None:
        if isinstance(att, (int, float)) and not isinstance(att, bool):
            att = [att] * 3
        if not isinstance(att, list) or len(att) != 3:
            raise InputError(f"expected one number or [ω, φ, κ], got {short(att)}", file=str(path),
                             field="errors.attitude_arcsec")
        att = tuple(float(arcsec_to_rad(number(a, path, "errors.attitude_arcsec", positive=True))) for a in att)
    fixed = _ids(er.get("fixed_photos", ["1"]), path, "errors.fixed_photos", corners=False)
    comps = er.get("fixed_components", {})
    if not isinstance(comps, dict):
        raise InputError(f"expected a table photo = \"position\" | \"attitude\" | \"all\" | [6 booleans], "
                         f"got {short(comps)}", file=str(path), field="errors.fixed_components")
    errors = _wrap(path, {**_ERROR_KEYS, "tracking": tracking_key, "": "errors"}, ObservationErrors,
                   image_sigma=number(er.get("image_um", 5.0), path, "errors.image_um", positive=True) * 1e-6,
                   tracking=tracking,
                   altimeter_sigma=None if "altimeter_m" not in er else
                   number(er["altimeter_m"], path, "errors.altimeter_m", positive=True),
                   attitude_sigma=att,
                   control=_ids(er.get("control", []), path, "errors.control"),
                   check=_ids(er.get("check", []), path, "errors.check"),
                   control_sigma=None if "control_m" not in er else
                   number(er["control_m"], path, "errors.control_m", positive=True),
                   fixed_photos=fixed,
                   fixed_components={str(k): v for k, v in comps.items()})
    start = _wrap(path, {**_START_KEYS, "": "start"}, Approximations,
                  position_sigma=number(sa.get("position_m", 100.0), path, "start.position_m"),
                  attitude_sigma=float(np.radians(number(sa.get("attitude_deg", float(np.degrees(1e-3))), path,
                                                         "start.attitude_deg"))),
                  point_sigma=None if "point_m" not in sa else number(sa["point_m"], path, "start.point_m"))
    # σ against the block they are drawn for (10⁻¹² to 10³ block sizes).
    _wrap(path, {**_ERROR_KEYS, "tracking": tracking_key, "": "errors"}, errors.check_scale, config)
    _wrap(path, {**_START_KEYS, "": "start"}, start.check_scale, config)
    scale = st.get("scale", "a posteriori")
    if scale not in ("a posteriori", "a priori"):
        raise InputError(f"expected \"a posteriori\" or \"a priori\", got {short(scale)}", file=str(path),
                         field="study.scale")
    stop = st.get("stop", "corrections")
    if stop not in ("corrections", "wong1974"):
        raise InputError(f'expected "corrections" (every correction below correction_tol·σ) or "wong1974" (the '
                         f"seeds' |Δm0| < sigma0_rtol·σ0), got {short(stop)}", file=str(path), field="study.stop")
    name = st.get("name", path.stem)
    if not isinstance(name, str):
        raise InputError(f"expected a string, got {short(name)}", file=str(path), field="study.name")
    study = _wrap(path, {**_STUDY_KEYS, "": "study"}, Study, config, errors,
                  cases=_integer(st.get("cases", 200), path, "study.cases", 1, MAX_CASES),
                  seed=_integer(st.get("seed", 0), path, "study.seed", 0, MAX_SEED), approximations=start,
                  scale=scale, stop=stop,
                  max_iterations=_integer(st.get("max_iterations", 30), path, "study.max_iterations", 1,
                                          MAX_ITERATIONS),
                  correction_tol=number(st.get("correction_tol", 1e-3), path, "study.correction_tol", positive=True),
                  sigma0_rtol=number(st.get("sigma0_rtol", 0.01), path, "study.sigma0_rtol", positive=True),
                  name=name)
    # The block and one case of it: ids of points and photos that the block
    # lacks, a photo with no tie, a range with no target fail now, by key.
    truth = _wrap(path, {**_FLIGHT_KEYS, "": "flight"}, true_block, config)
    _wrap(path, {**_ERROR_KEYS, "": "errors"}, generate, config, errors, np.random.default_rng(0),
          approximations=start, truth=truth)
    return study
