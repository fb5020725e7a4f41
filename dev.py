#!/usr/bin/env python3
"""Set up viscal in a local virtual environment and run a job; needs only Python 3.11+.

    python3 dev.py demo [ARGS...]   set up (with the report extra), then run the simulated
                                    Robonaut demo, HTML reports included
    python3 dev.py test [ARGS...]   set up (with test extras), then run the test suite's
                                    first tier on every core (-n auto, -m "not slow");
                                    `python3 dev.py test -m slow` runs the second tier
    python3 dev.py viscal ARGS...   set up (with the report extra), then run any viscal command

The environment lives in .venv/ next to this file and is re-installed only when
pyproject.toml changes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
# what each job installs: the demo writes HTML reports (matplotlib, the report extra), so its
# set-up installs them -- a fresh clone's main job must not skip part of its own output
EXTRAS = {"demo": "report", "viscal": "report", "test": "test"}
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")


def _setup(extras: str) -> None:
    if sys.version_info < (3, 11):
        sys.exit(f"viscal needs Python 3.11 or newer; this is {sys.version.split()[0]}")
    if not PY.exists():
        print("dev.py: creating .venv ...", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    stamp = VENV / f".installed-{extras or 'base'}"
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if stamp.exists() and stamp.read_text() == digest:
        return
    print(f"dev.py: installing viscal{'[' + extras + ']' if extras else ''} into .venv ...", flush=True)
    target = f".[{extras}]" if extras else "."
    subprocess.run([str(PY), "-m", "pip", "install", "--disable-pip-version-check", "-q",
                    "-e", target], cwd=ROOT, check=True)
    stamp.write_text(digest)


def _test_defaults(args: list[str]) -> list[str]:
    """What ``dev.py test`` adds unless ARGS say otherwise: one pytest-xdist worker per core
    (``-n auto``; not with ``-n``, ``--numprocesses`` or ``-p no:xdist``) and the first tier
    (``-m "not slow"``; not with a ``-m`` of ARGS): a newcomer's command that takes minutes.
    The second tier (``-m slow``, the slowest end-to-end cases) is .ci/run's second step."""
    out = []
    if not any(a in ("-n", "--numprocesses", "no:xdist") or a.startswith(("-n", "--numprocesses="))
               for a in args):
        out += ["-n", "auto"]
    if not any(a == "-m" or a.startswith("-m") for a in args):
        out += ["-m", "not slow"]
    return out


def main(argv: list[str]) -> int:
    if not argv or argv[0] in {"-h", "--help"}:
        print(__doc__)
        return 0
    job, rest = argv[0], argv[1:]
    if job not in EXTRAS:
        print(f"dev.py: unknown job {job!r} (demo, test, viscal)", file=sys.stderr)
        return 2
    _setup(EXTRAS[job])
    if job == "demo":
        cmd = [str(BIN / "viscal"), "demo", *rest]
    elif job == "test":
        cmd = [str(PY), "-m", "pytest", *_test_defaults(rest), *rest]
    else:
        cmd = [str(BIN / "viscal"), *rest]
    return subprocess.run(cmd, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
