"""NIST StRD nonlinear regression problems for the ``sapgo.lsq`` acceptance tests.

Reads the ``.dat`` files of the NIST Statistical Reference Datasets
(https://www.itl.nist.gov/div898/strd/nls/nls_main.shtml) and builds each one
as a :class:`sapgo.lsq.Problem`. The files are *not* part of this repository;
they live in ``shared/data/nist-strd`` beside the repository root (see
:data:`DATA_DIR`).

Every model is written in NumPy so that it accepts complex parameters: the
Jacobians come from :func:`sapgo.lsq.complex_step_jacobian` and are exact to
rounding, which the ill-conditioned problems (Lanczos, MGH10, Bennett5) need.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sapgo.lsq import ObservationGroup, Problem, complex_step_jacobian

#: Where the 27 ``.dat`` files are expected (``../shared`` beside the repo root).
DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "nist-strd"


@dataclass
class NistProblem:
    """One StRD nonlinear regression dataset, as certified by NIST.

    Attributes
    ----------
    name : str
        Dataset name, e.g. ``"Misra1a"``.
    difficulty : str
        ``"lower"``, ``"average"`` or ``"higher"``.
    model_text : str
        The model as printed in the file (lines joined with a space).
    start1, start2 : ndarray, shape (p,)
        The two NIST starting points.
    certified : ndarray, shape (p,)
        Certified parameter values.
    certified_sd : ndarray, shape (p,)
        Certified standard deviations (residual-variance scaled, i.e. a posteriori).
    rss : float
        Certified residual sum of squares.
    residual_sd : float
        Certified residual standard deviation ``sqrt(rss / dof)``.
    dof : int
        Degrees of freedom ``n − p``.
    y : ndarray, shape (n,)
        Response as printed (for Nelson the model is for ``log y``).
    x : ndarray, shape (n,) or (n, k)
        Predictor(s); Nelson has two columns (x1 = time, x2 = temperature).
    """

    name: str
    difficulty: str
    model_text: str
    start1: np.ndarray
    start2: np.ndarray
    certified: np.ndarray
    certified_sd: np.ndarray
    rss: float
    residual_sd: float
    dof: int
    y: np.ndarray
    x: np.ndarray

    @property
    def n_parameters(self) -> int:
        return self.certified.size

    @property
    def n_observations(self) -> int:
        return self.y.size

    @property
    def response(self) -> np.ndarray:
        """The quantity the model predicts: ``log y`` for Nelson, ``y`` otherwise."""
        return np.log(self.y) if self.name == "Nelson" else self.y

    def start(self, which: int) -> np.ndarray:
        if which not in (1, 2):
            raise ValueError(f"NIST gives starting points 1 and 2, not {which!r}")
        return (self.start1 if which == 1 else self.start2).copy()


_PARAM = re.compile(r"^\s*b(\d+)\s*=\s*(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$")
_NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"


def _field(lines: list[str], label: str, path: Path) -> str:
    for line in lines:
        if line.strip().startswith(label):
            return line.split(":", 1)[1].strip()
    raise ValueError(f"{path.name}: no line '{label}'")


def read_dat(path: str | Path) -> NistProblem:
    """Parse one StRD nonlinear regression ``.dat`` file.

    Raises
    ------
    ValueError
        If a section is missing or the data do not agree with the header
        (number of observations, parameter count). The degrees of freedom are
        returned as printed (see :data:`ERRATA` for Rat43).
    """
    path = Path(path)
    lines = path.read_text(encoding="ascii").splitlines()
    name = _field(lines, "Dataset Name:", path).split()[0]

    difficulty = None
    for line in lines:
        m = re.search(r"(Lower|Average|Higher) Level of Difficulty", line)
        if m:
            difficulty = m.group(1).lower()
            break
    if difficulty is None:
        raise ValueError(f"{path.name}: no level of difficulty")

    # Model text: from "Model:" up to the starting-values table.
    i0 = next(i for i, ln in enumerate(lines) if ln.startswith("Model:"))
    i1 = next(i for i, ln in enumerate(lines) if re.search(r"starting values", ln, re.I) and i > i0)
    model_lines = [ln.strip() for ln in lines[i0 + 1:i1] if ln.strip()]
    n_par = int(re.search(r"(\d+) Parameters", model_lines[0]).group(1))
    model_text = " ".join(model_lines[1:])

    rows = {}
    for line in lines[i1:]:
        m = _PARAM.match(line)
        if m:
            rows[int(m.group(1))] = [float(v) for v in m.groups()[1:]]
        elif line.startswith("Residual Sum of Squares"):
            break
    if sorted(rows) != list(range(1, n_par + 1)):
        raise ValueError(f"{path.name}: parameter rows {sorted(rows)}, expected b1..b{n_par}")
    table = np.array([rows[k] for k in range(1, n_par + 1)])

    rss = float(_field(lines, "Residual Sum of Squares:", path))
    residual_sd = float(_field(lines, "Residual Standard Deviation:", path))
    dof = int(_field(lines, "Degrees of Freedom:", path))
    n_obs = int(_field(lines, "Number of Observations:", path))

    # Data: the last "Data:" line is the column header (the first one, in the
    # description, says what the response is); numbers follow to the end.
    header_at = max(i for i, ln in enumerate(lines) if ln.startswith("Data:"))
    columns = lines[header_at].split(":", 1)[1].split()
    if columns[0] != "y":
        raise ValueError(f"{path.name}: data columns {columns}, expected y first")
    data = np.array([[float(v) for v in ln.split()] for ln in lines[header_at + 1:] if ln.strip()])
    if data.shape != (n_obs, len(columns)):
        raise ValueError(f"{path.name}: data of shape {data.shape}, expected {(n_obs, len(columns))}")
    x = data[:, 1] if len(columns) == 2 else data[:, 1:]
    return NistProblem(name=name, difficulty=difficulty, model_text=model_text,
                       start1=table[:, 0], start2=table[:, 1], certified=table[:, 2],
                       certified_sd=table[:, 3], rss=rss, residual_sd=residual_sd, dof=dof,
                       y=data[:, 0], x=x)


# -- the 27 models --------------------------------------------------------------
# Each takes b (p,) — possibly complex — and x, and returns the prediction (n,).
# Only analytic operations are used (no abs, no real-only branches) so that the
# complex step differentiates them exactly.

def _misra1a(b, x):
    return b[0] * (1 - np.exp(-b[1] * x))


def _chwirut(b, x):
    return np.exp(-b[0] * x) / (b[1] + b[2] * x)


def _lanczos(b, x):
    return b[0] * np.exp(-b[1] * x) + b[2] * np.exp(-b[3] * x) + b[4] * np.exp(-b[5] * x)


def _gauss(b, x):
    return (b[0] * np.exp(-b[1] * x) + b[2] * np.exp(-(x - b[3]) ** 2 / b[4] ** 2)
            + b[5] * np.exp(-(x - b[6]) ** 2 / b[7] ** 2))


def _danwood(b, x):
    return b[0] * x ** b[1]


def _misra1b(b, x):
    return b[0] * (1 - (1 + b[1] * x / 2) ** (-2))


def _kirby2(b, x):
    return (b[0] + b[1] * x + b[2] * x ** 2) / (1 + b[3] * x + b[4] * x ** 2)


def _rational33(b, x):  # Hahn1, Thurber
    return ((b[0] + b[1] * x + b[2] * x ** 2 + b[3] * x ** 3)
            / (1 + b[4] * x + b[5] * x ** 2 + b[6] * x ** 3))


def _nelson(b, x):
    x1, x2 = x[:, 0], x[:, 1]
    return b[0] - b[1] * x1 * np.exp(-b[2] * x2)


def _mgh17(b, x):
    return b[0] + b[1] * np.exp(-x * b[3]) + b[2] * np.exp(-x * b[4])


def _misra1c(b, x):
    return b[0] * (1 - (1 + 2 * b[1] * x) ** (-0.5))


def _misra1d(b, x):
    return b[0] * b[1] * x * ((1 + b[1] * x) ** (-1))


def _roszman1(b, x):
    return b[0] - b[1] * x - np.arctan(b[2] / (x - b[3])) / np.pi


def _enso(b, x):
    w = 2 * np.pi * x
    return (b[0] + b[1] * np.cos(w / 12) + b[2] * np.sin(w / 12)
            + b[4] * np.cos(w / b[3]) + b[5] * np.sin(w / b[3])
            + b[7] * np.cos(w / b[6]) + b[8] * np.sin(w / b[6]))


def _mgh09(b, x):
    return b[0] * (x ** 2 + x * b[1]) / (x ** 2 + x * b[2] + b[3])


def _mgh10(b, x):
    return b[0] * np.exp(b[1] / (x + b[2]))


def _eckerle4(b, x):
    return (b[0] / b[1]) * np.exp(-0.5 * ((x - b[2]) / b[1]) ** 2)


def _rat42(b, x):
    return b[0] / (1 + np.exp(b[1] - b[2] * x))


def _rat43(b, x):
    return b[0] / ((1 + np.exp(b[1] - b[2] * x)) ** (1 / b[3]))


def _bennett5(b, x):
    return b[0] * (b[1] + x) ** (-1 / b[2])


#: name -> (model equation as printed in the file, function). The equation is
#: compared with the file (whitespace ignored) so a function cannot silently
#: drift from the model NIST certified.
MODELS: dict[str, tuple[str, Callable[[np.ndarray, np.ndarray], np.ndarray]]] = {
    "Misra1a": ("y = b1*(1-exp[-b2*x]) + e", _misra1a),
    "Chwirut2": ("y = exp(-b1*x)/(b2+b3*x) + e", _chwirut),
    "Chwirut1": ("y = exp[-b1*x]/(b2+b3*x) + e", _chwirut),
    "Lanczos3": ("y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x) + e", _lanczos),
    "Gauss1": ("y = b1*exp( -b2*x ) + b3*exp( -(x-b4)**2 / b5**2 ) + b6*exp( -(x-b7)**2 / b8**2 ) + e", _gauss),
    "Gauss2": ("y = b1*exp( -b2*x ) + b3*exp( -(x-b4)**2 / b5**2 ) + b6*exp( -(x-b7)**2 / b8**2 ) + e", _gauss),
    "DanWood": ("y = b1*x**b2 + e", _danwood),
    "Misra1b": ("y = b1 * (1-(1+b2*x/2)**(-2)) + e", _misra1b),
    "Kirby2": ("y = (b1 + b2*x + b3*x**2) / (1 + b4*x + b5*x**2) + e", _kirby2),
    "Hahn1": ("y = (b1+b2*x+b3*x**2+b4*x**3) / (1+b5*x+b6*x**2+b7*x**3) + e", _rational33),
    "Nelson": ("log[y] = b1 - b2*x1 * exp[-b3*x2] + e", _nelson),
    "MGH17": ("y = b1 + b2*exp[-x*b4] + b3*exp[-x*b5] + e", _mgh17),
    "Lanczos1": ("y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x) + e", _lanczos),
    "Lanczos2": ("y = b1*exp(-b2*x) + b3*exp(-b4*x) + b5*exp(-b6*x) + e", _lanczos),
    "Gauss3": ("y = b1*exp( -b2*x ) + b3*exp( -(x-b4)**2 / b5**2 ) + b6*exp( -(x-b7)**2 / b8**2 ) + e", _gauss),
    "Misra1c": ("y = b1 * (1-(1+2*b2*x)**(-.5)) + e", _misra1c),
    "Misra1d": ("y = b1*b2*x*((1+b2*x)**(-1)) + e", _misra1d),
    "Roszman1": ("pi = 3.141592653589793238462643383279E0 y = b1 - b2*x - arctan[b3/(x-b4)]/pi + e", _roszman1),
    "ENSO": ("y = b1 + b2*cos( 2*pi*x/12 ) + b3*sin( 2*pi*x/12 ) + b5*cos( 2*pi*x/b4 ) + b6*sin( 2*pi*x/b4 )"
             " + b8*cos( 2*pi*x/b7 ) + b9*sin( 2*pi*x/b7 ) + e", _enso),
    "MGH09": ("y = b1*(x**2+x*b2) / (x**2+x*b3+b4) + e", _mgh09),
    "Thurber": ("y = (b1 + b2*x + b3*x**2 + b4*x**3) / (1 + b5*x + b6*x**2 + b7*x**3) + e", _rational33),
    "BoxBOD": ("y = b1*(1-exp[-b2*x]) + e", _misra1a),
    "Rat42": ("y = b1 / (1+exp[b2-b3*x]) + e", _rat42),
    "MGH10": ("y = b1 * exp[b2/(x+b3)] + e", _mgh10),
    "Eckerle4": ("y = (b1/b2) * exp[-0.5*((x-b3)/b2)**2] + e", _eckerle4),
    "Rat43": ("y = b1 / ((1+exp[b2-b3*x])**(1/b4)) + e", _rat43),
    "Bennett5": ("y = b1 * (b2+x)**(-1/b3) + e", _bennett5),
}

#: The 27 names in NIST's order (lower, average, higher difficulty).
NAMES = list(MODELS)


def same_equation(a: str, b: str) -> bool:
    """Equal up to whitespace."""
    return re.sub(r"\s+", "", a) == re.sub(r"\s+", "", b)


@dataclass(frozen=True)
class Erratum:
    """A value printed wrongly in a file, corrected by :func:`load`."""

    name: str
    what: str
    printed: float
    corrected: float
    why: str


#: Misprints in the files of ``DATA_DIR``. :func:`load` corrects a value only
#: when the file prints exactly ``printed`` (a fixed file is left alone); the
#: tests check that each correction is what the rest of the file implies.
ERRATA = (
    Erratum("Roszman1", "certified b1", 1.20196866396, 2.0196866396e-01,
            "the file prints b1 as '1.20196866396E-0'; NIST publishes 2.0196866396E-01, and only "
            "that value gives the certified residual sum of squares"),
    Erratum("Rat43", "degrees of freedom", 9, 11,
            "NIST's file prints 9 degrees of freedom, but n − p = 15 − 4 = 11 and the certified "
            "residual standard deviation is sqrt(RSS/11)"),
)


def load(name: str, data_dir: Path = DATA_DIR, *, corrected: bool = True) -> NistProblem:
    """Read ``<data_dir>/<name>.dat``, with the :data:`ERRATA` corrected unless told not to."""
    nist = read_dat(data_dir / f"{name}.dat")
    if corrected:
        for e in ERRATA:
            if e.name != name:
                continue
            if e.what == "certified b1" and nist.certified[0] == e.printed:
                nist.certified[0] = e.corrected
            elif e.what == "degrees of freedom" and nist.dof == e.printed:
                nist.dof = int(e.corrected)
    return nist


def build_problem(nist: NistProblem, start: int | np.ndarray) -> Problem:
    """The dataset as a sapgo problem with unit weights (σ = 1, σ0 = 1).

    One parameter set ``"b"`` with a single block of p components ``b1 … bp``
    and one observation group ``"y"`` of n scalar observations, all touching
    that block. The a posteriori standard errors are then NIST's certified
    standard deviations ``sqrt(rss/dof · diag (JᵀJ)⁻¹)``.
    """
    f = MODELS[nist.name][1]
    x = nist.x
    values = nist.start(start) if isinstance(start, int) else np.asarray(start, dtype=float)
    p, n = nist.n_parameters, nist.n_observations

    def model(blocks: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        b = blocks[0]  # every member gathers the same (only) block
        # Trial steps of Levenberg–Marquardt may overflow (BoxBOD from start 1);
        # the engine rejects non-finite residuals, so no warning is wanted.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            pred = np.asarray(f(b, x), dtype=float)
            jac = complex_step_jacobian(lambda bb: f(bb, x), b)
        return pred.reshape(n, 1), [jac.reshape(n, 1, p)]

    problem = Problem(sigma0=1.0)
    problem.add_parameters("b", values.reshape(1, p), ids=[nist.name],
                           components=[f"b{k}" for k in range(1, p + 1)])
    problem.add_observations(ObservationGroup(
        name="y", observed=nist.response.reshape(n, 1), covariance=np.ones((n, 1, 1)),
        uses=[("b", np.zeros(n, dtype=np.intp))], model=model,
        ids=[str(i) for i in range(1, n + 1)], components=("y",)))
    return problem
