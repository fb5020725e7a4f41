"""Atomic file writing: results are never left half-written.

The data go to a temporary file in the destination's folder, are flushed and fsynced,
then renamed over the destination (atomic on POSIX), and the folder is fsynced so the
rename survives a power cut. The temporary file is removed on any exception, including an
interrupt (Ctrl-C, and SIGTERM, which the CLI turns into an exit that unwinds). A process
killed outright (SIGKILL, a power cut) cannot clean up: its temporary file is named
``.NAME.PID.XXXX.tmp`` and the next write of the same destination removes the ones whose
process is gone.
"""

from __future__ import annotations

import glob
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # someone else's process, or not a pid: leave its file alone
    return True


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporary files of writes of ``path`` whose process no longer runs (left
    by a SIGKILL or a power cut); returns what was removed."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    removed = []
    for tmp in folder.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = tmp.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def atomic_write_bytes(path: str | Path, data: bytes,
                       error: type[ViscalError] = ViscalError) -> None:
    """Replace ``path`` with ``data`` atomically; an OSError becomes ``error`` naming the file."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        remove_stale_temporaries(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                                   dir=folder)
        try:
            with os.fdopen(fd, "wb") as fh:
                os.chmod(tmp, _mode_for(path))
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:  # OSError, an interrupt, SystemExit from SIGTERM: no stray file
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
    except OSError as exc:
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
