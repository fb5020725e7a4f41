"""Typed errors of viscal.

Every error that bad input can cause is a :class:`ViscalError` (or a subclass) whose
message is one line naming where the problem is (file, line, column or field). The CLI
prints that line and exits with code 2; API users catch the type.
"""

from __future__ import annotations

# The longest message detail shown whole: a quoted 100,000-character cell would otherwise
# fill the terminal; the middle of a longer one is cut (its head says what, its tail why).
MAX_DETAIL = 500


def one_line(text: str, limit: int = MAX_DETAIL) -> str:
    """``text`` on one line (line breaks shown as ``\\n``) and at most about ``limit``
    characters: the middle of a longer text is replaced by ``[... N characters ...]``."""
    text = str(text).replace("\r", "\\r").replace("\n", "\\n")
    if len(text) <= limit:
        return text
    head, tail = (2 * limit) // 3, limit // 4
    return f"{text[:head]} [... {len(text) - head - tail} characters ...] {text[-tail:]}"


class ViscalError(Exception):
    """Base class of every error caused by bad input or an impossible request."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 column: str | None = None):
        message = one_line(message)
        self.path = path
        self.line = line
        self.column = column
        self.detail = message
        where = []
        if path is not None:
            where.append(one_line(path, 200))
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {one_line(repr(column), 80)}")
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
