"""Atomic output sets: a command's results appear all together or not at all.

Every output file is first written, flushed and synced into a *staging
directory* on the same file system as its target; only then is the set put
in place. A target directory that does not exist yet (a fresh ``--out DIR``)
is put in place by one rename of its staging directory; files that go into an
existing directory are renamed one by one, with the old files kept as hard
links until every rename has succeeded, so that a failed rename restores the
previous set. SIGINT and SIGTERM are held while the set is put in place and
delivered right after, so an interrupted command leaves either the previous
complete set or the new one — and no temporary file.
"""

from __future__ import annotations

import contextvars
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Mapping

_STAGE_PREFIX = ".sapgo-stage-"

#: Targets put in place by the last :func:`write_outputs` of this context, so
#: that an interruption right after can say that the output was written.
_committed: contextvars.ContextVar[tuple[Path, ...]] = contextvars.ContextVar("sapgo_committed", default=())


class OutputError(OSError):
    """An output could not be written; ``filename`` is the target the user named
    (never a temporary file)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def held_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the duration of the block; one that
    arrives meanwhile is delivered when the block ends. Outside the main
    thread (where Python runs no signal handler) this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    sigs = [s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None]
    previous = {}
    for s in sigs:
        previous[s] = signal.getsignal(s)
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s in sigs:
            signal.signal(s, previous[s])
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


def committed() -> tuple[Path, ...]:
    """The targets the last :func:`write_outputs` of this context put in place."""
    return _committed.get()


def reset_committed() -> None:
    _committed.set(())


def _missing_top(directory: Path) -> Path | None:
    """The highest ancestor of ``directory`` (itself included) that does not
    exist, or None if it exists."""
    top = None
    d = directory
    while not d.exists():
        top = d
        if d.parent == d:
            break
        d = d.parent
    return top


def write_outputs(files: Mapping[str | os.PathLike, str | bytes]) -> list[Path]:
    """Write a set of files so that the set appears complete or not at all.

    Parameters
    ----------
    files : mapping of path to text (str, written as UTF-8) or bytes (e.g. PNG)

    Returns
    -------
    list of Path written, in the order given

    Raises
    ------
    OutputError
        A target cannot be written; ``filename`` names the target. Nothing of
        the set is in place and no temporary file remains. Any other exception
        (an encoding error, KeyboardInterrupt) likewise leaves nothing behind.
    """
    umask = _umask()
    targets = [Path(t).absolute() for t in files]
    texts = list(files.values())
    # Plan: targets under a directory that does not exist yet are staged as
    # that whole new tree; the others in a staging directory inside their
    # existing directory (the same file system, so renames are atomic).
    new_trees: dict[Path, Path] = {}        # top missing directory → its stage
    stages: dict[Path, Path] = {}           # existing directory → its stage
    staged: list[tuple[Path, Path]] = []    # (staged file, target)
    try:
        for target, text in zip(targets, texts):
            if target.exists() and target.is_dir():
                raise OutputError(21, "Is a directory", str(target))
            top = _missing_top(target.parent)
            try:
                if top is not None:
                    if top not in new_trees:
                        new_trees[top] = Path(tempfile.mkdtemp(prefix=f".{top.name}{_STAGE_PREFIX}",
                                                               dir=top.parent))
                    tmp = new_trees[top] / target.relative_to(top)
                    tmp.parent.mkdir(parents=True, exist_ok=True)
                else:
                    d = target.parent
                    if d not in stages:
                        stages[d] = Path(tempfile.mkdtemp(prefix=_STAGE_PREFIX, dir=d))
                    tmp = stages[d] / target.name
                binary = isinstance(text, (bytes, bytearray))
                with open(tmp, "wb") if binary else open(tmp, "w", encoding="utf-8", newline="") as fh:
                    fh.write(text)
                    fh.flush()
                    os.fsync(fh.fileno())
                # Results are ordinary files (mkdtemp's 0700 must not stick).
                os.chmod(tmp, 0o666 & ~umask)
            except OSError as exc:
                raise OutputError(exc.errno, exc.strerror or str(exc), str(target)) from None
            staged.append((tmp, target))
        for stage in new_trees.values():
            for d in [stage, *(p for p in stage.rglob("*") if p.is_dir())]:
                os.chmod(d, 0o777 & ~umask)
    except BaseException:
        with held_signals():
            _remove(new_trees, stages)
        raise
    with held_signals():
        try:
            _commit(staged, new_trees, stages)
        finally:
            _remove(new_trees, stages)
    return targets


def _remove(new_trees: dict[Path, Path], stages: dict[Path, Path]) -> None:
    for stage in [*new_trees.values(), *stages.values()]:
        shutil.rmtree(stage, ignore_errors=True)


def _commit(staged: list[tuple[Path, Path]], new_trees: dict[Path, Path], stages: dict[Path, Path]) -> None:
    """Put the staged set in place, or restore what was there (runs with signals held)."""
    done: list[tuple[str, Path, Path | None]] = []   # (kind, target, backup)
    try:
        for top, stage in new_trees.items():
            os.rename(stage, top)
            done.append(("tree", top, None))
        for i, (tmp, target) in enumerate(staged):
            if target.parent not in stages:
                continue
            backup = None
            if target.exists():
                backup = tmp.with_name(f".old{i}")
                try:
                    os.link(target, backup)
                except OSError:
                    backup = None       # no hard links here: the old file cannot be restored
            try:
                os.replace(tmp, target)
            except OSError as exc:
                raise OutputError(exc.errno, exc.strerror or str(exc), str(target)) from None
            done.append(("file", target, backup))
    except BaseException:
        for kind, target, backup in reversed(done):
            if kind == "tree":
                shutil.rmtree(target, ignore_errors=True)
            elif backup is not None:
                os.replace(backup, target)
            else:
                target.unlink(missing_ok=True)
        raise
    _committed.set(tuple(t for _, t in staged))


def deliver(report: str, json_text: str, tables: Mapping[str, str | bytes], *, out: str | os.PathLike | None,
            json_path: str | os.PathLike | None, quiet: bool) -> int:
    """What every command does at its end: write the ``tables`` into the
    directory ``out`` and the JSON to ``json_path`` — all atomically, or none
    (an unwritable place, or a target that is one of the command's own
    inputs, is a :class:`sapgo.errors.SapgoError`) — then print the report
    unless ``quiet``. Returns the exit status 0."""
    import sys

    from ..errors import SapgoError
    from .files import inputs_read
    files: dict[Path, str | bytes] = {}
    for option, value in (("--out", out), ("--json", json_path)):
        if value is not None and (str(value) == "" or "\x00" in str(value)):
            raise SapgoError(f"{option} {str(value)!r}: not a usable path (empty, or with a NUL byte)")
    if out:
        if Path(out).exists() and not Path(out).is_dir():
            raise SapgoError(f"cannot write into {out}: it is a file, not a directory (--out names a directory)")
        files.update({Path(out) / name: text for name, text in tables.items()})
    if json_path:
        if out and Path(json_path).absolute() in {p.absolute() for p in files}:
            raise SapgoError(f"--json {json_path} is also one of the --out tables; name another file")
        files[Path(json_path)] = json_text
    inputs = inputs_read()
    for target in files:
        if target.resolve() in inputs:
            raise SapgoError(f"refusing to write {target}: it is an input of this run (choose another --out/--json)")
    if files:
        try:
            write_outputs(files)
        except OSError as exc:
            where = exc.filename if exc.filename is not None else ", ".join(map(str, files))
            raise SapgoError(f"cannot write {where}: {exc.strerror or exc}") from None
    if not quiet:
        sys.stdout.write(report)
    return 0
