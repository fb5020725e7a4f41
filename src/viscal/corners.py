"""The corner sidecar of a board calibration set: every detected board corner of every
sample, beside the set file, for the corner residual (:mod:`viscal.calibrate.residuals.corners`).

A board set names its sidecar in its metadata, ``# corners: FILE`` (relative to the set's
folder; capture writes ``<set stem>.corners.csv``). The sidecar is a UTF-8 CSV file
(docs/calibration-set.md, *The corner sidecar*)::

    # viscal-corners: 1
    # distorted: yes            (u, v are raw pixels of a camera with lens distortion)
    # width: 1280               (the camera the corners were detected with, inline ...)
    # height: 720
    # fx: 634.58
    # fy: 634.06
    # cx: 641.95
    # cy: 358.99
    # distortion: -0.0606 0.0727 -0.000247 0.000531 -0.0233   (plumb_bob k1 k2 p1 p2 k3)
    sample,id,u,v,bx,by,bz
    0,3,412.31,220.87,0.068,0.034,0

or ``# camera: FILE`` (our camera YAML or a ROS camera_info, relative to the sidecar)
instead of the inline intrinsics. ``sample`` is the 0-based index of the sample's data
row in the set (invalid rows count), ``id`` the board's corner id, ``u, v`` px in the raw
image as detected, ``bx, by, bz`` the corner in the board frame (m, at the board file's
declared size). Only valid samples have rows.

Writing: :class:`CornerWriter` starts the file atomically with its metadata and header
and appends each sample's rows flushed and fsynced, so a capture killed at any moment
keeps every sample it reported; ``resume=True`` validates an existing file, drops a
partial last line and continues it. Reading (:func:`read_corners`, :func:`set_corners`)
checks everything, and a missing or truncated sidecar, a bad cell, or a valid sample of
the set with no corners is a :class:`~viscal.errors.DataError` naming the file, line and
field.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viscal.errors import DataError, VisionError
from viscal.fileio import atomic_write_bytes
from viscal.vision.camera import PinholeCamera

FORMAT_KEY = "viscal-corners"
FORMAT_VERSION = "1"
META_KEY = "corners"  # the set's metadata key naming its sidecar
HEADER = ("sample", "id", "u", "v", "bx", "by", "bz")
_INTRINSICS = ("width", "height", "fx", "fy", "cx", "cy")
MAX_BOARD = 10.0  # m: a board coordinate beyond this is in the wrong unit


def default_name(set_path: str | Path) -> str:
    """The sidecar's file name capture gives a set ``set_path``: ``<stem>.corners.csv``."""
    return f"{Path(set_path).stem}.corners.csv"


@dataclass
class CornerSet:
    """Detected corners of a set, one row per corner (M rows): ``sample`` (M,) the set's
    data-row index, ``ids`` (M,) corner ids, ``uv`` (M, 2) raw pixels (px), ``board``
    (M, 3) the corners in the board frame (m), ``lines`` (M,) each row's file line;
    ``camera`` the camera the corners were detected with and ``distorted`` whether the
    pixels are raw pixels of a camera with lens distortion; ``camera_path`` the camera
    file when the sidecar names one."""

    sample: np.ndarray
    ids: np.ndarray
    uv: np.ndarray
    board: np.ndarray
    lines: np.ndarray
    camera: PinholeCamera
    distorted: bool
    path: str
    camera_path: str | None = None

    def __len__(self) -> int:
        return len(self.sample)

    def select(self, rows: np.ndarray) -> tuple[np.ndarray, "CornerSet"]:
        """The corners of set rows ``rows`` (in that order): ``(view, corners)`` with
        ``view`` (M',) the position in ``rows`` of each corner's sample."""
        rows = np.asarray(rows, dtype=int)
        where = {int(r): k for k, r in enumerate(rows)}
        keep = np.array([int(s) in where for s in self.sample], dtype=bool)
        view = np.array([where[int(s)] for s in self.sample[keep]], dtype=int)
        order = np.argsort(view, kind="stable")
        sub = CornerSet(self.sample[keep][order], self.ids[keep][order], self.uv[keep][order],
                        self.board[keep][order], self.lines[keep][order], self.camera,
                        self.distorted, self.path, self.camera_path)
        return view[order], sub

    def check_camera(self, camera: PinholeCamera, path: str | None) -> None:
        """A camera to use for these corners: one without distortion where the pixels are
        raw pixels of a distorted lens is refused (DataError naming the camera file)."""
        if self.distorted and not camera.has_distortion:
            raise DataError(f"the camera has no distortion, but the corners of {self.path} are "
                            "raw pixels of a lens with distortion (# distorted: yes): give the "
                            "camera's distortion coefficients", path=path, column="distortion")
        if (camera.width, camera.height) != (self.camera.width, self.camera.height):
            raise DataError(f"the camera is {camera.width}x{camera.height} px, the corners of "
                            f"{self.path} were detected in {self.camera.width}x"
                            f"{self.camera.height} images", path=path, column="width")


def _meta_lines(camera: PinholeCamera, camera_file: str | None) -> list[str]:
    out = [f"# {FORMAT_KEY}: {FORMAT_VERSION}",
           f"# distorted: {'yes' if camera.has_distortion else 'no'}"]
    if camera_file is not None:
        out.append(f"# camera: {camera_file}")
        return out
    out += [f"# width: {camera.width}", f"# height: {camera.height}"]
    out += [f"# {k}: {getattr(camera, k)!r}" for k in ("fx", "fy", "cx", "cy")]
    if camera.has_distortion:
        out.append("# distortion: " + " ".join(repr(float(d)) for d in camera._dist5()))
    return out


def _rows_text(sample: int, ids, uv, board) -> str:
    return "".join(f"{sample},{int(i)},{float(a)!r},{float(b)!r},{float(x)!r},{float(y)!r},"
                   f"{float(z)!r}\n" for i, (a, b), (x, y, z) in zip(ids, uv, board))


class CornerWriter:
    """Append each sample's corners to a sidecar, durably (see the module doc).

    ``camera``: the camera the corners are detected with, written inline, or by name
    with ``camera_file`` (relative to the sidecar). ``resume``: continue an existing
    sidecar (validated; a partial last line dropped); its metadata is kept.
    ``replace``: start afresh over an existing file (capture, whose set file is new, so a
    sidecar left there belongs to an older set). ``len(writer)`` is one more than the
    largest sample index written (0 when empty)."""

    def __init__(self, path, camera: PinholeCamera, camera_file: str | None = None,
                 resume: bool = False, replace: bool = False):
        self.path = os.fspath(path)
        exists = os.path.lexists(self.path)
        self._n = 0
        if resume and exists:
            data = Path(self.path).read_bytes()
            end = data.rfind(b"\n") + 1
            if data[end:]:
                atomic_write_bytes(self.path, data[:end], DataError)
            cs = read_corners(self.path)
            self._n = int(cs.sample.max()) + 1 if len(cs) else 0
        elif exists and not replace:
            raise DataError("file exists; pass resume=True to continue it", path=self.path)
        else:
            text = "\n".join([*_meta_lines(camera, camera_file), ",".join(HEADER)]) + "\n"
            atomic_write_bytes(self.path, text.encode("utf-8"), DataError)
        try:
            self._file = open(self.path, "a", encoding="utf-8", newline="")
        except OSError as exc:
            raise DataError(f"cannot append: {exc.strerror or exc}", path=self.path) from exc

    def __len__(self) -> int:
        return self._n

    def keep_first(self, n: int) -> None:
        """Drop the rows of samples ``n`` and later (written before their set rows by a run
        that stopped in between), so a resumed run writes each sample's corners once."""
        if self._n <= n:
            return
        self._file.close()
        lines = Path(self.path).read_text(encoding="utf-8").splitlines(keepends=True)
        head = [k for k, t in enumerate(lines) if t.startswith("sample,")]
        start = head[0] + 1 if head else len(lines)
        keep = lines[:start] + [t for t in lines[start:] if int(t.split(",", 1)[0]) < n]
        atomic_write_bytes(self.path, "".join(keep).encode("utf-8"), DataError)
        self._n = n
        self._file = open(self.path, "a", encoding="utf-8", newline="")

    def append(self, sample: int, ids, uv, board) -> None:
        """The corners of set row ``sample``: ids (K,), pixels ``uv`` (K, 2) px, board-frame
        points ``board`` (K, 3) m. Written and fsynced before it returns."""
        ids = np.asarray(ids, dtype=int).ravel()
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        board = np.asarray(board, dtype=float).reshape(-1, 3)
        if not (len(ids) == len(uv) == len(board)):
            raise DataError(f"sample {sample}: {len(ids)} ids, {len(uv)} pixels, {len(board)} "
                            "board points", path=self.path)
        if sample < self._n:
            raise DataError(f"sample {sample} comes after sample {self._n - 1}", path=self.path)
        if not (np.isfinite(uv).all() and np.isfinite(board).all()):
            raise DataError(f"sample {sample}: corners must be finite", path=self.path)
        try:
            self._file.write(_rows_text(int(sample), ids, uv, board))
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise DataError(f"cannot append: {exc.strerror or exc}", path=self.path) from exc
        self._n = int(sample) + 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CornerWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_corners(path, camera: PinholeCamera, samples, camera_file: str | None = None) -> None:
    """Write a whole sidecar atomically: ``samples`` yields ``(sample, ids, uv, board)``."""
    text = "\n".join([*_meta_lines(camera, camera_file), ",".join(HEADER)]) + "\n"
    text += "".join(_rows_text(int(s), i, u, b) for s, i, u, b in samples)
    atomic_write_bytes(path, text.encode("utf-8"), DataError)


def _camera_meta(meta: dict, lines: dict, path: str) -> tuple[PinholeCamera, str | None]:
    if "camera" in meta:
        from viscal.vision.camera import load_camera
        cam_path = str(Path(path).parent / meta["camera"])
        try:
            return load_camera(cam_path), cam_path
        except VisionError as exc:
            raise DataError(exc.detail, path=exc.path or cam_path, line=exc.line,
                            column=exc.column) from None
    missing = [k for k in _INTRINSICS if k not in meta]
    if missing:
        raise DataError(f"no camera: give '# camera: FILE' or the intrinsics "
                        f"({', '.join(_INTRINSICS)}); missing {missing[0]!r}", path=path,
                        column=missing[0])
    kw: dict = {}
    for k in _INTRINSICS:
        try:
            kw[k] = int(meta[k]) if k in ("width", "height") else float(meta[k])
        except ValueError:
            raise DataError(f"{k} {meta[k]!r} is not a number", path=path, line=lines[k],
                            column=k) from None
    dist: tuple = ()
    if "distortion" in meta:
        try:
            dist = tuple(float(t) for t in meta["distortion"].split())
        except ValueError:
            raise DataError(f"distortion {meta['distortion']!r} is not numbers (k1 k2 p1 p2 k3)",
                            path=path, line=lines["distortion"], column="distortion") from None
    try:
        return PinholeCamera(distortion=dist, **kw), None
    except VisionError as exc:
        raise DataError(exc.detail, path=path, line=lines.get(exc.column or ""),
                        column=exc.column) from None


def read_corners(path) -> CornerSet:
    """Read and check a sidecar (module doc); DataError naming the file, line and field."""
    path = os.fspath(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise DataError("the corner sidecar is missing", path=path) from None
    except OSError as exc:
        raise DataError(f"cannot read the corner sidecar: {exc.strerror or exc}",
                        path=path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text ({exc.reason})", path=path) from None
    raw = text.split("\n")
    if raw and raw[-1] == "":
        raw.pop()
    elif raw:
        raise DataError("the last line has no line end: the sidecar is truncated",
                        path=path, line=len(raw))
    meta, mline = {}, {}
    k = 0
    while k < len(raw) and (raw[k].startswith("#") or not raw[k].strip()):
        line = raw[k].lstrip("#").strip()
        if ":" in line:
            key, _, value = line.partition(":")
            meta[key.strip()], mline[key.strip()] = value.strip(), k + 1
        k += 1
    if meta.get(FORMAT_KEY) != FORMAT_VERSION:
        raise DataError(f"not a corner sidecar: the first line must be '# {FORMAT_KEY}: "
                        f"{FORMAT_VERSION}'", path=path, line=mline.get(FORMAT_KEY, 1),
                        column=FORMAT_KEY)
    if meta.get("distorted", "") not in ("yes", "no"):
        raise DataError("'# distorted:' must be yes or no", path=path,
                        line=mline.get("distorted"), column="distorted")
    camera, cam_path = _camera_meta(meta, mline, path)
    if k >= len(raw) or tuple(c.strip() for c in raw[k].split(",")) != HEADER:
        raise DataError(f"the header must be {','.join(HEADER)}", path=path,
                        line=k + 1 if k < len(raw) else None)
    rows = raw[k + 1:]
    n = len(rows)
    table = np.empty((n, 7))
    for r, line in enumerate(rows):
        cells = line.split(",")
        if len(cells) != 7:
            raise DataError(f"{len(cells)} cells, the header has 7" +
                            (" (a truncated line?)" if len(cells) < 7 else ""), path=path,
                            line=k + 2 + r, column=HEADER[min(len(cells), 6)])
        for c, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise DataError(f"{cell.strip()!r} is not a finite number", path=path,
                                line=k + 2 + r, column=HEADER[c])
            table[r, c] = v
    lines = np.arange(n) + k + 2
    for c, what in ((0, "a sample index"), (1, "a corner id")):
        bad = (table[:, c] < 0) | (table[:, c] != np.round(table[:, c]))
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise DataError(f"{table[r, c]:g} is not {what} (an integer >= 0)", path=path,
                            line=int(lines[r]), column=HEADER[c])
    big = np.abs(table[:, 4:7]) > MAX_BOARD
    if big.any():
        r, c = np.argwhere(big)[0]
        raise DataError(f"board coordinate {table[r, 4 + c]:g} m is beyond {MAX_BOARD:g} m "
                        "(millimetres for metres?)", path=path, line=int(lines[r]),
                        column=HEADER[4 + c])
    sample = table[:, 0].astype(int)
    back = np.flatnonzero(np.diff(sample) < 0)
    if back.size:
        r = int(back[0]) + 1
        raise DataError(f"sample {sample[r]} after sample {sample[r - 1]}: rows must be in "
                        "sample order", path=path, line=int(lines[r]), column="sample")
    return CornerSet(sample, table[:, 1].astype(int), table[:, 2:4].copy(),
                     table[:, 4:7].copy(), lines, camera, meta["distorted"] == "yes", path,
                     cam_path)


def sidecar_path(cs) -> str | None:
    """The sidecar file a calibration set names (``# corners: FILE``), or None."""
    name = cs.meta.get(META_KEY)
    if not name:
        return None
    base = Path(cs.path).parent if cs.path else Path(".")
    return str(base / name)


def set_corners(cs, min_corners: int = 4) -> CornerSet | None:
    """The corners of calibration set ``cs`` (None when it names no sidecar), checked
    against it: every valid sample must have at least ``min_corners`` corners, and no row
    may name a sample beyond the set -- otherwise the sidecar is truncated or belongs to
    another set (DataError naming the sidecar, line and field)."""
    path = sidecar_path(cs)
    if path is None:
        return None
    try:
        corners = read_corners(path)
    except DataError as exc:
        if exc.detail == "the corner sidecar is missing":
            line = None
            if cs.path:
                try:
                    with open(cs.path, encoding="utf-8-sig") as fh:
                        line = next((k + 1 for k, ln in enumerate(fh)
                                     if ln.lstrip("#").strip().startswith(f"{META_KEY}:")), None)
                except OSError:
                    pass
            raise DataError(f"the set names the corner sidecar {path}, which is missing",
                            path=cs.path, line=line, column=META_KEY) from None
        raise
    if len(corners) and corners.sample.max() >= len(cs):
        r = int(np.argmax(corners.sample >= len(cs)))
        raise DataError(f"sample {corners.sample[r]}, but the set has {len(cs)} rows: the "
                        "sidecar belongs to another set", path=corners.path,
                        line=int(corners.lines[r]), column="sample")
    count = np.bincount(corners.sample, minlength=len(cs))
    short = np.flatnonzero(cs.valid & (count < min_corners))
    if short.size:
        s = int(short[0])
        last = int(corners.lines[-1]) if len(corners) else None
        raise DataError(f"sample {s} is valid in the set but has {int(count[s])} corners (at "
                        f"least {min_corners}): the sidecar is truncated", path=corners.path,
                        line=last, column="sample")
    return corners
