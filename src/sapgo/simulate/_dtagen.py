"""DTAGEN: simulated photogrammetric strips and blocks with known truth
(Wong 1974, §3.2; Wong 1975, "Lunar phototriangulation").

For a flight configuration — focal length, format, altitude, overlaps, origin
and first exposure, pass-point pattern, terrain — :func:`true_block` builds the
true exterior orientations, ground points and error-free image coordinates,
and :func:`generate` perturbs them into a :class:`sapgo.bundle.BlockInput`
with tracking, laser-altimeter and stellar-camera data, ground control and
check points, ready for :func:`sapgo.bundle.adjust`, keeping the truth beside
it.

Frame and flight
----------------
A local Cartesian frame, Z up, flight along +X, strips stacked along +Y.
Without a body radius the reference surface is the plane Z = 0 and the
stations fly at Z = H. With a radius R the reference surface is the sphere of
radius R tangent to Z = 0 at the origin, centre (0, 0, −R), so a point on it
has Z = sqrt(R² − X² − Y²) − R; positions along and across the track are then
arc lengths on the sphere (angles α = s/R about the Y axis, β = u/R about the X
axis: unit normal n = (cos β sin α, sin β, cos β cos α)), the stations fly at
height H above the sphere along the circles of constant β, and the nominal
camera axes follow the local vertical (x along track, z = n up).

Pass-point layout
-----------------
The seeds give 25 pass points per photo in a 5 × 5 pattern, 60 % overlap, and
no more. Points of neighbouring photos must coincide for the photos to be
tied, so the pattern is cut from one regular ground grid:

* Each photo's pattern is ``grid × grid`` points covering the fraction
  ``pattern_extent`` c of the format (nominal, vertical photo over the
  reference surface), so the ground spacing is d = c·S/(grid − 1), S the
  ground footprint = format × H/f.
* The air base B = (1 − p)·S must be a whole number m of spacings, so that
  the next photo's pattern falls on the same grid columns. By default c is the
  largest value ≤ 1 with that property: m = ⌈(1 − p)(grid − 1)⌉,
  c = (1 − p)(grid − 1)/m. For the Apollo strip (p = 0.6, grid 5): m = 2,
  c = 0.8, d = 0.2 S = 32.8 km = B/2.
* c must exceed (grid − 1)/(grid + 1) (2/3 for a 5 × 5 pattern), so that the
  next grid column lies outside the format: then the pattern is exactly the
  grid points the photo covers, and every pass point is measured on every
  photo that covers it.
* Across the track the same rule with the side overlap q gives the strip
  spacing (1 − q)·S as a whole number of row spacings; a single strip uses
  the along-track extent.

For the Apollo strip this gives a grid of 5 rows and 25 columns at B/2: photo
i (1-based) sees columns 2i − 2 … 2i + 2; consecutive photos share 3 columns =
15 points, photos two apart share the column through the middle photo's
centre (5 points, the triple overlap). The outer two columns of the first and
of the last photo are seen on that photo alone; they determine nothing and are
left out (``single_ray_points=False``), so the block holds 21 × 5 = 105 pass
points and 9 × 25 + 2 × 15 = 255 image observations; photos 2–10 carry 25
points, photos 1 and 11 carry 15.

Which photo sees which point is decided by projecting the true points (with
relief, sphere and attitude deviations) and keeping those inside the format,
so the counts above are those of the nominal geometry.

Randomness
----------
The truth (relief, deviations of the flown stations and attitudes from the
nominal) comes from ``FlightConfiguration.seed`` alone: every case of a study
flies the same strip, as the seeds' five cases did. The observation errors and
the initial approximations come only from the Generator given to
:func:`generate`, split into one independent stream per kind of data (image
coordinates, tracking, altimeter, attitude, control, approximations): a case
made with ``np.random.default_rng([seed, case])`` is reproducible in any
process, and its image-coordinate errors are the same whichever control data
are switched on, so the control combinations of Figs. 2–5 compare on the same
strips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, Mapping, Sequence

import numpy as np

from ..bundle import (AttitudePriors, BlockInput, BundleResult, Camera, ImageObservations, Photo, Point, Ranges,
                      StationPriors)
from ..errors import InputError
from ..geometry import angles_from_matrix, arcsec_to_rad, rotation_matrix
from ..geometry.camera import collinearity
from ._tracking import TrackingModel

#: Mean lunar radius [m], for ``FlightConfiguration(radius=LUNAR_RADIUS)``.
LUNAR_RADIUS = 1737.4e3
#: The seeds' stellar-camera accuracy σ_ω, σ_φ, σ_κ = 10″, 20″, 10″ [rad].
STELLAR_CAMERA_SIGMA = tuple(float(a) for a in arcsec_to_rad(np.array([10.0, 20.0, 10.0])))
#: The seeds' laser-altimeter accuracy [m].
ALTIMETER_SIGMA = 3.0
#: The seeds' image-coordinate accuracy [m].
IMAGE_SIGMA = 5e-6
#: Kinds of data, each drawn from its own stream of the case's Generator, in this order.
STREAMS = ("image", "tracking", "altimeter", "attitude", "control", "approximations")

_CAMERA_ID = "C"

# -- bounds ------------------------------------------------------------------
# A simulated block must fit a laptop: each case is adjusted with 6n
# orientation and 3m point unknowns and keeps the joint covariance of all n
# station positions, (3n)² numbers, so the sizes are bounded; and every σ must
# be a standard error that carries information and whose square (the weight's
# inverse) is a normal floating-point number.

#: Most photos of a block (strips × photos per strip): the joint covariance of
#: the stations that every case keeps is (3n)² numbers — 2.9 MB at 200 photos —
#: and a case of 200 photos takes about a second.
MAX_PHOTOS = 200
#: Most pass points per photo along each axis (2500 per photo at 50).
MAX_GRID = 50
#: Most nodes of the block's ground grid (the pass points; 20 000 points are
#: 60 000 unknowns, a few seconds per case).
MAX_POINTS = 20_000
#: Most image observations, photos × pattern² (each is a row pair of the
#: normal equations' sums).
MAX_IMAGE_POINTS = 100_000
#: Focal length [m]: 1 mm (a phone camera's is 4 mm) to 10 m (a long telescope).
FOCAL_LENGTH_RANGE = (1e-3, 10.0)
#: Format side [m]: 1 mm to 2 m (an aerial film frame is 0.23 m).
FORMAT_RANGE = (1e-3, 2.0)
#: Flying height [m]: 10 cm (close range) to 10⁸ m (beyond geostationary orbit).
ALTITUDE_RANGE = (0.1, 1e8)
#: Body radius [m]: 1 km to 10⁹ m (the Sun's is 7·10⁸ m). Below, no block fits
#: the sphere as a local strip; above, R + h − R loses the heights to rounding.
RADIUS_RANGE = (1e3, 1e9)
#: Overlaps, as fractions: at most 95 % (beyond, no pattern of ≥ 2 points
#: per axis ties the photos on one grid).
MAX_OVERLAP = 0.95
#: A length σ relative to the block's size L (:attr:`FlightConfiguration.size`):
#: above 10³·L the observation tells nothing about the block; below 10⁻¹²·L it
#: is finer than the rounding of double-precision coordinates of the block.
SIGMA_RELATIVE = (1e-12, 1e3)
#: Largest image-coordinate σ as a fraction of the format side: at 0.1 the 3σ
#: cloud of a point already spans most of the photo.
MAX_IMAGE_SIGMA = 0.1
#: Largest σ of an angle (stellar camera, start perturbation) [rad]: the normal
#: law of an angle error needs σ well below the half circle it wraps at.
MAX_ANGLE_SIGMA = 1.0
#: Largest seed: NumPy's generators take non-negative integers, and the
#: command line's ``--seed`` stops at 2⁶³ − 1.
MAX_SEED = 2**63 - 1


def _shown(value, limit: int = 60) -> str:
    """``repr`` of a value for an error message, cut to ``limit`` characters;
    an integer of thousands of digits is not converted (Python refuses
    str() of an int beyond 4300 digits)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    try:
        text = repr(value)
    except ValueError:  # pragma: no cover - a container holding a huge int
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _floats(value, n: int, what: str, field: str | None = None) -> np.ndarray:
    """``value`` as n floats (one value is repeated); anything else — a string,
    a table, an integer beyond the float range — is an InputError (``field``
    names the attribute, for callers that map it to their own key)."""
    try:
        if isinstance(value, (str, bytes)):
            raise TypeError
        a = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{what}: expected one number{f' or a list of {n}' if n > 1 else ''}, "
                         f"got {_shown(value)}", field=field) from None
    return a


def _pair(value, what: str, field: str | None = None) -> tuple[float, float]:
    a = _floats(value, 2, what, field)
    if not np.all(np.isfinite(a)):
        raise InputError(f"flight configuration: {what} must be finite, got {_shown(value)}", field=field)
    return float(a[0]), float(a[1])


def _triple(value, what: str, *, nonnegative: bool = False, field: str | None = None) -> tuple[float, float, float]:
    a = _floats(value, 3, what, field)
    if not np.all(np.isfinite(a)) or (nonnegative and np.any(a < 0)):
        raise InputError(f"{what}: expected finite{' non-negative' if nonnegative else ''} values, "
                         f"got {_shown(value)}", field=field)
    return float(a[0]), float(a[1]), float(a[2])


def _scalar(value, what: str, *, zero: bool = False, field: str | None = None) -> float:
    """A finite number, positive (or, ``zero``, non-negative)."""
    v = float(_floats(value, 1, what, field)[0]) if not isinstance(value, bool) else math.nan
    if not (math.isfinite(v) and (v >= 0 if zero else v > 0)):
        raise InputError(f"{what} must be {'finite and ≥ 0' if zero else 'positive and finite'}, "
                         f"got {_shown(value)}", field=field)
    return v


def _within(v: float, low: float, high: float, what: str, unit: str = "m", field: str | None = None) -> float:
    if not low <= v <= high:
        raise InputError(f"{what} must lie between {low:g} and {high:g} {unit}, got {v:.12g} {unit}", field=field)
    return v


def _count(value, what: str, low: int, high: int, field: str | None = None) -> int:
    """An integer in [low, high]: bools, non-integral numbers and anything
    else are InputErrors; the bound is stated."""
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer, float, np.floating))
    if ok and isinstance(value, (float, np.floating)):
        ok = math.isfinite(value) and float(value).is_integer()
    if not ok:
        raise InputError(f"{what} must be an integer, got {_shown(value)}", field=field)
    v = int(value)
    if v < low:
        raise InputError(f"{what} must be at least {low}, got {_shown(v)}", field=field)
    if v > high:
        raise InputError(f"{what} must be at most {high}, got {_shown(v)}", field=field)
    return v


def _square_ok(v: float) -> bool:
    """σ whose square is a positive normal float (a finite, non-zero weight)."""
    return bool(np.isfinite(v * v) and v * v >= np.finfo(float).tiny)


def _sigma(value, name: str) -> float:
    """A σ of the observation errors: positive, finite, with a square that is
    a positive normal float (else its weight 1/σ² is infinite or zero)."""
    v = _scalar(value, f"observation errors: {name}", field=name)
    if not _square_ok(v):
        raise InputError(f"observation errors: {name} {v:g} is too small or too large for a standard error "
                         "(its square is not a positive normal number)", field=name)
    return v


def _in_scale(v: float, scale: float, low: float, high: float, field: str, of: str, *,
              what: str | None = None) -> None:
    """``low·scale ≤ v ≤ high·scale``, else an InputError naming ``field`` and the bound."""
    what = what or f"{field} {v:g} m"
    if v > high * scale:
        raise InputError(f"{what} is more than {high:g}× {of}: such an observation says nothing about the "
                         f"block; at most {high * scale:.4g} m", field=field)
    if v < low * scale:
        raise InputError(f"{what} is less than {low:g}× {of}, finer than the rounding of its coordinates; "
                         f"at least {low * scale:.4g} m", field=field)


def _arcsec_text(angle: float) -> str:
    """An angle [rad] in arc-seconds, for messages."""
    return f"{math.degrees(angle) * 3600:.6g}″"


def _whole(x: float) -> int | None:
    """``x`` as an int when it is one to rounding, else None."""
    if not math.isfinite(x):
        return None
    k = round(x)
    return int(k) if k >= 1 and abs(x - k) <= 1e-9 * max(1.0, abs(x)) else None


@dataclass(frozen=True)
class FlightConfiguration:
    """The flight of a simulated strip or block (DTAGEN's input).

    Parameters
    ----------
    focal_length : float
        f [m].
    format_size : float or (float, float)
        Side of the image format along x (track) and y [m]; one value for a
        square format.
    altitude : float
        Flying height H above the reference surface [m].
    photos_per_strip : int
        ≥ 1; with ``strips``, at least 2 and at most :data:`MAX_PHOTOS` photos.
    strips : int, optional
        ≥ 1; strips are flown in the same direction (+X), stacked along +Y.
    forward_overlap, side_overlap : float, optional
        p and q as fractions, 0 < p ≤ 0.95 (and 0 < q ≤ 0.95 for several strips).
    principal_point : (float, float), optional
        x_p, y_p [m]; the format is centred on it.
    first_exposure : (float, float), optional
        Ground position (X, Y) [m] of the nadir of the first exposure (arc
        lengths from the origin along and across the track when a radius is
        given). The frame's origin is the datum point of the plane, or the
        tangent point of the sphere.
    grid : int, optional
        Pass points per photo along each axis (5: the seeds' 5 × 5 pattern);
        odd values put a point at the photo centre.
    pattern_extent : float or (float, float), optional
        Fraction of the format the pattern spans along x and y; default the
        largest admissible (module notes: 0.8 for the Apollo strip).
    relief_sigma : float, optional
        σ of random terrain heights above the reference surface [m],
        independent from grid point to grid point; 0 for a flat surface.
    radius : float, optional
        Body radius R [m]; None for a plane.
    attitude : (float, float, float), optional
        Nominal ω, φ, κ [rad] of every photo relative to the local vertical
        frame (x along track, z up); zeros for vertical photography.
    attitude_sigma : float or (float, float, float), optional
        σ of random deviations of the true ω, φ, κ from the nominal [rad].
    position_sigma : float or (float, float, float), optional
        σ of random deviations of the true X_c, Y_c, Z_c from the nominal
        flight line [m].
    single_ray_points : bool, optional
        Keep grid points seen on one photo only (they are undetermined unless
        made control); default False.
    seed : int, optional
        Seed of the truth: the relief and the deviations above. The
        observation errors do not depend on it.

    Raises
    ------
    InputError
        f, format or H outside :data:`FOCAL_LENGTH_RANGE`,
        :data:`FORMAT_RANGE`, :data:`ALTITUDE_RANGE`; fewer than two photos,
        more than :data:`MAX_PHOTOS`, a pattern beyond :data:`MAX_GRID`, a
        block of more than :data:`MAX_POINTS` grid nodes or
        :data:`MAX_IMAGE_POINTS` image points; an overlap outside
        (0, :data:`MAX_OVERLAP`]; relief σ above a third of H; a radius
        outside :data:`RADIUS_RANGE`; a seed outside [0, :data:`MAX_SEED`];
        a pattern whose spacing does not divide the base or that does not
        cover the grid points inside the format.
    """

    focal_length: float
    format_size: float | tuple[float, float]
    altitude: float
    photos_per_strip: int
    strips: int = 1
    forward_overlap: float = 0.6
    side_overlap: float = 0.3
    principal_point: tuple[float, float] = (0.0, 0.0)
    first_exposure: tuple[float, float] = (0.0, 0.0)
    grid: int = 5
    pattern_extent: float | tuple[float, float] | None = None
    relief_sigma: float = 0.0
    radius: float | None = None
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_sigma: float | tuple[float, float, float] = 0.0
    position_sigma: float | tuple[float, float, float] = 0.0
    single_ray_points: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        # Canonical, hashable field values (tuples of floats), so that equal
        # configurations compare equal and a TrueBlock can be matched to one.
        put = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731
        what = "flight configuration"
        put("focal_length", _within(_scalar(self.focal_length, f"{what}: focal_length", field="focal_length"),
                                    *FOCAL_LENGTH_RANGE, f"{what}: focal_length", field="focal_length"))
        put("altitude", _within(_scalar(self.altitude, f"{what}: altitude", field="altitude"), *ALTITUDE_RANGE,
                                f"{what}: altitude (the flying height)", field="altitude"))
        fmt = _pair(self.format_size, "format_size", "format_size")
        if min(fmt) <= 0:
            raise InputError(f"{what}: format_size must be positive, got {_shown(self.format_size)}",
                             field="format_size")
        for v in fmt:
            _within(v, *FORMAT_RANGE, f"{what}: format_size", field="format_size")
        put("format_size", fmt)
        put("photos_per_strip", _count(self.photos_per_strip, f"{what}: photos_per_strip", 1, MAX_PHOTOS,
                                       "photos_per_strip"))
        put("strips", _count(self.strips, f"{what}: strips", 1, MAX_PHOTOS, "strips"))
        if self.n_photos < 2:
            raise InputError(f"{what}: photos_per_strip × strips is 1 photo; a block needs at least two "
                             "(a single photo has no stereo overlap)", field="photos_per_strip")
        if self.n_photos > MAX_PHOTOS:
            raise InputError(f"{what}: {self.strips} strips × {self.photos_per_strip} photos are "
                             f"{self.n_photos} photos; at most {MAX_PHOTOS} (each case keeps the (3n)² joint "
                             "covariance of the stations)", field="photos_per_strip")
        put("grid", _count(self.grid, f"{what}: grid (pass points per photo along each axis)", 2, MAX_GRID, "grid"))
        if self.n_photos * self.grid ** 2 > MAX_IMAGE_POINTS:
            raise InputError(f"{what}: {self.n_photos} photos of {self.grid} × {self.grid} pass points are "
                             f"{self.n_photos * self.grid ** 2} image points; at most {MAX_IMAGE_POINTS}", field="grid")
        p = _scalar(self.forward_overlap, f"{what}: forward_overlap", zero=True, field="forward_overlap")
        q = _scalar(self.side_overlap, f"{what}: side_overlap", zero=True, field="side_overlap")
        if not 0 < p <= MAX_OVERLAP:
            raise InputError(f"{what}: forward_overlap is a fraction and must lie in (0, {MAX_OVERLAP:g}] "
                             f"(0.6 for 60 %), got {_shown(self.forward_overlap)}", field="forward_overlap")
        if not (0 <= q <= MAX_OVERLAP) or (self.strips > 1 and q == 0):
            raise InputError(f"{what}: side_overlap is a fraction and must lie in (0, {MAX_OVERLAP:g}] "
                             f"(0.3 for 30 %), got {_shown(self.side_overlap)}", field="side_overlap")
        put("forward_overlap", p)
        put("side_overlap", q)
        pp = _pair(self.principal_point, "principal_point")
        if any(abs(c) > f for c, f in zip(pp, fmt)):
            raise InputError(f"{what}: principal_point {pp} lies off the format by more than its size")
        put("principal_point", pp)
        put("first_exposure", _pair(self.first_exposure, "first_exposure"))
        if self.pattern_extent is not None:
            put("pattern_extent", _pair(self.pattern_extent, "pattern_extent"))
        put("relief_sigma", _scalar(self.relief_sigma, f"{what}: relief_sigma", zero=True, field="relief_sigma"))
        if self.relief_sigma > self.altitude / 3:
            raise InputError(f"{what}: relief_sigma {self.relief_sigma:g} m is more than a third of the flying "
                             f"height ({self.altitude:g} m): terrain 3σ high would rise above the cameras; "
                             f"at most {self.altitude / 3:g} m", field="relief_sigma")
        if self.radius is not None:
            put("radius", _within(_scalar(self.radius, f"{what}: radius (None for a plane)", field="radius"),
                                  *RADIUS_RANGE, f"{what}: radius (None for a plane)", field="radius"))
        put("attitude", _triple(self.attitude, f"{what}: attitude"))
        put("attitude_sigma", _triple(self.attitude_sigma, f"{what}: attitude_sigma", nonnegative=True))
        if max(self.attitude_sigma) > MAX_ANGLE_SIGMA:
            raise InputError(f"{what}: attitude_sigma must be at most {MAX_ANGLE_SIGMA:g} rad, "
                             f"got {_shown(self.attitude_sigma)}")
        put("position_sigma", _triple(self.position_sigma, f"{what}: position_sigma", nonnegative=True))
        put("single_ray_points", bool(self.single_ray_points))
        put("seed", _count(self.seed, f"{what}: seed", 0, MAX_SEED, "seed"))
        self.grid_steps  # validates the pattern  # noqa: B018
        ncol, nrow = self.grid_shape
        if ncol * nrow > MAX_POINTS:
            raise InputError(f"{what}: the block's pass-point grid has {ncol} × {nrow} = {ncol * nrow} nodes; "
                             f"at most {MAX_POINTS} (fewer photos, strips or pattern points)")
        L = self.size
        if max(self.position_sigma) > SIGMA_RELATIVE[1] * L:
            raise InputError(f"{what}: position_sigma must be at most {SIGMA_RELATIVE[1]:g}× the block's size "
                             f"({L:.4g} m), got {_shown(self.position_sigma)}")
        if max(map(abs, self.first_exposure)) > 1e6 * L:
            # Coordinates 10⁶ block sizes from the origin keep 10 digits for the block itself.
            raise InputError(f"{what}: first_exposure lies more than 10⁶× the block's size ({L:.4g} m) from "
                             "the origin; the block's coordinates would lose their digits")
        if self.radius is not None:
            extent = np.abs(np.array(self.first_exposure)) + self.grid_spacing * (
                np.array(self.grid_shape) + 1)
            if np.max(extent) > 0.5 * self.radius:
                raise InputError(f"{what}: the block spans more than half a radian of the sphere "
                                 f"(radius {self.radius:g} m); it is no longer a local strip", field="radius")

    # -- derived geometry -------------------------------------------------
    @property
    def n_photos(self) -> int:
        """Number of photos, strips × photos per strip."""
        return self.strips * self.photos_per_strip

    @property
    def scale_number(self) -> float:
        """H/f: ground metres per image metre of a vertical photo."""
        return self.altitude / self.focal_length

    @property
    def footprint(self) -> np.ndarray:
        """Ground coverage S of one photo along x and y [m], shape (2,)."""
        return np.array(self.format_size) * self.scale_number

    @property
    def base(self) -> float:
        """Air base B = (1 − p)·S_x [m]."""
        return (1 - self.forward_overlap) * float(self.footprint[0])

    @property
    def strip_spacing(self) -> float:
        """Distance between strips (1 − q)·S_y [m]."""
        return (1 - self.side_overlap) * float(self.footprint[1])

    @property
    def extent(self) -> np.ndarray:
        """Fraction of the format the pass-point pattern spans along x and y, shape (2,)."""
        n = self.grid - 1
        if self.pattern_extent is not None:
            return np.array(self.pattern_extent)
        # At least one spacing per base: a base below one rounds to 0 (and would divide by it).
        cx = (1 - self.forward_overlap) * n / max(1, math.ceil((1 - self.forward_overlap) * n - 1e-9))
        if self.strips == 1:
            return np.array([cx, cx])
        cy = (1 - self.side_overlap) * n / max(1, math.ceil((1 - self.side_overlap) * n - 1e-9))
        return np.array([cx, cy])

    @property
    def grid_spacing(self) -> np.ndarray:
        """Ground spacing of the pass-point grid along X and Y [m], shape (2,)."""
        return self.extent * self.footprint / (self.grid - 1)

    @property
    def grid_steps(self) -> tuple[int, int]:
        """Grid spacings per air base and per strip spacing (m_x, m_y; m_y = 0
        for a single strip).

        Raises InputError when the pattern does not fit the overlaps (module notes).
        """
        n = self.grid
        c = self.extent
        low = (n - 1) / (n + 1)
        for axis, name in ((0, "x"), (1, "y")):
            if not low < c[axis] <= 1 + 1e-12:
                raise InputError(
                    f"flight configuration: pattern_extent along {name} is {c[axis]:.4g}; a {n} × {n} pattern "
                    f"must span more than {low:.4g} of the format (else points of the neighbouring photos "
                    "inside the format would not be measured) and at most all of it")
        mx = _whole(self.base / self.grid_spacing[0])
        if mx is None:
            raise InputError(
                f"flight configuration: the air base is {self.base / self.grid_spacing[0]:.4g} pattern spacings, "
                f"not a whole number, so neighbouring photos share no pass points; with {self.forward_overlap:.0%} "
                f"overlap choose pattern_extent = {(1 - self.forward_overlap) * (n - 1):.4g}/m for a whole m")
        if self.strips == 1:
            return mx, 0                             # no second strip to step to
        my = _whole(self.strip_spacing / self.grid_spacing[1])
        if my is None:
            raise InputError(
                f"flight configuration: the strip spacing is {self.strip_spacing / self.grid_spacing[1]:.4g} "
                f"pattern spacings, not a whole number; with {self.side_overlap:.0%} side overlap choose "
                f"pattern_extent[1] = {(1 - self.side_overlap) * (n - 1):.4g}/m for a whole m")
        return mx, my

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Number of grid columns (along X) and rows (along Y) of the whole block."""
        mx, my = self.grid_steps
        return (self.photos_per_strip - 1) * mx + self.grid, (self.strips - 1) * my + self.grid

    @property
    def size(self) -> float:
        """The block's size L [m]: the largest of its pass-point grid's extent
        along X and Y and the flying height. Bounds of σ are relative to it
        (:data:`SIGMA_RELATIVE`)."""
        ext = self.grid_spacing * (np.array(self.grid_shape) - 1)
        return float(max(float(np.max(ext)), self.altitude))

    @property
    def interior(self) -> np.ndarray:
        """x_p, y_p, f [m], shape (3,)."""
        return np.array([*self.principal_point, self.focal_length])


def apollo15_strip(**changes) -> FlightConfiguration:
    """The seeds' simulated Apollo 15 strip (Wong 1974 §3.2; 1975).

    11 photos of the 76.7 mm metric camera (the 1974 report says "76-mm", the
    1975 paper 76.7 mm), 114 mm × 114 mm format, 110.3 km altitude, 60 %
    forward overlap, a 5 × 5 pass-point pattern per photo (module notes),
    vertical photography over a plane. The seeds' ±5 µm image σ is the default
    of :class:`ObservationErrors`.

    Parameters
    ----------
    **changes
        Fields of :class:`FlightConfiguration` to change, e.g.
        ``radius=LUNAR_RADIUS`` or ``relief_sigma=500.0``.
    """
    base = FlightConfiguration(focal_length=0.0767, format_size=0.114, altitude=110.3e3, photos_per_strip=11,
                               strips=1, forward_overlap=0.6, grid=5)
    return replace(base, **changes) if changes else base


# ---------------------------------------------------------------------------
# truth

@dataclass(frozen=True, eq=False)
class TrueBlock:
    """The true geometry and error-free observations of a configuration.

    Attributes
    ----------
    config : FlightConfiguration
    photo_ids : tuple of str, length n
        ``"1"`` … ``"n"``, strip by strip, in flight order.
    strip, step : ndarray of int, shape (n,)
        Strip (0-based) and exposure number within the strip (0 at the
        strip's first exposure, its tracking epoch).
    orientation : ndarray, shape (n, 6)
        True X_c, Y_c, Z_c [m], ω, φ, κ [rad].
    interior : ndarray, shape (3,)
        x_p, y_p, f [m].
    point_ids : tuple of str, length m
        ``"P1"`` … in grid order (column along X, then row along Y).
    points : ndarray, shape (m, 3)
        True ground coordinates [m].
    grid_index : ndarray of int, shape (m, 2)
        Column and row of each point in the block's grid.
    obs_photo, obs_point : ndarray of int, shape (k,)
        Photo and point index of each image observation, by photo.
    xy : ndarray, shape (k, 2)
        Error-free image coordinates (Eq. 2.21) [m].
    centre_point : ndarray of int, shape (n,)
        Per photo the point imaged nearest its principal point (the nadir
        point, target of the laser altimeter and of the seeds' figures).
    """

    config: FlightConfiguration
    photo_ids: tuple[str, ...]
    strip: np.ndarray
    step: np.ndarray
    orientation: np.ndarray
    interior: np.ndarray
    point_ids: tuple[str, ...]
    points: np.ndarray
    grid_index: np.ndarray
    obs_photo: np.ndarray
    obs_point: np.ndarray
    xy: np.ndarray
    centre_point: np.ndarray

    @property
    def n_photos(self) -> int:
        return len(self.photo_ids)

    @property
    def n_points(self) -> int:
        return len(self.point_ids)

    @property
    def rays(self) -> np.ndarray:
        """Number of photos each point is imaged on, shape (m,)."""
        return np.bincount(self.obs_point, minlength=self.n_points)

    @property
    def points_per_photo(self) -> np.ndarray:
        """Number of points imaged on each photo, shape (n,)."""
        return np.bincount(self.obs_photo, minlength=self.n_photos)

    def photo_points(self, photo: int) -> np.ndarray:
        """Indices of the points imaged on photo ``photo`` (0-based), ascending."""
        return np.sort(self.obs_point[self.obs_photo == photo])

    def shared_points(self, a: int, b: int) -> np.ndarray:
        """Indices of the points imaged on both photos ``a`` and ``b`` (0-based)."""
        return np.intersect1d(self.photo_points(a), self.photo_points(b))

    @property
    def ranges(self) -> np.ndarray:
        """True distance from each station to its centre point [m], shape (n,)."""
        return np.linalg.norm(self.points[self.centre_point] - self.orientation[:, :3], axis=1)

    @property
    def centre_point_ids(self) -> list[str]:
        return [self.point_ids[j] for j in self.centre_point]


def _normal(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Unit outward normal of the sphere at along/across-track angles, shape (n, 3)."""
    return np.column_stack([np.cos(beta) * np.sin(alpha), np.sin(beta), np.cos(beta) * np.cos(alpha)])


def _on_surface(config: FlightConfiguration, s: np.ndarray, u: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Positions at along-track s, cross-track u [m] and height h above the reference surface."""
    if config.radius is None:
        return np.column_stack([s, u, h])
    R = config.radius
    return (R + h)[:, None] * _normal(s / R, u / R) - np.array([0.0, 0.0, R])


def _local_axes(config: FlightConfiguration, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Rotation whose columns are the local x (track), y, z (up) axes, shape (n, 3, 3)."""
    if config.radius is None:
        return np.broadcast_to(np.eye(3), (s.size, 3, 3)).copy()
    a = s / config.radius
    ez = _normal(a, u / config.radius)
    ex = np.column_stack([np.cos(a), np.zeros_like(a), -np.sin(a)])
    ey = np.cross(ez, ex)
    return np.stack([ex, ey, ez], axis=-1)


def _camera_depth(orientation: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Third camera-frame component c₃ of each point (< 0 in front of the camera)."""
    M = rotation_matrix(orientation[:, 3], orientation[:, 4], orientation[:, 5]).reshape(-1, 3, 3)
    return np.einsum("ni,ni->n", M[:, :, 2], points - orientation[:, :3])


def true_block(config: FlightConfiguration) -> TrueBlock:
    """The true stations, ground points and image coordinates of ``config``.

    Deterministic: the only randomness (relief, deviations of the true
    orientations) comes from ``config.seed``.
    """
    n, (mx, my) = config.grid, config.grid_steps
    ncol, nrow = config.grid_shape
    dx, dy = config.grid_spacing
    x0, y0 = config.first_exposure
    # One stream per random quantity: changing, say, the relief σ does not
    # move the attitude deviations of the same seed.
    relief_rng, pos_rng, att_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(3))

    # Ground grid, column-major along the track. The photo centres lie on
    # grid nodes of odd patterns: column step·m_x + (n−1)/2.
    col, row = np.divmod(np.arange(ncol * nrow), nrow)
    s = x0 + (col - (n - 1) / 2) * dx
    u = y0 + (row - (n - 1) / 2) * dy
    h = config.relief_sigma * relief_rng.standard_normal(col.size)
    ground = _on_surface(config, s, u, h)

    # Stations.
    P = config.n_photos
    strip, step = np.divmod(np.arange(P), config.photos_per_strip)
    sx = x0 + step * mx * dx                      # m_x·d_x is the base, exactly on the grid
    sy = y0 + strip * (my * dy if config.strips > 1 else 0.0)
    pos = _on_surface(config, sx, sy, np.full(P, config.altitude))
    pos = pos + np.array(config.position_sigma) * pos_rng.standard_normal((P, 3))
    M = _local_axes(config, sx, sy) @ rotation_matrix(*config.attitude)
    ang = angles_from_matrix(M) + np.array(config.attitude_sigma) * att_rng.standard_normal((P, 3))
    eo = np.column_stack([pos, ang])

    # Candidate pairs: each photo's pattern and one ring around it (which the
    # extent rule puts outside the format, unless relief or tilt moves it in).
    cand_photo, cand_point = [], []
    for i in range(P):
        cols = np.arange(max(step[i] * mx - 1, 0), min(step[i] * mx + n + 1, ncol))
        rows = np.arange(max(strip[i] * my - 1, 0), min(strip[i] * my + n + 1, nrow)) if config.strips > 1 \
            else np.arange(nrow)
        idx = (cols[:, None] * nrow + rows[None, :]).ravel()
        cand_photo.append(np.full(idx.size, i))
        cand_point.append(idx)
    cp, cq = np.concatenate(cand_photo), np.concatenate(cand_point)
    io = config.interior
    xy, *_ = collinearity(eo[cp], ground[cq], np.broadcast_to(io, (cp.size, 3)))
    half = 0.5 * np.array(config.format_size) * (1 + 1e-9)
    seen = np.all(np.abs(xy - io[:2]) <= half, axis=1) & (_camera_depth(eo[cp], ground[cq]) < 0)
    cp, cq, xy = cp[seen], cq[seen], xy[seen]

    rays = np.bincount(cq, minlength=col.size)
    keep = np.flatnonzero(rays >= (1 if config.single_ray_points else 2))
    remap = np.full(col.size, -1)
    remap[keep] = np.arange(keep.size)
    ok = remap[cq] >= 0
    cp, cq, xy = cp[ok], remap[cq[ok]], xy[ok]
    order = np.lexsort((cq, cp))                  # by photo, then point
    cp, cq, xy = cp[order], cq[order], xy[order]
    if np.any(np.bincount(cp, minlength=P) == 0):
        raise InputError("flight configuration: a photo images no pass point seen on another photo; "
                         "the overlap is too small for the pattern")

    # Nadir point of each photo: the one imaged nearest the principal point.
    dist = np.hypot(*(xy - io[:2]).T)
    first = np.lexsort((dist, cp))
    lead = first[np.r_[True, cp[first][1:] != cp[first][:-1]]]
    centre = cq[lead]

    return TrueBlock(
        config=config, photo_ids=tuple(str(i + 1) for i in range(P)), strip=strip, step=step, orientation=eo,
        interior=io, point_ids=tuple(f"P{k + 1}" for k in range(keep.size)), points=ground[keep],
        grid_index=np.column_stack([col[keep], row[keep]]), obs_photo=cp, obs_point=cq, xy=xy,
        centre_point=centre)


# ---------------------------------------------------------------------------
# observation errors

_MASKS = {"all": (True,) * 6, "orientation": (True,) * 6, "position": (True,) * 3 + (False,) * 3,
          "attitude": (False,) * 3 + (True,) * 3}


def _mask(value, photo: str) -> tuple[bool, ...]:
    """A name of :data:`_MASKS`, or six booleans (NumPy's included); numbers,
    strings and tables are not read as booleans."""
    if isinstance(value, str):
        if value not in _MASKS:
            raise InputError(f"fixed components of photo {_shown(photo, 40)}: expected one of {', '.join(_MASKS)} "
                             f"or six booleans, got {_shown(value)}", field="fixed_components")
        return _MASKS[value]
    six = (isinstance(value, (list, tuple, np.ndarray)) and len(value) == 6
           and all(isinstance(x, (bool, np.bool_)) for x in value))
    if not six:
        raise InputError(f"fixed components of photo {_shown(photo, 40)}: expected six booleans "
                         f"(X_c, Y_c, Z_c, ω, φ, κ), got {_shown(value)}", field="fixed_components")
    return tuple(bool(x) for x in value)


@dataclass(frozen=True)
class ObservationErrors:
    """What is observed and how well (DTAGEN's perturbations).

    Parameters
    ----------
    image_sigma : float, optional
        σ of each image coordinate [m]; default the seeds' 5 µm.
    tracking : float or TrackingModel, optional
        Exposure-station positions from orbit tracking: one σ [m] for every
        coordinate of every station, or a :class:`TrackingModel` (Table 1 and
        its correlated variants). None: no tracking data. Stations whose three
        position components are held fixed get none; with a TrackingModel
        neither does the first exposure of a strip (its epoch, which has no
        tracking error of its own).
    altimeter_sigma : float, optional
        σ of the laser-altimeter range from every station to the pass point
        imaged nearest its photo centre [m]; None: no ranges.
    attitude_sigma : float or (float, float, float), optional
        σ of stellar-camera ω, φ, κ [rad]; None: no attitudes. Photos whose
        three angles are fixed get none.
    control, check : sequence of str or str, optional
        Point ids of ground control and of check points, or ``"corners"``
        (the four corner points of the block). Check points are known exactly
        and left out of the adjustment; where one is a photo's nadir point,
        that photo's range goes to the nearest other point.
    control_sigma : float or (float, float, float), optional
        σ of the control coordinates [m]; None holds them fixed at the truth.
    fixed_photos : sequence of str, optional
        Photos whose exterior orientation is held fixed at the truth (error
        free); default the first, as the seeds.
    tracking_truth : TrackingModel, optional
        The model the tracking errors are drawn from, when it differs from
        the one the adjustment weights by (``tracking``): e.g. errors from one
        velocity error shared along the orbit, weighted as the seeds'
        independent σ per station — what the simplification costs.
    fixed_components : mapping of str to mask, optional
        Further components held at the truth, per photo: six booleans
        (X_c, Y_c, Z_c, ω, φ, κ) or ``"position"``, ``"attitude"``, ``"all"``.
        The 1975 cantilever holds ``{"2": "position"}``.
    """

    image_sigma: float = IMAGE_SIGMA
    tracking: float | TrackingModel | None = None
    altimeter_sigma: float | None = None
    attitude_sigma: float | tuple[float, float, float] | None = None
    control: Sequence[str] | str = ()
    check: Sequence[str] | str = ()
    control_sigma: float | tuple[float, float, float] | None = None
    fixed_photos: Sequence[str] = ("1",)
    fixed_components: Mapping[str, Sequence[bool] | str] | tuple = field(default=())
    tracking_truth: TrackingModel | None = None

    def __post_init__(self) -> None:
        put = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731
        put("image_sigma", _sigma(self.image_sigma, "image_sigma"))
        if self.tracking is not None and not isinstance(self.tracking, TrackingModel):
            put("tracking", _sigma(self.tracking, "tracking"))
        if self.altimeter_sigma is not None:
            put("altimeter_sigma", _sigma(self.altimeter_sigma, "altimeter_sigma"))
        for name in ("attitude_sigma", "control_sigma"):
            v = getattr(self, name)
            if v is not None:
                v = _triple(v, f"observation errors: {name}", nonnegative=True, field=name)
                if min(v) <= 0:
                    raise InputError(f"observation errors: {name} must be positive (None to leave out or hold "
                                     f"fixed), got {_shown(getattr(self, name))}", field=name)
                put(name, tuple(_sigma(x, name) for x in v))
        if self.attitude_sigma is not None and max(self.attitude_sigma) > MAX_ANGLE_SIGMA:
            raise InputError(f"observation errors: attitude_sigma must be at most {MAX_ANGLE_SIGMA:g} rad "
                             f"({_arcsec_text(MAX_ANGLE_SIGMA)}), got {max(self.attitude_sigma):g} rad",
                             field="attitude_sigma")
        for name in ("control", "check"):
            v = getattr(self, name)
            put(name, v if isinstance(v, str) else tuple(str(x) for x in v))
        put("fixed_photos", (self.fixed_photos,) if isinstance(self.fixed_photos, str)
            else tuple(str(x) for x in self.fixed_photos))
        if self.tracking_truth is not None:
            if not isinstance(self.tracking_truth, TrackingModel):
                raise InputError("observation errors: tracking_truth must be a TrackingModel")
            if self.tracking is None:
                raise InputError("observation errors: tracking_truth needs tracking (the weighting model)")
        fc = self.fixed_components
        items = fc.items() if isinstance(fc, Mapping) else fc
        put("fixed_components", tuple((str(k), _mask(v, str(k))) for k, v in items))

    def check_scale(self, config: "FlightConfiguration") -> None:
        """Refuse σ out of proportion to the block they are drawn for.

        Lengths (tracking, altimeter, control) must lie within
        :data:`SIGMA_RELATIVE` × the block's size L
        (:attr:`FlightConfiguration.size`): above 10³·L an observation says
        nothing about the block and only feeds overflow; below 10⁻¹²·L it is
        finer than the rounding of the block's coordinates; the altimeter's
        at most a tenth of the flying height (the range it measures). The
        image σ must lie within :data:`SIGMA_RELATIVE` × the format side and
        at most :data:`MAX_IMAGE_SIGMA` of it. A :class:`TrackingModel` is
        judged by the σ of its farthest station.

        Raises
        ------
        InputError
            With ``field`` the attribute at fault (``"image_sigma"``,
            ``"tracking"``, ``"altimeter_sigma"``, ``"control_sigma"``).
        """
        L, (lo, hi) = config.size, SIGMA_RELATIVE
        of = f"the block's size of {L:.4g} m"
        fmt = min(config.format_size)
        _in_scale(self.image_sigma, fmt, lo, MAX_IMAGE_SIGMA, "image_sigma", f"the format side of {fmt:g} m")
        t = self.tracking
        if isinstance(t, TrackingModel):
            far = float(np.max(t.station_sigma([config.photos_per_strip - 1, 1])))
            _in_scale(far, L, lo, hi, "tracking", of,
                      what=f"the tracking σ of the farthest station ({far:.4g} m, from σ_V {t.sigma_v:g} m/s)")
        elif t is not None:
            _in_scale(t, L, lo, hi, "tracking", of)
        if self.altimeter_sigma is not None:
            _in_scale(self.altimeter_sigma, L, lo, hi, "altimeter_sigma", of)
            if self.altimeter_sigma > config.altitude / 10:
                # A range drawn 10σ short of the flying height is negative.
                raise InputError(f"altimeter_sigma {self.altimeter_sigma:g} m is more than a tenth of the flying "
                                 f"height ({config.altitude:g} m, the range it measures): ranges would be drawn "
                                 f"negative; at most {config.altitude / 10:.4g} m", field="altimeter_sigma")
        for v in self.control_sigma or ():
            _in_scale(v, L, lo, hi, "control_sigma", of)

    @classmethod
    def wong1974(cls, sigma_v: float | None = 0.5, *, altimeter: bool = True, attitude: bool = True,
                 correlation: Literal["independent", "random-walk", "velocity"] = "independent",
                 **changes) -> "ObservationErrors":
        """The seeds' control data (§3.2, §3.4): tracking with Table 1's σ for
        ``sigma_v`` [m/s] (None: no tracking), the ±3 m altimeter, the
        10″/20″/10″ stellar camera, ±5 µm image coordinates, photo 1 fixed.
        ``changes`` override other fields."""
        return cls(tracking=None if sigma_v is None else TrackingModel(sigma_v, correlation=correlation),
                   altimeter_sigma=ALTIMETER_SIGMA if altimeter else None,
                   attitude_sigma=STELLAR_CAMERA_SIGMA if attitude else None, **changes)

    @classmethod
    def cantilever(cls, second: Literal["position", "orientation"] = "position", **changes) -> "ObservationErrors":
        """The cantilever extension (§3.3.2): photo 1 fixed and, of photo 2,
        the position (Wong 1975) or the whole orientation (Wong 1974); no
        other control."""
        if second not in ("position", "orientation"):
            raise InputError(f"cantilever: second must be 'position' or 'orientation', got {second!r}")
        return cls(fixed_photos=("1",), fixed_components={"2": second}, **changes)


@dataclass(frozen=True)
class Approximations:
    """How far the initial approximations of :func:`generate` start from the truth.

    Parameters
    ----------
    position_sigma : float, optional
        σ of the perturbation of each free X_c, Y_c, Z_c [m].
    attitude_sigma : float, optional
        σ of the perturbation of each free ω, φ, κ [rad].
    point_sigma : float, optional
        σ of the perturbation of pass-point coordinates [m]; None gives pass
        points no approximation, and :func:`sapgo.bundle.adjust` intersects
        them from the approximate orientations.
    """

    position_sigma: float = 100.0
    attitude_sigma: float = 1e-3
    point_sigma: float | None = None

    def __post_init__(self) -> None:
        for name in ("position_sigma", "attitude_sigma", "point_sigma"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _scalar(getattr(self, name), f"approximations: {name}", zero=True,
                                                       field=name))
        if self.attitude_sigma > MAX_ANGLE_SIGMA:
            raise InputError(f"approximations: attitude_sigma must be at most {MAX_ANGLE_SIGMA:g} rad "
                             f"({math.degrees(MAX_ANGLE_SIGMA):.4g}°), got {self.attitude_sigma:g} rad: a start "
                             "that far off is no approximation", field="attitude_sigma")

    def check_scale(self, config: FlightConfiguration) -> None:
        """Refuse start perturbations of more than 10³ × the block's size
        (:data:`SIGMA_RELATIVE`; zero, the truth as the start, is allowed).
        InputError with ``field`` the attribute at fault."""
        L = config.size
        for name in ("position_sigma", "point_sigma"):
            v = getattr(self, name)
            if v is not None and v > SIGMA_RELATIVE[1] * L:
                raise InputError(f"approximations: {name} {v:g} m is more than {SIGMA_RELATIVE[1]:g}× the "
                                 f"block's size of {L:.4g} m: a start that far off is no approximation; at most "
                                 f"{SIGMA_RELATIVE[1] * L:.4g} m", field=name)


@dataclass(eq=False)
class SimulatedBlock:
    """One simulated case: the block to adjust and the truth beside it.

    Attributes
    ----------
    block : BlockInput
        Perturbed observations and approximations, for :func:`sapgo.bundle.adjust`.
    truth : TrueBlock
        True orientations and points, error-free image coordinates.
    errors : ObservationErrors
    approximations : Approximations
    fixed : ndarray of bool, shape (n, 6)
        Components held at the truth.
    control_ids, check_ids : list of str
    tracked, ranged, attituded : ndarray of int
        Photos (0-based) with a station prior, a range, an attitude.
    range_points : list of str
        The range target of each photo of ``ranged``.
    """

    block: BlockInput
    truth: TrueBlock
    errors: ObservationErrors
    approximations: Approximations
    fixed: np.ndarray
    control_ids: list[str]
    check_ids: list[str]
    tracked: np.ndarray
    ranged: np.ndarray
    attituded: np.ndarray
    range_points: list[str]

    def true_errors(self, result: BundleResult) -> tuple[np.ndarray, np.ndarray]:
        """Adjusted minus true values of an adjustment of :attr:`block`.

        Returns
        -------
        orientation : ndarray, shape (n, 6)
            X_c, Y_c, Z_c [m], ω, φ, κ [rad] (angle differences wrapped to
            (−π, π]), in the truth's photo order; 0 for fixed components.
        points : ndarray, shape (m, 3)
            In the truth's point order: adjusted control and pass points, and
            intersected check points; NaN for points the result does not hold.
        """
        t = self.truth
        ph = {p: k for k, p in enumerate(result.photo_ids)}
        eo = result.orientation[[ph[p] for p in t.photo_ids]] - t.orientation
        eo[:, 3:] = np.angle(np.exp(1j * eo[:, 3:]))
        pos = {p: k for k, p in enumerate(t.point_ids)}
        pts = np.full((t.n_points, 3), np.nan)
        for ids, values in ((result.point_ids, result.points), (result.check_ids, result.check_computed)):
            if len(ids):
                k = [pos[i] for i in ids]
                pts[k] = values - t.points[k]
        return eo, pts

    def standard_errors(self, result: BundleResult) -> tuple[np.ndarray, np.ndarray]:
        """The σ of ``result`` in the order of :meth:`true_errors`.

        Returns
        -------
        orientation : ndarray, shape (n, 6)
            σ of X_c … κ [m, rad]; 0 for fixed components.
        points : ndarray, shape (m, 3)
            σ of the adjusted points, and of the true errors of check
            points; NaN for points the result does not hold.
        """
        t = self.truth
        ph = {p: k for k, p in enumerate(result.photo_ids)}
        eo = result.orientation_std[[ph[p] for p in t.photo_ids]]
        pos = {p: k for k, p in enumerate(t.point_ids)}
        pts = np.full((t.n_points, 3), np.nan)
        for ids, values in ((result.point_ids, result.points_std), (result.check_ids, result.check_std)):
            if len(ids):
                pts[[pos[i] for i in ids]] = values
        return eo, pts


def _select(which: Sequence[str] | str, truth: TrueBlock, what: str) -> list[str]:
    if isinstance(which, str):
        if which != "corners":
            raise InputError(f"observation errors: {what} must be point ids or 'corners', got {_shown(which)}",
                             field=what)
        # Extreme columns of the block, and in each its extreme rows.
        g = truth.grid_index
        corners = []
        for c in (g[:, 0].min(), g[:, 0].max()):
            here = np.flatnonzero(g[:, 0] == c)
            corners += [int(here[np.argmin(g[here, 1])]), int(here[np.argmax(g[here, 1])])]
        return [truth.point_ids[j] for j in dict.fromkeys(corners)]
    known = set(truth.point_ids)
    for p in which:
        if p not in known:
            raise InputError(f"observation errors: {what} point {_shown(p, 40)} is not a point of the block "
                             f"({truth.point_ids[0]} … {truth.point_ids[-1]})", field=what)
    return list(dict.fromkeys(which))


def _streams(rng) -> dict[str, np.random.Generator]:
    """Independent child Generators of a case's Generator, one per kind of data."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    # Entropy drawn from the case's Generator: works for any bit generator
    # and any NumPy ≥ 1.17 (Generator.spawn needs 1.25 and a seed sequence).
    ss = np.random.SeedSequence(rng.integers(0, 2 ** 32, size=8, dtype=np.uint64).tolist())
    return {k: np.random.default_rng(c) for k, c in zip(STREAMS, ss.spawn(len(STREAMS)))}


def generate(config: FlightConfiguration, errors: ObservationErrors, rng: np.random.Generator | int | Sequence[int],
             *, approximations: Approximations | None = None, truth: TrueBlock | None = None) -> SimulatedBlock:
    """Simulate one case of a configuration (DTAGEN).

    Parameters
    ----------
    config : FlightConfiguration
    errors : ObservationErrors
        Which data are observed and their σ, which photos and components are
        held fixed, which points are control or check points.
    rng : numpy.random.Generator or seed
        The only source of the observation errors and approximations, e.g.
        ``np.random.default_rng([seed, case])``; a seed is passed to
        ``np.random.default_rng``.
    approximations : Approximations, optional
        Perturbation of the initial approximations; default
        ``Approximations()``.
    truth : TrueBlock, optional
        ``true_block(config)``, computed once for many cases.

    Returns
    -------
    SimulatedBlock

    Notes
    -----
    Image coordinates, tracked positions, ranges, attitudes and control
    coordinates are the truth plus independent normal errors of the stated σ
    (tracking as its model says). Held components and check points are exact.
    Free orientation components start from the truth plus
    ``approximations``; pass points start without coordinates unless
    ``approximations.point_sigma`` is given.
    """
    if truth is None:
        truth = true_block(config)
    elif truth.config != config:
        raise InputError("generate: the truth was made for another flight configuration")
    if not isinstance(errors, ObservationErrors):
        raise InputError(f"generate: errors must be an ObservationErrors, got {type(errors).__name__}")
    approximations = Approximations() if approximations is None else approximations
    rs = _streams(rng)
    t = truth
    n, m = t.n_photos, t.n_points
    photo_pos = {p: k for k, p in enumerate(t.photo_ids)}

    fixed = np.zeros((n, 6), dtype=bool)
    for p in errors.fixed_photos:
        if p not in photo_pos:
            raise InputError(f"observation errors: fixed photo {_shown(p, 40)} is not a photo of the block (1 … {n})",
                             field="fixed_photos")
        fixed[photo_pos[p]] = True
    for p, mask in errors.fixed_components:
        if p not in photo_pos:
            raise InputError(f"observation errors: fixed components of unknown photo {_shown(p, 40)} (photos 1 … {n})",
                             field="fixed_components")
        fixed[photo_pos[p]] |= mask

    control = _select(errors.control, t, "control")
    check = _select(errors.check, t, "check")
    if set(control) & set(check):
        raise InputError(f"observation errors: point {_shown(sorted(set(control) & set(check))[0], 40)} is both "
                         "control and check point", field="check")
    pt_pos = {p: k for k, p in enumerate(t.point_ids)}
    is_check = np.zeros(m, dtype=bool)
    is_check[[pt_pos[p] for p in check]] = True

    # Every stream draws the same amount whatever is switched on, so each
    # kind of error of a case is fixed by (seed, case) alone.
    img = t.xy + errors.image_sigma * rs["image"].standard_normal(t.xy.shape)
    z_alt = rs["altimeter"].standard_normal(n)
    z_att = rs["attitude"].standard_normal((n, 3))
    z_ctrl = rs["control"].standard_normal((m, 3))
    z_eo = rs["approximations"].standard_normal((n, 6))
    z_pt = rs["approximations"].standard_normal((m, 3))

    # Tracking: each strip an orbit of its own, with its epoch at its first
    # exposure; drawn for all stations, then the tracked ones taken.
    stations = None
    tracked = np.zeros(0, dtype=int)
    model = errors.tracking
    if model is not None:
        drawn = errors.tracking_truth or model
        if isinstance(drawn, TrackingModel):
            e = np.concatenate([drawn.draw(rs["tracking"], t.step[t.strip == s])
                                for s in range(t.config.strips)])
        else:
            e = drawn * rs["tracking"].standard_normal((n, 3))
        if isinstance(model, TrackingModel) or isinstance(drawn, TrackingModel):
            tracked = np.flatnonzero(~fixed[:, :3].all(axis=1) & (t.step > 0))
        else:
            tracked = np.flatnonzero(~fixed[:, :3].all(axis=1))
        if tracked.size:
            if isinstance(model, TrackingModel):
                blocks = [model.prior_covariance(t.step[tracked[t.strip[tracked] == s]])
                          for s in range(t.config.strips) if np.any(t.strip[tracked] == s)]
                if all(b.ndim == 3 for b in blocks):
                    cov = np.concatenate(blocks)
                else:                             # joint: block diagonal over the strips' orbits
                    full = [b if b.ndim == 2 else b[0] for b in blocks]
                    cov = np.zeros((3 * tracked.size,) * 2)
                    o = 0
                    for b in full:
                        cov[o:o + len(b), o:o + len(b)] = b
                        o += len(b)
            else:
                cov = np.eye(3) * model ** 2
            stations = StationPriors([t.photo_ids[i] for i in tracked], t.orientation[tracked, :3] + e[tracked], cov)

    # Altimeter: to the non-check point imaged nearest each photo centre.
    ranges = None
    ranged = np.zeros(0, dtype=int)
    range_points: list[str] = []
    if errors.altimeter_sigma is not None:
        target = t.centre_point.copy()
        if is_check[target].any():
            dist = np.hypot(*(t.xy - t.interior[:2]).T)
            dist[is_check[t.obs_point]] = np.inf
            for i in np.flatnonzero(is_check[target]):
                rows = np.flatnonzero(t.obs_photo == i)
                if not np.isfinite(dist[rows]).any():
                    raise InputError(f"observation errors: photo {t.photo_ids[i]} images only check points; "
                                     "it has no range target", field="check")
                target[i] = t.obs_point[rows[np.argmin(dist[rows])]]
        ranged = np.arange(n)
        true_r = np.linalg.norm(t.points[target] - t.orientation[:, :3], axis=1)
        range_points = [t.point_ids[j] for j in target]
        ranges = Ranges(list(t.photo_ids), range_points, true_r + errors.altimeter_sigma * z_alt,
                        errors.altimeter_sigma)

    attitudes = None
    attituded = np.zeros(0, dtype=int)
    if errors.attitude_sigma is not None:
        attituded = np.flatnonzero(~fixed[:, 3:].all(axis=1))
        if attituded.size:
            sd = np.array(errors.attitude_sigma)
            attitudes = AttitudePriors([t.photo_ids[i] for i in attituded],
                                       t.orientation[attituded, 3:] + sd * z_att[attituded], sd)

    # Initial approximations: truth where held, perturbed elsewhere.
    spread = np.r_[[approximations.position_sigma] * 3, [approximations.attitude_sigma] * 3]
    eo0 = np.where(fixed, t.orientation, t.orientation + spread * z_eo)
    photos = [Photo(t.photo_ids[i], _CAMERA_ID, eo0[i], fixed=fixed[i]) for i in range(n)]

    ctrl = set(control)
    csig = None if errors.control_sigma is None else np.array(errors.control_sigma)
    points = []
    for j, pid in enumerate(t.point_ids):
        if pid in ctrl:
            if csig is None:
                points.append(Point(pid, t.points[j], "control"))
            else:
                points.append(Point(pid, t.points[j] + csig * z_ctrl[j], "control", csig))
        elif is_check[j]:
            points.append(Point(pid, t.points[j], "check"))
        elif approximations.point_sigma is not None:
            points.append(Point(pid, t.points[j] + approximations.point_sigma * z_pt[j], "pass"))
        else:
            points.append(Point(pid, None, "pass"))

    image = ImageObservations([t.photo_ids[i] for i in t.obs_photo], [t.point_ids[j] for j in t.obs_point], img,
                              np.eye(2) * errors.image_sigma ** 2)
    block = BlockInput([Camera(_CAMERA_ID, t.interior)], photos, points, image, stations=stations,
                       attitudes=attitudes, ranges=ranges, sigma0=errors.image_sigma)
    return SimulatedBlock(block=block, truth=t, errors=errors, approximations=approximations, fixed=fixed,
                          control_ids=control, check_ids=check, tracked=tracked, ranged=ranged,
                          attituded=attituded, range_points=range_points)
