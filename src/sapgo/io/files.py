"""Reading input files: only regular files of bounded size, and a record of
what was read so that no output can overwrite an input."""

from __future__ import annotations

import contextvars
import os
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ..errors import InputError

#: Largest input file sapgo reads (bytes). Far above any real project table
#: (a 10⁶-observation CSV is ≈ 60 MB); it stops ``/dev/zero``-like sources.
MAX_INPUT_BYTES = 2 * 1024**3

_inputs: contextvars.ContextVar[set[Path] | None] = contextvars.ContextVar("sapgo_inputs", default=None)


@contextmanager
def recording_inputs() -> Iterator[set[Path]]:
    """Collect the resolved paths of every file :func:`read_input` reads
    within the block (the command line wraps each command in it)."""
    seen: set[Path] = set()
    token = _inputs.set(seen)
    try:
        yield seen
    finally:
        _inputs.reset(token)


def inputs_read() -> set[Path]:
    """The files read so far inside :func:`recording_inputs` (empty outside)."""
    seen = _inputs.get()
    return set(seen) if seen is not None else set()


def read_input(path: str | os.PathLike, what: str = "file") -> bytes:
    """The bytes of an input file.

    A missing or unreadable path, a directory, a FIFO, a device or a file
    larger than :data:`MAX_INPUT_BYTES` is an :class:`InputError` naming the
    path (reading a FIFO or ``/dev/zero`` would otherwise block or fill the
    memory). ``what`` words the error ("table", "project", ...).
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer must not wait for one.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", file=str(path)) from None
    except ValueError:   # a NUL byte in the name
        raise InputError(f"cannot read {what}: the file name contains a NUL byte", file=repr(str(path))) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"cannot read {what}: it is a directory", file=str(path))
        if not stat.S_ISREG(st.st_mode):
            kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if (
                stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)) else "not a regular file"
            raise InputError(f"cannot read {what}: it is {kind}; a regular file was expected", file=str(path))
        if st.st_size > MAX_INPUT_BYTES:
            raise InputError(f"cannot read {what}: {st.st_size} bytes is more than the limit of "
                             f"{MAX_INPUT_BYTES} bytes", file=str(path))
        chunks = []
        while True:
            try:
                chunk = os.read(fd, 1 << 22)
            except OSError as exc:
                raise InputError(f"cannot read {what}: {exc.strerror or exc}", file=str(path)) from None
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(fd)
    seen = _inputs.get()
    if seen is not None:
        seen.add(path.resolve())
    return b"".join(chunks)


def read_text_input(path: str | os.PathLike, what: str = "file", encoding: str = "utf-8") -> str:
    """:func:`read_input` decoded; a decoding error names the file, the line and the byte."""
    data = read_input(path, what)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise InputError(f"not {encoding.upper().replace('-SIG', '')} text (byte {data[exc.start]:#04x})",
                         file=str(path), line=data[:exc.start].count(b"\n") + 1) from None


def split_lines(text: str) -> list[str]:
    """Lines split at ``\\n`` (with ``\\r\\n`` and a lone ``\\r`` as line ends)
    only: unlike :meth:`str.splitlines`, bytes such as 0x85 or 0x0c in a
    Latin-1 file are text, not line breaks, so line numbers match an editor's."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
