"""Plots of Monte Carlo studies of the bundle adjustment (Wong 1974 §3.3–3.4,
Figs 2–11): true errors against the ±3σ that the propagation of variance
predicted, the normalised errors against their law, the iterations, and the
σ of the centre pass points for the combinations of controls.

Every function returns the PNG image as bytes (the caller writes the file,
atomically); nothing is shown and no global plotting state is touched — each
figure is a :class:`matplotlib.figure.Figure` drawn on its own Agg canvas, so
the functions are safe in threads and worker processes and need no display.
Figures are 9 × 7 inches at 110 dpi (990 × 770 pixels).

Lengths are in metres; station and photo numbers are the truth's photo ids
(``"1"`` … ``"n"`` in flight order); case numbers are the engine's
(:attr:`sapgo.simulate.Case.case`, counted from 0 as in
:func:`sapgo.simulate.cases_table`).

matplotlib is an optional dependency (``pip install 'sapgo[plots]'``); without
it every plotting function raises :class:`sapgo.errors.SapgoError`, and
:func:`available` says so beforehand.
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..errors import SapgoError
from ..statistics import nan_rms


def _rms(a: np.ndarray) -> np.ndarray:
    """The study's own RMS (NaN-aware, silent), inf where the squares
    overflow: such a value is not drawn (matplotlib leaves non-finite
    points out)."""
    with np.errstate(over="ignore"):
        return nan_rms(a)


if TYPE_CHECKING:  # pragma: no cover - for the annotations only
    from ..simulate import Case, ControlEffectiveness, StudyResult

#: Size of every figure [inches] and its resolution [dots per inch].
FIGSIZE = (9.0, 7.0)
DPI = 110

_MISSING = "plots need matplotlib: pip install 'sapgo[plots]'"
_AXES = ("X", "Y", "Z")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")
_FIXED_COLOUR = "0.35"
_LINESTYLES = ("-", "--", "-.", ":")


def available() -> bool:
    """Whether matplotlib can be imported, i.e. whether the plots can be drawn."""
    try:
        _matplotlib()
    except SapgoError:
        return False
    return True


def _matplotlib():
    """(Figure, FigureCanvasAgg), or SapgoError when matplotlib is missing."""
    try:
        # The package itself first: a cached submodule would otherwise hide a
        # missing (or deliberately blocked) matplotlib.
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise SapgoError(_MISSING) from exc
    return Figure, FigureCanvasAgg


def _figure(nrows: int, ncols: int = 1, *, sharex: bool = True):
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False).ravel()
    return fig, list(axes)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


# ---------------------------------------------------------------------------
# numbers, without warnings


def _normalised(errors: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """error/σ of the finite pairs with σ > 0 (fixed parameters left out), flat."""
    e = np.asarray(errors, dtype=float).ravel()
    s = np.asarray(sigma, dtype=float).ravel()
    ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
    return e[ok] / s[ok]


def _ticks(ax, x: np.ndarray, labels: Sequence[str], most: int = 22) -> None:
    """Photo/station labels under the bottom panel, thinned beyond ``most``."""
    step = max(1, int(np.ceil(len(x) / most)))
    ax.set_xticks(x[::step], list(labels)[::step])
    if len(x):
        ax.set_xlim(x[0] - 0.5, x[-1] + 0.5)


def _first_cases(result: "StudyResult", cases: int) -> list["Case"]:
    if int(cases) != cases or cases < 0:
        raise ValueError(f"cases must be a non-negative integer, got {cases!r}")
    return list(result.cases[:int(cases)])


def _case_label(c: "Case") -> str:
    if c.status == "converged":
        return f"case {c.case}"
    return f"case {c.case} ({c.status.replace('_', ' ')})"


def _scale_words(result: "StudyResult") -> str:
    if result.study.scale == "a posteriori":
        return "σ a posteriori (σ₀ computed)"
    return "σ a priori (σ₀ as stated)"


def _count_words(result: "StudyResult", shown: int) -> str:
    K, ok = len(result.cases), result.n_converged
    first = f"first {shown} of " if shown < K else "all "
    return f"{first}{K} cases shown; statistics over the {ok} converged"


def _name(result: "StudyResult") -> str:
    return result.study.name or "Monte Carlo study"


# ---------------------------------------------------------------------------
# true errors against ±3σ


def _envelope(fig, axes, x: np.ndarray, labels: Sequence[str], per_case: Sequence[np.ndarray],
              case_labels: Sequence[str], expected: np.ndarray, true: np.ndarray, ylabels: Sequence[str],
              xlabel: str, k_ok: int, strip: np.ndarray) -> None:
    """Three panels of true errors (per case) inside the ±3σ band of the
    expected RMS, with ± the true RMS; components whose expected σ is 0 are
    held fixed and drawn as such. Lines break between strips."""
    fixed = np.isfinite(expected) & (expected == 0)
    exp = np.where(fixed, np.nan, expected)
    tru = np.where(fixed, np.nan, true)
    # One NaN between strips: no line joins the last photo of a strip to the
    # first of the next.
    cut = np.flatnonzero(np.diff(np.asarray(strip)) != 0) + 1

    def gap(v: np.ndarray) -> np.ndarray:
        return np.insert(np.asarray(v, dtype=float), cut, np.nan)

    xg = np.insert(x, cut, x[cut] - 0.5) if cut.size else x
    fixed_drawn = False
    for a, ax in enumerate(axes):
        lo, hi = gap(-3 * exp[:, a]), gap(3 * exp[:, a])
        ax.fill_between(xg, lo, hi, where=np.isfinite(lo), color="tab:blue", alpha=0.15, lw=0,
                        label="±3σ (expected RMS)")
        for sign in (1, -1):
            ax.plot(xg, gap(sign * exp[:, a]), color="tab:blue", lw=0.8, alpha=0.7,
                    label="±σ (expected RMS)" if sign > 0 else None)
            ax.plot(xg, gap(sign * tru[:, a]), color="black", lw=1.2, ls="--",
                    label=f"± true RMS ({k_ok} converged cases)" if sign > 0 else None)
        for i, (err, lab) in enumerate(zip(per_case, case_labels)):
            e = gap(np.where(fixed[:, a], np.nan, err[:, a]))
            ax.plot(xg, e, color=f"C{i % 10}", marker=_MARKERS[i % len(_MARKERS)], ms=4, lw=0.8, label=lab)
        for b in x[cut] - 0.5:
            ax.axvline(b, color="0.5", lw=0.8, ls=":")
        if fixed[:, a].any():
            ax.plot(x[fixed[:, a]], np.zeros(int(fixed[:, a].sum())), ls="none", marker="x", ms=6,
                    color=_FIXED_COLOUR, label=None if fixed_drawn else "held fixed (σ = 0)")
            fixed_drawn = True
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(ylabels[a])
        ax.grid(True, alpha=0.3)
        if not k_ok:
            ax.text(0.5, 0.5, "no converged case: no expected RMS", transform=ax.transAxes, ha="center",
                    va="center", color="tab:red")
    _ticks(axes[-1], x, labels)
    axes[-1].set_xlabel(xlabel)
    handles, names = axes[0].get_legend_handles_labels()
    if fixed_drawn and "held fixed (σ = 0)" not in names:
        for ax in axes[1:]:
            h, n = ax.get_legend_handles_labels()
            if "held fixed (σ = 0)" in n:
                handles.append(h[n.index("held fixed (σ = 0)")])
                names.append("held fixed (σ = 0)")
                break
    fig.legend(handles, names, loc="outside lower center", ncol=min(4, len(names)), fontsize="small")


def station_errors_png(result: "StudyResult", cases: int = 5) -> bytes:
    """True errors of the exposure-station positions against ±3σ, per axis
    (Wong 1974 Tables 2–7 drawn as figures; the cantilever's Figs 6–8).

    Three panels, X_c, Y_c, Z_c [m], against station number (strips in
    flight order, separated by a dotted line): the band ±3σ
    and the lines ±σ, σ the expected RMS (RMS over the converged cases of the
    σ the adjustment computed, in the study's scale, as
    :meth:`StudyResult.expected_rms`); the true errors (adjusted minus true
    [m]) of the first ``cases`` cases, one colour and marker per case; and,
    dashed, ± the true RMS over all converged cases. If σ is right, about
    99.7 % of the true errors lie inside the band (a little less for
    a posteriori σ, Student's t) and the true RMS follows the expected RMS.

    Held components (σ = 0, e.g. the fixed first photo) are drawn as ``x`` at
    zero, without band. Cases that failed (NaN) appear in the legend only,
    marked "(failed)"; cases that stopped unconverged are drawn, marked with
    their status, but left out of the statistics.

    Parameters
    ----------
    result : StudyResult
    cases : int
        How many of the first cases to draw (5 as the seeds).

    Returns
    -------
    bytes
        A 990 × 770 pixel PNG image.
    """
    shown = _first_cases(result, cases)
    fig, axes = _figure(3)
    eo_std, eo_err = result.eo("std")[:, :, :3], result.eo("error")[:, :, :3]
    ids = list(result.truth.photo_ids)
    x = np.arange(1, len(ids) + 1, dtype=float)
    _envelope(fig, axes, x, ids, [c.eo_error[:, :3] for c in shown], [_case_label(c) for c in shown],
              _rms(eo_std), _rms(eo_err), [f"${ax}_c$ error [m]" for ax in _AXES], "exposure station",
              result.n_converged, result.truth.strip)
    fig.suptitle(f"{_name(result)}\nTrue errors of the exposure stations against ±3σ\n"
                 f"{_count_words(result, len(shown))}; {_scale_words(result)}", fontsize="medium")
    return _png(fig)


def centre_points_png(result: "StudyResult", cases: int = 5) -> bytes:
    """True errors of the centre pass points against ±3σ, per axis (Wong 1974
    Figs 2–5; Figs 6–8 for the cantilever strip).

    The centre pass point of a photo is the point imaged nearest its
    principal point (:attr:`TrueBlock.centre_point`, also the altimeter's
    target). Three panels, X, Y, Z [m], against photo number (tick labels:
    photo id over point id): the band ±3σ and the lines ±σ, σ the expected
    RMS over the converged cases (:meth:`StudyResult.expected_rms` of the
    points); the true errors [m] of the first ``cases`` cases, one colour and
    marker per case; dashed, ± the true RMS over all converged cases.

    Parameters
    ----------
    result : StudyResult
    cases : int
        How many of the first cases to draw (5 as the seeds).

    Returns
    -------
    bytes
        A 990 × 770 pixel PNG image.
    """
    shown = _first_cases(result, cases)
    fig, axes = _figure(3)
    cp = np.asarray(result.truth.centre_point, dtype=int)
    std, err = result.points("std")[:, cp], result.points("error")[:, cp]
    ids = list(result.truth.photo_ids)
    labels = [f"{p}\n{q}" for p, q in zip(ids, result.truth.centre_point_ids)]
    x = np.arange(1, len(ids) + 1, dtype=float)
    _envelope(fig, axes, x, labels, [c.point_error[cp] for c in shown], [_case_label(c) for c in shown],
              _rms(std), _rms(err), [f"{ax} error [m]" for ax in _AXES], "photo (its centre pass point)",
              result.n_converged, result.truth.strip)
    fig.suptitle(f"{_name(result)}\nTrue errors of the centre pass points against ±3σ\n"
                 f"{_count_words(result, len(shown))}; {_scale_words(result)}", fontsize="medium")
    return _png(fig)


# ---------------------------------------------------------------------------
# normalised errors


def normalized_errors_png(result: "StudyResult") -> bytes:
    """Histogram of true error / σ against the law it should follow.

    Two panels: the free station positions (X_c, Y_c, Z_c of every station
    and converged case, held components with σ = 0 left out) and the points
    (X, Y, Z of every point of the truth and converged case; NaN left out).
    Overlaid, the density error/σ follows if σ is right: the standard normal
    law for a priori σ, Student's t with :attr:`StudyResult.dof` degrees of
    freedom (the smallest redundancy) for a posteriori σ. Printed in each
    panel, from :meth:`StudyResult.coverage`: the fractions within 1σ, 2σ,
    3σ, the law's, and the 99 % interval of the observed fraction (the wider
    of the binomial one and the one that takes each case as one cluster of
    correlated errors), marked where the law lies outside it. Values beyond
    the plotted range are counted into the end bins and said so.

    Parameters
    ----------
    result : StudyResult

    Returns
    -------
    bytes
        A 990 × 770 pixel PNG image (error/σ is dimensionless).
    """
    from scipy import stats

    fig, axes = _figure(2, sharex=False)
    dof = result.dof
    law = "standard normal" if dof is None else f"Student t, {dof} dof"
    groups = (("stations", "free exposure-station positions ($X_c$, $Y_c$, $Z_c$)",
               _normalised(result.eo("error")[:, :, :3], result.eo("std")[:, :, :3])),
              ("points", "pass points (X, Y, Z)",
               _normalised(result.points("error"), result.points("std"))))
    for ax, (which, words, z) in zip(axes, groups):
        # StudyResult.coverage cannot pool zero cases (it raises): no coverage then.
        cov = result.coverage(which) if result.n_converged else []
        top = 4.0 if not z.size else float(min(8.0, max(4.0, np.ceil(np.max(np.abs(z)) * 2) / 2)))
        beyond = int(np.sum(np.abs(z) > top))
        bins = np.linspace(-top, top, int(round(8 * top)) + 1)
        if z.size:
            ax.hist(np.clip(z, -top, top), bins=bins, density=True, color="tab:blue", alpha=0.45,
                    edgecolor="white", lw=0.5, label=f"true error / σ ({z.size} values)")
        grid = np.linspace(-top, top, 400)
        pdf = stats.norm.pdf(grid) if dof is None else stats.t.pdf(grid, dof)
        ax.plot(grid, pdf, color="black", lw=1.5, label=law)
        for k in (1, 2, 3):
            ax.axvline(k, color="0.5", lw=0.6, ls=":")
            ax.axvline(-k, color="0.5", lw=0.6, ls=":")
        lines = ["within   observed   law      99 % interval"]
        for c in cov:
            obs = "—" if not np.isfinite(c.observed) else f"{100 * c.observed:5.1f} %"
            lines.append(f"{c.k:g}σ:   {obs}   {100 * c.expected:5.1f} %   "
                         f"{100 * c.low:5.1f}–{100 * c.high:5.1f} %{'' if c.consistent else '  (law outside)'}")
        if beyond:
            lines.append(f"{beyond} beyond ±{top:g}σ, counted in the end bins")
        if not z.size:
            lines.append("no values: no converged case")
        ax.text(0.01, 0.97, "\n".join(lines), transform=ax.transAxes, va="top", ha="left", fontsize="small",
                bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85, "edgecolor": "0.8"})
        ax.set_xlim(-top, top)
        ax.set_ylim(bottom=0)
        ax.set_title(words, fontsize="medium")
        ax.set_xlabel("true error / σ (dimensionless)")
        ax.set_ylabel("density")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{_name(result)}\nNormalised true errors, {result.n_converged} converged of "
                 f"{len(result.cases)} cases; {_scale_words(result)}", fontsize="medium")
    return _png(fig)


# ---------------------------------------------------------------------------
# iterations


def iterations_png(result: "StudyResult", cases: int = 5) -> bytes:
    """The iterations of the first cases: did they converge or oscillate?

    Top: σ₀ [µm] (the computed standard error of unit weight, of the image
    coordinates) after each iteration (0: at the starting values), log scale,
    with the a priori σ₀ (the study's image σ) dotted. Bottom: the largest
    correction relative to its standard error, ``max |Δ|/σ`` (log scale), per
    iteration, with Wong's test ``|Δ| = σ`` (the line 1: a last correction
    above it means σ is not to be trusted) and, dotted, the stopping rule
    ``correction_tol`` of the study when it stops by the corrections (the
    seeds' rule, ``stop="wong1974"``, on the change of σ₀, is named in the
    legend instead). A converged case ends below the line 1; an oscillating
    one shows σ₀ level while the ratio does not fall; a case that stopped
    unconverged is labelled with its status.

    Parameters
    ----------
    result : StudyResult
    cases : int
        How many of the first cases to draw.

    Returns
    -------
    bytes
        A 990 × 770 pixel PNG image.
    """
    shown = _first_cases(result, cases)
    fig, (ax0, ax1) = _figure(2)
    for i, c in enumerate(shown):
        style = {"color": f"C{i % 10}", "marker": _MARKERS[i % len(_MARKERS)], "ms": 4, "lw": 1.0}
        s0 = np.asarray(c.history_sigma0, dtype=float) * 1e6
        it = np.arange(s0.size)
        ok = np.isfinite(s0) & (s0 > 0)
        label = f"{_case_label(c)}, {c.iterations} iterations" if c.status != "failed" else _case_label(c)
        ax0.plot(it[ok], s0[ok], label=label, **style)
        r = np.asarray(c.history_ratio, dtype=float)
        ok = np.isfinite(r) & (r > 0)
        ax1.plot(np.arange(r.size)[ok], r[ok], **style)
    ax0.axhline(result.study.errors.image_sigma * 1e6, color="0.4", ls=":", lw=1.0,
                label=f"a priori σ₀ = {result.study.errors.image_sigma * 1e6:g} µm")
    ax1.axhline(1.0, color="tab:red", lw=1.2, label="Wong's test: |Δ| = σ")
    st = result.study
    if st.stop == "corrections":
        ax1.axhline(st.correction_tol, color="0.4", ls=":", lw=1.0,
                    label=f"stopping rule: |Δ| < {st.correction_tol:g} σ")
    else:
        # The seeds' rule judges the change of σ₀, not the ratio: a line here
        # would show a threshold the iteration was not stopped by.
        ax0.plot([], [], ls="none", label=f"stopping rule (wong1974): |Δσ₀| < {st.sigma0_rtol:g} σ₀")
    ax0.set_yscale("log")
    ax1.set_yscale("log")
    ax0.set_ylabel("σ₀ [µm]")
    ax1.set_ylabel("max |Δ| / σ")
    ax1.set_xlabel("iteration (0: starting values)")
    ax1.xaxis.get_major_locator().set_params(integer=True)
    for ax in (ax0, ax1):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    fig.suptitle(f"{_name(result)}\nIterations\n{_count_words(result, len(shown))}; "
                 f"{_scale_words(result)}", fontsize="medium")
    return _png(fig)


# ---------------------------------------------------------------------------
# control effectiveness


def control_effectiveness_png(ce: "ControlEffectiveness", sigma_v_index: int) -> bytes:
    """σ of the centre pass points for every combination of controls, at one
    tracking accuracy (Wong 1974 Figs 9–11).

    Three panels, σ of X, Y, Z [m], against photo number (tick labels: photo
    id over centre point id), one line per combination of controls
    (``ce.combinations``), at the tracking accuracy
    ``ce.sigma_v[sigma_v_index]`` [m/s]. σ is the propagation of variance
    (``ce.scale``, a priori by default), RMS over ``ce.cases`` simulated
    cases.

    Parameters
    ----------
    ce : ControlEffectiveness
    sigma_v_index : int
        Index into ``ce.sigma_v`` (Python indexing: -1 is the last).

    Returns
    -------
    bytes
        A 990 × 770 pixel PNG image.
    """
    n_sv = len(ce.sigma_v)
    if int(sigma_v_index) != sigma_v_index or not -n_sv <= sigma_v_index < n_sv:
        raise ValueError(f"sigma_v_index must index ce.sigma_v ({n_sv} values), got {sigma_v_index!r}")
    i = int(sigma_v_index)
    fig, axes = _figure(3)
    std = np.asarray(ce.centre_std, dtype=float)[i]
    x = np.arange(1, len(ce.photo_ids) + 1, dtype=float)
    for a, ax in enumerate(axes):
        for j, name in enumerate(ce.combinations):
            # Line styles and shrinking markers keep coinciding combinations visible.
            ax.plot(x, std[j, :, a], color=f"C{j % 10}", marker=_MARKERS[j % len(_MARKERS)],
                    ms=max(3.0, 7.0 - 1.2 * j), lw=1.4, ls=_LINESTYLES[j % len(_LINESTYLES)], label=name)
        ax.set_ylim(bottom=0)
        ax.set_ylabel(f"σ {_AXES[a]} [m]")
        ax.grid(True, alpha=0.3)
    _ticks(axes[-1], x, [f"{p}\n{q}" for p, q in zip(ce.photo_ids, ce.centre_ids)])
    axes[-1].set_xlabel("photo (its centre pass point)")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=len(names), fontsize="small",
               title="controls")
    fig.suptitle("Computed RMS errors at the centre pass points, velocity vector "
                 f"$\\sigma_V$ = ±{ce.sigma_v[i]:g} m/s\n"
                 f"σ {ce.scale}, RMS over {ce.cases} case{'s' if ce.cases != 1 else ''}", fontsize="medium")
    return _png(fig)


__all__ = ["DPI", "FIGSIZE", "available", "centre_points_png", "control_effectiveness_png", "iterations_png",
           "normalized_errors_png", "station_errors_png"]
