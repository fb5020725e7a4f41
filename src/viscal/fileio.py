"""Atomic file writing: results are never left half-written.

The data go to a temporary file in the destination's folder, are flushed and fsynced,
then renamed over the destination (atomic on POSIX), and the folder is fsynced so the
rename survives a power cut.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from viscal.errors import ViscalError


def _mode_for(path: Path) -> int:
    """The existing file's permissions, or what a newly created file gets (0666 & ~umask)."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def atomic_write_bytes(path: str | Path, data: bytes,
                       error: type[ViscalError] = ViscalError) -> None:
    """Replace ``path`` with ``data`` atomically; an OSError becomes ``error`` naming the file."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        os.chmod(tmp, _mode_for(path))
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise error(f"cannot write: {exc.strerror or exc}", path=str(path)) from None
    if os.name == "posix":
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def atomic_write_text(path: str | Path, text: str,
                      error: type[ViscalError] = ViscalError) -> None:
    """Replace ``path`` with ``text`` (UTF-8) atomically."""
    atomic_write_bytes(path, text.encode("utf-8"), error)
