"""Marker-grid member of the board family: ArUco or AprilTag markers on a grid
(``cv2.aruco.GridBoard``, any of OpenCV's ArUco or AprilTag dictionaries).

Every detected marker of the board gives its four corners; markers of other ids are
ignored. OpenCV's marker corners (sub-pixel refinement) are refined again from the
markers' edges (:mod:`.edges`: OpenCV's are biased inwards by a quarter to half a pixel).

A single marker (``kind: marker``, a 1 x 1 grid) -- or a grid of which one marker is seen
-- gives four corners: enough for a pose (``min_corners`` is 4 here), solved by
``SOLVEPNP_IPPE_SQUARE`` with its second solution kept (:mod:`.pnp`). Several tags of
known ids on one rigid plate are a grid when they sit on a regular grid with consecutive
ids (``first_id``); markers of other ids in the image are ignored, and when none of the
board's is found the ids seen are named.
"""

from __future__ import annotations

import numpy as np

from viscal.vision.targets.base import BoardTarget
from viscal.vision.targets.edges import refine_marker_corners


def opencv_board(board):
    """The ``cv2.aruco.GridBoard`` of a grid :class:`BoardGeometry`."""
    import cv2

    ids = np.arange(board.first_id, board.first_id + board.n_markers, dtype=np.int32)
    # OpenCV refuses a zero separation (a single marker has none): a negligible one instead
    separation = board.separation or board.marker * (1 if board.n_markers == 1 else 1e-9)
    return cv2.aruco.GridBoard((board.cols, board.rows), board.marker, separation,
                               board.opencv_dictionary(), ids)


class MarkerGrid(BoardTarget):
    """Marker corners by ``cv2.aruco.ArucoDetector``, matched to the board by id."""

    detector_name = "aruco"

    def __init__(self, board, camera, min_corners: int = 4, **kw):
        import cv2

        super().__init__(board, camera, min_corners=min_corners, **kw)
        self.cv_board = opencv_board(board)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # then edges.py
        self.bits = board.opencv_dictionary().markerSize
        self.detector = cv2.aruco.ArucoDetector(board.opencv_dictionary(), params)
        # (markers, 4, 3) corners in the board frame, indexed by id - first_id
        self.marker_points = board.from_opencv(np.asarray(self.cv_board.getObjPoints()))

    def _corners(self, gray):
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return "no_board: no marker of the board's dictionary found"
        k = ids.ravel().astype(int) - self.board.first_id
        mine = (k >= 0) & (k < self.board.n_markers)
        if not mine.any():
            return f"no_board: {self.board.foreign_markers(ids)}"
        img = np.asarray(corners, float).reshape(-1, 4, 2)[mine]
        img = refine_marker_corners(gray, img, self.bits).reshape(-1, 2)
        obj = self.marker_points[k[mine]].reshape(-1, 3)
        return img, obj, np.repeat(k[mine] + self.board.first_id, 4)
