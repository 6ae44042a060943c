"""Fuzzing machinery shared by ``tests/test_fuzz.py`` (a short run) and
``bench/fuzz.py`` (the long run).

The promise of the command line (``sapgo.cli.main``) that is checked here:

* every input error → exit status 2 and ONE line on standard error,
  ``sapgo: error: FILE[:LINE], field 'F': what was expected``;
* success → exit status 0, finite results (or a verdict of "not reliable"
  where a number is not finite), the complete ``--out`` set and ``--json``;
* never an exception escaping ``main`` (a traceback), never another exit
  status, never a hang, never a partial output set, never an input changed.

How a case is made
------------------
A :class:`Seed` is one command's example project: every file of the
example directory (``examples/...``; the AICON block is synthesised, see
:func:`synthetic_aicon_block`) and the command line. A case is the seed with
one to three :class:`Mutation` applied: bytes (flip, insert, delete,
truncate; NUL, 0x85, CR, BOM, U+2028, ...), lines (delete, duplicate, swap),
CSV structure (drop, duplicate, rename, reorder columns; empty, extra,
quoted-with-newline and absurd cells), TOML values (nan, inf, -1, 0, 1e308,
1e-308, a 5000-digit integer, wrong types, empty lists, unknown keys, missing
tables, file names that do not exist), Krumm and AICON tokens, command-line
option values and coordinate offsets (1e6, 1e9, 1e300 added to a table's
coordinates).

Every random decision goes through a :class:`Chooser`: Hypothesis's
``st.data()`` in the tests (:class:`HypothesisChooser`, so that the short run
is reproducible and shrinkable) and :class:`random.Random` in the long run
(:class:`RandomChooser`). A mutation is stored as data (operation, file,
concrete parameters), so a failing case can be replayed with fewer
mutations (:func:`minimize`).

How a case is judged
--------------------
:func:`run_case` writes the files into a fresh directory, hashes them, runs
``main(argv)`` in this process with standard output and error captured and a
SIGALRM time bound, and :func:`classify`-es the outcome: ``OK``,
``INPUT_ERROR``, ``IMPOSSIBLE`` (a simulation — ``simulate``,
``threed-simulate``, ``calibrate --simulate`` — impossible as configured:
exit 2, one ``sapgo: error: ...: impossible as configured`` line, and its
complete report and JSON written), or one of the failures in
:data:`FAILURES`; two
more labels are counted but not (yet) failures: ``MSG_NO_FILE`` (a one-line
error after a *file* mutation that names no file) and ``OK_WARNING`` (exit 0,
but a Python warning would have been printed on standard error).
"""

from __future__ import annotations

import collections
import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import resource
import shlex
import shutil
import signal
import tempfile
import time
import tomllib
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
SHARED_DATA = REPO.parent / "shared" / "data"

# ---------------------------------------------------------------------------
# outcomes

OK = "OK"
OK_WARNING = "OK_WARNING"            # exit 0, but a Python warning reached stderr
INPUT_ERROR = "INPUT_ERROR"          # exit 2, one good line naming a file (or an option)
IMPOSSIBLE = "IMPOSSIBLE"            # a simulation impossible as configured: exit 2, report written
MSG_NO_FILE = "MSG_NO_FILE"          # exit 2, one line, but a file was mutated and none is named
TRACEBACK = "TRACEBACK"              # an exception escaped main, or exit status not 0/2
HANG = "HANG"                        # over the time bound
INPUT_CHANGED = "INPUT_CHANGED"      # an input file changed, vanished or appeared
PARTIAL_OUTPUT = "PARTIAL_OUTPUT"    # an incomplete --out set, leftovers, or output despite an error
BAD_MESSAGE = "BAD_MESSAGE"          # exit 2 with 0 or several lines, or not "sapgo: error:"
NONFINITE = "NONFINITE"              # exit 0 with NaN/Infinity in the results and no "not reliable"

#: Outcomes the short test refuses.
FAILURES = (TRACEBACK, HANG, INPUT_CHANGED, PARTIAL_OUTPUT, BAD_MESSAGE, NONFINITE)
#: Every outcome, in the order of the tables.
OUTCOMES = (OK, OK_WARNING, INPUT_ERROR, IMPOSSIBLE, MSG_NO_FILE) + FAILURES
#: Worst first: the label of a case that shows several problems.
_PRIORITY = (HANG, TRACEBACK, INPUT_CHANGED, PARTIAL_OUTPUT, NONFINITE, BAD_MESSAGE, MSG_NO_FILE,
             OK_WARNING, IMPOSSIBLE, INPUT_ERROR, OK)


# ---------------------------------------------------------------------------
# choosers


class Skip(Exception):
    """A mutation that does not apply to the current state (a no-op)."""


class Chooser:
    """The source of every random decision."""

    def integer(self, lo: int, hi: int) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def choice(self, seq: Sequence[Any]) -> Any:
        if not seq:
            raise Skip("nothing to choose from")
        return seq[self.integer(0, len(seq) - 1)]

    def weighted(self, pairs: Sequence[tuple[float, Any]]) -> Any:
        pairs = [(int(round(w * 10)), x) for w, x in pairs if w > 0]
        if not pairs:
            raise Skip("nothing to choose from")
        k = self.integer(0, sum(w for w, _ in pairs) - 1)
        for w, x in pairs:
            if k < w:
                return x
            k -= w
        return pairs[-1][1]  # pragma: no cover

    def boolean(self) -> bool:
        return self.integer(0, 1) == 1


class RandomChooser(Chooser):
    def __init__(self, rng) -> None:
        self.rng = rng

    def integer(self, lo: int, hi: int) -> int:
        return self.rng.randint(lo, hi)


class HypothesisChooser(Chooser):
    def __init__(self, data) -> None:
        from hypothesis import strategies as st
        self.data = data
        self._st = st

    def integer(self, lo: int, hi: int) -> int:
        return self.data.draw(self._st.integers(lo, hi))


# ---------------------------------------------------------------------------
# seeds


@dataclass(frozen=True)
class OptSpec:
    """A command-line option and the values the fuzzer gives it.

    ``values`` is a list of argument lists (``[]`` for a flag, which is then
    toggled); ``repeat``: the option may occur several times (``--prior``),
    a new occurrence is added instead of replacing the old one."""

    name: str
    values: tuple[tuple[str, ...], ...] = ((),)
    repeat: bool = False

    @property
    def flag(self) -> bool:
        return self.values == ((),)


def _opt(name: str, *values: Any, repeat: bool = False) -> OptSpec:
    vals = tuple(tuple(str(x) for x in v) if isinstance(v, (list, tuple)) else (str(v),) for v in values)
    return OptSpec(name, vals or ((),), repeat)


_HUGE = str(10 ** 9)
STOPPING = (
    _opt("--max-iterations", -1, 0, 1, 2, _HUGE, 2 ** 63, "abc", "1e3"),
    _opt("--tolerance", "nan", -1, 0, "1e-300", "1e300", "inf", 0.5, "abc"),
    _opt("--stop", "wong1974", "corrections", "bogus"),
)
CASES = _opt("--cases", 0, -1, 1, 3, _HUGE, "abc", 2.5)
SEEDS_OPT = _opt("--seed", -1, 2 ** 64, 0, 7, "abc")
QUIET = _opt("--quiet")


@dataclass
class Seed:
    """One command's example project.

    Attributes
    ----------
    name : str
        ``command:what``.
    command : str
    files : dict of relative path to bytes
        Every file copied into the case's input directory.
    argv : list of str
        The command line without ``--out``/``--json``; ``{in}`` stands for
        the input directory.
    targets : dict of relative path to kind
        The files the command reads, by format: ``toml``, ``csv``,
        ``krumm``, ``aicon``, ``xml`` (gama-local).
    options : tuple of OptSpec
    out : tuple of str or None
        The files a successful run must leave in ``--out DIR``; None when the
        command takes no ``--out``.
    out_by_argv : callable or None
        Overrides ``out`` from the final argv (``simulate controls``).
    """

    name: str
    command: str
    files: dict[str, bytes]
    argv: list[str]
    targets: dict[str, str]
    options: tuple[OptSpec, ...] = ()
    out: tuple[str, ...] | None = None
    json: bool = True
    weights: dict[str, float] = field(default_factory=dict)

    def state(self) -> "State":
        return State(dict(self.files), list(self.argv))


@dataclass
class State:
    files: dict[str, bytes]
    argv: list[str]

    def copy(self) -> "State":
        return State(dict(self.files), list(self.argv))


def _read_dir(d: Path, skip: Iterable[str] = ()) -> dict[str, bytes]:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and p.name not in skip and "__pycache__" not in p.parts}


OUT_THREED = ("report.txt", "parameters.csv", "control_points.csv", "transformed_points.csv", "iterations.csv")
OUT_ADJUST = ("report.txt", "photos.csv", "points.csv", "check_points.csv", "cameras.csv", "iterations.csv",
              "image_residuals.csv", "surface_residuals.csv", "outliers.csv")
OUT_SIM = ("simulation_report.txt", "simulation_cases.csv")
OUT_STUDY = ("report.txt", "stations.csv", "centre_points.csv", "cases.csv", "cases_points.csv", "summary.json")
OUT_CONTROLS = ("report.txt", "control_effectiveness.csv")
OUT_CALIBRATE = ("report.txt", "parameters.csv", "correlation.csv", "reseau.csv", "iterations.csv")
OUT_AICON = ("report.txt", "stations.csv", "points.csv", "cameras.csv")
OUT_SLOPE = ("report.txt", "slopes.csv")

_AICON_CACHE: dict[str, bytes] | None = None


def synthetic_aicon_block() -> dict[str, bytes]:
    """A small AICON export (1 camera, 8 convergent images, 30 points, one
    scale bar) in the formats of :mod:`sapgo.io.aicon`, made with the AICON
    camera model of :mod:`sapgo.observations.aicon_camera` and image noise
    of 0.5 µm; deterministic."""
    global _AICON_CACHE
    if _AICON_CACHE is not None:
        return dict(_AICON_CACHE)
    import numpy as np
    from sapgo.geometry.rotation import rotation_matrix
    from sapgo.observations.aicon_camera import aicon_project

    rng = np.random.default_rng(2024)
    cam = np.array([-28.78507, 0.01735, 0.05669, -1.09607e-4, 1.49566e-7, 0.0, 5.79843e-6, -8.64454e-6,
                    -7.00801e-5, -3.12627e-5, 13.488])
    pts = rng.uniform(-400.0, 400.0, (30, 3))
    pts[:, 2] = rng.uniform(-150.0, 150.0, 30)
    st = []
    for k in range(8):
        az = 2 * np.pi * k / 8
        om, ph, ka = 0.55 * np.cos(az), 0.55 * np.sin(az), (0.0 if k % 2 else np.pi / 2) + 0.1 * k
        M = np.asarray(rotation_matrix(om, ph, ka)).reshape(3, 3)
        centre = M[2] * 1800.0           # the camera looks along −N, towards the origin
        st.append([*centre, om, ph, ka])
    st = np.array(st)
    ior = ("       1     -999   {:.5f}     {:.5f}     {:.5f} {:.5e} {:.5e}     {:.3f}\n"
           "                                               {:.5e}\n"
           "                                               {:.5e} {:.5e}\n"
           "                                               {:.5e} {:.5e}\n"
           "                                                  35.96800    23.97900  8688  5792\n").format(
        cam[0], cam[1], cam[2], cam[3], cam[4], cam[10], cam[5], cam[6], cam[7], cam[8], cam[9])
    eor = "".join(f"{k + 1:8d}      1 {s[0]:12.5f} {s[1]:12.5f} {s[2]:12.5f} {s[3]:14.8f} {s[4]:14.8f} "
                  f"{s[5]:14.8f} 0 307 3\n" for k, s in enumerate(st))
    obc = "".join(f"{j + 1:10d} {p[0]:11.4f} {p[1]:11.4f} {p[2]:11.4f}      0.0030      0.0030      0.0030 "
                  f"{len(st):2d}  1  1  0\n" for j, p in enumerate(pts))
    phc = []
    for k in range(len(st)):
        S = np.tile(st[k], (len(pts), 1))
        xy, _ = aicon_project(S, pts, np.tile(cam, (len(pts), 1)))
        xy = xy + rng.normal(0.0, 0.0005, xy.shape)
        for j in range(len(pts)):
            phc.append(f"{k + 1:8d} {j + 1:8d} {xy[j, 0]:.12f} {xy[j, 1]:.12f} 0.000068456884 0.000130246509 "
                       f"0.0 0.0 1 1 1\n")
    d = float(np.linalg.norm(pts[0] - pts[1]))
    scale = f'         0 "Scalebar"        1        2 {d:12.4f}      0.0100  1\n'
    _AICON_CACHE = {"block.ior": ior.encode(), "block.eor": eor.encode(), "block.obc": obc.encode(),
                    "block.phc": "".join(phc).encode(), "block.scale": scale.encode()}
    return dict(_AICON_CACHE)


STATISTICS_OPTS = (_opt("--alpha", 0, 1, "nan", "1e-12", 0.5), _opt("--power", 0, 1, 0.5), _opt("--snooping"),
                   _opt("--vce", "foerstner", "helmert", "minque"))
NETWORK_OPTS = (_opt("--confidence", 0, 1, "nan", 0.5, 0.9999, 0.99999), _opt("--tau"), *STATISTICS_OPTS)


def _gama_xml(krumm: Path) -> bytes:
    """A Krumm network as gama-local XML (the converter under test is sapgo's own)."""
    from sapgo.io.gama_xml import gama_xml_text
    from sapgo.io.krumm import read_krumm
    return gama_xml_text(read_krumm(krumm)).encode("utf-8")


def all_seeds(*, shared: bool = False) -> list[Seed]:
    """Every command's seed; ``shared``: also the Krumm networks of
    ``../shared/data`` when they are there (the long run)."""
    ex = EXAMPLES
    apollo = _read_dir(ex / "apollo15")
    threed_targets = {"model_18-23.toml": "toml", "model_18-23.csv": "csv", "ground_control.csv": "csv"}
    block = _read_dir(ex / "block", skip=("make_example.py",))
    block_targets = {"project.toml": "toml", **{n: "csv" for n in ("photos.csv", "points.csv", "image.csv",
                                                                   "stations.csv", "attitudes.csv", "ranges.csv")}}
    calib = _read_dir(ex / "calibration", skip=("make_example.py",))
    sims = _read_dir(ex / "threed-simulation")
    study = _read_dir(ex / "simulation")
    net = _read_dir(ex / "network")
    slope_pairs = b"# two profiles\nprofile,from,to\nA,126,118\nA,118,110\nB,8,126\n"
    study_opts = (CASES, SEEDS_OPT, _opt("--workers", 0, -1, _HUGE, "x"), _opt("--a-priori"), QUIET,
                  *STOPPING[:2])
    threed_sim_opts = (CASES, SEEDS_OPT, _opt("--scale", "nan", 0, -1, "1e300", "1e-300", "inf", 2),
                       _opt("--rotation", ("nan", 0, 0), ("1e300", 0, 0), (90, 90, 90), (0, 90, 0), (-720, 0, 0),
                            ("inf", 0, 0)), QUIET, *STOPPING)
    seeds = [
        Seed("threed:18-23", "threed", apollo, ["threed", "{in}/model_18-23.toml"], threed_targets,
             (_opt("--a-priori"), _opt("--corrections"), QUIET, *STOPPING, *STATISTICS_OPTS, _opt("--reliability")),
             OUT_THREED),
        Seed("threed-simulate:case1", "threed-simulate", sims,
             ["threed-simulate", "{in}/wong1975_case1.toml", "--cases", "2"],
             {"wong1975_case1.toml": "toml"}, threed_sim_opts, OUT_SIM),
        Seed("threed-simulate:project", "threed-simulate", apollo,
             ["threed-simulate", "{in}/model_18-23.toml", "--cases", "2"], threed_targets, threed_sim_opts, OUT_SIM),
        Seed("surface:ground", "surface", {"ground_control.csv": apollo["ground_control.csv"]},
             ["surface", "{in}/ground_control.csv", "--sigma", "15", "10", "25"], {"ground_control.csv": "csv"},
             (_opt("--sigma", ("nan", 1, 1), (0, 1, 1), (-1, 1, 1), ("1e300",) * 3, ("1e-300",) * 3,
                   ("1e-200",) * 3, ("inf", 1, 1)),
              _opt("--units", "m", "mm", "km", "", "furlong", "nan"), _opt("--fix-scale"), QUIET), None),
        Seed("adjust:block", "adjust", block, ["adjust", "{in}/project.toml"], block_targets,
             (_opt("--a-priori"), _opt("--corrections"), QUIET, *STOPPING, *STATISTICS_OPTS, _opt("--reliability")),
             OUT_ADJUST),
        Seed("network:quadrilateral", "network", net, ["network", "{in}/quadrilateral.dat"],
             {"quadrilateral.dat": "krumm"}, (QUIET, *STOPPING, *NETWORK_OPTS), ("report.txt",)),
        Seed("network:quadrilateral.xml", "network", {"quadrilateral.xml": _gama_xml(ex / "network" / "quadrilateral.dat")},
             ["network", "{in}/quadrilateral.xml"], {"quadrilateral.xml": "xml"}, (QUIET, *STOPPING, *NETWORK_OPTS),
             ("report.txt",)),
        Seed("slope:threed-chain", "slope", apollo | {"model_22-27.toml": apollo["model_22-27.toml"]},
             ["slope", "{in}/model_22-27.toml", "--chain", "126", "118", "110", "103"],
             {"model_22-27.toml": "toml", "model_22-27.csv": "csv", "ground_control.csv": "csv"},
             (_opt("--chain", ("126",), ("126", "126"), ("126", "999"), ("126", "118", "110", "103", "102"),
                   ("8", "126"), ("", "126"), ("126", "118", "126")),
              _opt("--kind", "threed", "adjust", "bogus"), _opt("--eq410"), _opt("--exact-constants"),
              _opt("--a-priori"), QUIET, *STOPPING[:2]), OUT_SLOPE),
        Seed("slope:threed-pairs", "slope", apollo | {"pairs.csv": slope_pairs},
             ["slope", "{in}/model_22-27.toml", "--pairs", "{in}/pairs.csv"],
             {"model_22-27.toml": "toml", "model_22-27.csv": "csv", "pairs.csv": "csv"},
             (_opt("--eq410"), _opt("--exact-constants"), _opt("--a-priori"), _opt("--kind", "threed", "adjust"),
              QUIET), OUT_SLOPE),
        Seed("slope:block", "slope", block, ["slope", "{in}/project.toml", "--chain", "1", "2", "3"],
             {"project.toml": "toml", "points.csv": "csv", "image.csv": "csv", "photos.csv": "csv"},
             (_opt("--chain", ("1",), ("3", "9"), ("1", "999"), ("20", "41", "66"), ("1", "1")),
              _opt("--eq410"), _opt("--a-priori"), _opt("--kind", "threed", "adjust"), QUIET), OUT_SLOPE),
        Seed("calibrate:rbv", "calibrate", calib, ["calibrate", "{in}/project.toml"],
             {"project.toml": "toml", "reseau.csv": "csv"},
             (_opt("--a-priori"), _opt("--corrections"), _opt("--simulate"), QUIET, *STOPPING), OUT_CALIBRATE),
        Seed("calibrate:simulate", "calibrate", {}, ["calibrate", "--simulate", "--cases", "2"], {},
             (_opt("--angle-sigma", "nan", -2, 0, "1e300", "1e-300", (2, 10), (2,) * 8, "abc"),
              _opt("--reseau-sigma", "nan", -1, 0, "1e300", "1e-300", "abc"), CASES, SEEDS_OPT, QUIET,
              *STOPPING), OUT_SIM, weights={"option": 1.0}),
        Seed("aicon:synthetic", "aicon", synthetic_aicon_block(), ["aicon", "{in}/block"],
             {n: "aicon" for n in ("block.ior", "block.eor", "block.obc", "block.phc", "block.scale")},
             (_opt("--sigma-image", "1e300", 0, -1, "nan", "1e-300", "inf", 0.001),
              _opt("--camera-model", "brown", "aicon", "bogus"),
              _opt("--free", "", "ck", "R0", "bogus", "ck,ck", "c,x_p,y_p,k1,k2,k3,p1,p2", ",,,"),
              _opt("--prior", "k1=1e-5", "ck=0", "ck=nan", "foo", "ck=-1", "A1=1e-300", "=1", repeat=True),
              _opt("--test-value", "nan", -1, 0, "inf", "1e-300", 3), QUIET, *STOPPING, *STATISTICS_OPTS,
              _opt("--reliability")), OUT_AICON),
        Seed("simulate:manifest", "simulate", study,
             ["simulate", "{in}/apollo15_ground_control.toml", "--cases", "2", "--workers", "1", "--no-plots"],
             {"apollo15_ground_control.toml": "toml"}, study_opts, OUT_STUDY),
        Seed("simulate:apollo15", "simulate", {}, ["simulate", "apollo15", "--cases", "2", "--workers", "1",
                                                   "--no-plots"], {},
             (*study_opts, _opt("--controls", "tracking", "tracking+altimeter", "tracking+attitude", "all", "x"),
              _opt("--sigma-v", "nan", -1, 0, "1e300", "1e-300", 100, "inf"),
              _opt("--correlation", "independent", "random-walk", "velocity"),
              _opt("--truth-correlation", "independent", "random-walk", "velocity"),
              _opt("--second", "orientation")), OUT_STUDY, weights={"option": 1.0}),
        Seed("simulate:cantilever", "simulate", {}, ["simulate", "cantilever", "--cases", "2", "--workers", "1",
                                                     "--no-plots"], {},
             (*study_opts, _opt("--second", "orientation", "position")), OUT_STUDY, weights={"option": 1.0}),
    ]
    if shared:
        d = SHARED_DATA / "krumm-networks"
        if d.is_dir():
            for p in sorted(d.rglob("*.dat")):
                seeds.append(Seed(f"network:{p.stem}", "network", {p.name: p.read_bytes()},
                                  ["network", "{in}/" + p.name], {p.name: "krumm"}, (QUIET, *STOPPING),
                                  ("report.txt",)))
                x = p.stem + ".xml"
                seeds.append(Seed(f"network:{x}", "network", {x: _gama_xml(p)}, ["network", "{in}/" + x],
                                  {x: "xml"}, (QUIET, *STOPPING), ("report.txt",)))
    return seeds


def seed_by_name(name: str, *, shared: bool = True) -> Seed:
    for s in all_seeds(shared=shared):
        if s.name == name:
            return s
    raise KeyError(name)


# ---------------------------------------------------------------------------
# mutations


@dataclass(frozen=True)
class Mutation:
    op: str
    file: str | None
    params: tuple

    def describe(self) -> str:
        ps = ", ".join(_short(p) for p in self.params)
        return f"{self.op}({(self.file + ': ') if self.file else ''}{ps})"

    def as_json(self) -> dict[str, Any]:
        return {"op": self.op, "file": self.file, "params": [_jsonable(p) for p in self.params]}


def _short(p: Any) -> str:
    r = repr(p)
    return r if len(r) <= 60 else r[:40] + f"...<{len(r)} chars>"


def _jsonable(p: Any) -> Any:
    if isinstance(p, bytes):
        return {"bytes": p.hex()}
    if isinstance(p, tuple):
        return [_jsonable(x) for x in p]
    return p


def mutation_from_json(d: dict[str, Any]) -> Mutation:
    def back(p):
        if isinstance(p, dict) and "bytes" in p:
            return bytes.fromhex(p["bytes"])
        if isinstance(p, list):
            return tuple(back(x) for x in p)
        return p
    return Mutation(d["op"], d["file"], tuple(back(p) for p in d["params"]))


OPS: dict[str, Callable[..., None]] = {}


def _op(fn: Callable[..., None]) -> Callable[..., None]:
    OPS[fn.__name__] = fn
    return fn


def apply(m: Mutation, state: State) -> None:
    """Apply ``m`` to ``state`` in place; :class:`Skip` if it does not fit."""
    if m.file is not None and m.file not in state.files:
        raise Skip(f"no file {m.file}")
    OPS[m.op](state, m.file, *m.params)


# -- byte level --------------------------------------------------------------

SPECIAL_BYTES = (b"\x00", b"\x85", b"\xc2\x85", b"\r", b"\r\n", b"\xff", b"\xef\xbb\xbf", b"\xe2\x80\xa8",
                 b"\t", b'"', b",", b"\n", b"\x0b", b"\x0c", b"\x1c", b"#", b"[", b"=", b"%", b"\\", b"'",
                 b"\xed\xa0\x80", b"\xf0\x9f\x98\x80")


@_op
def byte_flip(state: State, f: str, pos: int, bit: int) -> None:
    b = bytearray(state.files[f])
    if pos >= len(b):
        raise Skip("beyond the end")
    b[pos] ^= 1 << bit
    state.files[f] = bytes(b)


@_op
def byte_insert(state: State, f: str, pos: int, data: bytes) -> None:
    b = state.files[f]
    if pos > len(b):
        raise Skip("beyond the end")
    state.files[f] = b[:pos] + data + b[pos:]


@_op
def byte_replace(state: State, f: str, pos: int, data: bytes) -> None:
    b = state.files[f]
    if pos >= len(b):
        raise Skip("beyond the end")
    state.files[f] = b[:pos] + data + b[pos + len(data):]


@_op
def byte_delete(state: State, f: str, pos: int, n: int) -> None:
    b = state.files[f]
    if pos >= len(b):
        raise Skip("beyond the end")
    state.files[f] = b[:pos] + b[pos + n:]


@_op
def truncate(state: State, f: str, pos: int) -> None:
    state.files[f] = state.files[f][:pos]


@_op
def replace_all_bytes(state: State, f: str, old: bytes, new: bytes) -> None:
    if old not in state.files[f]:
        raise Skip("absent")
    state.files[f] = state.files[f].replace(old, new)


def _pos(ch: Chooser, data: bytes) -> int:
    """A position: mostly at a line start, a separator or anywhere."""
    if not data:
        return 0
    how = ch.integer(0, 2)
    if how == 0:
        starts = [0] + [i + 1 for i, c in enumerate(data) if c == 10 and i + 1 < len(data)]
        return ch.choice(starts)
    if how == 1:
        seps = [i for i, c in enumerate(data) if c in b",= \t"]
        if seps:
            return ch.choice(seps)
    return ch.integer(0, len(data) - 1)


def gen_byte(ch: Chooser, state: State, f: str) -> Mutation:
    data = state.files[f]
    kind = ch.integer(0, 6)
    if kind == 0:
        return Mutation("byte_flip", f, (_pos(ch, data), ch.integer(0, 7)))
    if kind == 1:
        return Mutation("byte_insert", f, (_pos(ch, data), ch.choice(SPECIAL_BYTES)))
    if kind == 2:
        return Mutation("byte_replace", f, (_pos(ch, data), ch.choice(SPECIAL_BYTES)))
    if kind == 3:
        return Mutation("byte_delete", f, (_pos(ch, data), ch.choice((1, 1, 2, 8, 64))))
    if kind == 4:
        frac = ch.choice((0, 1, 2, 5, 9))
        return Mutation("truncate", f, (len(data) * frac // 10 if frac else ch.choice((0, 1)),))
    if kind == 5:
        return Mutation("replace_all_bytes", f, (b"\n", ch.choice((b"\r", b"\r\n", b"\xc2\x85", b"\x85",
                                                                   b"\xe2\x80\xa8", b"\n\n", b"\x00\n"))))
    old = ch.choice((b",", b".", b" ", b"=", b"\"", b"0"))
    new = ch.choice((b";", b",", b"\t", b"", b"'", b"\x00", b"1"))
    if old == new:
        raise Skip("same bytes")
    return Mutation("replace_all_bytes", f, (old, new))


# -- line level ---------------------------------------------------------------

def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


@_op
def line_delete(state: State, f: str, i: int) -> None:
    ls = _lines(state.files[f])
    if i >= len(ls):
        raise Skip("no such line")
    del ls[i]
    state.files[f] = b"\n".join(ls)


@_op
def line_duplicate(state: State, f: str, i: int) -> None:
    ls = _lines(state.files[f])
    if i >= len(ls):
        raise Skip("no such line")
    ls.insert(i, ls[i])
    state.files[f] = b"\n".join(ls)


@_op
def line_swap(state: State, f: str, i: int, j: int) -> None:
    ls = _lines(state.files[f])
    if max(i, j) >= len(ls):
        raise Skip("no such line")
    ls[i], ls[j] = ls[j], ls[i]
    state.files[f] = b"\n".join(ls)


@_op
def line_replace(state: State, f: str, i: int, text: bytes) -> None:
    ls = _lines(state.files[f])
    if i >= len(ls):
        raise Skip("no such line")
    ls[i] = text
    state.files[f] = b"\n".join(ls)


@_op
def lines_keep(state: State, f: str, n: int) -> None:
    """Keep the first n lines only."""
    state.files[f] = b"\n".join(_lines(state.files[f])[:n]) + b"\n"


def gen_line(ch: Chooser, state: State, f: str) -> Mutation:
    n = len(_lines(state.files[f]))
    i = ch.integer(0, max(n - 1, 0))
    kind = ch.integer(0, 4)
    if kind == 0:
        return Mutation("line_delete", f, (i,))
    if kind == 1:
        return Mutation("line_duplicate", f, (i,))
    if kind == 2:
        return Mutation("line_swap", f, (i, ch.integer(0, max(n - 1, 0))))
    if kind == 3:
        return Mutation("line_replace", f, (i, ch.choice((b"", b"garbage", b"[", b"=", b",,,,,,,,,,,,,,", b"\"",
                                                          b"1 2 3", b"# comment", b"x" * 10000))))
    return Mutation("lines_keep", f, (ch.choice((0, 1, 2, 3, n // 2)),))


# -- CSV level -----------------------------------------------------------------

def _csv_load(data: bytes) -> tuple[list[list[str]], int]:
    """Rows and the index of the header row (the first not-comment, not-blank row)."""
    try:
        text = data.decode("utf-8-sig")
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except (UnicodeDecodeError, csv.Error):
        raise Skip("not a CSV table") from None
    for k, r in enumerate(rows):
        if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#"):
            return rows, k
    raise Skip("no header")


def _csv_dump(rows: list[list[str]]) -> bytes:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue().encode("utf-8")


def _data_rows(rows: list[list[str]], h: int) -> list[int]:
    return [k for k in range(h + 1, len(rows)) if rows[k] and not rows[k][0].lstrip().startswith("#")]


def _col(rows: list[list[str]], h: int, name: str) -> int:
    hdr = [c.strip() for c in rows[h]]
    if name not in hdr:
        raise Skip(f"no column {name}")
    return hdr.index(name)


@_op
def csv_drop_column(state: State, f: str, name: str) -> None:
    rows, h = _csv_load(state.files[f])
    j = _col(rows, h, name)
    for k in [h] + _data_rows(rows, h):
        if j < len(rows[k]):
            del rows[k][j]
    state.files[f] = _csv_dump(rows)


@_op
def csv_duplicate_column(state: State, f: str, name: str) -> None:
    rows, h = _csv_load(state.files[f])
    j = _col(rows, h, name)
    for k in [h] + _data_rows(rows, h):
        rows[k].append(rows[k][j] if j < len(rows[k]) else "")
    state.files[f] = _csv_dump(rows)


@_op
def csv_rename_column(state: State, f: str, name: str, new: str) -> None:
    rows, h = _csv_load(state.files[f])
    rows[h][_col(rows, h, name)] = new
    state.files[f] = _csv_dump(rows)


@_op
def csv_reorder_columns(state: State, f: str, perm_seed: int) -> None:
    import random
    rows, h = _csv_load(state.files[f])
    n = len(rows[h])
    perm = list(range(n))
    random.Random(perm_seed).shuffle(perm)
    for k in [h] + _data_rows(rows, h):
        r = rows[k] + [""] * (n - len(rows[k]))
        rows[k] = [r[p] for p in perm] + r[n:]
    state.files[f] = _csv_dump(rows)


@_op
def csv_set_cell(state: State, f: str, row: int, name: str, value: str) -> None:
    rows, h = _csv_load(state.files[f])
    j = _col(rows, h, name)
    data = _data_rows(rows, h)
    if not data:
        raise Skip("no rows")
    k = data[row % len(data)]
    rows[k] += [""] * (j + 1 - len(rows[k]))
    rows[k][j] = value
    state.files[f] = _csv_dump(rows)


@_op
def csv_set_column(state: State, f: str, name: str, value: str) -> None:
    rows, h = _csv_load(state.files[f])
    j = _col(rows, h, name)
    for k in _data_rows(rows, h):
        rows[k] += [""] * (j + 1 - len(rows[k]))
        rows[k][j] = value
    state.files[f] = _csv_dump(rows)


@_op
def csv_degenerate(state: State, f: str, name: str, how: str, arg: float) -> None:
    """Numerically stressful but well-formed: ``same`` (every row the first row's
    value: collinear/coplanar points), ``perturb`` (one row by ``arg``: an
    outlier), ``thin`` (keep every ``arg``-th row), ``scale`` (the column × ``arg``)."""
    rows, h = _csv_load(state.files[f])
    j = _col(rows, h, name)
    data = [k for k in _data_rows(rows, h) if j < len(rows[k]) and rows[k][j] != ""]
    if not data:
        raise Skip("no cells")
    def num(k):
        try:
            return float(rows[k][j])
        except ValueError:
            raise Skip("not numeric") from None
    if how == "same":
        first = rows[data[0]][j]
        for k in data:
            rows[k][j] = first
    elif how == "perturb":
        k = data[int(abs(arg)) % len(data)]
        rows[k][j] = repr(num(k) + arg)
    elif how == "thin":
        keep = set(data[::max(int(arg), 2)])
        rows = [r for k, r in enumerate(rows) if k not in data or k in keep]
    else:
        for k in data:
            rows[k][j] = repr(num(k) * arg)
    state.files[f] = _csv_dump(rows)


@_op
def csv_extra_cell(state: State, f: str, row: int, value: str) -> None:
    rows, h = _csv_load(state.files[f])
    data = _data_rows(rows, h) or [h]
    rows[data[row % len(data)]].append(value)
    state.files[f] = _csv_dump(rows)


@_op
def csv_duplicate_row(state: State, f: str, row: int) -> None:
    rows, h = _csv_load(state.files[f])
    data = _data_rows(rows, h)
    if not data:
        raise Skip("no rows")
    k = data[row % len(data)]
    rows.insert(k + 1, list(rows[k]))
    state.files[f] = _csv_dump(rows)


@_op
def csv_delete_rows(state: State, f: str, keep: int) -> None:
    """Keep only the first ``keep`` data rows."""
    rows, h = _csv_load(state.files[f])
    data = _data_rows(rows, h)
    drop = set(data[keep:])
    if not drop:
        raise Skip("nothing to drop")
    state.files[f] = _csv_dump([r for k, r in enumerate(rows) if k not in drop])


@_op
def csv_header_case(state: State, f: str, how: str) -> None:
    rows, h = _csv_load(state.files[f])
    rows[h] = [getattr(c, how)() for c in rows[h]]
    state.files[f] = _csv_dump(rows)


@_op
def csv_offset(state: State, f: str, columns: tuple, delta: float) -> None:
    """Add ``delta`` to every numeric cell of ``columns``."""
    rows, h = _csv_load(state.files[f])
    hdr = [c.strip() for c in rows[h]]
    idx = [hdr.index(c) for c in columns if c in hdr]
    if not idx:
        raise Skip("no coordinate column")
    for k in _data_rows(rows, h):
        for j in idx:
            if j < len(rows[k]):
                try:
                    rows[k][j] = repr(float(rows[k][j]) + delta)
                except ValueError:
                    pass
    state.files[f] = _csv_dump(rows)


CELL_VALUES = ("nan", "NaN", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e309", "1e-308", "5e-324", "-1", "0",
               "-0", "", "abc", "1,5", "1.5.3", "0x10", "1_000", " 12 ", "9" * 5000, "\uff11\uff12", "\u0663",
               "1e6", "+1", "\u22121", "line\nbreak", "\"quoted\"", "12:34:56", "1e-400", "2", "x" * 300,
               "control", "pass", "check", "CONTROL", "fixed", "999", "1", "rc30", "12:75:00", "-0:00:01",
               "1e-12", "1e12", "0.000001")
COORD_COLUMNS = ("X", "Y", "Z", "x", "y", "z", "X_c", "Y_c", "Z_c")
OFFSETS = (1e6, 1e9, 1e15, 1e300, -1e300)


def gen_csv(ch: Chooser, state: State, f: str) -> Mutation:
    rows, h = _csv_load(state.files[f])
    hdr = [c.strip() for c in rows[h]] or [""]
    name = ch.choice(hdr)
    kind = ch.integer(0, 12)
    if kind >= 11:
        kind = 10
    if kind == 0:
        return Mutation("csv_drop_column", f, (name,))
    if kind == 1:
        return Mutation("csv_duplicate_column", f, (name,))
    if kind == 2:
        other = [c for c in hdr if c != name] or ["other"]
        new = ch.choice((name.lower(), name.upper(), name + " ", " " + name, name + "_", "", ch.choice(other),
                         "unknown", name.capitalize(), "\ufeff" + name))
        return Mutation("csv_rename_column", f, (name, new))
    if kind == 3:
        return Mutation("csv_reorder_columns", f, (ch.integer(0, 1000),))
    if kind in (4, 5):
        return Mutation("csv_set_cell", f, (ch.integer(0, 200), name, ch.choice(CELL_VALUES)))
    if kind == 6:
        return Mutation("csv_set_column", f, (name, ch.choice(("", "0", "nan", "1e300", "-1", "1", "abc"))))
    if kind == 7:
        return Mutation("csv_extra_cell", f, (ch.integer(0, 200), ch.choice(("", "1", "x", "a\nb"))))
    if kind == 8:
        return Mutation("csv_duplicate_row", f, (ch.integer(0, 200),))
    if kind == 9:
        if ch.boolean():
            return Mutation("csv_delete_rows", f, (ch.choice((0, 1, 2, 3)),))
        return Mutation("csv_header_case", f, (ch.choice(("lower", "upper")),))
    how = ch.choice(("same", "perturb", "thin", "scale"))
    arg = {"same": 0.0, "perturb": ch.choice((1e3, -1e3, 0.5, 1e6, 37.0)), "thin": float(ch.choice((2, 3, 5))),
           "scale": ch.choice((0.0, -1.0, 1e6, 1e-6, 1e300, 1e-300))}[how]
    return Mutation("csv_degenerate", f, (name, how, arg))


# -- TOML level ----------------------------------------------------------------

class Raw(str):
    """Literal TOML text for a value."""


TOML_VALUES: dict[str, Any] = {
    "nan": float("nan"), "inf": float("inf"), "-inf": float("-inf"), "-1": -1, "0": 0, "0.0": 0.0,
    "1e308": 1e308, "-1e308": -1e308, "1e-308": 1e-308, "5e-324": 5e-324, "digits5000": Raw("9" * 5000),
    "2**63": 2 ** 63, "-2**63": -(2 ** 63), "str": "oops", "empty-str": "", "true": True, "false": False,
    "[]": [], "{}": {}, "[nan]*3": [float("nan")] * 3, "[1e300]*3": [1e300] * 3, "[0]*3": [0.0] * 3,
    "[-1]*3": [-1.0] * 3, "[1]": [1.0], "[1,2,3,4]": [1.0, 2.0, 3.0, 4.0], "[str]": ["a", "b"],
    "{value=nan}": {"value": float("nan")}, "date": Raw("1979-05-27"), "[[1,2],[3,4]]": [[1, 2], [3, 4]],
    "1e-300": 1e-300, "[1e-300]*3": [1e-300] * 3, "[inf]*3": [float("inf")] * 3, "[0,0]": [0, 0],
    "[1000000000]*2": [10 ** 9] * 2, "1000000000": 10 ** 9,
}
#: Words a project's string values take (units, modes, roles, ids), for type-correct but wrong values.
TOML_WORDS = ("mm", "m", "km", "um", "µm", "MM", "deg", "gon", "rad", "dms", "arcsec", "a priori", "a posteriori",
              "wong1974", "corrections", "k1", "k2", "p1", "corners", "all", "none", "1", "999", "rc30", "free",
              "fixed", "weighted", "nan", " m", "m ")
FILE_VALUES = ("nonexistent.csv", "", ".", "..", "/dev/null", "sub/dir/none.csv", "\x00.csv", "x" * 300 + ".csv")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def _toml_value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if hasattr(v, "isoformat"):
        return v.isoformat()
    raise TypeError(type(v))


def dump_toml(d: dict[str, Any]) -> str:
    out: list[str] = []

    def table(prefix: list[str], t: dict[str, Any]) -> None:
        plain = [(k, v) for k, v in t.items() if not (isinstance(v, dict) and not isinstance(v, Raw))]
        subs = [(k, v) for k, v in t.items() if isinstance(v, dict)]
        if prefix:
            out.append("[" + ".".join(_toml_key(p) for p in prefix) + "]")
        for k, v in plain:
            out.append(f"{_toml_key(k)} = {_toml_value(v)}")
        out.append("")
        for k, v in subs:
            table(prefix + [k], v)

    table([], d)
    return "\n".join(out) + "\n"


def _toml_load(data: bytes) -> dict[str, Any]:
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError):
        raise Skip("not TOML") from None


def _toml_paths(d: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.append(prefix + (k,))
            out += _toml_paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.append(prefix + (i,))
            out += _toml_paths(v, prefix + (i,))
    return out


def _toml_parent(d: Any, path: tuple) -> Any:
    for p in path[:-1]:
        try:
            d = d[p]
        except (KeyError, IndexError, TypeError):
            raise Skip("no such path") from None
    if isinstance(d, dict) and path[-1] not in d or isinstance(d, list) and not (
            isinstance(path[-1], int) and path[-1] < len(d)) or not isinstance(d, (dict, list)):
        raise Skip("no such path")
    return d


def _toml_resolve(tag: str, kind: str) -> Any:
    if kind == "file":
        return tag
    return TOML_VALUES[tag]


@_op
def toml_set(state: State, f: str, path: tuple, tag: str, kind: str = "value") -> None:
    d = _toml_load(state.files[f])
    parent = _toml_parent(d, path)
    parent[path[-1]] = _toml_resolve(tag, kind)
    state.files[f] = dump_toml(d).encode("utf-8")


TOML_FACTORS = (0.0, -1.0, 1e300, 1e-300, 1e-12, 1e12, float("nan"))


def _scaled(v: Any, factor: float) -> Any:
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        if isinstance(v, int) and math.isfinite(factor) and factor == int(factor):
            return int(v * int(factor))
        return float(v) * factor
    if isinstance(v, list):
        return [_scaled(x, factor) for x in v]
    if isinstance(v, dict):
        return {k: _scaled(x, factor) for k, x in v.items()}
    return v


@_op
def toml_scale(state: State, f: str, path: tuple, factor: float) -> None:
    """Multiply every number under ``path`` (``()``: the whole document) by ``factor``."""
    d = _toml_load(state.files[f])
    if path:
        parent = _toml_parent(d, path)
        parent[path[-1]] = _scaled(parent[path[-1]], factor)
    else:
        d = _scaled(d, factor)
    state.files[f] = dump_toml(d).encode("utf-8")


@_op
def toml_delete(state: State, f: str, path: tuple) -> None:
    d = _toml_load(state.files[f])
    parent = _toml_parent(d, path)
    del parent[path[-1]]
    state.files[f] = dump_toml(d).encode("utf-8")


@_op
def toml_add_key(state: State, f: str, table: tuple, key: str, tag: str) -> None:
    d = _toml_load(state.files[f])
    t = d
    for p in table:
        t = t.get(p) if isinstance(t, dict) else None
    if not isinstance(t, dict):
        raise Skip("no such table")
    t[key] = TOML_VALUES[tag]
    state.files[f] = dump_toml(d).encode("utf-8")


@_op
def toml_rename(state: State, f: str, path: tuple, new: str) -> None:
    d = _toml_load(state.files[f])
    parent = _toml_parent(d, path)
    if not isinstance(parent, dict):
        raise Skip("not a table")
    parent[new] = parent.pop(path[-1])
    state.files[f] = dump_toml(d).encode("utf-8")


@_op
def toml_duplicate_key_text(state: State, f: str, line: int) -> None:
    """Repeat a ``key = value`` line (a TOML syntax error)."""
    ls = _lines(state.files[f])
    kv = [i for i, ln in enumerate(ls) if re.match(rb"\s*[A-Za-z0-9_-]+\s*=", ln)]
    if not kv:
        raise Skip("no key")
    i = kv[line % len(kv)]
    ls.insert(i, ls[i])
    state.files[f] = b"\n".join(ls)


def gen_toml(ch: Chooser, state: State, f: str, seed: Seed) -> Mutation:
    d = _toml_load(state.files[f])
    paths = _toml_paths(d)
    if not paths:
        return Mutation("toml_add_key", f, ((), "bogus", ch.choice(sorted(TOML_VALUES))))
    path = ch.choice(paths)
    kind = ch.integer(0, 9)
    if kind <= 4:
        if path[-1] == "file" and ch.boolean():
            others = [n for n in seed.files if n != f]
            return Mutation("toml_set", f, (path, ch.choice(FILE_VALUES + tuple(others) + (f,)), "file"))
        if isinstance(_get(d, path), str) and ch.boolean():
            return Mutation("toml_set", f, (path, ch.choice(TOML_WORDS), "file"))   # "file": the text as it is
        if isinstance(_get(d, path), list) and ch.boolean():
            return Mutation("toml_scale", f, (path, ch.choice(TOML_FACTORS)))
        return Mutation("toml_set", f, (path, ch.choice(sorted(TOML_VALUES))))
    if kind <= 6:
        return Mutation("toml_delete", f, (path,))
    if kind == 7 and ch.integer(0, 3) == 0:
        tables = [p for p in paths if isinstance(_get(d, p), dict)]
        return Mutation("toml_scale", f, (ch.choice(tables) if tables and ch.boolean() else (),
                                          ch.choice(TOML_FACTORS)))
    if kind == 7:
        tables = [()] + [p for p in paths if isinstance(_get(d, p), dict)]
        return Mutation("toml_add_key", f, (ch.choice(tables), ch.choice(("bogus", "sigma0", "file", "Sigma",
                                                                           "cases", "x" * 100)),
                                            ch.choice(sorted(TOML_VALUES))))
    if kind == 8:
        if isinstance(path[-1], int):
            return Mutation("toml_delete", f, (path,))
        new = ch.choice((str(path[-1]).upper(), str(path[-1]) + "s", "bogus", str(path[-1]).capitalize()))
        return Mutation("toml_rename", f, (path, new))
    return Mutation("toml_duplicate_key_text", f, (ch.integer(0, 50),))


def _get(d: Any, path: tuple) -> Any:
    for p in path:
        d = d[p]
    return d


# -- Krumm level -----------------------------------------------------------------

KRUMM_TOKENS = ("nan", "inf", "-inf", "1e308", "-1", "0", "1e-308", "", "x", "9" * 5000, "400°00'00\"",
                "12°75'00\"", "-0°00'01\"", "1-2-3", "12°", "°", "1e400", "Z", "A", "E", "1,5", "0.000",
                "360°00'00\"", "1e-300", "-1e300")
KRUMM_HEADERS = ("[Angles,gon,s]", "[Angles,dms]", "[Angles,xyz,s]", "[Distances,km]", "[Distances,mm,mm]",
                 "[Sigma0]", "[Coordinates]", "[Datum]", "[Directions,dms,s]", "[Azimuth,dms,s]",
                 "[ZenithAngles,gon,cc]", "[LevelledHeightDifferences]", "[SpatialDistances]", "[Unknown]",
                 "[Graphics]", "[", "[]", "[Angles", "[Angles,,]", "[ApproximateOrientation]", "[VerticalAngles]",
                 "[Project]")


def _krumm_split(line: str) -> tuple[list[str], str]:
    m = re.search(r"[%#]", line)
    content, comment = (line[:m.start()], line[m.start():]) if m else (line, "")
    return content.split(), comment


def _krumm_lines(data: bytes) -> list[str]:
    try:
        return data.decode("utf-8").split("\n")
    except UnicodeDecodeError:
        raise Skip("not UTF-8") from None


def _krumm_data_lines(ls: list[str]) -> list[int]:
    return [i for i, ln in enumerate(ls) if _krumm_split(ln)[0]]


@_op
def krumm_token(state: State, f: str, line: int, tok: int, action: str, value: str) -> None:
    ls = _krumm_lines(state.files[f])
    data = _krumm_data_lines(ls)
    if not data:
        raise Skip("no data lines")
    i = data[line % len(data)]
    toks, comment = _krumm_split(ls[i])
    if toks[0].startswith("["):
        raise Skip("a header")
    t = tok % len(toks)
    if action == "replace":
        toks[t] = value
    elif action == "delete":
        del toks[t]
    elif action == "insert":
        toks.insert(t, value)
    elif action == "append":
        toks.append(value)
    elif action == "perturb":                 # an outlier: the number × (1 + value)
        try:
            toks[t] = repr(float(toks[t]) * (1.0 + float(value)))
        except ValueError:
            raise Skip("not a number") from None
    ls[i] = " ".join(toks) + (" " + comment if comment else "")
    state.files[f] = "\n".join(ls).encode("utf-8")


@_op
def krumm_header(state: State, f: str, which: int, new: str) -> None:
    ls = _krumm_lines(state.files[f])
    hs = [i for i, ln in enumerate(ls) if ln.lstrip().startswith("[")]
    if not hs:
        raise Skip("no header")
    ls[hs[which % len(hs)]] = new
    state.files[f] = "\n".join(ls).encode("utf-8")


@_op
def krumm_drop_section(state: State, f: str, which: int, duplicate: bool) -> None:
    ls = _krumm_lines(state.files[f])
    hs = [i for i, ln in enumerate(ls) if ln.lstrip().startswith("[")]
    if not hs:
        raise Skip("no header")
    k = which % len(hs)
    a, b = hs[k], (hs[k + 1] if k + 1 < len(hs) else len(ls))
    ls = ls[:b] + ls[a:b] + ls[b:] if duplicate else ls[:a] + ls[b:]
    state.files[f] = "\n".join(ls).encode("utf-8")


@_op
def krumm_offset(state: State, f: str, delta: float) -> None:
    ls = _krumm_lines(state.files[f])
    sec = None
    for i, ln in enumerate(ls):
        toks, comment = _krumm_split(ln)
        if toks and toks[0].startswith("["):
            sec = toks[0].strip("[]").split(",")[0]
            continue
        if sec == "Coordinates" and len(toks) >= 2:
            new = [toks[0]]
            for t in toks[1:]:
                try:
                    new.append(repr(float(t) + delta))
                except ValueError:
                    new.append(t)
            ls[i] = " ".join(new) + (" " + comment if comment else "")
    state.files[f] = "\n".join(ls).encode("utf-8")


@_op
def krumm_datum(state: State, f: str, text: str) -> None:
    ls = _krumm_lines(state.files[f])
    for i, ln in enumerate(ls):
        if ln.strip().startswith("[Datum"):
            j = i + 1
            while j < len(ls) and not _krumm_split(ls[j])[0]:
                j += 1
            if j < len(ls) and not ls[j].lstrip().startswith("["):
                ls[j] = text
            else:
                ls.insert(i + 1, text)
            state.files[f] = "\n".join(ls).encode("utf-8")
            return
    raise Skip("no datum")


def gen_krumm(ch: Chooser, state: State, f: str) -> Mutation:
    kind = ch.integer(0, 9)
    if kind <= 4:
        action = ch.choice(("replace", "replace", "delete", "insert", "append", "perturb"))
        value = ch.choice(("1e-3", "-0.5", "1e-6", "10", "-1")) if action == "perturb" else ch.choice(KRUMM_TOKENS)
        return Mutation("krumm_token", f, (ch.integer(0, 200), ch.integer(0, 8), action, value))
    if kind == 5:
        return Mutation("krumm_header", f, (ch.integer(0, 20), ch.choice(KRUMM_HEADERS)))
    if kind == 6:
        return Mutation("krumm_drop_section", f, (ch.integer(0, 20), ch.boolean()))
    if kind == 7:
        return Mutation("krumm_offset", f, (ch.choice(OFFSETS),))
    return Mutation("krumm_datum", f, (ch.choice(("free", "fix", "dyn xA", "fix xZ", "fix", "free A B C D E",
                                                  "fix xA yA", "fix xA yA xB yB zA", "fix A", "free Z",
                                                  "fix xA yA xA yA xB yB", "fix xA yA xB yB xC yC xD yD xE yE")),))


# -- gama-local XML level ------------------------------------------------------------

XML_VALUES = ("nan", "inf", "-1", "0", "1e309", "1e-320", "", " ", "abc", "9" * 5000, "Z", "A", "xyz", "XY",
              "45-12-99", "400", "-0", "1e300", "&amp;", "&lt;", "&#0;", "&x;", "right-handed", "sw", "ne",
              "\u0085", "1 2", "0x10")
XML_SNIPPETS = ("<!DOCTYPE g [<!ENTITY x \"xx\">]>", "<!-- -->", "<![CDATA[1]]>", "<?pi x?>",
                "<distance from='A' to='B' val='1'/>", "<cov-mat dim='2' band='0'>1 1</cov-mat>",
                "<point id='A' x='0' y='0'/>", "<obs/>", "<vectors><vec from='A' to='B' dx='1' dy='1' dz='1'/></vectors>",
                "</obs>", "<", "&x;", "<obs><direction to='B' val='0' stdev='1'/></obs>", "<gama-local>")
_XML_ATTR = re.compile(r"""([A-Za-z_:][-A-Za-z0-9_.:]*)\s*=\s*(["'])(.*?)\2""", re.S)


def _xml_text(data: bytes) -> str:
    return data.decode("utf-8", "surrogateescape")


@_op
def xml_attribute(state: State, f: str, which: int, action: str, value: str) -> None:
    """Replace or delete the ``which``-th attribute value of the document."""
    text = _xml_text(state.files[f])
    ms = list(_XML_ATTR.finditer(text))
    if not ms:
        raise Skip("no attribute")
    m = ms[which % len(ms)]
    new = "" if action == "delete" else f'{m.group(1)}={m.group(2)}{value}{m.group(2)}'
    state.files[f] = (text[:m.start()] + new + text[m.end():]).encode("utf-8", "surrogateescape")


@_op
def xml_element(state: State, f: str, which: int, action: str, snippet: str) -> None:
    """Delete, duplicate or insert before the ``which``-th line holding a tag."""
    ls = _xml_text(state.files[f]).split("\n")
    tagged = [i for i, ln in enumerate(ls) if "<" in ln]
    if not tagged:
        raise Skip("no element")
    i = tagged[which % len(tagged)]
    if action == "delete":
        del ls[i]
    elif action == "duplicate":
        ls.insert(i, ls[i])
    else:
        ls.insert(i, snippet)
    state.files[f] = "\n".join(ls).encode("utf-8", "surrogateescape")


def gen_xml(ch: Chooser, state: State, f: str) -> Mutation:
    if ch.integer(0, 2) < 2:
        return Mutation("xml_attribute", f, (ch.integer(0, 400), ch.choice(("replace",) * 5 + ("delete",)),
                                             ch.choice(XML_VALUES)))
    return Mutation("xml_element", f, (ch.integer(0, 200), ch.choice(("delete", "duplicate", "insert", "insert")),
                                       ch.choice(XML_SNIPPETS)))


# -- AICON level ------------------------------------------------------------------

AICON_TOKENS = ("nan", "inf", "-1", "0", "1", "2", "3", "1e308", "1e-308", "abc", "1.5", "999999", "1",
                "-999", "9" * 5000, "1e300", "", "-1e300")


def _aicon_lines(data: bytes) -> list[str]:
    return data.decode("latin-1").split("\n")


@_op
def aicon_token(state: State, f: str, line: int, tok: int, action: str, value: str) -> None:
    ls = _aicon_lines(state.files[f])
    data = [i for i, ln in enumerate(ls) if ln.split()]
    if not data:
        raise Skip("empty")
    i = data[line % len(data)]
    toks = ls[i].split()
    t = tok % len(toks)
    if action == "replace":
        toks[t] = value
    elif action == "delete":
        del toks[t]
    elif action == "perturb":
        try:
            toks[t] = repr(float(toks[t]) + float(value))
        except ValueError:
            raise Skip("not a number") from None
    else:
        toks.append(value)
    ls[i] = " ".join(toks)
    state.files[f] = "\n".join(ls).encode("latin-1", "replace")


@_op
def aicon_column(state: State, f: str, tok: int, value: str) -> None:
    """Set column ``tok`` of every line."""
    ls = _aicon_lines(state.files[f])
    for i, ln in enumerate(ls):
        toks = ln.split()
        if len(toks) > tok:
            toks[tok] = value
            ls[i] = " ".join(toks)
    state.files[f] = "\n".join(ls).encode("latin-1", "replace")


@_op
def aicon_drop_id(state: State, f: str, col: int, ident: str) -> None:
    """Delete every line whose column ``col`` is ``ident`` (an image's or a point's rows)."""
    ls = _aicon_lines(state.files[f])
    new = [ln for ln in ls if not (len(ln.split()) > col and ln.split()[col] == ident)]
    if len(new) == len(ls):
        raise Skip("no such id")
    state.files[f] = "\n".join(new).encode("latin-1", "replace")


@_op
def aicon_offset(state: State, f: str, delta: float) -> None:
    """Add ``delta`` to X, Y, Z of an .obc or X0, Y0, Z0 of an .eor."""
    cols = {".obc": (1, 2, 3), ".eor": (2, 3, 4)}.get(Path(f).suffix)
    if cols is None:
        raise Skip("not .obc/.eor")
    ls = _aicon_lines(state.files[f])
    for i, ln in enumerate(ls):
        toks = ln.split()
        if len(toks) > max(cols):
            for c in cols:
                try:
                    toks[c] = repr(float(toks[c]) + delta)
                except ValueError:
                    pass
            ls[i] = " ".join(toks)
    state.files[f] = "\n".join(ls).encode("latin-1", "replace")


@_op
def delete_file(state: State, f: str) -> None:
    del state.files[f]


def gen_aicon(ch: Chooser, state: State, f: str) -> Mutation:
    kind = ch.integer(0, 9)
    if kind <= 4:
        action = ch.choice(("replace", "replace", "delete", "append", "perturb"))
        value = ch.choice(("0.01", "-1", "100", "1e6", "3.14")) if action == "perturb" else ch.choice(AICON_TOKENS)
        return Mutation("aicon_token", f, (ch.integer(0, 300), ch.integer(0, 11), action, value))
    if kind == 5:
        return Mutation("aicon_column", f, (ch.integer(0, 10), ch.choice(("0", "1", "2", "3", "nan", "-1", "abc",
                                                                          "1e300"))))
    if kind == 6:
        col = 1 if f.endswith(".phc") and ch.boolean() else 0
        return Mutation("aicon_drop_id", f, (col, str(ch.integer(1, 12))))
    if kind == 7:
        return Mutation("aicon_offset", f if f[-4:] in (".obc", ".eor") else ch.choice(("block.obc", "block.eor")),
                        (ch.choice(OFFSETS),))
    if kind == 8:
        return Mutation("delete_file", f, ())
    return Mutation("aicon_column", "block.scale" if "block.scale" in state.files else f,
                    (ch.choice((2, 3, 4, 5)), ch.choice(("1", "2", "999", "0", "-5", "nan", "1e-300"))))


# -- whole-project offsets --------------------------------------------------------

@_op
def offset_project(state: State, f: None, delta: float, columns: tuple) -> None:
    """Add ``delta`` to the ``columns`` of every CSV table of the project
    (a translation of the whole ground frame) and to the Krumm coordinates
    and the AICON object space."""
    done = False
    for name in list(state.files):
        try:
            if name.endswith(".csv"):
                csv_offset(state, name, columns, delta)
                done = True
            elif name.endswith(".dat"):
                krumm_offset(state, name, delta)
                done = True
            elif name.endswith((".obc", ".eor")):
                aicon_offset(state, name, delta)
                done = True
        except Skip:
            pass
    if not done:
        raise Skip("nothing to offset")


def gen_offset(ch: Chooser, state: State, seed: Seed) -> Mutation:
    delta = ch.choice(OFFSETS)
    ground = ("X", "Y", "Z", "X_c", "Y_c", "Z_c")
    csvs = [f for f, k in seed.targets.items() if k == "csv" and f in state.files]
    if csvs and ch.boolean():
        f = ch.choice(csvs)
        cols = ch.choice((COORD_COLUMNS, ground, ("x", "y", "z"), ("x", "y")))
        return Mutation("csv_offset", f, (cols, delta))
    return Mutation("offset_project", None, (delta, ground))


# -- options ----------------------------------------------------------------------

def _option_span(argv: list[str], i: int) -> int:
    """Tokens taken by the option at ``i`` (itself included): up to the next ``--``-token."""
    j = i + 1
    while j < len(argv) and not argv[j].startswith("--"):
        j += 1
    return j - i


@_op
def option(state: State, f: None, name: str, values: tuple, repeat: bool) -> None:
    argv = state.argv
    if values == () and name in argv:     # a flag present: remove it
        i = argv.index(name)
        del argv[i:i + _option_span(argv, i)]
        return
    if not repeat:
        while name in argv:
            i = argv.index(name)
            del argv[i:i + _option_span(argv, i)]
    argv += [name, *values]


def _output_targets(seed: Seed) -> list[tuple[str, str]]:
    """(option, value) pairs that point ``--out``/``--json`` at odd places."""
    out: list[tuple[str, str]] = []
    inputs = [f for f in seed.targets] or list(seed.files)
    if seed.out is not None:
        out += [("--out", "{in}"), ("--out", "{outroot}/r.json"), ("--out", "{outroot}/a/b/c"), ("--out", "")]
        out += [("--out", "{in}/" + f) for f in inputs[:2]]
    if seed.json:
        out += [("--json", "{in}"), ("--json", "{outroot}"), ("--json", "{outroot}/new/dir/r.json"), ("--json", ""),
                ("--json", "{outroot}/o/report.txt")]
        out += [("--json", "{in}/" + f) for f in inputs[:3]]
    return out


@_op
def output_target(state: State, f: None, name: str, value: str) -> None:
    """Point ``--out`` or ``--json`` somewhere odd (an input file or directory,
    a path through a file, the other output)."""
    option(state, None, name, (value,), False)


def gen_output(ch: Chooser, state: State, seed: Seed) -> Mutation:
    return Mutation("output_target", None, ch.choice(_output_targets(seed)))


def gen_option(ch: Chooser, state: State, seed: Seed) -> Mutation:
    spec = ch.choice(seed.options)
    return Mutation("option", None, (spec.name, ch.choice(spec.values), spec.repeat))


# -- the case ---------------------------------------------------------------------

def _categories(seed: Seed, state: State) -> list[tuple[float, str]]:
    kinds = {k for f, k in seed.targets.items() if f in state.files}
    w = {"option": 1.5 if seed.options else 0, "byte": 1.0 if seed.targets else 0,
         "line": 1.0 if seed.targets else 0, "csv": 2.0 if "csv" in kinds else 0,
         "toml": 2.0 if "toml" in kinds else 0, "krumm": 3.0 if "krumm" in kinds else 0,
         "aicon": 3.0 if "aicon" in kinds else 0, "xml": 3.0 if "xml" in kinds else 0,
         "offset": 0.7 if kinds & {"csv", "krumm", "aicon"} else 0,
         "output": 0.3 if seed.out is not None or seed.json else 0}
    w.update(seed.weights)
    return [(v, k) for k, v in w.items() if v > 0]


def gen_mutation(ch: Chooser, state: State, seed: Seed) -> Mutation:
    cat = ch.weighted(_categories(seed, state))
    if cat == "option":
        return gen_option(ch, state, seed)
    if cat == "offset":
        return gen_offset(ch, state, seed)
    if cat == "output":
        return gen_output(ch, state, seed)
    present = [f for f in seed.targets if f in state.files]
    if cat in ("byte", "line"):
        f = ch.choice(present)
        return gen_byte(ch, state, f) if cat == "byte" else gen_line(ch, state, f)
    f = ch.choice([x for x in present if seed.targets[x] == cat])
    if cat == "csv":
        return gen_csv(ch, state, f)
    if cat == "toml":
        return gen_toml(ch, state, f, seed)
    if cat == "krumm":
        return gen_krumm(ch, state, f)
    if cat == "xml":
        return gen_xml(ch, state, f)
    return gen_aicon(ch, state, f)


@dataclass
class Case:
    seed: Seed
    state: State
    mutations: list[Mutation]

    def describe(self) -> str:
        return "; ".join(m.describe() for m in self.mutations) or "(no mutation)"


def make_case(seed: Seed, ch: Chooser, max_mutations: int = 3) -> Case:
    """The seed with 1..max_mutations mutations (mostly one)."""
    state = seed.state()
    n = ch.weighted([(6, 1), (3, 2), (1, 3)][:max_mutations])
    muts: list[Mutation] = []
    for _ in range(n * 3):               # a few tries for mutations that do not apply
        if len(muts) >= n:
            break
        try:
            m = gen_mutation(ch, state, seed)
            trial = state.copy()
            apply(m, trial)
        except Skip:
            continue
        except Exception as exc:  # noqa: BLE001 - a bug of the harness must not end a long run
            HARNESS_ERRORS[f"{type(exc).__name__}: {exc}"[:120]] += 1
            continue
        state = trial
        muts.append(m)
    return Case(seed, state, muts)


HARNESS_ERRORS: "collections.Counter[str]" = collections.Counter()


def replay(seed: Seed, mutations: Sequence[Mutation]) -> Case:
    state = seed.state()
    done = []
    for m in mutations:
        trial = state.copy()
        try:
            apply(m, trial)
        except Exception:  # noqa: BLE001 - Skip, or a mutation that no longer fits
            continue
        state = trial
        done.append(m)
    return Case(seed, state, done)


# ---------------------------------------------------------------------------
# running


class CaseTimeout(BaseException):
    """Raised by SIGALRM in the case (not an Exception: nothing in sapgo catches it)."""


@dataclass
class Result:
    seed: str
    outcome: str
    problems: list[str]
    rc: int | None
    stdout: str
    stderr: str
    argv: list[str]
    seconds: float
    signature: str
    exc_type: str | None = None
    exc_where: str | None = None
    exc_message: str | None = None
    traceback: str | None = None
    mutations: str = ""

    @property
    def failed(self) -> bool:
        return self.outcome in FAILURES

    def as_json(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["stdout"] = d["stdout"][-4000:]
        return d


def _hash_tree(d: Path) -> dict[str, str]:
    out = {}
    for p in sorted(d.rglob("*")):
        if p.is_file() or p.is_symlink():
            try:
                out[p.relative_to(d).as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
            except OSError:
                out[p.relative_to(d).as_posix()] = "unreadable"
    return out


def _sapgo_frame(tb) -> str | None:
    """file:line in function of the innermost frame inside the sapgo package."""
    frames = traceback.extract_tb(tb)
    for fr in reversed(frames):
        fn = fr.filename.replace("\\", "/")
        if "/sapgo/" in fn and "/tests/" not in fn:
            rel = fn[fn.rindex("/sapgo/") + 1:]
            return f"{rel}:{fr.lineno} in {fr.name}"
    return None


def _norm(text: str, in_dir: str) -> str:
    text = text.replace(in_dir, "<in>")
    text = re.sub(r"/tmp/[^\s:,'\"]+", "<tmp>", text)
    text = re.sub(r"'[^']{0,200}'", "'…'", text)
    text = re.sub(r"\"[^\"]{0,200}\"", "\"…\"", text)
    text = re.sub(r"[-+]?\d+(\.\d+)?([eE][-+]?\d+)?", "#", text)
    return text[:160]


_NONFINITE_TOKEN = re.compile(r"(?<![\w.])(nan|inf|-inf|infinity)(?![\w.])", re.IGNORECASE)


def _json_nonfinite(text: str) -> tuple[list[str], list[str]]:
    """(paths of non-finite numbers, verdict levels) of a JSON text."""
    bad: list[str] = []
    levels: list[str] = []

    def const(name: str) -> float:
        bad.append(name)
        return float(name.replace("Infinity", "inf"))

    obj = json.loads(text, parse_constant=const)
    paths: list[str] = []

    def walk(o: Any, path: str) -> None:
        if isinstance(o, float) and not math.isfinite(o):
            paths.append(path or "/")
        elif isinstance(o, dict):
            v = o.get("verdict")
            if isinstance(v, dict) and isinstance(v.get("level"), str):
                levels.append(v["level"])
            for k, x in o.items():
                walk(x, f"{path}/{k}")
        elif isinstance(o, list):
            for i, x in enumerate(o):
                walk(x, f"{path}/{i}" if len(o) < 50 else f"{path}/[]")

    walk(obj, "")
    return paths, levels


def _required_out(seed: Seed, argv: list[str]) -> tuple[str, ...] | None:
    if seed.out is None:
        return None
    if seed.command == "simulate" and len(argv) > 1 and argv[1] == "controls":
        return OUT_CONTROLS
    if seed.command == "calibrate" and "--simulate" in argv:
        return OUT_SIM
    if seed.command == "calibrate":
        return OUT_CALIBRATE
    return seed.out


_DEFAULT_SHOWN = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def run_case(case: Case, *, timeout: float = 20.0, memory_limit: int | None = None,
             keep_dir: Path | None = None, watchdog: tuple[float, Any, bool] | None = None) -> Result:
    """Run one case in this process and judge it.

    ``timeout``: the SIGALRM bound (a HANG beyond). ``memory_limit``: an
    address-space limit [bytes] for the case. ``watchdog``: ``(seconds,
    file, exit)`` for :func:`faulthandler.dump_traceback_later`, the last
    resort against a loop inside C code that SIGALRM cannot interrupt (the
    Python stack is written to ``file``; ``exit``: end the process).
    """
    import faulthandler
    from sapgo.cli import main

    seed, state = case.seed, case.state
    root = Path(tempfile.mkdtemp(prefix="sapgo-fuzz-")) if keep_dir is None else keep_dir
    in_dir, out_root = root / "in", root / "out"
    in_dir.mkdir(parents=True, exist_ok=True)
    out_root.mkdir(parents=True, exist_ok=True)
    for rel, data in state.files.items():
        p = in_dir / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    argv = [a.replace("{in}", str(in_dir)).replace("{outroot}", str(out_root)) for a in state.argv]
    out_dir, json_path = out_root / "o", out_root / "r.json"
    if seed.out is not None:
        if "--out" in argv:
            v = argv[argv.index("--out") + 1]
            out_dir = Path(v) if v else None          # --out "": nothing to check
        else:
            argv += ["--out", str(out_dir)]
    if seed.json:
        if "--json" in argv:
            v = argv[argv.index("--json") + 1]
            json_path = Path(v) if v else None
        else:
            argv += ["--json", str(json_path)]
    before = _hash_tree(in_dir)

    out, err = io.StringIO(), io.StringIO()
    rc: int | None = None
    exc: BaseException | None = None
    tb_text = None
    where = None
    caught: list[warnings.WarningMessage] = []

    def on_alarm(signum, frame):
        raise CaseTimeout()

    old_handler = signal.signal(signal.SIGALRM, on_alarm)
    old_limit = None
    if memory_limit:
        old_limit = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS, (memory_limit, old_limit[1]))
    if watchdog is not None:
        faulthandler.dump_traceback_later(watchdog[0], repeat=False, file=watchdog[1], exit=watchdog[2])
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("default")
            signal.setitimer(signal.ITIMER_REAL, timeout)
            try:
                rc = main(list(argv))
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
    except BaseException as e:  # noqa: BLE001 - everything escaping main is the finding
        exc = e
        tb_text = "".join(traceback.format_exception(type(e), e, e.__traceback__))
        where = _sapgo_frame(e.__traceback__)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler)
        if watchdog is not None:
            faulthandler.cancel_dump_traceback_later()
        if old_limit is not None:
            resource.setrlimit(resource.RLIMIT_AS, old_limit)
    seconds = time.perf_counter() - t0
    after = _hash_tree(in_dir)
    shown = [w for w in caught if not issubclass(w.category, _DEFAULT_SHOWN)]

    res = classify(case, argv, rc, exc, where, tb_text, out.getvalue(), err.getvalue(), before, after,
                   out_dir, json_path, shown, str(in_dir), seconds)
    if keep_dir is None:
        shutil.rmtree(root, ignore_errors=True)
    return res


def _mutated_files(case: Case) -> bool:
    return any(m.op not in ("option", "output_target") for m in case.mutations)


def _leftovers(d: Path) -> list[str]:
    if not d.exists():
        return []
    return [p.name for p in d.rglob("*") if p.name.startswith((".sapgo-", ".")) and (
        p.name.endswith(".tmp") or p.name.startswith(".sapgo-"))]


def classify(case: Case, argv: list[str], rc: int | None, exc: BaseException | None, where: str | None,
             tb_text: str | None, stdout: str, stderr: str, before: dict[str, str], after: dict[str, str],
             out_dir: Path | None, json_path: Path | None, shown: list, in_dir: str, seconds: float) -> Result:
    seed = case.seed
    no_out = out_dir is None
    no_json = json_path is None
    out_dir = Path(in_dir) / ".none-out" if out_dir is None else out_dir
    json_path = Path(in_dir) / ".none-json" / "r.json" if json_path is None else json_path
    problems: list[tuple[str, str]] = []      # (outcome, signature part)
    exc_type = exc_msg = None

    # inputs
    changed = sorted(k for k in before if before[k] != after.get(k))
    writes_into_inputs = any(str(p).startswith(in_dir) for p in (out_dir, json_path))
    new = sorted(k for k in after if k not in before) if not writes_into_inputs else []
    if changed or new:
        problems.append((INPUT_CHANGED, ("changed or removed " + ", ".join(changed[:5]) if changed else "")
                         + ("new " + ", ".join(new[:5]) if new else "")))

    # exceptions and exit status
    if exc is not None:
        exc_type = type(exc).__name__
        exc_msg = str(exc)[:500]
        if isinstance(exc, CaseTimeout):
            fn = (where or "?").split(":")[0] + " in " + (where or "? in ?").split(" in ")[-1]
            problems.append((HANG, f"over the time bound, interrupted in {fn}"))
        else:
            problems.append((TRACEBACK, f"{exc_type} @ {where or 'outside sapgo'}"))
    elif rc not in (0, 2):
        problems.append((TRACEBACK, f"exit status {rc!r}: {_norm(stderr.strip(), in_dir)[:80]}"))

    lines = stderr.splitlines()
    lines = [ln for ln in lines if ln.strip()]
    req = _required_out(seed, case.state.argv)
    # A simulation impossible as configured (every case failed / none converged): exit 2, its
    # complete report and JSON written, and one line "sapgo: error: ...: impossible as configured".
    simulation = seed.command in ("simulate", "threed-simulate") or (
        seed.command == "calibrate" and "--simulate" in case.state.argv)
    impossible = False
    if exc is None and rc == 2 and simulation:
        if not any(ln.startswith("sapgo: error:") for ln in lines) and seed.command == "simulate":
            impossible = True                 # the older form: the report, no error line
        elif lines and "impossible as configured" in lines[-1]:
            impossible = True
            if len(lines) != 1 or not lines[0].startswith("sapgo: error:"):
                problems.append((BAD_MESSAGE, f"{len(lines)} lines: {_norm(' | '.join(lines), in_dir)[:120]}"))

    if exc is None and (rc == 0 or impossible):
        # outputs complete, JSON finite or "not reliable"
        if req is not None and not no_out:
            missing = [f for f in req if not (out_dir / f).is_file()]
            if missing:
                problems.append((PARTIAL_OUTPUT, f"--out lacks {', '.join(missing)}"))
        left = _leftovers(out_dir) + _leftovers(json_path.parent)
        if left:
            problems.append((PARTIAL_OUTPUT, "temporary files left: " + ", ".join(sorted(left)[:3])))
        if seed.json and not no_json:
            if not json_path.is_file():
                problems.append((PARTIAL_OUTPUT, "--json not written"))
            else:
                text = json_path.read_text(encoding="utf-8", errors="replace")
                try:
                    bad, levels = _json_nonfinite(text)
                except ValueError as e:
                    problems.append((PARTIAL_OUTPUT, f"--json is not JSON ({type(e).__name__})"))
                else:
                    if bad and (not levels or any(lv != "not reliable" for lv in levels)):
                        lv = ",".join(sorted(set(levels))) or "no verdict"
                        key = re.sub(r"/\d+", "/#", bad[0]) if isinstance(bad[0], str) else "?"
                        problems.append((NONFINITE, f"{len(bad)} non-finite in JSON (first {key}) "
                                                    f"with verdict {lv}"))
        # The printed report, where no input holds "nan"/"inf" (as an id or a title they are echoed).
        echoed = any(_NONFINITE_TOKEN.search(b.decode("latin-1")) for b in case.state.files.values()) or any(
            _NONFINITE_TOKEN.search(a) for a in case.state.argv)
        if not echoed and "VERDICT: σ reliable" in stdout and _NONFINITE_TOKEN.search(stdout):
            problems.append((NONFINITE, "report prints nan/inf under 'VERDICT: σ reliable'"))
        if shown:
            w = shown[0]
            problems.append((OK_WARNING, f"{w.category.__name__} at {Path(w.filename).name}:{w.lineno}"))
        if not problems:
            problems.append((IMPOSSIBLE if impossible else OK, ""))
    elif exc is None and rc == 2:
        # one line, "sapgo: error:", naming a file; no outputs
        if shown:
            w = shown[0]
            problems.append((BAD_MESSAGE, f"a warning too: {w.category.__name__} at "
                                          f"{Path(w.filename).name}:{w.lineno}"))
        if len(lines) != 1:
            kind = "usage + error (argparse)" if lines and lines[0].startswith("usage:") else f"{len(lines)} lines"
            problems.append((BAD_MESSAGE, f"{kind}: {_norm(' | '.join(lines), in_dir)[:120]}"))
        elif not lines[0].startswith("sapgo: error:"):
            problems.append((BAD_MESSAGE, f"not 'sapgo: error:': {_norm(lines[0], in_dir)[:100]}"))
        elif "Traceback" in stderr or re.search(r"\b(Error|Exception)\(", lines[0]):
            problems.append((BAD_MESSAGE, f"exception text in message: {_norm(lines[0], in_dir)}"))
        if not str(out_dir).startswith(in_dir) and out_dir.is_dir() and any(out_dir.iterdir()):
            problems.append((PARTIAL_OUTPUT, "--out written despite the error"))
        if not str(json_path).startswith(in_dir) and json_path.is_file():
            problems.append((PARTIAL_OUTPUT, "--json written despite the error"))
        if _leftovers(out_dir) + _leftovers(json_path.parent):
            problems.append((PARTIAL_OUTPUT, "temporary files left after the error"))
        if not problems:
            msg = lines[0]
            names = [in_dir] + [Path(f).name for f in case.state.files]
            names_option = re.search(r"(argument |field ')--[a-z]", msg) is not None
            names_path = re.match(r"sapgo: error: [^\s,:]*[/.][^\s,:]*(:\d+)?[:,]", msg) is not None
            if _mutated_files(case) and not names_option and not names_path and not any(
                    n and n in msg for n in names):
                problems.append((MSG_NO_FILE, _norm(msg, in_dir)))
            else:
                problems.append((INPUT_ERROR, _norm(msg, in_dir)))

    outcome = min(problems, key=lambda p: _PRIORITY.index(p[0]))[0]
    sig_parts = [p[1] for p in problems if p[0] == outcome]
    sig_seed = seed.command if outcome in (BAD_MESSAGE, MSG_NO_FILE) else seed.name
    if outcome == TRACEBACK and exc is not None:
        signature = f"{outcome} | {sig_parts[0]}"          # the same raise from every command is one cause
    elif sig_parts and sig_parts[0]:
        signature = f"{outcome} | {sig_seed} | {sig_parts[0]}"
    else:
        signature = f"{outcome} | {seed.name}"
    return Result(seed.name, outcome, [f"{o}: {s}" for o, s in problems], rc, stdout, stderr, argv, seconds,
                  signature, exc_type, where, exc_msg, tb_text, case.describe())


# ---------------------------------------------------------------------------
# minimizing and saving


def minimize(case: Case, result: Result, run: Callable[[Case], Result], budget: int = 12) -> tuple[Case, Result]:
    """Drop mutations (one at a time, greedily) while the signature stays."""
    best, best_res = case, result
    tries = 0
    changed = True
    while changed and len(best.mutations) > 1 and tries < budget:
        changed = False
        for k in range(len(best.mutations)):
            sub = best.mutations[:k] + best.mutations[k + 1:]
            cand = replay(case.seed, sub)
            tries += 1
            r = run(cand)
            if r.signature == result.signature:
                best, best_res, changed = cand, r, True
                break
            if tries >= budget:
                break
    return best, best_res


def save_case(case: Case, result: Result, where: Path) -> Path:
    """Write the input files, argv, stdout/stderr, traceback and a repro script."""
    where.mkdir(parents=True, exist_ok=True)
    ind = where / "in"
    for rel, data in case.state.files.items():
        p = ind / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    argv = [a.replace("{in}", "in").replace("{outroot}", "out") for a in case.state.argv]
    if case.seed.out is not None and "--out" not in argv:
        argv += ["--out", "out/o"]
    if case.seed.json and "--json" not in argv:
        argv += ["--json", "out/r.json"]
    (where / "argv.json").write_text(json.dumps(argv) + "\n")
    (where / "repro.sh").write_text("#!/bin/sh\n# run from this directory\ncd \"$(dirname \"$0\")\" && rm -rf out && "
                                    "mkdir -p out && sapgo " + " ".join(shlex.quote(a) for a in argv) + "\n")
    (where / "stderr.txt").write_text(result.stderr)
    (where / "stdout.txt").write_text(result.stdout[-20000:])
    (where / "result.json").write_text(json.dumps({**result.as_json(), "seed": case.seed.name,
                                                   "mutation_list": [m.as_json() for m in case.mutations]},
                                                  indent=1, default=str) + "\n")
    if result.traceback:
        (where / "traceback.txt").write_text(result.traceback)
    return where


def short_report(results: Sequence[Result]) -> str:
    """One line per failing signature, with a reproducer."""
    seen: dict[str, Result] = {}
    for r in results:
        if r.failed and r.signature not in seen:
            seen[r.signature] = r
    out = []
    for sig, r in seen.items():
        out.append(f"{sig}\n    seed {r.seed}: {r.mutations}\n    argv: {' '.join(r.argv[:12])}"
                   f"\n    stderr: {r.stderr.strip()[:300]!r}")
    return "\n".join(out)


# ---------------------------------------------------------------------------
# systematic single mutations


SWEEP_TOML = ("nan", "inf", "-inf", "-1", "0", "1e308", "1e-308", "digits5000", "str", "empty-str", "true", "[]", "{}",
              "[nan]*3", "[1,2,3,4]", "date", "2**63")
SWEEP_CELLS = ("nan", "inf", "-1", "0", "", "abc", "1e308", "1e-308", "9" * 5000, "\uff11\uff12", "line\nbreak",
               "1e-400", "999")


def sweep_cases(seed: Seed) -> Iterable[Case]:
    """Every TOML leaf × :data:`SWEEP_TOML` (and deleted), every CSV column ×
    :data:`SWEEP_CELLS` in the first data row (and the column dropped), every
    option value: one mutation each."""
    muts: list[Mutation] = []
    for f, kind in seed.targets.items():
        if f not in seed.files:
            continue
        if kind == "toml":
            d = _toml_load(seed.files[f])
            for path in _toml_paths(d):
                muts.append(Mutation("toml_delete", f, (path,)))
                muts += [Mutation("toml_set", f, (path, tag)) for tag in SWEEP_TOML]
        elif kind == "csv":
            rows, h = _csv_load(seed.files[f])
            for name in [c.strip() for c in rows[h]]:
                muts.append(Mutation("csv_drop_column", f, (name,)))
                muts += [Mutation("csv_set_cell", f, (0, name, v)) for v in SWEEP_CELLS]
        muts.append(Mutation("delete_file", f, ()))
    for spec in seed.options:
        muts += [Mutation("option", None, (spec.name, v, spec.repeat)) for v in spec.values]
    for m in muts:
        case = replay(seed, [m])
        if case.mutations:
            yield case
