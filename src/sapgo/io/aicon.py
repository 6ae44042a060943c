"""AICON 3D Studio exports: readers, the bundle problem and the reference report.

An AICON block is a set of flat files sharing one prefix (``example.ior``,
``.eor``, ``.obc``, ``.phc``, ``.scale``); the column meanings are those of
AICON's export, as documented by the JAICOV readers of
applied-geodesy/bundle-adjustment:

``.ior`` (5 lines per camera)
    1. camera id, internal flag, ck (negative principal distance), xh, yh, A1, A2, R0
    2. A3
    3. B1, B2
    4. C1, C2
    5. sensor width, height [mm], pixels in x, y
``.eor``
    image id, camera id, X0, Y0, Z0, ω, φ, κ [rad], rotation order (0 = the
    ω-φ-κ "CAP" rotation, the only one supported), active (0 = no), orientation
    status (1 = not oriented, 2 = pre-oriented, 3 = from a bundle adjustment)
``.obc``
    point id, X, Y, Z, σX, σY, σZ, number of rays, active (0 = no),
    new-point flag, datum flag
``.phc``
    image id, point id, x, y [mm], four further numbers (in this export: two
    numbers not used here, then the residuals vx, vy of AICON's adjustment),
    measurement method, active (0 = no), internal flag
``.scale``
    id, "name", point A, point B, length, σ, active

Malformed lines raise :class:`sapgo.errors.InputError` naming the file, line
and field. Everything is in millimetres as written. The files are read as
Latin-1 (:func:`sapgo.io.files.read_text_input`: regular files of bounded size)
and split into lines at LF, CR LF and CR only (:func:`sapgo.io.files.split_lines`),
so a byte such as 0x85 is text and line numbers are an editor's.

Observations that cannot enter the adjustment (an image coordinate of an
image, point or camera that is missing, inactive or not oriented; a point seen
on fewer than two images; an image with fewer than three usable points; a
scale bar whose end point is not adjusted) are dropped, and every one is named
with its reason in :attr:`AiconProblem.dropped`, the text report and the JSON.
"""

from __future__ import annotations

import argparse
import html
import math
import re
import time
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .files import read_input, read_text_input, split_lines
from .options import float_range, positive_float
from .report import verdict_lines
from .stopping import add_stopping_arguments, stopping_overrides
from ..bundle import weak_geometry
from ..errors import InputError, SapgoError
from ..lsq import LeastSquaresResult, Problem, solve
from ..observations.aicon_camera import CAMERA_COMPONENTS, STATION_COMPONENTS, aicon_image_group
from ..observations.brown_camera import BROWN_COMPONENTS, brown_from_aicon, brown_image_group
from ..observations.slope_distance import slope_distance_group

#: The camera parameters AICON adjusted in the JAICOV example (A3, C1, C2 fixed).
DEFAULT_FREE = ("ck", "xh", "yh", "A1", "A2", "B1", "B2")
#: Camera models of the adjustment: components, those adjusted by default,
#: those never adjusted, and the image-coordinate group.
CAMERA_MODELS = {
    "aicon": (CAMERA_COMPONENTS, DEFAULT_FREE, ("R0",), aicon_image_group),
    "brown": (BROWN_COMPONENTS, ("c", "x_p", "y_p", "k1", "k2", "p1", "p2"), (), brown_image_group),
}


# -- records -------------------------------------------------------------------------------

@dataclass
class AiconCamera:
    id: str
    values: dict[str, float]            # CAMERA_COMPONENTS → value (R0 included)
    sensor: tuple[float, float, int, int] | None = None

    def vector(self) -> np.ndarray:
        return np.array([self.values[c] for c in CAMERA_COMPONENTS])


@dataclass
class AiconImage:
    id: str
    camera: str
    eo: np.ndarray                      # X0, Y0, Z0, ω, φ, κ
    rotation_order: int
    active: bool
    status: int


@dataclass
class AiconPoint:
    id: str
    xyz: np.ndarray
    sigma: np.ndarray
    rays: int
    active: bool
    new: int
    datum: int


@dataclass
class AiconImageCoordinates:
    image: list[str]
    point: list[str]
    xy: np.ndarray                      # (n, 2)
    extra: np.ndarray                   # (n, 4)
    active: np.ndarray                  # (n,) bool
    lines: np.ndarray                   # (n,) line numbers
    path: Path | None = None            # the .phc file read


@dataclass
class AiconScaleBar:
    id: str
    name: str
    a: str
    b: str
    length: float
    sigma: float
    active: bool
    line: int | None = None             # line in the .scale file


@dataclass
class AiconBlock:
    cameras: dict[str, AiconCamera]
    images: dict[str, AiconImage]
    points: dict[str, AiconPoint]
    coordinates: AiconImageCoordinates
    scale_bars: list[AiconScaleBar]
    prefix: Path


# -- low-level parsing ----------------------------------------------------------------------

#: Field separators of the AICON files: ASCII blanks only. (Python's own
#: whitespace includes 0x85 and 0xa0, which in a Latin-1 file are text.)
_BLANKS = " \t\x0b\x0c"
_FIELDS = re.compile(f"[{_BLANKS}]+")


def _text_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, line without surrounding blanks) of every line of an
    AICON file that is not blank or a ``#`` comment. Read once, as Latin-1
    (every byte is a character), and split at LF, CR LF and CR only: 0x85 or
    0x0c inside a line do not end it, so the line numbers are an editor's."""
    suffix = Path(path).suffix
    text = read_text_input(path, f"AICON {suffix} file" if suffix else "AICON file", encoding="latin-1")
    out = []
    for no, line in enumerate(split_lines(text), start=1):
        s = line.strip(_BLANKS)
        if not s or s.startswith("#"):
            continue
        out.append((no, s))
    return out


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, blank-separated fields) of :func:`_text_lines`."""
    return [(no, _FIELDS.split(s)) for no, s in _text_lines(path)]


#: A number as AICON writes it. Python's float() and int() take more: blanks
#: around it (0x85 and 0xa0 among them), "1_000", "infinity".
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_INTEGER = re.compile(r"[+-]?\d+", re.ASCII)


def _num(tok: list[str], i: int, name: str, path: Path, line: int, kind=float):
    if i >= len(tok):
        raise InputError(f"missing value (line has {len(tok)} fields, expected at least {i + 1})",
                         file=str(path), line=line, field=name)
    text = tok[i]
    if not (_NUMBER if kind is float else _INTEGER).fullmatch(text):
        if kind is float and text.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise InputError(f"value is not finite: {text!r}", file=str(path), line=line, field=name)
        raise InputError(f"expected {'a number' if kind is float else 'an integer'}, got {text!r}",
                         file=str(path), line=line, field=name)
    try:
        v = float(text) if kind is float else int(text)
    except ValueError:                  # an integer of more than 4300 digits
        raise InputError(f"expected {'a number' if kind is float else 'an integer'} of sensible size, got "
                         f"{text[:20]!r}... ({len(text)} characters)", file=str(path), line=line,
                         field=name) from None
    if kind is float and not math.isfinite(v):
        raise InputError(f"value is not finite: {text!r}", file=str(path), line=line, field=name)
    return v


def read_ior(path: str | Path) -> dict[str, AiconCamera]:
    """Cameras of an ``.ior`` file (five lines per camera)."""
    path = Path(path)
    lines = _lines(path)
    if not lines or len(lines) % 5:
        raise InputError(f"expected 5 lines per camera, found {len(lines)} lines", file=str(path),
                         line=lines[-1][0] if lines else None)
    cams: dict[str, AiconCamera] = {}
    for k in range(0, len(lines), 5):
        (l1, t1), (l2, t2), (l3, t3), (l4, t4), (l5, t5) = lines[k:k + 5]
        cid = t1[0]
        v = {"ck": _num(t1, 2, "ck", path, l1), "xh": _num(t1, 3, "xh", path, l1),
             "yh": _num(t1, 4, "yh", path, l1), "A1": _num(t1, 5, "A1", path, l1),
             "A2": _num(t1, 6, "A2", path, l1), "R0": _num(t1, 7, "R0", path, l1),
             "A3": _num(t2, 0, "A3", path, l2),
             "B1": _num(t3, 0, "B1", path, l3), "B2": _num(t3, 1, "B2", path, l3),
             "C1": _num(t4, 0, "C1", path, l4), "C2": _num(t4, 1, "C2", path, l4)}
        if v["ck"] == 0:
            raise InputError("principal distance ck must not be zero", file=str(path), line=l1, field="ck")
        sensor = (_num(t5, 0, "sensor width", path, l5), _num(t5, 1, "sensor height", path, l5),
                  _num(t5, 2, "pixels x", path, l5, int), _num(t5, 3, "pixels y", path, l5, int))
        if cid in cams:
            raise InputError(f"camera {cid} defined twice", file=str(path), line=l1, field="camera id")
        cams[cid] = AiconCamera(cid, v, sensor)
    return cams


def read_eor(path: str | Path) -> dict[str, AiconImage]:
    """Exterior orientations of an ``.eor`` file."""
    path = Path(path)
    out: dict[str, AiconImage] = {}
    names = ("X0", "Y0", "Z0", "omega", "phi", "kappa")
    for no, t in _lines(path):
        eo = np.array([_num(t, 2 + j, names[j], path, no) for j in range(6)])
        order = _num(t, 8, "rotation order", path, no, int)
        active = _num(t, 9, "active", path, no, int) != 0
        status = _num(t, 10, "status", path, no, int)
        if order != 0 and active:
            raise InputError(f"rotation order {order} is not supported (only 0, the ω-φ-κ rotation)",
                             file=str(path), line=no, field="rotation order")
        if t[0] in out:
            raise InputError(f"image {t[0]} defined twice", file=str(path), line=no, field="image id")
        out[t[0]] = AiconImage(t[0], t[1], eo, order, active, status)
    return out


def read_obc(path: str | Path) -> dict[str, AiconPoint]:
    """Object points of an ``.obc`` file."""
    path = Path(path)
    out: dict[str, AiconPoint] = {}
    for no, t in _lines(path):
        xyz = np.array([_num(t, 1 + j, "XYZ"[j], path, no) for j in range(3)])
        sig = np.array([_num(t, 4 + j, "s" + "XYZ"[j], path, no) for j in range(3)])
        rays = _num(t, 7, "rays", path, no, int)
        active = _num(t, 8, "active", path, no, int) != 0
        new = _num(t, 9, "new point", path, no, int)
        datum = _num(t, 10, "datum", path, no, int)
        if t[0] in out:
            raise InputError(f"point {t[0]} defined twice", file=str(path), line=no, field="point id")
        out[t[0]] = AiconPoint(t[0], xyz, sig, rays, active, new, datum)
    return out


def read_phc(path: str | Path) -> AiconImageCoordinates:
    """Image coordinates of a ``.phc`` file."""
    path = Path(path)
    img, pt, xy, extra, act, lines = [], [], [], [], [], []
    for no, t in _lines(path):
        xy.append((_num(t, 2, "x", path, no), _num(t, 3, "y", path, no)))
        extra.append([_num(t, 4 + j, f"column {5 + j}", path, no) for j in range(4)])
        act.append(_num(t, 9, "active", path, no, int) != 0)
        img.append(t[0])
        pt.append(t[1])
        lines.append(no)
    return AiconImageCoordinates(img, pt, np.array(xy, float).reshape(-1, 2),
                                 np.array(extra, float).reshape(-1, 4), np.array(act, bool),
                                 np.array(lines, int), path)


#: Bounds of a scale bar's σ [mm]: a nanometre to a kilometre. Its square
#: enters the weights, which must be finite and non-zero beside those of the
#: image coordinates.
SCALE_SIGMA_RANGE = (1e-6, 1e6)


def read_scale(path: str | Path) -> list[AiconScaleBar]:
    """Scale bars of a ``.scale`` file (the name is double-quoted).

    The file is read once (linear time in its lines). The length must be
    > 0, σ within :data:`SCALE_SIGMA_RANGE` mm, and the two end points
    distinct."""
    path = Path(path)
    out = []
    for no, raw in _text_lines(path):
        m = re.match(f'([^{_BLANKS}]+)[{_BLANKS}]+"([^"]*)"[{_BLANKS}]+(.*)$', raw)
        if not m:
            raise InputError('expected: id "name" pointA pointB length sigma active', file=str(path),
                             line=no, field="name")
        rest = _FIELDS.split(m.group(3).strip(_BLANKS))
        if len(rest) < 2:
            raise InputError("missing point ids", file=str(path), line=no, field="point A")
        length = _num(rest, 2, "length", path, no)
        sigma = _num(rest, 3, "sigma", path, no)
        active = _num(rest, 4, "active", path, no, int) != 0 if len(rest) > 4 else True
        if not sigma > 0:
            raise InputError(f"sigma must be positive, got {sigma}", file=str(path), line=no, field="sigma")
        lo, hi = SCALE_SIGMA_RANGE
        if not lo <= sigma <= hi:
            raise InputError(f"sigma {sigma:g} mm is outside [{lo:g}, {hi:g}] mm", file=str(path), line=no,
                             field="sigma")
        if not length > 0:
            raise InputError(f"length must be positive, got {length:g}", file=str(path), line=no, field="length")
        if rest[0] == rest[1]:
            raise InputError(f"both ends are point {rest[0]}", file=str(path), line=no, field="point B")
        out.append(AiconScaleBar(m.group(1), m.group(2), rest[0], rest[1], length, sigma, active, no))
    return out


def resolve_prefix(prefix_or_dir: str | Path) -> Path:
    """``dir`` (holding exactly one ``*.ior``) or ``dir/name`` → the prefix ``dir/name``."""
    p = Path(prefix_or_dir)
    if p.is_dir():
        iors = sorted(p.glob("*.ior"))
        if len(iors) != 1:
            raise InputError(f"expected exactly one .ior file in the directory, found {len(iors)}", file=str(p))
        return iors[0].with_suffix("")
    if p.suffix in (".ior", ".eor", ".obc", ".phc", ".scale", ".htm"):
        p = p.with_suffix("")
    return p


def read_block(prefix_or_dir: str | Path) -> AiconBlock:
    """All files of an AICON block (``.scale`` optional)."""
    pre = resolve_prefix(prefix_or_dir)
    ext = lambda e: pre.with_name(pre.name + e)  # noqa: E731
    scale = read_scale(ext(".scale")) if ext(".scale").exists() else []
    return AiconBlock(read_ior(ext(".ior")), read_eor(ext(".eor")), read_obc(ext(".obc")),
                      read_phc(ext(".phc")), scale, pre)


# -- the problem ------------------------------------------------------------------------------

@dataclass
class Dropped:
    """Something of the files that the adjustment does not use although it is
    active there, and why.

    ``kind`` is ``"image coordinate"`` (``id`` ``"image/point"``),
    ``"point"``, ``"image"`` or ``"scale bar"`` (``id`` ``"A-B"``); ``file``
    and ``line`` locate it where it has a line of its own.
    """

    kind: str
    id: str
    reason: str
    file: str | None = None
    line: int | None = None
    image: str | None = None            # of an image coordinate
    point: str | None = None            # of an image coordinate

    def describe(self) -> str:
        """``point 17 on image 5 (line 12: no such point in the .obc)``."""
        name = (f"point {self.point} on image {self.image}" if self.kind == "image coordinate"
                else f"{self.kind} {self.id}")
        return f"{name} ({'' if self.line is None else f'line {self.line}: '}{self.reason})"

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "id": self.id, "reason": self.reason, "file": self.file, "line": self.line,
                "image": self.image, "point": self.point}


@dataclass
class AiconProblem:
    problem: Problem
    camera_ids: list[str]
    image_ids: list[str]
    point_ids: list[str]
    free_camera: tuple[str, ...]
    n_image_points: int
    scale_bars: list[AiconScaleBar]
    skipped: dict[str, int] = field(default_factory=dict)
    model: str = "aicon"
    components: tuple[str, ...] = CAMERA_COMPONENTS
    priors: dict[str, float] = field(default_factory=dict)
    #: Everything active in the files but not adjusted, with the reason.
    dropped: list[Dropped] = field(default_factory=list)
    #: Counts of what the files mark inactive (active = 0): not used, by choice.
    inactive: dict[str, int] = field(default_factory=dict)


#: Bounds of the image coordinates' σ [mm] (``--sigma-image``): a picometre
#: to a metre on the sensor. Far outside any measurement, and their squares
#: keep the weights of image coordinates and scale bars finite and non-zero.
SIGMA_IMAGE_RANGE = (1e-9, 1e3)
#: Bounds of a camera parameter's prior σ (``--prior``, the parameter's own
#: units: A1 is of order 1e-4 mm⁻², A3 1e-10 mm⁻⁶): σ² and 1/σ² finite.
PRIOR_SIGMA_RANGE = (1e-100, 1e100)


def _usable_coordinates(block: AiconBlock, phc: str) -> tuple[np.ndarray, list[Dropped], int]:
    """The image coordinates that can enter the adjustment (a mask), the
    dropped ones in file order, and how many of those were dropped for a
    missing or inactive image, camera or point (the rest: undetermined).

    An active image coordinate is dropped if its image is missing from the
    ``.eor``, inactive or not oriented, its camera missing from the ``.ior``,
    or its point missing from the ``.obc`` or inactive; then, repeatedly, if
    its point is on fewer than two of the remaining images (its position is
    undetermined) or its image has fewer than three of the remaining points
    (its orientation is). The repetition is a peeling with a work queue:
    every coordinate is removed at most once, so the cost is linear.
    """
    c = block.coordinates
    keep = c.active.copy()
    dropped: list[Dropped] = []

    def why(i: str, p: str) -> str | None:
        im = block.images.get(i)
        if im is None:
            return "no such image in the .eor"
        if not im.active:
            return "image inactive in the .eor"
        if im.status == 1:
            return "image not oriented (status 1 in the .eor)"
        if im.camera not in block.cameras:
            return f"its camera {im.camera} is not in the .ior"
        pt = block.points.get(p)
        if pt is None:
            return "no such point in the .obc"
        if not pt.active:
            return "point inactive in the .obc"
        return None

    reason: dict[int, str] = {}
    for j in np.flatnonzero(keep):
        r = why(c.image[j], c.point[j])
        if r is not None:
            keep[j] = False
            reason[int(j)] = r
    n_missing = len(reason)

    # Distinct images per point and points per image, with multiplicities
    # (a point measured twice on one image is still one ray).
    on_point: dict[str, list[int]] = defaultdict(list)
    on_image: dict[str, list[int]] = defaultdict(list)
    images_of: dict[str, Counter] = defaultdict(Counter)
    points_of: dict[str, Counter] = defaultdict(Counter)
    for j in np.flatnonzero(keep):
        i, p = c.image[j], c.point[j]
        on_point[p].append(int(j))
        on_image[i].append(int(j))
        images_of[p][i] += 1
        points_of[i][p] += 1
    queue = deque([("point", p) for p, k in images_of.items() if len(k) < 2]
                  + [("image", i) for i, k in points_of.items() if len(k) < 3])
    gone: set[tuple[str, str]] = set()
    while queue:
        kind, key = queue.popleft()
        if (kind, key) in gone:
            continue
        gone.add((kind, key))
        if kind == "point":
            r = f"point {key} is on fewer than two usable images: its position is undetermined"
            members, other, counts, limit = on_point[key], "image", points_of, 3
        else:
            r = (f"image {key} has fewer than three usable points: its orientation is undetermined")
            members, other, counts, limit = on_image[key], "point", images_of, 2
        for j in members:
            if not keep[j]:
                continue
            keep[j] = False
            reason[j] = r
            o = c.image[j] if other == "image" else c.point[j]
            own = c.point[j] if kind == "point" else c.image[j]
            counts[o][own] -= 1
            if counts[o][own] == 0:
                del counts[o][own]
                if len(counts[o]) < limit and (other, o) not in gone:
                    queue.append((other, o))
    for j in sorted(reason):
        dropped.append(Dropped("image coordinate", f"{c.image[j]}/{c.point[j]}", reason[j], phc,
                               int(c.lines[j]), c.image[j], c.point[j]))
    return keep, dropped, n_missing


def build_problem(block: AiconBlock, *, sigma_image: float = 0.0005, free: Sequence[str] | None = None,
                  sigma0: float | None = None, stations: dict[str, np.ndarray] | None = None,
                  points: dict[str, np.ndarray] | None = None,
                  cameras: dict[str, np.ndarray] | None = None, model: str = "aicon",
                  priors: dict[str, float] | None = None) -> AiconProblem:
    """The self-calibrating free-network bundle adjustment of an AICON block.

    ``model`` is the camera model: ``"aicon"`` (the export's parameters,
    :mod:`sapgo.observations.aicon_camera`) or ``"brown"`` (Brown's radial
    k1–k3 and decentering p1, p2, :mod:`sapgo.observations.brown_camera`,
    started from the export's camera by :func:`brown_from_aicon`). Each
    camera parameter is fixed, free (named in ``free``; by default those
    AICON adjusted, or their Brown counterparts) or weighted towards its
    starting value with the σ given in ``priors`` (same units as the
    parameter, within :data:`PRIOR_SIGMA_RANGE`).

    Unknowns: the free and weighted camera parameters (the others, and R0,
    held), the exterior orientation of every active oriented image, and every
    active object point observed by an active image coordinate. Observations:
    the active image coordinates of those (σ = ``sigma_image`` [mm] in x and y,
    within :data:`SIGMA_IMAGE_RANGE`, the a priori value of AICON's report;
    the ``.phc`` columns 5–8 are not σ) and the active scale bars (slope
    distances, their σ). Datum: inner constraints (translation and rotation,
    6 conditions) over all object points; the scale comes from the scale bars.

    What cannot be used is dropped and named in :attr:`AiconProblem.dropped`
    (see :func:`_usable_coordinates`; also scale bars whose end point is not
    adjusted, and active points and images left without image coordinates).
    :attr:`AiconProblem.skipped` keeps the two counts of earlier versions:
    inactive image coordinates, and active ones of unknown or inactive
    points, images or cameras; the key ``"image coordinates of points or
    images left undetermined"`` is added only where such were dropped.

    ``stations``, ``points``, ``cameras`` override the starting values (by id);
    by default those of the files.

    Raises
    ------
    InputError
        An unknown model or camera parameter, a σ out of range, or no usable
        image coordinate at all (naming the ``.phc`` file and why).
    """
    if model not in CAMERA_MODELS:
        raise InputError(f"unknown camera model {model!r}; choose from {tuple(CAMERA_MODELS)}", field="model")
    lo, hi = SIGMA_IMAGE_RANGE
    if not (np.isfinite(sigma_image) and lo <= sigma_image <= hi):
        raise InputError(f"the σ of image coordinates must be within [{lo:g}, {hi:g}] mm, got {sigma_image!r}",
                         field="sigma_image")
    components, default_free, held, image_group = CAMERA_MODELS[model]
    priors = dict(priors or {})
    free = tuple(default_free if free is None else free)
    adjustable = [c for c in components if c not in held]
    bad = [f for f in (*free, *priors) if f not in adjustable]
    if bad:
        raise InputError(f"unknown or non-adjustable camera parameter(s) {bad} of the {model} model; "
                         f"choose from {tuple(adjustable)}", field="camera parameters")
    plo, phi = PRIOR_SIGMA_RANGE
    bad = [f for f, sg in priors.items() if not (np.isfinite(sg) and plo <= sg <= phi)]
    if bad:
        raise InputError(f"the prior σ of {bad} must be positive and finite, within [{plo:g}, {phi:g}]",
                         field="priors")
    free = tuple(c for c in components if c in free or c in priors)
    images = {k: v for k, v in block.images.items() if v.active and v.status != 1}
    pts = {k: v for k, v in block.points.items() if v.active}
    c = block.coordinates
    phc = str(c.path if c.path is not None else block.prefix.with_name(block.prefix.name + ".phc"))
    keep, dropped, n_missing = _usable_coordinates(block, phc)
    skipped = {"inactive image coordinates": int((~c.active).sum()),
               "image coordinates of unknown or inactive points/images": n_missing}
    if len(dropped) > n_missing:
        skipped["image coordinates of points or images left undetermined"] = len(dropped) - n_missing
    sel = np.flatnonzero(keep)
    n = sel.size
    if n == 0:
        total, active = len(c.image), int(c.active.sum())
        if total == 0:
            why = "the file has no image coordinates"
        elif active == 0:
            why = f"all {total} image coordinates are inactive (active = 0)"
        else:
            first = dropped[0]
            why = (f"none of the {active} active image coordinates can be used, e.g. "
                   f"{first.describe()}")
        raise InputError(f"no usable image coordinates: {why}", file=phc)
    img = [c.image[j] for j in sel]
    pnt = [c.point[j] for j in sel]
    used_pts = sorted(set(pnt), key=lambda s: (len(s), s))
    seen_img = set(img)
    used_img = [i for i in images if i in seen_img]
    seen_cam = {images[i].camera for i in used_img}
    used_cam = [cid for cid in block.cameras if cid in seen_cam]
    ci = {k: j for j, k in enumerate(used_cam)}
    ii = {k: j for j, k in enumerate(used_img)}
    pi = {k: j for j, k in enumerate(used_pts)}

    prob = Problem(sigma0=sigma_image if sigma0 is None else sigma0)
    start = (lambda k: block.cameras[k].vector()) if model == "aicon" else \
        (lambda k: brown_from_aicon(block.cameras[k].vector()))
    cam_vals = np.array([(cameras or {}).get(k, start(k)) for k in used_cam], float)
    fixed = np.array([[comp not in free for comp in components]] * len(used_cam), bool)
    prob.add_parameters("cameras", cam_vals, ids=used_cam, components=components, fixed=fixed)
    if priors:
        cols = [components.index(c) for c in priors]
        sig = np.array([priors[c] for c in priors])
        prob.add_prior("cameras", np.arange(len(used_cam)), cam_vals[:, cols],
                       np.broadcast_to(np.diag(sig ** 2), (len(used_cam), sig.size, sig.size)).copy(),
                       components=cols, name="camera priors",
                       ids=[f"{k}" for k in used_cam])
    prob.add_parameters("stations", np.array([(stations or {}).get(k, images[k].eo) for k in used_img], float),
                        ids=used_img, components=STATION_COMPONENTS)
    # Points eliminated (Brown's reduction; the scale bars' end points stay
    # reduced), the datum by the S-transformation (sapgo.lsq._datum_schur).
    prob.add_parameters("points", np.array([(points or {}).get(k, pts[k].xyz) for k in used_pts], float),
                        ids=used_pts, components=("X", "Y", "Z"), eliminate=True)
    cov = np.broadcast_to(np.eye(2) * sigma_image ** 2, (n, 2, 2)).copy()
    prob.add_observations(image_group(
        [ii[i] for i in img], [pi[p] for p in pnt], [ci[images[i].camera] for i in img], c.xy[sel], cov,
        ids=[f"{i}/{p}" for i, p in zip(img, pnt)]))

    # A scale bar needs both end points adjusted; otherwise it is dropped, and
    # said so (a block without its scale is scaled by the inner constraints).
    scale_file = str(block.prefix.with_name(block.prefix.name + ".scale"))
    lost: dict[str, str] = {}          # point → why its first image coordinate was dropped
    for d in dropped:
        lost.setdefault(d.point, d.reason)

    def point_state(p: str) -> str:
        if p not in block.points:
            return f"point {p} is not in the .obc"
        if not block.points[p].active:
            return f"point {p} is inactive in the .obc"
        if p in lost:
            return f"point {p} is not adjusted: its image coordinates were dropped ({lost[p]})"
        return f"point {p} is on no image coordinate of the .phc"

    bars = []
    for b in block.scale_bars:
        if not b.active:
            continue
        missing = [e for e in (b.a, b.b) if e not in pi]
        if missing:
            dropped.append(Dropped("scale bar", f"{b.a}-{b.b}", "; ".join(point_state(e) for e in missing),
                                   scale_file, b.line))
        else:
            bars.append(b)
    if bars:
        prob.add_observations(slope_distance_group(
            [pi[b.a] for b in bars], [pi[b.b] for b in bars], [b.length for b in bars],
            np.array([b.sigma for b in bars]), name="scale bars",
            ids=[f"{b.a}-{b.b}" for b in bars]))
    prob.set_inner_constraints("points", translation=True, rotation=True, scale=not bars)

    # Active points and images that no usable image coordinate reaches: not
    # in the results, so named here.
    obc = str(block.prefix.with_name(block.prefix.name + ".obc"))
    eor = str(block.prefix.with_name(block.prefix.name + ".eor"))
    dropped += [Dropped("point", k, "active in the .obc but not adjusted: " + (
                    f"its image coordinates were dropped ({lost[k]})" if k in lost else
                    "on no image coordinate of the .phc"), obc) for k in pts if k not in pi]
    dropped += [Dropped("image", k, "active and oriented in the .eor but not adjusted: " + (
                    f"its camera {im.camera} is not in the .ior" if im.camera not in block.cameras else
                    "no usable image coordinate"), eor) for k, im in images.items() if k not in ii]
    inactive = {"image coordinates": int((~c.active).sum()),
                "points": sum(1 for p in block.points.values() if not p.active),
                "images": sum(1 for im in block.images.values() if not im.active),
                "images not oriented": sum(1 for im in block.images.values() if im.active and im.status == 1),
                "scale bars": sum(1 for b in block.scale_bars if not b.active)}
    return AiconProblem(prob, used_cam, used_img, used_pts, free, n, bars, skipped, model, components, priors,
                        dropped, inactive)


def perturbed_start(block: AiconBlock, *, position: float = 5.0, angle: float = 2e-3, point: float = 2.0,
                    seed: int = 1) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Starting values away from the export's adjusted ones: uniform noise of
    ±``position`` [mm] on X0, Y0, Z0, ±``angle`` [rad] on ω, φ, κ and
    ±``point`` [mm] on X, Y, Z."""
    rng = np.random.default_rng(seed)
    st = {k: v.eo + np.r_[rng.uniform(-position, position, 3), rng.uniform(-angle, angle, 3)]
          for k, v in block.images.items()}
    pt = {k: v.xyz + rng.uniform(-point, point, 3) for k, v in block.points.items()}
    return st, pt


# -- the reference report (AICON "Protokoll Bündelblockausgleichung", HTML) --------------------

@dataclass
class AiconReport:
    s0: float
    s0_apriori: float
    n_observations: int
    n_unknowns: int
    n_conditions: int
    redundancy: int
    outliers: int | None
    ior: dict[str, tuple[float, float | None]]          # name → (value, σ or None if fixed)
    correlation: dict[tuple[str, str], float]
    eor: dict[str, tuple[np.ndarray, np.ndarray]]        # image → (X0..κ, σ of them)
    rotation: dict[str, np.ndarray]                      # image → (srx, sry, srz) as printed
    points: dict[str, tuple[np.ndarray, np.ndarray]]     # point → (XYZ, σXYZ)


def _html_text(path: Path) -> list[str]:
    """The non-blank text lines of an HTML report: UTF-8, else Latin-1 (which
    decodes any byte), tags removed, entities resolved, split at LF, CR LF
    and CR only."""
    raw = read_input(path, "AICON report")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    text = re.sub(r"<[^>]*>", " ", text)
    text = html.unescape(text)
    return [ln for ln in (s.rstrip() for s in split_lines(text)) if ln.strip()]


_FLOAT = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"


def read_report(path: str | Path) -> AiconReport:
    """The numbers of an AICON bundle report (``.htm``) needed to compare with:
    σ0, counts, interior orientation ± σ and correlations, exterior
    orientations ± σ, object points ± σ."""
    path = Path(path)
    lines = _html_text(path)

    def find(pattern: str, kind=float):
        for ln in lines:
            m = re.search(pattern, ln)
            if m:
                return kind(m.group(1))
        raise InputError(f"report lacks {pattern!r}", file=str(path))

    s0 = find(r"^\s*S0:\s*(" + _FLOAT + ")")
    s0a = find(r"S0 apriori:\s*(" + _FLOAT + ")")
    n = find(r"Anzahl der Beobachtungen\s*:\s*(\d+)", int)
    u = find(r"Anzahl der Unbekannten\s*:\s*(\d+)", int)
    b = find(r"Anzahl der Bedingungen\s*:\s*(\d+)", int)
    red = find(r"Gesamtredundanz\s*:\s*(\d+)", int)
    outliers = 0 if any("Keine Ausrei" in ln for ln in lines) else None

    def section(title: str) -> int:
        for k, ln in enumerate(lines):
            if "***" in ln and title in ln:
                return k
        raise InputError(f"report lacks the section {title!r}", file=str(path))

    k = section("Innere Orientierungen")
    ior: dict[str, tuple[float, float | None]] = {}
    corr: dict[tuple[str, str], float] = {}
    j = k + 1
    while j < len(lines) and "***" not in lines[j]:
        m = re.match(r"^\s*(Ck|Xh|Yh|A[123]|B[12]|C[12])\s*:\s*(" + _FLOAT + r")\s+(\S+)", lines[j])
        if m:
            sig = None if m.group(3) == "fest" else float(m.group(3))
            ior[m.group(1)] = (float(m.group(2)), sig)
        if lines[j].strip().startswith("Korrelation"):
            rows = []
            j += 1
            while j < len(lines) and re.match(r"^\s*[A-Z][a-z0-9]\s+" + _FLOAT, lines[j]):
                t = lines[j].split()
                rows.append((t[0], [float(x) for x in t[1:]]))
                j += 1
            for a, vals in rows:
                for bi, val in enumerate(vals):
                    corr[(a, rows[bi][0])] = corr[(rows[bi][0], a)] = val
            continue
        j += 1

    k = section("Äussere Orientierungen") if any("Äussere" in ln for ln in lines) else section("ussere Orient")
    eor: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rot: dict[str, np.ndarray] = {}
    j = k + 1
    head = re.compile(r"^\s*(\S+)\s+(\S+)\s+(" + _FLOAT + r")\s+(" + _FLOAT + r")\s+(" + _FLOAT + r")\s+("
                      + _FLOAT + r")\s+(" + _FLOAT + r")\s+(" + _FLOAT + r")\s+(\d+)\s*$")
    while j < len(lines) and "***" not in lines[j]:
        m = head.match(lines[j])
        if m and j + 1 < len(lines):
            t = lines[j + 1].split()
            # "air rad  ω φ κ  sω sφ sκ  rms vx rms vy"
            nums = [float(x) for x in t if re.fullmatch(_FLOAT, x)]
            if len(nums) >= 6:
                vals = np.r_[[float(m.group(g)) for g in (3, 4, 5)], nums[:3]]
                sig = np.r_[[float(m.group(g)) for g in (6, 7, 8)], nums[3:6]]
                eor[m.group(1)] = (vals, sig)
                # The next line: srx, sry, srz (then max vx, max vy).
                if j + 2 < len(lines):
                    more = [float(x) for x in lines[j + 2].split() if re.fullmatch(_FLOAT, x)]
                    if len(more) >= 3 and not head.match(lines[j + 2]):
                        rot[m.group(1)] = np.array(more[:3])
                j += 2
                continue
        j += 1

    k = section("Objektpunkte")
    pts: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    row = re.compile(r"^\s*(\S+)" + (r"\s+(" + _FLOAT + ")") * 6 + r"\s+(\d+)\s+(\d+)\s*$")
    j = k + 1
    while j < len(lines) and "***" not in lines[j]:
        m = row.match(lines[j])
        if m:
            v = [float(m.group(g)) for g in range(2, 8)]
            pts[m.group(1)] = (np.array(v[:3]), np.array(v[3:]))
        j += 1
    if not ior or not eor or not pts:
        raise InputError("report: could not parse the interior/exterior orientation or object point tables",
                         file=str(path))
    return AiconReport(s0, s0a, n, u, b, red, outliers, ior, corr, eor, rot, pts)


# -- running and reporting -----------------------------------------------------------------

#: AICON's report names of the camera parameters.
REPORT_NAMES = {"ck": "Ck", "xh": "Xh", "yh": "Yh", "A1": "A1", "A2": "A2", "A3": "A3",
                "B1": "B1", "B2": "B2", "C1": "C1", "C2": "C2"}


def adjust_block(ap: AiconProblem, **solve_kw: Any) -> tuple[LeastSquaresResult, float]:
    """Solve; returns the result and the wall time [s]."""
    t0 = time.perf_counter()
    kw = {"max_iterations": 30}
    kw.update(solve_kw)
    res = solve(ap.problem, **kw)
    return res, time.perf_counter() - t0


def rotation_sigma(res: LeastSquaresResult) -> np.ndarray:
    """σ of the small rotations about the object axes of every image [rad],
    shape (n, 3): with M(ω, φ, κ) = M₀ (I + [δ]×), δ = A (Δω, Δφ, Δκ) and
    σ_δ = √diag(A C Aᵀ), C the angles' covariance. Free of the Euler angles'
    singularities; AICON prints twice these values as srx, sry, srz."""
    from ..geometry.rotation import rotation_matrix_derivatives
    ang = res.values["stations"][:, 3:6]
    M, dM = rotation_matrix_derivatives(ang[:, 0], ang[:, 1], ang[:, 2])
    # Column a of A: the axial vector of M₀ᵀ ∂M/∂(ω, φ, κ)[a] (skew symmetric).
    S = np.einsum("nji,najk->naik", M, dM)
    A = np.stack([S[:, :, 2, 1], S[:, :, 0, 2], S[:, :, 1, 0]], axis=1)     # (n, 3 axes, 3 angles)
    C = res.block_covariances("stations")[:, 3:6, 3:6]
    return np.sqrt(np.einsum("nia,nab,nib->ni", A, C, A))


def aicon_summary(block: AiconBlock, ap: AiconProblem, res: LeastSquaresResult, seconds: float,
                  test_value: float | None = None) -> dict[str, Any]:
    """Everything the report and the JSON show. The outlier test is Pope's τ
    (σ0 estimated) of every observation against ``test_value``, by default
    AICON's own convention: α = 0.05 for the whole block, i.e. 0.05/n per
    observation (4.706 for this block's 19 945 observations)."""
    ot = (res.outlier_test(scale="a posteriori", test_value=test_value) if test_value is not None
          else res.outlier_test(scale="a posteriori", family_alpha=0.05))
    cams = []
    for ci, cid in enumerate(ap.camera_ids):
        full = res.covariance_of([("cameras", ci)])      # all components; fixed ones zero
        free_idx = [ap.components.index(c) for c in ap.free_camera]
        cov = full[np.ix_(free_idx, free_idx)]
        sd = np.sqrt(np.diag(cov))
        corr = cov / np.outer(sd, sd)
        vals = res.values["cameras"][ci]
        held = CAMERA_MODELS[ap.model][2]
        cams.append({"id": cid, "model": ap.model,
                     **{h: float(vals[ap.components.index(h)]) for h in held},
                     "parameters": {c: {"value": float(vals[j]),
                                        "sigma": float(sd[ap.free_camera.index(c)]) if c in ap.free_camera else None,
                                        **({"prior_sigma": ap.priors[c]} if c in ap.priors else {})}
                                    for j, c in enumerate(ap.components) if c not in held},
                     "free": list(ap.free_camera), "correlation": corr.round(6).tolist()})
    sst = res.std("stations")
    spt = res.std("points")
    srot = rotation_sigma(res)
    v = res.residuals["image coordinates"]
    summary = {
        "block": str(block.prefix), "status": res.status, "message": res.message,
        "iterations": res.iterations, "seconds": round(seconds, 3),
        "n_observations": res.n_observations, "n_unknowns": res.n_unknowns,
        "n_conditions": ap.problem.n_constraints(), "redundancy": res.redundancy,
        "n_image_points": ap.n_image_points, "skipped": ap.skipped,
        "inactive": ap.inactive, "dropped": [d.as_dict() for d in ap.dropped],
        "sigma0_apriori": res.sigma0_apriori, "sigma0": res.sigma0,
        "rms_vx": float(np.sqrt(np.mean(v[:, 0] ** 2))), "rms_vy": float(np.sqrt(np.mean(v[:, 1] ** 2))),
        "max_abs_v": float(np.abs(v).max()),
        "verdict": res.verdict(outliers=ot, geometry=weak_geometry(res, stations="stations", points="points",
                                                                   condition_limit=np.inf)).as_dict(),
        "validity": res.validity_summary(),
        "cameras": cams,
        "images": [{"id": k, "values": res.values["stations"][j].tolist(), "sigma": sst[j].tolist(),
                    "sigma_rotation": srot[j].tolist()}
                   for j, k in enumerate(ap.image_ids)],
        "points": [{"id": k, "values": res.values["points"][j].tolist(), "sigma": spt[j].tolist()}
                   for j, k in enumerate(ap.point_ids)],
        "scale_bars": [{"a": b.a, "b": b.b, "length": b.length, "sigma": b.sigma,
                        "residual": float(res.residuals["scale bars"][j, 0])}
                       for j, b in enumerate(ap.scale_bars)],
        "outliers": {**ot.as_dict(), "summary": ot.summary(),
                     "table": ot.table(limit=20, only_flagged=True) if ot.count else ""},
        "warnings": list(res.warnings),
    }
    return summary


#: Dropped items the text report names per kind; the JSON names all.
DROPPED_LISTED = 10


#: Words of the counts of :attr:`AiconProblem.inactive`, singular and plural.
_INACTIVE_WORDS = {"image coordinates": ("image coordinate", "image coordinates"), "points": ("point", "points"),
                   "images": ("image", "images"),
                   "images not oriented": ("image not oriented (status 1)", "images not oriented (status 1)"),
                   "scale bars": ("scale bar", "scale bars")}


def dropped_lines(s: dict[str, Any]) -> list[str]:
    """What the files mark inactive (counted), and what is active but could
    not be used (counted and named, up to :data:`DROPPED_LISTED` per kind,
    then "and N more"; the JSON's ``dropped`` lists every one)."""
    out = []
    inactive = [f"{n} {_INACTIVE_WORDS.get(k, (k, k))[n != 1]}" for k, n in (s.get("inactive") or {}).items() if n]
    if inactive:
        out.append("not used, marked inactive in the files: " + ", ".join(inactive))
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for d in s.get("dropped") or []:
        by_kind.setdefault(d["kind"], []).append(d)
    for kind, items in by_kind.items():
        shown = [Dropped(**d).describe() for d in items[:DROPPED_LISTED]]
        more = f", and {len(items) - DROPPED_LISTED} more" if len(items) > DROPPED_LISTED else ""
        file = items[0]["file"]
        out.append(f"dropped {len(items)} {kind}{'s' if len(items) != 1 else ''}"
                   + (f" of {file}" if file else "") + ": " + ", ".join(shown) + more)
    return out


def aicon_text_report(s: dict[str, Any]) -> str:
    out = [f"sapgo aicon — self-calibrating bundle adjustment of {s['block']}", "",
           verdict_lines({"verdict": s["verdict"]}).rstrip("\n"), "",
           f"status: {s['status']} ({s['message']}), {s['iterations']} iterations, {s['seconds']:.1f} s",
           f"observations {s['n_observations']} ({s['n_image_points']} image points, "
           f"{len(s['scale_bars'])} scale bar(s)), unknowns {s['n_unknowns']}, "
           f"datum conditions {s['n_conditions']}, redundancy {s['redundancy']}",
           f"sigma0 a priori {s['sigma0_apriori']:.6f} mm, a posteriori {s['sigma0']:.6f} mm",
           f"image residuals: rms vx {s['rms_vx']:.6f} mm, rms vy {s['rms_vy']:.6f} mm, max |v| "
           f"{s['max_abs_v']:.6f} mm", *dropped_lines(s),
           "", s["outliers"]["summary"]] + ([s["outliers"]["table"]] if s["outliers"]["table"] else []) + [""]
    for c in s["cameras"]:
        out.append(f"camera {c['id']}, {c.get('model', 'aicon')} model" + (f" (R0 = {c['R0']:g} mm)" if "R0" in c else ""))
        for name, p in c["parameters"].items():
            sig = f"± {p['sigma']:.6e}" if p["sigma"] is not None else "  fixed"
            prior = f"   (prior σ {p['prior_sigma']:.3e})" if "prior_sigma" in p else ""
            out.append(f"  {name:<3} {p['value']: .6e} {sig}{prior}")
        out.append("  correlation (" + " ".join(c["free"]) + ")")
        for name, row in zip(c["free"], c["correlation"]):
            out.append(f"  {name:<3} " + " ".join(f"{x: .3f}" for x in row))
        out.append("")
    out.append("exterior orientation:   X0 Y0 Z0 [mm]  ω φ κ [rad]   σ   σ of rotations about the object axes "
               "X Y Z [rad] (AICON's srx sry srz are twice these)")
    for im in s["images"]:
        vv, sg = im["values"], im["sigma"]
        out.append(f"  {im['id']:>6} " + " ".join(f"{x:11.4f}" for x in vv[:3]) + " "
                   + " ".join(f"{x:11.8f}" for x in vv[3:]) + "   "
                   + " ".join(f"{x:.4f}" for x in sg[:3]) + " " + " ".join(f"{x:.6f}" for x in sg[3:])
                   + "   " + " ".join(f"{x:.6f}" for x in im["sigma_rotation"]))
    out.append("")
    out.append("object points:   X Y Z [mm]   σX σY σZ")
    for p in s["points"]:
        out.append(f"  {p['id']:>6} " + " ".join(f"{x:11.4f}" for x in p["values"]) + "   "
                   + " ".join(f"{x:.4f}" for x in p["sigma"]))
    for b in s["scale_bars"]:
        out.append(f"scale bar {b['a']}-{b['b']}: {b['length']:.4f} ± {b['sigma']:.4f} mm, "
                   f"residual {b['residual']:+.5f} mm")
    for w in s["warnings"]:
        out.append(f"warning: {w}")
    return "\n".join(out) + "\n"


def aicon_csv_tables(s: dict[str, Any]) -> dict[str, str]:
    st = ["image,X0,Y0,Z0,omega,phi,kappa,sX0,sY0,sZ0,somega,sphi,skappa"]
    st += [",".join([im["id"]] + [repr(float(x)) for x in im["values"] + im["sigma"]]) for im in s["images"]]
    pt = ["point,X,Y,Z,sX,sY,sZ"]
    pt += [",".join([p["id"]] + [repr(float(x)) for x in p["values"] + p["sigma"]]) for p in s["points"]]
    cm = ["camera,parameter,value,sigma"]
    for c in s["cameras"]:
        cm += [f"{c['id']},{k},{p['value']!r},{'' if p['sigma'] is None else repr(p['sigma'])}"
               for k, p in c["parameters"].items()]
    return {"stations.csv": "\n".join(st) + "\n", "points.csv": "\n".join(pt) + "\n",
            "cameras.csv": "\n".join(cm) + "\n"}


def parse_priors(texts: Sequence[str]) -> dict[str, float]:
    """``--prior NAME=SIGMA`` options → {name: σ}. SIGMA must be a number
    within :data:`PRIOR_SIGMA_RANGE` (finite, > 0, its square and inverse
    square finite: it becomes a weight), and each NAME given once; otherwise
    an :class:`InputError` naming the option."""
    lo, hi = PRIOR_SIGMA_RANGE
    priors: dict[str, float] = {}
    for text in texts:
        name, eq, sig = text.partition("=")
        name = name.strip()
        try:
            if not (eq and name):
                raise ValueError
            v = float(sig)
        except ValueError:
            raise InputError(f"--prior {text!r}: expected NAME=SIGMA, e.g. k1=1e-5", field="--prior") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise InputError(f"--prior {text!r}: SIGMA must be a finite number > 0 within [{lo:g}, {hi:g}]",
                             field="--prior")
        if name in priors:
            raise InputError(f"--prior {text!r}: {name} is given twice", field="--prior")
        priors[name] = v
    return priors


def cmd_aicon(args: argparse.Namespace) -> int:
    from .atomic import deliver
    from .report import to_json

    priors = parse_priors(args.prior or [])
    free = None if args.free is None else [f.strip() for f in args.free.split(",") if f.strip()]
    # The camera parameters named on the command line, checked here so that
    # the error names the option (build_problem checks them too).
    components, _, held, _ = CAMERA_MODELS[args.camera_model]
    adjustable = tuple(c for c in components if c not in held)
    for option, names in (("--free", free or []), ("--prior", list(priors))):
        bad = [f for f in names if f not in adjustable]
        if bad:
            raise InputError(f"unknown or non-adjustable camera parameter(s) {', '.join(bad)} of the "
                             f"{args.camera_model} model; choose from {', '.join(adjustable)}", field=option)
    stopping = stopping_overrides(args)
    block = read_block(args.block)
    try:
        ap = build_problem(block, sigma_image=args.sigma_image, model=args.camera_model, free=free,
                           priors=priors)
        res, secs = adjust_block(ap, **stopping)
        summary = aicon_summary(block, ap, res, secs, test_value=args.test_value)
    except InputError:
        raise
    except (SapgoError, np.linalg.LinAlgError) as exc:
        # The adjustment of the block failed (a singular system, non-finite
        # residuals): the error names the block it came from.
        raise InputError(str(exc) if isinstance(exc, SapgoError) else f"numerical failure ({exc}); check the "
                         "block for values of absurd size", file=f"{block.prefix} (AICON block)") from None
    from .statistics_report import statistics_sections
    report = aicon_text_report(summary)
    extra, stats = statistics_sections(res, args, **stopping)
    summary.update(stats)
    report += extra
    tables = {"report.txt": report, **aicon_csv_tables(summary)}
    return deliver(report, to_json(summary), tables, out=args.out, json_path=args.json, quiet=args.quiet)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``aicon`` command to ``sapgo``'s subparsers."""
    a = subparsers.add_parser("aicon", help="self-calibrating free-network bundle adjustment of an AICON 3D "
                              "Studio export (.ior .eor .obc .phc .scale)")
    a.add_argument("block", metavar="PREFIX_OR_DIR", help="file prefix (dir/example) or a directory "
                   "holding one .ior")
    lo, hi = SIGMA_IMAGE_RANGE
    a.add_argument("--sigma-image", type=float_range(lo, hi, name="σ of image coordinates [mm]"), default=0.0005,
                   help=f"σ of image coordinates [mm], within [{lo:g}, {hi:g}] (default 0.0005, AICON's a "
                   "priori value)")
    a.add_argument("--camera-model", choices=tuple(CAMERA_MODELS), default="aicon",
                   help="aicon: the export's parameters (ck xh yh A1 A2 A3 B1 B2 C1 C2, R0 held); brown: "
                   "Brown's c x_p y_p k1 k2 k3 p1 p2, started from the export's camera")
    a.add_argument("--free", metavar="P1,P2,...", help="camera parameters to adjust (default: those AICON "
                   "adjusted: ck,xh,yh,A1,A2,B1,B2; brown: c,x_p,y_p,k1,k2,p1,p2)")
    a.add_argument("--prior", metavar="NAME=SIGMA", action="append",
                   help="weight a camera parameter towards its starting value with this σ (the parameter's "
                   f"units, within [{PRIOR_SIGMA_RANGE[0]:g}, {PRIOR_SIGMA_RANGE[1]:g}]; repeatable)")
    a.add_argument("--test-value", type=positive_float, help="critical |τ| of the outlier test, a number > 0 "
                   "(default: AICON's convention, α = 0.05 for the block shared among all observations)")
    a.add_argument("--out", metavar="DIR", help="write report.txt, stations.csv, points.csv, cameras.csv into DIR")
    a.add_argument("--json", metavar="PATH", help="write the results as JSON")
    a.add_argument("--quiet", action="store_true", help="do not print the report")
    add_stopping_arguments(a, max_iterations=30)
    from .statistics_report import add_statistics_arguments
    add_statistics_arguments(a)
    a.set_defaults(func=cmd_aicon)
    return a
