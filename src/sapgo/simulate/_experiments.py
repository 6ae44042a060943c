"""The seeds' experiments on the Apollo 15 metric strip, one function each
(Wong 1974 §3.3–3.4; 1975, "Lunar phototriangulation").

* :func:`apollo15_study` — the strip with a combination of controls
  (tracking at σ_V; altimeter ±3 m; stellar camera ±10″/20″/10″), photo 1
  fixed: Tables 2–4 and Figs 2–5.
* :func:`cantilever_study` — photo 1 and the position of station 2 fixed, no
  other control: Tables 5–7 and Figs 6–8.
* :func:`control_effectiveness` — σ of the centre pass points for the four
  control combinations at three tracking accuracies: Figs 9–11.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from ..errors import InputError
from ._dtagen import Approximations, FlightConfiguration, ObservationErrors, _count, apollo15_strip
from ._study import Study, _truth, run_case

#: The seeds' four control combinations (§3.3.1, §3.4), by name: (altimeter, attitude).
COMBINATIONS: dict[str, tuple[bool, bool]] = {
    "tracking": (False, False),
    "tracking + altimeter": (True, False),
    "tracking + attitude": (False, True),
    "all": (True, True),
}
#: The seeds' three tracking accuracies σ_V [m/s].
SIGMA_V = (0.1, 0.5, 1.0)
#: Most cases per combination of :func:`control_effectiveness`: σ depends on
#: the observations only through the linearisation point, so it no longer
#: changes long before; 1000 cases of 12 combinations run for about 20 minutes.
MAX_EFFECTIVENESS_CASES = 1000


def apollo15_study(controls: str = "all", sigma_v: float = 0.5, *, cases: int = 200, seed: int = 0,
                   correlation: Literal["independent", "random-walk", "velocity"] = "independent",
                   truth_correlation: Literal["independent", "random-walk", "velocity"] | None = None,
                   config: FlightConfiguration | None = None, **study) -> Study:
    """The Apollo 15 strip with one of :data:`COMBINATIONS` of controls.

    Parameters
    ----------
    controls : str
        A key of :data:`COMBINATIONS`.
    sigma_v : float
        Velocity-vector σ of the tracking [m/s] (Table 1 weights).
    cases, seed : int
    correlation : str
        Tracking model the adjustment weights by: the seeds' independent σ
        per station, or one of the correlated alternatives of
        :class:`sapgo.simulate.TrackingModel`.
    truth_correlation : str, optional
        Tracking model the errors are drawn from, if another (default the
        same): weighting by a simpler model than the one the errors follow
        shows what the simplification costs.
    config : FlightConfiguration, optional
        Default :func:`apollo15_strip`.
    study : keyword arguments of :class:`Study`
    """
    if controls not in COMBINATIONS:
        raise InputError(f"controls must be one of {', '.join(map(repr, COMBINATIONS))}, got {controls!r}")
    alt, att = COMBINATIONS[controls]
    errors = ObservationErrors.wong1974(sigma_v, altimeter=alt, attitude=att, correlation=correlation)
    if truth_correlation not in (None, correlation):
        from dataclasses import replace
        from ._tracking import TrackingModel
        errors = replace(errors, tracking_truth=TrackingModel(sigma_v, correlation=truth_correlation))
    label = "tracking + altimeter + attitude" if controls == "all" else controls
    drawn = "" if truth_correlation in (None, correlation) else f", errors {truth_correlation} weighted {correlation}"
    return Study(config or apollo15_strip(), errors, cases=cases, seed=seed,
                 name=study.pop("name", f"Apollo 15 strip, {label}, σ_V {sigma_v:g} m/s{drawn}"), **study)


def cantilever_study(*, second: Literal["position", "orientation"] = "position", cases: int = 200, seed: int = 0,
                     config: FlightConfiguration | None = None, **study) -> Study:
    """The cantilever extension: photo 1 fixed and the position of station 2
    (Wong 1975; ``second="orientation"`` holds all of photo 2, as the 1974
    report words it), no other control."""
    return Study(config or apollo15_strip(), ObservationErrors.cantilever(second=second), cases=cases, seed=seed,
                 name=study.pop("name", f"Apollo 15 strip, cantilever (photo 1 and the {second} of photo 2 "
                                        f"fixed)"), **study)


@dataclass
class ControlEffectiveness:
    """Predicted σ for every control combination and tracking accuracy.

    Attributes
    ----------
    sigma_v : tuple of float
        Tracking accuracies [m/s].
    combinations : tuple of str
        Keys of :data:`COMBINATIONS`.
    photo_ids : list of str
    centre_ids : list of str
        The pass point nearest each photo's centre.
    centre_std : ndarray, shape (len(sigma_v), len(combinations), n_photos, 3)
        σ of X, Y, Z of each photo's centre pass point [m].
    station_std : ndarray, shape (len(sigma_v), len(combinations), n_photos, 3)
        σ of X_c, Y_c, Z_c of each station [m] (0 for the fixed first photo).
    model_std : ndarray, shape (len(sigma_v), len(combinations), n_photos − 1, 3)
        RMS of σ over all pass points of each stereo model (the points on
        photos k and k + 1) [m] — the seeds' "±7 m in X and Y and ±15 m in
        Z for a single stereo model" is of this kind.
    cases : int
        Number of cases run per combination; σ is the RMS over the converged
        ones. σ depends on the observations only through the linearisation
        point, so one case is nearly enough.
    scale : str
    """

    sigma_v: tuple[float, ...]
    combinations: tuple[str, ...]
    photo_ids: list[str]
    centre_ids: list[str]
    centre_std: np.ndarray
    station_std: np.ndarray
    model_std: np.ndarray
    cases: int
    scale: str

    def improvement(self, combination: str, over: str = "tracking") -> np.ndarray:
        """Mean over photos of σ(over)/σ(combination) at the centre points,
        shape (len(sigma_v), 3): above 1 where the combination helps."""
        a, b = self.combinations.index(over), self.combinations.index(combination)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.nanmean(self.centre_std[:, a] / self.centre_std[:, b], axis=1)


def control_effectiveness(sigma_v: Sequence[float] = SIGMA_V,
                          combinations: Sequence[str] = tuple(COMBINATIONS), *, cases: int = 5, seed: int = 0,
                          scale: Literal["a posteriori", "a priori"] = "a priori",
                          config: FlightConfiguration | None = None) -> ControlEffectiveness:
    """Propagation of variance for every combination of controls (§3.4).

    σ is a priori by default (σ0 as stated: a design study predicts before
    any data exist), averaged (RMS) over the converged ones of ``cases``
    simulated cases (NaN for a combination none of whose cases converged);
    ``cases`` from 1 to :data:`MAX_EFFECTIVENESS_CASES`.
    """
    config = config or apollo15_strip()
    cases = _count(cases, "control effectiveness: cases", 1, MAX_EFFECTIVENESS_CASES, "cases")
    sv, combos = tuple(float(s) for s in sigma_v), tuple(combinations)
    if not sv or not combos:
        raise InputError("control effectiveness: give at least one σ_V and one combination of controls")
    centre = station = None
    ids = centre_ids = None
    for i, s in enumerate(sv):
        for j, name in enumerate(combos):
            st = apollo15_study(name, s, cases=cases, seed=seed, config=config, scale=scale,
                                approximations=Approximations())
            # σ of a case counts only when its stopping rule fired: an unconverged
            # iterate's N⁻¹ belongs to no solution. None converged: NaN.
            ok = [r for r in (run_case(st, c) for c in range(cases)) if r.status == "converged"]
            truth = _truth(config)
            if centre is None:
                n = truth.n_photos
                centre = np.full((len(sv), len(combos), n, 3), np.nan)
                station = np.full_like(centre, np.nan)
                model = np.full((len(sv), len(combos), n - 1, 3), np.nan)
                ids, centre_ids = list(truth.photo_ids), truth.centre_point_ids
                models = [truth.shared_points(k, k + 1) for k in range(n - 1)]
            if not ok:
                continue
            var = np.mean([r.point_std ** 2 for r in ok], axis=0)
            centre[i, j] = np.sqrt(var[truth.centre_point])
            station[i, j] = np.sqrt(np.mean([r.eo_std[:, :3] ** 2 for r in ok], axis=0))
            model[i, j] = [np.sqrt(np.mean(var[pts], axis=0)) if len(pts) else np.nan for pts in models]
    return ControlEffectiveness(sv, combos, ids, centre_ids, centre, station, model, cases, scale)


__all__ = ["COMBINATIONS", "ControlEffectiveness", "SIGMA_V", "apollo15_study", "cantilever_study",
           "control_effectiveness"]
