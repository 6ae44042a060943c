"""What a block is made of: cameras, photos, points and observations, in SI units.

Everything here is plain data with a little checking; :func:`sapgo.bundle.adjust`
turns it into one least-squares problem. Lengths in metres (image
coordinates, x_p, y_p and f too), angles in radians, covariances in the squares
of those. Ids are strings and unique within their kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from ..errors import InputError

#: Components of an exposure station, in the order of the parameter blocks.
EO_COMPONENTS = ("X_c", "Y_c", "Z_c", "omega", "phi", "kappa")
#: Components of a camera's interior orientation.
IO_COMPONENTS = ("x_p", "y_p", "f")
ROLES = ("control", "horizontal", "vertical", "pass", "check")
#: Control roles and the components (0 X, 1 Y, 2 Z) each holds known.
CONTROL_ROLES = {"control": (0, 1, 2), "horizontal": (0, 1), "vertical": (2,)}


def _cov3(value, what: str, n: int = 3) -> np.ndarray:
    """σ (n,) or a covariance (n, n) as a covariance."""
    a = np.asarray(value, dtype=float)
    if a.shape == (n,):
        a = np.diag(a ** 2)
    if a.shape != (n, n):
        raise InputError(f"{what}: expected {n} standard errors or an {n}×{n} covariance, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: the covariance has non-finite entries")
    if not np.allclose(a, a.T, rtol=1e-10, atol=0.0):
        raise InputError(f"{what}: the covariance is not symmetric")
    if not np.linalg.eigvalsh(a).min() > 0:
        raise InputError(f"{what}: the covariance is not positive definite")
    return a


@dataclass
class Camera:
    """A camera's interior orientation.

    Attributes
    ----------
    id : str
    interior : array (3,)
        x_p, y_p, f [m]: principal point and focal length of Eq. (2.21).
    mode : {"fixed", "weighted", "free"}
        Held at ``interior``; weighted towards it by ``covariance``; or an
        unknown with ``interior`` as its approximation.
    covariance : array (3,) of σ or (3, 3), optional
        Of a weighted camera [m, m²].
    """

    id: str
    interior: Sequence[float] | np.ndarray
    mode: Literal["fixed", "weighted", "free"] = "fixed"
    covariance: Sequence[float] | np.ndarray | None = None

    def __post_init__(self) -> None:
        self.id = str(self.id)
        self.interior = np.asarray(self.interior, dtype=float).reshape(3)
        if self.mode not in ("fixed", "weighted", "free"):
            raise InputError(f"camera '{self.id}': mode must be fixed, weighted or free, got {self.mode!r}")
        if not np.all(np.isfinite(self.interior)) or self.interior[2] == 0:
            raise InputError(f"camera '{self.id}': x_p, y_p, f must be finite and f non-zero")
        if self.mode == "weighted":
            if self.covariance is None:
                raise InputError(f"camera '{self.id}': a weighted camera needs its covariance")
            self.covariance = _cov3(self.covariance, f"camera '{self.id}'")


@dataclass
class Photo:
    """An exposure: its camera and (approximate) exterior orientation.

    Attributes
    ----------
    id : str
    camera : str
    orientation : array (6,)
        X_c, Y_c, Z_c [m], ω, φ, κ [rad] (Eq. 4.1): approximations, or the
        held values of fixed components.
    fixed : bool or sequence of 6 bool
        Components held fixed (True: all six, as the seeds held the first photo).
    """

    id: str
    camera: str
    orientation: Sequence[float] | np.ndarray
    fixed: bool | Sequence[bool] = False

    def __post_init__(self) -> None:
        self.id, self.camera = str(self.id), str(self.camera)
        self.orientation = np.asarray(self.orientation, dtype=float).reshape(6)
        if not np.all(np.isfinite(self.orientation)):
            raise InputError(f"photo '{self.id}': the exterior orientation must be finite")
        self.fixed = np.broadcast_to(np.asarray(self.fixed, dtype=bool), (6,)).copy()


@dataclass
class Point:
    """A ground point.

    Attributes
    ----------
    id : str
    xyz : array (3,) or None
        Known coordinates (control and check points) or approximations (pass
        points; None or NaN: computed by intersection from the approximate
        orientations) [m]. For horizontal and vertical control the unknown
        components (Z, resp. X and Y) may be None or NaN (approximated by
        intersection, like a pass point); finite ones are taken as
        approximations.
    role : {"control", "horizontal", "vertical", "pass", "check"}
        Control points enter the adjustment with their known coordinates
        (weighted by ``covariance``, Eq. 2.26, or held fixed when it is None):
        all three for ``"control"``, X and Y for ``"horizontal"``, Z for
        ``"vertical"``; the other components are unknowns like those of a
        pass point. Check points are left out and intersected afterwards from
        their image coordinates with the adjusted orientations.
    covariance : optional
        Of the known coordinates [m, m²]: σ (3,) or (3, 3) for control and
        check points; for horizontal control σ (2,) or (2, 2) of X, Y, for
        vertical control σ (scalar or (1,)) or (1, 1) of Z. A (3,) σ or a
        (3, 3) covariance is also accepted for those two, of which the block
        of the known components is used. Stored as the covariance of the known
        components only. For a check point it enters the σ of its true error.
    """

    id: str
    xyz: Sequence[float] | np.ndarray | None
    role: Literal["control", "horizontal", "vertical", "pass", "check"] = "pass"
    covariance: Sequence[float] | np.ndarray | None = None

    def __post_init__(self) -> None:
        self.id = str(self.id)
        if self.role not in ROLES:
            raise InputError(f"point '{self.id}': role must be one of {', '.join(ROLES)}, got {self.role!r}")
        xyz = np.full(3, np.nan) if self.xyz is None else np.asarray(self.xyz, dtype=float).reshape(3)
        known = self.known
        if self.role in ("horizontal", "vertical"):
            if not np.all(np.isfinite(xyz[list(known)])):
                raise InputError(f"point '{self.id}': a {self.role} control point needs finite known "
                                 f"{', '.join('XYZ'[j] for j in known)}")
        elif self.role != "pass" and not np.all(np.isfinite(xyz)):
            raise InputError(f"point '{self.id}': a {self.role} point needs finite known coordinates")
        elif np.any(np.isfinite(xyz)) and not np.all(np.isfinite(xyz)):
            raise InputError(f"point '{self.id}': give all three coordinates or none")
        self.xyz = xyz
        if self.covariance is not None:
            n = len(known)
            a = np.asarray(self.covariance, dtype=float)
            if n < 3:
                if a.shape == (3,):
                    a = a[list(known)]
                elif a.shape == (3, 3):
                    a = a[np.ix_(known, known)]
                elif n == 1 and a.shape == ():
                    a = a.reshape(1)
            self.covariance = _cov3(a, f"point '{self.id}'", n)

    @property
    def known(self) -> tuple[int, ...]:
        """Components (0 X, 1 Y, 2 Z) whose values are known: those held or
        weighted for control, all three for check points, none for pass points."""
        return CONTROL_ROLES.get(self.role, (0, 1, 2) if self.role == "check" else ())

    @property
    def is_control(self) -> bool:
        return self.role in CONTROL_ROLES

    @property
    def weighted(self) -> bool:
        return self.is_control and self.covariance is not None


def _ids(values: Sequence, n: int, what: str) -> list[str]:
    out = [str(v) for v in values]
    if len(out) != n:
        raise InputError(f"{what}: {len(out)} ids for {n} observations")
    return out


def _stack_cov(cov, n: int, m: int, what: str) -> np.ndarray:
    """Covariances (n, m, m), or σ (n, m), or one (m, m) / (m,) for all."""
    c = np.asarray(cov, dtype=float)
    if c.shape == (m,):
        c = np.diag(c ** 2)
    if c.shape == (m, m):
        c = np.broadcast_to(c, (n, m, m))
    if c.shape == (n, m):
        c = c[:, :, None] * np.eye(m) * c[:, None, :]
    if c.shape != (n, m, m):
        raise InputError(f"{what}: covariance must have shape ({n}, {m}, {m}), ({n}, {m}), ({m}, {m}) or ({m},); "
                         f"got {c.shape}")
    return np.array(c)


@dataclass
class ImageObservations:
    """Measured image coordinates, one row per (photo, point).

    Attributes
    ----------
    photo, point : sequences of str, length n
    xy : array (n, 2) [m], camera frame of Eq. (2.21)
    covariance : array (n, 2, 2) [m²] (or per-axis σ (n, 2), or one for all)
    """

    photo: Sequence[str]
    point: Sequence[str]
    xy: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        self.xy = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        n = len(self.xy)
        self.photo, self.point = _ids(self.photo, n, "image observations"), _ids(self.point, n, "image observations")
        self.covariance = _stack_cov(self.covariance, n, 2, "image observations")

    def __len__(self) -> int:
        return len(self.xy)


@dataclass
class StationPriors:
    """Measured exposure-station positions (orbit tracking).

    Attributes
    ----------
    photo : sequence of str, length n
    xyz : array (n, 3) [m]
    covariance : array (n, 3, 3) [m²] (or σ (n, 3), or one for all), or the
        joint (3n, 3n) covariance of all stations, rows in photo order then
        X_c, Y_c, Z_c — for tracking errors correlated along the orbit.
    """

    photo: Sequence[str]
    xyz: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        self.xyz = np.asarray(self.xyz, dtype=float).reshape(-1, 3)
        n = len(self.xyz)
        self.photo = _ids(self.photo, n, "station positions")
        c = np.asarray(self.covariance, dtype=float)
        if c.shape == (3 * n, 3 * n) and n > 1:
            if not (np.all(np.isfinite(c)) and np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() > 0):
                raise InputError("station positions: the joint covariance is not symmetric positive definite")
            self.covariance = c
        else:
            self.covariance = _stack_cov(self.covariance, n, 3, "station positions")

    def __len__(self) -> int:
        return len(self.xyz)


@dataclass
class AttitudePriors:
    """Measured camera attitudes ω, φ, κ (stellar camera).

    Attributes
    ----------
    photo : sequence of str, length n
    angles : array (n, 3) [rad]
    covariance : array (n, 3, 3) [rad²] (or σ (n, 3), or one for all)
    """

    photo: Sequence[str]
    angles: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        self.angles = np.asarray(self.angles, dtype=float).reshape(-1, 3)
        n = len(self.angles)
        self.photo = _ids(self.photo, n, "attitudes")
        self.covariance = _stack_cov(self.covariance, n, 3, "attitudes")

    def __len__(self) -> int:
        return len(self.angles)


@dataclass
class Ranges:
    """Camera-to-ground ranges (laser altimeter).

    Attributes
    ----------
    photo, point : sequences of str, length n
    distance : array (n,) [m]
    sigma : array (n,) or float [m]
    """

    photo: Sequence[str]
    point: Sequence[str]
    distance: np.ndarray
    sigma: np.ndarray | float

    def __post_init__(self) -> None:
        self.distance = np.asarray(self.distance, dtype=float).reshape(-1)
        n = self.distance.size
        self.photo, self.point = _ids(self.photo, n, "ranges"), _ids(self.point, n, "ranges")
        self.sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), (n,)).copy()

    def __len__(self) -> int:
        return self.distance.size


#: Surface observation kinds and the points each observation names, in order.
SURFACE_KINDS = {
    "distance": ("from", "to"),                 # horizontal distance [m]
    "slope_distance": ("from", "to"),           # spatial distance mark to mark [m]
    "azimuth": ("from", "to"),                  # grid azimuth, clockwise from +Y (north) [rad]
    "horizontal_angle": ("at", "from", "to"),   # clockwise from the backsight to the foresight [rad]
    "height_difference": ("from", "to"),        # Z_to − Z_from [m]
    "vertical_angle": ("from", "to"),           # elevation above the horizon, positive up [rad]
    "zenith_angle": ("from", "to"),             # from the zenith, π/2 − vertical angle [rad]
}
#: Surface kinds whose values and σ are angles.
ANGLE_KINDS = ("azimuth", "horizontal_angle", "vertical_angle", "zenith_angle")


@dataclass
class SurfaceObservations:
    """Geodetic observations on the ground (Wong 1974, §3.1, input 3).

    Attributes
    ----------
    kind : str
        One of :data:`SURFACE_KINDS`: ``"distance"`` (horizontal),
        ``"slope_distance"``, ``"azimuth"``, ``"horizontal_angle"``,
        ``"height_difference"``, ``"vertical_angle"`` (elevation, positive
        up), ``"zenith_angle"`` — both mark to mark, no instrument or target
        height, no curvature or refraction.
    points : sequence of tuples of str, length n
        The points of each observation: (from, to), or (at, from, to) for a
        horizontal angle (measured clockwise at ``at`` from ``from`` to ``to``).
    observed : array (n,)
        [m] or [rad].
    sigma : array (n,) or float
        Standard errors, same units.
    """

    kind: str
    points: Sequence[Sequence[str]]
    observed: np.ndarray
    sigma: np.ndarray | float

    def __post_init__(self) -> None:
        if self.kind not in SURFACE_KINDS:
            raise InputError(f"surface observations: unknown kind {self.kind!r}; expected one of "
                             f"{', '.join(SURFACE_KINDS)}")
        k = len(SURFACE_KINDS[self.kind])
        self.points = [tuple(str(x) for x in p) for p in self.points]
        self.observed = np.asarray(self.observed, dtype=float).reshape(-1)
        n = self.observed.size
        if len(self.points) != n or any(len(p) != k for p in self.points):
            raise InputError(f"{self.kind}: give {k} points for each of the {n} observations")
        self.sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), (n,)).copy()
        if not (np.all(np.isfinite(self.observed)) and np.all(np.isfinite(self.sigma)) and np.all(self.sigma > 0)):
            raise InputError(f"{self.kind}: values must be finite and σ > 0")
        for p in self.points:
            if len(set(p)) != len(p):
                raise InputError(f"{self.kind} {'→'.join(p)}: the points must differ")

    def __len__(self) -> int:
        return self.observed.size


@dataclass
class BlockInput:
    """A photogrammetric block with its geodetic and auxiliary data (SI units).

    Attributes
    ----------
    cameras : sequence of Camera
    photos : sequence of Photo
        In input order: validity summaries compress consecutive photos into
        ranges in this order ("stations 8–11").
    points : sequence of Point
        Control, pass and check points.
    image : ImageObservations
    stations : StationPriors, optional
    attitudes : AttitudePriors, optional
    ranges : Ranges, optional
    surface : sequence of SurfaceObservations, optional
        Distances, azimuths, horizontal angles and height differences between
        ground points. Points they name are kept in a parameter set of their
        own, not eliminated (an observation touches two or three of them).
    sigma0 : float, optional
        A priori σ0 [m of image coordinate]; default the σ_x of the first
        image observation.
    """

    cameras: Sequence[Camera]
    photos: Sequence[Photo]
    points: Sequence[Point]
    image: ImageObservations
    stations: StationPriors | None = None
    attitudes: AttitudePriors | None = None
    ranges: Ranges | None = None
    surface: Sequence[SurfaceObservations] = ()
    sigma0: float | None = None
