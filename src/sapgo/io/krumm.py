"""Geodetic networks in the Krumm format (GNU Gama's ``krumm2gama-local`` input).

F. Krumm's *Geodetic Network Adjustment Examples* (Universität Stuttgart)
restate textbook networks (Ghilani, Wolf, Höpke, …) in a plain-text format of
``[Section]`` blocks; GNU Gama ships them as test data. This module reads such a
file into a :class:`KrummNetwork` (everything converted to SI: metres,
radians) and builds the least-squares :class:`~sapgo.lsq.Problem` from it with
the observation types of :mod:`sapgo.observations`.

The format, as read here
------------------------
* Text is UTF-8. Everything from ``%`` or ``#`` to the end of a line is a
  comment; blank lines mean nothing. A line starting with ``[`` opens a
  section; the header may carry units after commas: ``[Winkel,dms,s]`` = angle
  values in degrees-minutes-seconds (``45°12'34.5"``), their σ in seconds.
* ``[Coordinates]``: ``id x y [H]`` or ``id H``. **x is east, y north** (GNU
  Gama converts with ``axes-xy="en"``), H (or z) up, in metres. A line of two
  numbers is a height only.
* ``[Datum]``: ``fix`` and ``free`` followed by coordinate names, over one or
  more lines. In 2-D and 3-D a name is the component letter and the point id
  (``xA``, ``y20``, ``z1``); in a height network the point id alone (the
  height). ``fix`` holds components at their given values; ``free`` makes the
  named points the datum points of inner constraints (minimum-trace datum),
  see :meth:`sapgo.lsq.Problem.set_inner_constraints`. ``dyn`` (weighted
  datum) is not supported.
* ``[Sigma0]``: ``value [unit]`` — the a priori σ0 (m, cm, mm, gon, mgon, cc,
  s, deg, rad; converted to SI; a bare number is kept as it is). It scales
  nothing: the weights are ``σ0²/σ²`` and the covariances ``σ0² N⁻¹`` do not
  depend on it; the computed m0 is reported in its unit.
* Observations, one per line; **σ may be omitted and is then that of the line
  above** (the first line of a section must give it):

  - ``[Distances]``: ``from to s [σ_c [σ_s]]``, horizontal distance [m];
  - ``[SpatialDistances]``: ``from to d [σ [h_i h_t]]``, slope distance [m]
    with instrument and target heights;
  - ``[Directions]``: ``station target r [σ]`` [gon];
  - ``[Angles]``, ``[Winkel]``: ``station backsight foresight β [σ]`` [gon];
  - ``[Azimuth]``, ``[GridBearings]``: ``from to α [σ]``, grid bearing [gon];
  - ``[VerticalAngles]``: ``from to e [σ [h_i h_t]]``, above the horizon [gon];
  - ``[ZenithAngles]``: ``from to z [σ [h_i h_t]]`` [gon];
  - ``[LevelledHeightDifferences]``: ``from to ΔH L [σ_km]`` [m];
  - ``[ApproximateOrientation]``: ``station o`` [gon], starting values only.

  Angle sections read ``,dms`` (σ in seconds unless a second unit follows),
  ``,gon``, ``,mgon``, ``,deg``, ``,rad``; σ units also ``,s`` (arc-seconds),
  ``,cc``, ``,mgon``; length sections ``,m``, ``,cm``, ``,mm``, ``,km``
  (value, then σ). ``[Distances]`` are horizontal also in 3-D. Directions are grouped into one set per station, with
  one orientation unknown each (as GNU Gama does). Angles are clockwise from
  the backsight to the foresight; azimuths clockwise from grid north.
* Distance σ: ``σ² = σ_c² + s·σ_s²`` with s in metres (the formula printed in
  the format description and most files), unless the comment just above the
  section header gives ``σ² = σ_c² + (s[km]·σ_s)²`` (σ_s in m/km, as in the
  Höpke example), which is then used; ``distance_sigma_model`` overrides.
* Levelled height differences: ``σ = σ_km·√(L/1 km)`` with L in metres.

Sections ``[Project]``, ``[Source]``/``[Quelle]`` are kept as text,
``[Graphics]`` is ignored; any other section is refused with its line.
Every error names the file, line and field.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputError
from .files import read_input, split_lines
from ..lsq import Problem
from ..observations import (
    approximate_orientations,
    azimuth_group,
    direction_group,
    height_difference_group,
    horizontal_angle_group,
    horizontal_distance_group,
    levelling_sigma,
    slope_distance_group,
    vertical_angle_group,
)

GON = math.pi / 200.0
ARCSEC = math.pi / (180.0 * 3600.0)
ANGLE_UNITS = {"gon": GON, "mgon": GON * 1e-3, "c": GON * 1e-2, "cc": GON * 1e-4,
               "deg": math.pi / 180.0, "min": math.pi / 180.0 / 60.0, "s": ARCSEC,
               "rad": 1.0, "mrad": 1e-3}
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "km": 1e3}

#: Observation sections: kind, whether angular, minimal dimension.
_OBSERVATION_SECTIONS = {
    "Distances": ("distance", False, 2),
    "SpatialDistances": ("slope distance", False, 3),
    "Directions": ("direction", True, 2),
    "Direction": ("direction", True, 2),
    "Angles": ("angle", True, 2),
    "Winkel": ("angle", True, 2),
    "Azimuth": ("azimuth", True, 2),
    "Azimuths": ("azimuth", True, 2),
    "GridBearings": ("azimuth", True, 2),
    "VerticalAngles": ("vertical angle", True, 3),
    "ZenithAngles": ("zenith angle", True, 3),
    "LevelledHeightDifferences": ("height difference", False, 1),
}
_TEXT_SECTIONS = {"Project": "project", "Source": "source", "Quelle": "source"}
_OTHER_SECTIONS = {"Coordinates", "Datum", "Sigma0", "Graphics", "ApproximateOrientation"}

DistanceSigmaModel = Literal["auto", "linear-variance", "proportional"]

_DMS = re.compile(r"""^([+-]?)(\d+)°(?:(\d+)')?(?:(\d+(?:\.\d*)?)")?$""")
_DMS_DASH = re.compile(r"^([+-]?)(\d+)-(\d+)-(\d+(?:\.\d*)?)$")


@dataclass(frozen=True)
class KrummObservation:
    """One observation line, in SI units.

    Attributes
    ----------
    kind : str
        ``"distance"`` (horizontal), ``"slope distance"``, ``"direction"``,
        ``"angle"``, ``"azimuth"``, ``"vertical angle"``, ``"zenith angle"``
        or ``"height difference"``.
    points : tuple of str
        ``(from, to)``, or ``(station, backsight, foresight)`` for an angle.
    value : float
        Observed value [m or rad].
    sigma : float
        Its standard deviation [m or rad].
    line : int
        Line of the file (from 1).
    from_dh, to_dh : float
        Instrument and target heights [m] (slope distances, vertical and
        zenith angles).
    """

    kind: str
    points: tuple[str, ...]
    value: float
    sigma: float
    line: int
    from_dh: float = 0.0
    to_dh: float = 0.0


@dataclass(frozen=True)
class KrummCluster:
    """Correlated observations (GNU Gama's ``<cov-mat>`` of a cluster).

    Attributes
    ----------
    members : tuple of int
        Indices into :attr:`KrummNetwork.observations`.
    covariance : ndarray, shape (k, k)
        Their joint covariance in SI units squared (m², rad²); its diagonal
        equals the members' ``sigma ** 2``.
    line : int
        Line of the file where the cluster starts.
    """

    members: tuple[int, ...]
    covariance: np.ndarray
    line: int = 0


@dataclass
class KrummNetwork:
    """A Krumm-format network file, read and converted to SI units.

    Attributes
    ----------
    path : str
    project, source : str
        The text of ``[Project]`` and ``[Source]``.
    dimension : int
        1 (heights), 2 (plane) or 3, from the observation sections (the
        largest they need, as in GNU Gama).
    ids : list of str
        Points in the order of ``[Coordinates]``.
    coordinates : ndarray, shape (n, 3)
        x (east), y (north), H (up) [m]; NaN where not given.
    fixed, free : dict of str to set of str
        Components (``"x"``, ``"y"``, ``"z"``; ``"z"`` is also the height of a
        height network) named after ``fix`` and ``free`` in ``[Datum]``.
    sigma0 : float
        A priori σ0, in SI units if the file gave a unit.
    sigma0_unit : str or None
    observations : list of KrummObservation
    orientations : dict of str to float
        ``[ApproximateOrientation]`` [rad].
    datum_line : int or None
        Line of the ``[Datum]`` header.
    clusters : list of KrummCluster
        Groups of correlated observations (GNSS baselines, correlated
        distances, observed coordinates of a weighted datum); observations in
        no cluster are uncorrelated.
    conditions : list
        Restrictions (conditions between unknowns), in the order of the file.
    extra_unknowns : list
        Additional unknowns (e.g. scale and additive constant of distances).
    """

    path: str
    project: str = ""
    source: str = ""
    dimension: int = 0
    ids: list[str] = field(default_factory=list)
    coordinates: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    fixed: dict[str, set[str]] = field(default_factory=dict)
    free: dict[str, set[str]] = field(default_factory=dict)
    sigma0: float = 1.0
    sigma0_unit: str | None = None
    observations: list[KrummObservation] = field(default_factory=list)
    orientations: dict[str, float] = field(default_factory=dict)
    datum_line: int | None = None
    clusters: list[KrummCluster] = field(default_factory=list)
    conditions: list = field(default_factory=list)
    extra_unknowns: list = field(default_factory=list)

    @property
    def components(self) -> tuple[str, ...]:
        """Names of the point components in the problem: ``("H",)``,
        ``("x", "y")``, ``("x", "y", "z")``, or ``("x", "y", "H")`` for a plane
        network with levelling."""
        if self.dimension == 1:
            return ("H",)
        if self.dimension == 3:
            return ("x", "y", "z")
        if any(o.kind == "height difference" for o in self.observations):
            return ("x", "y", "H")
        return ("x", "y")

    def kinds(self) -> set[str]:
        return {o.kind for o in self.observations}


# -- reading ---------------------------------------------------------------------

class _Reader:
    def __init__(self, path: str, distance_sigma_model: DistanceSigmaModel) -> None:
        self.path = path
        self.net = KrummNetwork(path=path)
        self.coords: dict[str, tuple[list[float], int]] = {}
        self.dist_model = distance_sigma_model
        self.dims: list[int] = []
        self.datum_lines: dict[str, int] = {}

    def error(self, message: str, line: int, field_: str | None = None) -> InputError:
        return InputError(message, file=self.path, line=line, field=field_)

    def number(self, token: str, line: int, what: str) -> float:
        try:
            v = float(token)
        except ValueError:
            raise self.error(f"{token!r} is not a number", line, what) from None
        if not math.isfinite(v):
            raise self.error(f"{token!r} is not a finite number", line, what)
        return v

    def sigma(self, token: str, line: int, what: str = "sigma") -> float:
        v = self.number(token, line, what)
        if not v > 0:
            raise self.error(f"standard deviation must be positive, got {token}", line, what)
        return v

    def angle(self, token: str, unit: str, line: int, what: str) -> float:
        if unit == "dms":
            m = _DMS.match(token) or _DMS_DASH.match(token)
            if not m:
                raise self.error(f"{token!r} is not an angle in degrees, minutes, seconds "
                                 "(expected e.g. 45°12'34.5\")", line, what)
            sign, d, mi, s = m.groups()
            mi_v, s_v = float(mi or 0), float(s or 0)
            if mi_v >= 60 or s_v >= 60:
                raise self.error(f"{token!r}: minutes and seconds must be below 60", line, what)
            v = (float(d) + mi_v / 60.0 + s_v / 3600.0) * math.pi / 180.0
            return -v if sign == "-" else v
        return self.number(token, line, what) * ANGLE_UNITS[unit]

    # sections -----------------------------------------------------------------
    def read(self, text: str) -> KrummNetwork:
        section: str | None = None
        state: dict = {}
        comments: list[str] = []
        datum_mode: str | None = None
        text_lines: dict[str, list[str]] = {"project": [], "source": []}
        for lineno, raw in enumerate(split_lines(text), start=1):
            cut = min([i for i in (raw.find("%"), raw.find("#")) if i >= 0], default=len(raw))
            line, comment = raw[:cut].strip(), raw[cut + 1:]
            if not line:
                if cut < len(raw):
                    comments.append(comment)
                continue
            if line.startswith("["):
                section, state = self.header(line, lineno, comments)
                datum_mode = None
                comments = []
                continue
            comments = []
            if section is None:
                raise self.error("data before the first [Section] header", lineno)
            tokens = line.split()
            if section in _TEXT_SECTIONS:
                text_lines[_TEXT_SECTIONS[section]].append(line)
            elif section == "Graphics":
                continue
            elif section == "Coordinates":
                self.coordinate(tokens, lineno)
            elif section == "Datum":
                datum_mode = self.datum(tokens, lineno, datum_mode)
            elif section == "Sigma0":
                self.sigma0(tokens, lineno)
            elif section == "ApproximateOrientation":
                if len(tokens) != 2:
                    raise self.error(f"expected 'station orientation', got {len(tokens)} fields", lineno)
                self.net.orientations[tokens[0]] = self.angle(tokens[1], state["unit"], lineno, "orientation")
            else:
                self.observation(section, state, tokens, lineno)
        self.net.project = "\n".join(text_lines["project"])
        self.net.source = "\n".join(text_lines["source"])
        return self.finish()

    def header(self, line: str, lineno: int, comments: list[str]) -> tuple[str, dict]:
        if not line.endswith("]"):
            raise self.error(f"section header {line!r} does not end with ']'", lineno)
        parts = [p.strip() for p in line[1:-1].split(",")]
        name, units = parts[0], parts[1:]
        state: dict = {"name": name, "sigma": None, "sigma_s": 0.0, "header_line": lineno}
        if name in _TEXT_SECTIONS or name in ("Coordinates", "Datum", "Sigma0", "Graphics"):
            if units:
                raise self.error(f"section [{name}] takes no units", lineno)
            if name == "Datum":
                self.net.datum_line = lineno
            return name, state
        if name == "ApproximateOrientation":
            state["unit"] = units[0] if units else "gon"
            if state["unit"] != "dms":
                self.angle_unit(state["unit"], lineno)
            return name, state
        if name not in _OBSERVATION_SECTIONS:
            supported = ", ".join(f"[{s}]" for s in [*_OBSERVATION_SECTIONS, *_TEXT_SECTIONS, *_OTHER_SECTIONS])
            raise self.error(f"section [{name}] is not supported (supported: {supported})", lineno)
        kind, angular, dim = _OBSERVATION_SECTIONS[name]
        self.dims.append(dim)
        state["kind"] = kind
        if len(units) > 2:
            raise self.error(f"at most two units (value, sigma) in a section header, got {units}", lineno)
        if angular:
            unit = units[0] if units else "gon"
            if unit != "dms":
                self.angle_unit(unit, lineno)
            sunit = units[1] if len(units) > 1 else ("s" if unit == "dms" else unit)
            state["unit"], state["sunit"] = unit, sunit
            state["sfactor"] = self.angle_unit(sunit, lineno)
        else:
            unit = units[0] if units else "m"
            sunit = units[1] if len(units) > 1 else unit
            for u in (unit, sunit):
                if u not in LENGTH_UNITS:
                    raise self.error(f"unknown length unit {u!r} (expected one of {sorted(LENGTH_UNITS)})", lineno)
            state["factor"], state["sfactor"] = LENGTH_UNITS[unit], LENGTH_UNITS[sunit]
        if kind == "distance":
            model = self.dist_model
            if model == "auto":
                text = re.sub(r"\s+", "", " ".join(comments))
                model = "proportional" if "(s[km]*sigma_s)^2" in text else "linear-variance"
            state["model"] = model
        return name, state

    def angle_unit(self, unit: str, lineno: int) -> float:
        if unit not in ANGLE_UNITS:
            raise self.error(f"unknown angle unit {unit!r} (expected dms or one of {sorted(ANGLE_UNITS)})", lineno)
        return ANGLE_UNITS[unit]

    def coordinate(self, tokens: list[str], lineno: int) -> None:
        if len(tokens) not in (2, 3, 4):
            raise self.error(f"expected 'id x y [H]' or 'id H', got {len(tokens)} fields", lineno)
        pid = tokens[0]
        if pid in self.coords:
            raise self.error(f"point {pid!r} listed twice (first on line {self.coords[pid][1]})", lineno, "id")
        names = {2: ["H"], 3: ["x", "y"], 4: ["x", "y", "H"]}[len(tokens)]
        vals = [self.number(t, lineno, nm) for t, nm in zip(tokens[1:], names)]
        xyz = [math.nan] * 3
        if len(tokens) == 2:
            xyz[2] = vals[0]
        else:
            xyz[:len(vals)] = vals
        self.coords[pid] = (xyz, lineno)

    def datum(self, tokens: list[str], lineno: int, mode: str | None) -> str | None:
        for t in tokens:
            if t in ("fix", "free"):
                mode = t
                continue
            if t == "dyn":
                raise self.error("a dynamic (weighted) datum is not supported", lineno, "dyn")
            if mode is None:
                raise self.error(f"{t!r}: expected 'fix' or 'free' before the coordinate names", lineno)
            target = self.net.fixed if mode == "fix" else self.net.free
            # A bare point id names its height; a component letter and id otherwise.
            if t in self.coords and not (t[0].lower() in "xyzh" and t[1:] in self.coords):
                pid, comp = t, "z"
            elif t[0].lower() in "xyzh" and t[1:] in self.coords:
                pid, comp = t[1:], {"h": "z"}.get(t[0].lower(), t[0].lower())
            else:
                raise self.error(f"{t!r} names no point of [Coordinates] (expected e.g. xA, yA, or a point "
                                 "id in a height network)", lineno, t)
            target.setdefault(pid, set()).add(comp)
            self.datum_lines.setdefault(pid, lineno)
        return mode

    def sigma0(self, tokens: list[str], lineno: int) -> None:
        if len(tokens) not in (1, 2):
            raise self.error(f"expected 'value [unit]', got {len(tokens)} fields", lineno)
        v = self.sigma(tokens[0], lineno, "sigma0")
        if len(tokens) == 2:
            u = tokens[1]
            if u in LENGTH_UNITS:
                v *= LENGTH_UNITS[u]
            elif u in ANGLE_UNITS:
                v *= ANGLE_UNITS[u]
            else:
                raise self.error(f"unknown unit {u!r} of sigma0", lineno, "unit")
            self.net.sigma0_unit = u
        self.net.sigma0 = v

    def observation(self, section: str, state: dict, tokens: list[str], lineno: int) -> None:
        kind = state["kind"]
        npts = 3 if kind == "angle" else 2
        fields = {"angle": ["station", "backsight", "foresight", "value", "sigma"],
                  "distance": ["from", "to", "value", "sigma_c", "sigma_s"],
                  "height difference": ["from", "to", "value", "length", "sigma_km"]}.get(
            kind, ["from", "to", "value", "sigma", "from_dh", "to_dh"])
        allowed = {"angle": (4, 5), "distance": (3, 4, 5), "height difference": (4, 5),
                   "direction": (3, 4), "azimuth": (3, 4)}.get(kind, (3, 4, 6))
        if len(tokens) not in allowed:
            raise self.error(f"[{section}]: expected {' '.join(fields[:max(allowed)])} "
                             f"({' or '.join(map(str, allowed))} fields), got {len(tokens)}", lineno)
        pts = tuple(tokens[:npts])
        if len(set(pts)) != npts:
            raise self.error(f"the same point twice in {' '.join(pts)}", lineno, fields[1])
        for p, f in zip(pts, fields):
            if p not in self.coords:
                raise self.error(f"point {p!r} is not in [Coordinates]", lineno, f)
        vtok = tokens[npts]
        angular = "unit" in state
        value = (self.angle(vtok, state["unit"], lineno, "value") if angular
                 else self.number(vtok, lineno, "value") * state["factor"])
        rest = tokens[npts + 1:]
        from_dh = to_dh = 0.0
        if kind == "height difference":
            length = self.number(rest[0], lineno, "length") * state["factor"]
            if not length > 0:
                raise self.error(f"levelling line length must be positive, got {rest[0]}", lineno, "length")
            rest = rest[1:]
        sig_fields = fields[npts + 1:] if kind != "height difference" else ["sigma_km"]
        if rest:
            state["sigma"] = self.sigma(rest[0], lineno, sig_fields[0]) * state["sfactor"]
            state["sigma_s"] = 0.0
            if kind == "distance" and len(rest) == 2:
                s = self.number(rest[1], lineno, "sigma_s")
                if s < 0:
                    raise self.error(f"sigma_s must not be negative, got {rest[1]}", lineno, "sigma_s")
                state["sigma_s"] = s * state["sfactor"]
            elif len(rest) == 3:
                dh_factor = state.get("factor", 1.0)  # metres in angle sections
                from_dh = self.number(rest[1], lineno, "from_dh") * dh_factor
                to_dh = self.number(rest[2], lineno, "to_dh") * dh_factor
        if state["sigma"] is None:
            raise self.error(f"no standard deviation on the first line of [{section}] (line "
                             f"{state['header_line']}); later lines may omit it", lineno, sig_fields[0])
        sigma = state["sigma"]
        if kind == "distance" and state["sigma_s"] > 0:
            ss = state["sigma_s"]
            var = sigma ** 2 + (value * ss ** 2 if state["model"] == "linear-variance" else (value / 1000.0 * ss) ** 2)
            sigma = math.sqrt(var)
        elif kind == "height difference":
            sigma = float(levelling_sigma(sigma, length))
        if kind in ("distance", "slope distance") and not value > 0:
            raise self.error(f"a distance must be positive, got {vtok}", lineno, "value")
        self.net.observations.append(KrummObservation(kind, pts, value, sigma, lineno, from_dh, to_dh))

    def finish(self) -> KrummNetwork:
        net = self.net
        if not self.coords:
            raise InputError("no [Coordinates] section (or it is empty)", file=self.path)
        if not net.observations:
            raise InputError("no observations", file=self.path)
        net.dimension = max(self.dims)
        net.ids = list(self.coords)
        net.coordinates = np.array([self.coords[p][0] for p in net.ids], dtype=float)
        comps = net.components
        col = {"x": 0, "y": 1, "z": 2, "H": 2}
        needed = observed_components(net)
        for i, p in enumerate(net.ids):
            xyz, line = self.coords[p]
            for k, c in enumerate(comps):
                if needed[i, k] and math.isnan(xyz[col[c]]):
                    raise self.error(f"point {p!r} needs component {c} in this {net.dimension}-D network", line, c)
        lines = self.datum_lines
        allowed = {"x", "y", "z"} if net.dimension == 3 else {"z"} if net.dimension == 1 else (
            {"x", "y", "z"} if "H" in comps else {"x", "y"})
        for d in (net.fixed, net.free):
            for p, cs in d.items():
                bad = cs - allowed
                if bad:
                    raise self.error(f"component {sorted(bad)[0]} of point {p!r} does not exist in this "
                                     f"{net.dimension}-D network", lines.get(p, net.datum_line or 0), "Datum")
        return net


def read_krumm(path: str | Path, *, distance_sigma_model: DistanceSigmaModel = "auto") -> KrummNetwork:
    """Read a Krumm-format network file (see the module text).

    Parameters
    ----------
    path : str or Path
    distance_sigma_model : {"auto", "linear-variance", "proportional"}
        ``σ² = σ_c² + s[m]·σ_s²`` ("linear-variance") or
        ``σ² = σ_c² + (s[km]·σ_s)²`` ("proportional"); "auto" reads the comment
        above each ``[Distances]`` header. Matters only where σ_s is given.

    Raises
    ------
    InputError
        Naming file, line and field.
    """
    path = str(path)
    data = read_input(path, "network file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"not UTF-8 text (byte {data[exc.start]:#04x})", file=path, line=line) from None
    if distance_sigma_model not in ("auto", "linear-variance", "proportional"):
        raise ValueError(f"unknown distance_sigma_model {distance_sigma_model!r}")
    return _Reader(path, distance_sigma_model).read(text.lstrip("\ufeff"))


# -- the least-squares problem ------------------------------------------------------

#: Names of the groups built for each observation kind.
GROUP_NAMES = {"distance": "distances", "slope distance": "slope distances", "direction": "directions",
               "angle": "angles", "azimuth": "azimuths", "vertical angle": "vertical angles",
               "zenith angle": "zenith angles", "height difference": "height differences"}


_HORIZONTAL = {"distance", "direction", "angle", "azimuth"}
_SPATIAL = {"slope distance", "vertical angle", "zenith angle"}


def observed_components(network: KrummNetwork) -> np.ndarray:
    """Which point components some observation depends on, shape
    (n_points, len(components)): x, y for horizontal observations, all three
    for slope distances and vertical or zenith angles, the height for
    levelling. The others are not unknowns of the problem."""
    comps = network.components
    pos = {p: i for i, p in enumerate(network.ids)}
    out = np.zeros((len(network.ids), len(comps)), dtype=bool)
    hk = comps.index("H") if "H" in comps else len(comps) - 1
    for o in network.observations:
        rows = [pos[p] for p in o.points]
        if o.kind in _HORIZONTAL:
            out[rows, 0] = out[rows, 1] = True
        elif o.kind in _SPATIAL:
            out[rows, :3] = True
        else:
            out[rows, hk] = True
    return out


def datum_defect(network: KrummNetwork) -> dict:
    """The similarity transformations a free network's observations leave
    undetermined, as keyword arguments of :meth:`Problem.set_inner_constraints`.

    Translations always; in 2-D the rotation unless an azimuth is observed and
    the scale unless a distance is; in 3-D the rotation about Z unless an
    azimuth is, those about X and Y unless something refers to the vertical
    (horizontal distances, angles, directions, vertical or zenith angles,
    height differences), the scale unless a length is observed (distances,
    height differences). The solver checks the result against the rank of the
    normal equations.
    """
    kinds = network.kinds()
    if network.dimension == 1:
        return {"translation": True, "rotation": False, "scale": False}
    if network.dimension == 2:
        return {"translation": (0, 1), "rotation": "azimuth" not in kinds,
                "scale": "distance" not in kinds}
    vertical = kinds & {"distance", "angle", "direction", "vertical angle", "zenith angle", "height difference"}
    rot = tuple(a for a, keep in ((0, not vertical), (1, not vertical), (2, "azimuth" not in kinds)) if keep)
    return {"translation": True, "rotation": rot or False,
            "scale": not (kinds & {"distance", "slope distance", "height difference"})}


def krumm_problem(network: KrummNetwork) -> Problem:
    """The least-squares problem of a network.

    Parameter sets: ``"points"`` (one block per point of ``[Coordinates]``,
    components :attr:`KrummNetwork.components`, ids as in the file; the
    ``fix`` components of ``[Datum]`` and the components no observation
    depends on (:func:`observed_components`) are held fixed) and, with directions, ``"orientations"`` (one block per
    station, component ``"o"`` [rad], initial values from
    ``[ApproximateOrientation]`` or from the approximate coordinates).
    With ``free`` in ``[Datum]`` the free points are the datum points of
    inner constraints (minimum trace; the defect from :func:`datum_defect`).
    One observation group per kind, named as in :data:`GROUP_NAMES`.
    """
    net = network
    comps = net.components
    col = {"H": 2, "x": 0, "y": 1, "z": 2}
    pos = {p: i for i, p in enumerate(net.ids)}
    values = net.coordinates[:, [col[c] for c in comps]].copy()
    letter = {"x": "x", "y": "y", "z": "z", "H": "z"}
    fixed = np.array([[letter[c] in net.fixed.get(p, set()) for c in comps] for p in net.ids], dtype=bool)
    fixed |= ~observed_components(net)
    values = np.where(np.isnan(values), 0.0, values)
    problem = Problem(sigma0=net.sigma0)
    problem.add_parameters("points", values, ids=net.ids, components=comps, fixed=fixed)
    hcomp = comps.index("H") if "H" in comps else len(comps) - 1

    by_kind: dict[str, list[KrummObservation]] = {}
    for o in net.observations:
        by_kind.setdefault(o.kind, []).append(o)
    stations: list[str] = []
    for kind, obs in by_kind.items():
        idx = [np.array([pos[o.points[k]] for o in obs], dtype=np.intp) for k in range(len(obs[0].points))]
        val = np.array([o.value for o in obs])
        sig = np.array([o.sigma for o in obs])
        ids = [("-" if kind == "angle" else "→").join(o.points) + f" (line {o.line})" for o in obs]
        name = GROUP_NAMES[kind]
        fdh = np.array([o.from_dh for o in obs])
        tdh = np.array([o.to_dh for o in obs])
        if kind == "distance":
            g = horizontal_distance_group(idx[0], idx[1], val, sig, name=name, ids=ids)
        elif kind == "slope distance":
            g = slope_distance_group(idx[0], idx[1], val, sig, from_dh=fdh, to_dh=tdh, name=name, ids=ids)
        elif kind == "azimuth":
            g = azimuth_group(idx[0], idx[1], val, sig, name=name, ids=ids)
        elif kind == "angle":
            g = horizontal_angle_group(idx[0], idx[1], idx[2], val, sig, name=name, ids=ids)
        elif kind in ("vertical angle", "zenith angle"):
            g = vertical_angle_group(idx[0], idx[1], val, sig, zenith=kind == "zenith angle",
                                     from_dh=fdh, to_dh=tdh, name=name, ids=ids)
        elif kind == "height difference":
            g = height_difference_group(idx[0], idx[1], val, sig, component=hcomp, name=name, ids=ids)
        else:  # direction: one set per station
            stations = list(dict.fromkeys(o.points[0] for o in obs))
            spos = {s: k for k, s in enumerate(stations)}
            kset = np.array([spos[o.points[0]] for o in obs], dtype=np.intp)
            o0 = approximate_orientations(values, idx[0], idx[1], kset, val, len(stations))
            for s, k in spos.items():
                if s in net.orientations:
                    o0[k, 0] = net.orientations[s]
            problem.add_parameters("orientations", o0, ids=stations, components=("o",))
            g = direction_group(idx[0], idx[1], kset, val, sig, name=name, ids=ids)
        problem.add_observations(g)

    if net.free:
        need = {letter[c] for c in comps if not (c == "H" and net.dimension == 2)}
        points = []
        for p in net.ids:
            cs = net.free.get(p)
            if cs is None:
                continue
            if cs != need:
                raise InputError(f"free datum: point {p!r} lists {sorted(cs)}; a datum point needs all of "
                                 f"{sorted(need)}", file=net.path, line=net.datum_line, field="Datum")
            points.append(p)
        dcomp = [comps.index(c) for c in comps if letter[c] in need]
        problem.set_inner_constraints("points", components=dcomp, points=points, **datum_defect(net))
    return problem
