"""Writing a calibration set one sample at a time, as capture produces it.

:class:`SetWriter` appends each sample and fsyncs it before returning, so a collection
killed at any moment keeps every sample it reported; on resume it validates the file and
drops a partial last line. The file format and its checks are :mod:`viscal.dataset`'s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

import numpy as np

from viscal.dataset import (SESSION_COLUMN, TARGET_COLUMN, CalibrationSet, _assemble,
                            _check_form, _check_meta, _check_values, _columns, _decode, _parse,
                            _read_bytes, _rows_text, check_session_label, check_targets,
                            write_set)
from viscal.errors import DataError
from viscal.fileio import atomic_write_bytes


class SetWriter:
    """Append samples to a set file one at a time, as capture produces them.

    Every sample is on disk (flushed and fsynced) when :meth:`append` returns, so a
    capture killed at any time loses at most the sample being written. A new file gets
    its header atomically. ``resume=True`` continues an existing file (or starts a
    missing one): its header must have the same columns and robot, its rows are
    validated, and a partial last line left by a killed writer is dropped (the file is
    rewritten atomically without it). The file's own metadata is kept. ``len(writer)``
    counts the samples in the file.

    Session labels: every appended row gets :attr:`session`, which is ``session`` if
    given, else (resuming a file with a session column) the label of the file's last
    row, else ``default_session``; None means no session column. A file started without
    a session column is continued without one (an explicit ``session`` is then an error).

    Target: with ``target`` (a fixture name of a model with several arms) every row names
    the target it measures in a ``target`` column; resuming such a file without one
    continues its last row's target.
    """

    def __init__(self, path, joint_names, meta, quality_names=(), resume=False,
                 session: str | None = None, default_session: str | None = None,
                 target: str | None = None):
        self.path = os.fspath(path)
        if target is not None:
            check_targets([target], self.path)
        self.target = target
        self.joint_names = list(joint_names)
        self.quality_names = list(quality_names)
        for label, what in ((session, "session"), (default_session, "default session")):
            if label is not None:
                check_session_label(label, what, self.path)
        self.session = session if session is not None else default_session
        self._explicit = session is not None
        empty = CalibrationSet.from_arrays(
            self.joint_names, np.empty((0, len(self.joint_names))), np.empty((0, 3)),
            quality={q: [] for q in self.quality_names}, meta=meta, path=self.path,
            sessions=None if self.session is None else [],
            targets=None if self.target is None else [])
        _check_meta(empty.meta, self.path)
        self.meta = empty.meta
        exists = os.path.lexists(self.path)
        data = _read_bytes(self.path) if resume and exists else b""
        if data.strip():
            self._resume(data)
        elif exists and not resume:
            raise DataError("file exists; pass resume=True to continue it", path=self.path)
        else:
            write_set(self.path, empty)
            self._n = 0
        try:
            self._file = open(self.path, "a", encoding="utf-8", newline="")
        except OSError as exc:
            raise DataError(f"cannot append: {exc.strerror or exc}", path=self.path) from exc

    def _resume(self, data: bytes) -> None:
        """Validate the existing file, then drop a partial last line (no line end)."""
        end = data.rfind(b"\n") + 1
        cs, columns, header_line = _parse(_decode(data[:end], self.path), self.path,
                                          self.joint_names)
        labelled = SESSION_COLUMN in columns
        targeted = TARGET_COLUMN in columns
        expected = _columns(self.joint_names, self.quality_names, labelled, targeted)
        if columns != expected:
            raise DataError(f"header {columns} does not match this capture's columns "
                            f"{expected}", path=self.path, line=header_line)
        if not labelled and self._explicit:
            raise DataError(f"the file has no {SESSION_COLUMN!r} column (it was started "
                            f"without session labels): resume it without a session label, "
                            f"or capture into a new file", path=self.path, line=header_line)
        if self.target is not None and not targeted:
            raise DataError(f"the file has no {TARGET_COLUMN!r} column: resume it without a "
                            "target, or capture into a new file", path=self.path, line=header_line)
        if targeted and self.target is None:
            self.target = str(cs.targets[-1]) if len(cs) else ""
        if not labelled:
            self.session = None
        elif not self._explicit and len(cs):
            self.session = str(cs.sessions[-1])
        elif self.session is None:
            raise DataError(f"the file has a {SESSION_COLUMN!r} column but no rows to "
                            f"continue the label of: give a session label", path=self.path,
                            line=header_line)
        if cs.meta.get("robot", self.meta["robot"]) != self.meta["robot"]:
            raise DataError(f"file is for robot {cs.meta['robot']!r}, this capture for "
                            f"{self.meta['robot']!r}", path=self.path)
        if data[end:]:
            atomic_write_bytes(self.path, data[:end], DataError)
        self.meta = cs.meta
        self._n = len(cs)

    def __len__(self) -> int:
        return self._n

    def append(self, joints, measured, valid=True, reason="", stamp=math.nan, source="",
               quality: dict | None = None) -> None:
        """Validate one sample and write it durably.

        ``joints``: {name: angle} with exactly the writer's joints, or a sequence in
        ``joint_names`` order (rad). ``measured``: (x, y, z) in the eye frame (m), or
        None for a sample without a measurement (NaN). Quality values not given are NaN.
        """
        if isinstance(joints, Mapping):
            unknown = sorted(set(joints) - set(self.joint_names))
            missing = [n for n in self.joint_names if n not in joints]
            if unknown or missing:
                raise DataError(f"sample joints do not match the file: missing {missing}, "
                                f"unknown {unknown}", path=self.path)
            joints = [joints[n] for n in self.joint_names]
        quality = dict(quality or {})
        unknown = sorted(set(quality) - set(self.quality_names))
        if unknown:
            raise DataError(f"unknown quality fields {unknown}; the file has "
                            f"{self.quality_names}", path=self.path)
        if measured is None:
            measured = (math.nan,) * 3
        cs = _assemble(self.joint_names, [joints], [measured], valid=[valid], reason=[reason],
                       stamp=[stamp], source=[source],
                       quality={q: [quality.get(q, math.nan)] for q in self.quality_names},
                       meta=None, path=self.path,
                       sessions=None if self.session is None else [self.session],
                       targets=None if self.target is None else [self.target])
        _check_form(cs)
        _check_values(cs, offset=self._n)
        try:
            self._file.write(_rows_text(cs))
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise DataError(f"cannot append: {exc.strerror or exc}", path=self.path) from exc
        self._n += 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> SetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
