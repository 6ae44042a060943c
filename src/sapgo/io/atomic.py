"""Atomic output: an interrupted run never leaves a half-written result."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Mapping


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_outputs(files: Mapping[str | os.PathLike, str | bytes]) -> list[Path]:
    """Write several text files so that each appears complete or not at all.

    Every file is first written to a temporary file in its own directory and
    flushed to disk; only when all are written are they renamed into place
    (``os.replace`` is atomic on POSIX and Windows). If anything fails before
    the renames, no target is touched; if a rename fails, the files this call
    had already put in place where none existed are removed again (a file
    that existed is left whole, old or new). No temporary file remains.

    Parameters
    ----------
    files : mapping of path to text (str, written as UTF-8) or bytes (e.g. PNG)

    Returns
    -------
    list of Path written
    """
    staged: list[tuple[Path, Path]] = []
    placed: list[Path] = []
    existed: set[Path] = set()
    try:
        for target, text in files.items():
            target = Path(target)
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            staged.append((Path(tmp), target))
            binary = isinstance(text, (bytes, bytearray))
            with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")) as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            # mkstemp creates 0600; results are ordinary files (umask applies).
            os.chmod(tmp, 0o666 & ~_umask())
        existed = {target for _, target in staged if target.exists()}
        for tmp, target in staged:
            os.replace(tmp, target)
            placed.append(target)
    except BaseException:
        # Take back what this call put in place where nothing was before, so a
        # failed run leaves no partial set of new files; drop every temporary.
        for target in placed:
            if target not in existed:
                target.unlink(missing_ok=True)
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    return [t for _, t in staged]


def deliver(report: str, json_text: str, tables: Mapping[str, str | bytes], *, out: str | os.PathLike | None,
            json_path: str | os.PathLike | None, quiet: bool) -> int:
    """What every command does at its end: write the ``tables`` into the
    directory ``out`` and the JSON to ``json_path`` — all atomically, or none
    (an unwritable place is a :class:`sapgo.errors.SapgoError`) — then print
    the report unless ``quiet``. Returns the exit status 0."""
    import sys

    from ..errors import SapgoError
    files: dict[Path, str | bytes] = {}
    if out:
        files.update({Path(out) / name: text for name, text in tables.items()})
    if json_path:
        files[Path(json_path)] = json_text
    if files:
        try:
            write_outputs(files)
        except OSError as exc:
            where = exc.filename if exc.filename is not None else ", ".join(map(str, files))
            raise SapgoError(f"cannot write {where}: {exc.strerror or exc}") from None
    if not quiet:
        sys.stdout.write(report)
    return 0
