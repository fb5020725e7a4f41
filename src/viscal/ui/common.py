"""What the web pages' sessions share (the sphere's :mod:`viscal.ui.session` and the
board's :mod:`viscal.ui.boardsession`): the conflict error, the locked robot proxy, the
background job's state, JSON-safe numbers and the backup of a set started afresh."""

from __future__ import annotations

import math
import os
import tempfile
import threading
import time
from dataclasses import dataclass

import numpy as np

from viscal.capture.driver import RobotDriver
from viscal.errors import DataError, ViscalError


class ConflictError(ViscalError):
    """The request cannot be done now (a job is running, no set is open, ...)."""


class _Locked:
    """A driver proxy that takes the session's robot lock around every call."""

    def __init__(self, driver: RobotDriver, lock: threading.RLock):
        object.__setattr__(self, "_driver", driver)
        object.__setattr__(self, "_lock", lock)

    def __setattr__(self, name, value):  # e.g. collect() setting the simulator's target
        with self._lock:
            setattr(self._driver, name, value)

    def __getattr__(self, name):
        attr = getattr(self._driver, name)
        if not callable(attr):
            return attr

        def call(*a, **kw):
            with self._lock:
                return attr(*a, **kw)
        return call


class SetFile:
    """What both sessions (sphere and board) keep of their calibration set: the file
    (``data``, refused when the server has none) and a version that every change bumps
    (the pages' caches follow it)."""

    def _need_data(self) -> str:
        if not self.data:
            raise ConflictError("no calibration set: start the server with --data SET.csv")
        return self.data

    def _changed(self) -> None:
        self.set_version += 1
        self._set_cache = None


@dataclass
class Job:
    kind: str = ""
    running: bool = False
    done: int = 0
    total: int = 0
    valid: int = 0
    mean_error: float = float("nan")   # m, against the previous calibration
    message: str = ""
    error: str = ""
    started: float = 0.0
    finished: float = 0.0

    def as_dict(self) -> dict:
        d = dict(vars(self))
        d["mean_error"] = _num(self.mean_error)
        return d


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(p) -> list | None:
    p = np.asarray(p, dtype=float)
    return [float(v) for v in p] if np.all(np.isfinite(p)) else None


def _backup(path: str) -> str:
    """Move the set at ``path`` aside under a new unique name in its folder
    (``SET.csv.<time>.<random>.bak``) and return that name."""
    folder, name = os.path.split(os.path.abspath(path))
    backup = None
    try:
        fd, backup = tempfile.mkstemp(prefix=f"{name}.{time.strftime('%Y%m%d-%H%M%S')}.",
                                      suffix=".bak", dir=folder)
        os.close(fd)
        os.replace(path, backup)
    except OSError as exc:
        if backup is not None and os.path.exists(backup) and os.path.exists(path):
            os.unlink(backup)  # the empty placeholder; the set itself did not move
        raise DataError(f"cannot keep the previous set: {exc.strerror or exc}", path=path) from None
    return backup
