"""The ``sapgo`` command line: a thin layer over the public API.

Every command has a Python twin:

==========================  ===================================================
``sapgo threed``            :func:`sapgo.io.threed_project.run_threed_project`
``sapgo threed-simulate``   :func:`sapgo.io.threed_simulation_project.run_threed_simulation`
``sapgo surface``           :func:`sapgo.threed.surface_orientation`
``sapgo network``           :func:`sapgo.io.gama_xml.read_network` (Krumm or gama-local XML),
                            :func:`sapgo.io.krumm.krumm_problem` and :func:`sapgo.lsq.solve`;
                            ``--gama-xml``: :func:`sapgo.io.gama_xml.write_gama_xml`
``sapgo adjust``            :func:`sapgo.io.bundle_project.run_bundle_project`
``sapgo slope``             :func:`sapgo.io.slope_project.run_slope_project` (:func:`sapgo.slope.slope`)
``sapgo simulate``          :func:`sapgo.simulate.run_study` (:func:`~sapgo.simulate.apollo15_study`,
                            :func:`~sapgo.simulate.cantilever_study`, :func:`sapgo.io.study_project.load_study`),
                            :func:`sapgo.simulate.control_effectiveness`,
                            :func:`sapgo.simulate.apollo15_vce_study`
``sapgo calibrate``         :func:`sapgo.io.calibration_project.run_calibration_project`;
                            ``--simulate``: :func:`sapgo.calibrate.simulate_calibration`
``sapgo aicon``             :func:`sapgo.io.aicon.read_block`, :func:`~sapgo.io.aicon.build_problem`,
                            :func:`~sapgo.io.aicon.adjust_block`
==========================  ===================================================

Errors in the input print one line naming file, line and field, and exit
with status 2; no output file is written. SIGINT and SIGTERM end a command
with status 130 or 143, leaving the previous complete output set or the new
one (:mod:`sapgo.io.atomic`). Heavy modules (NumPy, SciPy) are imported only
once a command runs, so that ``sapgo --help`` is fast and an interruption
while they load is reported like any other.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import threading
from typing import Sequence

from . import __version__
from .errors import InputError, SapgoError
from .io.options import case_count, float_range, int_range, positive_float, seed
from .io.statistics_report import add_statistics_arguments
from .io.stopping import add_stopping_arguments, stopping_overrides


def _finish(args: argparse.Namespace, report: str, json_text: str, tables: dict[str, str | bytes]) -> int:
    """Write ``--out DIR`` tables and ``--json PATH`` atomically, then print the report."""
    from .io.atomic import deliver
    return deliver(report, json_text, tables, out=getattr(args, "out", None), json_path=args.json, quiet=args.quiet)


def _impossible(what: str, why: str) -> int:
    """Exit status 2 of a simulation that is impossible as configured; its
    report and JSON, written, say why."""
    print(f"sapgo: error: {_one_line(what)}: {why}: impossible as configured (the report says why)", file=sys.stderr)
    return 2


def _cmd_threed(args: argparse.Namespace) -> int:
    from .io.threed_project import load_threed_project, run_threed_project
    from .io.report import to_json
    from .io.threed_report import threed_csv_tables, threed_summary, threed_text_report

    project = load_threed_project(args.project)
    overrides = {"scale": "a priori"} if args.a_priori else {}
    from .io.statistics_report import statistics_sections
    stopping = stopping_overrides(args)
    result = run_threed_project(project, **overrides, **stopping)
    summary = threed_summary(project, result)
    report = threed_text_report(summary, corrections=args.corrections)
    extra, stats = statistics_sections(result.lsq, args, **stopping)
    summary.update(stats)
    report += extra
    tables = {"report.txt": report, **threed_csv_tables(summary)}
    return _finish(args, report, to_json(summary), tables)


def _cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from .io.report import to_json
    from .io.threed_sim_report import simulation_csv, simulation_summary, simulation_text_report
    from .io.threed_simulation_project import load_threed_simulation, run_threed_simulation

    setup = load_threed_simulation(args.project)
    sim = run_threed_simulation(
        setup, cases=args.cases, seed=args.seed,
        scale=None if args.scale is None else args.scale * setup.model_factor / setup.ground_factor,
        rotation=None if args.rotation is None else np.radians(args.rotation), **stopping_overrides(args))
    summary = simulation_summary(setup, sim)
    report = simulation_text_report(summary)
    tables = {"simulation_report.txt": report, "simulation_cases.csv": simulation_csv(setup, sim)}
    rc = _finish(args, report, to_json(summary), tables)
    # No case converged: the prediction is impossible as configured (the
    # report and JSON say so), as with `sapgo simulate`.
    if rc == 0 and "converged" not in sim.status:
        return _impossible(args.project, "no case converged")
    return rc


def _cmd_surface(args: argparse.Namespace) -> int:
    from .io.surface import load_surface_points, surface_summary, surface_text_report
    from .io.report import to_json
    from .threed import surface_orientation

    ids, xyz, cov, unit = load_surface_points(args.points, args.units, args.sigma)
    try:
        res = surface_orientation(xyz, cov, ids=ids, fix_scale=args.fix_scale)
    except InputError as exc:  # the points of the table do not define a surface
        raise InputError(exc.reason, file=args.points) from None
    summary = surface_summary(args.points, unit, res)
    report = surface_text_report(summary)
    return _finish(args, report, to_json(summary), {})


def _cmd_adjust(args: argparse.Namespace) -> int:
    from .io.bundle_project import load_bundle_project, run_bundle_project
    from .io.bundle_report import bundle_csv_tables, bundle_summary, bundle_text_report
    from .io.report import to_json

    project = load_bundle_project(args.project)
    overrides = {"scale": "a priori"} if args.a_priori else {}
    from .io.statistics_report import statistics_sections
    stopping = stopping_overrides(args)
    result = run_bundle_project(project, **overrides, **stopping)
    summary = bundle_summary(project, result)
    report = bundle_text_report(summary, corrections=args.corrections)
    extra, stats = statistics_sections(result.lsq, args, **stopping)
    summary.update(stats)
    report += extra
    tables = {"report.txt": report, **bundle_csv_tables(summary, result, project)}
    return _finish(args, report, to_json(summary), tables)


def _cmd_network(args: argparse.Namespace) -> int:
    from .io.gama_xml import read_network
    from .io.krumm import krumm_problem
    from .io.network_report import network_summary, network_text_report
    from .io.report import to_json
    from .lsq import solve

    if args.gama_xml is not None and (args.out or args.json):
        raise InputError("converts the network without adjusting it; --out and --json belong to the "
                         "adjustment (run the two separately)", field="--gama-xml")
    net = read_network(args.file)   # Krumm or gama-local XML, told apart by content
    if args.gama_xml is not None:
        # Conversion needs no adjustment, so a network sapgo cannot (yet) adjust converts too.
        from pathlib import Path

        from .io.files import inputs_read
        from .io.gama_xml import gama_xml_text
        target = args.gama_xml
        if target == "" or "\x00" in target:
            raise InputError(f"{target!r}: not a usable path (empty, or with a NUL byte)", field="--gama-xml")
        if Path(target).resolve() in inputs_read():
            raise InputError(f"refusing to write {target}: it is the network file read", field="--gama-xml")
        text = gama_xml_text(net)
        note = (f"wrote {target}: gama-local XML, {len(net.ids)} points, {len(net.observations)} observations, "
                f"{len(net.clusters)} correlated groups (axes-xy en, clockwise angles in gon, σ in mm and cc)\n")
        from .io.atomic import deliver
        return deliver(note, text, {}, out=None, json_path=target, quiet=args.quiet)
    from .io.statistics_report import statistics_sections
    stopping = stopping_overrides(args)
    res = solve(krumm_problem(net), **stopping)
    summary = network_summary(net, res, probability=args.confidence, alpha=args.alpha, power=args.power,
                              outlier_scale="a posteriori" if args.tau else "a priori", snooping=args.snooping)
    report = network_text_report(summary)
    # The network report has reliability and snooping in it; VCE is added.
    extra, stats = statistics_sections(res, argparse.Namespace(vce=args.vce), **stopping)
    summary.update(stats)
    report += extra
    return _finish(args, report, to_json(summary), {"report.txt": report})


EXPERIMENTS = ("apollo15", "cantilever", "controls", "vce")


def _cmd_study(args: argparse.Namespace) -> int:
    from .io.report import to_json
    from .io import simulation_report as rep
    from .simulate import apollo15_study, cantilever_study, control_effectiveness, run_study

    scale = "a priori" if args.a_priori else None
    plots = not args.no_plots
    if plots:
        from .io import simulation_plots as pl
        if not pl.available():
            print("sapgo: note: no plots (matplotlib is not installed: pip install 'sapgo[plots]')",
                  file=sys.stderr)
            plots = False
    if args.experiment == "vce":
        unused = [o for o, given in (("--workers", args.workers), ("--scheduler", args.scheduler),
                                     ("--a-priori", args.a_priori), ("--stop", args.stop),
                                     ("--tolerance", args.tolerance), ("--max-iterations", args.max_iterations))
                  if given]
        if unused:
            # The VCE study runs its cases in this process, a posteriori, with the default stopping rule.
            raise InputError(f"{', '.join(unused)} {'is' if len(unused) == 1 else 'are'} not used by the vce "
                             "experiment", field=unused[0])
        from .io.vce_study_report import vce_study_csv, vce_study_summary, vce_study_text_report
        from .simulate import apollo15_vce_study
        st = apollo15_vce_study(cases=args.cases or 200, seed=args.seed or 0, sigma_v=args.sigma_v,
                                tracking_factor=args.tracking_factor, attitude_factor=args.attitude_factor,
                                method=args.vce_method)
        summary = vce_study_summary(st)
        report = vce_study_text_report(summary)
        rc = _finish(args, report, to_json(summary), {"report.txt": report, "vce_cases.csv": vce_study_csv(st),
                                                       "summary.json": to_json(summary)})
        if rc == 0 and st.n_ok == 0:
            return _impossible("vce", "no case converged")
        return rc
    if args.experiment == "controls":
        ce = control_effectiveness(cases=args.cases or 5, seed=args.seed or 0, scale=scale or "a priori")
        summary = rep.effectiveness_summary(ce)
        report = rep.effectiveness_text_report(summary)
        files: dict[str, str | bytes] = {"report.txt": report, "control_effectiveness.csv": rep.effectiveness_csv(summary)}
        if plots:
            for i, sv in enumerate(ce.sigma_v):
                files[f"control_effectiveness_{sv:.1f}.png"] = pl.control_effectiveness_png(ce, i)
        return _finish(args, report, to_json(summary), files)
    extra = {} if scale is None else {"scale": scale}
    if args.experiment == "apollo15":
        study = apollo15_study(args.controls.replace("+", " + "), args.sigma_v, cases=args.cases or 200, seed=args.seed or 0,
                               correlation=args.correlation, truth_correlation=args.truth_correlation, **extra)
    elif args.experiment == "cantilever":
        study = cantilever_study(second=args.second, cases=args.cases or 200, seed=args.seed or 0, **extra)
    else:
        from dataclasses import replace
        from .io.study_project import load_study
        study = load_study(args.experiment)
        changes = {k: v for k, v in (("cases", args.cases), ("seed", args.seed), ("scale", scale)) if v is not None}
        study = replace(study, **changes) if changes else study
    solver = stopping_overrides(args)
    if solver:
        from dataclasses import replace as _replace
        study = _replace(study, **solver)
    result = run_study(study, workers=args.workers, scheduler=args.scheduler,
                       progress=None if not args.quiet else False)
    summary = rep.study_summary(result)
    report = rep.study_text_report(summary)
    files = {"report.txt": report, **rep.study_csv_tables(result, summary), "summary.json": to_json(summary)}
    if plots:
        files.update({"stations.png": pl.station_errors_png(result), "centre_points.png": pl.centre_points_png(result),
                      "normalized_errors.png": pl.normalized_errors_png(result),
                      "iterations.png": pl.iterations_png(result)})
    rc = _finish(args, report, to_json(summary), files)
    # Every case failed (an incomplete datum, say): the study is impossible as
    # configured. Its report and JSON are written, and say why.
    if rc == 0 and result.impossible:
        return _impossible(args.experiment, "every case failed")
    return rc


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as one line (the message and where to
    find the usage), as every other error of sapgo."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"sapgo: error: {self.prog}: {_one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sapgo", description="Adjustment of photogrammetric and geodetic "
                                "observations with honest accuracy analysis.")
    p.add_argument("--version", action="version", version=f"sapgo {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("threed", help="absolute orientation by the weighted 3D conformal transformation")
    t.add_argument("project", help="THREED project file (TOML)")
    t.add_argument("--out", metavar="DIR", help="write report.txt and CSV tables into DIR")
    t.add_argument("--json", metavar="PATH", help="write the results as JSON")
    t.add_argument("--corrections", action="store_true", help="print every parameter's correction per iteration")
    t.add_argument("--a-priori", action="store_true", help="report σ from the stated σ alone (σ0²N⁻¹ with the "
                   "predefined σ0) instead of scaled by the computed σ0")
    t.add_argument("--quiet", action="store_true", help="do not print the report")
    add_stopping_arguments(t)
    add_statistics_arguments(t)
    t.set_defaults(func=_cmd_threed)

    s = sub.add_parser("threed-simulate", help="predict orientation accuracy by simulation and check σ "
                       "against true errors")
    s.add_argument("project", help="simulation set-up ([simulation] manifest), or a THREED project whose "
                   "control points' ground coordinates are taken as the truth")
    s.add_argument("--cases", type=case_count, help="independent cases (default: the set-up's, or 100)")
    s.add_argument("--seed", type=seed, help="random seed; case c uses default_rng([seed, c]) (default: the set-up's, or 0)")
    s.add_argument("--scale", type=positive_float, help="true model scale, model units per ground unit "
                   "(default: the set-up's, or that of the project's data)")
    s.add_argument("--rotation", type=float_range(-720.0, 720.0, name="degrees"), nargs=3, metavar=("OMEGA", "PHI", "KAPPA"),
                   help="true rotation in degrees (default: the set-up's, or 0 0 0)")
    s.add_argument("--out", metavar="DIR", help="write simulation_report.txt and simulation_cases.csv into DIR")
    s.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    s.add_argument("--quiet", action="store_true")
    add_stopping_arguments(s)
    s.set_defaults(func=_cmd_simulate)

    f = sub.add_parser("surface", help="uncertainty in the orientation of a surface defined by points "
                       "with covariance")
    f.add_argument("points", help="CSV table: point, X, Y, Z, sX, sY, sZ [, rXY, rXZ, rYZ]")
    f.add_argument("--units", default="m", help="length unit of the table (default m)")
    f.add_argument("--sigma", type=positive_float, nargs=3, metavar=("SX", "SY", "SZ"),
                   help="default σ where the table has none")
    f.add_argument("--fix-scale", action="store_true", help="hold the scale at 1")
    f.add_argument("--json", metavar="PATH")
    f.add_argument("--quiet", action="store_true")
    f.set_defaults(func=_cmd_surface)

    a = sub.add_parser("adjust", help="SAPGO-A: simultaneous adjustment of photogrammetric and geodetic "
                       "observations (bundle block adjustment with error analysis)")
    a.add_argument("project", help="SAPGO-A project file (TOML naming CSV tables)")
    a.add_argument("--out", metavar="DIR", help="write report.txt and CSV tables into DIR")
    a.add_argument("--json", metavar="PATH", help="write the results as JSON")
    a.add_argument("--corrections", action="store_true",
                   help="print every parameter's correction in every iteration")
    a.add_argument("--a-priori", action="store_true", help="report σ from the stated σ alone (σ0²N⁻¹ with the "
                   "predefined σ0) instead of scaled by the computed σ0")
    a.add_argument("--quiet", action="store_true", help="do not print the report")
    add_stopping_arguments(a)
    add_statistics_arguments(a)
    a.set_defaults(func=_cmd_adjust)
    m = sub.add_parser("simulate", help="Monte Carlo study of SAPGO-A on DTAGEN strips: predicted σ against "
                       "true errors (the seeds' experiments, or a study manifest)")
    m.add_argument("experiment", help="apollo15 (the Apollo 15 strip with a combination of controls), "
                   "cantilever (photo 1 and station 2 fixed, no other control), controls (σ of every control "
                   "combination at σ_V 0.1/0.5/1.0 m/s, Figs 9–11), vce (the Apollo 15 strip adjusted with wrong tracking and "
                   "attitude weights, recovered by variance-component estimation), or a study manifest (TOML)")
    m.add_argument("--controls", default="all", choices=["tracking", "tracking+altimeter", "tracking+attitude", "all"],
                   help="apollo15: the controls (default all: tracking, altimeter and attitude)")
    m.add_argument("--sigma-v", type=positive_float, default=0.5, help="apollo15: velocity σ of the tracking [m/s] "
                   "(default 0.5)")
    m.add_argument("--correlation", default="independent", choices=["independent", "random-walk", "velocity"],
                   help="apollo15: tracking model — the seeds' independent σ per station (Table 1), or correlated")
    m.add_argument("--truth-correlation", choices=["independent", "random-walk", "velocity"],
                   help="apollo15: draw the tracking errors from this model while weighting by --correlation "
                   "(what a simplified weighting costs)")
    m.add_argument("--second", default="position", choices=["position", "orientation"],
                   help="cantilever: what of photo 2 is held (default position, as Wong 1975)")
    m.add_argument("--tracking-factor", type=float_range(1e-3, 1e3), default=3.0,
                   help="vce: the tracking σ told to the first adjustment, times the true one (default 3)")
    m.add_argument("--attitude-factor", type=float_range(1e-3, 1e3), default=1.0 / 3.0,
                   help="vce: the stellar-camera σ told to the first adjustment, times the true one (default 1/3)")
    m.add_argument("--vce-method", default="foerstner", choices=["foerstner", "helmert"],
                   help="vce: Förstner's estimator (any size) or Helmert's (rigorous σ; dense) (default foerstner)")
    m.add_argument("--cases", type=case_count, help="independent cases (default 200; controls: 5)")
    m.add_argument("--seed", type=seed, help="case c draws from default_rng([seed, c]) (default 0)")
    m.add_argument("--workers", type=int_range(1, 1024), help="local worker processes (default: the CPUs; 1: serial)")
    m.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on a Dask distributed cluster "
                   "(tcp://host:8786); needs sapgo[dask]")
    m.add_argument("--a-priori", action="store_true", help="σ from the stated σ alone instead of scaled by "
                   "each case's computed σ0")
    m.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    m.add_argument("--out", metavar="DIR", help="write report.txt, CSV tables, summary.json and plots into DIR")
    m.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    m.add_argument("--quiet", action="store_true", help="no report, no progress bar")
    add_stopping_arguments(m, max_iterations=30)
    m.set_defaults(func=_cmd_study)

    from .io.slope_project import add_parser as add_slope_parser
    add_slope_parser(sub)

    k = sub.add_parser("network", help="adjust a geodetic network given in the Krumm format or as GNU Gama's "
                       "gama-local XML (distances, angles, directions, azimuths, heights, vectors, observed "
                       "coordinates; fixed or free datum)")
    k.add_argument("file", help="network file: Krumm format (as read by GNU Gama's krumm2gama-local) or "
                   "gama-local XML, told apart by content")
    k.add_argument("--out", metavar="DIR", help="write report.txt into DIR")
    k.add_argument("--json", metavar="PATH", help="write the results as JSON")
    k.add_argument("--gama-xml", metavar="OUT.xml", help="convert instead of adjusting: write the network as "
                   "gama-local XML (x east, y north, clockwise angles in gon, σ in mm and cc; values read back "
                   "exactly) and stop; not with --out or --json")
    k.add_argument("--confidence", type=float_range(0.5, 0.9999), default=0.95, metavar="P",
                   help="probability of the confidence ellipses (default 0.95, as Gama's conf-pr)")
    k.add_argument("--tau", action="store_true", help="outlier test by Pope's τ with the computed m0 instead "
                   "of Baarda's w with σ0 a priori")
    k.add_argument("--quiet", action="store_true")
    add_stopping_arguments(k)
    # Reliability is always in the network report.
    add_statistics_arguments(k, reliability=False)
    k.set_defaults(func=_cmd_network)

    from .io.calibration_project import add_parser as add_calibrate_parser
    add_calibrate_parser(sub)
    from .io.aicon import add_parser as add_aicon_parser
    add_aicon_parser(sub)
    return p


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def _one_line(text: str) -> str:
    """A message as one printable line: line breaks and other control
    characters (from quoted CSV cells, binary input) are shown escaped."""
    return _CONTROL.sub(lambda m: {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(m[0], f"\\x{ord(m[0]):02x}"),
                        text)


def _primary_input(args: argparse.Namespace) -> str | None:
    """The file a command was asked to process (for errors that arise after
    reading it, from the adjustment itself)."""
    for name in ("project", "file", "points", "block", "experiment", "prefix"):
        v = getattr(args, name, None)
        if isinstance(v, str) and (os.path.exists(v) or os.path.exists(v + ".ior")):
            return v
    return None


def _message(exc: SapgoError, args: argparse.Namespace) -> str:
    """One line naming the input: an error raised by the adjustment (a
    singular system, non-finite residuals) is prefixed with the file it came
    from; an error about a command-line option names the option."""
    text = str(exc)
    where = _primary_input(args)
    option = isinstance(exc, InputError) and exc.file is None and str(exc.field or "").startswith("--")
    if where is not None and not option and not (isinstance(exc, InputError) and exc.file is not None) \
            and where not in text:
        text = f"{where}: {text}"
    return _one_line(text)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an exception so that staged output is cleaned up."""


def _on_sigterm(signum, frame):
    raise _Terminated


def _interruption(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt (or SIGTERM) that ``exc`` is or was caused by."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (0 done, 2 bad input or
    option, 130/143 interrupted by SIGINT/SIGTERM)."""
    from .io import atomic
    from .io.files import recording_inputs

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    atomic.reset_committed()
    args = None
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:   # --help, --version, a usage error
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        import numpy as np
        with recording_inputs():
            try:
                # Degenerate but valid input can make NumPy warn mid-computation; the
                # engine checks its results for finiteness and reports in words.
                with np.errstate(all="ignore"):
                    return args.func(args)
            except SapgoError as exc:
                print(f"sapgo: error: {_message(exc, args)}", file=sys.stderr)
                return 2
            except np.linalg.LinAlgError as exc:
                # Input that passes every check but is numerically absurd (coordinates
                # of 1e300, a scale of 1e-300) ends here rather than in a traceback.
                where = _primary_input(args)
                print(f"sapgo: error: {where + ': ' if where else ''}numerical failure ({_one_line(str(exc))}); "
                      "check the input for values of absurd size", file=sys.stderr)
                return 2
    except (KeyboardInterrupt, ImportError) as exc:
        # An interruption while a C extension initialises (SciPy's, say)
        # surfaces as "ImportError: initialization failed" caused by it.
        cause = _interruption(exc)
        if cause is None:
            raise
        exc = cause
        written = atomic.committed()
        what = ("the output set was written completely before" if written else "no output was written")
        name = "terminated" if isinstance(exc, _Terminated) else "interrupted"
        print(f"sapgo: {name}; {what}", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
