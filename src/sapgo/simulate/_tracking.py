"""Orbit tracking as a prior on exposure-station positions (Wong 1974, §3.2, Table 1).

The tracking data of a lunar orbit are a position vector at an epoch, a
velocity vector and the exposure times. With the first exposure taken as the
epoch and its position held error free (as in the seeds), what remains are the
error of the velocity vector, σ_V [m/s per axis], and the relative timing
error of each exposure, σ_t [s], which moves a station along the orbit by
v·δt (v the orbital speed). Station ``k`` (k = 1 at the epoch) is
``steps = k − 1`` exposure intervals Δt after it.

Three models of how these errors reach the station coordinates are offered
(:class:`TrackingModel`, ``correlation``); in all three X_c, Y_c and Z_c have
the same σ and are uncorrelated with one another, as the seeds assume
("σ_X = σ_Y = σ_Z"), and the timing term enters all three axes alike.

``"independent"`` — the seeds' Table 1. Each station has

    σ_k² = (k − 1)·(σ_V·Δt)² + (v·σ_t)²        (k ≥ 2; σ_1 = 0, held fixed)

and the stations are weighted independently of one another, as in the 1974
adjustments. The √(k − 1) growth is that of a random walk — a velocity error
drawn afresh in each interval — not of one velocity error shared by the
orbit, which would grow linearly. With v·σ_t = 1.6 m (1 ms at 1.6 km/s), the
formula reproduces all 30 printed figures of Table 1 (σ_V = 0.1, 0.5 and
1.0 m/s, stations 2–11) to the printed digit exactly when
40.4245 s ≤ Δt ≤ 40.4665 s; :data:`TABLE1_INTERVAL` = 40.445 s is the middle
of that range. Without the timing term no single Δt reproduces the three
columns together (the σ_V = 0.1 m/s column needs the extra ≈1.6 m). The
exposure interval implied by the Apollo 15 geometry — a 60 % overlap base of
0.4 × 114 mm × 110.3 km / 76.7 mm = 65.58 km, flown at the circular orbital
speed of 1.629 km/s at 110.3 km above a 1737.4 km Moon — is 40.26 s, 0.5 %
short of the table's; at the ground-track speed (1.532 km/s) it is 42.8 s.
The table's Δt was evidently rounded differently, so it is taken from the
table.

``"random-walk"`` — the same marginal σ as Table 1, with the correlation that
the random walk implies: cov(e_i, e_j) = min(k_i − 1, k_j − 1)·(σ_V·Δt)²
per axis, plus (v·σ_t)² on the diagonal.

``"velocity"`` — the physical model of one velocity error vector δV shared by
the whole orbit: e_k = δV·(t_k − t_1) + v·δt_k, so
cov(e_i, e_j) = σ_V²·(t_i − t_1)(t_j − t_1) + δ_ij (v·σ_t)² per axis. The
station errors then grow linearly, σ_k ≈ σ_V·(k − 1)·Δt, and are almost
perfectly correlated along the strip. The timing term is isotropic here too:
put along the flight direction only, it would leave the cross-track
components with the rank-1 covariance σ_V² t tᵀ, which no weight matrix can
invert.

The correlated models give the joint (3n, 3n) covariance that
:class:`sapgo.bundle.StationPriors` accepts (rows station by station, then
X_c, Y_c, Z_c); :meth:`TrackingModel.draw` draws errors with the same
distribution by the physical construction, not from a factor of the matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InputError

#: Exposure interval Δt [s] that reproduces Table 1 of Wong (1974); see the module notes.
TABLE1_INTERVAL = 40.445
#: Orbital speed [m/s] used for the timing term (the seeds' ≈1.6 km/s).
ORBITAL_SPEED = 1600.0
#: Relative timing accuracy of the exposures [s] (Helmering, cited in the seeds).
TIMING_SIGMA = 1e-3
#: Largest orbital speed v [m/s]: 100 km/s, faster than any orbit about a planet or moon.
MAX_SPEED = 1e5
#: Largest exposure interval Δt [s]: one day.
MAX_INTERVAL = 86400.0
#: σ_V [m/s] of the three columns of Table 1.
TABLE1_SIGMA_V = (0.1, 0.5, 1.0)
#: Table 1 of Wong (1974) as printed: σ of X_c = Y_c = Z_c [m] of stations 1–11
#: (rows) for σ_V = 0.1, 0.5, 1.0 m/s (columns). Station 1 is held fixed.
WONG_1974_TABLE1 = np.array([
    [0, 0, 0], [4, 20, 40], [6, 29, 57], [7, 35, 70], [8, 40, 81], [9, 45, 90],
    [10, 50, 99], [11, 54, 107], [12, 57, 114], [12, 61, 121], [13, 64, 128]], dtype=float)
#: The correlation models of :class:`TrackingModel`.
CORRELATIONS = ("independent", "random-walk", "velocity")


def _steps(steps, *, positive: bool) -> np.ndarray:
    s = np.asarray(steps, dtype=float).reshape(-1)
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError("tracking: the numbers of exposure intervals since the epoch must be finite and ≥ 0")
    if positive and np.any(s == 0):
        raise InputError("tracking: a station at the epoch (0 intervals) has no tracking error and no finite "
                         "weight; hold it fixed and leave it out of the tracking priors")
    return s


@dataclass(frozen=True)
class TrackingModel:
    """Errors of orbit-tracked exposure-station positions.

    Parameters
    ----------
    sigma_v : float
        σ of each component of the velocity vector [m/s] (the seeds: 0.1, 0.5
        or 1.0).
    interval : float, optional
        Exposure interval Δt [s]; default :data:`TABLE1_INTERVAL`.
    sigma_t : float, optional
        Relative timing accuracy of an exposure [s]; default 1 ms.
    speed : float, optional
        Orbital speed v [m/s] that turns a timing error into a position
        error; default 1600.
    correlation : {"independent", "random-walk", "velocity"}, optional
        How the errors of different stations relate (module notes);
        ``"independent"`` is the seeds' Table 1.

    Raises
    ------
    InputError
        A value that is not a finite number ≥ 0; Δt = 0; v above
        :data:`MAX_SPEED`, Δt above :data:`MAX_INTERVAL`, σ_V above the
        orbital speed (v, or :data:`ORBITAL_SPEED` if larger), σ_t above Δt —
        bounds that also keep every square of :meth:`covariance` finite.

    Notes
    -----
    Stations are addressed by ``steps``, the number of exposure intervals
    since the epoch (``k − 1`` for station k of a strip whose first exposure is
    the epoch); non-integer values mean times ``steps·Δt``. Every method is
    per coordinate axis identical for X_c, Y_c, Z_c, with no correlation
    between axes.
    """

    sigma_v: float
    interval: float = TABLE1_INTERVAL
    sigma_t: float = TIMING_SIGMA
    speed: float = ORBITAL_SPEED
    correlation: Literal["independent", "random-walk", "velocity"] = "independent"

    def __post_init__(self) -> None:
        for name in ("sigma_v", "interval", "sigma_t", "speed"):
            v = getattr(self, name)
            try:
                ok = (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                      and bool(np.isfinite(float(v)) and float(v) >= 0))
            except (TypeError, ValueError, OverflowError):  # a string, a table, an int beyond floats
                ok = False
            if not ok:
                shown = (f"an integer of about {int(v.bit_length() * 0.30103) + 1} digits"
                         if isinstance(v, int) and v.bit_length() > 200 else repr(v)[:60])
                raise InputError(f"tracking: {name} must be finite and ≥ 0, got {shown}")
            object.__setattr__(self, name, float(v))
        if self.interval == 0:
            raise InputError("tracking: the exposure interval must be positive")
        # Physical bounds, which also keep every square below overflow.
        for name, high, why in (("speed", MAX_SPEED, "faster than any orbit about a planet or moon"),
                                ("interval", MAX_INTERVAL, "a day between exposures of one strip"),
                                ("sigma_v", max(self.speed, ORBITAL_SPEED),
                                 "a velocity error as large as the orbital speed is no tracking"),
                                ("sigma_t", self.interval, "a timing error as large as the exposure interval")):
            if getattr(self, name) > high:
                raise InputError(f"tracking: {name} must be at most {high:g} ({why}), got {getattr(self, name):g}")
        if self.correlation not in CORRELATIONS:
            raise InputError(f"tracking: correlation must be one of {', '.join(CORRELATIONS)}, "
                             f"got {self.correlation!r}")
        if self.sigma_v == 0 and self.white_sigma == 0:
            raise InputError("tracking: σ_V and σ_t are both zero; hold the stations fixed instead")

    @property
    def white_sigma(self) -> float:
        """σ of the timing term v·σ_t [m], independent from station to station."""
        return self.speed * self.sigma_t

    @property
    def step_sigma(self) -> float:
        """σ_V·Δt [m]: the position error one interval of velocity error makes."""
        return self.sigma_v * self.interval

    def station_sigma(self, steps) -> np.ndarray:
        """Marginal σ of each of X_c, Y_c, Z_c [m], shape (n,).

        ``sqrt(steps·(σ_V·Δt)² + (v·σ_t)²)`` for the independent and
        random-walk models, ``sqrt((σ_V·steps·Δt)² + (v·σ_t)²)`` for the
        velocity model; 0 at the epoch (``steps == 0``), which is held fixed.
        """
        s = _steps(steps, positive=False)
        return np.where(s > 0, np.sqrt(np.diagonal(self._axis(s))), 0.0)

    def _axis(self, s: np.ndarray) -> np.ndarray:
        a2, w2 = self.step_sigma ** 2, self.white_sigma ** 2
        if self.correlation == "independent":
            return np.diag(s * a2 + w2)
        if self.correlation == "random-walk":
            return np.minimum.outer(s, s) * a2 + w2 * np.eye(s.size)
        t = s * self.interval
        return self.sigma_v ** 2 * np.outer(t, t) + w2 * np.eye(s.size)

    def axis_covariance(self, steps) -> np.ndarray:
        """Covariance of one coordinate axis across the stations [m²], shape (n, n).

        The same for X_c, Y_c and Z_c. ``steps`` must be positive: the epoch
        station carries no error and would make the matrix singular.
        """
        return self._axis(_steps(steps, positive=True))

    def covariance(self, steps) -> np.ndarray:
        """Joint covariance of all station coordinates [m²], shape (3n, 3n).

        Rows and columns station by station, then X_c, Y_c, Z_c (the layout of
        :class:`sapgo.bundle.StationPriors`): ``kron(axis_covariance, I₃)``.
        Positive definite whenever v·σ_t > 0 (and, for the independent and
        random-walk models, also when σ_V > 0).
        """
        return np.kron(self.axis_covariance(steps), np.eye(3))

    def station_covariances(self, steps) -> np.ndarray:
        """Each station's own 3×3 covariance [m²], shape (n, 3, 3) (isotropic)."""
        sd = self.station_sigma(_steps(steps, positive=True))
        return sd[:, None, None] ** 2 * np.eye(3)

    def prior_covariance(self, steps) -> np.ndarray:
        """The covariance to give :class:`sapgo.bundle.StationPriors`.

        Per station, shape (n, 3, 3), for the independent model (the seeds'
        weighting); the joint (3n, 3n) matrix for the correlated ones (for a
        single station the two coincide and (1, 3, 3) is returned).
        """
        s = _steps(steps, positive=True)
        if self.correlation == "independent" or s.size == 1:
            return self.station_covariances(s)
        return self.covariance(s)

    def draw(self, rng: np.random.Generator, steps, size: int | None = None) -> np.ndarray:
        """Random station position errors [m] distributed as this model says.

        Built the physical way (independent normals; a cumulative sum of
        per-interval errors; one shared velocity error times the elapsed time),
        plus the timing term, so that a test of the sample covariance against
        :meth:`covariance` checks the formulas, not a Cholesky factor.

        Parameters
        ----------
        rng : numpy.random.Generator
        steps : array_like (n,)
            Intervals since the epoch, ≥ 0; a station at 0 gets a zero error.
        size : int, optional
            Number of independent draws.

        Returns
        -------
        ndarray, shape (n, 3), or (size, n, 3) when ``size`` is given
        """
        s = _steps(steps, positive=False)
        m = 1 if size is None else int(size)
        n = s.size
        white = self.white_sigma * rng.standard_normal((m, n, 3))
        if self.correlation == "independent":
            e = np.sqrt(s)[None, :, None] * self.step_sigma * rng.standard_normal((m, n, 3))
        elif self.correlation == "random-walk":
            order = np.argsort(s, kind="stable")
            inc = np.diff(np.concatenate([[0.0], s[order]]))
            walk = np.cumsum(np.sqrt(inc)[None, :, None] * self.step_sigma * rng.standard_normal((m, n, 3)),
                             axis=1)
            e = np.empty_like(walk)
            e[:, order] = walk
        else:
            dv = self.sigma_v * rng.standard_normal((m, 1, 3))
            e = dv * (s * self.interval)[None, :, None]
        e = e + np.where(s > 0, 1.0, 0.0)[None, :, None] * white
        return e[0] if size is None else e


def table1(sigma_v=TABLE1_SIGMA_V, stations: int = 11, *, interval: float = TABLE1_INTERVAL,
           sigma_t: float = TIMING_SIGMA, speed: float = ORBITAL_SPEED) -> np.ndarray:
    """σ of the exposure-station coordinates of Wong (1974), Table 1 [m].

    ``σ_k = sqrt((k − 1)·(σ_V·Δt)² + (v·σ_t)²)`` for stations k = 2 … ``stations``
    and 0 for the fixed station 1; rounded to whole metres it is the printed
    table (module notes).

    Parameters
    ----------
    sigma_v : sequence of float
        σ_V [m/s], one column each; default the table's 0.1, 0.5, 1.0.
    stations : int
        Number of stations (rows).
    interval, sigma_t, speed
        Δt [s], σ_t [s], v [m/s].

    Returns
    -------
    ndarray, shape (stations, len(sigma_v))
    """
    steps = np.arange(int(stations))
    return np.column_stack([TrackingModel(v, interval, sigma_t, speed).station_sigma(steps)
                            for v in np.atleast_1d(sigma_v)])
