"""Writing files so that a failure loses nothing: a file is written beside its destination and
renamed over it only once complete (a reader sees the old file or the new one, never half of
one), and a failed write (a full disk, a read-only folder) raises :class:`WriteError` naming the
file and the cause, with the old file, if any, untouched."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from jaxcal.errors import JaxcalError


def _umask() -> int:
    mask = os.umask(0)  # the only way to read it; read once, at import (one thread then)
    os.umask(mask)
    return mask


_UMASK = _umask()


class WriteError(JaxcalError, OSError):
    """A file could not be written (full disk, no permission, ...). Nothing it replaces is lost."""


def describe(exc: OSError) -> str:
    """An OSError's cause in words (with a hint where one helps)."""
    what = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        what += " (the disk is full: free some space)"
    return what


@contextlib.contextmanager
def atomic_write(path, what: str = "file") -> Iterator[BinaryIO]:
    """``with atomic_write(path) as f: f.write(...)``: ``f`` is a temporary file in ``path``'s
    folder, flushed to disk and renamed to ``path`` when the block ends without an error. An
    OSError inside the block or while finishing raises :class:`WriteError`; the temporary file
    is removed and ``path`` keeps what it held."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise WriteError(f"cannot write the {what} {path}: {describe(exc)}") from exc
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # as open() would make it (mkstemp's is 0600)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if not isinstance(exc, OSError):
            raise
        kept = "it keeps what it held" if path.exists() else "nothing was written there"
        raise WriteError(f"cannot write the {what} {path}: {describe(exc)}; {kept}") from exc
