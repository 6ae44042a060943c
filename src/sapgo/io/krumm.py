"""Geodetic networks in the Krumm format (GNU Gama's ``krumm2gama-local`` input).

F. Krumm's *Geodetic Network Adjustment Examples* (Universität Stuttgart)
restate textbook networks (Ghilani, Wolf, Höpke, …) in a plain-text format of
``[Section]`` blocks; GNU Gama ships them as test data. This module reads such a
file into a :class:`KrummNetwork` (everything converted to SI: metres,
radians) and builds the least-squares :class:`~sapgo.lsq.Problem` from it with
the observation types of :mod:`sapgo.observations`.

The format, as read here
------------------------
Text and comments
    UTF-8. ``%`` starts a comment anywhere. ``#`` starts a comment where it
    begins a word (at the start of a line or after white space), and is an
    ordinary character inside one: GNU Gama's copies of the files use ``#``
    for citation headers and commented-out lines (``# Q R 0.1186728 …``) and
    after data (``free 1 3 5  # fixed fre --> free``), while point ids
    (``Six#Mile@1``) and text (``Aus#glei#chungs#rech#nung``) contain it.
    Blank lines mean nothing. A line starting with ``[`` opens a section; the
    header may carry units after commas: ``[Winkel,dms,s]`` = angle values in
    degrees-minutes-seconds (``45°12'34.5"``), their σ in arc-seconds.

Units
    Angle sections read ``,dms`` (σ in seconds unless a second unit follows),
    ``,gon`` (the default), ``,mgon``, ``,c``, ``,cc``, ``,deg``, ``,min``,
    ``,s``, ``,rad``, ``,mrad``; length sections ``,m`` (the default), ``,cm``,
    ``,mm``, ``,km`` (value, then σ). Any value or σ may carry its own unit
    mark, which overrides the header: ``8.9"`` (seconds), ``12'`` (minutes),
    ``2.1cc``, ``0.5mgon``, ``3mm``, ``1.2cm``; a value containing ``°`` is
    degrees-minutes-seconds in any angle section.

``[Coordinates]``
    ``id x y [H]`` or ``id H``. **x is east, y north** (GNU Gama converts with
    ``axes-xy="en"``), H (or z) up, in metres; in a network of GNSS baselines
    the three may equally be geocentric X, Y, Z. A line of two numbers is a
    height only.

``[Coordinates,Bdms,Ldms]`` and ``[Ellipsoid]`` (ellipsoidal coordinates on a map grid)
    ``[Coordinates,B<unit>,L<unit>]``, unit ``dms``, ``deg``, ``gon`` or
    ``rad`` (columns in the order of the header): ``id B L [h]``, the
    geodetic latitude B (north positive, within ±90°), longitude L (east
    positive, within ±360°: Leick writes 291°10'03.11" for 68°49'57" W) and
    the ellipsoidal height h [m]. An id ``name@n`` is the point ``name``
    (Leick's files number their points ``Six#Mile@1`` and observe
    ``Six#Mile``). The section may stand beside a plane ``[Coordinates]``,
    whose x, y are then on the same grid. ``krumm2gama-local`` reads neither
    section (its table of sections lacks them, and ``[HorizontalDistances]``:
    it cannot convert Leick's files).

    ``[Ellipsoid,unit]`` (unit of the meridian: ``dms`` or an angle unit as
    above, ``gon`` by default), one line: ``a e² λ0 k0`` — semi-major axis
    [m], first eccentricity squared (a second number above 1 is read as the
    inverse flattening 1/f instead), central meridian, scale factor — or
    ``name λ0 k0`` with a named ellipsoid (:data:`ELLIPSOIDS`: ``grs80a``,
    the collection's name for GRS 80, and ``grs80``, ``wgs84``, ``bessel``,
    ``hayford``, …; case-insensitive). Two more numbers, sapgo's extension,
    give the false easting and northing [m]; without them both are 0, the
    grid of the collection: the Leick examples' ``[Graphics]`` axes run
    from 12 000 to 36 000 m east and 4 959 000 to 4 978 000 m north, i.e. x
    is reckoned from λ0 = 291° and y from the equator, with no offset.

    The points are projected to plane coordinates x (east), y (north) by the
    **transverse Mercator** projection of that ellipsoid, λ0 and k0, through
    pyproj (PROJ's exact ``tmerc``, :attr:`KrummProjection.definition`);
    pyproj is optional (``pip install 'sapgo[crs]'``) and imported only
    here, a file with these sections being refused in one line without it.
    h becomes H. The B, L, h as written and the projection are kept as
    :attr:`KrummNetwork.geographic` and :attr:`KrummNetwork.projection`.
    Refused: ellipsoidal coordinates without ``[Ellipsoid]``, an
    ``[Ellipsoid]`` without ellipsoidal coordinates (it would change
    nothing: observations are never reduced), a 3-D network on a grid
    (slope distances and zenith angles do not live on the plane), a scale
    factor outside 0.5–1.5 and a point more than 90° of longitude from λ0
    (where the projection folds over: a wrong sign, most likely).

    **The observations are taken as grid observations, unreduced**: the
    distances and angles are those of the plane of the projection. This is
    what the collection's files hold (Leick's examples are adjusted on the
    mapping plane). In Leick's 5.6 the grid distances between the points
    as given differ from the observed by a median 0.19 m (σ 0.1–0.8 m),
    the ellipsoidal ones by a median 2.5 m (they are 1/k0 − 1 = 400 ppm
    longer); adjusted as grid observations the network keeps to the given
    points (median shift 0.26 m; 6 m with the distances reduced from the
    ellipsoid — the datum fixes no scale, so m0 cannot tell). Leick's 5.5
    gives m0/σ0 = 0.6613 with no |w| above 1.4, and the σ0 its file states,
    0.6611, is presumably Leick's own m0. The arc-to-chord corrections of
    the angles (at most 0.7" there, σ 3") would move m0/σ0 to 0.651 or
    0.673, by their sign. A file whose observations are ellipsoidal or
    mark-to-mark has to reduce them itself.

``[Datum]``
    ``fix``, ``free`` and ``dyn`` switch the mode; names follow on the same or
    later lines, separated by white space or commas. A name is a component
    letter and a point id (``xA``, ``y20``, ``z1``; ``h`` is z), or a bare
    point id: all components of that point in the network (the height in a
    height network; x, y and, with levelling, H in a plane one).

    * ``fix`` holds components at their given values.
    * ``free`` makes the named points the datum points of inner constraints
      (minimum-trace datum), see :meth:`sapgo.lsq.Problem.set_inner_constraints`;
      a datum point needs all its components.
    * ``dyn`` (weighted, "dynamic" datum): each following line is
      ``name v₁ [v₂ …]``. One value per line is a standard deviation [m]; a
      triangle or square of values is a covariance matrix [m²] of the named
      components in the order of the lines — lower triangle row-wise (row k
      has k values), upper triangle row-wise (row k has n − k + 1) or the full
      symmetric matrix. The coordinates of ``[Coordinates]`` become
      observations of kind ``"coordinate x"``, ``"coordinate y"``,
      ``"coordinate z"`` (``points = (id,)``; with a matrix, tied together by a
      :class:`KrummCluster`). A standard deviation of 0 holds the component
      fixed (the limit of infinite weight; the files that use it say "huge
      weights, equivalent to" fixing). The rows end at the next section or
      ``fix``/``free``; ``dyn`` cannot be combined with ``free``.

``[Sigma0]``
    ``value [unit]`` (or ``value`` with a unit mark) — the a priori σ0 (m, cm,
    mm, km, gon, mgon, cc, s, deg, rad; converted to SI; a bare number is kept
    as it is). It scales nothing: the weights are ``σ0²/σ²`` and the
    covariances ``σ0² N⁻¹`` do not depend on it; the computed m0 is reported in
    its unit. Without the section σ0 = 1.

Observations, one per line
    **σ may be omitted and is then that of the line above** (the first line of
    a section must give it; the same holds for a baseline's covariance).

    - ``[Distances]``: ``from to s [σ_c [σ_s]]``, horizontal distance (also in
      3-D) with ``σ² = σ_c² + s[m]·σ_s²`` — the formula printed in the format
      description and most files — unless the comment just above the header
      gives ``σ² = σ_c² + (s[km]·σ_s)²`` (σ_s in m/km, Höpke), which is then
      used; ``distance_sigma_model`` overrides.
    - ``[HorizontalDistances]``: as ``[Distances]`` with ``σ = σ_c +
      s[km]·σ_s`` (σ_s in m/km: the rule stated, and matched by the σ listed,
      in Leick's example 4).
    - ``[CorrelatedDistances]``: ``from to s c₁ … c_k``: horizontal distances
      whose covariance matrix [m²] is given row by row (lower triangle, upper
      triangle or full), one :class:`KrummCluster` per section.
    - ``[SpatialDistances]``: ``from to d [σ_c [σ_s]]`` or ``from to d σ h_i
      h_t``: slope distance with instrument and target heights [m].
    - ``[Directions]``, ``[Direction]``: ``station target r [σ]`` — one set per
      station, with one orientation unknown each (as GNU Gama does).
    - ``[Angles]``, ``[Winkel]``: ``station backsight foresight β [σ]``,
      clockwise from the backsight to the foresight.
    - ``[Azimuth]``, ``[Azimuths]``, ``[GridBearings]``: ``from to α [σ]``,
      grid bearing clockwise from grid north. An azimuth with no σ (none on
      its line or above it in the section) is **errorless** and may point only
      to a *reference point* without coordinates: it orients the angles at
      ``from`` whose backsight or foresight is that point. Such an angle ``S R
      F β`` becomes the azimuth ``S→F`` of value ``α + β`` (``S B R β``: the
      azimuth ``S→B`` of value ``α − β``) with the angle's σ — exactly, as
      the reference point enters no other observation (Krumm's traverses).
    - ``[VerticalAngles]``: ``from to e [σ [h_i h_t]]``, above the horizon;
      ``[ZenithAngles]``: ``from to z [σ [h_i h_t]]``.
    - ``[PositionAngles]``: ``station a b θ [σ]``, the spatial angle at the
      station between the 3-D sights to a and b, in [0, π].
    - ``[LevelledHeightDifferences]``: ``from to ΔH L [σ_km]`` with
      ``σ = σ_km·√(L/1 km)`` (L in metres).
    - ``[TrigonometricHeightDifferences]``: ``from to ΔH [σ [h_i h_t]]``,
      σ given directly; ``ΔH = (H_to + h_t) − (H_from + h_i)``.
    - ``[3DBaseline]``, ``[3DBasislinie]``: ``from to dx dy dz`` then three σ
      or the covariance's upper triangle row-wise (``c11 c12 c13 c22 c23
      c33``, m²): a GNSS baseline ``to − from`` on the network's axes, three
      observations of kinds ``"vector dx"``, ``"vector dy"``, ``"vector dz"``
      tied by a :class:`KrummCluster`.
    - ``[ApproximateOrientation]``: ``station o``, starting values only.

Extra unknowns
    ``[ApproximateScale]`` (one number) and ``[ApproximateAdditiveConstant]``
    (one number [m]) add a scale ``m`` and an additive constant ``c`` of the
    distances (horizontal, correlated, spatial) and levelled height
    differences as unknowns (:class:`KrummExtraUnknown`), with those
    starting values: ``m·ℓ + c·sign(ℓ) = f(x)``, see
    :mod:`sapgo.observations.calibration`.

``[Restrictions]``
    One condition ``g = 0`` per line, e.g. ``(xG-xH)^2+(yG-yH)^2-1440.6^2``:
    numbers, coordinate names (a component letter and a point id made of
    letters, digits, ``_``, ``#``, ``@``), ``+ - * / ^`` (``**`` too),
    parentheses, ``pi`` and the functions ``sqrt sin cos tan asin acos atan
    atan2 exp log``. It holds exactly at the solution (a hard constraint, see
    :mod:`sapgo.lsq._conditions`); the derivatives are exact (forward-mode
    dual numbers). Parsed by a small grammar, never evaluated as code. A point
    whose id has other characters (``Trav-01``) cannot be named; a restriction
    that reads only fixed coordinates is refused.

Sections ``[Project]``, ``[Source]``/``[Quelle]`` are kept as text,
``[Graphics]`` is ignored; any other section is refused with its line.

Errors
    Every problem names the file, line and field. All problems of a file are
    collected and reported together in one line (``"3 problems: line 12,
    field 'value': …; line 40: …"``); the :class:`~sapgo.errors.InputError`
    (its ``file:line, field`` prefix, ``line`` and ``field``) points at the
    first.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from ..errors import InputError
from .files import read_input, split_lines
from ..lsq import Condition, ObservationGroup, Problem
from ..observations import (
    approximate_orientations,
    azimuth_group,
    calibrated_group,
    coordinate_difference_group,
    coordinate_group,
    direction_group,
    height_difference_group,
    horizontal_angle_group,
    horizontal_distance_group,
    levelling_sigma,
    position_angle_group,
    slope_distance_group,
    stack_groups,
    vertical_angle_group,
)

#: Largest magnitude of any number in a network file (as written, before units).
NUMBER_LIMIT = 1e10
GON = math.pi / 200.0
ARCSEC = math.pi / (180.0 * 3600.0)
ANGLE_UNITS = {"gon": GON, "mgon": GON * 1e-3, "c": GON * 1e-2, "cc": GON * 1e-4,
               "deg": math.pi / 180.0, "min": math.pi / 180.0 / 60.0, "s": ARCSEC,
               "rad": 1.0, "mrad": 1e-3}
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "km": 1e3}
#: Unit marks written after an angle instead of a unit name.
ANGLE_MARKS = {'"': "s", "''": "s", "'": "min", "°": "deg"}

#: Observation sections: kind, whether angular, minimal dimension.
_OBSERVATION_SECTIONS = {
    "Distances": ("distance", False, 2),
    "HorizontalDistances": ("distance", False, 2),
    "CorrelatedDistances": ("distance", False, 2),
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
    "PositionAngles": ("position angle", True, 3),
    "LevelledHeightDifferences": ("height difference", False, 1),
    "TrigonometricHeightDifferences": ("trigonometric height difference", False, 1),
    "3DBaseline": ("vector", False, 3),
    "3DBasislinie": ("vector", False, 3),
}
_TEXT_SECTIONS = {"Project": "project", "Source": "source", "Quelle": "source"}
_OTHER_SECTIONS = {"Coordinates", "Datum", "Sigma0", "Graphics", "ApproximateOrientation", "ApproximateScale",
                   "ApproximateAdditiveConstant", "Restrictions", "Ellipsoid"}
#: Units of B and L in a ``[Coordinates,B…,L…]`` header.
_GEOGRAPHIC_UNITS = ("dms", "deg", "gon", "rad")

DistanceSigmaModel = Literal["auto", "linear-variance", "proportional"]

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_QUANTITY = re.compile(rf"^({_NUMBER})(.*)$")
_DMS = re.compile(r"""^([+-]?)(\d+)°(?:(\d+)')?(?:(\d+(?:\.\d*)?)")?$""")
_DMS_DASH = re.compile(r"^([+-]?)(\d+)-(\d+)-(\d+(?:\.\d*)?)$")
_HASH_COMMENT = re.compile(r"(?:^|(?<=\s))#")

#: Kinds of the observations of a GNSS baseline, by component.
VECTOR_KINDS = ("vector dx", "vector dy", "vector dz")
#: Kinds of observed coordinates (weighted datum), by component.
COORDINATE_KINDS = ("coordinate x", "coordinate y", "coordinate z")
#: Kinds a scale and additive constant act on.
CALIBRATED_KINDS = ("distance", "slope distance", "height difference")


@dataclass(frozen=True)
class KrummObservation:
    """One scalar observation, in SI units.

    Attributes
    ----------
    kind : str
        ``"distance"`` (horizontal), ``"slope distance"``, ``"direction"``,
        ``"angle"``, ``"azimuth"``, ``"vertical angle"``, ``"zenith angle"``,
        ``"position angle"``, ``"height difference"`` (levelled),
        ``"trigonometric height difference"``, ``"vector dx"``, ``"vector
        dy"``, ``"vector dz"`` (GNSS baseline components, to − from),
        ``"coordinate x"``, ``"coordinate y"``, ``"coordinate z"`` (observed
        coordinates of a weighted datum; z is the height).
    points : tuple of str
        ``(from, to)``; ``(station, backsight, foresight)`` for an angle,
        ``(station, a, b)`` for a position angle, ``(id,)`` for a coordinate.
    value : float
        Observed value [m or rad].
    sigma : float
        Its standard deviation [m or rad] (the square root of the diagonal of
        its cluster's covariance where it is in one).
    line : int
        Line of the file (from 1).
    from_dh, to_dh : float
        Instrument and target heights [m] (slope distances, vertical, zenith
        angles, trigonometric height differences).
    unit, sigma_unit : str or None
        Units the file gave the value and σ in (``"dms"``, ``"gon"``, ``"s"``,
        ``"m"``, …: the section's, or a token's own unit mark).
    note : str
        How the observation was derived, where it is not the line as written
        (an angle to a reference point turned into an azimuth).
    direction_set : int
        Of a direction: which set at its station (0, 1, …) — each set has an
        orientation unknown of its own. The Krumm format has one set per
        station; gama-local XML one per ``<obs>`` (a station observed twice,
        in two sessions, has two).
    """

    kind: str
    points: tuple[str, ...]
    value: float
    sigma: float
    line: int
    from_dh: float = 0.0
    to_dh: float = 0.0
    unit: str | None = None
    sigma_unit: str | None = None
    note: str = ""
    direction_set: int = 0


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


@dataclass(frozen=True)
class KrummCondition:
    """A restriction ``g(coordinates) = 0`` of ``[Restrictions]``.

    Attributes
    ----------
    text : str
        The expression as written.
    line : int
    names : tuple of str
        The coordinate names it reads, in order of first appearance (e.g.
        ``("xG", "xH", "yG", "yH")``).
    targets : tuple of (str, str)
        ``(point id, component)`` of each name, component ``"x"``, ``"y"`` or
        ``"z"`` (``"z"``: the height).
    """

    text: str
    line: int
    names: tuple[str, ...]
    targets: tuple[tuple[str, str], ...]
    _expression: tuple = field(default=(), repr=False, compare=False)

    def evaluate(self, values: Sequence[float] | np.ndarray) -> tuple[float, np.ndarray]:
        """Value and gradient of ``g`` at ``values`` (one per name, [m]).

        Returns
        -------
        g : float
        gradient : ndarray, shape (len(names),)
            Exact derivatives (forward-mode dual numbers).
        """
        x = np.asarray(values, dtype=float).reshape(len(self.names))
        v, g = _evaluate(self._expression, x)
        return float(v), g


@dataclass(frozen=True)
class KrummExtraUnknown:
    """An additional unknown of the network (``[ApproximateScale]``,
    ``[ApproximateAdditiveConstant]``).

    Attributes
    ----------
    name : {"scale", "additive constant"}
    value : float
        Starting value: the scale (dimensionless) or the constant [m].
    line : int
    kinds : tuple of str
        Observation kinds it acts on, as ``m·ℓ + c·sign(ℓ) = f(x)``
        (:mod:`sapgo.observations.calibration`).
    """

    name: str
    value: float
    line: int
    kinds: tuple[str, ...] = CALIBRATED_KINDS


#: Named ellipsoids of ``[Ellipsoid]``: lower-case name → (a [m], 1/f, what it is).
#: ``grs80a`` is the name the collection's files use (commented out beside
#: the explicit ``6378137.000 0.00669438002``); the others are GNU Gama's ids
#: of the common ellipsoids (``krumm2gama-local`` itself reads no ellipsoid).
ELLIPSOIDS: dict[str, tuple[float, float, str]] = {
    "grs80": (6378137.0, 298.257222101, "GRS 80"),
    "grs80a": (6378137.0, 298.257222101, "GRS 80"),
    "wgs84": (6378137.0, 298.257223563, "WGS 84"),
    "wgs72": (6378135.0, 298.26, "WGS 72"),
    "grs67": (6378160.0, 298.247167427, "GRS 67"),
    "bessel": (6377397.155, 299.1528128, "Bessel 1841"),
    "hayford": (6378388.0, 297.0, "Hayford 1909 (International 1924)"),
    "international": (6378388.0, 297.0, "International 1924 (Hayford 1909)"),
    "krassovski": (6378245.0, 298.3, "Krassovski 1940"),
    # Defined by a and b = 6356583.8 m; 1/f = a / (a − b).
    "clarke1866": (6378206.4, 6378206.4 / (6378206.4 - 6356583.8), "Clarke 1866"),
    "airy": (6377563.396, 299.3249646, "Airy 1830"),
}
#: Bounds on a transverse Mercator scale factor: a typing error (9996 for
#: 0.9996) is refused rather than shrinking the network.
_SCALE_FACTOR_RANGE = (0.5, 1.5)


@dataclass(frozen=True)
class KrummProjection:
    """The transverse Mercator grid of ``[Ellipsoid]``: ellipsoidal
    coordinates B, L become plane coordinates x (east), y (north).

    Attributes
    ----------
    ellipsoid : str
        The name as written (``"grs80a"``), or ``""`` where a and e² (or 1/f)
        were given.
    a : float
        Semi-major axis [m].
    e2 : float
        First eccentricity squared, ``e² = f (2 − f)``.
    inverse_flattening : float
        1/f (``inf`` for a sphere).
    central_meridian : float
        λ0 [rad], as written (291° stays 291°; it is the meridian of 291° − 360°).
    scale_factor : float
        k0 on the central meridian (0.9996 in UTM).
    false_easting, false_northing : float
        x0, y0 [m] added to the grid coordinates (0 and 0 unless the line
        gives them: the grid of the Leick examples, whose ``[Graphics]`` axes
        run from 12 000 m east and 4 959 000 m north).
    line : int
        Line of the file (from 1).
    given : {"es", "rf"}
        Which of e² and 1/f the definition passes on as written (the other
        is derived): ``"es"`` for an explicit e², ``"rf"`` for an explicit
        1/f or a named ellipsoid.
    """

    ellipsoid: str
    a: float
    e2: float
    inverse_flattening: float
    central_meridian: float
    scale_factor: float
    false_easting: float = 0.0
    false_northing: float = 0.0
    line: int = 0
    given: Literal["es", "rf"] = "rf"

    @property
    def definition(self) -> str:
        """The PROJ definition handed to :meth:`pyproj.CRS.from_proj4`
        (``+proj=tmerc +a=… +rf=…|+es=… +lon_0=… +k_0=… +x_0=… +y_0=…``,
        λ0 in degrees in (−180°, 180°]). PROJ's default transverse Mercator
        is the exact series of Poder/Engsager (sub-millimetre within
        thousands of kilometres of the central meridian)."""
        lon0 = math.degrees(self.central_meridian)
        # Undo the round trip through radians (291° → 290.99999999999994°): 1e-12° is 0.1 µm.
        lon0 = round(lon0 - 360.0 * math.ceil((lon0 - 180.0) / 360.0), 12) + 0.0
        shape = f"+es={self.e2!r}" if self.given == "es" else f"+rf={self.inverse_flattening!r}"
        return (f"+proj=tmerc +a={self.a!r} {shape} +lon_0={lon0!r} +lat_0=0 +k_0={self.scale_factor!r} "
                f"+x_0={self.false_easting!r} +y_0={self.false_northing!r} +units=m +no_defs")

    def _transformer(self, inverse: bool = False):
        import pyproj  # optional (sapgo[crs]); only networks with ellipsoidal coordinates need it

        grid = pyproj.CRS.from_proj4(self.definition)
        # The grid's own geographic CRS: the same ellipsoid, so no datum shift.
        pair = (grid, grid.geodetic_crs) if inverse else (grid.geodetic_crs, grid)
        return pyproj.Transformer.from_crs(*pair, always_xy=True)

    def to_grid(self, latitude: np.ndarray | float, longitude: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Grid coordinates x (east), y (north) [m] of B, L [rad].

        Raises
        ------
        ImportError
            Without pyproj (``pip install 'sapgo[crs]'``).
        pyproj.exceptions.ProjError
            Where PROJ cannot project a point.
        """
        x, y = self._transformer().transform(np.asarray(longitude, dtype=float), np.asarray(latitude, dtype=float),
                                             radians=True, errcheck=True)
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_geographic(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """B, L [rad] of grid coordinates x (east), y (north) [m]; L in
        (−π, π]. The inverse of :meth:`to_grid`; needs pyproj as it does."""
        lon, lat = self._transformer(inverse=True).transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                                                             radians=True, errcheck=True)
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)


@dataclass(frozen=True)
class KrummGeographicPoint:
    """A point of ``[Coordinates,B…,L…]`` as the file gave it.

    Attributes
    ----------
    latitude : float
        Ellipsoidal (geodetic) latitude B [rad], north positive.
    longitude : float
        Ellipsoidal longitude L [rad], east positive, as written (291°10'03"
        stays 291°10'03", the meridian of −68°49'57").
    height : float
        Ellipsoidal height h [m]; NaN where not given.
    line : int
        Line of the file (from 1).
    label : str
        What followed ``@`` in the id as written (``"1"`` of
        ``Six#Mile@1``: Leick's point number), or ``""``.
    """

    latitude: float
    longitude: float
    height: float
    line: int
    label: str = ""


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
        height network) named after ``fix`` (and ``dyn`` with σ = 0) and
        ``free`` in ``[Datum]``.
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
        distances, observed coordinates of a weighted datum with a covariance
        matrix); observations in no cluster are uncorrelated.
    conditions : list of KrummCondition
        Restrictions (conditions between unknowns), in the order of the file.
    extra_unknowns : list of KrummExtraUnknown
        Additional unknowns (scale and additive constant of distances).
    projection : KrummProjection or None
        The transverse Mercator grid of ``[Ellipsoid]`` that turned the
        points of ``[Coordinates,B…,L…]`` into :attr:`coordinates`; None
        without ellipsoidal coordinates.
    geographic : dict of str to KrummGeographicPoint
        B, L (and h) of each point of ``[Coordinates,B…,L…]``, by id, as the
        file gave them; the grid x, y of these points are in
        :attr:`coordinates` (and their h, where given, as H).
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
    conditions: list[KrummCondition] = field(default_factory=list)
    extra_unknowns: list[KrummExtraUnknown] = field(default_factory=list)
    projection: KrummProjection | None = None
    geographic: dict[str, KrummGeographicPoint] = field(default_factory=dict)

    @property
    def components(self) -> tuple[str, ...]:
        """Names of the point components in the problem: ``("H",)``,
        ``("x", "y")``, ``("x", "y", "z")``, or ``("x", "y", "H")`` for a plane
        network with levelling."""
        if self.dimension == 1:
            return ("H",)
        if self.dimension == 3:
            return ("x", "y", "z")
        if any(o.kind in _HEIGHT for o in self.observations):
            return ("x", "y", "H")
        return ("x", "y")

    def kinds(self) -> set[str]:
        return {o.kind for o in self.observations}


# -- restrictions: a small expression language --------------------------------------

_EXPR_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
                         r"|(?P<name>[A-Za-z_][A-Za-z0-9_#@]*)|(?P<op>\*\*|[-+*/^(),]))")
_FUNCTIONS = {"sqrt": 1, "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "exp": 1, "log": 1,
              "atan2": 2}


class _ExpressionError(ValueError):
    def __init__(self, message: str, column: int) -> None:
        super().__init__(message)
        self.column = column


def _parse_expression(text: str) -> tuple[tuple, list[str]]:
    """AST of an expression and its variable names (order of first appearance).

    Grammar (``^`` binds tighter than a sign and associates to the right)::

        expr   := term (("+" | "-") term)*
        term   := unary (("*" | "/") unary)*
        unary  := ("+" | "-") unary | power
        power  := atom (("^" | "**") unary)?
        atom   := number | "pi" | name | function "(" expr ["," expr] ")" | "(" expr ")"
    """
    tokens: list[tuple[str, str, int]] = []
    pos = 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _EXPR_TOKEN.match(text, pos)
        if not m:
            col = pos + len(text[pos:]) - len(text[pos:].lstrip())
            raise _ExpressionError(f"unexpected character {text[col]!r} (allowed: numbers, coordinate names, "
                                   "+ - * / ^ ( ) and the functions " + " ".join(_FUNCTIONS) + ")", col + 1)
        kind = m.lastgroup or "op"
        tokens.append((kind, m.group(kind), m.start(kind) + 1))
        pos = m.end()
    names: list[str] = []
    i = 0

    def peek() -> tuple[str, str, int]:
        return tokens[i] if i < len(tokens) else ("end", "", len(text) + 1)

    def take() -> tuple[str, str, int]:
        nonlocal i
        t = peek()
        i += 1
        return t

    def expect(op: str) -> None:
        k, v, c = take()
        if v != op:
            raise _ExpressionError(f"expected {op!r}, found {v!r}" if k != "end" else f"expected {op!r} at the end",
                                   c)

    def expr() -> tuple:
        node = term()
        while peek()[1] in ("+", "-"):
            op = take()[1]
            node = ("add" if op == "+" else "sub", node, term())
        return node

    def term() -> tuple:
        node = unary()
        while peek()[1] in ("*", "/"):
            op = take()[1]
            node = ("mul" if op == "*" else "div", node, unary())
        return node

    def unary() -> tuple:
        if peek()[1] in ("+", "-"):
            op = take()[1]
            inner = unary()
            return ("neg", inner) if op == "-" else inner
        return power()

    def power() -> tuple:
        base = atom()
        if peek()[1] in ("^", "**"):
            take()
            return ("pow", base, unary())
        return base

    def atom() -> tuple:
        k, v, c = take()
        if k == "num":
            return ("num", float(v))
        if k == "name":
            if v in _FUNCTIONS:
                expect("(")
                args = [expr()]
                while peek()[1] == ",":
                    take()
                    args.append(expr())
                expect(")")
                if len(args) != _FUNCTIONS[v]:
                    raise _ExpressionError(f"{v}() takes {_FUNCTIONS[v]} argument(s), got {len(args)}", c)
                return ("call", v, tuple(args))
            if v == "pi":
                return ("num", math.pi)
            if v not in names:
                names.append(v)
            return ("var", names.index(v))
        if v == "(":
            node = expr()
            expect(")")
            return node
        if k == "end":
            raise _ExpressionError("the expression ends too early", c)
        raise _ExpressionError(f"unexpected {v!r}", c)

    if not tokens:
        raise _ExpressionError("empty expression", 1)
    tree = expr()
    k, v, c = peek()
    if k != "end":
        raise _ExpressionError(f"unexpected {v!r} after a complete expression", c)
    if not names:
        raise _ExpressionError("the restriction names no coordinate", 1)
    return tree, names


def _evaluate(node: tuple, x: np.ndarray) -> tuple[float, np.ndarray]:
    """Value and gradient (forward-mode dual numbers) of an expression tree."""
    op = node[0]
    if op == "num":
        return node[1], np.zeros(x.size)
    if op == "var":
        g = np.zeros(x.size)
        g[node[1]] = 1.0
        return float(x[node[1]]), g
    if op == "neg":
        v, g = _evaluate(node[1], x)
        return -v, -g
    if op == "call":
        args = [_evaluate(a, x) for a in node[2]]
        (a, da) = args[0]
        name = node[1]
        with np.errstate(all="ignore"):
            if name == "atan2":
                (b, db) = args[1]
                r2 = a * a + b * b
                return math.atan2(a, b), (b * da - a * db) / r2
            f, d = {
                "sqrt": lambda: (math.sqrt(a) if a >= 0 else math.nan, 0.5 / math.sqrt(a) if a > 0 else math.nan),
                "sin": lambda: (math.sin(a), math.cos(a)),
                "cos": lambda: (math.cos(a), -math.sin(a)),
                "tan": lambda: (math.tan(a), 1.0 / math.cos(a) ** 2),
                "asin": lambda: (math.asin(a), 1.0 / math.sqrt(1 - a * a)) if abs(a) < 1 else (math.nan, math.nan),
                "acos": lambda: (math.acos(a), -1.0 / math.sqrt(1 - a * a)) if abs(a) < 1 else (math.nan, math.nan),
                "atan": lambda: (math.atan(a), 1.0 / (1 + a * a)),
                "exp": lambda: (math.exp(a), math.exp(a)) if a < 709 else (math.inf, math.inf),
                "log": lambda: (math.log(a), 1.0 / a) if a > 0 else (math.nan, math.nan),
            }[name]()
            return f, d * da
    (a, da), (b, db) = _evaluate(node[1], x), _evaluate(node[2], x)
    with np.errstate(all="ignore"):
        if op == "add":
            return a + b, da + db
        if op == "sub":
            return a - b, da - db
        if op == "mul":
            return a * b, b * da + a * db
        if op == "div":
            return (a / b if b != 0 else math.nan), (da * b - a * db) / (b * b)
        v = _pow(a, b)
        if not np.any(db):
            # A constant exponent needs no logarithm of the base (which may be negative).
            return v, (0.0 if b == 0 else b * _pow(a, b - 1)) * da
        return v, (v * (db * math.log(a) + b * da / a) if a > 0 else np.full(x.size, math.nan))


def _pow(a: float, b: float) -> float:
    """``a ** b`` as a real number; NaN where it is not one (or overflows)."""
    try:
        return math.pow(a, b)
    except (ValueError, OverflowError, ZeroDivisionError):
        return math.nan


# -- reading ---------------------------------------------------------------------

@dataclass
class _Raw:
    """An observation line before the checks that need the whole file."""
    kind: str
    points: tuple[str, ...]
    value: float
    sigma: float
    line: int
    fields: tuple[str, ...]
    section: str
    from_dh: float = 0.0
    to_dh: float = 0.0
    unit: str | None = None
    sigma_unit: str | None = None
    note: str = ""


class _Reader:
    def __init__(self, path: str, distance_sigma_model: DistanceSigmaModel) -> None:
        self.path = path
        self.net = KrummNetwork(path=path)
        self.coords: dict[str, tuple[list[float], int]] = {}
        #: Ids of refused coordinate sections: known, but without plane coordinates.
        self.opaque: set[str] = set()
        #: Ids whose coordinate line was refused.
        self.broken: set[str] = set()
        self.dist_model = distance_sigma_model
        self.dims: list[int] = []
        self.problems: list[tuple[int | None, str | None, str]] = []
        self.observation_problem = False
        self.raws: list[_Raw] = []
        self.baselines: list[tuple[tuple[int, int, int], np.ndarray, int]] = []
        self.correlated: dict[int, list[tuple[int, list[float], int]]] = {}
        self.datum_names: list[tuple[str, str, int]] = []          # (mode, name, line)
        self.dyn_rows: list[tuple[str, list[float], int]] = []
        self.ref_azimuths: dict[tuple[str, str], tuple[float, int, str]] = {}
        self.restrictions: list[tuple[str, int, tuple, list[str]]] = []
        self.extra: dict[str, KrummExtraUnknown] = {}
        self.dyn_declared: int = 0
        #: Points of [Coordinates,B…,L…], and the headers (line, text) of those sections.
        self.geo_points: dict[str, KrummGeographicPoint] = {}
        self.geo_headers: list[tuple[int, str]] = []
        #: [Ellipsoid]: its header (line, text), and whether it or its line was refused.
        self.ellipsoid_header: tuple[int, str] | None = None
        self.ellipsoid_failed = False
        self.geo_refused = False
        self.projection: KrummProjection | None = None

    # -- primitives -------------------------------------------------------------
    def error(self, message: str, line: int | None, field_: str | None = None) -> InputError:
        return InputError(message, file=self.path, line=line, field=field_)

    def note(self, exc: InputError) -> None:
        self.problems.append((exc.line, exc.field, exc.reason))

    def quantity(self, token: str, line: int, what: str, units: dict[str, float], default: str,
                 marks: dict[str, str] | None = None) -> tuple[float, str]:
        """A number with an optional unit mark (``3mm``, ``8.9"``), in SI, and
        the unit it was given in."""
        m = _QUANTITY.match(token)
        if not m:
            raise self.error(f"{token!r} is not a number", line, what)
        num, suffix = m.groups()
        v = float(num)
        if not math.isfinite(v):
            raise self.error(f"{token!r} is not a finite number", line, what)
        if abs(v) > NUMBER_LIMIT:
            raise self.error(f"{token!r} is beyond ±{NUMBER_LIMIT:g}, the largest value a network file may hold",
                             line, what)
        unit = (marks or {}).get(suffix, suffix) if suffix else default
        if unit not in units:
            raise self.error(f"{token!r} is not a number (or a number with a unit mark, one of "
                             f"{', '.join(sorted(units))}{', ' + ' '.join(marks) if marks else ''})", line, what)
        return v * units[unit], unit

    def number(self, token: str, line: int, what: str) -> float:
        """A plain number (no unit mark)."""
        if not re.fullmatch(_NUMBER, token):
            raise self.error(f"{token!r} is not a number", line, what)
        v = float(token)
        if not math.isfinite(v):
            raise self.error(f"{token!r} is not a finite number", line, what)
        if abs(v) > NUMBER_LIMIT:
            # No survey quantity comes near (10⁷ km in metres, a σ² of 100 km squared);
            # beyond, squares and sums overflow.
            raise self.error(f"{token!r} is beyond ±{NUMBER_LIMIT:g}, the largest value a network file may hold",
                             line, what)
        return v

    def length(self, token: str, line: int, what: str, default: str = "m") -> tuple[float, str]:
        return self.quantity(token, line, what, LENGTH_UNITS, default)

    def angle(self, token: str, unit: str, line: int, what: str) -> tuple[float, str]:
        if "°" in token or (unit == "dms" and _DMS_DASH.match(token)):
            m = _DMS.match(token) or _DMS_DASH.match(token)
            if not m:
                raise self.error(f"{token!r} is not an angle in degrees, minutes, seconds "
                                 "(expected e.g. 45°12'34.5\")", line, what)
            sign, d, mi, s = m.groups()
            mi_v, s_v = float(mi or 0), float(s or 0)
            if mi_v >= 60 or s_v >= 60:
                raise self.error(f"{token!r}: minutes and seconds must be below 60", line, what)
            if float(d) > NUMBER_LIMIT:
                raise self.error(f"{token!r} is beyond ±{NUMBER_LIMIT:g}°, the largest value a network file may "
                                 "hold", line, what)
            v = (float(d) + mi_v / 60.0 + s_v / 3600.0) * math.pi / 180.0
            return (-v if sign == "-" else v), "dms"
        m = _QUANTITY.match(token)
        if unit == "dms" and not (m and m.group(2)):
            raise self.error(f"{token!r} is not an angle in degrees, minutes, seconds "
                             "(expected e.g. 45°12'34.5\")", line, what)
        return self.quantity(token, line, what, ANGLE_UNITS, unit, ANGLE_MARKS)

    def sigma_of(self, token: str, state: dict, line: int, what: str, allow_zero: bool = False) -> tuple[float, str]:
        if state["angular"]:
            v, u = self.quantity(token, line, what, ANGLE_UNITS, state["sunit"], ANGLE_MARKS)
        else:
            v, u = self.length(token, line, what, state["sunit"])
        if not (v > 0 or (allow_zero and v == 0)):
            raise self.error(f"standard deviation must be {'non-negative' if allow_zero else 'positive'}, "
                             f"got {token}", line, what)
        return v, u

    # -- the file ---------------------------------------------------------------
    def read(self, text: str) -> KrummNetwork:
        section: str | None = None
        state: dict = {}
        comments: list[str] = []
        text_lines: dict[str, list[str]] = {"project": [], "source": []}
        for lineno, raw in enumerate(split_lines(text), start=1):
            cuts = [i for i in (raw.find("%"),) if i >= 0]
            h = _HASH_COMMENT.search(raw)
            if h:
                cuts.append(h.start())
            cut = min(cuts, default=len(raw))
            line, comment = raw[:cut].strip(), raw[cut + 1:]
            if not line:
                if cut < len(raw):
                    comments.append(comment)
                continue
            try:
                if line.startswith("["):
                    section, state = None, {"skip": True}
                    section, state = self.header(line, lineno, comments)
                    comments = []
                    continue
                comments = []
                if section is None:
                    if state.get("skip"):
                        continue
                    raise self.error("data before the first [Section] header", lineno)
                tokens = line.split()
                if section in _TEXT_SECTIONS:
                    text_lines[_TEXT_SECTIONS[section]].append(line)
                elif section == "Graphics":
                    continue
                elif section == "Coordinates":
                    if state.get("geographic"):
                        self.geographic_point(tokens, lineno, state)
                    else:
                        self.coordinate(tokens, lineno, state)
                elif section == "Ellipsoid":
                    self.ellipsoid(tokens, lineno, state)
                elif section == "Datum":
                    self.datum(line, lineno, state)
                elif section == "Sigma0":
                    self.sigma0(tokens, lineno)
                elif section == "ApproximateOrientation":
                    if len(tokens) != 2:
                        raise self.error(f"expected 'station orientation', got {len(tokens)} fields", lineno)
                    self.net.orientations[tokens[0]] = self.angle(tokens[1], state["unit"], lineno,
                                                                  "orientation")[0]
                elif section in ("ApproximateScale", "ApproximateAdditiveConstant"):
                    self.extra_unknown(section, tokens, lineno, state)
                elif section == "Restrictions":
                    self.restriction(line, lineno)
                else:
                    try:
                        self.observation(section, state, tokens, lineno)
                    except InputError:
                        self.observation_problem = True
                        raise
            except InputError as exc:
                self.note(exc)
        self.net.project = "\n".join(text_lines["project"])
        self.net.source = "\n".join(text_lines["source"])
        self.finish()
        if self.problems:
            raise self.combined()
        return self.net

    def combined(self) -> InputError:
        probs = sorted(self.problems, key=lambda p: (p[0] is None, p[0] or 0))
        if len(probs) == 1:
            line, fld, msg = probs[0]
            return InputError(msg, file=self.path, line=line, field=fld)

        def one(p: tuple[int | None, str | None, str]) -> str:
            where = ", ".join(([f"line {p[0]}"] if p[0] is not None else [])
                              + ([f"field '{p[1]}'"] if p[1] is not None else []))
            return f"{where}: {p[2]}" if where else p[2]
        limit = 12
        text = "; ".join(one(p) for p in probs[:limit])
        if len(probs) > limit:
            text += f"; … and {len(probs) - limit} more"
        # The usual "file:line, field" prefix points at the first problem.
        return InputError(f"{len(probs)} problems: {text}", file=self.path, line=probs[0][0], field=probs[0][1])

    # -- sections -------------------------------------------------------------
    def header(self, line: str, lineno: int, comments: list[str]) -> tuple[str | None, dict]:
        if not line.endswith("]"):
            raise self.error(f"section header {line!r} does not end with ']'", lineno)
        parts = [p.strip() for p in line[1:-1].split(",")]
        name, units = parts[0], parts[1:]
        state: dict = {"name": name, "sigma": None, "sigma_s": 0.0, "header_line": lineno, "cov": None}
        if name == "Coordinates" and units:
            state["geographic"] = True
            try:
                state["columns"] = self.geographic_columns(units, line[1:-1], lineno)
            except InputError as exc:
                # Noted, not raised: the section is still read, its ids remembered (as known
                # but without coordinates), so that every observation of them is not refused again.
                self.note(exc)
                state["opaque"] = self.geo_refused = True
                return name, state
            self.geo_headers.append((lineno, line[1:-1]))
            return name, state
        if name == "Ellipsoid":
            if self.ellipsoid_header is not None:
                self.ellipsoid_failed = True
                raise self.error(f"a second [Ellipsoid] section (first on line {self.ellipsoid_header[0]}); a "
                                 "network has one projection", lineno)
            self.ellipsoid_header = (lineno, line[1:-1])
            if len(units) > 1:
                self.ellipsoid_failed = True
                raise self.error(f"section [{line[1:-1]}]: at most one unit (of the central meridian), got {units}",
                                 lineno)
            state["unit"] = units[0] if units else "gon"
            if state["unit"] != "dms":
                try:
                    self.angle_unit(state["unit"], lineno)
                except InputError:
                    self.ellipsoid_failed = True
                    raise
            return name, state
        if name in _TEXT_SECTIONS or name in ("Coordinates", "Datum", "Sigma0", "Graphics", "Restrictions",
                                              "ApproximateScale"):
            if units:
                self.note(self.error(f"section [{name}] takes no units", lineno))
                return None, {"skip": True}
            if name == "Datum":
                self.net.datum_line = lineno
                state["mode"] = None
            return name, state
        if name in ("ApproximateOrientation", "ApproximateAdditiveConstant"):
            if name == "ApproximateOrientation":
                state["unit"] = units[0] if units else "gon"
                if state["unit"] != "dms":
                    self.angle_unit(state["unit"], lineno)
            else:
                state["unit"] = units[0] if units else "m"
                if state["unit"] not in LENGTH_UNITS:
                    raise self.error(f"unknown length unit {state['unit']!r} (expected one of "
                                     f"{sorted(LENGTH_UNITS)})", lineno)
            return name, state
        if name not in _OBSERVATION_SECTIONS:
            supported = ", ".join(f"[{s}]" for s in [*_OBSERVATION_SECTIONS, *_TEXT_SECTIONS, *_OTHER_SECTIONS])
            self.observation_problem = True
            self.note(self.error(f"section [{name}] is not supported (supported: {supported})", lineno))
            return None, {"skip": True}
        kind, angular, dim = _OBSERVATION_SECTIONS[name]
        state["kind"], state["angular"] = kind, angular
        try:
            if len(units) > 2:
                raise self.error(f"at most two units (value, sigma) in a section header, got {units}", lineno)
            if angular:
                unit = units[0] if units else "gon"
                if unit != "dms":
                    self.angle_unit(unit, lineno)
                sunit = units[1] if len(units) > 1 else ("s" if unit == "dms" else unit)
                self.angle_unit(sunit, lineno)
                state["unit"], state["sunit"] = unit, sunit
            else:
                unit = units[0] if units else "m"
                sunit = units[1] if len(units) > 1 else unit
                for u in (unit, sunit):
                    if u not in LENGTH_UNITS:
                        raise self.error(f"unknown length unit {u!r} (expected one of {sorted(LENGTH_UNITS)})",
                                         lineno)
                state["unit"], state["sunit"] = unit, sunit
        except InputError:
            self.observation_problem = True
            raise
        self.dims.append(dim)
        if name == "HorizontalDistances":
            state["model"] = "linear-sum"
        elif kind in ("distance", "slope distance"):
            model = self.dist_model
            if model == "auto":
                text = re.sub(r"\s+", "", " ".join(comments))
                model = "proportional" if "(s[km]*sigma_s)^2" in text else "linear-variance"
            state["model"] = model
        if name == "CorrelatedDistances":
            state["correlated"] = True
            self.correlated[lineno] = []
        return name, state

    def angle_unit(self, unit: str, lineno: int) -> float:
        if unit not in ANGLE_UNITS:
            raise self.error(f"unknown angle unit {unit!r} (expected dms or one of {sorted(ANGLE_UNITS)})", lineno)
        return ANGLE_UNITS[unit]

    def geographic_columns(self, units: list[str], header: str, lineno: int) -> tuple[tuple[str, str], ...]:
        """``(("B", unit), ("L", unit))`` in the order of a ``[Coordinates,B…,L…]`` header."""
        expected = (f"[Coordinates,B<unit>,L<unit>] (ellipsoidal latitude and longitude, unit one of "
                    f"{', '.join(_GEOGRAPHIC_UNITS)}, e.g. [Coordinates,Bdms,Ldms]); plane coordinates take no units")
        cols = tuple((u[:1], u[1:]) for u in units)
        if len(cols) != 2 or {c for c, _ in cols} != {"B", "L"}:
            raise self.error(f"section [{header}]: expected {expected}", lineno)
        for c, u in cols:
            if u not in _GEOGRAPHIC_UNITS:
                raise self.error(f"section [{header}]: unknown unit {u!r} of {c} (expected {c}dms, {c}deg, {c}gon "
                                 f"or {c}rad)", lineno)
        return cols

    def geographic_point(self, tokens: list[str], lineno: int, state: dict) -> None:
        """``id B L [h]`` of ``[Coordinates,B…,L…]`` (columns as in the header)."""
        if state.get("opaque"):
            # The header was refused; the ids are remembered so that the
            # observations of these points do not each raise another error.
            self.opaque.update({tokens[0], tokens[0].rpartition("@")[0] or tokens[0]})
            return
        cols = state["columns"]
        name, at, label = tokens[0].rpartition("@")
        # Leick's files write id@number (Six#Mile@1) and observe the point as Six#Mile.
        pid, label = (name, label) if at and name and label else (tokens[0], "")
        if pid in self.coords:
            raise self.error(f"point {pid!r} listed twice (first on line {self.coords[pid][1]})", lineno, "id")
        try:
            if len(tokens) not in (3, 4):
                raise self.error(f"expected 'id {cols[0][0]} {cols[1][0]} [h]' (h: ellipsoidal height [m]), got "
                                 f"{len(tokens)} fields", lineno)
            values: dict[str, float] = {}
            for (c, unit), tok in zip(cols, tokens[1:3]):
                v = self.angle(tok, unit, lineno, c)[0]
                limit = 90.0 if c == "B" else 360.0
                if not abs(v) <= math.radians(limit):
                    raise self.error(f"{tok!r}: {'a latitude' if c == 'B' else 'a longitude'} lies within "
                                     f"±{limit:g}°", lineno, c)
                values[c] = v
            h = self.length(tokens[3], lineno, "h")[0] if len(tokens) == 4 else math.nan
        except InputError:
            # Known, so that its observations raise no further errors.
            self.coords[pid] = ([math.nan] * 3, lineno)
            self.broken.add(pid)
            raise
        self.geo_points[pid] = KrummGeographicPoint(values["B"], values["L"], h, lineno, label)
        self.coords[pid] = ([math.nan, math.nan, h], lineno)   # x, y from the projection (finish)

    def ellipsoid(self, tokens: list[str], lineno: int, state: dict) -> None:
        """``a e²|1/f λ0 k0 [x0 y0]`` or ``name λ0 k0 [x0 y0]`` of ``[Ellipsoid]``."""
        try:
            self.projection = self.projection_of(tokens, lineno, state["unit"])
        except InputError:
            self.ellipsoid_failed = True
            raise

    def projection_of(self, tokens: list[str], lineno: int, unit: str) -> KrummProjection:
        if self.projection is not None or self.ellipsoid_failed:
            raise self.error("[Ellipsoid] has one line (the ellipsoid, central meridian and scale factor); this "
                             "is a second", lineno)
        explicit = bool(re.fullmatch(_NUMBER, tokens[0]))
        shape = ["a", "e2"] if explicit else ["ellipsoid"]
        names = [*shape, "central_meridian", "scale_factor", "false_easting", "false_northing"]
        need = len(shape) + 2
        usage = (f"expected '{' '.join(names[:need])} [false_easting false_northing]' "
                 f"({'e2: first eccentricity squared below 1, or 1/f above 1' if explicit else 'or a e2'})")
        if len(tokens) < need or len(tokens) == need + 1:
            missing = names[len(tokens)]
            raise self.error(f"[Ellipsoid]: {usage}; the {missing} is missing", lineno, missing)
        if len(tokens) > need + 2:
            raise self.error(f"[Ellipsoid]: {usage}, got {len(tokens)} fields", lineno)
        if explicit:
            a = self.length(tokens[0], lineno, "a")[0]
            second = self.number(tokens[1], lineno, "e2")
            if not a > 0:
                raise self.error(f"the semi-major axis must be positive, got {tokens[0]}", lineno, "a")
            if 0 <= second < 1:
                e2, rf, given = second, (math.inf if second == 0 else 1.0 / (1.0 - math.sqrt(1.0 - second))), "es"
            elif second > 1:
                rf, given = second, "rf"
                e2 = (2.0 - 1.0 / rf) / rf
            else:
                raise self.error(f"{tokens[1]!r} is neither a first eccentricity squared (0 ≤ e² < 1) nor an "
                                 "inverse flattening (1/f > 1)", lineno, "e2")
            label = ""
        else:
            key = tokens[0].lower()
            if key not in ELLIPSOIDS:
                raise self.error(f"unknown ellipsoid {tokens[0]!r} (known: {', '.join(ELLIPSOIDS)}; or give a and "
                                 "e²)", lineno, "ellipsoid")
            a, rf, _ = ELLIPSOIDS[key]
            e2, given, label = (2.0 - 1.0 / rf) / rf, "rf", tokens[0]
        k = len(shape)
        lon0 = self.angle(tokens[k], unit, lineno, "central_meridian")[0]
        if not abs(lon0) <= 2.0 * math.pi:
            raise self.error(f"{tokens[k]!r}: a meridian lies within ±360°", lineno, "central_meridian")
        k0 = self.number(tokens[k + 1], lineno, "scale_factor")
        lo, hi = _SCALE_FACTOR_RANGE
        if not lo < k0 < hi:
            raise self.error(f"scale factor {tokens[k + 1]} is not that of a transverse Mercator grid (between {lo:g} "
                             f"and {hi:g}; 0.9996 in UTM)", lineno, "scale_factor")
        x0, y0 = ((self.length(tokens[k + 2], lineno, "false_easting")[0],
                   self.length(tokens[k + 3], lineno, "false_northing")[0]) if len(tokens) == need + 2 else (0.0, 0.0))
        return KrummProjection(label, a, e2, rf, lon0, k0, x0, y0, lineno, given)

    def coordinate(self, tokens: list[str], lineno: int, state: dict) -> None:
        if len(tokens) not in (2, 3, 4):
            raise self.error(f"expected 'id x y [H]' or 'id H', got {len(tokens)} fields", lineno)
        pid = tokens[0]
        if pid in self.coords:
            raise self.error(f"point {pid!r} listed twice (first on line {self.coords[pid][1]})", lineno, "id")
        names = {2: ["H"], 3: ["x", "y"], 4: ["x", "y", "H"]}[len(tokens)]
        try:
            vals = [self.length(t, lineno, nm)[0] for t, nm in zip(tokens[1:], names)]
        except InputError:
            # Known, so that its observations raise no further errors.
            self.coords[pid] = ([math.nan] * 3, lineno)
            self.broken.add(pid)
            raise
        xyz = [math.nan] * 3
        if len(tokens) == 2:
            xyz[2] = vals[0]
        else:
            xyz[:len(vals)] = vals
        self.coords[pid] = (xyz, lineno)

    def datum(self, line: str, lineno: int, state: dict) -> None:
        tokens = [t for t in re.split(r"[\s,]+", line) if t]
        if state["mode"] == "dyn" and tokens[0] not in ("fix", "free", "dyn"):
            self.dyn_row(tokens, lineno)
            return
        for k, t in enumerate(tokens):
            if t in ("fix", "free", "dyn"):
                state["mode"] = t
                if t == "dyn":
                    self.dyn_declared = self.dyn_declared or lineno
                    if tokens[k + 1:]:
                        self.dyn_row(tokens[k + 1:], lineno)
                    return
                continue
            if state["mode"] is None:
                raise self.error(f"{t!r}: expected 'fix', 'free' or 'dyn' before the coordinate names", lineno)
            self.datum_names.append((state["mode"], t, lineno))

    def dyn_row(self, tokens: list[str], lineno: int) -> None:
        if len(tokens) < 2:
            raise self.error(f"dyn: expected 'name value [value …]' (a standard deviation [m] or a row of the "
                             f"covariance matrix [m²]), got {len(tokens)} field(s)", lineno)
        vals = []
        for k, t in enumerate(tokens[1:], start=1):
            v = self.number(t, lineno, "covariance" if len(tokens) > 2 else "sigma")
            vals.append(v)
        self.dyn_rows.append((tokens[0], vals, lineno))

    def sigma0(self, tokens: list[str], lineno: int) -> None:
        if len(tokens) not in (1, 2):
            raise self.error(f"expected 'value [unit]', got {len(tokens)} fields", lineno)
        units = {"": 1.0, **LENGTH_UNITS, **ANGLE_UNITS}
        if len(tokens) == 2:
            v = self.number(tokens[0], lineno, "sigma0")
            u = tokens[1]
            if u not in units:
                raise self.error(f"unknown unit {u!r} of sigma0", lineno, "unit")
            v *= units[u]
        else:
            v, u = self.quantity(tokens[0], lineno, "sigma0", units, "", ANGLE_MARKS)
        if not v > 0:
            raise self.error(f"standard deviation must be positive, got {' '.join(tokens)}", lineno, "sigma0")
        self.net.sigma0 = v
        self.net.sigma0_unit = u or None

    def extra_unknown(self, section: str, tokens: list[str], lineno: int, state: dict) -> None:
        name = "scale" if section == "ApproximateScale" else "additive constant"
        if len(tokens) != 1:
            raise self.error(f"[{section}]: expected one number, got {len(tokens)} fields", lineno)
        if name in self.extra:
            raise self.error(f"[{section}] given twice (first on line {self.extra[name].line})", lineno)
        if name == "scale":
            v = self.number(tokens[0], lineno, "scale")
            if not v > 0:
                raise self.error(f"a scale must be positive, got {tokens[0]}", lineno, "scale")
        else:
            v = self.length(tokens[0], lineno, "constant", state["unit"])[0]
        self.extra[name] = KrummExtraUnknown(name, v, lineno)

    def restriction(self, line: str, lineno: int) -> None:
        try:
            tree, names = _parse_expression(line)
        except _ExpressionError as exc:
            raise self.error(f"restriction {line!r}: {exc} (column {exc.column})", lineno, "expression") from None
        self.restrictions.append((line, lineno, tree, names))

    # -- observation lines ------------------------------------------------------
    def observation(self, section: str, state: dict, tokens: list[str], lineno: int) -> None:
        kind = state["kind"]
        if state.get("correlated"):
            return self.correlated_distance(state, tokens, lineno)
        if kind == "vector":
            return self.baseline(state, tokens, lineno)
        npts = 3 if kind in ("angle", "position angle") else 2
        fields = {"angle": ["station", "backsight", "foresight", "value", "sigma"],
                  "position angle": ["station", "first", "second", "value", "sigma"],
                  "distance": ["from", "to", "value", "sigma_c", "sigma_s"],
                  "height difference": ["from", "to", "value", "length", "sigma_km"]}.get(
            kind, ["from", "to", "value", "sigma", "from_dh", "to_dh"])
        allowed = {"angle": (4, 5), "position angle": (4, 5), "distance": (3, 4, 5), "height difference": (4, 5),
                   "direction": (3, 4), "azimuth": (3, 4), "slope distance": (3, 4, 5, 6)}.get(kind, (3, 4, 6))
        if len(tokens) not in allowed:
            raise self.error(f"[{section}]: expected {' '.join(fields[:max(allowed)])} "
                             f"({' or '.join(map(str, allowed))} fields), got {len(tokens)}", lineno)
        pts = tuple(tokens[:npts])
        if len(set(pts)) != npts:
            raise self.error(f"the same point twice in {' '.join(pts)}", lineno, fields[1])
        vtok = tokens[npts]
        if state["angular"]:
            value, unit = self.angle(vtok, state["unit"], lineno, "value")
        else:
            value, unit = self.length(vtok, lineno, "value", state["unit"])
        rest = tokens[npts + 1:]
        from_dh = to_dh = 0.0
        length = 0.0
        if kind == "height difference":
            length = self.length(rest[0], lineno, "length", state["unit"])[0]
            if not length > 0:
                raise self.error(f"levelling line length must be positive, got {rest[0]}", lineno, "length")
            rest = rest[1:]
        sig_fields = fields[npts + 1:] if kind != "height difference" else ["sigma_km"]
        if kind == "slope distance" and len(rest) == 2:
            sig_fields = ["sigma_c", "sigma_s"]
        if rest:
            state["sigma"], state["sigma_unit"] = self.sigma_of(rest[0], state, lineno, sig_fields[0])
            state["sigma_s"] = 0.0
            if kind in ("distance", "slope distance") and len(rest) == 2:
                s = self.length(rest[1], lineno, "sigma_s", state["sunit"])[0]
                if s < 0:
                    raise self.error(f"sigma_s must not be negative, got {rest[1]}", lineno, "sigma_s")
                state["sigma_s"] = s
            elif len(rest) == 3:
                from_dh = self.length(rest[1], lineno, "from_dh")[0]
                to_dh = self.length(rest[2], lineno, "to_dh")[0]
        if state["sigma"] is None:
            if kind == "azimuth":
                # No σ yet: an errorless azimuth to a reference point (checked at the end).
                key = (pts[0], pts[1])
                if key in self.ref_azimuths:
                    raise self.error(f"a second errorless azimuth {pts[0]}→{pts[1]} (first on line "
                                     f"{self.ref_azimuths[key][1]})", lineno, "to")
                self.ref_azimuths[key] = (value, lineno, vtok)
                return
            raise self.error(f"no standard deviation on the first line of [{section}] (line "
                             f"{state['header_line']}); later lines may omit it", lineno, sig_fields[0])
        sigma = state["sigma"]
        if kind in ("distance", "slope distance") and state["sigma_s"] > 0:
            ss = state["sigma_s"]
            if state["model"] == "linear-sum":
                sigma = sigma + value / 1000.0 * ss
            elif state["model"] == "linear-variance":
                sigma = math.sqrt(sigma ** 2 + value * ss ** 2)
            else:
                sigma = math.sqrt(sigma ** 2 + (value / 1000.0 * ss) ** 2)
        elif kind == "height difference":
            sigma = float(levelling_sigma(sigma, length))
        if kind in ("distance", "slope distance") and not value > 0:
            raise self.error(f"a distance must be positive, got {vtok}", lineno, "value")
        if kind == "position angle" and not 0 <= value <= math.pi:
            raise self.error(f"a position angle lies between 0 and 180°, got {vtok}", lineno, "value")
        self.raws.append(_Raw(kind, pts, value, sigma, lineno, tuple(fields[:npts]), section, from_dh, to_dh,
                              unit, state.get("sigma_unit")))

    def baseline(self, state: dict, tokens: list[str], lineno: int) -> None:
        if len(tokens) not in (5, 8, 11):
            raise self.error(f"[{state['name']}]: expected 'from to dx dy dz' and three standard deviations or the "
                             "upper triangle of the covariance (c11 c12 c13 c22 c23 c33) (5, 8 or 11 fields), "
                             f"got {len(tokens)}", lineno)
        pts = (tokens[0], tokens[1])
        if pts[0] == pts[1]:
            raise self.error(f"the same point twice in {' '.join(pts)}", lineno, "to")
        vals = [self.length(t, lineno, f, state["unit"]) for t, f in zip(tokens[2:5], ("dx", "dy", "dz"))]
        f2 = LENGTH_UNITS[state["sunit"]] ** 2
        rest = tokens[5:]
        if len(rest) == 3:
            sig = [self.sigma_of(t, state, lineno, f)[0] for t, f in zip(rest, ("sigma_dx", "sigma_dy", "sigma_dz"))]
            state["cov"] = np.diag(np.square(sig))
        elif len(rest) == 6:
            c = [self.number(t, lineno, "covariance") * f2 for t in rest]
            cov = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
            self.check_covariance(cov, lineno, "the baseline covariance")
            state["cov"] = cov
        elif state["cov"] is None:
            raise self.error(f"no covariance on the first line of [{state['name']}] (line {state['header_line']}); "
                             "later lines may omit it", lineno, "covariance")
        cov = state["cov"]
        first = len(self.raws)
        for k in range(3):
            self.raws.append(_Raw(VECTOR_KINDS[k], pts, vals[k][0], math.sqrt(cov[k, k]), lineno, ("from", "to"),
                                  state["name"], unit=vals[k][1], sigma_unit=state["sunit"]))
        self.baselines.append(((first, first + 1, first + 2), cov.copy(), lineno))

    def correlated_distance(self, state: dict, tokens: list[str], lineno: int) -> None:
        if len(tokens) < 4:
            raise self.error("[CorrelatedDistances]: expected 'from to s' and the distance's row of the covariance "
                             f"matrix [m²], got {len(tokens)} fields", lineno)
        pts = (tokens[0], tokens[1])
        if pts[0] == pts[1]:
            raise self.error(f"the same point twice in {' '.join(pts)}", lineno, "to")
        value, unit = self.length(tokens[2], lineno, "value", state["unit"])
        if not value > 0:
            raise self.error(f"a distance must be positive, got {tokens[2]}", lineno, "value")
        f2 = LENGTH_UNITS[state["sunit"]] ** 2
        row = [self.number(t, lineno, "covariance") * f2 for t in tokens[3:]]
        self.raws.append(_Raw("distance", pts, value, math.nan, lineno, ("from", "to"), "CorrelatedDistances",
                              unit=unit, sigma_unit=state["sunit"]))
        self.correlated[state["header_line"]].append((len(self.raws) - 1, row, lineno))

    def check_covariance(self, cov: np.ndarray, line: int, what: str, field_: str = "covariance") -> None:
        if not np.all(np.isfinite(cov)):
            raise self.error(f"{what} has non-finite entries", line, field_)
        if np.any(np.diag(cov) <= 0):
            raise self.error(f"{what} has a variance that is not positive", line, field_)
        eig = np.linalg.eigvalsh(cov)
        if not eig.min() > 1e-12 * eig.max():
            raise self.error(f"{what} is not positive definite (smallest eigenvalue {eig.min():.3g})", line, field_)

    def matrix(self, rows: list[list[float]], lines: list[int], what: str) -> np.ndarray:
        """A covariance matrix from its rows: lower triangle, upper triangle or full."""
        n = len(rows)
        lens = [len(r) for r in rows]
        A = np.zeros((n, n))
        if all(ln == k + 1 for k, ln in enumerate(lens)):
            for k, r in enumerate(rows):
                A[k, :k + 1] = r
            A = np.tril(A) + np.tril(A, -1).T
        elif all(ln == n - k for k, ln in enumerate(lens)):
            for k, r in enumerate(rows):
                A[k, k:] = r
            A = np.triu(A) + np.triu(A, 1).T
        elif all(ln == n for ln in lens):
            A = np.array(rows, dtype=float)
            scale = float(np.abs(np.diag(A)).max(initial=0.0))
            bad = np.argwhere(np.abs(A - A.T) > 1e-12 * scale)
            if bad.size:
                i, j = bad[0]
                raise self.error(f"{what} is not symmetric (entry {i + 1},{j + 1} = {A[i, j]:g}, "
                                 f"entry {j + 1},{i + 1} = {A[j, i]:g})", lines[max(i, j)], "covariance")
        else:
            raise self.error(f"{what}: rows of {lens} values fit no covariance matrix of {n} rows (lower triangle: "
                             f"1, 2, …, {n}; upper triangle: {n}, …, 1; full: {n} each)", lines[0], "covariance")
        self.check_covariance(A, lines[0], what)
        return A

    # -- the checks that need the whole file ---------------------------------------
    def finish(self) -> None:
        net = self.net
        net.dimension = max(self.dims, default=0)
        self.project()
        if not self.coords and not self.opaque:
            self.problems.append((None, None, "no [Coordinates] section (or it is empty)"))
        if not self.raws and not self.dyn_rows and not self.observation_problem and not self.ref_azimuths:
            self.problems.append((None, None, "no observations"))
        net.ids = list(self.coords)
        net.coordinates = (np.array([self.coords[p][0] for p in net.ids], dtype=float) if net.ids
                           else np.zeros((0, 3)))
        self.resolve_reference_azimuths()
        unknown_points = False
        for r in self.raws:
            for p, f in zip(r.points, r.fields):
                if p not in self.coords and p not in self.opaque:
                    self.note(self.error(f"point {p!r} is not in [Coordinates]", r.line, f))
                    unknown_points = True
                    break
            unknown_points |= any(p not in self.coords for p in r.points)
        if self.opaque:
            return  # the coordinates were refused: nothing below could be checked
        net.observations = [KrummObservation(r.kind, r.points, r.value, r.sigma, r.line, r.from_dh, r.to_dh,
                                             r.unit, r.sigma_unit, r.note) for r in self.raws]
        for members, cov, line in self.baselines:
            net.clusters.append(KrummCluster(members, cov, line))
        self.correlated_clusters()
        self.resolve_datum()
        self.resolve_restrictions()
        net.extra_unknowns = [self.extra[k] for k in ("scale", "additive constant") if k in self.extra]
        if net.extra_unknowns and not any(o.kind in CALIBRATED_KINDS for o in net.observations):
            e = net.extra_unknowns[0]
            self.note(self.error(f"a {e.name} of distances and height differences is estimated, but the network "
                                 "observes neither", e.line))
        if not unknown_points:
            self.check_components()

    def project(self) -> None:
        """Grid x, y of the points of ``[Coordinates,B…,L…]`` by the projection
        of ``[Ellipsoid]``; where that cannot be done, one problem, and the
        points become known ids without coordinates."""
        net = self.net
        if not self.geo_headers:
            if self.ellipsoid_header is not None and not self.ellipsoid_failed and not self.geo_refused:
                line, header = self.ellipsoid_header
                self.note(self.error(f"section [{header}] without ellipsoidal coordinates is not supported: it "
                                     "defines the grid of [Coordinates,B…,L…] (e.g. [Coordinates,Bdms,Ldms]), and "
                                     "the file has none (observations are taken on the plane of the coordinates as "
                                     "they stand; sapgo reduces none to a grid)", line))
            return
        line, header = self.geo_headers[0]
        reason = None
        if self.projection is None:
            if not self.ellipsoid_failed:
                reason = (f"section [{header}]: ellipsoidal coordinates need an [Ellipsoid] section (the ellipsoid, "
                          "central meridian and scale factor of the transverse Mercator grid they are projected to)")
        elif net.dimension == 3:
            reason = (f"section [{header}]: ellipsoidal coordinates are projected to a transverse Mercator grid, a "
                      "plane: a 3-D network (slope distances, vertical or zenith angles, baselines, position angles) "
                      "cannot be adjusted on it")
        else:
            try:
                import pyproj  # noqa: F401 -- optional (sapgo[crs]), only for these sections
            except ImportError:
                reason = (f"section [{header}]: projecting ellipsoidal coordinates to the grid of [Ellipsoid] needs "
                          "pyproj, which is not installed (pip install 'sapgo[crs]')")
        if reason is not None or self.projection is None:
            if reason is not None:
                self.note(self.error(reason, line))
            for pid in self.geo_points:
                del self.coords[pid]
                self.opaque.add(pid)
            return
        proj = self.projection
        ids, pts = [], []
        for pid, g in self.geo_points.items():
            dl = math.remainder(g.longitude - proj.central_meridian, 2.0 * math.pi)
            if abs(dl) > 0.5 * math.pi:
                # PROJ would return coordinates: from the far side of the fold, no map of the point.
                self.note(self.error(f"point {pid!r} lies {math.degrees(abs(dl)):.1f}° of longitude from the central "
                                     f"meridian of [Ellipsoid] (line {proj.line}); the transverse Mercator grid "
                                     "ends at 90° (is the sign of L or of the meridian wrong?)", g.line, "L"))
                self.broken.add(pid)
                continue
            ids.append(pid)
            pts.append(g)
        from pyproj.exceptions import ProjError
        x = y = np.zeros(0)
        try:
            if pts:
                x, y = proj.to_grid(np.array([g.latitude for g in pts]), np.array([g.longitude for g in pts]))
            ok = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(y)))
        except ProjError:
            ok = False
        if not ok:
            # Point by point, to name those PROJ cannot project.
            x, y = np.full(len(pts), math.nan), np.full(len(pts), math.nan)
            for k, g in enumerate(pts):
                why = "the grid coordinates are not finite"
                try:
                    xk, yk = proj.to_grid(g.latitude, g.longitude)
                    x[k], y[k] = float(xk), float(yk)
                except ProjError as exc:
                    why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                if not (math.isfinite(x[k]) and math.isfinite(y[k])):
                    self.note(self.error(f"point {ids[k]!r} cannot be projected to the grid of [Ellipsoid] (line "
                                         f"{proj.line}): {why}", g.line, "L"))
        for k, pid in enumerate(ids):
            if math.isfinite(x[k]) and math.isfinite(y[k]):
                self.coords[pid][0][:2] = [float(x[k]), float(y[k])]
            else:
                self.broken.add(pid)
        net.projection = proj
        net.geographic = dict(self.geo_points)

    def resolve_reference_azimuths(self) -> None:
        """Angles to reference points become azimuths (see the module text)."""
        for r in self.raws:
            if r.kind == "direction" and (r.points[0], r.points[1]) in self.ref_azimuths:
                self.note(self.error(f"a direction to the reference point {r.points[1]!r} (errorless azimuth on "
                                     f"line {self.ref_azimuths[r.points[:2]][1]}) is not supported; observe it as an "
                                     "angle", r.line, "target"))
                r.fields = ()
            if r.kind != "angle":
                continue
            s, b, f = r.points
            rb, rf = (s, b) in self.ref_azimuths, (s, f) in self.ref_azimuths
            if rb and rf:
                self.note(self.error(f"both sights of the angle {s}-{b}-{f} go to reference points", r.line, "value"))
                r.fields = ()
                continue
            if not (rb or rf):
                continue
            ref = b if rb else f
            if ref in self.coords:
                continue  # reported with the azimuth below
            alpha, aline, atok = self.ref_azimuths[(s, ref)]
            value = alpha + r.value if rb else alpha - r.value
            r.note = (f"angle {s}-{b}-{f} (line {r.line}) to the reference point {ref}, oriented by the errorless "
                      f"azimuth {s}→{ref} = {atok} (line {aline})")
            r.kind, r.value = "azimuth", value % (2.0 * math.pi)
            r.points, r.fields = ((s, f), ("station", "foresight")) if rb else ((s, b), ("station", "backsight"))
        for (s, t), (alpha, line, tok) in self.ref_azimuths.items():
            if t in self.coords:
                self.note(self.error(f"no standard deviation for the azimuth {s}→{t}: an azimuth without one is "
                                     "errorless, and only orients angles to a reference point without coordinates; "
                                     f"{t!r} has coordinates", line, "sigma"))
            elif s not in self.coords and s not in self.opaque:
                self.note(self.error(f"point {s!r} is not in [Coordinates]", line, "from"))

    def correlated_clusters(self) -> None:
        net = self.net
        for header, rows in self.correlated.items():
            if not rows:
                continue
            try:
                cov = self.matrix([r for _, r, _ in rows], [ln for _, _, ln in rows],
                                  f"the covariance of [CorrelatedDistances] (line {header})")
            except InputError as exc:
                self.note(exc)
                continue
            idx = tuple(i for i, _, _ in rows)
            for k, i in enumerate(idx):
                o = net.observations[i]
                net.observations[i] = KrummObservation(o.kind, o.points, o.value, math.sqrt(cov[k, k]), o.line,
                                                       o.from_dh, o.to_dh, o.unit, o.sigma_unit, o.note)
            net.clusters.append(KrummCluster(idx, cov, rows[0][2]))

    def name_of(self, name: str, line: int, what: str) -> list[tuple[str, str]]:
        """(point, component) pairs a datum or restriction name stands for."""
        comps = self.net.components
        letters = ["z" if c == "H" else c for c in comps]
        as_comp = len(name) > 1 and name[0] in "xyzhXYZH" and name[1:] in self.coords
        as_point = name in self.coords
        if as_comp and as_point:
            raise self.error(f"{name!r} is ambiguous: a point, and component {name[0]} of point {name[1:]!r}",
                             line, name)
        if as_point:
            return [(name, c) for c in letters]
        if as_comp:
            c = {"h": "z"}.get(name[0].lower(), name[0].lower())
            if c not in letters:
                raise self.error(f"component {c} of point {name[1:]!r} does not exist in this "
                                 f"{self.net.dimension}-D network", line, what)
            return [(name[1:], c)]
        raise self.error(f"{name!r} names no point of [Coordinates] (expected e.g. xA, yA, or a point id)",
                         line, name)

    def resolve_datum(self) -> None:
        net = self.net
        seen: dict[tuple[str, str], tuple[str, int]] = {}
        for mode, name, line in self.datum_names:
            try:
                pairs = self.name_of(name, line, "Datum")
            except InputError as exc:
                self.note(exc)
                continue
            for p, c in pairs:
                if (p, c) in seen and seen[(p, c)][0] != mode:
                    self.note(self.error(f"{c}{p} is both {seen[(p, c)][0]} (line {seen[(p, c)][1]}) and {mode}",
                                         line, name))
                seen.setdefault((p, c), (mode, line))
                (net.fixed if mode == "fix" else net.free).setdefault(p, set()).add(c)
        if not self.dyn_rows:
            if self.dyn_declared:
                self.note(self.error("dyn is followed by no coordinate rows ('name sigma' or rows of a covariance "
                                     "matrix)", self.dyn_declared, "dyn"))
            return
        if net.free:
            self.note(self.error("a weighted (dyn) datum cannot be combined with free datum points",
                                 self.dyn_rows[0][2], "dyn"))
            return
        rows: list[tuple[str, str, list[float], int]] = []
        complete = True
        for name, vals, line in self.dyn_rows:
            try:
                pairs = self.name_of(name, line, "Datum")
            except InputError as exc:
                self.note(exc)
                complete = False
                continue
            if len(pairs) > 1 and len(vals) > 1:
                self.note(self.error(f"dyn: a covariance row must name one component (e.g. x{name}, y{name}), "
                                     f"not the point {name!r}", line, name))
                complete = False
                continue
            for p, c in pairs:
                if (p, c) in seen:
                    self.note(self.error(f"{c}{p} is both {seen[(p, c)][0]} (line {seen[(p, c)][1]}) and dyn",
                                         line, name))
                    complete = False
                    continue
                seen[(p, c)] = ("dyn", line)
                rows.append((p, c, vals, line))
        if not complete:
            return
        col = {"x": 0, "y": 1, "z": 2}
        if all(len(v) == 1 for _, _, v, _ in rows):
            for p, c, (s,), line in rows:
                if s < 0:
                    self.note(self.error(f"dyn: standard deviation must not be negative, got {s:g}", line, "sigma"))
                elif s == 0:
                    net.fixed.setdefault(p, set()).add(c)
                else:
                    value = self.coords[p][0][col[c]]
                    net.observations.append(KrummObservation(f"coordinate {c}", (p,), value, s, line,
                                                             unit="m", sigma_unit="m"))
            return
        try:
            cov = self.matrix([v for _, _, v, _ in rows], [ln for _, _, _, ln in rows],
                              "the covariance matrix of the dyn datum")
        except InputError as exc:
            self.note(exc)
            return
        first = len(net.observations)
        for k, (p, c, _, line) in enumerate(rows):
            value = self.coords[p][0][col[c]]
            net.observations.append(KrummObservation(f"coordinate {c}", (p,), value, math.sqrt(cov[k, k]), line,
                                                     unit="m", sigma_unit="m"))
        net.clusters.append(KrummCluster(tuple(range(first, first + len(rows))), cov, rows[0][3]))

    def resolve_restrictions(self) -> None:
        for text, line, tree, names in self.restrictions:
            targets = []
            for nm in names:
                try:
                    pairs = self.name_of(nm, line, "expression")
                except InputError as exc:
                    self.note(self.error(f"restriction {text!r}: {exc.reason}", line, "expression"))
                    break
                if len(pairs) != 1 or nm in self.coords:
                    self.note(self.error(f"restriction {text!r}: {nm!r} is a point, not a coordinate (write "
                                         f"x{nm}, y{nm}, …)", line, "expression"))
                    break
                targets.append(pairs[0])
            else:
                self.net.conditions.append(KrummCondition(text, line, tuple(names), tuple(targets), tree))

    def check_components(self) -> None:
        net = self.net
        comps = net.components
        col = {"x": 0, "y": 1, "z": 2, "H": 2}
        needed = observed_components(net)
        for i, p in enumerate(net.ids):
            xyz, line = self.coords[p]
            if p in self.broken:
                continue
            for k, c in enumerate(comps):
                if needed[i, k] and math.isnan(xyz[col[c]]):
                    self.note(self.error(f"point {p!r} needs component {c} in this {net.dimension}-D network",
                                         line, c))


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
        Naming file, line and field; every problem of the file in one message.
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

#: Names of the groups built for the uncorrelated observations of each kind.
GROUP_NAMES = {"distance": "distances", "slope distance": "slope distances", "direction": "directions",
               "angle": "angles", "azimuth": "azimuths", "vertical angle": "vertical angles",
               "zenith angle": "zenith angles", "height difference": "height differences",
               "position angle": "position angles",
               "trigonometric height difference": "trigonometric height differences",
               "coordinate x": "observed coordinates x", "coordinate y": "observed coordinates y",
               "coordinate z": "observed coordinates z",
               "vector dx": "coordinate differences dx", "vector dy": "coordinate differences dy",
               "vector dz": "coordinate differences dz"}
#: Names of the groups of clusters, by the kinds of their members.
CLUSTER_GROUP_NAMES = {"vector": "baselines", "coordinate": "correlated coordinates",
                       "distance": "correlated distances"}


_HORIZONTAL = {"distance", "direction", "angle", "azimuth"}
_SPATIAL = {"slope distance", "vertical angle", "zenith angle", "position angle"}
_HEIGHT = {"height difference", "trigonometric height difference"}


def _letter_index(components: tuple[str, ...]) -> dict[str, int]:
    """Position of components x, y, z (z: the height) in a point block."""
    out = {c: i for i, c in enumerate(components) if c in ("x", "y", "z")}
    if "H" in components:
        out["z"] = components.index("H")
    return out


def observed_components(network: KrummNetwork) -> np.ndarray:
    """Which point components some observation or restriction depends on,
    shape (n_points, len(components)): x, y for horizontal observations, all
    three for slope distances, vertical, zenith and position angles, the height
    for levelled and trigonometric height differences, the component of an
    observed coordinate or of a baseline component, and the coordinates named
    in a restriction. The others are not unknowns of the problem."""
    comps = network.components
    pos = {p: i for i, p in enumerate(network.ids)}
    li = _letter_index(comps)
    out = np.zeros((len(network.ids), len(comps)), dtype=bool)
    hk = li.get("z", len(comps) - 1)
    for o in network.observations:
        rows = [pos[p] for p in o.points]
        if o.kind in _HORIZONTAL:
            out[rows, 0] = out[rows, 1] = True
        elif o.kind in _SPATIAL:
            out[rows, :3] = True
        elif o.kind in _HEIGHT:
            out[rows, hk] = True
        elif o.kind in VECTOR_KINDS or o.kind in COORDINATE_KINDS:
            letter = o.kind[-1]
            if letter in li:
                out[rows, li[letter]] = True
    for cond in network.conditions:
        for p, c in cond.targets:
            if c in li:
                out[pos[p], li[c]] = True
    return out


def datum_defect(network: KrummNetwork) -> dict:
    """The similarity transformations a free network's observations leave
    undetermined, as keyword arguments of :meth:`Problem.set_inner_constraints`.

    Translations always (none with observed coordinates, which leave no
    defect at all: ``dyn`` and ``free`` are not combined); in 2-D the rotation
    unless an azimuth is observed and the scale unless a distance is; in 3-D
    the rotation about Z unless an azimuth or a baseline is, those about X and
    Y unless something refers to the vertical (horizontal distances, angles,
    directions, vertical or zenith angles, height differences) or a baseline
    is observed, the scale unless a length is observed (distances, height
    differences, baselines). An estimated scale of the distances makes their
    lengths no scale. The solver checks the result against the rank of the
    normal equations.
    """
    kinds = network.kinds()
    lengths = {"distance", "slope distance", "height difference", "trigonometric height difference"}
    if any(e.name == "scale" for e in network.extra_unknowns):
        lengths -= set(CALIBRATED_KINDS)
    baselines = bool(kinds & set(VECTOR_KINDS))
    scale = not (kinds & lengths) and not baselines
    if network.dimension == 1:
        return {"translation": True, "rotation": False, "scale": scale and bool(kinds & _HEIGHT)}
    if network.dimension == 2:
        return {"translation": (0, 1), "rotation": "azimuth" not in kinds, "scale": scale}
    vertical = baselines or kinds & {"distance", "angle", "direction", "vertical angle", "zenith angle",
                                     "height difference", "trigonometric height difference"}
    about_z = "azimuth" not in kinds and not baselines
    rot = tuple(a for a, keep in ((0, not vertical), (1, not vertical), (2, about_z)) if keep)
    return {"translation": True, "rotation": rot or False, "scale": scale}


def _label(o: KrummObservation) -> str:
    if o.kind in COORDINATE_KINDS:
        return f"{o.kind[-1]}{o.points[0]}"
    return ("-" if o.kind in ("angle", "position angle") else "→").join(o.points)


def orientation_id(station: str, direction_set: int = 0) -> str:
    """Label of a direction set's orientation unknown: the station, and for a
    station's second and later sets ``"station (set 2)"``, …"""
    return station if direction_set == 0 else f"{station} (set {direction_set + 1})"


def krumm_problem(network: KrummNetwork) -> Problem:
    """The least-squares problem of a network.

    Parameter sets: ``"points"`` (one block per point of ``[Coordinates]``,
    components :attr:`KrummNetwork.components`, ids as in the file; the
    ``fix`` components of ``[Datum]`` and the components no observation
    depends on (:func:`observed_components`) are held fixed); with directions,
    ``"orientations"`` (one block per direction set — per station in the
    Krumm format; ids by :func:`orientation_id` — component ``"o"`` [rad],
    initial values from ``[ApproximateOrientation]`` or from the approximate
    coordinates); with extra unknowns, ``"calibration"`` (blocks ``"scale"``
    and/or ``"additive constant"`` [m], component ``"value"``).

    Groups: the uncorrelated observations of each kind in one group, named as
    in :data:`GROUP_NAMES`; the clusters with members of the same kinds in
    one group of multi-component members with their full covariance, named as
    in :data:`CLUSTER_GROUP_NAMES` (``"baselines"``: members ``dx, dy, dz``).
    Member ids end in ``"(line N)"``. Restrictions are hard conditions
    (:meth:`Problem.add_condition`, named ``"restriction (line N)"``). With
    ``free`` in ``[Datum]`` the free points are the datum points of inner
    constraints (minimum trace; the defect from :func:`datum_defect`).
    """
    net = network
    comps = net.components
    col = {"H": 2, "x": 0, "y": 1, "z": 2}
    li = _letter_index(comps)
    pos = {p: i for i, p in enumerate(net.ids)}
    values = net.coordinates[:, [col[c] for c in comps]].copy()
    letter = {"x": "x", "y": "y", "z": "z", "H": "z"}
    fixed = np.array([[letter[c] in net.fixed.get(p, set()) for c in comps] for p in net.ids], dtype=bool)
    fixed = fixed.reshape(len(net.ids), len(comps)) | ~observed_components(net)
    values = np.where(np.isnan(values), 0.0, values)
    problem = Problem(sigma0=net.sigma0)
    problem.add_parameters("points", values, ids=net.ids, components=comps, fixed=fixed)
    hcomp = li.get("z", len(comps) - 1)

    obs = net.observations
    directions = [o for o in obs if o.kind == "direction"]
    # One orientation unknown per direction set: (station, set).
    sets = list(dict.fromkeys((o.points[0], o.direction_set) for o in directions))
    spos = {s: k for k, s in enumerate(sets)}
    if directions:
        idx = np.array([pos[o.points[0]] for o in directions]), np.array([pos[o.points[1]] for o in directions])
        o0 = approximate_orientations(values, idx[0], idx[1],
                                      np.array([spos[o.points[0], o.direction_set] for o in directions]),
                                      np.array([o.value for o in directions]), len(sets))
        for (st, k_set), k in spos.items():
            if k_set == 0 and st in net.orientations:
                o0[k, 0] = net.orientations[st]
        problem.add_parameters("orientations", o0, ids=[orientation_id(st, k_set) for st, k_set in sets],
                               components=("o",))
    extra = {e.name: k for k, e in enumerate(net.extra_unknowns)}
    if extra:
        problem.add_parameters("calibration", np.array([[e.value] for e in net.extra_unknowns]),
                               ids=[e.name for e in net.extra_unknowns], components=("value",))

    def scalar_group(kind: str, members: list[KrummObservation], name: str, ids: list[str]) -> ObservationGroup:
        idx = [np.array([pos[o.points[k]] for o in members], dtype=np.intp) for k in range(len(members[0].points))]
        val = np.array([o.value for o in members])
        sig = np.array([o.sigma for o in members])
        fdh = np.array([o.from_dh for o in members])
        tdh = np.array([o.to_dh for o in members])
        if kind == "distance":
            g = horizontal_distance_group(idx[0], idx[1], val, sig, name=name, ids=ids)
        elif kind == "slope distance":
            g = slope_distance_group(idx[0], idx[1], val, sig, from_dh=fdh, to_dh=tdh, name=name, ids=ids)
        elif kind == "azimuth":
            g = azimuth_group(idx[0], idx[1], val, sig, name=name, ids=ids)
        elif kind == "angle":
            g = horizontal_angle_group(idx[0], idx[1], idx[2], val, sig, name=name, ids=ids)
        elif kind == "position angle":
            g = position_angle_group(idx[0], idx[1], idx[2], val, sig, name=name, ids=ids)
        elif kind in ("vertical angle", "zenith angle"):
            g = vertical_angle_group(idx[0], idx[1], val, sig, zenith=kind == "zenith angle",
                                     from_dh=fdh, to_dh=tdh, name=name, ids=ids)
        elif kind == "height difference":
            g = height_difference_group(idx[0], idx[1], val, sig, component=hcomp, name=name, ids=ids)
        elif kind == "trigonometric height difference":
            # (H_to + h_t) − (H_from + h_i) observed: the marks' difference is ℓ + h_i − h_t.
            g = height_difference_group(idx[0], idx[1], val + fdh - tdh, sig, component=hcomp, name=name, ids=ids)
        elif kind in VECTOR_KINDS:
            g = coordinate_difference_group(idx[0], idx[1], li[kind[-1]], val, sig, name=name, ids=ids)
        elif kind in COORDINATE_KINDS:
            g = coordinate_group(idx[0], li[kind[-1]], val, sig, name=name, ids=ids)
        elif kind == "direction":
            kset = np.array([spos[o.points[0], o.direction_set] for o in members], dtype=np.intp)
            g = direction_group(idx[0], idx[1], kset, val, sig, name=name, ids=ids)
        else:  # pragma: no cover - the reader makes no other kinds
            raise ValueError(f"unknown observation kind {kind!r}")
        if extra and kind in CALIBRATED_KINDS:
            sign = np.sign(val) if kind == "height difference" else 1.0
            g = calibrated_group(g, scale=("calibration", extra["scale"]) if "scale" in extra else None,
                                 constant=(("calibration", extra["additive constant"])
                                           if "additive constant" in extra else None), sign=sign)
        return g

    in_cluster = {i for c in net.clusters for i in c.members}
    by_kind: dict[str, list[KrummObservation]] = {}
    for i, o in enumerate(obs):
        if i not in in_cluster:
            by_kind.setdefault(o.kind, []).append(o)
    for kind, members in by_kind.items():
        ids = [f"{_label(o)} (line {o.line})" for o in members]
        problem.add_observations(scalar_group(kind, members, GROUP_NAMES[kind], ids))

    by_signature: dict[tuple[str, ...], list[KrummCluster]] = {}
    for c in net.clusters:
        by_signature.setdefault(tuple(obs[i].kind for i in c.members), []).append(c)
    used_names = {g.name for g in problem.groups}
    for signature, clusters in by_signature.items():
        family = {k.split()[0] for k in signature}
        base = CLUSTER_GROUP_NAMES.get(family.pop(), "correlated observations") if len(family) == 1 \
            else "correlated observations"
        name, k = base, 2
        while name in used_names:
            name, k = f"{base} {k}", k + 1
        used_names.add(name)
        ids = [(f"{'→'.join(obs[c.members[0]].points)}" if signature == VECTOR_KINDS
                else ", ".join(_label(obs[i]) for i in c.members)) + f" (line {c.line})" for c in clusters]
        parts = [scalar_group(kind, [obs[c.members[j]] for c in clusters], f"{name} [{j}]", ids)
                 for j, kind in enumerate(signature)]
        comps_ = (("dx", "dy", "dz") if signature == VECTOR_KINDS
                  else tuple(_label(obs[i]) for i in clusters[0].members) if len(clusters) == 1
                  else tuple(f"{j + 1}" for j in range(len(signature))))
        cov = np.stack([c.covariance for c in clusters])
        problem.add_observations(stack_groups(parts, cov, name=name, ids=ids, components=comps_))

    for cond in net.conditions:
        params = [("points", pos[p], li[c]) for p, c in cond.targets]
        if all(fixed[b, k] for _, b, k in params):
            raise InputError(f"restriction {cond.text!r} reads only fixed coordinates "
                             f"({', '.join(cond.names)}): it constrains no unknown", file=net.path, line=cond.line,
                             field="expression")
        problem.add_condition(Condition(f"restriction (line {cond.line})", params, cond.evaluate))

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
