"""The calibration set: samples of joint angles and measured fixture centres, and its file.

A *sample* is one robot pose: every joint angle (rad) and the centre of the spherical
fixture as the head camera measured it, in the eye (camera) frame (m). Capture writes
samples, calibration reads them; this module is the contract between the two.

On disk a set is a UTF-8 CSV file: ``# key: value`` metadata lines, a header row of
column names, one row per sample (see docs/calibration-set.md). Reading checks
everything that would otherwise silently spoil a calibration (degrees for radians,
millimetres for metres, NaN in a valid sample, a truncated last line) and reports it as
a :class:`~viscal.errors.DataError` naming the file, line and column. Writing is atomic
(:func:`write_set`) or append-and-fsync per sample (:class:`~viscal.setwriter.SetWriter`), so a
capture killed at any moment leaves every sample it reported as written on disk.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass

import numpy as np

from viscal.errors import DataError, ViscalError
from viscal.fileio import atomic_write_bytes
from viscal.sessions import (DEFAULT_SESSION, SESSION_CHARS, SESSION_COLUMN,  # noqa: F401
                             SESSION_MAX, check_session_label, concat_labels,
                             file_session_label, session_labels, utc_session_label)
from viscal.sessions import check_labels as _check_sessions
from viscal.sessions import label_array as _session_array
from viscal.setchecks import (_BAD_NAME, _BOOLS, _LINE_BREAK, _META_KEY,  # noqa: F401
                              _META_LINE, _RESERVED, _TARGET, _WRITER_KEYS, FIXED_COLUMNS,
                              MAX_ANGLE, MAX_LENGTH, SCHEMA_KEY, SCHEMA_VERSION, TARGET_COLUMN,
                              UNITS, _check_form, _check_meta, _check_names, _check_values,
                              check_targets)


@dataclass
class CalibrationSet:
    """N samples of joint angles (rad) and measured fixture centres (m, eye frame).

    Invalid samples (``valid`` False, with a ``reason``) are kept so a set records
    everything that was captured, but calibration uses only the valid ones. Build one
    with :meth:`from_arrays` (which validates) or :func:`read_set`.
    """

    joint_names: list[str]          # order of the columns of `joints`
    joints: np.ndarray              # (N, J) float64, rad
    measured: np.ndarray            # (N, 3) float64, m, eye frame
    valid: np.ndarray               # (N,) bool
    reason: list[str]               # (N,) why a sample is invalid; '' where valid
    stamp: np.ndarray               # (N,) float64, s; NaN where missing
    source: list[str]               # (N,) which capture, which frame
    quality: dict[str, np.ndarray]  # name -> (N,) float64, e.g. n_points, rms
    meta: dict[str, str]            # robot and free keys (day, noise, created, ...)
    path: str | None = None         # where it was read from, for messages
    sessions: np.ndarray | None = None  # (N,) object array of str labels, or None (no column)
    targets: np.ndarray | None = None  # (N,) object array of target names ('' = primary) or None
    lines: np.ndarray | None = None  # (N,) int: each sample's line in `path` (None: unknown)

    def __len__(self) -> int:
        return len(self.measured)

    def subset(self, index) -> CalibrationSet:
        """The samples selected by a boolean mask of length N or an integer index array."""
        index = np.asarray(index)
        rows = np.arange(len(self))[index.astype(int) if index.size == 0 else index]
        return CalibrationSet(
            joint_names=list(self.joint_names), joints=self.joints[rows],
            measured=self.measured[rows], valid=self.valid[rows],
            reason=[self.reason[i] for i in rows], stamp=self.stamp[rows],
            source=[self.source[i] for i in rows],
            quality={k: v[rows] for k, v in self.quality.items()},
            meta=dict(self.meta), path=self.path,
            sessions=None if self.sessions is None else self.sessions[rows],
            targets=None if self.targets is None else self.targets[rows],
            lines=None if self.lines is None else self.lines[rows])

    def rotations(self) -> np.ndarray | None:
        """The measured target orientations (N, 3), rotation vectors in rad in the eye
        frame, from the optional columns ``rx, ry, rz`` (read as quality columns), or None
        when the set has none. Pose measurements (e.g. a chessboard) fill them in."""
        if not all(k in self.quality for k in ("rx", "ry", "rz")):
            return None
        rot = np.column_stack([self.quality[k] for k in ("rx", "ry", "rz")])
        bad = self.valid & ~np.isfinite(rot).all(axis=1)
        if bad.any():
            raise DataError(f"sample {int(np.flatnonzero(bad)[0])}: a valid sample needs a finite "
                            "rotation (rx, ry, rz)", path=self.path, column="rx")
        big = np.isfinite(rot).all(axis=1) & (np.linalg.norm(np.nan_to_num(rot), axis=1) > MAX_ANGLE)
        if big.any():
            raise DataError(f"sample {int(np.flatnonzero(big)[0])}: rotation vector longer than 2 pi "
                            "looks like degrees; viscal files are in radians",
                            path=self.path, column="rx")
        return rot

    def covariances(self, width: int = 3) -> np.ndarray | None:
        """Each sample's measurement covariance (N, width, width) in the eye frame (m^2;
        with rotations, width 6: position then rotation vector) from the optional columns
        ``cov_x_x, cov_x_y, ...`` (:mod:`viscal.covariance`), or None when the set has none."""
        from viscal.covariance import from_quality
        return from_quality(self.quality, width, self.valid, self.path)

    def joint_matrix(self, names: list[str]) -> np.ndarray:
        """Joint angles (N, len(names)) in rad, columns in the order of ``names``.

        This is how a kinematic model takes its joints from a set, whatever the file's
        column order; a name the set lacks is a DataError naming the file and column.
        """
        where = {name: k for k, name in enumerate(self.joint_names)}
        for name in names:
            if name not in where:
                raise DataError(f"missing joint column {name!r}", path=self.path, column=name)
        return self.joints[:, [where[name] for name in names]]

    @classmethod
    def concat(cls, sets) -> CalibrationSet:
        """All samples of several sets (e.g. several capture days) in one set.

        The sets must have the same joints (in any order; the first set's order is
        kept). Quality columns are united, NaN where a set lacks one. Metadata keeps
        the keys on which every set agrees. Session labels as in :func:`concat_sets`.
        The result has no file lines (its rows come from several files).
        """
        sets = list(sets)
        if not sets:
            raise ViscalError("no calibration sets to concatenate")
        names = sets[0].joint_names
        for s in sets[1:]:
            if set(s.joint_names) != set(names):
                raise DataError(
                    f"joint columns {sorted(s.joint_names)} differ from "
                    f"{sorted(names)} of {sets[0].path or 'the first set'}", path=s.path)
        quality_names = list(dict.fromkeys(q for s in sets for q in s.quality))
        return cls(
            joint_names=list(names),
            joints=np.concatenate([s.joint_matrix(names) for s in sets]),
            measured=np.concatenate([s.measured for s in sets]),
            valid=np.concatenate([s.valid for s in sets]),
            reason=[r for s in sets for r in s.reason],
            stamp=np.concatenate([s.stamp for s in sets]),
            source=[r for s in sets for r in s.source],
            quality={q: np.concatenate([s.quality.get(q, np.full(len(s), np.nan))
                                        for s in sets]) for q in quality_names},
            meta={k: v for k, v in sets[0].meta.items()
                  if all(s.meta.get(k) == v for s in sets)},
            sessions=concat_labels(sets), targets=_concat_targets(sets))

    @classmethod
    def from_arrays(cls, joint_names, joints, measured, valid=None, reason=None, stamp=None,
                    source=None, quality=None, meta=None, path=None,
                    sessions=None, targets=None) -> CalibrationSet:
        """A validated set from array-likes: joints (N, J) rad, measured (N, 3) m.

        Defaults: every sample valid, empty reason and source, NaN stamp, no quality
        columns, no metadata, no session labels. ``sessions`` is one label per sample, or
        a single str for all. Raises DataError for wrong shapes, non-finite values in a
        valid sample, angles that look like degrees or lengths like millimetres, and
        session labels that are not 1 to SESSION_MAX characters of SESSION_CHARS.
        """
        cs = _assemble(joint_names, joints, measured, valid, reason, stamp, source, quality,
                       meta, path, sessions, targets)
        _check_form(cs)
        _check_values(cs)
        return cs


def read_set(path, joint_names: list[str] | None = None,
             ignore: list[str] | tuple[str, ...] = ()) -> CalibrationSet:
    """Read and validate a calibration set file.

    ``joint_names`` (the model's joints) selects and orders the joint columns. Every other
    column must be a fixed column, declared in ``# quality:``, or named in ``ignore``
    (columns the caller says it leaves out, e.g. a joint its model does not have): an
    undeclared column is a joint the model does not use, and reading it as quality would
    silently calibrate a different robot. Without ``joint_names``, every column that is
    neither a fixed column nor declared in ``# quality:`` is a joint.
    """
    path = os.fspath(path)
    text = _decode(_read_bytes(path), path)
    tail = text.rsplit("\n", 1)[-1]
    if tail.strip():
        raise DataError("line has no line end: the file was cut off while being written "
                        "(SetWriter(..., resume=True) drops such a line)",
                        path=path, line=text.count("\n") + 1)
    return _parse(text, path, joint_names, ignore)[0]


def concat_sets(sets: list[CalibrationSet], file_sessions: bool = False) -> CalibrationSet:
    """One set of the samples of ``sets``, in order (e.g. a first collection and the
    configurations planned after calibrating on it). The sets must have the same joints
    (in any column order); quality columns missing from a set are NaN for its samples.

    Session labels: when at least one set has them (or ``file_sessions`` is True), every
    set without them gets one label for all its rows, made from its file name
    (:func:`file_session_label`), made unique against every other label; when no set
    has them (and ``file_sessions`` is False) the result has none. The rows of several sets
    are in no one file: the result's ``lines`` is then None."""
    if not sets:
        raise DataError("no calibration set given")
    if len(sets) == 1 and (sets[0].sessions is not None or not file_sessions):
        return sets[0]
    names = list(sets[0].joint_names)
    for cs in sets[1:]:
        if set(cs.joint_names) != set(names):
            missing = sorted(set(names) ^ set(cs.joint_names))
            raise DataError(f"its joints differ from those of {sets[0].path or 'the first set'} "
                            f"({', '.join(missing)})", path=cs.path)
    keys = list(dict.fromkeys(k for cs in sets for k in cs.quality))
    quality = {k: np.concatenate([cs.quality.get(k, np.full(len(cs), np.nan)) for cs in sets])
               for k in keys}
    return CalibrationSet(
        joint_names=names, joints=np.concatenate([cs.joint_matrix(names) for cs in sets]),
        measured=np.concatenate([cs.measured for cs in sets]),
        valid=np.concatenate([cs.valid for cs in sets]),
        reason=[r for cs in sets for r in cs.reason],
        stamp=np.concatenate([cs.stamp for cs in sets]),
        source=[x for cs in sets for x in cs.source], quality=quality,
        meta=dict(sets[0].meta), path=" + ".join(str(cs.path) for cs in sets),
        sessions=concat_labels(sets, file_sessions), targets=_concat_targets(sets),
        lines=sets[0].lines if len(sets) == 1 else None)


def _concat_targets(sets) -> np.ndarray | None:
    """Target names of concatenated sets ('' -- the primary -- for a set without them)."""
    if all(cs.targets is None for cs in sets):
        return None
    return np.concatenate([np.full(len(cs), "", dtype=object) if cs.targets is None
                           else np.asarray(cs.targets, dtype=object) for cs in sets])


def write_set(path, cs: CalibrationSet) -> None:
    """Write a set atomically: a temporary file in the same directory, flushed and
    fsynced, then renamed over ``path``; readers see the old file or the new, never
    a part. ``cs.meta`` must name the ``robot``."""
    _check_form(cs)
    _check_values(cs)
    _check_meta(cs.meta, cs.path)
    text = (_header_text(cs.joint_names, list(cs.quality), cs.meta, cs.sessions is not None,
                         cs.targets is not None)
            + _rows_text(cs))
    atomic_write_bytes(os.fspath(path), text.encode("utf-8"), DataError)


def train_test_split(cs: CalibrationSet, test_fraction: float, seed: int = 0,
                     ) -> tuple[CalibrationSet, CalibrationSet]:
    """Split a set at random into (train, test), reproducibly for a given seed.

    Valid and invalid samples are split separately, so each part gets
    round(test_fraction * n) of each; both parts keep the file order.
    """
    if not 0 < test_fraction < 1:
        raise ViscalError(f"test fraction {test_fraction} must be between 0 and 1")
    rng = np.random.default_rng(seed)
    test = np.zeros(len(cs), dtype=bool)
    for group in (np.flatnonzero(cs.valid), np.flatnonzero(~cs.valid)):
        test[rng.permutation(group)[:round(test_fraction * len(group))]] = True
    return cs.subset(~test), cs.subset(test)


# --- building and checking ---------------------------------------------------------

def _floats(value, what: str, path) -> np.ndarray:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{what} must be numbers", path=path) from None


def _assemble(joint_names, joints, measured, valid, reason, stamp, source, quality, meta,
              path, sessions=None, targets=None) -> CalibrationSet:
    """Coerce array-likes into a CalibrationSet (types only; shapes are _check_form's)."""
    joint_names = list(joint_names)
    joints = _floats(joints, "joints", path)
    measured = _floats(measured, "measured", path)
    n = len(measured)
    if joints.size == 0:
        joints = joints.reshape(0, len(joint_names))
    if measured.size == 0:
        measured = measured.reshape(0, 3)
    if valid is None:
        valid = np.ones(n, dtype=bool)
    else:
        valid = np.array(valid)
        if valid.dtype != bool:
            if not np.isin(valid, (0, 1)).all():
                raise DataError("valid must be True/False or 1/0", path=path)
            valid = valid.astype(bool)
    return CalibrationSet(
        joint_names=joint_names, joints=joints, measured=measured, valid=valid,
        reason=[""] * n if reason is None else list(reason),
        stamp=np.full(n, np.nan) if stamp is None else _floats(stamp, "stamp", path),
        source=[""] * n if source is None else list(source),
        quality={str(k): _floats(v, f"quality {k!r}", path)
                 for k, v in (quality or {}).items()},
        meta={str(k): str(v) for k, v in (meta or {}).items()},
        path=None if path is None else os.fspath(path),
        sessions=None if sessions is None else _session_array(sessions, n),
        targets=None if targets is None else _session_array(targets, n))


# --- files -------------------------------------------------------------------------

def _columns(joint_names, quality_names, sessions: bool = False, targets: bool = False) -> list[str]:
    return [*joint_names, *FIXED_COLUMNS, *([SESSION_COLUMN] if sessions else []),
            *([TARGET_COLUMN] if targets else []), *quality_names]


def _header_text(joint_names, quality_names, meta, sessions: bool = False,
                 targets: bool = False) -> str:
    lines = [f"# {SCHEMA_KEY}: {SCHEMA_VERSION}", f"# robot: {meta['robot']}",
             f"# units: {UNITS}"]
    if quality_names:
        lines.append(f"# quality: {', '.join(quality_names)}")
    lines += [f"# {k}: {v}" for k, v in meta.items() if k != "robot"]
    return ("\n".join(lines) + "\n" + ",".join(_columns(joint_names, quality_names, sessions,
                                                       targets))
            + "\n")


def _rows_text(cs: CalibrationSet) -> str:
    """The sample rows as CSV; floats as repr, which reads back to the same float."""
    def numbers(a):
        return map(repr, a.tolist())

    columns = [*(numbers(c) for c in cs.joints.T), *(numbers(c) for c in cs.measured.T),
               ("1" if v else "0" for v in cs.valid), cs.reason, numbers(cs.stamp),
               cs.source, *([] if cs.sessions is None else [cs.sessions]),
               *([] if cs.targets is None else [cs.targets]),
               *(numbers(q) for q in cs.quality.values())]
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(zip(*columns))
    return out.getvalue()


def _read_bytes(path: str) -> bytes:
    from viscal.fileio import read_input
    return read_input(path, DataError, "calibration set")


def _decode(data: bytes, path: str) -> str:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError("not UTF-8 text", path=path,
                        line=data[:exc.start].count(b"\n") + 1) from None
    nul = text.find("\0")
    if nul >= 0:
        raise DataError("NUL byte in the text (binary data?)", path=path,
                        line=text.count("\n", 0, nul) + 1)
    return text


def _parse(text: str, path: str, joint_names, ignore=None) -> tuple[CalibrationSet, list[str], int]:
    """Parse and validate a set file's text; also return its columns and header line."""
    if not text.strip():
        raise DataError("file is empty", path=path)
    lines = text.replace("\r\n", "\n").split("\n")

    meta, meta_line, header = {}, {}, None
    for k, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if not stripped.startswith("#"):
            header = k
            break
        m = _META_LINE.match(stripped)
        if m:
            key = m.group(1)
            if key in meta:
                raise DataError(f"metadata key {key!r} given twice", path=path, line=k + 1)
            meta[key], meta_line[key] = m.group(2).strip(), k + 1
    if header is None:
        raise DataError("no header row (only comments and blank lines)", path=path)
    version = meta.pop(SCHEMA_KEY, SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise DataError(f"unknown schema version {version!r} of {SCHEMA_KEY} (this viscal "
                        f"reads version {SCHEMA_VERSION})", path=path,
                        line=meta_line[SCHEMA_KEY])
    units = meta.pop("units", UNITS)
    if units.replace(" ", "").lower() != UNITS.replace(" ", ""):
        raise DataError(f"units {units!r} are not supported; viscal files are in {UNITS}",
                        path=path, line=meta_line["units"])
    declared = [q.strip() for q in meta.pop("quality", "").split(",") if q.strip()]

    header_line = header + 1
    names, rows = _csv_rows(lines, header, path)
    width = len(names)
    names = [n.strip() for n in names]
    trailing = width > 1 and names[-1] == ""
    if trailing:
        names.pop()
    for k, name in enumerate(names):
        if not name:
            raise DataError(f"column {k + 1} has no name", path=path, line=header_line)
        if name in names[:k]:
            raise DataError("duplicate column", path=path, line=header_line, column=name)
    row_lines = np.array([line for line, _ in rows], dtype=np.int64)
    rows = [fields for _, fields in rows]
    for i, fields in enumerate(rows):
        if len(fields) != width:
            raise DataError(f"{len(fields)} fields, the header has {width}", path=path,
                            line=int(row_lines[i]))
        if trailing and fields[-1]:
            raise DataError(f"value {fields[-1]!r} in the unnamed last column", path=path,
                            line=int(row_lines[i]))

    for q in declared:
        if q not in names:
            raise DataError("quality column declared in the metadata is not in the header",
                            path=path, line=meta_line["quality"], column=q)
    for name in ("x", "y", "z"):
        if name not in names:
            raise DataError(f"missing column {name!r}", path=path, line=header_line,
                            column=name)
    extra = [n for n in names if n not in _RESERVED]
    if joint_names is None:
        joint_names = [n for n in extra if n not in declared]
        quality_names = [n for n in extra if n in declared]
    else:
        joint_names = list(joint_names)
        _check_names(joint_names, [], path)
        for name in joint_names:
            if name not in names:
                raise DataError(f"missing joint column {name!r}", path=path,
                                line=header_line, column=name)
        if ignore is not None:  # read_set: every column accounted for
            ignored = set(ignore)
            stray = [n for n in extra if n not in joint_names and n not in declared
                     and n not in ignored]
            if stray:
                raise DataError(
                    f"column{'s' if len(stray) > 1 else ''} {', '.join(map(repr, stray))} "
                    f"{'are' if len(stray) > 1 else 'is'} not a joint of the model and not "
                    "declared in '# quality:' (a joint the model does not have? declare "
                    "quality columns in the header, or name the columns to ignore)",
                    path=path, line=header_line, column=stray[0])
            extra = [n for n in extra if n not in ignored or n in joint_names]
        quality_names = [n for n in extra if n not in joint_names]
    if not joint_names:
        raise DataError("no joint columns", path=path, line=header_line)

    cells = dict(zip(names, zip(*rows))) if rows else {name: () for name in names}
    numeric = [n for n in names if n not in ("valid", "reason", "source", SESSION_COLUMN,
                                             TARGET_COLUMN)]
    values, failures = {}, []
    for name in numeric:
        values[name], bad = _column_floats(cells[name])
        if bad is not None:
            failures.append((bad, names.index(name), name))
    if failures:
        i, _, name = min(failures)
        raise DataError(f"{cells[name][i]!r} is not a number", path=path,
                        line=int(row_lines[i]), column=name)
    n = len(rows)
    cs = CalibrationSet(
        joint_names=joint_names,
        joints=np.stack([values[j] for j in joint_names], axis=1),
        measured=np.stack([values["x"], values["y"], values["z"]], axis=1),
        valid=_column_bools(cells["valid"], path, row_lines) if "valid" in cells
        else np.ones(n, dtype=bool),
        reason=list(cells.get("reason", [""] * n)),
        stamp=values.get("stamp", np.full(n, np.nan)),
        source=list(cells.get("source", [""] * n)),
        quality={q: values[q] for q in quality_names},
        meta=meta, path=path,
        sessions=_session_array([c.strip() for c in cells[SESSION_COLUMN]], n)
        if SESSION_COLUMN in cells else None,
        targets=_session_array([c.strip() for c in cells[TARGET_COLUMN]], n)
        if TARGET_COLUMN in cells else None, lines=row_lines)
    try:
        _check_values(cs, row_lines)
    except DataError as exc:  # a bad label on an earlier line wins
        if cs.sessions is not None:
            k = np.searchsorted(row_lines, exc.line)
            _check_sessions(cs.sessions[:k], path, row_lines)
        raise
    if cs.sessions is not None:
        _check_sessions(cs.sessions, path, row_lines)
    if cs.targets is not None:
        check_targets(cs.targets, path, row_lines)
    return cs, names, header_line


def _csv_rows(lines: list[str], header: int, path: str):
    """Header fields and [(line number, fields)] of the non-blank lines after it.

    Each record must be one physical line (viscal never writes line breaks in fields),
    which keeps line numbers exact and makes a truncated file detectable.
    """
    numbers = [k + 1 for k in range(header, len(lines)) if lines[k].strip()]
    reader = csv.reader((lines[k - 1] for k in numbers), strict=True)
    records = []
    try:
        for fields in reader:
            if reader.line_num != len(records) + 1:
                raise csv.Error("quoted field runs past the end of the line")
            records.append(fields)
    except csv.Error as exc:
        raise DataError(f"malformed CSV: {exc}", path=path,
                        line=numbers[len(records)]) from None
    return records[0], list(zip(numbers[1:], records[1:]))


def _column_floats(cells) -> tuple[np.ndarray, int | None]:
    """A column of text as float64 (blank -> NaN) and the index of the first cell that is
    not a number, or None. Fast path: all cells are numbers."""
    try:
        return np.fromiter(map(float, cells), np.float64, len(cells)), None
    except ValueError:
        out = np.empty(len(cells))
        for i, cell in enumerate(cells):
            try:
                out[i] = float(cell) if cell.strip() else math.nan
            except ValueError:
                return out, i
        return out, None


def _column_bools(cells, path: str, row_lines) -> np.ndarray:
    try:
        return np.fromiter((_BOOLS[c.strip().lower()] for c in cells), bool, len(cells))
    except KeyError:
        i = next(i for i, c in enumerate(cells) if c.strip().lower() not in _BOOLS)
        raise DataError(f"valid must be 0, 1, true or false, not {cells[i]!r}", path=path,
                        line=int(row_lines[i]), column="valid") from None


def __getattr__(name: str):
    """:class:`~viscal.setwriter.SetWriter`, the per-sample writer, lives in its own module
    (it needs this one); ``from viscal.dataset import SetWriter`` keeps working."""
    if name == "SetWriter":
        from viscal.setwriter import SetWriter
        return SetWriter
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
