"""Fixtures of the faults family: a real rendered board image with its board and camera
files, shared by the board, camera and image surfaces."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

CAMERA = dict(width=480, height=360, fx=450.0, fy=450.0, cx=239.5, cy=179.5)
BOARD = "kind: chessboard\nrows: 6\ncols: 9\nsquare: 0.03\n"


@pytest.fixture(scope="session")
def board_files(tmp_path_factory):
    """(folder, image PNG, image JPEG, board YAML, camera YAML): a 6 x 9 chessboard rendered
    at 0.5 m, which find-board finds."""
    import cv2

    from viscal.sim.board import BoardRenderer, random_pose
    from viscal.vision.camera import PinholeCamera, save_camera
    from viscal.vision.targets import board_from_dict, load_board

    d = tmp_path_factory.mktemp("faults-board")
    (d / "board.yaml").write_text(BOARD)
    b = load_board(d / "board.yaml")
    cam = PinholeCamera(**CAMERA)
    save_camera(d / "camera.yaml", cam)
    rng = np.random.default_rng(3)
    t, R = random_pose(rng, b, cam, distance=(0.5, 0.5), tilt=0.2)
    img = BoardRenderer(board_from_dict({"kind": "chessboard", "rows": 6, "cols": 9,
                                         "square": 0.03}), cam, supersample=2).render(t, R, rng)
    cv2.imwrite(str(d / "board.png"), img)
    cv2.imwrite(str(d / "board.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    return d, d / "board.png", d / "board.jpg", d / "board.yaml", d / "camera.yaml"
