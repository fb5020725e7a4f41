"""Typed errors of viscal.

Every error that bad input can cause is a :class:`ViscalError` (or a subclass) whose
message is one line naming where the problem is (file, line, column or field). The CLI
prints that line and exits with code 2; API users catch the type.
"""

from __future__ import annotations


class ViscalError(Exception):
    """Base class of every error caused by bad input or an impossible request."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 column: str | None = None):
        self.path = path
        self.line = line
        self.column = column
        self.detail = message
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        prefix = ":".join(where[:1]) + (", " + ", ".join(where[1:]) if len(where) > 1 else "")
        super().__init__(f"{prefix}: {message}" if prefix else message)


class DataError(ViscalError):
    """A calibration set (or other data file) is malformed or physically implausible."""


class ModelError(ViscalError):
    """A robot model file or built-in model name is invalid or unknown."""


class CalibrationError(ViscalError):
    """A calibration cannot be posed or solved (e.g. fewer equations than parameters)."""


class VisionError(ViscalError):
    """Camera, depth image or BallFinder input is invalid."""


class RobotError(ViscalError):
    """A robot refused a command (joint limit, speed limit), faulted, or stopped answering."""
