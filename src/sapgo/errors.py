"""Exceptions raised by sapgo.

Every error a user can cause derives from :class:`SapgoError`; the command line
turns it into one line on standard error and exit status 2.
"""

from __future__ import annotations


class SapgoError(Exception):
    """Base class of the errors sapgo reports to its users."""


class InputError(SapgoError, ValueError):
    """Bad input: names the file, line and field and says what was expected.

    Parameters
    ----------
    message : str
        What is wrong and what was expected.
    file, line, field : optional
        Where the problem is. ``line`` counts from 1 as an editor does (the
        header of a CSV table is line 1).
    """

    def __init__(self, message: str, *, file: str | None = None,
                 line: int | None = None, field: str | None = None) -> None:
        self.file = file
        self.line = line
        self.field = field
        self.reason = message
        where = []
        if file is not None:
            where.append(str(file) + (f":{line}" if line is not None else ""))
        elif line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field '{field}'")
        super().__init__(": ".join([", ".join(where), message]) if where else message)


class RankDeficiencyError(SapgoError):
    """The normal equations are singular: some parameter combinations are not
    determined by the observations (a datum defect or a missing observation).

    Attributes
    ----------
    null_space : list of list of (str, float)
        One entry per undetermined direction: the parameters that take part in
        it, with their components, largest first, normalised to a largest
        magnitude of 1. Components are in equilibrated coordinates (each
        parameter scaled by the norm of its Jacobian column), so parameters of
        different units compare; components below 0.1 are left out.
    """

    def __init__(self, message: str, null_space: list[list[tuple[str, float]]]) -> None:
        super().__init__(message)
        self.null_space = null_space


class DatumError(RankDeficiencyError):
    """A rank defect of a photogrammetric block, explained.

    Raised by :func:`sapgo.bundle.adjust` in place of the engine's
    :class:`RankDeficiencyError`: each undetermined direction is projected
    onto the seven similarity transformations of the whole block (three
    translations, three rotations, scale), so that a missing datum is named as
    such; the directions that are not a change of datum are named by the
    parameters they move.

    Attributes
    ----------
    free : list of str
        The free datum directions in words, e.g. ``"translation X"``,
        ``"rotation about the line through points 3 and 7"``, ``"scale"``.
    undetermined : list of str
        Other undetermined directions, by the photos, points and cameras they
        involve, e.g. ``"point 17 (X, Y, Z; seen on 1 photo)"``.
    null_space : list
        As in :class:`RankDeficiencyError`, from the engine.
    """

    def __init__(self, message: str, null_space: list, free: list[str], undetermined: list[str]) -> None:
        super().__init__(message, null_space)
        self.free = free
        self.undetermined = undetermined


class NumericalError(SapgoError):
    """The adjustment produced values, σ or σ0 that are not finite numbers
    (overflow from input of absurd size); no result is returned."""
