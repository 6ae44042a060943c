"""Simulated camera calibrations: predicted σ checked by true errors
(Wong 1975, "Camera calibration", Table 2).

The seeds' case is a return-beam-vidicon (RBV) television camera of ERTS-1:
a 126-mm lens with a narrow 16.2° field of view, 81 reseau points in a 9×9
array over the format, reseau coordinates measured with ±2 µm and the
directional angles α, β with ±2″, ±4″ and ±10″ (cases 1, 2, 3). The field
of view is taken across the diagonal of a square format (the RBV's is
square), so the format side is ``2 f tan(8.1°)/√2`` = 25.36 mm — the RBV's
one-inch (25.4 mm) vidicon — and the outer reseau points lie on its edges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..geometry import arcsec_to_rad
from ..statistics import SimulatedCases
from ._calibrate import calibrate
from ._model import ORIENTATION, directional_angles, interior_components

#: The seeds' camera: principal distance [m], field of view (diagonal) [rad], reseau array.
RBV_FOCAL_LENGTH = 0.126
RBV_FIELD_OF_VIEW = float(np.radians(16.2))
RBV_GRID = (9, 9)
#: σ of the reseau coordinates [m] and of the directional angles in cases 1, 2, 3 [arc-seconds].
RBV_RESEAU_SIGMA = 2e-6
WONG1975_ANGLE_SIGMA = (2.0, 4.0, 10.0)

# Bounds of a simulated calibration, so that it runs on a laptop and every σ
# is a standard error that carries information.
#: Most cases (as the command line's ``--cases``): a case of the RBV's 81
#: reseau points takes about 10 ms.
MAX_CASES = 1_000_000
#: Most reseau points along each axis of the array, and in all: a case of
#: 10 000 points takes about half a second.
MAX_GRID = 100
MAX_RESEAU_POINTS = 10_000
#: Principal distance [m]: 1 mm to 10 m.
FOCAL_LENGTH_RANGE = (1e-3, 10.0)
#: Field of view [rad]: above 0 and at most 170° (tan(fov/2) grows without
#: bound towards 180°).
MAX_FIELD_OF_VIEW = float(np.radians(170.0))
#: Largest seed: NumPy's generators take non-negative integers.
MAX_SEED = 2**63 - 1


def _check_entry(*, angle_sigma, reseau_sigma, cases, seed, f, field_of_view, grid, reseau, principal_point,
                 rotation, distortion_truth, n_distortion) -> tuple[np.ndarray, int, int]:
    """Validate the arguments of :func:`simulate_calibration`; return the
    true reseau [m], cases and seed. InputError, with ``field`` the
    argument at fault, for anything outside the bounds of the module."""
    def integer(v, name, low, high):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not low <= v <= high:
            shown = (f"an integer of about {int(v.bit_length() * 0.30103) + 1} digits"
                     if isinstance(v, int) and v.bit_length() > 200 else repr(v)[:40])
            raise InputError(f"simulated calibration: {name} must be an integer from {low} to {high}, got {shown}",
                             field=name)
        return int(v)

    def real(v, name):
        try:
            x = float(v) if not isinstance(v, (bool, str, bytes)) else float("nan")
        except (TypeError, ValueError, OverflowError):
            x = float("nan")
        if not np.isfinite(x):
            raise InputError(f"simulated calibration: {name} must be a finite number, got {repr(v)[:40]}",
                             field=name)
        return x

    cases, seed = integer(cases, "cases", 1, MAX_CASES), integer(seed, "seed", 0, MAX_SEED)
    f = real(f, "f")
    if not FOCAL_LENGTH_RANGE[0] <= f <= FOCAL_LENGTH_RANGE[1]:
        raise InputError(f"simulated calibration: f must lie between {FOCAL_LENGTH_RANGE[0]:g} and "
                         f"{FOCAL_LENGTH_RANGE[1]:g} m, got {f:g} m", field="f")
    fov = real(field_of_view, "field_of_view")
    if not 0 < fov <= MAX_FIELD_OF_VIEW:
        raise InputError(f"simulated calibration: field_of_view must lie in (0, {MAX_FIELD_OF_VIEW:.4g}] rad "
                         f"(170°), got {fov:g}", field="field_of_view")
    if reseau is None:
        if not isinstance(grid, (tuple, list)) or len(grid) != 2:
            raise InputError(f"simulated calibration: grid must be (nx, ny), got {repr(grid)[:40]}", field="grid")
        nx, ny = (integer(g, "grid", 1, MAX_GRID) for g in grid)
        if nx * ny < 3:
            raise InputError(f"simulated calibration: a {nx} × {ny} reseau has fewer than the three points a "
                             "calibration needs", field="grid")
        xy = reseau_grid(f, fov, (nx, ny))
    else:
        try:
            xy = np.asarray(reseau, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise InputError("simulated calibration: reseau must be an (n, 2) array of numbers",
                             field="reseau") from None
        if xy.ndim != 2 or xy.shape[1] != 2 or not 3 <= xy.shape[0] <= MAX_RESEAU_POINTS:
            raise InputError(f"simulated calibration: reseau must be 3 to {MAX_RESEAU_POINTS} points (n, 2), got "
                             f"shape {xy.shape}", field="reseau")
        if not (np.all(np.isfinite(xy)) and np.max(np.abs(xy)) <= 10 * f):
            # Beyond 10 f a ray is within 6° of the focal plane: no camera images it.
            raise InputError("simulated calibration: reseau coordinates must be finite and within 10 f of the "
                             "principal point", field="reseau")
    side = float(np.max(np.ptp(xy, axis=0)))
    angle = real(angle_sigma, "angle_sigma")
    if not (angle > 0 and angle * angle >= np.finfo(float).tiny and angle <= fov):
        raise InputError(f"simulated calibration: angle_sigma must be positive, with a normal square, and at most "
                         f"the field of view ({fov:.4g} rad), got {angle:g} rad", field="angle_sigma")
    rs = real(reseau_sigma, "reseau_sigma")
    if not (rs > 0 and rs * rs >= np.finfo(float).tiny and rs <= max(side, f)):
        raise InputError(f"simulated calibration: reseau_sigma must be positive, with a normal square, and at most "
                         f"the reseau's extent ({max(side, f):.4g} m), got {rs:g} m", field="reseau_sigma")
    pp = [real(v, "principal_point") for v in np.ravel(np.asarray(principal_point, dtype=object))]
    if len(pp) != 2 or max(map(abs, pp)) > f:
        raise InputError(f"simulated calibration: principal_point must be (x_p, y_p) within f of the origin, got "
                         f"{repr(principal_point)[:40]}", field="principal_point")
    rot = [real(v, "rotation") for v in np.ravel(np.asarray(rotation, dtype=object))]
    if len(rot) != 3:
        raise InputError(f"simulated calibration: rotation must be (ω, φ, κ), got {repr(rotation)[:40]}",
                         field="rotation")
    if distortion_truth is not None:
        d = [real(v, "distortion_truth") for v in np.ravel(np.asarray(distortion_truth, dtype=object))]
        if len(d) != n_distortion:
            raise InputError(f"simulated calibration: distortion_truth must give {n_distortion} value(s), got "
                             f"{len(d)}", field="distortion_truth")
    return xy, cases, seed


def format_side(f: float = RBV_FOCAL_LENGTH, field_of_view: float = RBV_FIELD_OF_VIEW) -> float:
    """Side of a square format whose diagonal subtends ``field_of_view`` at the
    perspective centre: ``2 f tan(fov/2) / √2`` [m]."""
    return float(2.0 * f * np.tan(field_of_view / 2.0) / np.sqrt(2.0))


def reseau_grid(f: float = RBV_FOCAL_LENGTH, field_of_view: float = RBV_FIELD_OF_VIEW,
                grid: Sequence[int] = RBV_GRID) -> np.ndarray:
    """Reseau points in a rectangular array over the square format, centred on
    the origin, row by row from the lower left; shape (nx·ny, 2) [m]."""
    nx, ny = (int(g) for g in grid)
    if nx < 1 or ny < 1:
        raise ValueError(f"grid must be at least 1 × 1, got {grid!r}")
    half = format_side(f, field_of_view) / 2.0
    xs = np.linspace(-half, half, nx) if nx > 1 else np.zeros(1)
    ys = np.linspace(-half, half, ny) if ny > 1 else np.zeros(1)
    return np.array([[x, y] for y in ys for x in xs])


@dataclass
class CalibrationSimulation(SimulatedCases):
    """K independent simulated calibrations of the same configuration.

    Arrays of shape (K, p) follow ``parameter_names`` (SI units, radians).

    Attributes
    ----------
    parameter_names : tuple of str
    truth : ndarray, shape (p,)
    reseau : ndarray, shape (n, 2)
        True reseau coordinates [m].
    angle_sigma, reseau_sigma : float
        σ of α, β [rad] and of the reseau coordinates [m].
    estimates, std, std_apriori, true_errors, last_corrections : ndarray, shape (K, p)
        ``std`` a posteriori (as the seeds' programs printed), ``std_apriori``
        from the stated σ alone.
    correlations : ndarray, shape (K, p, p)
    sigma0 : ndarray, shape (K,)
    status : list of str
    seed : int
    redundancy : int
    """

    parameter_names: tuple[str, ...]
    truth: np.ndarray
    reseau: np.ndarray
    angle_sigma: float
    reseau_sigma: float
    estimates: np.ndarray
    std: np.ndarray
    std_apriori: np.ndarray
    true_errors: np.ndarray
    last_corrections: np.ndarray
    correlations: np.ndarray
    sigma0: np.ndarray
    status: list[str]
    seed: int
    redundancy: int

    def index(self, name: str) -> int:
        return self.parameter_names.index(name)

    def max_last_correction(self) -> np.ndarray:
        """Largest |last correction| per parameter over all cases, shape (p,)."""
        return np.max(np.abs(self.last_corrections), axis=0) if self.cases else np.full(len(self.truth), np.nan)

    def mean_correlation(self, a: str, b: str) -> float:
        """Mean over converged cases of the correlation between two parameters."""
        r = self.correlations[self.converged][:, self.index(a), self.index(b)]
        return float(np.mean(r)) if r.size else float("nan")

    def within(self, k: float = 3.0, scale: str = "a posteriori") -> np.ndarray:
        """Fraction of converged cases whose true error is within kσ, per
        parameter, shape (p,); NaN (silently) when no case converged."""
        s = self._std(scale)
        ok = self.converged
        if not ok.any():
            return np.full(len(self.parameter_names), np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.mean(np.abs(self.true_errors[ok]) <= k * s[ok], axis=0)

    def all_within(self, k: float = 3.0, scale: str = "a posteriori") -> float:
        """Fraction of converged cases in which every parameter's true error
        is within kσ; NaN (silently) when no case converged."""
        s = self._std(scale)
        ok = self.converged
        if not ok.any():
            return float("nan")
        free = np.any(s > 0, axis=0)
        return float(np.mean(np.all(np.abs(self.true_errors[ok][:, free]) <= k * s[ok][:, free], axis=1)))


def simulate_calibration(*, angle_sigma: float = float(arcsec_to_rad(2.0)), reseau_sigma: float = RBV_RESEAU_SIGMA,
                         cases: int = 500, seed: int = 1975, f: float = RBV_FOCAL_LENGTH,
                         field_of_view: float = RBV_FIELD_OF_VIEW, grid: Sequence[int] = RBV_GRID,
                         reseau: np.ndarray | None = None, principal_point: Sequence[float] = (0.0, 0.0),
                         rotation: Sequence[float] = (0.0, 0.0, 0.0), distortion: Sequence[str] = (),
                         distortion_truth: Sequence[float] | None = None, **options) -> CalibrationSimulation:
    """Simulate calibrations and compare the predicted σ with the true errors.

    From the true interior orientation, the true rotation and the true reseau
    coordinates, compute error-free α, β by :func:`directional_angles`,
    perturb reseau coordinates and angles by their σ, calibrate, and keep σ,
    correlations, true errors and last corrections. Case ``c`` draws from
    ``numpy.random.default_rng([seed, c])`` — first the reseau errors (n × 2),
    then the angle errors (n × 2), both standard normal scaled by σ — so any
    case can be reproduced alone, and runs with different σ but the same seed
    share their draws (common random numbers).

    Parameters
    ----------
    angle_sigma : float
        σ of α and β [rad].
    reseau_sigma : float
        σ of the reseau coordinates [m].
    cases, seed : int
    f, field_of_view, grid
        The camera and its reseau array (defaults: the RBV of the seeds).
    reseau : ndarray (n, 2), optional
        True reseau coordinates [m], replacing the array.
    principal_point : (x_p, y_p) [m]
    rotation : (ω, φ, κ) [rad], the camera in the instrument frame.
    distortion : sequence of str
        Distortion terms to adjust (``()``, ``("k1",)``, ``("k1", "k2")``).
    distortion_truth : their true values (default zero) [m⁻², m⁻⁴].
    **options
        ``method``, ``max_iterations``, ``stop``, ``sigma0_rtol``, ``correction_tol``,
        ``eliminate`` of :func:`sapgo.calibrate.calibrate`.

    Raises
    ------
    InputError
        (a ValueError) Cases outside [1, :data:`MAX_CASES`], a seed outside
        [0, 2⁶³ − 1]; f outside :data:`FOCAL_LENGTH_RANGE`, a field of view
        outside (0, 170°]; a grid of more than :data:`MAX_GRID` per axis or
        fewer than 3 points, a reseau of other than 3 to
        :data:`MAX_RESEAU_POINTS` finite points within 10 f; an angle σ above
        the field of view or a reseau σ above the reseau's extent (or either
        with a square that is not a positive normal number); a principal
        point farther than f, a rotation or distortion truth that is not
        finite. A case whose iteration converged with numbers that are not
        finite gets the status ``"non-finite"`` and stays out of the
        statistics.
    """
    bad = set(options) - {"method", "max_iterations", "stop", "sigma0_rtol", "correction_tol", "eliminate"}
    if bad:
        raise TypeError(f"unexpected keyword argument(s) {sorted(bad)}")
    distortion = tuple(distortion)
    xy, cases, seed = _check_entry(angle_sigma=angle_sigma, reseau_sigma=reseau_sigma, cases=cases, seed=seed, f=f,
                                   field_of_view=field_of_view, grid=grid, reseau=reseau,
                                   principal_point=principal_point, rotation=rotation,
                                   distortion_truth=distortion_truth, n_distortion=len(distortion))
    n = xy.shape[0]
    dtrue = np.zeros(len(distortion)) if distortion_truth is None else np.asarray(distortion_truth, dtype=float)
    names = interior_components(distortion) + ORIENTATION
    truth = np.concatenate([[principal_point[0], principal_point[1], f], dtrue, np.asarray(rotation, dtype=float)])
    ni = 3 + len(distortion)
    true_angles, _ = directional_angles(np.tile(truth[:ni], (n, 1)), np.tile(truth[ni:], (n, 1)), xy)
    p = len(names)
    out = {k: np.zeros((cases, p)) for k in ("est", "std", "std0", "err", "last")}
    corr = np.zeros((cases, p, p))
    sig0, status, redundancy = np.zeros(cases), [], 0
    for c in range(cases):
        rng = np.random.default_rng([seed, c])
        xy_obs = xy + reseau_sigma * rng.standard_normal((n, 2))
        ang_obs = true_angles + angle_sigma * rng.standard_normal((n, 2))
        r = calibrate(xy_obs, ang_obs, reseau_sigma=reseau_sigma, angle_sigma=angle_sigma,
                      distortion=distortion, **options)
        err = r.parameters - truth
        err[ni:] = (err[ni:] + np.pi) % (2 * np.pi) - np.pi
        out["est"][c], out["std"][c], out["std0"][c] = r.parameters, r.std, r.std_apriori
        out["err"][c], out["last"][c] = err, r.last_corrections
        corr[c] = r.correlation
        sig0[c] = r.sigma0
        finite = all(np.all(np.isfinite(v)) for v in (r.parameters, r.std, r.std_apriori, r.last_corrections,
                                                       r.sigma0))
        # A converged case whose numbers overflowed is no evidence about σ:
        # the statistics, which take converged cases only, must not see it.
        status.append(r.lsq.status if finite or r.lsq.status != "converged" else "non-finite")
        redundancy = r.redundancy
    return CalibrationSimulation(names, truth, xy, float(angle_sigma), float(reseau_sigma), out["est"], out["std"],
                                 out["std0"], out["err"], out["last"], corr, sig0, status, seed, redundancy)
