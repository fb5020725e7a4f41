"""Chessboard member of the board family: OpenCV's ``findChessboardCornersSB``.

The detector returns the ``(rows-1) x (cols-1)`` inner corners row by row, but from any of
the four corners of the grid. The order is made canonical here (the board frame of
:mod:`.geometry` fixed to the printed board): a mirrored order (the grid's columns and
rows forming a left-handed pair in the image) is flipped top to bottom, then the grey
level at the centres of the inner squares decides between the order and its half turn --
the top-left square is black, and one of ``rows``, ``cols`` even and the other odd makes
the half-turned board's colours differ.

**Detectors.** By default a fallback chain, the first valid board kept
(:meth:`~.base.BoardTarget.detect`; ``BoardPose.detector`` names the one that found it):
``findChessboardCornersSB`` with flags 0 (``sb``), then ``CALIB_CB_EXHAUSTIVE``
(``sb+exhaustive``), then ``NORMALIZE_IMAGE | EXHAUSTIVE`` (``sb+normalize+exhaustive``),
then the classic ``findChessboardCorners`` (adaptive threshold, normalised) with
``cornerSubPix`` (``classic``). On real images each flag set finds boards another misses:
normalise alone found 7 of 30 boards of one real 28 x 17 set where flags 0 and exhaustive
found 30 of 30, and 3 of 20 of an 11 x 8 set were found only without normalise|exhaustive
(docs/vision.md). The board file's ``detector_flags`` (e.g. ``[exhaustive]``) replaces the
chain by ``findChessboardCornersSB`` with exactly those flags.
"""

from __future__ import annotations

import numpy as np

from viscal.vision.targets.base import BoardTarget


def _sample(gray: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Grey levels at (M, 2) sub-pixel points (nearest pixel, clipped to the image)."""
    u = np.clip(np.rint(points[:, 0]).astype(int), 0, gray.shape[1] - 1)
    v = np.clip(np.rint(points[:, 1]).astype(int), 0, gray.shape[0] - 1)
    return gray[v, u].astype(float)


def canonical_order(grid: np.ndarray, gray: np.ndarray) -> np.ndarray:
    """The (R, C, 2) corner grid reordered so that [0, 0] is the corner next to the black
    top-left square, rows run down the board and columns to the right (see module doc)."""
    a, b = grid[0, 1] - grid[0, 0], grid[1, 0] - grid[0, 0]
    if a[0] * b[1] - a[1] * b[0] < 0:  # mirrored: rows upwards
        grid = grid[::-1]
    centres = (grid[:-1, :-1] + grid[1:, 1:] + grid[:-1, 1:] + grid[1:, :-1]) / 4
    i, j = np.mgrid[:centres.shape[0], :centres.shape[1]]
    level = _sample(gray, centres.reshape(-1, 2))
    black = ((i + j) % 2 == 0).ravel()
    if level[~black].mean() < level[black].mean():
        grid = grid[::-1, ::-1]
    return grid


def refine_saddles(gray: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The corners (R, C, 2) refined as saddle points by ``cv2.cornerSubPix`` in a window
    of half-size 0.3 of the local square (2-10 px). On rendered boards this lowered the
    corner error from 0.06-0.10 px to 0.03-0.07 px where ``findChessboardCornersSB``'s own
    accuracy mode left it high."""
    import cv2

    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=0), axis=-1).ravel(),
                            np.linalg.norm(np.diff(grid, axis=1), axis=-1).ravel()])
    half = int(np.clip(round(0.3 * float(np.median(steps))), 2, 10))
    pts = np.ascontiguousarray(grid.reshape(-1, 1, 2), np.float32)
    out = cv2.cornerSubPix(gray, pts, (half, half), (-1, -1),
                           (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
    out = out.reshape(grid.shape).astype(float)
    moved = np.linalg.norm(out - grid, axis=-1)
    return np.where((moved < 0.5 * half)[..., None], out, grid)


CHAIN = ("sb", "sb+exhaustive", "sb+normalize+exhaustive", "classic")


def sb_flags(names) -> int:
    """OpenCV's ``CALIB_CB_*`` bits of flag names (``normalize``, ``exhaustive``, ``accuracy``)."""
    import cv2

    from viscal.vision.targets.geometry import DETECTOR_FLAGS

    out = 0
    for n in names:
        out |= getattr(cv2, DETECTOR_FLAGS[n])
    return out


class Chessboard(BoardTarget):
    """Chessboard corners by ``cv2.findChessboardCornersSB`` and the classic detector in
    a fallback chain (module doc), then refined as saddle points (``subpix``,
    :func:`refine_saddles`; always after the classic detector). ``flags`` (OpenCV's
    ``CALIB_CB_*`` bits) or the board file's ``detector_flags``: one SB detector with
    those flags instead of the chain. OpenCV's ``CALIB_CB_ACCURACY`` is not in the chain:
    after the saddle refinement it changed no corner (median 0.029 px, max 0.056 px on 8
    rendered 1024 x 768 views either way) and took 3x as long (1.6 s vs 0.57 s per view
    on a loaded 2-core machine)."""

    def __init__(self, board, camera, flags: int | None = None, subpix: bool = True, **kw):
        super().__init__(board, camera, **kw)
        self.subpix = bool(subpix)
        if flags is not None:
            self.chain = ((f"sb flags={int(flags)}", int(flags)),)
        elif board.detector_flags is not None:
            self.chain = (("+".join(("sb", *board.detector_flags)),
                           sb_flags(board.detector_flags)),)
        else:
            self.chain = tuple((name, None if name == "classic" else
                                sb_flags(name.split("+")[1:])) for name in CHAIN)
        self.pattern = (board.cols - 1, board.rows - 1)
        self.object_points = board.chessboard_corners()

    def _candidates(self, gray):
        for name, flags in self.chain:
            yield name, self._found(gray, flags)

    def _found(self, gray, flags: int | None):
        import cv2

        if flags is None:  # the classic detector
            found, corners = cv2.findChessboardCorners(
                gray, self.pattern,
                flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        else:
            found, corners = cv2.findChessboardCornersSB(gray, self.pattern, flags=flags)
        if not found or corners is None:
            return f"no_board: no {self.pattern[0]} x {self.pattern[1]} chessboard corner grid found"
        grid = corners.reshape(self.pattern[1], self.pattern[0], 2).astype(float)
        grid = canonical_order(grid, gray)
        if self.subpix or flags is None:
            grid = refine_saddles(gray, grid)
        return grid.reshape(-1, 2), self.object_points, np.arange(len(self.object_points))

    def _corners(self, gray):
        return self._found(gray, self.chain[0][1])
