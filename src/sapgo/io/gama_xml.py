"""GNU Gama's XML input (``gama-local``): read into a :class:`KrummNetwork`, and written from one.

A network in this format is read into the same data model as a Krumm file
(:mod:`sapgo.io.krumm`), so ``sapgo network`` adjusts either, and any network
sapgo can read is written as XML that ``gama-local`` accepts — the document
is valid against GNU Gama's ``gama-local.xsd`` by construction. Reading is
strict: every error, XML syntax included, is one :class:`~sapgo.errors.InputError`
naming the file, the line and the element (with the attribute where one is
at fault).

Conventions
-----------
sapgo works with **x east, y north, z (H) up** in metres and **clockwise**
angles in radians: an azimuth (grid bearing) is clockwise from north, an angle
clockwise from the backsight to the foresight, a direction is the azimuth of
the target minus the orientation of its set (the azimuth of the circle's
zero). A gama-local file states its own conventions on ``<network>``:

``axes-xy`` (default ``ne``)
    the directions of its x and y axes: ``ne`` = x north, y east; ``sw``,
    ``es``, ``wn`` (the other left-handed ones), ``en``, ``nw``, ``se``,
    ``ws`` (right-handed). On reading, coordinates, observed coordinates and
    vector components are turned into east and north (each is ± x or ± y, so
    the conversion is exact, as is the matching reordering and sign change of
    their covariances). Heights are always up.
``angles`` (default ``left-handed``)
    ``left-handed`` = clockwise observations, ``right-handed`` =
    counter-clockwise. Counter-clockwise directions, angles and azimuths are
    negated on reading (exactly; sapgo's observation models wrap angles), and
    the rows and columns of their covariances with them. As in Gama, an
    azimuth is measured from north in the sense of the angles whatever the
    axes; zenith angles need no conversion.

An ``orientation`` attribute of ``<obs>`` (a starting value in gon of the set's
orientation, measured from the x axis in the sense of the angles) becomes
:attr:`KrummNetwork.orientations` as ``h·(o − x_N)``, with ``h`` = −1 for
counter-clockwise angles and ``x_N`` the angle from the x axis to north in
the sense of the angles (Gama's ``xNorthAngle``: 0, 100, 200 or 300 gon).
Only a starting value: it changes no result.

Every file written uses ``axes-xy="en" angles="left-handed"`` — sapgo's own
conventions, as ``krumm2gama-local`` writes — so writing converts nothing.

Mapping
-------
============================================  =============================================
gama-local                                    sapgo (:class:`KrummNetwork`)
============================================  =============================================
``<description>``                             ``project`` = first paragraph, ``source`` =
                                              the rest (lines stripped); written back as
                                              project, a blank line, source
``<parameters sigma-apr>``                    ``sigma0`` (a pure number, ``sigma0_unit`` None)
other ``<parameters>`` attributes, ``epoch``  checked against the schema, then ignored: they
                                              steer Gama's tests and output, not the model
``<point id x y z>``                          ``ids`` (first appearance), ``coordinates``
                                              [m], NaN where not given
``fix`` (``xy`` / ``z`` / ``xyz``, any case)  ``fixed[id]``
``adj`` lower case                            adjusted (an unknown)
``adj`` upper case (constrained)              ``free[id]``: a datum point of inner
                                              constraints — only where no point fixes
                                              that class (x, y or z) of the network;
                                              otherwise an ordinary unknown, as in Gama
``<distance>``                                ``"distance"`` (horizontal) [m]
``<s-distance>``                              ``"slope distance"`` [m]
``<direction>`` in ``<obs from=S>``           ``"direction"``, one orientation unknown per
                                              ``<obs>`` set (``direction_set`` 0, 1, … in
                                              the order of the file, per station)
``<angle from bs fs>``                        ``"angle"``, ``points = (from, bs, fs)``
``<azimuth>``                                 ``"azimuth"``
``<z-angle>``                                 ``"zenith angle"``; a ``"vertical angle"`` e is
                                              written as the zenith angle π/2 − e (Gama has
                                              no vertical angle) and so reads back as one
``<dh>`` in ``<height-differences>``          ``"height difference"`` (to − from) [m]; a
                                              ``"trigonometric height difference"`` is
                                              written as one, its heights applied
``<vec from to dx dy dz>`` in ``<vectors>``   ``"vector dx"``, ``"vector dy"``, ``"vector dz"``
                                              (to − from, east, north, up) and a cluster
``<point>`` in ``<coordinates>``              ``"coordinate x"``, ``"coordinate y"`` (always
                                              both), ``"coordinate z"``, ``points = (id,)``,
                                              and a cluster; the point's approximate
                                              coordinates where no ``<point>`` outside
                                              ``<coordinates>`` gives them
``<cov-mat dim band>``                        a :class:`KrummCluster` of the element's
                                              observations (covariance in SI², σ = √diag);
                                              without one, the observations' ``stdev``
``from_dh``, ``to_dh``, ``bs_dh``             ``from_dh``, ``to_dh`` (``bs_dh`` of an angle);
                                              ``<obs from_dh>`` is the default
gon / d-m-s, cc / arc-seconds, m / mm         ``unit``, ``sigma_unit`` of each observation
                                              (``"gon"``/``"dms"``, ``"cc"``/``"s"``,
                                              ``"m"``/``"mm"``): the units a report prints
============================================  =============================================

Units: lengths in metres; angles in gon (``63.9347``) or degrees-minutes-
seconds (``57-32-28.428``, optional sign); standard deviations in mm (lengths)
and cc = 10⁻⁴ gon, or arc-seconds where the value is in degrees; covariances
in the squares and products of these units, row by row for each observation.
Default standard deviations come from ``<points-observations>``:
``direction-stdev``, ``angle-stdev``, ``zenith-angle-stdev``,
``azimuth-stdev`` and ``distance-stdev="a [b [c]]"`` (``a + b·D_km^c`` mm, for
horizontal and slope distances). A ``<dh>`` without ``stdev`` takes
``sigma-apr·√dist`` mm with ``dist`` in km. An ``extern`` attribute (accepted
by ``gama-local``, not in the schema) is ignored, as is ``fs_dh`` (Gama does not
use it). Instrument and target heights of horizontal observations and of
vectors are kept but, as in Gama's linearisation, enter no model.

Exact round trip
----------------
Values are written so that reading the file gives back every float bit for
bit. Lengths: metres as Python's shortest round-trip decimal, millimetres
(and mm²) by moving its decimal point — exact both ways, read correctly
rounded. Angles (gon), their σ (cc, or arc-seconds) and covariances with an
angular factor: the shortest decimal that reads back to the same float. Such
a number of up to 15 significant digits is read as ``gama-local`` and
:func:`~sapgo.io.krumm.read_krumm` read it, ``float(text) × factor`` in
double precision — so a Krumm file and its XML give identical values — and
one of 16 or more digits (written only where no shorter one reads back
exactly) correctly rounded from its exact decimal value (60-digit decimal
arithmetic). Hence read → write → read and Krumm → write → read give equal
networks field by field, except for what the format cannot carry:

* the ``[Sigma0]`` unit: σ0 is written in Gama's units of the standard
  deviations, mm or cc (``0.01 m`` → ``10``, ``2.5 mgon`` → ``25``), so that
  Gama's weights σ0²/σ² are sapgo's; it reads back as that bare number, and
  the adjusted coordinates, σ and the ratio m0/σ0 are unchanged (to rounding);
* vertical angles, written as zenith angles; trigonometric height
  differences, written as ``<dh>``;
* approximate orientations, not written (``krumm2gama-local`` leaves them to
  Gama too);
* the observations' ``unit``/``sigma_unit`` (those of the file read) and
  line numbers;
* the order of observations where the directions of a set are not
  consecutive (they are written in one ``<obs>``), of a cluster's members
  other than Gama's (vector dx, dy, dz; coordinates x, y, z), and of
  uncorrelated observed coordinates or vectors, which Gama needs in a
  ``<coordinates>``/``<vectors>`` with a (diagonal) ``<cov-mat>`` and so read
  back as a cluster;
* a description of a source without a project: it reads back as the project.

Refused
-------
On reading: anything outside the schema (an unknown element or attribute,
misplaced text, a second ``<network>``), a malformed number or a NaN or
infinite one, a point referred to but never defined, an observed component
that has no approximate coordinate or is neither fixed nor adjusted (sapgo
guesses no point types; approximate coordinates the file does not give are
computed only by the closed-form constructions of ``_Reader.approximate``:
along height differences and vectors, polar points from a bearing and a
distance, intersections of two bearings (also bearings back from the targets
of a station whose set a known bearing orients), heights from zenith angles,
resections from a direction set or chained angles to three or more known
points (a triple near the danger circle is skipped), and distance
intersections from two horizontal distances where a third distance, a
bearing or an angle at the point decides between the two intersections
(otherwise left unplaced, never guessed); no traverse and no iterative
search), a missing
standard deviation, a ``<cov-mat>`` of the wrong size or not positive
definite, ``<dh>`` inside ``<obs>`` (removed in
gama-local.xsd 0.91), and any ``<!DOCTYPE>`` internal subset or entity
(no entity is ever expanded or fetched: billion-laughs and external-entity
documents stop at their declaration). On writing: networks with
:attr:`~KrummNetwork.conditions` or :attr:`~KrummNetwork.extra_unknowns`
(Gama XML has no element for them), observation kinds Gama has no element
for, a fixed or datum x without y, correlations between observations that
Gama groups in different elements, and point ids that are not XML tokens.
"""

from __future__ import annotations

import dataclasses
import math
import re
import xml.parsers.expat as expat
from dataclasses import dataclass, field
from decimal import MAX_EMAX, MIN_EMIN, ROUND_HALF_EVEN, Context, Decimal
from pathlib import Path
from typing import IO

import numpy as np

from ..errors import InputError
from .files import read_input
from .krumm import ANGLE_UNITS, KrummCluster, KrummNetwork, KrummObservation, read_krumm

__all__ = ["NAMESPACE", "read_gama_xml", "parse_gama_xml", "read_network", "is_gama_xml",
           "gama_xml_text", "write_gama_xml", "convert_krumm_to_gama_xml"]

#: The XML namespace of gama-local input.
NAMESPACE = "http://www.gnu.org/software/gama/gama-local"

# -- numbers and units ----------------------------------------------------------------

# Unbounded exponents: '1e99999999' is out of range for a double, not an error of the arithmetic.
_CTX = Context(prec=60, rounding=ROUND_HALF_EVEN, Emax=MAX_EMAX, Emin=MIN_EMIN)
_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459230781640628620899863")


@dataclass(frozen=True)
class _Unit:
    """A file unit: SI value per unit as a double (what gama-local and the
    Krumm reader multiply by) and as a 60-digit decimal; ``exact`` for powers
    of ten, which are always converted correctly rounded."""

    name: str
    flt: float
    dec: Decimal
    exact: bool


_M = _Unit("m", 1.0, Decimal(1), True)
_MM = _Unit("mm", 1e-3, Decimal("0.001"), True)
_GON = _Unit("gon", ANGLE_UNITS["gon"], _CTX.divide(_PI, 200), False)
_CC = _Unit("cc", ANGLE_UNITS["cc"], _CTX.divide(_PI, 2_000_000), False)
_ARCSEC = _Unit("arcsec", ANGLE_UNITS["s"], _CTX.divide(_PI, 648_000), False)

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_DMS = re.compile(r"([+-]?)(\d+)-(\d+)-(\d+(?:\.\d*)?)")
_INTEGER = re.compile(r"[+-]?\d+")


def _show(text: str, limit: int = 40) -> str:
    """An attribute value quoted for a message, cut short if long."""
    return repr(text if len(text) <= limit else text[:limit - 3] + "...")


def _significant_digits(text: str) -> int:
    mantissa = re.split("[eE]", text)[0].lstrip("+-").replace(".", "")
    return len(mantissa.lstrip("0"))


def _decode(text: str, units: tuple[_Unit, ...]) -> float:
    """A validated decimal string in the product of ``units``, in SI."""
    if all(u.exact for u in units) or _significant_digits(text) > 15:
        d = Decimal(text)
        for u in units:
            d = _CTX.multiply(d, u.dec)
        return float(d)
    v = float(text)
    for u in units:
        v *= u.flt
    return v


def _format_decimal(d: Decimal) -> str:
    """A decimal as xs:double text without '+' (it must also be an NMTOKEN)."""
    d = d.normalize(_CTX)
    if d.is_zero():
        return "-0" if d.is_signed() else "0"
    exp = d.adjusted()
    if -7 <= exp < 21:
        return format(d, "f")
    sign, digits, _ = d.as_tuple()
    mant = "".join(map(str, digits))
    mant = mant[0] + ("." + mant[1:] if len(mant) > 1 else "")
    return ("-" if sign else "") + f"{mant}e{exp}"


def _encode(value: float, units: tuple[_Unit, ...]) -> str:
    """The shortest decimal that :func:`_decode` reads back as ``value``."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{value!r} is not finite")
    if value == 0.0:
        return "-0" if math.copysign(1.0, value) < 0 else "0"
    if all(u.exact for u in units):
        d = Decimal(repr(value))   # shortest round-trip decimal; powers of ten shift it exactly
        for u in units:
            d = _CTX.divide(d, u.dec)
        text = _format_decimal(d)
        if _decode(text, units) == value:
            return text
    q = Decimal(value)
    for u in units:
        q = _CTX.divide(q, u.dec)
    for digits in range(1, 41):
        text = _format_decimal(Context(prec=digits, rounding=ROUND_HALF_EVEN, Emax=MAX_EMAX, Emin=MIN_EMIN).plus(q))
        if _decode(text, units) == value:
            return text
    raise AssertionError(f"no decimal reads back as {value!r}")  # pragma: no cover - 40 digits always do


def _fmt_m(value: float) -> str:
    return _encode(value, (_M,))


# -- the schema -------------------------------------------------------------------

_OBS_KINDS = {"direction": "direction", "distance": "distance", "angle": "angle",
              "s-distance": "slope distance", "z-angle": "zenith angle", "azimuth": "azimuth"}
_ANGULAR = {"direction", "angle", "azimuth", "zenith angle", "vertical angle"}
#: Kinds whose values are turned with the sense of the angles.
_HANDED = {"direction", "angle", "azimuth"}

_ATTRS: dict[str, frozenset[str]] = {k: frozenset(v) for k, v in {
    "gama-local": {"version"},
    "network": {"axes-xy", "angles", "epoch"},
    "description": set(),
    "parameters": {"sigma-apr", "conf-pr", "tol-abs", "sigma-act", "update-constrained-coordinates",
                   "algorithm", "language", "encoding", "angles", "latitude", "ellipsoid", "cov-band"},
    "points-observations": {"distance-stdev", "direction-stdev", "angle-stdev", "zenith-angle-stdev",
                            "azimuth-stdev"},
    "point": {"id", "x", "y", "z", "fix", "adj"},
    "obs": {"from", "orientation", "from_dh"},
    "cov-mat": {"dim", "band"},
    "direction": {"to", "val", "stdev", "from_dh", "to_dh", "extern"},
    "distance": {"from", "to", "val", "stdev", "from_dh", "to_dh", "extern"},
    "angle": {"from", "bs", "fs", "val", "stdev", "from_dh", "bs_dh", "fs_dh", "extern"},
    "s-distance": {"from", "to", "val", "stdev", "from_dh", "to_dh", "extern"},
    "z-angle": {"from", "to", "val", "stdev", "from_dh", "to_dh", "extern"},
    "azimuth": {"from", "to", "val", "stdev", "from_dh", "to_dh", "extern"},
    "height-differences": set(),
    "dh": {"from", "to", "val", "stdev", "dist", "extern"},
    "coordinates": set(),
    "vectors": set(),
    "vec": {"from", "to", "dx", "dy", "dz", "from_dh", "to_dh", "extern"},
}.items()}

_CHILDREN: dict[str | None, frozenset[str]] = {k: frozenset(v) for k, v in {
    None: {"gama-local"},
    "gama-local": {"network"},
    "network": {"description", "parameters", "points-observations"},
    "points-observations": {"point", "obs", "coordinates", "height-differences", "vectors"},
    "obs": {*_OBS_KINDS, "cov-mat"},
    "height-differences": {"dh", "cov-mat"},
    "coordinates": {"point", "cov-mat"},
    "vectors": {"vec", "cov-mat"},
}.items()}

_PARAMETER_ENUMS = {
    "sigma-act": {"aposteriori", "apriori"}, "update-constrained-coordinates": {"yes", "no"},
    "algorithm": {"gso", "svd", "cholesky", "envelope"},
    "language": {"en", "ca", "cz", "du", "es", "fi", "fr", "hu", "ru", "ua", "zh"},
    "encoding": {"utf-8", "iso-8859-2", "iso-8859-2-flat", "cp-1250", "cp-1251"}, "angles": {"400", "360"},
}
_POINT_TYPES = ("xy", "XY", "z", "Z", "xyz", "XYZ", "XYz", "xyZ")
_AXES = ("ne", "sw", "es", "wn", "en", "nw", "se", "ws")
#: Unit vectors (east, north) of the axis letters, and their clockwise azimuth [gon].
_DIRECTION = {"n": ((0, 1), 0), "e": ((1, 0), 100), "s": ((0, -1), 200), "w": ((-1, 0), 300)}

#: Dimension each kind implies (as the Krumm reader's sections do).
_KIND_DIMENSION = {"distance": 2, "direction": 2, "angle": 2, "azimuth": 2, "slope distance": 3,
                   "zenith angle": 3, "vertical angle": 3, "height difference": 1,
                   "trigonometric height difference": 1,
                   "vector dx": 3, "vector dy": 3, "vector dz": 3,
                   "coordinate x": 2, "coordinate y": 2, "coordinate z": 1}
#: Point components (classes "xy", "z") each kind observes.
_KIND_OBSERVES = {"distance": ("xy",), "direction": ("xy",), "angle": ("xy",), "azimuth": ("xy",),
                  "slope distance": ("xy", "z"), "zenith angle": ("xy", "z"), "vertical angle": ("xy", "z"),
                  "height difference": ("z",), "trigonometric height difference": ("z",),
                  "vector dx": ("xy", "z"), "vector dy": ("xy", "z"),
                  "vector dz": ("xy", "z"), "coordinate x": ("xy",), "coordinate y": ("xy",),
                  "coordinate z": ("z",)}


def _axes_map(code: str) -> tuple[tuple[int, int], tuple[int, int]]:
    """For east and north: (index 0 = x / 1 = y of the file, sign)."""
    ux, uy = _DIRECTION[code[0]][0], _DIRECTION[code[1]][0]
    out = []
    for k in (0, 1):   # east, north
        out.append((0, ux[k]) if ux[k] else (1, uy[k]))
    return out[0], out[1]


def _x_north_gon(code: str, left_handed: bool) -> int:
    """Angle from the x axis to north in the sense of the angles [gon]."""
    az = _DIRECTION[code[0]][1]
    return (400 - az) % 400 if left_handed else az


# -- reading ----------------------------------------------------------------------

@dataclass
class _Point:
    line: int
    xy: tuple[float, float] | None = None       # (east, north) from a <point> outside <coordinates>
    z: float | None = None
    line_xy: int = 0
    line_z: int = 0
    cxy: tuple[float, float] | None = None      # from a <point> in <coordinates>
    cz: float | None = None
    fixed: set[str] = field(default_factory=set)        # "xy", "z"
    adjusted: set[str] = field(default_factory=set)
    constrained: set[str] = field(default_factory=set)
    type_line: int = 0


@dataclass
class _Raw:
    kind: str
    points: tuple[str, ...]
    refs: tuple[str, ...]        # the field naming each point, e.g. "<distance to>"
    value: float
    sigma: float | None
    line: int
    tag: str
    from_dh: float = 0.0
    to_dh: float = 0.0
    unit: str = "m"              # of the value and σ in the file, by the names of sapgo.io.krumm
    sigma_unit: str = "mm"
    direction_set: int = 0       # of a direction: the <obs> set at its station (0, 1, …)


#: Fields of KrummObservation beyond the basic ones (the units a report prints in).
_OBSERVATION_FIELDS = {f.name for f in dataclasses.fields(KrummObservation)}


@dataclass
class _Group:
    tag: str
    line: int
    station: str | None = None
    from_dh: float = 0.0
    raws: list[_Raw] = field(default_factory=list)
    units: list[_Unit] = field(default_factory=list)     # per file row of the covariance
    rows: list[tuple[int, float]] = field(default_factory=list)   # per observation: (file row, sign)
    cov: tuple[int, int, int] | None = None              # (dim, band, line)
    cov_text: list[str] = field(default_factory=list)
    has_directions: bool = False


class _Reader:
    def __init__(self, path: str) -> None:
        self.path = path
        self.parser: expat.XMLParserType | None = None
        self.stack: list[str] = []
        self.closed_cov: list[bool] = []
        self.axes = "ne"
        self.left_handed = True
        self.network_seen = False
        self.sigma_apr = 10.0           # gama-local's default
        self.description: list[str] = []
        self.text: list[str] | None = None
        self.defaults: dict[str, object] = {}
        self.points: dict[str, _Point] = {}
        self.raws: list[_Raw] = []
        self.clusters: list[KrummCluster] = []
        self.group: _Group | None = None
        self.direction_sets: dict[str, int] = {}      # station → sets read so far
        self.orientations: dict[str, float] = {}

    # errors -------------------------------------------------------------------
    @property
    def line(self) -> int:
        return self.parser.CurrentLineNumber if self.parser is not None else 0

    def fail(self, message: str, tag: str | None = None, attr: str | None = None,
             line: int | None = None) -> InputError:
        """The error to raise: at the element's line (or ``line``), naming
        ``<tag attr>`` as the field."""
        where = None if tag is None else (f"<{tag} {attr}>" if attr else f"<{tag}>")
        return InputError(message, file=self.path, line=self.line if line is None else line, field=where)

    # attribute values --------------------------------------------------------------
    def number(self, tag: str, attr: str, text: str, units: tuple[_Unit, ...] = (_M,)) -> float:
        t = text.strip()
        if not _NUMBER.fullmatch(t):
            raise self.fail(f"{_show(text)} is not a number", tag, attr)
        v = _decode(t, units)
        if not math.isfinite(v):
            raise self.fail(f"{_show(text)} is out of range", tag, attr)
        return v

    def positive(self, tag: str, attr: str, text: str, units: tuple[_Unit, ...] = (_M,)) -> float:
        v = self.number(tag, attr, text, units)
        if not v > 0:
            raise self.fail(f"must be positive, got {text.strip()}", tag, attr)
        return v

    def angle(self, tag: str, attr: str, text: str) -> tuple[float, bool]:
        """An angle [rad] from gon or d-m-s, and whether it was in degrees."""
        t = text.strip()
        m = _DMS.fullmatch(t)
        if m:
            sign, d, mi, s = m.groups()
            # Exactly 60 seconds is what writers that round 59.999″ produce (GNU Gama's
            # own test inputs hold 187-33-60.00, and Gama reads it as 187°34′): accepted.
            if float(mi) >= 60 or float(s) > 60:
                raise self.fail(f"{_show(text)}: minutes must be below 60 and seconds at most 60", tag, attr)
            # As the Krumm reader converts degrees, so that both give the same value.
            v = (float(d) + float(mi) / 60.0 + float(s) / 3600.0) * math.pi / 180.0
            return (-v if sign == "-" else v), True
        if not _NUMBER.fullmatch(t):
            raise self.fail(f"{_show(text)} is not an angle (gon, e.g. 63.9347, or degrees as 57-32-28.428)",
                            tag, attr)
        v = _decode(t, (_GON,))
        if not math.isfinite(v):
            raise self.fail(f"{_show(text)} is out of range", tag, attr)
        return v, False

    def point_id(self, tag: str, attr: str, text: str | None) -> str:
        if text is None:
            raise self.fail(f"attribute {attr} is required", tag, attr)
        # xs:token: whitespace collapsed, as a validating parser delivers it.
        pid = " ".join(text.split())
        if not pid:
            raise self.fail("empty point id", tag, attr)
        return pid

    # expat handlers -----------------------------------------------------------------
    def start(self, name: str, attrs: dict[str, str]) -> None:
        parent = self.stack[-1] if self.stack else None
        allowed = _CHILDREN.get(parent, frozenset())
        if parent is None and name != "gama-local":
            hint = (": this is gama-local's adjustment output, not its input"
                    if name == "gama-local-adjustment" else ": a gama-local input file has the root <gama-local>")
            raise self.fail(f"the root element is <{name}>{hint}", name)
        if name not in allowed:
            if parent in _CHILDREN or parent is None:
                if name == "dh" and parent == "obs":
                    raise self.fail("<dh> is not allowed in <obs> since gama-local.xsd 0.91; "
                                    "put height differences in <height-differences>", name)
                expected = ", ".join(f"<{c}>" for c in sorted(allowed))
                raise self.fail(f"unknown element <{name}> in <{parent}> (expected {expected})", name)
            raise self.fail(f"<{parent}> takes no child elements, found <{name}>", name)
        if name == "network" and self.network_seen:
            raise self.fail("a second <network>: a gama-local file holds one", name)
        if self.closed_cov and self.closed_cov[-1]:
            raise self.fail(f"<{name}> after <cov-mat>: the covariance matrix comes last in <{parent}>", name)
        self.check_attributes(name, attrs, root=parent is None)
        self.stack.append(name)
        self.closed_cov.append(False)
        handler = getattr(self, "start_" + name.replace("-", "_"))
        handler(attrs)

    def end(self, name: str) -> None:
        self.stack.pop()
        self.closed_cov.pop()
        handler = getattr(self, "end_" + name.replace("-", "_"), None)
        if handler is not None:
            handler()

    def chars(self, data: str) -> None:
        if self.text is not None:
            self.text.append(data)
        elif data.strip():
            where = self.stack[-1] if self.stack else None
            shown = data.strip()
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            line = self.line + data[:len(data) - len(data.lstrip())].count("\n")
            raise self.fail(f"text {shown!r} is not allowed in <{where}>", where, line=line)

    def check_attributes(self, name: str, attrs: dict[str, str], root: bool) -> None:
        known = _ATTRS[name]
        for a, v in attrs.items():
            if a == "xmlns":
                if v != NAMESPACE:
                    raise self.fail(f"namespace {_show(v)} is not gama-local's ({NAMESPACE})", name, a)
            elif root and (a.startswith("xmlns:") or a.startswith("xsi:")):
                continue
            elif a not in known:
                listed = ", ".join(sorted(known)) or "none"
                raise self.fail(f"unknown attribute {a} (<{name}> takes: {listed})", name, a)

    # structure ------------------------------------------------------------------------
    def start_gama_local(self, a: dict[str, str]) -> None:
        if "version" in a and a["version"] != "2.0":
            raise self.fail(f"version {_show(a['version'])} is not supported (gama-local reads 2.0)", "gama-local",
                            "version")

    def end_gama_local(self) -> None:
        if not self.network_seen:
            raise self.fail("no <network> in <gama-local>", "gama-local")

    def start_network(self, a: dict[str, str]) -> None:
        self.network_seen = True
        self.axes = a.get("axes-xy", "ne").strip()
        if self.axes not in _AXES:
            raise self.fail(f"axes-xy={_show(a['axes-xy'])}: expected one of {', '.join(_AXES)}", "network", "axes-xy")
        angles = a.get("angles", "left-handed").strip()
        if angles not in ("left-handed", "right-handed"):
            raise self.fail(f"angles={_show(angles)}: expected left-handed (clockwise) or right-handed "
                            "(counter-clockwise)", "network", "angles")
        self.left_handed = angles == "left-handed"
        if "epoch" in a:
            self.number("network", "epoch", a["epoch"])

    def start_description(self, a: dict[str, str]) -> None:
        self.text = []

    def end_description(self) -> None:
        self.description.append("".join(self.text or []))
        self.text = None

    def start_parameters(self, a: dict[str, str]) -> None:
        tag = "parameters"
        for k, v in a.items():
            if k in _PARAMETER_ENUMS:
                if v.strip() not in _PARAMETER_ENUMS[k]:
                    raise self.fail(f"{_show(v)}: expected one of {', '.join(sorted(_PARAMETER_ENUMS[k]))}", tag, k)
            elif k in ("sigma-apr", "tol-abs"):
                self.positive(tag, k, v)
            elif k == "conf-pr":
                p = self.number(tag, k, v)
                if not 0 < p < 1:
                    raise self.fail(f"confidence probability must lie between 0 and 1, got {v.strip()}", tag, k)
            elif k == "latitude":
                if not _DMS.fullmatch(v.strip()):
                    self.number(tag, k, v)
            elif k == "cov-band":
                if not _INTEGER.fullmatch(v.strip()) or len(v.strip()) > 12 or int(v) < -1:
                    raise self.fail(f"{_show(v)}: expected an integer of at least -1", tag, k)
        if "sigma-apr" in a:
            # Later <dh dist=...> take it; earlier ones had the value then in force, as in Gama.
            self.sigma_apr = self.positive(tag, "sigma-apr", a["sigma-apr"])

    def start_points_observations(self, a: dict[str, str]) -> None:
        tag = "points-observations"
        d: dict[str, object] = {}
        for k in ("direction-stdev", "angle-stdev", "zenith-angle-stdev", "azimuth-stdev"):
            if k in a:
                # In cc, or arc-seconds for values in degrees: the unit is applied per observation.
                self.positive(tag, k, a[k], (_CC,))
                d[k] = a[k].strip()
        if "distance-stdev" in a:
            parts = a["distance-stdev"].split()
            if not 1 <= len(parts) <= 3:
                raise self.fail(f"{_show(a['distance-stdev'])}: expected 'a [b [c]]' (a + b·D[km]^c mm)", tag,
                                "distance-stdev")
            self.positive(tag, "distance-stdev", parts[0], (_MM,))
            b = self.number(tag, "distance-stdev", parts[1]) if len(parts) > 1 else 0.0
            c = self.number(tag, "distance-stdev", parts[2]) if len(parts) > 2 else 1.0
            if b < 0:
                raise self.fail(f"{_show(a['distance-stdev'])}: b must not be negative", tag, "distance-stdev")
            d["distance-stdev"] = (parts[0], b, c)
        self.defaults = d

    def end_points_observations(self) -> None:
        self.defaults = {}

    # points -------------------------------------------------------------------------
    def start_point(self, a: dict[str, str]) -> None:
        tag = "point"
        line = self.line
        pid = self.point_id(tag, "id", a.get("id"))
        inside = self.stack[-2] == "coordinates"
        p = self.points.setdefault(pid, _Point(line))
        xy = z = None
        if ("x" in a) != ("y" in a):
            missing = "y" if "x" in a else "x"
            given = "x" if missing == "y" else "y"
            raise self.fail(f"point {_show(pid)} gives {given} without {missing}", tag, missing)
        if "x" in a:
            fx, fy = self.number(tag, "x", a["x"]), self.number(tag, "y", a["y"])
            (ie, se), (in_, sn) = _axes_map(self.axes)
            xy = (se * (fx, fy)[ie], sn * (fx, fy)[in_])
        if "z" in a:
            z = self.number(tag, "z", a["z"])
        for attr in ("fix", "adj"):
            if attr in a:
                v = a[attr].strip()
                if v not in _POINT_TYPES:
                    raise self.fail(f"{attr}={_show(a[attr])}: expected one of {', '.join(_POINT_TYPES)}", tag, attr)
                p.type_line = p.type_line or line
                for letters, cls in (("xy", "xy"), ("XY", "xy"), ("z", "z"), ("Z", "z")):
                    if letters in v:
                        if attr == "fix":
                            p.fixed.add(cls)
                        elif letters.isupper():
                            p.constrained.add(cls)
                        else:
                            p.adjusted.add(cls)
        if inside:
            if xy is None and z is None:
                raise self.fail(f"point {_show(pid)} in <coordinates> observes no coordinate (give x and y, or z)",
                                tag, "id")
            g = self.group
            assert g is not None
            (ie, se), (in_, sn) = _axes_map(self.axes)
            base = len(g.units)
            if xy is not None:
                p.cxy = p.cxy or xy
                g.raws += [_Raw("coordinate x", (pid,), ("<point id>",), xy[0], None, line, tag),
                           _Raw("coordinate y", (pid,), ("<point id>",), xy[1], None, line, tag)]
                g.rows += [(base + ie, float(se)), (base + in_, float(sn))]
                g.units += [_MM, _MM]
            if z is not None:
                p.cz = p.cz if p.cz is not None else z
                g.raws.append(_Raw("coordinate z", (pid,), ("<point id>",), z, None, line, tag))
                g.rows.append((len(g.units), 1.0))
                g.units.append(_MM)
            return
        if xy is not None:
            if p.xy is not None and p.xy != xy:
                raise self.fail(f"point {_show(pid)} redefines x, y (first given on line {p.line_xy})", tag, "x")
            p.xy, p.line_xy = xy, p.line_xy or line
        if z is not None:
            if p.z is not None and p.z != z:
                raise self.fail(f"point {_show(pid)} redefines z (first given on line {p.line_z})", tag, "z")
            p.z, p.line_z = z, p.line_z or line

    # observations -----------------------------------------------------------------------
    def start_obs(self, a: dict[str, str]) -> None:
        g = _Group("obs", self.line)
        if "from" in a:
            g.station = self.point_id("obs", "from", a["from"])
        if "from_dh" in a:
            g.from_dh = self.number("obs", "from_dh", a["from_dh"])
        if "orientation" in a:
            o = self.number("obs", "orientation", a["orientation"])
            # KrummNetwork.orientations holds the first set's (krumm_problem starts
            # later sets from the coordinates).
            if g.station is not None and g.station not in self.direction_sets:
                # A starting value only; high precision is not needed.
                xn = _x_north_gon(self.axes, self.left_handed)
                h = 1.0 if self.left_handed else -1.0
                self.orientations[g.station] = h * (o - xn) * ANGLE_UNITS["gon"]
        self.group = g

    def start_height_differences(self, a: dict[str, str]) -> None:
        self.group = _Group("height-differences", self.line)

    def start_coordinates(self, a: dict[str, str]) -> None:
        self.group = _Group("coordinates", self.line)

    def start_vectors(self, a: dict[str, str]) -> None:
        self.group = _Group("vectors", self.line)

    def observation(self, tag: str, a: dict[str, str]) -> None:
        g = self.group
        assert g is not None
        line = self.line
        kind = _OBS_KINDS[tag]
        if tag == "direction":
            if g.station is None:
                raise self.fail("a <direction> needs the station in <obs from=...>", tag)
            frm, frm_ref = g.station, "<obs from>"
            g.has_directions = True
        else:
            frm_text = a.get("from")
            if frm_text is None and g.station is None:
                raise self.fail(f"<{tag}> needs from= (its <obs> gives none)", tag, "from")
            frm = self.point_id(tag, "from", frm_text) if frm_text is not None else g.station
            frm_ref = f"<{tag} from>" if frm_text is not None else "<obs from>"
        if tag == "angle":
            pts = (frm, self.point_id(tag, "bs", a.get("bs")), self.point_id(tag, "fs", a.get("fs")))
            refs = (frm_ref, "<angle bs>", "<angle fs>")
        else:
            pts = (frm, self.point_id(tag, "to", a.get("to")))
            refs = (frm_ref, f"<{tag} to>")
        if len(set(pts)) != len(pts):
            raise self.fail(f"the same point twice in {' '.join(pts)}", tag, "fs" if tag == "angle" else "to")
        if "val" not in a:
            raise self.fail("attribute val is required", tag, "val")
        degrees = False
        if kind in _ANGULAR:
            value, degrees = self.angle(tag, "val", a["val"])
            unit = _ARCSEC if degrees else _CC
        else:
            value = self.number(tag, "val", a["val"])
            if not value > 0:
                raise self.fail(f"a distance must be positive, got {a['val'].strip()}", tag, "val")
            unit = _MM
        sign = -1.0 if (kind in _HANDED and not self.left_handed) else 1.0
        value *= sign
        sigma = None
        if "stdev" in a:
            sigma = self.positive(tag, "stdev", a["stdev"], (unit,))
        else:
            key = {"direction": "direction-stdev", "angle": "angle-stdev", "zenith angle": "zenith-angle-stdev",
                   "azimuth": "azimuth-stdev"}.get(kind, "distance-stdev")
            dflt = self.defaults.get(key)
            if isinstance(dflt, str):
                sigma = _decode(dflt, (unit,))
            elif isinstance(dflt, tuple):
                a0, b, c = dflt
                try:
                    sigma = (_decode(a0, (_MM,)) if b == 0 else
                             (float(a0) + b * (abs(value) / 1000.0) ** c) * 1e-3)
                except OverflowError:
                    sigma = math.inf
                if not math.isfinite(sigma):
                    raise self.fail("distance-stdev a + b·D^c gives no finite standard deviation for this "
                                    "distance", tag, "val")
        from_dh = self.number(tag, "from_dh", a["from_dh"]) if "from_dh" in a else g.from_dh
        to_attr = "bs_dh" if tag == "angle" else "to_dh"
        to_dh = self.number(tag, to_attr, a[to_attr]) if to_attr in a else 0.0
        if "fs_dh" in a:
            self.number(tag, "fs_dh", a["fs_dh"])
        raw = _Raw(kind, pts, refs, value, sigma, line, tag, from_dh, to_dh,
                   ("dms" if degrees else "gon") if kind in _ANGULAR else "m",
                   {_ARCSEC: "s", _CC: "cc"}.get(unit, "mm"))
        g.rows.append((len(g.units), sign))
        g.units.append(unit)
        g.raws.append(raw)

    def start_dh(self, a: dict[str, str]) -> None:
        g = self.group
        assert g is not None
        tag, line = "dh", self.line
        pts = (self.point_id(tag, "from", a.get("from")), self.point_id(tag, "to", a.get("to")))
        if pts[0] == pts[1]:
            raise self.fail(f"the same point twice in {' '.join(pts)}", tag, "to")
        if "val" not in a:
            raise self.fail("attribute val is required", tag, "val")
        value = self.number(tag, "val", a["val"])
        sigma = None
        dist = self.number(tag, "dist", a["dist"]) if "dist" in a else None
        if "stdev" in a:
            sigma = self.positive(tag, "stdev", a["stdev"], (_MM,))      # dist is then ignored, as in Gama
        elif dist is not None:
            if not dist > 0:
                raise self.fail(f"levelling distance must be positive, got {a['dist'].strip()}", tag, "dist")
            sigma = self.sigma_apr * math.sqrt(dist) * 1e-3
        g.rows.append((len(g.units), 1.0))
        g.units.append(_MM)
        g.raws.append(_Raw("height difference", pts, ("<dh from>", "<dh to>"), value, sigma, line, tag))

    def start_vec(self, a: dict[str, str]) -> None:
        g = self.group
        assert g is not None
        tag, line = "vec", self.line
        pts = (self.point_id(tag, "from", a.get("from")), self.point_id(tag, "to", a.get("to")))
        if pts[0] == pts[1]:
            raise self.fail(f"the same point twice in {' '.join(pts)}", tag, "to")
        comps = []
        for c in ("dx", "dy", "dz"):
            if c not in a:
                raise self.fail(f"attribute {c} is required", tag, c)
            comps.append(self.number(tag, c, a[c]))
        from_dh = self.number(tag, "from_dh", a["from_dh"]) if "from_dh" in a else 0.0
        to_dh = self.number(tag, "to_dh", a["to_dh"]) if "to_dh" in a else 0.0
        (ie, se), (in_, sn) = _axes_map(self.axes)
        base = len(g.units)
        values = (se * comps[ie], sn * comps[in_], comps[2])
        for kind, v in zip(("vector dx", "vector dy", "vector dz"), values):
            g.raws.append(_Raw(kind, pts, ("<vec from>", "<vec to>"), v, None, line, tag, from_dh, to_dh))
        g.rows += [(base + ie, float(se)), (base + in_, float(sn)), (base + 2, 1.0)]
        g.units += [_MM, _MM, _MM]

    def start_cov_mat(self, a: dict[str, str]) -> None:
        tag = "cov-mat"
        vals = []
        for k in ("dim", "band"):
            if k not in a:
                raise self.fail(f"attribute {k} is required", tag, k)
            t = a[k].strip()
            if not re.fullmatch(r"\+?\d{1,9}", t):
                raise self.fail(f"{_show(a[k])} is not a non-negative integer (below 10⁹)", tag, k)
            vals.append(int(t))
        dim, band = vals
        g = self.group
        assert g is not None
        n = len(g.units)
        if dim != n:
            what = {"vectors": "vector components (3 per <vec>)", "coordinates": "observed coordinates"}.get(
                g.tag, "observations")
            raise self.fail(f"dim={dim}, but <{g.tag}> has {n} {what}", tag, "dim")
        if band >= max(dim, 1):
            raise self.fail(f"band={band} must be below dim={dim}", tag, "band")
        g.cov = (dim, band, self.line)
        self.text = []

    def end_cov_mat(self) -> None:
        g = self.group
        assert g is not None
        g.cov_text = self.text or []
        self.text = None
        self.closed_cov[-1] = True

    def end_group(self) -> None:
        g = self.group
        assert g is not None
        self.group = None
        if not g.raws:
            if g.tag != "obs":
                raise self.fail(f"<{g.tag}> observes nothing", g.tag, line=g.line)
            return
        if g.tag in ("coordinates", "vectors") and g.cov is None:
            raise self.fail(f"<{g.tag}> needs a <cov-mat>", g.tag, line=g.line)
        if g.has_directions:
            # Each <obs> with directions is a set with an orientation of its own (Gama's model).
            k_set = self.direction_sets.get(g.station, 0)
            self.direction_sets[g.station] = k_set + 1
            for r in g.raws:
                if r.kind == "direction":
                    r.direction_set = k_set
        start = len(self.raws)
        if g.cov is None:
            for r in g.raws:
                if r.sigma is None:
                    default = {"direction": "direction-stdev", "angle": "angle-stdev",
                               "zenith angle": "zenith-angle-stdev", "azimuth": "azimuth-stdev",
                               "height difference": None}.get(r.kind, "distance-stdev")
                    how = ("stdev= (or dist=, σ = sigma-apr·√dist)" if default is None else
                           f"stdev=, {default}= on <points-observations>")
                    raise self.fail(f"no standard deviation: give {how} or a <cov-mat>", r.tag, "stdev",
                                    line=r.line)
            self.raws += g.raws
            return
        cov = self.covariance(g)
        sigma = np.sqrt(np.diag(cov))
        for r, s in zip(g.raws, sigma):
            r.sigma = float(s)
        self.raws += g.raws
        self.clusters.append(KrummCluster(tuple(range(start, len(self.raws))), cov, g.line))

    end_obs = end_height_differences = end_coordinates = end_vectors = end_group

    def covariance(self, g: _Group) -> np.ndarray:
        dim, band, line = g.cov
        tag = "cov-mat"
        tokens = "".join(g.cov_text).split()
        need = dim * (band + 1) - band * (band + 1) // 2
        if len(tokens) != need:
            raise self.fail(f"{len(tokens)} numbers, but dim={dim} band={band} takes {need} (the upper band, "
                            "row by row)", tag, line=line)
        C = np.zeros((dim, dim))
        k = 0
        for i in range(dim):
            for j in range(i, min(i + band, dim - 1) + 1):
                t = tokens[k]
                k += 1
                if not _NUMBER.fullmatch(t):
                    raise self.fail(f"element ({i + 1}, {j + 1}) {_show(t)} is not a number", tag, line=line)
                v = _decode(t, (g.units[i], g.units[j]))
                if not math.isfinite(v):
                    raise self.fail(f"element ({i + 1}, {j + 1}) {_show(t)} is out of range", tag, line=line)
                C[i, j] = C[j, i] = v
        src = np.array([r for r, _ in g.rows], dtype=np.intp)
        sgn = np.array([s for _, s in g.rows])
        C = (sgn[:, None] * sgn[None, :]) * C[np.ix_(src, src)]
        try:
            np.linalg.cholesky(C)
        except np.linalg.LinAlgError:
            raise self.fail("the covariance matrix is not positive definite", tag, line=line) from None
        return C

    # approximate coordinates -----------------------------------------------------------
    def approximate(self) -> None:
        """Approximate coordinates of the points that the file gives none, by
        closed-form constructions, repeated until nothing changes (a point one
        construction places feeds the others):

        * heights carried along height differences and vertical components of
          vectors; positions carried along vectors;
        * polar points: a bearing from a known station (its direction set
          oriented on a known point, an azimuth or an angle) and a horizontal
          distance, or a slope distance with the zenith angle of the same line;
          intersections of two bearings from known stations; the height of a
          polar point from its zenith angle;

        and where these place nothing more (so a network they complete gets
        exactly the starting values it had before):

        * the height of a point from a zenith angle and the horizontal distance
          between the (placed) positions, either way along the line;
        * back-bearings: an unknown station whose direction set (or angles)
          contains a point the bearing to which is known (an azimuth from the
          station, or a bearing from that point to the station) is oriented by
          it, and its other known targets give bearings back to the station,
          which then is a polar point or an intersection as above;
        * resection (:func:`_resection`): an unknown station with a direction
          set, or angles chained into one, to three or more known points, from
          three of them (the best-spread triples first), solving for the
          station and the set's orientation at once; a triple whose solution is
          near the danger circle (the circle through the three targets, where
          the station is undetermined) is skipped, and the first triple whose
          station fits all the set's known targets within 0.02 rad is taken;
        * distance intersection (:func:`_circle_intersections`): a point with
          horizontal distances (given, from a slope distance and its zenith
          angle, or from a slope distance and the two heights) to two known
          points, a pair intersecting at 3° or more; of the two intersections,
          the one that a third distance, a bearing to the point (as above) or
          the angle between two known targets of the point's own direction set
          or angles clearly favours, all such checks agreeing. Where nothing
          decides, the point is left unplaced, not guessed.

        Points none of these reach are left without (and refused as before).
        Starting values only: they change no converged result."""
        pts = self.points
        E = {k: (p.xy or p.cxy)[0] for k, p in pts.items() if (p.xy or p.cxy) is not None}
        N = {k: (p.xy or p.cxy)[1] for k, p in pts.items() if (p.xy or p.cxy) is not None}
        Z = {k: (p.z if p.z is not None else p.cz) for k, p in pts.items()
             if p.z is not None or p.cz is not None}
        missing_xy = [k for k in pts if k not in E]
        missing_z = [k for k in pts if k not in Z]
        if not missing_xy and not missing_z:
            return
        raws = self.raws
        links: list[tuple[dict, str, str, float]] = []    # (component, from, to, to - from)
        for r in raws:
            if r.kind == "height difference":
                links.append((Z, r.points[0], r.points[1], r.value))
            elif r.kind in ("vector dx", "vector dy", "vector dz"):
                links.append(({"vector dx": E, "vector dy": N, "vector dz": Z}[r.kind], r.points[0], r.points[1],
                              r.value))
        dist: dict[frozenset, float] = {}
        zen: dict[tuple[str, str], _Raw] = {}
        for r in raws:
            if r.kind == "zenith angle" and len(r.points) == 2:
                zen.setdefault(r.points, r)
        for r in raws:
            if r.kind == "distance":
                dist.setdefault(frozenset(r.points), r.value)
        for r in raws:
            if r.kind == "slope distance" and r.points in zen and frozenset(r.points) not in dist:
                dist[frozenset(r.points)] = r.value * math.sin(zen[r.points].value)
        slopes: dict[frozenset, _Raw] = {}
        for r in raws:
            if r.kind == "slope distance" and r.points[0] != r.points[1]:
                slopes.setdefault(frozenset(r.points), r)
        # relative direction sets per station: {target: direction}, from <obs>
        # sets and from angles chained through their common targets
        rel: dict[str, list[dict[str, float]]] = {}
        by_set: dict[tuple[str, int], dict[str, float]] = {}
        angles: dict[str, list[tuple[str, str, float]]] = {}
        for r in raws:
            if r.kind == "direction" and r.points[0] != r.points[1]:
                by_set.setdefault((r.points[0], r.direction_set), {}).setdefault(r.points[1], r.value)
            elif r.kind == "angle" and len({*r.points}) == 3:
                angles.setdefault(r.points[0], []).append((r.points[1], r.points[2], r.value))
        for (s, _), d in by_set.items():
            rel.setdefault(s, []).append(d)
        for s, rest in angles.items():
            rest = list(rest)
            while rest:
                b0, f0, v0 = rest.pop(0)
                d = {b0: 0.0, f0: v0}
                grown = True
                while grown:
                    grown = False
                    for item in list(rest):
                        b, f, v = item
                        if b in d and f not in d:
                            d[f] = d[b] + v
                        elif f in d and b not in d:
                            d[b] = d[f] - v
                        elif not (b in d and f in d):
                            continue
                        rest.remove(item)
                        grown = True
                rel.setdefault(s, []).append(d)
        azimuths = [(r.points[0], r.points[1], r.value) for r in raws
                    if r.kind == "azimuth" and r.points[0] != r.points[1]]

        def known(k: str) -> bool:
            return k in E and k in N

        def bearing(a: str, b: str) -> float:
            return math.atan2(E[b] - E[a], N[b] - N[a])

        def wrap(a: float) -> float:
            return (a + math.pi) % (2 * math.pi) - math.pi

        def hdist(a: str, b: str) -> float | None:
            d = dist.get(frozenset((a, b)))
            if d is None and frozenset((a, b)) in slopes:
                r = slopes[frozenset((a, b))]
                s, t = r.points
                if s in Z and t in Z:
                    dz = (Z[t] + r.to_dh) - (Z[s] + r.from_dh)
                    if abs(dz) < r.value:
                        d = math.sqrt(r.value ** 2 - dz ** 2)
            return d

        def collect_rays() -> dict[str, list[tuple[str, float]]]:
            # bearings from known stations to unknown points
            rays: dict[str, list[tuple[str, float]]] = {}
            orient: dict[tuple[str, int], float] = {}      # per direction set
            for r in raws:
                key = (r.points[0], r.direction_set)
                if r.kind == "direction" and known(r.points[0]) and known(r.points[1]) and key not in orient:
                    if r.points[0] != r.points[1]:
                        orient[key] = bearing(*r.points) - r.value
            for r in raws:
                s = r.points[0]
                if not known(s):
                    continue
                key = (s, r.direction_set)
                if r.kind == "direction" and key in orient and not known(r.points[1]):
                    rays.setdefault(r.points[1], []).append((s, orient[key] + r.value))
                elif r.kind == "azimuth" and not known(r.points[1]):
                    rays.setdefault(r.points[1], []).append((s, r.value))
                elif r.kind == "angle":
                    bs, fs = r.points[1], r.points[2]
                    if known(bs) and not known(fs) and bs != s:
                        rays.setdefault(fs, []).append((s, bearing(s, bs) + r.value))
                    elif known(fs) and not known(bs) and fs != s:
                        rays.setdefault(bs, []).append((s, bearing(s, fs) - r.value))
            return rays

        def place(rays: dict[str, list[tuple[str, float]]]) -> bool:
            changed = False
            for t, rs in rays.items():
                if known(t):
                    continue
                for s, az in rs:
                    d = dist.get(frozenset((s, t)))
                    if d is not None:
                        E[t], N[t] = E[s] + d * math.sin(az), N[s] + d * math.cos(az)
                        changed = True
                        break
                else:
                    for i, (s1, a1) in enumerate(rs):
                        for s2, a2 in rs[i + 1:]:
                            if s1 == s2 or abs(math.sin(a2 - a1)) < 0.05:
                                continue
                            # s1 + u·(sin a1, cos a1) = s2 + v·(sin a2, cos a2)
                            de, dn = E[s2] - E[s1], N[s2] - N[s1]
                            u = (de * math.cos(a2) - dn * math.sin(a2)) / math.sin(a1 - a2)
                            if u > 0:
                                E[t], N[t] = E[s1] + u * math.sin(a1), N[s1] + u * math.cos(a1)
                                changed = True
                                break
                        if known(t):
                            break
            return changed

        def heights(coordinates: bool) -> bool:
            changed = False
            for (s, t), r in zen.items():
                if coordinates:
                    if (s in Z) == (t in Z) or not (known(s) and known(t)):
                        continue
                    sd = next((q for q in raws if q.kind == "slope distance" and q.points == (s, t)), None)
                    d = dist.get(frozenset((s, t)), math.hypot(E[t] - E[s], N[t] - N[s]))
                    slope = sd.value if sd is not None else d / max(math.sin(r.value), 1e-12)
                    dz = r.from_dh + slope * math.cos(r.value) - r.to_dh
                    if s in Z:
                        Z[t] = Z[s] + dz
                    else:
                        Z[s] = Z[t] - dz
                    changed = True
                elif s in Z and t not in Z:
                    sd = next((q for q in raws if q.kind == "slope distance" and q.points == (s, t)), None)
                    if sd is not None:
                        slope = sd.value
                    elif frozenset((s, t)) in dist and known(s) and known(t):
                        slope = dist[frozenset((s, t))] / max(math.sin(r.value), 1e-12)
                    else:
                        continue
                    Z[t] = Z[s] + r.from_dh + slope * math.cos(r.value) - r.to_dh
                    changed = True
            return changed

        def back_rays(rays: dict[str, list[tuple[str, float]]]) -> dict[str, list[tuple[str, float]]]:
            out: dict[str, list[tuple[str, float]]] = {}
            for p in pts:
                if known(p):
                    continue
                to = {}     # known bearings from p to known points
                for s, az in rays.get(p, ()):
                    to.setdefault(s, az + math.pi)
                for s, t, az in azimuths:
                    if s == p and known(t):
                        to.setdefault(t, az)
                extra = [(t, az + math.pi) for t, az in to.items() if not any(s == t for s, _ in rays.get(p, ()))]
                for d in rel.get(p, ()):
                    o = next((to[t] - v for t, v in d.items() if t in to), None)
                    if o is None:
                        continue
                    extra += [(t, o + v + math.pi) for t, v in d.items()
                              if known(t) and t not in to]
                if extra:
                    out[p] = rays.get(p, []) + extra
            return out

        def resect() -> bool:
            changed = False
            for p in pts:
                if known(p):
                    continue
                for d in rel.get(p, ()):
                    ks = [t for t in d if known(t) and t != p][:12]
                    if len(ks) < 3:
                        continue
                    triples = []
                    for i in range(len(ks)):
                        for j in range(i + 1, len(ks)):
                            for k in range(j + 1, len(ks)):
                                a = sorted(d[t] % (2 * math.pi) for t in (ks[i], ks[j], ks[k]))
                                gap = min(a[1] - a[0], a[2] - a[1], 2 * math.pi - a[2] + a[0])
                                triples.append((-gap, (ks[i], ks[j], ks[k])))
                    triples.sort(key=lambda g: g[0])
                    for _, tri in triples:
                        st = _resection([(E[t], N[t]) for t in tri], [d[t] for t in tri])
                        if st is None:
                            continue
                        E[p], N[p] = st
                        o = bearing(p, tri[0]) - d[tri[0]]
                        if max(abs(wrap(bearing(p, t) - o - d[t])) for t in ks) < 0.02:
                            changed = True
                            break
                        del E[p], N[p]
                    if known(p):
                        break
            return changed

        def trilaterate(rays: dict[str, list[tuple[str, float]]]) -> bool:
            changed = False
            for p in pts:
                if known(p):
                    continue
                nbr = [(k, d) for k in pts if k != p and known(k) and (d := hdist(p, k)) is not None]
                if len(nbr) < 2:
                    continue
                pairs = []
                for i, (k1, d1) in enumerate(nbr):
                    for k2, d2 in nbr[i + 1:]:
                        cs = _circle_intersections((E[k1], N[k1]), d1, (E[k2], N[k2]), d2)
                        if cs is not None:
                            pairs.append((-cs[2], k1, k2, cs[0], cs[1]))
                pairs.sort(key=lambda g: g[0])
                for _, k1, k2, c1, c2 in pairs:
                    votes = set()
                    for k, d in nbr:
                        if k not in (k1, k2):
                            e = [abs(math.dist(c, (E[k], N[k])) - d) for c in (c1, c2)]
                            if max(e) > max(0.05, 1e-3 * d) and min(e) < 0.3 * max(e):
                                votes.add(e.index(min(e)))
                    for s, az in rays.get(p, ()):
                        e = [abs(wrap(math.atan2(c[0] - E[s], c[1] - N[s]) - az)) for c in (c1, c2)]
                        if max(e) > 0.005 and min(e) < 0.3 * max(e):
                            votes.add(e.index(min(e)))
                    for dd in rel.get(p, ()):
                        ts = [t for t in dd if known(t) and t != p]
                        for t1, t2 in zip(ts, ts[1:]):
                            e = [abs(wrap(math.atan2(E[t2] - c[0], N[t2] - c[1]) - math.atan2(E[t1] - c[0],
                                 N[t1] - c[1]) - (dd[t2] - dd[t1]))) for c in (c1, c2)]
                            if max(e) > 0.005 and min(e) < 0.3 * max(e):
                                votes.add(e.index(min(e)))
                    if len(votes) == 1:
                        E[p], N[p] = (c1, c2)[votes.pop()]
                        changed = True
                        break
            return changed

        changed = True
        while changed:
            changed = False
            for comp, a, b, d in links:
                if a in comp and b not in comp:
                    comp[b] = comp[a] + d
                    changed = True
                elif b in comp and a not in comp:
                    comp[a] = comp[b] - d
                    changed = True
            rays = collect_rays()
            changed = place(rays) or changed
            changed = heights(False) or changed
            if changed:
                continue
            # the constructions beyond gama-local's simple ones, only where those place nothing more
            changed = heights(True) or place(back_rays(rays)) or resect()
            if not changed:
                rays.update(back_rays(rays))
                changed = trilaterate(rays)
        for k in missing_xy:
            if known(k):
                pts[k].xy = (E[k], N[k])
        for k in missing_z:
            if k in Z:
                pts[k].z = Z[k]

    # the network ---------------------------------------------------------------------
    def finish(self) -> KrummNetwork:
        net = KrummNetwork(path=self.path)
        net.project, net.source = _split_description("\n\n".join(self.description))
        net.sigma0 = self.sigma_apr
        if not self.raws:
            raise InputError("no observations", file=self.path)
        for r in self.raws:
            for pid, ref in zip(r.points, r.refs):
                if pid not in self.points:
                    raise InputError(f"point {_show(pid)} is not defined by any <point id=...>", file=self.path,
                                     line=r.line, field=ref)
        net.ids = list(self.points)
        self.approximate()
        coords = np.full((len(net.ids), 3), np.nan)
        for i, pid in enumerate(net.ids):
            p = self.points[pid]
            xy = p.xy if p.xy is not None else p.cxy
            z = p.z if p.z is not None else p.cz
            if xy is not None:
                coords[i, :2] = xy
            if z is not None:
                coords[i, 2] = z
        net.coordinates = coords
        units = {"unit", "sigma_unit"} <= _OBSERVATION_FIELDS
        net.observations = [KrummObservation(r.kind, r.points, r.value, r.sigma, r.line, r.from_dh, r.to_dh,
                                             **({"unit": r.unit, "sigma_unit": r.sigma_unit} if units else {}),
                                             direction_set=r.direction_set)
                            for r in self.raws]
        net.clusters = self.clusters
        net.dimension = max(_KIND_DIMENSION[r.kind] for r in self.raws)
        net.orientations = dict(self.orientations)
        comps = net.components
        letters = {"x": "xy", "y": "xy", "z": "z", "H": "z"}
        classes = {letters[c] for c in comps}
        # Per class, as Gama regularises the defect that is left: constrained
        # coordinates of a class some point fixes are ordinary unknowns.
        fixed_classes = {cls for p in self.points.values() for cls in p.fixed & classes}
        observed: dict[str, set[str]] = {}
        first_use: dict[tuple[str, str], _Raw] = {}
        for r in self.raws:
            for cls in _KIND_OBSERVES[r.kind]:
                if cls in classes:
                    for pid in r.points:
                        observed.setdefault(pid, set()).add(cls)
                        first_use.setdefault((pid, cls), r)
        need = {c for c in ("x", "y", "z") if (c in ("x", "y") and "xy" in classes) or
                (c == "z" and "z" in classes and not (net.dimension == 2))}
        datum_line = None
        for pid in net.ids:
            p = self.points[pid]
            for cls in ("xy", "z"):
                if cls in p.fixed:
                    net.fixed.setdefault(pid, set()).update(("x", "y") if cls == "xy" else ("z",))
            for cls in sorted(observed.get(pid, ())):
                r = first_use[(pid, cls)]
                name = "x, y" if cls == "xy" else "z"
                have = (p.xy or p.cxy) is not None if cls == "xy" else (p.z is not None or p.cz is not None)
                if not have:
                    raise InputError(f"point {_show(pid)} has no approximate {name} (sapgo computes them only "
                                     f"along height differences, vectors, polar points and intersections, "
                                     f"resections and distance intersections; give them on its <point>), needed by the "
                                     f"<{r.tag}> on line {r.line}", file=self.path,
                                     line=p.line, field="<point id>")
                if not (cls in p.fixed or cls in p.adjusted or cls in p.constrained):
                    raise InputError(f"point {_show(pid)}: {name} neither fixed nor adjusted (give fix= or adj=), "
                                     f"but the <{r.tag}> on line {r.line} observes it", file=self.path,
                                     line=p.line, field="<point adj>")
            constr = {c for cls in (p.constrained - p.fixed) & (classes - fixed_classes)
                      for c in (("x", "y") if cls == "xy" else ("z",))}
            if constr:
                if constr != need:
                    raise InputError(f"point {_show(pid)} is constrained in {', '.join(sorted(constr))}; a datum point "
                                     f"of sapgo's free network is constrained in all of {', '.join(sorted(need))}",
                                     file=self.path, line=p.type_line, field="<point adj>")
                net.free[pid] = constr
                datum_line = datum_line or p.type_line
            if pid in net.fixed:
                datum_line = datum_line or p.type_line
        net.datum_line = datum_line
        return net


def _resection(targets: list[tuple[float, float]], directions: list[float]) -> tuple[float, float] | None:
    """The station (east, north) from which three known points (east, north)
    are seen in the given directions of one set (clockwise, radians, any
    orientation), or None where the three do not determine it: the station on
    or near the danger circle (the circle through the three points, or their
    line), or directions no station fits.

    Closed form: with complex positions w = north + i·east, a bearing is the
    argument of a difference, and (w_k − p)·e^{−i d_k}·q is real for every
    target k, where q = e^{−i o} for the set's orientation o. With m = p·q
    this is linear and homogeneous in (q, m): three real equations in four
    unknowns, whose null vector (by SVD, in coordinates centred and scaled on
    the targets) gives p = m/q. The station is rejected where its bearings'
    Jacobian (in east, north and orientation) is near singular — the danger
    circle — measured as the position change per radian of the three
    directions relative to the mean distance to the targets (above 10)."""
    w = np.array([n + 1j * e for e, n in targets])
    c = w.mean()
    scale = float(np.max(np.abs(w - c)))
    if not scale > 0:
        return None
    wn = (w - c) / scale
    b = np.exp(-1j * np.asarray(directions, dtype=float))
    a = wn * b
    A = np.column_stack([a.imag, a.real, -b.imag, -b.real])
    _, sv, vt = np.linalg.svd(A)
    if not sv[-1] > 1e-10 * sv[0]:
        return None
    q, m = complex(vt[-1][0], vt[-1][1]), complex(vt[-1][2], vt[-1][3])
    if abs(q) < 1e-6 * np.linalg.norm(vt[-1]):
        return None
    p = m / q
    r = ((wn - p) * b * q).real
    if not (np.all(r > 0) or np.all(r < 0)):
        return None            # fits the lines of sight, not the directions
    dw = wn - p
    dist2 = np.abs(dw) ** 2
    if not np.all(dist2 > 1e-12):
        return None
    # bearing atan2(east, north) of w_k − p: d/d(p.north, p.east) = (east, −north)/r²
    J = np.column_stack([dw.imag / dist2, -dw.real / dist2, -np.ones(3)])
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return None
    gain = np.linalg.norm(inv[:2], 2) / float(np.mean(np.sqrt(dist2)))
    if not gain < 10.0:
        return None
    ps = c + scale * p
    return float(ps.imag), float(ps.real)


def _circle_intersections(k1: tuple[float, float], d1: float, k2: tuple[float, float], d2: float
                          ) -> tuple[tuple[float, float], tuple[float, float], float] | None:
    """The two intersections of the circles of radius d1 about k1 and d2
    about k2 (east, north), and the sine of the angle at which the circles
    cross; None where they do not meet (beyond 10⁻³ of the distances, as
    noise can part tangent circles) or cross at under 3°."""
    (e1, n1), (e2, n2) = k1, k2
    base = math.hypot(e2 - e1, n2 - n1)
    if not base > 0:
        return None
    a = (d1 * d1 - d2 * d2 + base * base) / (2 * base)
    h2 = d1 * d1 - a * a
    if h2 < -(1e-3 * (d1 + d2)) ** 2:
        return None
    h = math.sqrt(max(h2, 0.0))
    sin_cross = base * h / (d1 * d2) if d1 > 0 and d2 > 0 else 0.0
    if sin_cross < math.sin(math.radians(3.0)):
        return None
    ue, un = (e2 - e1) / base, (n2 - n1) / base
    me, mn = e1 + a * ue, n1 + a * un
    return (me + h * un, mn - h * ue), (me - h * un, mn + h * ue), sin_cross


for _tag in _OBS_KINDS:
    setattr(_Reader, "start_" + _tag.replace("-", "_"),
            (lambda tag: lambda self, a: self.observation(tag, a))(_tag))


def _split_description(text: str) -> tuple[str, str]:
    """Project (first paragraph) and source (the rest), lines stripped."""
    lines = [ln.strip() for ln in text.replace("\r\n", "\n").replace("\r", "\n").split("\n")]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    if "" not in lines:
        return "\n".join(lines), ""
    k = lines.index("")
    rest = lines[k:]
    while rest and not rest[0]:
        rest.pop(0)
    return "\n".join(lines[:k]), "\n".join(rest)


def parse_gama_xml(data: bytes, path: str = "<gama-local>") -> KrummNetwork:
    """A gama-local document (bytes, any encoding expat knows) as a network.

    Parameters
    ----------
    data : bytes
    path : str
        Named in errors and stored as :attr:`KrummNetwork.path`.

    Raises
    ------
    InputError
        One line naming the file, the line and the element (and attribute).
    """
    reader = _Reader(path)
    p = expat.ParserCreate()
    reader.parser = p
    # Unbuffered, so that the line of misplaced text is where it starts.
    p.buffer_text = False
    # Entities are never expanded nor fetched: a declaration stops the parse
    # before any expansion (billion laughs), a DTD is never read.
    p.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def doctype(name, sysid, pubid, has_internal_subset):
        if has_internal_subset:
            raise reader.fail("a <!DOCTYPE> with an internal subset (declarations, entities) is refused")

    def entity(name, is_parameter, value, base, sysid, pubid, notation):
        raise reader.fail(f"entity declaration {_show(name)} refused (no entity is expanded)")

    def skipped(name, is_parameter):
        raise reader.fail(f"entity reference &{name}; refused (only &amp; &lt; &gt; &quot; &apos; and "
                          "character references are read)")

    def external(context, base, sysid, pubid):
        raise reader.fail(f"external entity {_show(str(sysid))} refused")

    p.StartDoctypeDeclHandler = doctype
    p.EntityDeclHandler = entity
    p.SkippedEntityHandler = skipped
    p.ExternalEntityRefHandler = external
    p.StartElementHandler = reader.start
    p.EndElementHandler = reader.end
    p.CharacterDataHandler = reader.chars
    try:
        p.Parse(data, True)
    except expat.ExpatError as exc:
        where = f"<{reader.stack[-1]}>" if reader.stack else None
        raise InputError(f"not well-formed XML: {expat.errors.messages[exc.code]}", file=path,
                         line=exc.lineno, field=where) from None
    except LookupError as exc:
        # expat hands the declaration's encoding to Python's codecs: an unknown one is a LookupError.
        raise InputError(f"the XML declaration names an encoding Python does not know ({exc})", file=path,
                         line=1, field="<?xml encoding?>") from None
    finally:
        reader.parser = None
        p.StartElementHandler = p.EndElementHandler = p.CharacterDataHandler = None
    return reader.finish()


def read_gama_xml(path: str | Path) -> KrummNetwork:
    """Read a gama-local XML file (see the module text) into a network.

    Parameters
    ----------
    path : str or Path
        A regular file (read by :func:`sapgo.io.files.read_input`).

    Returns
    -------
    KrummNetwork
        x east, y north, z up [m]; clockwise angles [rad]; σ [m, rad].

    Raises
    ------
    InputError
        Naming file, line and element (and attribute), for anything malformed,
        outside the schema or not supported.
    """
    path = str(path)
    return parse_gama_xml(read_input(path, "network file"), path)


def is_gama_xml(data: bytes, path: str | Path = "") -> bool:
    """Whether a network file is XML (else Krumm): its first non-blank
    character is ``<`` (after a byte-order mark), or it is named ``*.xml``."""
    head = data[:4096]
    for bom in (b"\xef\xbb\xbf", b"\xff\xfe", b"\xfe\xff"):
        if head.startswith(bom):
            return True
    return head.lstrip().startswith(b"<") or str(path).lower().endswith(".xml")


def read_network(path: str | Path) -> KrummNetwork:
    """A network file of either format, told apart by content (:func:`is_gama_xml`):
    gama-local XML (:func:`read_gama_xml`) or Krumm (:func:`~sapgo.io.krumm.read_krumm`)."""
    path = str(path)
    data = read_input(path, "network file")
    if is_gama_xml(data, path):
        return parse_gama_xml(data, path)
    return read_krumm(path)


# -- writing ----------------------------------------------------------------------

_XML_CHAR = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _refuse(net: KrummNetwork, message: str, line: int | None = None) -> InputError:
    return InputError(f"cannot write as gama-local XML: {message}", file=net.path, line=line)


def _attr(text: str) -> str:
    return '"' + text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;") + '"'


def _category(kind: str) -> str:
    if kind.startswith("vector "):
        return "vectors"
    if kind.startswith("coordinate "):
        return "coordinates"
    if kind in ("height difference", "trigonometric height difference"):
        return "height-differences"
    return "obs"


_LENGTH_KINDS = {"distance", "slope distance", "height difference", "trigonometric height difference",
                 "vector dx", "vector dy", "vector dz",
                 "coordinate x", "coordinate y", "coordinate z"}


def _unit_of(kind: str) -> _Unit:
    return _MM if kind in _LENGTH_KINDS else _CC


def _check(net: KrummNetwork) -> None:
    if net.conditions:
        line = getattr(net.conditions[0], "line", None)
        raise _refuse(net, f"{len(net.conditions)} condition(s) between unknowns; Gama XML has no element for "
                      "conditions", line)
    if net.extra_unknowns:
        line = getattr(net.extra_unknowns[0], "line", None)
        raise _refuse(net, f"{len(net.extra_unknowns)} additional unknown(s) (e.g. scale or additive constant); "
                      "Gama XML has none", line)
    for pid in net.ids:
        if not pid or pid != " ".join(pid.split()) or _XML_CHAR.search(pid):
            raise _refuse(net, f"point id {_show(pid)} is not an XML token")
    for text in (net.project, net.source):
        if _XML_CHAR.search(text):
            raise _refuse(net, "the project or source text holds a character XML 1.0 cannot hold")
    for o in net.observations:
        if o.kind not in _KIND_DIMENSION:
            raise _refuse(net, f"observations of kind {o.kind!r} have no gama-local element", o.line)
        if not (math.isfinite(o.value) and math.isfinite(o.sigma) and o.sigma > 0 and math.isfinite(o.from_dh)
                and math.isfinite(o.to_dh)):
            raise _refuse(net, f"a {o.kind} with a value, σ or height that is not a finite number (σ > 0)", o.line)
    for d, what in ((net.fixed, "fixed"), (net.free, "datum")):
        for pid, cs in d.items():
            if ("x" in cs) != ("y" in cs):
                raise _refuse(net, f"point {_show(pid)} has {what} {'x' if 'x' in cs else 'y'} without "
                              f"{'y' if 'x' in cs else 'x'}; Gama types x and y together", net.datum_line)
    if not (math.isfinite(net.sigma0) and net.sigma0 > 0):
        raise _refuse(net, f"σ0 = {net.sigma0!r} is not a positive number")


def _blocks(net: KrummNetwork) -> list[tuple[str, list[int], KrummCluster | None]]:
    """The elements to write, in order: (tag, observation indices in order, cluster)."""
    obs = net.observations
    in_cluster: dict[int, int] = {}
    for c, cl in enumerate(net.clusters):
        members = list(cl.members)
        cov = np.asarray(cl.covariance, dtype=float)
        if cov.shape != (len(members), len(members)) or not np.all(np.isfinite(cov)):
            raise _refuse(net, "a cluster's covariance does not match its members", cl.line or None)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise _refuse(net, "a cluster's covariance is not positive definite", cl.line or None) from None
        for i in members:
            if not 0 <= i < len(obs) or i in in_cluster:
                raise _refuse(net, f"cluster member {i} is out of range or in two clusters", cl.line or None)
            in_cluster[i] = c
        cats = {_category(obs[i].kind) for i in members}
        if len(cats) > 1:
            raise _refuse(net, "a cluster correlates observations of " + " and ".join(f"<{c}>" for c in sorted(cats))
                          + "; Gama correlates observations only within one element", cl.line or None)
        stations = {obs[i].points[0] for i in members if obs[i].kind == "direction"}
        if len(stations) > 1:
            raise _refuse(net, "a cluster holds directions from several stations; Gama's <obs> has one",
                          cl.line or None)
        if len({obs[i].direction_set for i in members if obs[i].kind == "direction"}) > 1:
            raise _refuse(net, "a cluster holds directions of two sets; Gama's <obs> is one set", cl.line or None)
    blocks: list[tuple[str, list[int], KrummCluster | None]] = []
    direction_block: dict[str, int] = {}
    emitted: set[int] = set()
    for i, o in enumerate(obs):
        if i in in_cluster:
            c = in_cluster[i]
            if c not in emitted:
                emitted.add(c)
                cl = net.clusters[c]
                blocks.append((_category(o.kind), list(cl.members), cl))
                for j in cl.members:
                    if obs[j].kind == "direction":
                        s = (obs[j].points[0], obs[j].direction_set)
                        if direction_block.setdefault(s, len(blocks) - 1) != len(blocks) - 1:
                            raise _refuse(net, f"the directions of set {obs[j].direction_set + 1} at station "
                                          f"{_show(s[0])} are not all in one cluster or all uncorrelated (one "
                                          "orientation per set)", obs[j].line)
            continue
        cat = _category(o.kind)
        if o.kind == "direction":
            s = (o.points[0], o.direction_set)
            k = direction_block.get(s)
            if k is None:
                blocks.append(("obs", [i], None))
                direction_block[s] = len(blocks) - 1
            elif blocks[k][2] is not None:
                raise _refuse(net, f"the directions of set {o.direction_set + 1} at station {_show(s[0])} are not "
                              "all in one cluster or all uncorrelated (one orientation per set)", o.line)
            else:
                blocks[k][1].append(i)
            continue
        last = blocks[-1] if blocks else None
        if (last is not None and last[0] == cat and last[2] is None
                and not any(obs[j].kind == "direction" for j in last[1])):
            last[1].append(i)
        else:
            blocks.append((cat, [i], None))
    return blocks


def _grouped(net: KrummNetwork, members: list[int], cat: str, line: int | None) -> list[list[int]]:
    """Vector triples (dx, dy, dz) or observed points (x, y[, z] or z) in
    Gama's order, from consecutive members."""
    obs = net.observations
    order = {"vectors": ("vector dx", "vector dy", "vector dz"),
             "coordinates": ("coordinate x", "coordinate y", "coordinate z")}[cat]
    groups: list[list[int]] = []
    k = 0
    while k < len(members):
        o = obs[members[k]]
        key = (o.points, o.from_dh, o.to_dh)
        g = [members[k]]
        k += 1
        while k < len(members) and (obs[members[k]].points, obs[members[k]].from_dh, obs[members[k]].to_dh) == key \
                and obs[members[k]].kind not in {obs[j].kind for j in g}:
            g.append(members[k])
            k += 1
        kinds = {obs[j].kind for j in g}
        ok = (kinds == set(order)) if cat == "vectors" else (
            kinds in ({order[0], order[1]}, set(order), {order[2]}))
        if not ok:
            what = ("a vector needs dx, dy and dz together" if cat == "vectors" else
                    "an observed point needs coordinate x and y together (z may go with them or alone)")
            raise _refuse(net, f"{what}, consecutive: {' '.join(o.points)} has {', '.join(sorted(kinds))}",
                          obs[g[0]].line or line)
        groups.append(sorted(g, key=lambda j: order.index(obs[j].kind)))
    return groups


def _cov_mat(net: KrummNetwork, rows: list[int], cov: np.ndarray, indent: str = "   ") -> str:
    """``<cov-mat>`` of the observations ``rows`` (indices into net.observations)."""
    n = len(rows)
    units = [_unit_of(net.observations[i].kind) for i in rows]
    off = np.nonzero(cov - np.diag(np.diag(cov)))
    band = int(np.max(np.abs(off[0] - off[1]))) if off[0].size else 0
    lines = [f'{indent}<cov-mat dim="{n}" band="{band}">']
    for i in range(n):
        cells = [_encode(float(cov[i, j]), (units[i], units[j])) for j in range(i, min(i + band, n - 1) + 1)]
        lines.append(indent + "  " + " ".join(cells))
    lines.append(f"{indent}</cov-mat>")
    return "\n".join(lines)


def _observation_element(o: KrummObservation, stdev: bool) -> str:
    unit = _unit_of(o.kind)
    sd = f" stdev={_attr(_encode(o.sigma, (unit,)))}" if stdev else ""
    dh = ""
    if o.from_dh != 0.0:
        dh += f" from_dh={_attr(_fmt_m(o.from_dh))}"
    if o.kind == "angle":
        if o.to_dh != 0.0:
            dh += f" bs_dh={_attr(_fmt_m(o.to_dh))}"
    elif o.to_dh != 0.0:
        dh += f" to_dh={_attr(_fmt_m(o.to_dh))}"
    if o.kind == "direction":
        return f"   <direction to={_attr(o.points[1])} val={_attr(_encode(o.value, (_GON,)))}{sd}{dh} />"
    if o.kind == "angle":
        s, b, f = o.points
        return (f"   <angle from={_attr(s)} bs={_attr(b)} fs={_attr(f)} val={_attr(_encode(o.value, (_GON,)))}"
                f"{sd}{dh} />")
    if o.kind in ("distance", "slope distance"):
        tag = "distance" if o.kind == "distance" else "s-distance"
        return f"   <{tag} from={_attr(o.points[0])} to={_attr(o.points[1])} val={_attr(_fmt_m(o.value))}{sd}{dh} />"
    if o.kind in ("height difference", "trigonometric height difference"):
        value = o.value
        if o.kind != "height difference" and (o.from_dh or o.to_dh):
            # ΔH = (H_to + h_t) − (H_from + h_i): Gama's <dh> is H_to − H_from.
            value = float(_CTX.add(_CTX.subtract(Decimal(o.value), Decimal(o.to_dh)), Decimal(o.from_dh)))
        return f"   <dh from={_attr(o.points[0])} to={_attr(o.points[1])} val={_attr(_fmt_m(value))}{sd} />"
    if o.kind == "vertical angle":
        # Gama has zenith angles only: z = π/2 − e, computed exactly from e.
        value = float(_CTX.subtract(_CTX.divide(_PI, 2), Decimal(o.value)))
        tag = "z-angle"
    else:
        value = o.value
        tag = {"zenith angle": "z-angle", "azimuth": "azimuth"}[o.kind]
    return (f"   <{tag} from={_attr(o.points[0])} to={_attr(o.points[1])} val={_attr(_encode(value, (_GON,)))}"
            f"{sd}{dh} />")


def _points_xml(net: KrummNetwork) -> list[str]:
    comps = net.components
    has_xy = "x" in comps
    has_z = any(c in ("z", "H") for c in comps)
    observed: dict[str, set[str]] = {}
    for o in net.observations:
        for cls in _KIND_OBSERVES[o.kind]:
            for pid in o.points:
                observed.setdefault(pid, set()).add(cls)
    out = []
    for i, pid in enumerate(net.ids):
        x, y, z = (float(v) for v in net.coordinates[i])
        if math.isnan(x) != math.isnan(y):
            raise _refuse(net, f"point {_show(pid)} has one of x, y only")
        attrs = f"id={_attr(pid)}"
        if not math.isnan(x):
            attrs += f" x={_attr(_fmt_m(x))} y={_attr(_fmt_m(y))}"
        if not math.isnan(z):
            attrs += f" z={_attr(_fmt_m(z))}"
        fixed = net.fixed.get(pid, set())
        free = net.free.get(pid, set())
        seen = observed.get(pid, set())
        fix = adj = ""
        if {"x", "y"} <= fixed:
            fix += "xy"
        elif has_xy and ("x" in free or "xy" in seen):
            adj += "XY" if "x" in free else "xy"
        if "z" in fixed:
            fix += "z"
        elif has_z and ("z" in free or "z" in seen):
            adj += "Z" if "z" in free else "z"
        if fix:
            attrs += f" fix={_attr(fix)}"
        if adj:
            attrs += f" adj={_attr(adj)}"
        out.append(f"<point {attrs} />")
    return out


def gama_xml_text(net: KrummNetwork) -> str:
    """The network as a gama-local XML document (see the module text).

    ``axes-xy="en" angles="left-handed"``; σ in mm and cc, angles in gon;
    clusters as ``<cov-mat>`` of their element. Reading the text back with
    :func:`parse_gama_xml` gives the same values bit for bit.

    Raises
    ------
    InputError
        The network holds something Gama XML cannot express (one line, why).
    """
    _check(net)
    obs = net.observations
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<gama-local xmlns="{NAMESPACE}">',
           '<network axes-xy="en" angles="left-handed">',
           "",
           "<!-- Written by sapgo: x east, y north, z up [m]; angles clockwise in gon; standard",
           "     deviations in mm and cc; covariances in their squares and products. -->",
           ""]
    text = net.project + (("\n\n" if net.project else "") + net.source if net.source else "")
    if text:
        esc = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        out += ["<description>", esc, "</description>", ""]
    # σ0 in Gama's units of the standard deviations, so that its weights σ0²/σ² are sapgo's.
    s0 = net.sigma0
    if net.sigma0_unit is not None:
        u = _MM if net.sigma0_unit in ("m", "cm", "mm", "km") else _CC
        s0_text = _encode(s0, (u,))
    else:
        s0_text = _fmt_m(s0)
    out += [f'<parameters sigma-apr="{s0_text}" conf-pr="0.95" tol-abs="1000" sigma-act="aposteriori" '
            'update-constrained-coordinates="no" />', "", "<points-observations>", ""]
    out += _points_xml(net)
    for cat, members, cl in _blocks(net):
        out.append("")
        if cat == "obs":
            stations = {obs[i].points[0] for i in members if obs[i].kind == "direction"}
            open_tag = f"<obs from={_attr(stations.pop())}>" if stations else "<obs>"
            out.append(open_tag)
            out += [_observation_element(obs[i], cl is None) for i in members]
            if cl is not None:
                out.append(_cov_mat(net, members, np.asarray(cl.covariance, dtype=float)))
            out.append("</obs>")
        elif cat == "height-differences":
            out.append("<height-differences>")
            out += [_observation_element(obs[i], cl is None) for i in members]
            if cl is not None:
                out.append(_cov_mat(net, members, np.asarray(cl.covariance, dtype=float)))
            out.append("</height-differences>")
        else:
            groups = _grouped(net, members, cat, cl.line if cl is not None else None)
            rows = [j for g in groups for j in g]
            if cl is not None:
                pos = {m: k for k, m in enumerate(cl.members)}
                idx = [pos[j] for j in rows]
                cov = np.asarray(cl.covariance, dtype=float)[np.ix_(idx, idx)]
            else:
                cov = np.diag([obs[j].sigma ** 2 for j in rows])
            out.append(f"<{cat}>")
            for g in groups:
                first = obs[g[0]]
                if cat == "vectors":
                    dx, dy, dz = (_fmt_m(obs[j].value) for j in g)
                    dh = (f" from_dh={_attr(_fmt_m(first.from_dh))}" if first.from_dh != 0.0 else "") + \
                         (f" to_dh={_attr(_fmt_m(first.to_dh))}" if first.to_dh != 0.0 else "")
                    out.append(f"   <vec from={_attr(first.points[0])} to={_attr(first.points[1])} "
                               f"dx={_attr(dx)} dy={_attr(dy)} dz={_attr(dz)}{dh} />")
                else:
                    vals = {obs[j].kind[-1]: _fmt_m(obs[j].value) for j in g}
                    attrs = "".join(f" {c}={_attr(vals[c])}" for c in ("x", "y", "z") if c in vals)
                    out.append(f"   <point id={_attr(first.points[0])}{attrs} />")
            out.append(_cov_mat(net, rows, cov))
            out.append(f"</{cat}>")
    out += ["", "</points-observations>", "</network>", "</gama-local>", ""]
    return "\n".join(out)


def write_gama_xml(net: KrummNetwork, path_or_file: str | Path | IO[str]) -> None:
    """Write the network as gama-local XML (:func:`gama_xml_text`).

    Parameters
    ----------
    net : KrummNetwork
    path_or_file : str, Path or text file
        A path is written atomically (:func:`sapgo.io.atomic.write_outputs`:
        the complete file or nothing); a file object is written to as is.

    Raises
    ------
    InputError
        The network cannot be expressed in Gama XML; nothing is written.
    OSError
        (:class:`sapgo.io.atomic.OutputError`) the path cannot be written.
    """
    text = gama_xml_text(net)
    if hasattr(path_or_file, "write"):
        path_or_file.write(text)
        return
    from .atomic import write_outputs
    write_outputs({Path(path_or_file): text})


def convert_krumm_to_gama_xml(source: str | Path, target: str | Path | IO[str]) -> KrummNetwork:
    """Krumm file → gama-local XML, as ``krumm2gama-local`` does in meaning
    (points with ``fix``/``adj``, ``free`` as constrained ``XY``, one ``<obs
    from>`` per station of directions, vertical angles as zenith angles,
    ``axes-xy="en" angles="left-handed"``). Returns the network read."""
    net = read_krumm(source)
    write_gama_xml(net, target)
    return net
