"""Helpers of the faults family (tests/faults/, one file per input surface): run the real
command line in this process and check that bad input is refused the way every viscal
command refuses it -- exit code 2, ONE line on stderr naming the file, line and field,
no traceback -- and that nothing was written or the previous file is untouched."""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from viscal.cli import main

VISCAL = str(Path(sys.executable).with_name("viscal"))
MAX_LINE = 800  # characters: a message is one line (path + 500-character detail), never 100 KB


def run(capsys, *argv) -> tuple[int, str, str]:
    """``viscal ARGV`` in this process: (exit code, stdout, stderr). An exception that is
    not a ViscalError propagates: a traceback fails the test."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, *argv, words=()) -> str:
    """Run ``viscal ARGV``; assert exit 2 and one line on stderr holding every one of
    ``words``; returns that line."""
    code, out, err = run(capsys, *argv)
    return check_refusal(code, err, words, argv)


def check_refusal(code: int, err: str, words, argv=()) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (argv, code, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    assert len(lines) == 1, (argv, err[-2000:])
    line = lines[0]
    assert len(line) <= MAX_LINE, (argv, len(line), line[:300])
    assert ": error: " in line, line
    for w in words:
        assert w in line, (w, line)
    return line


def run_sub(*argv, timeout: float = 120, env=None) -> subprocess.CompletedProcess:
    """The installed command in a subprocess (what may block or grow: a FIFO, a bound)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), **(env or {})}
    return subprocess.run([VISCAL, *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout, env=env)


def digest(path: Path) -> str | None:
    """What a file holds (None: nothing there), to check it was left untouched."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


def device(folder: Path, name: str, minor: int) -> Path:
    """A character device node in ``folder`` (a clone of /dev/null, minor 3, or /dev/full,
    minor 7): never the system's own, so a regression cannot replace them. Needs root."""
    if os.geteuid() != 0:
        pytest.skip("creating a device node needs root")
    p = folder / name
    os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, minor))
    return p


def is_char_device(path: Path) -> bool:
    return stat.S_ISCHR(os.lstat(path).st_mode)


def listing(folder: Path) -> set[str]:
    return {p.name for p in Path(folder).iterdir()}
