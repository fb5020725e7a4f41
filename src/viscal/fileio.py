"""Atomic file writing: results are never left half-written.

The data go to a temporary file in the destination's folder, are flushed and fsynced,
then renamed over the destination (atomic on POSIX), and the folder is fsynced so the
rename survives a power cut. The temporary file is removed on any exception, including an
interrupt (Ctrl-C, and SIGTERM, which the CLI turns into an exit that unwinds). A process
killed outright (SIGKILL, a power cut) cannot clean up: its temporary file is named
``.NAME.PID.XXXX.tmp`` and the next write of the same destination removes the ones whose
process is gone.

What is at the destination decides how it is written (:func:`atomic_write_bytes`):

* nothing, or a regular file: the atomic replacement above;
* a symbolic link: the file it points to is replaced atomically (the link stays a link,
  pointing at the new data) -- a rename over the link itself would turn it into a file;
* a device (``/dev/null``, ``/dev/full``), a FIFO, a terminal, or a path under ``/dev``
  or ``/proc`` (``/dev/stdout``): written directly (appended), never replaced (a FIFO without a reader is refused rather than waited for; a device that
  refuses the data, e.g. ``/dev/full``, is an error naming it);
* a folder or a socket: refused, nothing written.
"""

from __future__ import annotations

import errno
import glob
import os
import stat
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


def kind_of(path: str | Path) -> str | None:
    """What ``path`` (symlinks followed) is when it exists and is not a regular file -- "a
    folder", "a FIFO (named pipe)", "a device", "a socket" -- else None (a regular file,
    or nothing there)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _is_stream(path: Path) -> bool:
    """``/dev/stdout``, ``/proc/self/fd/1`` and the like: a link to an open file of a
    process, which a rename would replace (the shell's redirect target, or the link)."""
    text = os.path.abspath(path)
    return text.startswith(("/dev/", "/proc/")) and os.path.lexists(path)


def read_input(path: str | Path, error: type[ViscalError] = ViscalError,
               what: str = "file", limit: int | None = None) -> bytes:
    """The bytes of the input file ``path`` (at most ``limit``; the caller checks for more).
    A folder or socket is refused, and so is a FIFO made with mkfifo -- it would block
    until some writer came -- while ``/dev/stdin`` and ``/dev/fd/N`` (a pipe the user
    gave, process substitution) are read; errors are ``error`` naming the file."""
    p = str(path)
    kind = kind_of(p)
    if kind in ("a folder", "a socket", "not a regular file") or (
            kind == "a FIFO (named pipe)" and not _is_stream(Path(p))):
        raise error(f"cannot read {what}: is {kind}, not a file", path=p)
    try:
        with open(p, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError:
        raise error(f"cannot read {what}: not found", path=p) from None
    except OSError as exc:
        raise error(f"cannot read {what}: {exc.strerror or exc}", path=p) from None


def _write_special(path: Path, data: bytes, kind: str) -> None:
    """Write ``data`` straight into a device, FIFO or stream (never replace it)."""
    if kind in ("a folder", "a socket", "not a regular file"):
        raise OSError(errno.EISDIR if kind == "a folder" else errno.EINVAL,
                      f"is {kind}, not a file to write")
    # O_APPEND: /dev/stdout redirected to a file continues it instead of overwriting
    flags = os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOCTTY", 0)
    if kind.startswith("a FIFO"):
        flags |= os.O_NONBLOCK  # no reader: ENXIO at once instead of blocking
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise OSError(exc.errno, "is a FIFO (named pipe) that nobody reads") from None
        raise
    try:
        if kind.startswith("a FIFO"):
            os.set_blocking(fd, True)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)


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
    shown = path = Path(path)
    tmp = None
    try:
        kind = kind_of(path)
        if kind is None and _is_stream(path):
            kind = "a stream"
        if kind is not None:  # a device, FIFO, folder: written into or refused, never replaced
            _write_special(path, data, kind)
            return
        if path.is_symlink():  # replace the file the link points to; the link stays
            path = Path(os.path.realpath(path))
        folder = path.parent if str(path.parent) else Path(".")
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
        raise error(f"cannot write: {exc.strerror or exc}", path=str(shown)) from None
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
