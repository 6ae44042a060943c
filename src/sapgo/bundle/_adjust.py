"""SAPGO-A: the simultaneous adjustment of photogrammetric and geodetic
observations (Wong 1974, §2.2 and §3.1).

One least-squares problem holds the exterior orientation of every photo, the
ground coordinates of every control and pass point (eliminated point by point,
Brown's reduction, Eqs. 2.1–2.4) and the interior orientation of every camera;
its observations are the image coordinates (Eq. 2.21), the control
coordinates (Eq. 2.26), and the auxiliary data of §3.1: exposure-station
positions (tracking), attitudes (stellar camera) and camera-to-ground ranges
(laser altimeter), each with its own covariance. Check points are not in the
adjustment: afterwards each is intersected from its own image coordinates with
the adjusted orientations, and its true error is reported against a σ that
includes the uncertainty of those orientations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import functools

import numpy as np

from ..errors import InputError, RankDeficiencyError
from ..geometry import rotation_matrix
from ..geometry.camera import collinearity
from ..lsq import LeastSquaresResult, Problem, Scale, SCALES, Stop, Verdict, solve, whitener
from ..observations import (azimuth_group, height_difference_group, horizontal_angle_group,
                            horizontal_distance_group, slope_distance_group, vertical_angle_group)
from ..observations.attitude import attitude_group
from ..observations.camera_range import range_group
from ..observations.image import image_group
from ..observations.station import station_position_group
from ._datum import diagnose
from ._input import CONTROL_ROLES, EO_COMPONENTS, IO_COMPONENTS, SURFACE_KINDS, BlockInput

STATIONS, POINTS, CAMERAS = "stations", "points", "cameras"
#: Ground points named by surface observations: a set of their own, not eliminated.
SURVEY = "survey points"
_SURFACE_GROUPS = {
    "distance": (horizontal_distance_group, "horizontal distances"),
    "slope_distance": (slope_distance_group, "slope distances"),
    "azimuth": (azimuth_group, "azimuths"),
    "horizontal_angle": (horizontal_angle_group, "horizontal angles"),
    "height_difference": (height_difference_group, "height differences"),
    "vertical_angle": (vertical_angle_group, "vertical angles"),
    "zenith_angle": (functools.partial(vertical_angle_group, zenith=True), "zenith angles"),
}
XYZ = ("X", "Y", "Z")
#: Component symbols for reports.
SYMBOLS = {"X_c": "X_c", "Y_c": "Y_c", "Z_c": "Z_c", "omega": "ω", "phi": "φ", "kappa": "κ",
           "X": "X", "Y": "Y", "Z": "Z", "x_p": "x_p", "y_p": "y_p", "f": "f"}


@dataclass
class BundleResult:
    """Outcome of :func:`adjust`. SI units (m, rad); σ in the scaling ``scale``
    unless named ``*_apriori``.

    Attributes
    ----------
    lsq : LeastSquaresResult
        The engine's result: iteration history, σ0, full covariance, Wong's test.
    scale : {"a posteriori", "a priori"}
    photo_ids, photo_cameras : list of str
        In input order.
    orientation : ndarray (n, 6)
        Adjusted X_c, Y_c, Z_c, ω, φ, κ.
    orientation_std, orientation_std_apriori : ndarray (n, 6)
        0 for fixed components.
    orientation_covariance : ndarray (n, 6, 6)
    orientation_fixed : ndarray of bool (n, 6)
    orientation_last_correction : ndarray (n, 6)
        Correction applied in the last iteration (0 for fixed components).
    orientation_flagged : ndarray of bool (n, 6)
        Wong's test fails: ``|last correction| > σ``.
    camera_ids, camera_modes : list of str
    interior, interior_std : ndarray (m, 3)
        x_p, y_p, f and their σ (0 for fixed cameras).
    interior_flagged : ndarray of bool (m, 3)
    point_ids, point_roles : list of str
        The control and pass points in the adjustment, in input order.
    points, points_std, points_std_apriori : ndarray (k, 3)
    points_covariance : ndarray (k, 3, 3)
        Eq. (2.4): each point's own block of σ0²N⁻¹.
    points_fixed, points_flagged : ndarray of bool (k, 3)
    points_last_correction : ndarray (k, 3)
    ellipsoid_axes : ndarray (k, 3)
        Semi-axes of the 1σ error ellipsoid, largest first: the square roots of
        the eigenvalues of ``points_covariance``.
    ellipsoid_vectors : ndarray (k, 3, 3)
        ``ellipsoid_vectors[j, a]`` is the unit vector of semi-axis ``a``, with
        a non-negative Z component.
    ellipsoid_azimuth, ellipsoid_elevation : ndarray (k,)
        Of the major axis [rad]: azimuth clockwise from +Y (north) towards +X
        (east), elevation above the X–Y plane. NaN for fixed points.
    control_ids : list of str
        Control points of every role ("control", "horizontal", "vertical").
    control_known, control_residuals : ndarray (c, 3)
        Given coordinates of the control points, and adjusted minus given;
        NaN in the components a horizontal (Z) or vertical (X, Y) control
        point does not know.
    check_ids : list of str
    check_known, check_computed, check_errors : ndarray (c, 3)
        Known coordinates, intersected coordinates, and computed − known.
    check_covariance : ndarray (c, 3, 3)
        Of the error: the intersection's own (image coordinates), the
        adjusted orientations' propagated through it, and the known
        coordinates' stated covariance.
    check_std, check_z : ndarray (c, 3)
        σ of the error and error/σ.
    check_rays : ndarray of int (c,)
    image_photo, image_point : list of str
        The image observations of the adjustment, in input order.
    image_residuals : ndarray (n_obs, 2)
        Computed minus measured image coordinates [m].
    surface_kind, surface_ids : list of str
        Kind and points ("A→B", "at:from→to") of every surface observation.
    surface_observed, surface_sigma, surface_residuals : ndarray (s,)
        Observed value, σ and computed − observed [m or rad].
    point_location : list of (str, int)
        Parameter set and block of every point of ``point_ids`` in the
        engine's problem (``"points"``, eliminated, or ``"survey points"``).
    counts : dict of str to int
    validity_text : str
        Wong's test in words by station, point and camera ids.
    notes : list of str
    geometry : list of str
        Weak directions of the block, in words (:func:`weak_geometry`); empty
        when none was found.
    """

    lsq: LeastSquaresResult
    scale: str
    photo_ids: list[str]
    photo_cameras: list[str]
    orientation: np.ndarray
    orientation_std: np.ndarray
    orientation_std_apriori: np.ndarray
    orientation_covariance: np.ndarray
    orientation_fixed: np.ndarray
    orientation_last_correction: np.ndarray
    orientation_flagged: np.ndarray
    camera_ids: list[str]
    camera_modes: list[str]
    interior: np.ndarray
    interior_std: np.ndarray
    interior_std_apriori: np.ndarray
    interior_flagged: np.ndarray
    point_ids: list[str]
    point_roles: list[str]
    points: np.ndarray
    points_std: np.ndarray
    points_std_apriori: np.ndarray
    points_covariance: np.ndarray
    points_fixed: np.ndarray
    points_flagged: np.ndarray
    points_last_correction: np.ndarray
    ellipsoid_axes: np.ndarray
    ellipsoid_vectors: np.ndarray
    ellipsoid_azimuth: np.ndarray
    ellipsoid_elevation: np.ndarray
    control_ids: list[str]
    control_known: np.ndarray
    control_residuals: np.ndarray
    check_ids: list[str]
    check_known: np.ndarray
    check_computed: np.ndarray
    check_errors: np.ndarray
    check_covariance: np.ndarray
    check_std: np.ndarray
    check_z: np.ndarray
    check_rays: np.ndarray
    image_photo: list[str]
    image_point: list[str]
    image_residuals: np.ndarray
    surface_kind: list[str]
    surface_ids: list[str]
    surface_observed: np.ndarray
    surface_sigma: np.ndarray
    surface_residuals: np.ndarray
    point_location: list[tuple[str, int]]
    counts: dict[str, int]
    validity_text: str
    notes: list[str] = field(default_factory=list)
    geometry: list[str] = field(default_factory=list)

    @property
    def sigma0(self) -> float:
        """Computed σ0 (m0), in the units of the a priori σ0 [m]."""
        return self.lsq.sigma0

    @property
    def sigma0_apriori(self) -> float:
        return self.lsq.sigma0_apriori

    def corrections_by_block(self, vector: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """An engine vector over the unknowns (e.g. one iteration's corrections)
        as arrays per photo (n, 6), point (k, 3) and camera (m, 3); NaN where
        a component is fixed."""
        index = self.lsq.problem.unknown_index()

        def take(idx: np.ndarray) -> np.ndarray:
            out = np.full(idx.shape, np.nan)
            out[idx >= 0] = vector[idx[idx >= 0]]
            return out
        pts = np.array([take(index[s][b]) for s, b in self.point_location]).reshape(-1, 3)
        return take(index[STATIONS]), pts, take(index[CAMERAS])

    def verdict(self, **kw: Any) -> Verdict:
        """The verdict ladder (:func:`sapgo.lsq.verdict`) with the block's weak geometry."""
        return self.lsq.verdict(self.scale, geometry=self.geometry, **kw)

    @property
    def reliable(self) -> bool:
        """Every rung of the verdict ladder passed: converged, σ0 consistent,
        every last correction below its σ (Wong 1974, §3.3.3), no weak geometry."""
        return self.verdict().reliable


# ---------------------------------------------------------------------------
# geometry helpers

def ray_directions(orientation: np.ndarray, interior: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Unit ground direction of the ray of each image point, shape (n, 3).

    Inverts Eq. (2.21): the camera-frame vector ``((x − x_p)/f, (y − y_p)/f, −1)``
    is ``Mᵀ d`` for the ground direction d.
    """
    M = rotation_matrix(orientation[:, 3], orientation[:, 4], orientation[:, 5]).reshape(-1, 3, 3)
    c = np.column_stack([(xy[:, 0] - interior[:, 0]) / interior[:, 2],
                         (xy[:, 1] - interior[:, 1]) / interior[:, 2], -np.ones(len(xy))])
    d = np.einsum("nij,nj->ni", M, c)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def linear_intersection(origins: np.ndarray, directions: np.ndarray, point: np.ndarray, n_points: int,
                        z_ref: float) -> np.ndarray:
    """Points closest (least squares) to their rays, shape (n_points, 3).

    A point with one ray, or rays too nearly parallel to intersect, is put
    where its first ray meets the plane Z = ``z_ref``.
    """
    P = np.eye(3) - directions[:, :, None] * directions[:, None, :]
    A = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    np.add.at(A, point, P)
    np.add.at(b, point, np.einsum("nij,nj->ni", P, origins))
    X = np.full((n_points, 3), np.nan)
    rays = np.bincount(point, minlength=n_points)
    eig = np.linalg.eigvalsh(A)
    ok = (rays >= 2) & (eig[:, 0] > 1e-6 * np.maximum(eig[:, -1], 1e-300))
    if ok.any():
        X[ok] = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    first = np.full(n_points, -1)
    first[point[::-1]] = np.arange(len(point))[::-1]
    for j in np.flatnonzero(~ok & (first >= 0)):
        o, d = origins[first[j]], directions[first[j]]
        t = (z_ref - o[2]) / d[2] if abs(d[2]) > 1e-9 else 1.0
        X[j] = o + t * d
    return X


def intersect(orientation: np.ndarray, interior: np.ndarray, xy: np.ndarray, covariance: np.ndarray,
              point: np.ndarray, x0: np.ndarray, max_iterations: int = 30
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """Space intersection of points from image coordinates, orientations held.

    Parameters
    ----------
    orientation, interior : ndarray (n, 6), (n, 3)
        Exterior and interior orientation of each observation's photo.
    xy, covariance : ndarray (n, 2), (n, 2, 2)
    point : int array (n,)
        Which point each observation images, 0 … k−1.
    x0 : ndarray (k, 3)
        Approximations.

    Returns
    -------
    X : ndarray (k, 3)
    N_inv : ndarray (k, 3, 3)
        ``(Jᵀ Σ⁻¹ J)⁻¹`` of each point: its a priori covariance with the
        orientations error-free.
    J_orientation, J_interior : ndarray (n, 3, 6), (n, 3, 3)
        Sensitivity of each observation's point to that observation's
        exterior and interior orientation, ``−N⁻¹ J_pᵀ Σ⁻¹ J_o``.
    converged : bool
    """
    k = len(x0)
    Linv = whitener(covariance, what="image coordinates of check points")
    X = np.array(x0, dtype=float)
    converged = False
    for _ in range(max_iterations):
        pred, Js, Jp, Ji = collinearity(orientation, X[point], interior)
        r = np.einsum("nij,nj->ni", Linv, pred - xy)
        Jw = np.einsum("nij,njk->nik", Linv, Jp)
        N = np.zeros((k, 3, 3))
        b = np.zeros((k, 3))
        np.add.at(N, point, np.einsum("nmi,nmj->nij", Jw, Jw))
        np.add.at(b, point, np.einsum("nmi,nm->ni", Jw, r))
        dX = -np.linalg.solve(N, b[:, :, None])[:, :, 0]
        X += dX
        sd = np.sqrt(np.diagonal(np.linalg.inv(N), axis1=1, axis2=2))
        if np.all(np.abs(dX) <= 1e-6 * sd + 1e-12 * np.abs(X)):
            converged = True
            break
    _, Js, Jp, Ji = collinearity(orientation, X[point], interior)
    Jw = np.einsum("nij,njk->nik", Linv, Jp)
    N = np.zeros((k, 3, 3))
    np.add.at(N, point, np.einsum("nmi,nmj->nij", Jw, Jw))
    N_inv = np.linalg.inv(N)
    Jws = np.einsum("nij,njk->nik", Linv, Js)
    Jwi = np.einsum("nij,njk->nik", Linv, Ji)
    G = -N_inv[point]                                           # (n, 3, 3)
    J_o = np.einsum("nij,nmj,nmk->nik", G, Jw, Jws)
    J_i = np.einsum("nij,nmj,nmk->nik", G, Jw, Jwi)
    return X, N_inv, J_o, J_i, converged


def error_ellipsoids(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Semi-axes (largest first), unit axis vectors (rows, Z ≥ 0), and the
    azimuth and elevation of the major axis [rad] of 1σ error ellipsoids."""
    cov = np.asarray(cov, dtype=float).reshape(-1, 3, 3)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    axes = np.sqrt(np.clip(w[:, ::-1], 0.0, None))
    vec = np.swapaxes(V[:, :, ::-1], 1, 2).copy()               # rows: axes
    az0 = np.arctan2(vec[..., 0], vec[..., 1])
    flip = (vec[..., 2] < -1e-12) | ((np.abs(vec[..., 2]) <= 1e-12) & ((az0 < 0) | (az0 >= np.pi)))
    vec[flip] *= -1.0
    major = vec[:, 0]
    az = np.mod(np.arctan2(major[:, 0], major[:, 1]), 2 * np.pi)
    el = np.arcsin(np.clip(major[:, 2], -1.0, 1.0))
    degenerate = ~(axes[:, 0] > 0)
    az[degenerate] = el[degenerate] = np.nan
    return axes, vec, az, el


# ---------------------------------------------------------------------------
# Wong's test in words

def compress_ids(ids: list[str], positions) -> str:
    """Ids at ``positions`` (indices into ``ids``, the input order), runs of
    three or more consecutive ones written as ranges: ``"2, 3, 8–11"``."""
    pos = sorted({int(p) for p in positions})
    out, i = [], 0
    while i < len(pos):
        j = i
        while j + 1 < len(pos) and pos[j + 1] == pos[j] + 1:
            j += 1
        if j - i >= 2:
            out.append(f"{ids[pos[i]]}–{ids[pos[j]]}")
        else:
            out.extend(ids[p] for p in pos[i:j + 1])
        i = j + 1
    return ", ".join(out)


def validity_words(lsq: LeastSquaresResult, groups: list[tuple[str, str, list[str], np.ndarray, tuple[str, ...]]],
                   scale: Scale) -> str:
    """Wong's test summarised by ids.

    ``groups`` holds, per kind of block: singular and plural noun
    ("station", "stations"), the block ids in input order, the flagged mask
    (n_blocks, size) and the component names.
    """
    parts = []
    total = 0
    for one, many, ids, flagged, comps in groups:
        rows = np.flatnonzero(flagged.any(axis=1))
        if not rows.size:
            continue
        total += int(flagged.sum())
        which = [SYMBOLS.get(c, c) for j, c in enumerate(comps) if flagged[rows, j].any()]
        parts.append(f"{one if rows.size == 1 else many} {compress_ids(ids, rows)} ({', '.join(which)})")
    if not parts:
        return lsq.validity_summary(scale)
    text = parts[0] if len(parts) == 1 else "; ".join(parts[:-1]) + " and " + parts[-1]
    return (f"Wong's test failed (last correction exceeds σ in {total} of {lsq.n_unknowns} "
            f"unknowns) for {text}")


# ---------------------------------------------------------------------------
# the adjustment

def _check_block(block: BlockInput) -> None:
    def unique(ids, what):
        seen = set()
        for i in ids:
            if i in seen:
                raise InputError(f"duplicate {what} id '{i}'")
            seen.add(i)
        return seen
    cams = unique([c.id for c in block.cameras], "camera")
    photos = unique([p.id for p in block.photos], "photo")
    points = unique([p.id for p in block.points], "point")
    if not block.photos:
        raise InputError("the block has no photos")
    for p in block.photos:
        if p.camera not in cams:
            raise InputError(f"photo '{p.id}': unknown camera '{p.camera}'")
    obs = block.image
    if not np.all(np.isfinite(obs.xy)):
        raise InputError(f"image observation {int(np.flatnonzero(~np.all(np.isfinite(obs.xy), axis=1))[0])}: "
                         "non-finite coordinates")
    pairs = set()
    for k, (ph, pt) in enumerate(zip(obs.photo, obs.point)):
        if ph not in photos:
            raise InputError(f"image observation {k} ({ph}/{pt}): unknown photo '{ph}'")
        if pt not in points:
            raise InputError(f"image observation {k} ({ph}/{pt}): unknown point '{pt}'")
        if (ph, pt) in pairs:
            raise InputError(f"image observation {k}: point '{pt}' measured twice on photo '{ph}'")
        pairs.add((ph, pt))
    seen = set(obs.photo)
    for p in block.photos:
        if p.id not in seen:
            raise InputError(f"photo '{p.id}' has no image observations")
    roles = {p.id: p.role for p in block.points}
    for what, pri in (("station positions", block.stations), ("attitudes", block.attitudes)):
        if pri is None:
            continue
        values = pri.xyz if what == "station positions" else pri.angles
        if not np.all(np.isfinite(values)):
            raise InputError(f"{what}: non-finite values")
        for ph in pri.photo:
            if ph not in photos:
                raise InputError(f"{what}: unknown photo '{ph}'")
    for sobs in block.surface:
        for pts in sobs.points:
            for pt in pts:
                if pt not in points:
                    raise InputError(f"{sobs.kind} {'→'.join(pts)}: unknown point '{pt}'")
                if roles[pt] == "check":
                    raise InputError(f"{sobs.kind} {'→'.join(pts)}: '{pt}' is a check point, which is not in "
                                     "the adjustment")
    if block.ranges is not None:
        r = block.ranges
        if not (np.all(np.isfinite(r.distance)) and np.all(r.distance > 0)):
            raise InputError("ranges: distances must be finite and positive")
        if not (np.all(np.isfinite(r.sigma)) and np.all(r.sigma > 0)):
            raise InputError("ranges: σ must be finite and positive")
        for ph, pt in zip(r.photo, r.point):
            if ph not in photos:
                raise InputError(f"range {ph}→{pt}: unknown photo '{ph}'")
            if pt not in points:
                raise InputError(f"range {ph}→{pt}: unknown point '{pt}'")
            if roles[pt] == "check":
                raise InputError(f"range {ph}→{pt}: '{pt}' is a check point, which is not in the adjustment")


def adjust(block: BlockInput, *, scale: Scale = "a posteriori",
           method: Literal["gauss-newton", "levenberg-marquardt"] = "gauss-newton", max_iterations: int = 50,
           stop: Stop = "corrections", correction_tol: float = 1e-3, sigma0_rtol: float = 0.01,
           rcond: float = 1e-12) -> BundleResult:
    """Adjust a photogrammetric block with its geodetic and auxiliary data.

    Parameters
    ----------
    block : BlockInput
        Cameras, photos, points and observations, SI units.
    scale : {"a posteriori", "a priori"}
        Scaling of the reported σ: by the computed σ0 (as SAPGO-A printed
        them) or by the predefined one.
    method, max_iterations, stop, correction_tol, sigma0_rtol, rcond
        Passed to :func:`sapgo.lsq.solve`: by default the iteration stops when
        every correction is below ``correction_tol``·σ; ``stop="wong1974"``
        is the seeds' rule.

    Returns
    -------
    BundleResult

    Raises
    ------
    InputError
        Unknown or duplicate ids, a photo without image observations, a range
        or surface observation to a check point, non-finite values,
        covariances not positive definite.
    DatumError
        The normal equations are singular: the free datum directions (e.g.
        "translation X, …, rotation about Z and scale") and any other
        undetermined parameters (e.g. a point seen on one photo) are named.
    """
    if scale not in SCALES:
        raise InputError(f"scale must be one of {SCALES}, got {scale!r}")
    _check_block(block)
    notes: list[str] = []
    cams = list(block.cameras)
    photos = list(block.photos)
    cam_pos = {c.id: k for k, c in enumerate(cams)}
    ph_pos = {p.id: k for k, p in enumerate(photos)}
    obs = block.image
    o_ph = np.array([ph_pos[p] for p in obs.photo], dtype=np.intp)
    o_cam = np.array([cam_pos[photos[i].camera] for i in o_ph], dtype=np.intp)
    eo0 = np.array([p.orientation for p in photos])
    io0 = np.array([c.interior for c in cams])

    # Which points enter the adjustment: control and pass points that some
    # observation touches. Check points are intersected afterwards. Points
    # named by surface observations form a set of their own (not eliminated:
    # one observation touches two or three of them).
    rays = {p.id: 0 for p in block.points}
    for pt in obs.point:
        rays[pt] += 1
    ranged = set(block.ranges.point) if block.ranges is not None else set()
    surveyed = {pt for sobs in block.surface for pts in sobs.points for pt in pts}
    touched = lambda p: rays[p.id] or p.id in ranged or p.id in surveyed  # noqa: E731
    adj = [p for p in block.points if p.role != "check" and touched(p)]
    for p in block.points:
        if p.role != "check" and not touched(p):
            kind = f"{p.role} control" if p.role in ("horizontal", "vertical") else f"{p.role} point"
            notes.append(f"{kind} {p.id} is not observed and is left out")
    if not adj:
        raise InputError("no control or pass point is observed: there is nothing to adjust")
    checks = [p for p in block.points if p.role == "check"]
    pt_pos = {p.id: k for k, p in enumerate(adj)}
    location: list[tuple[str, int]] = []
    members: dict[str, list[int]] = {POINTS: [], SURVEY: []}
    for k, p in enumerate(adj):
        s = SURVEY if p.id in surveyed else POINTS
        location.append((s, len(members[s])))
        members[s].append(k)
    in_adj = np.array([pt in pt_pos for pt in obs.point], dtype=bool)
    o_pt = np.array([pt_pos.get(pt, -1) for pt in obs.point], dtype=np.intp)

    # Approximate coordinates of pass points without them, and of the unknown
    # components of horizontal (Z) and vertical (X, Y) control: intersection
    # from the approximate orientations.
    xyz0 = np.array([p.xyz for p in adj]).reshape(-1, 3)
    known_z = [p.xyz[2] for p in block.points if np.isfinite(p.xyz[2])]
    z_ref = float(np.mean(known_z)) if known_z else 0.0
    missing = ~np.isfinite(xyz0)
    if missing.any():
        dirs = ray_directions(eo0[o_ph[in_adj]], io0[o_cam[in_adj]], obs.xy[in_adj])
        approx = linear_intersection(eo0[o_ph[in_adj], :3], dirs, o_pt[in_adj], len(adj), z_ref)
        xyz0[missing] = approx[missing]
        still = ~np.all(np.isfinite(xyz0), axis=1)
        if still.any():
            raise InputError(f"point '{adj[int(np.flatnonzero(still)[0])].id}' has no approximate coordinates "
                             "and no image observations to intersect it from")

    sigma0 = block.sigma0 if block.sigma0 is not None else float(np.sqrt(obs.covariance[0, 0, 0]))
    problem = Problem(sigma0=sigma0)
    problem.add_parameters(STATIONS, eo0.copy(), ids=[p.id for p in photos], components=EO_COMPONENTS,
                           fixed=np.array([p.fixed for p in photos]))
    fixed_pts = np.array([[p.is_control and p.covariance is None and j in p.known for j in range(3)] for p in adj],
                         dtype=bool).reshape(-1, 3)
    sets = [s for s in (POINTS, SURVEY) if members[s]]
    for s in sets:
        m = members[s]
        problem.add_parameters(s, xyz0[m], ids=[adj[k].id for k in m], components=XYZ, fixed=fixed_pts[m],
                               eliminate=s == POINTS)
    problem.add_parameters(CAMERAS, io0.copy(), ids=[c.id for c in cams], components=IO_COMPONENTS,
                           fixed=np.array([[c.mode == "fixed"] * 3 for c in cams], dtype=bool))
    sel = np.flatnonzero(in_adj)
    o_set = np.array([location[o_pt[k]][0] if o_pt[k] >= 0 else "" for k in range(len(o_pt))], dtype=object)
    o_blk = np.array([location[o_pt[k]][1] if o_pt[k] >= 0 else -1 for k in range(len(o_pt))], dtype=np.intp)
    image_groups: list[tuple[str, np.ndarray]] = []
    for s in sets:
        rows = sel[o_set[sel] == s]
        if not rows.size:
            continue
        name = "image coordinates" if s == POINTS else f"image coordinates of {s}"
        problem.add_observations(image_group(
            o_ph[rows], o_blk[rows], o_cam[rows], obs.xy[rows], obs.covariance[rows],
            ids=[f"{obs.photo[k]}/{obs.point[k]}" for k in rows], name=name, points=s))
        image_groups.append((name, rows))
    for s in sets:
        for role, comps in CONTROL_ROLES.items():
            weighted = [k for k in members[s] if adj[k].weighted and adj[k].role == role]
            if not weighted:
                continue
            what = "ground control" if role == "control" else f"{role} control"
            problem.add_prior(s, [location[k][1] for k in weighted],
                              np.array([adj[k].xyz[list(comps)] for k in weighted]),
                              np.array([adj[k].covariance for k in weighted]), components=list(comps),
                              name=what if s == POINTS else f"{what} of {s}")
    wcam = [k for k, c in enumerate(cams) if c.mode == "weighted"]
    if wcam:
        problem.add_prior(CAMERAS, wcam, io0[wcam], np.array([cams[k].covariance for k in wcam]),
                          name="camera calibration")
    if block.stations is not None and len(block.stations):
        st = block.stations
        problem.add_observations(station_position_group([ph_pos[p] for p in st.photo], st.xyz, st.covariance,
                                                        ids=list(st.photo)))
    if block.attitudes is not None and len(block.attitudes):
        a = block.attitudes
        problem.add_observations(attitude_group([ph_pos[p] for p in a.photo], a.angles, a.covariance,
                                                ids=list(a.photo)))
    if block.ranges is not None and len(block.ranges):
        r = block.ranges
        for s in sets:
            k = [i for i, pt in enumerate(r.point) if location[pt_pos[pt]][0] == s]
            if k:
                problem.add_observations(range_group(
                    [ph_pos[r.photo[i]] for i in k], [location[pt_pos[r.point[i]]][1] for i in k],
                    r.distance[k], r.sigma[k], ids=[f"{r.photo[i]}→{r.point[i]}" for i in k],
                    name="camera ranges" if s == POINTS else f"camera ranges to {s}", points=s))
    surface_groups: list[tuple[str, str, list[str], np.ndarray, np.ndarray]] = []
    for kind in SURFACE_KINDS:
        these = [sobs for sobs in block.surface if sobs.kind == kind and len(sobs)]
        if not these:
            continue
        pts = [p for sobs in these for p in sobs.points]
        val = np.concatenate([sobs.observed for sobs in these])
        sig = np.concatenate([sobs.sigma for sobs in these])
        cols = [[location[pt_pos[p[j]]][1] for p in pts] for j in range(len(SURFACE_KINDS[kind]))]
        ids = [f"{p[0]}:{p[1]}→{p[2]}" if kind == "horizontal_angle" else "→".join(p) for p in pts]
        make, name = _SURFACE_GROUPS[kind]
        problem.add_observations(make(*cols, val, sig, points=SURVEY, name=name, ids=ids))
        surface_groups.append((name, kind, ids, val, sig))

    n_img = np.bincount(o_ph, minlength=len(photos))
    rays_adj = np.bincount(o_pt[sel], minlength=len(adj))

    def describe_block(set_name: str, b: int, comps: list[str]) -> str:
        c = ", ".join(SYMBOLS.get(x, x) for x in comps)
        if set_name in (POINTS, SURVEY):
            k = members[set_name][b]
            n = int(rays_adj[k])
            return f"point {adj[k].id} ({c}; seen on {n} photo{'s' if n != 1 else ''})"
        if set_name == STATIONS:
            n = int(n_img[b])
            return f"photo {photos[b].id} ({c}; {n} image point{'s' if n != 1 else ''})"
        return f"camera {cams[b].id} ({c})"

    try:
        res = solve(problem, method=method, max_iterations=max_iterations, stop=stop,
                    correction_tol=correction_tol, sigma0_rtol=sigma0_rtol, rcond=rcond)
    except RankDeficiencyError as exc:
        places = [("photo", p.id, problem.parameter_sets[STATIONS].values[k, :3]) for k, p in enumerate(photos)]
        places += [("point", adj[k].id, problem.parameter_sets[s].values[b]) for k, (s, b) in enumerate(location)
                   if adj[k].is_control]
        raise diagnose(problem, exc, stations=STATIONS, points=sets, places=places,
                       describe_block=describe_block) from None

    # Per-parameter views of the engine's vectors.
    index = problem.unknown_index()
    flagged = res.validity(scale)
    last = res.last_correction

    def per_block(set_name: str, vec: np.ndarray, fill=0.0) -> np.ndarray:
        idx = index[set_name]
        out = np.full(idx.shape, fill, dtype=vec.dtype)
        out[idx >= 0] = vec[idx[idx >= 0]]
        return out

    def per_point(values: dict[str, np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
        """Arrays per set (blocks in set order) to one array over ``adj``."""
        first = next(iter(values.values()))
        out = np.zeros((len(adj),) + shape, dtype=first.dtype)
        for s, v in values.items():
            out[members[s]] = v
        return out

    st_cov = res.block_covariances(STATIONS, scale)
    pt_cov = per_point({s: res.block_covariances(s, scale) for s in sets}, (3, 3))
    pt_std0 = per_point({s: res.std(s, "a priori") for s in sets}, (3,))
    pts = per_point({s: res.values[s] for s in sets}, (3,))
    pt_flag = per_point({s: per_block(s, flagged, False) for s in sets}, (3,))
    pt_last = per_point({s: per_block(s, last) for s in sets}, (3,))
    axes, vecs, az, el = error_ellipsoids(pt_cov)
    ctrl = [k for k, p in enumerate(adj) if p.is_control]

    # Check points: intersected with the adjusted orientations held; σ of
    # the result from its own image coordinates and, propagated, from the
    # covariance of the orientations (and cameras) it was intersected with.
    factor = res.variance_factor if scale == "a posteriori" else 1.0
    check_ids, ck_known, ck_X, ck_C, ck_rays = [], [], [], [], []
    chk_pos = {p.id: k for k, p in enumerate(checks)}
    c_rows = np.array([chk_pos.get(pt, -1) for pt in obs.point], dtype=np.intp)
    c_rays = np.bincount(c_rows[c_rows >= 0], minlength=len(checks))
    usable = [k for k, p in enumerate(checks) if c_rays[k] >= 2]
    for k, p in enumerate(checks):
        if c_rays[k] < 2:
            notes.append(f"check point {p.id} is seen on {int(c_rays[k])} photo(s); it cannot be intersected")
    if usable:
        remap = -np.ones(len(checks), dtype=np.intp)
        remap[usable] = np.arange(len(usable))
        rows = np.flatnonzero((c_rows >= 0) & (remap[np.maximum(c_rows, 0)] >= 0))
        which = remap[c_rows[rows]]
        eo, io = res.values[STATIONS], res.values[CAMERAS]
        dirs = ray_directions(eo[o_ph[rows]], io[o_cam[rows]], obs.xy[rows])
        x0 = linear_intersection(eo[o_ph[rows], :3], dirs, which, len(usable), z_ref)
        X, N_inv, J_o, J_i, ok = intersect(eo[o_ph[rows]], io[o_cam[rows]], obs.xy[rows], obs.covariance[rows],
                                           which, x0)
        if not ok:
            notes.append("the intersection of the check points did not converge")
        for j, k in enumerate(usable):
            mine = np.flatnonzero(which == j)
            phs = sorted(set(o_ph[rows[mine]].tolist()))
            cms = sorted(set(o_cam[rows[mine]].tolist()))
            G = np.zeros((3, 6 * len(phs) + 3 * len(cms)))
            for r_ in mine:
                a = phs.index(int(o_ph[rows[r_]]))
                c = cms.index(int(o_cam[rows[r_]]))
                G[:, 6 * a:6 * a + 6] += J_o[r_]
                G[:, 6 * len(phs) + 3 * c:6 * len(phs) + 3 * c + 3] += J_i[r_]
            C_R = res.covariance_of([(STATIONS, i) for i in phs] + [(CAMERAS, i) for i in cms], scale)
            C = factor * N_inv[j] + G @ C_R @ G.T
            if checks[k].covariance is not None:
                C = C + checks[k].covariance
            check_ids.append(checks[k].id)
            ck_known.append(checks[k].xyz)
            ck_X.append(X[j])
            ck_C.append(C)
            ck_rays.append(int(c_rays[k]))
    ck_known = np.array(ck_known).reshape(-1, 3)
    ck_X = np.array(ck_X).reshape(-1, 3)
    ck_C = np.array(ck_C).reshape(-1, 3, 3)
    ck_err = ck_X - ck_known
    ck_std = np.sqrt(np.diagonal(ck_C, axis1=1, axis2=2)).reshape(-1, 3)

    st_flag = per_block(STATIONS, flagged, False)
    io_flag = per_block(CAMERAS, flagged, False)
    text = validity_words(res, [
        ("station", "stations", [p.id for p in photos], st_flag, EO_COMPONENTS),
        ("point", "points", [p.id for p in adj], pt_flag, XYZ),
        ("camera", "cameras", [c.id for c in cams], io_flag, IO_COMPONENTS)], scale)
    notes.extend(res.warnings)
    img_res = np.zeros((len(obs.xy), 2))
    for name, rows in image_groups:
        img_res[rows] = res.residuals[name]
    known = np.array([[adj[k].xyz[j] if j in adj[k].known else np.nan for j in range(3)]
                      for k in ctrl]).reshape(-1, 3)
    n_role = {r: sum(adj[k].role == r for k in ctrl) for r in CONTROL_ROLES}
    from ._weak import weak_geometry   # it names photos by compress_ids of this module
    geometry = weak_geometry(res, stations=STATIONS, points=sets, condition_limit=np.inf, scale=scale)
    counts = {
        "photos": len(photos), "photos_fixed": int(sum(p.fixed.all() for p in photos)),
        "cameras": len(cams), "control_points": n_role["control"],
        "control_points_fixed": int(sum(adj[k].covariance is None for k in ctrl if adj[k].role == "control")),
        "horizontal_control": n_role["horizontal"], "vertical_control": n_role["vertical"],
        "pass_points": sum(p.role == "pass" for p in adj), "check_points": len(check_ids),
        "image_observations": int(sel.size),
        "station_positions": 0 if block.stations is None else len(block.stations),
        "attitudes": 0 if block.attitudes is None else len(block.attitudes),
        "ranges": 0 if block.ranges is None else len(block.ranges),
        "surface_observations": int(sum(len(g[2]) for g in surface_groups)),
    }
    return BundleResult(
        lsq=res, scale=scale, photo_ids=[p.id for p in photos], photo_cameras=[p.camera for p in photos],
        orientation=res.values[STATIONS].copy(),
        orientation_std=np.sqrt(np.diagonal(st_cov, axis1=1, axis2=2)),
        orientation_std_apriori=res.std(STATIONS, "a priori"), orientation_covariance=st_cov,
        orientation_fixed=problem.parameter_sets[STATIONS].fixed.copy(),
        orientation_last_correction=per_block(STATIONS, last), orientation_flagged=st_flag,
        camera_ids=[c.id for c in cams], camera_modes=[c.mode for c in cams],
        interior=res.values[CAMERAS].copy(), interior_std=res.std(CAMERAS, scale),
        interior_std_apriori=res.std(CAMERAS, "a priori"), interior_flagged=io_flag,
        point_ids=[p.id for p in adj], point_roles=[p.role for p in adj], points=pts,
        points_std=np.sqrt(np.diagonal(pt_cov, axis1=1, axis2=2)), points_std_apriori=pt_std0,
        points_covariance=pt_cov, points_fixed=fixed_pts, points_flagged=pt_flag,
        points_last_correction=pt_last, ellipsoid_axes=axes, ellipsoid_vectors=vecs,
        ellipsoid_azimuth=az, ellipsoid_elevation=el,
        control_ids=[adj[k].id for k in ctrl], control_known=known,
        control_residuals=(pts[ctrl] - known).reshape(-1, 3),
        check_ids=check_ids, check_known=ck_known, check_computed=ck_X, check_errors=ck_err,
        check_covariance=ck_C, check_std=ck_std, check_z=ck_err / ck_std, check_rays=np.array(ck_rays, dtype=int),
        image_photo=[obs.photo[k] for k in sel], image_point=[obs.point[k] for k in sel],
        image_residuals=img_res[sel],
        surface_kind=[g[1] for g in surface_groups for _ in g[2]], surface_ids=[i for g in surface_groups for i in g[2]],
        surface_observed=np.concatenate([g[3] for g in surface_groups]) if surface_groups else np.zeros(0),
        surface_sigma=np.concatenate([g[4] for g in surface_groups]) if surface_groups else np.zeros(0),
        surface_residuals=(np.concatenate([res.residuals[g[0]][:, 0] for g in surface_groups])
                           if surface_groups else np.zeros(0)),
        point_location=location, counts=counts, validity_text=text, notes=notes, geometry=geometry)
