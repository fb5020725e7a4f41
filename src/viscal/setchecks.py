"""The checks of a calibration set's contents (names, shapes, values, metadata), shared by
reading, writing and the per-sample writer; the format itself is :mod:`viscal.dataset`'s."""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING

import numpy as np

from viscal.errors import DataError
from viscal.sessions import SESSION_CHARS, SESSION_COLUMN, SESSION_MAX
from viscal.sessions import check_labels as _check_sessions

if TYPE_CHECKING:
    from viscal.dataset import CalibrationSet

SCHEMA_KEY = "viscal-calibration-set"
SCHEMA_VERSION = "1"
UNITS = "m, rad"
FIXED_COLUMNS = ("x", "y", "z", "valid", "reason", "stamp", "source")
MAX_ANGLE = 2 * math.pi + 0.01  # rad; anything larger is taken to be degrees
FLANGE_LENGTHS = ("flange.x", "flange.y", "flange.z")  # pose-only joint columns in m
MAX_LENGTH = 20.0  # m; a fixture centre further from the eye is taken to be millimetres

_WRITER_KEYS = (SCHEMA_KEY, "units", "quality")  # metadata that viscal derives itself
_META_LINE = re.compile(r"#\s*([A-Za-z_][\w.\-]*)\s*:(.*)\Z")
_META_KEY = re.compile(r"[A-Za-z_][\w.\-]*\Z")
_BAD_NAME = re.compile(r'[,"\r\n\0]|\A#|\A\s|\s\Z')
_LINE_BREAK = re.compile(r"[\r\n\0]")
_BOOLS = {"1": True, "0": False, "true": True, "false": False}
TARGET_COLUMN = "target"  # optional: which target (fixture name) a sample measures; '' = primary
_TARGET = re.compile(f"[{SESSION_CHARS}]{{0,{SESSION_MAX}}}\\Z")
_RESERVED = (*FIXED_COLUMNS, SESSION_COLUMN, TARGET_COLUMN)  # no joint or quality column name


def _check_names(joint_names, quality_names, path) -> None:
    if not joint_names:
        raise DataError("a calibration set needs at least one joint column", path=path)
    seen = set(_RESERVED)
    for name in [*joint_names, *quality_names]:
        if not isinstance(name, str) or not name or _BAD_NAME.search(name):
            raise DataError(f"bad column name {name!r}: names must not be empty, start "
                            f"with '#' or a space, end with a space, or contain a comma, "
                            f"double quote or line break", path=path)
        if name in seen:
            raise DataError(f"column name {name!r} is used twice or is a fixed column "
                            f"({', '.join(_RESERVED)})", path=path)
        seen.add(name)


def _check_form(cs: CalibrationSet) -> None:
    """Names, shapes, dtypes and text fields that a file can represent."""
    _check_names(cs.joint_names, list(cs.quality), cs.path)
    n = len(cs.measured)
    shapes = {"joints": (cs.joints, (n, len(cs.joint_names))),
              "measured": (cs.measured, (n, 3)), "valid": (cs.valid, (n,)),
              "stamp": (cs.stamp, (n,)),
              **{f"quality {k!r}": (v, (n,)) for k, v in cs.quality.items()}}
    for what, (array, shape) in shapes.items():
        if np.shape(array) != shape:
            raise DataError(f"{what} has shape {np.shape(array)}, expected {shape}",
                            path=cs.path)
    for what, texts in (("reason", cs.reason), ("source", cs.source)):
        if len(texts) != n:
            raise DataError(f"{what} has {len(texts)} entries, expected {n}", path=cs.path)
        for i, s in enumerate(texts):
            if not isinstance(s, str) or _LINE_BREAK.search(s):
                raise DataError(f"sample {i}: {what} must be text without line breaks, "
                                f"not {s!r}", path=cs.path, column=what)
    if cs.sessions is not None:
        if np.shape(cs.sessions) != (n,):
            raise DataError(f"sessions has shape {np.shape(cs.sessions)}, expected {(n,)}",
                            path=cs.path, column=SESSION_COLUMN)
        _check_sessions(cs.sessions, cs.path)
    if cs.targets is not None:
        if np.shape(cs.targets) != (n,):
            raise DataError(f"targets has shape {np.shape(cs.targets)}, expected {(n,)}",
                            path=cs.path, column=TARGET_COLUMN)
        check_targets(cs.targets, cs.path)


def check_targets(labels, path, lines=None, offset: int = 0) -> None:
    """Every target name is empty (the primary target) or 1 to SESSION_MAX characters of
    SESSION_CHARS; the first bad one is a DataError naming its line (or sample)."""
    bad = {x for x in set(labels) if not isinstance(x, str) or not _TARGET.match(x)}
    if not bad:
        return
    i = next(i for i, x in enumerate(labels) if x in bad)
    message = f"target name {labels[i]!r} must be up to {SESSION_MAX} characters of {SESSION_CHARS}"
    if lines is None:
        raise DataError(f"sample {offset + i}: {message}", path=path, column=TARGET_COLUMN)
    raise DataError(message, path=path, line=int(lines[i]), column=TARGET_COLUMN)


def _check_values(cs: CalibrationSet, lines=None, offset: int = 0) -> None:
    """Reject what would spoil a calibration: non-finite values in valid samples, angles
    in degrees, lengths in millimetres. ``lines`` gives each sample's file line."""
    def fail(i, column, message):
        if lines is None:
            raise DataError(f"sample {offset + i}: {message}", path=cs.path, column=column)
        raise DataError(message, path=cs.path, line=int(lines[i]), column=column)

    if any(k.startswith("cov_") for k in cs.quality):
        from viscal.covariance import from_quality, width_of
        if width_of(cs.quality):
            from_quality(cs.quality, width_of(cs.quality), cs.valid, cs.path, lines)
    block = np.column_stack([cs.joints, cs.measured])
    names = [*cs.joint_names, "x", "y", "z"]
    bad = ~np.isfinite(block) & cs.valid[:, None]
    if bad.any():
        i, j = np.argwhere(bad)[0]
        fail(i, names[j], f"value {float(block[i, j])!r} in a valid sample; valid samples "
                          f"need finite values")
    # a pose-only robot's flange position columns are lengths (docs/poses.md)
    length = np.array([n in FLANGE_LENGTHS for n in cs.joint_names], dtype=bool)
    bad = np.isfinite(cs.joints) & (np.abs(cs.joints) > MAX_LENGTH) & length
    if bad.any():
        i, j = np.argwhere(bad)[0]
        fail(i, names[j], f"flange position {float(cs.joints[i, j])!r} looks like millimetres; "
                          f"viscal files are in metres")
    bad = np.isfinite(cs.joints) & (np.abs(cs.joints) > MAX_ANGLE) & ~length
    if bad.any():
        i, j = np.argwhere(bad)[0]
        fail(i, names[j], f"angle {float(cs.joints[i, j])!r} looks like degrees; "
                          f"viscal files are in radians")
    bad = np.isfinite(cs.measured) & (np.abs(cs.measured) > MAX_LENGTH)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        fail(i, "xyz"[j], f"{float(cs.measured[i, j])!r} looks like millimetres; "
                          f"viscal files are in metres")


def _check_meta(meta: dict[str, str], path) -> None:
    """Metadata that write_set can write and read back unchanged."""
    for key, value in meta.items():
        if key in _WRITER_KEYS:
            raise DataError(f"metadata key {key!r} is written by viscal itself; "
                            f"remove it from meta", path=path)
        if not _META_KEY.match(key):
            raise DataError(f"bad metadata key {key!r}: use letters, digits, '_', '.', '-'",
                            path=path)
        if _LINE_BREAK.search(value) or value != value.strip():
            raise DataError(f"metadata {key!r}: value {value!r} must be one line without "
                            f"surrounding spaces", path=path)
    if "robot" not in meta:
        raise DataError("meta has no 'robot': name the robot model (name or path) whose "
                        "joints these are", path=path)
