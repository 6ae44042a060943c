"""CSV tables with errors that name the file, line and field."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError
from .files import read_input

#: Largest coordinate magnitude read from a table [m]: 10⁷ km, beyond the
#: Moon's distance by far; a larger one is a unit or column mistake, and one
#: near 1e308 overflows every difference taken with it.
COORDINATE_LIMIT = 1e10
#: Largest image coordinate [m]: the largest film format is 0.23 m.
IMAGE_LIMIT = 1.0


@dataclass
class Table:
    """A CSV table read with :func:`read_table`.

    Attributes
    ----------
    path : Path
    columns : list of str
        Header names, stripped.
    rows : list of dict of str to str
    lines : list of int
        Line number (1 = first line of the file) of every row, for error messages.
    header_line : int
        Line number of the header (after any ``#`` comment lines).
    """

    path: Path
    columns: list[str]
    rows: list[dict[str, str]]
    lines: list[int]
    header_line: int = 1

    def __len__(self) -> int:
        return len(self.rows)

    def has(self, column: str) -> bool:
        return column in self.columns

    def error(self, row: int, field: str | None, message: str) -> InputError:
        return InputError(message, file=str(self.path), line=self.lines[row], field=field)

    def ids(self, column: str = "point") -> list[str]:
        """The id column, checked for empty and duplicate ids."""
        seen: dict[str, int] = {}
        out = []
        for i, row in enumerate(self.rows):
            v = row[column]
            if v == "":
                raise self.error(i, column, "empty id")
            if v in seen:
                raise self.error(i, column, f"duplicate id '{v}' (first on line {seen[v]})")
            seen[v] = self.lines[i]
            out.append(v)
        return out

    def numbers(self, columns: Sequence[str], *, default: Sequence[float] | None = None,
                positive: bool = False, bounds: tuple[float, float] | None = None) -> np.ndarray:
        """Numeric columns as an array of shape (n_rows, len(columns)).

        An empty cell takes ``default`` (if given); a missing column takes it
        for every row. Non-numeric, NaN or infinite cells, and cells ≤ 0 when
        ``positive``, are errors naming the line and field.
        """
        out = np.empty((len(self.rows), len(columns)))
        for j, col in enumerate(columns):
            present = col in self.columns
            if not present and default is None:
                raise InputError(f"missing column '{col}' (columns are: {', '.join(self.columns)})",
                                 file=str(self.path), line=self.header_line, field=col)
            for i, row in enumerate(self.rows):
                text = row.get(col, "") if present else ""
                if text == "":
                    if default is None:
                        raise self.error(i, col, "empty cell; a number was expected")
                    out[i, j] = default[j]
                    continue
                try:
                    v = float(text)
                except ValueError:
                    raise self.error(i, col, f"'{text}' is not a number") from None
                if not math.isfinite(v):
                    raise self.error(i, col, f"'{text}' is not a finite number")
                if positive and not v > 0:
                    raise self.error(i, col, f"{text} is not > 0 (a standard error must be positive)")
                if bounds is not None and not (bounds[0] <= v <= bounds[1]):
                    raise self.error(i, col, f"{text} is outside [{bounds[0]:g}, {bounds[1]:g}]")
                out[i, j] = v
        return out

    def coordinates(self, columns: Sequence[str], factor: float, limit: float = COORDINATE_LIMIT) -> np.ndarray:
        """Coordinate columns [SI]: :meth:`numbers` in the declared unit
        (``factor`` metres per unit), each within ±``limit`` metres
        (:data:`COORDINATE_LIMIT`; :data:`IMAGE_LIMIT` for image coordinates)."""
        lim = limit / factor
        return self.numbers(columns, bounds=(-lim, lim)) * factor

    def covariances(self, sigma_cols: Sequence[str], corr_cols: Sequence[str],
                    default_sigma: Sequence[float] | None, scale: float = 1.0) -> np.ndarray:
        """Per-row 3×3 covariance from σ columns and optional correlation columns.

        ``corr_cols`` are the correlation coefficients of the pairs (0,1),
        (0,2), (1,2). Every covariance is checked positive definite; the error
        names the row. ``scale`` converts σ to SI.
        """
        sig = self.numbers(sigma_cols, default=default_sigma, positive=True) * scale
        with np.errstate(over="ignore", under="ignore"):
            var = sig * sig
        bad = np.argwhere(~(np.isfinite(var) & (var > 0)))
        if bad.size:
            i, j = (int(k) for k in bad[0])
            raise self.error(i, sigma_cols[j], f"{sig[i, j] / scale:g} is too small or too large for a "
                             "standard error (its square is not a positive finite number)")
        rho = self.numbers(corr_cols, default=[0.0] * len(corr_cols), bounds=(-1.0, 1.0))
        R = np.broadcast_to(np.eye(3), (len(self.rows), 3, 3)).copy()
        for k, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
            R[:, a, b] = R[:, b, a] = rho[:, k]
        cov = sig[:, :, None] * R * sig[:, None, :]
        if len(cov):
            eig = np.linalg.eigvalsh(R)
            bad = np.flatnonzero(eig.min(axis=1) <= 1e-12)
            if bad.size:
                i = int(bad[0])
                raise self.error(i, ",".join(corr_cols),
                                 f"correlations {rho[i].tolist()} make the covariance not positive definite")
        return cov


def read_table(path: str | Path, required: Sequence[str] = (), optional: Sequence[str] | None = None,
               what: str = "table") -> Table:
    """Read a comma-separated table with a header line.

    Lines that are blank or start with ``#`` are skipped. Cells are stripped
    of surrounding blanks. Column names are case-sensitive (``x`` of an image
    is not ``X`` of the ground).

    Parameters
    ----------
    path : path of the table
    required : columns the table must have
    optional : columns it may have besides; if given, any other column is an
        error (a misspelt σ column would otherwise be ignored without a word),
        with a hint where it differs from a known one only in case
    what : the table's name in errors ("ground table", ...)

    Raises
    ------
    InputError
        Missing file, a header with a duplicate or empty column name, a
        missing required or an unknown column, a row with more cells than the
        header.
    """
    path = Path(path)
    data = read_input(path, "table")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {data[exc.start]:#04x})", file=str(path),
                         line=data[:exc.start].count(b"\n") + 1) from None
    with io.StringIO(text, newline="") as fh:
        reader = csv.reader(fh)
        header: list[str] | None = None
        rows, lines = [], []
        try:
            cells_lines = [(cells, reader.line_num) for cells in reader]
        except csv.Error as exc:
            raise InputError(f"not a valid CSV table: {exc}", file=str(path), line=reader.line_num + 1) from None
        for cells, line in cells_lines:
            if not cells or all(c.strip() == "" for c in cells) or cells[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in cells]
            if header is None:
                header = cells
                header_line = line
                _check_header(header, path, line, required, optional, what)
                continue
            if len(cells) > len(header):
                raise InputError(f"{len(cells)} cells but the header has {len(header)}", file=str(path), line=line)
            cells += [""] * (len(header) - len(cells))
            rows.append(dict(zip(header, cells)))
            lines.append(line)
    if header is None:
        raise InputError("empty table (no header line)", file=str(path))
    return Table(path, header, rows, lines, header_line)


def _check_header(header: list[str], path: Path, line: int, required: Sequence[str],
                  optional: Sequence[str] | None, what: str) -> None:
    seen: dict[str, int] = {}
    for k, col in enumerate(header, start=1):
        if col == "":
            raise InputError(f"column {k} of the header has no name", file=str(path), line=line)
        if col in seen:
            raise InputError(f"duplicate column '{col}' (columns {seen[col]} and {k}); each column once",
                             file=str(path), line=line, field=col)
        seen[col] = k
    known = list(required) + list(optional or ())
    for col in required:
        if col not in header:
            hint = next((h for h in header if h.lower() == col.lower()), None)
            raise InputError(f"missing column '{col}'" + (f" ('{hint}' differs in case; column names are "
                             "case-sensitive)" if hint else f" (columns are: {', '.join(header)})"),
                             file=str(path), line=line, field=col)
    if optional is not None:
        for col in header:
            if col not in known:
                hint = next((c for c in known if c.lower() == col.lower()), None)
                raise InputError(f"unknown column '{col}'" + (f"; did you mean '{hint}'? (column names are "
                                 "case-sensitive)" if hint else "") + f"; the columns of a {what} are "
                                 f"{', '.join(known)}", file=str(path), line=line, field=col)
