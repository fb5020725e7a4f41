"""Board geometry: the board YAML file, its checks, and the corner positions in the board frame.

The **board frame** (every member of the family): origin at the centre of the pattern (the
centre of the grid of squares, or of the grid of markers), x along the board's columns (to
the right on the printed image), y along its rows *upwards* on the printed image, z out of
the printed face (towards a camera that sees it). OpenCV's own board frame (origin at the
top-left corner, y down, z into the board) is converted here, once, so a pose is always
``x_camera = R x_board + t`` with the board's z axis pointing at the camera.

The file (read with the hardened reader :mod:`viscal.yamlfile`)::

    viscal_board: 1            # format version (optional)
    kind: chessboard           # chessboard | charuco | grid | marker
    rows: 7                    # squares (chessboard, charuco) or markers (grid) top to bottom
    cols: 10                   # squares / markers left to right
    square: 0.025              # m: side of a square (chessboard, charuco)
    marker: 0.018              # m: side of a marker (charuco, grid)
    separation: 0.005          # m: gap between markers (grid; positive)
    dictionary: DICT_5X5_100   # charuco, grid: an OpenCV ArUco or AprilTag dictionary
    first_id: 0                # optional: id of the first marker (grid, charuco)
    legacy_pattern: false      # optional, charuco: OpenCV < 4.6 layout for even row counts
    corner_sigma: 0.25         # optional, px: corner noise for the covariance (else from the
                               #   PnP residuals)
    detector_flags: [exhaustive]  # optional, chessboard: findChessboardCornersSB's flags
                               #   (normalize, exhaustive, accuracy; [] = none) -- only
                               #   that one detector; absent = the fallback chain

A single marker (``kind: marker``) is one ArUco / AprilTag of known size::

    kind: marker
    dictionary: DICT_APRILTAG_36h11
    id: 3                      # the marker's id in the dictionary
    size: 0.08                 # m: side of the marker's black square (outer border)

It is a 1 x 1 marker grid (a 1 x 1 ``kind: grid`` is the same target): the board frame's
origin is the marker's centre. Four corners of one square have two PnP solutions; both are
kept (:mod:`.pnp`, :mod:`viscal.calibrate.ambiguity`).

A chessboard counts *squares* (``rows x cols`` squares have ``(rows-1) x (cols-1)`` inner
corners, OpenCV's ``patternSize``); its top-left square is black, and one of ``rows``,
``cols`` must be even and the other odd, else a half turn maps the board onto itself and
its orientation cannot be told from the image. Units: m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viscal.errors import VisionError

KINDS = ("chessboard", "charuco", "grid", "marker")
FIELDS = {"viscal_board", "kind", "rows", "cols", "square", "marker", "separation",
          "dictionary", "first_id", "legacy_pattern", "corner_sigma", "detector_flags",
          "id", "size"}
MARKERS = ("grid", "marker")  # kinds whose pattern is a grid of markers
# findChessboardCornersSB flags a board file may name (OpenCV's CALIB_CB_*)
DETECTOR_FLAGS = {"normalize": "CALIB_CB_NORMALIZE_IMAGE", "exhaustive": "CALIB_CB_EXHAUSTIVE",
                  "accuracy": "CALIB_CB_ACCURACY"}
MAX_SIZE = 2.0  # m: a larger square or marker is a unit mistake (millimetres?)

# OpenCV's predefined dictionaries: name -> (constant name, number of markers)
_DICTS = {f"{b}X{b}_{n}": (f"DICT_{b}X{b}_{n}", n) for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)}
_DICTS.update({"ARUCO_ORIGINAL": ("DICT_ARUCO_ORIGINAL", 1024),
               "ARUCO_MIP_36H12": ("DICT_ARUCO_MIP_36h12", 250),
               "APRILTAG_16H5": ("DICT_APRILTAG_16h5", 30),
               "APRILTAG_25H9": ("DICT_APRILTAG_25h9", 35),
               "APRILTAG_36H10": ("DICT_APRILTAG_36h10", 2320),
               "APRILTAG_36H11": ("DICT_APRILTAG_36h11", 587)})


def dictionary_key(name: str) -> str | None:
    """The canonical dictionary key (``5X5_100``, ``APRILTAG_36H11``) of a name as users
    write it (``DICT_5X5_100``, ``5x5_100``, ``tag36h11``, ``apriltag_36h11``), or None."""
    key = name.strip().upper().replace("-", "_")
    key = key[5:] if key.startswith("DICT_") else key
    if key.startswith("TAG") and key[3:] in ("16H5", "25H9", "36H10", "36H11"):
        key = "APRILTAG_" + key[3:]
    return key if key in _DICTS else None


@dataclass(frozen=True)
class BoardGeometry:
    """A calibration board: ``kind`` (see :data:`KINDS`), ``rows`` x ``cols`` squares or
    markers, sizes in m, the marker dictionary (canonical key, see :func:`dictionary_key`),
    and the corner noise ``corner_sigma`` px (None: from the residuals)."""

    kind: str
    rows: int
    cols: int
    square: float = 0.0
    marker: float = 0.0
    separation: float = 0.0
    dictionary: str = ""
    first_id: int = 0
    legacy_pattern: bool = False
    corner_sigma: float | None = None
    detector_flags: tuple[str, ...] | None = None  # chessboard: None = the fallback chain
    path: str = field(default="", compare=False)

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the pattern in m (squares, or markers and their gaps)."""
        if self.kind in MARKERS:
            return (self.cols * self.marker + (self.cols - 1) * self.separation,
                    self.rows * self.marker + (self.rows - 1) * self.separation)
        return self.cols * self.square, self.rows * self.square

    @property
    def n_markers(self) -> int:
        if self.kind in MARKERS:
            return self.rows * self.cols
        if self.kind == "charuco":
            return self.rows * self.cols // 2
        return 0

    @property
    def n_corners(self) -> int:
        """Corners a full view of the board gives (inner corners, or 4 per marker)."""
        if self.kind in MARKERS:
            return 4 * self.rows * self.cols
        return (self.rows - 1) * (self.cols - 1)

    def from_opencv(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 2|3) of OpenCV's board frame (top-left origin, y down) in ours."""
        p = np.asarray(points, dtype=float)
        w, h = self.size
        out = np.zeros(p.shape[:-1] + (3,))
        out[..., 0] = p[..., 0] - w / 2
        out[..., 1] = h / 2 - p[..., 1]
        return out

    def chessboard_corners(self) -> np.ndarray:
        """((rows-1)*(cols-1), 3) inner corners in the board frame, row by row from the top
        left (OpenCV's order), m."""
        r, c = np.mgrid[1:self.rows, 1:self.cols]
        return self.from_opencv(np.stack([c.ravel() * self.square, r.ravel() * self.square], 1))

    @property
    def ids(self) -> range:
        """The board's marker ids (empty for a chessboard)."""
        return range(self.first_id, self.first_id + self.n_markers)

    def ids_text(self) -> str:
        """The ids for a message: ``id 3`` or ``ids 0-34``."""
        ids = self.ids
        return f"id {ids[0]}" if len(ids) == 1 else f"ids {ids[0]}-{ids[-1]}"

    def foreign_markers(self, seen) -> str:
        """The message for markers ``seen`` (ids) none of which is on this board:
        ``markers 3, 7 found, none on this board (ids 0-34)``."""
        ids = sorted(set(int(i) for i in np.ravel(seen)))
        runs, start = [], 0
        for k in range(1, len(ids) + 1):
            if k == len(ids) or ids[k] != ids[k - 1] + 1:
                a, b = ids[start], ids[k - 1]
                runs.append(str(a) if a == b else f"{a}, {b}" if b == a + 1 else f"{a}-{b}")
                start = k
        return (f"{'marker' if len(ids) == 1 else 'markers'} {', '.join(runs)} found, none on "
                f"this board ({self.ids_text()})")

    def opencv_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, _DICTS[self.dictionary][0]))


def board_from_dict(data, path: str = "", lines: dict | None = None) -> BoardGeometry:
    """A checked :class:`BoardGeometry` from the file's data (``lines``: key -> line)."""
    lines = lines or {}

    def fail(key: str, message: str) -> VisionError:
        return VisionError(message, path=path or None, line=lines.get(key), column=key)

    if not isinstance(data, dict):
        raise VisionError("a board file must be a mapping of fields (kind, rows, cols, ...)",
                          path=path or None, line=1)
    unknown = sorted(set(data) - FIELDS)
    if unknown:
        raise fail(unknown[0], f"unknown field {unknown[0]!r} (fields: {', '.join(sorted(FIELDS))})")
    if data.get("viscal_board", 1) != 1:
        raise fail("viscal_board", f"unsupported board file version {data['viscal_board']!r}")
    kind = data.get("kind")
    if kind not in KINDS:
        raise fail("kind", f"field 'kind' must be one of {', '.join(KINDS)}, got {kind!r}")

    def integer(key: str, low: int, default=None) -> int:
        v = data.get(key, default)
        if v is None:
            raise fail(key, f"missing field {key!r} (a {kind} needs it)")
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise fail(key, f"field {key!r} must be an integer >= {low}, got {v!r}")
        return v

    def length(key: str, allow_zero: bool = False) -> float:
        v = data.get(key)
        if v is None:
            raise fail(key, f"missing field {key!r} (m; a {kind} needs it)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise fail(key, f"field {key!r} must be a length in m, got {v!r}")
        if v < 0 or (v == 0 and not allow_zero):
            raise fail(key, f"field {key!r} must be {'non-negative' if allow_zero else 'positive'}"
                            f" (m), got {v!r}")
        if v > MAX_SIZE:
            raise fail(key, f"field {key!r} = {v!r} m is implausibly large (millimetres? "
                            "board files are in metres)")
        return float(v)

    def unused(*keys: str) -> None:
        for key in keys:
            if key in data:
                raise fail(key, f"field {key!r} does not apply to a {kind}")

    flags = data.get("detector_flags")
    if flags is not None:
        if kind != "chessboard":
            raise fail("detector_flags", "field 'detector_flags' applies to a chessboard only")
        if not isinstance(flags, list) or not all(isinstance(f, str) for f in flags) \
                or sorted(set(flags) - set(DETECTOR_FLAGS)):
            raise fail("detector_flags", "field 'detector_flags' must be a list of "
                       f"{', '.join(DETECTOR_FLAGS)} (or [] for none), got {flags!r}")
        flags = tuple(sorted(set(flags)))
    if kind == "marker":
        unused("rows", "cols", "square", "marker", "separation", "first_id", "legacy_pattern")
        marker_id, size = integer("id", 0), length("size")
    else:
        unused("id", "size")
    # a chessboard needs 3 inner corners a side (OpenCV's pattern must be > 2 each way); a
    # ChArUco board 3 squares (inner corners not on one line); a marker grid one marker
    low = 1 if kind in MARKERS else {"charuco": 3}.get(kind, 4)
    rows, cols = (1, 1) if kind == "marker" else (integer("rows", low), integer("cols", low))
    sigma = data.get("corner_sigma")
    if sigma is not None and (isinstance(sigma, bool) or not isinstance(sigma, (int, float))
                              or not math.isfinite(sigma) or not 0 < sigma <= 10):
        raise fail("corner_sigma", f"field 'corner_sigma' must be in (0, 10] px, got {sigma!r}")
    legacy = data.get("legacy_pattern", False)
    if not isinstance(legacy, bool):
        raise fail("legacy_pattern", f"field 'legacy_pattern' must be true or false, got {legacy!r}")
    common = dict(kind=kind, rows=rows, cols=cols, path=path,
                  corner_sigma=None if sigma is None else float(sigma))
    if kind == "chessboard":
        unused("marker", "separation", "dictionary", "first_id", "legacy_pattern")
        if (rows + cols) % 2 == 0:
            raise fail("rows", f"a {rows} x {cols} chessboard looks the same turned by half a "
                               "turn: make one of rows, cols even and the other odd (squares)")
        return BoardGeometry(square=length("square"), detector_flags=flags, **common)
    name = data.get("dictionary")
    if name is None:
        raise fail("dictionary", f"missing field 'dictionary' (a {kind} needs it)")
    key = dictionary_key(name) if isinstance(name, str) else None
    if key is None:
        raise fail("dictionary", f"unknown dictionary {name!r} (e.g. DICT_5X5_100, "
                                 "DICT_APRILTAG_36h11; see docs/vision.md)")
    first = marker_id if kind == "marker" else integer("first_id", 0, default=0)
    if kind == "marker":
        geo = BoardGeometry(marker=size, dictionary=key, first_id=first, **common)
    elif kind == "charuco":
        unused("separation")
        square, marker = length("square"), length("marker")
        if marker >= square:
            raise fail("marker", f"the marker ({marker:g} m) must be smaller than the square "
                                 f"({square:g} m) it sits in")
        geo = BoardGeometry(square=square, marker=marker, dictionary=key, first_id=first,
                            legacy_pattern=legacy, **common)
    else:
        unused("square", "legacy_pattern")
        # one marker has no gap to keep: its separation may be 0 or left out
        single = common.get("rows") == 1 and common.get("cols") == 1
        sep = (length("separation", allow_zero=True) if "separation" in data else 0.0) \
            if single else length("separation")
        geo = BoardGeometry(marker=length("marker"), separation=sep,
                            dictionary=key, first_id=first, **common)
    available = _DICTS[key][1]
    if first + geo.n_markers > available:
        if kind == "marker":
            raise fail("id", f"marker id {first} is not in {name} (ids 0-{available - 1})")
        raise fail("rows", f"the board needs {geo.n_markers} markers from id {first}, but "
                           f"{name} has only {available}")
    return geo


def load_board(path: str | Path) -> BoardGeometry:
    """Read and check a board YAML file (see the module doc); VisionError naming the file,
    line and field otherwise."""
    from viscal.yamlfile import read_yaml

    doc = read_yaml(path, VisionError, what="board file")
    lines = {w[0]: line for w, line in doc.lines.items() if len(w) == 1}
    return board_from_dict(doc.data, str(path), lines)
