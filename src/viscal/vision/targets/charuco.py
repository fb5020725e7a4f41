"""ChArUco member of the board family: OpenCV's ``cv2.aruco.CharucoDetector``.

The markers identify every chessboard corner, so a partly hidden board still gives a pose
and its orientation is never ambiguous. Corners (ids) come from ``detectBoard``; their
positions from the board's ``getChessboardCorners`` converted to the board frame of
:mod:`.geometry`.
"""

from __future__ import annotations

import numpy as np

from viscal.vision.targets.base import BoardTarget


def opencv_board(board):
    """The ``cv2.aruco.CharucoBoard`` of a charuco :class:`BoardGeometry`."""
    import cv2

    ids = np.arange(board.first_id, board.first_id + board.n_markers, dtype=np.int32)
    b = cv2.aruco.CharucoBoard((board.cols, board.rows), board.square, board.marker,
                               board.opencv_dictionary(), ids)
    b.setLegacyPattern(board.legacy_pattern)
    return b


class Charuco(BoardTarget):
    """ChArUco corners by ``cv2.aruco.CharucoDetector.detectBoard`` (sub-pixel corner
    refinement of the markers)."""

    detector_name = "charuco"

    def __init__(self, board, camera, **kw):
        import cv2

        super().__init__(board, camera, **kw)
        self.cv_board = opencv_board(board)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.CharucoDetector(self.cv_board, cv2.aruco.CharucoParameters(),
                                                  params)
        self.corner_points = board.from_opencv(self.cv_board.getChessboardCorners())

    def _corners(self, gray):
        corners, ids, marker_corners, marker_ids = self.detector.detectBoard(gray)
        if ids is None or len(ids) == 0:
            n = 0 if marker_ids is None else len(marker_ids)
            if n == 0:
                return "no_board: no marker of the board's dictionary found"
            if not np.isin(np.ravel(marker_ids), self.board.ids).any():
                return f"no_board: {self.board.foreign_markers(marker_ids)}"
            return f"too_few_corners: {n} markers but no ChArUco corner interpolated"
        ids = ids.ravel().astype(int)
        return corners.reshape(-1, 2).astype(float), self.corner_points[ids], ids
