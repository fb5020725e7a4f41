"""Faults of the board file (issue 26): boards the loader passed that OpenCV then refused
with a traceback; the loader now refuses them with file, line and field."""

from __future__ import annotations

import pytest

from faultcheck import refused, run
from viscal.errors import VisionError
from viscal.vision.targets import board_from_dict, make_target
from viscal.vision.camera import PinholeCamera

CAM = PinholeCamera(480, 360, 450.0, 450.0, 239.5, 179.5)

BAD = [
    # campaign: find-board raised cv2.error (pattern must be > 2 inner corners a side)
    ("kind: chessboard\nrows: 3\ncols: 4\nsquare: 0.03\n", 2, "rows", ">= 4"),
    ("kind: chessboard\nrows: 6\ncols: 3\nsquare: 0.03\n", 3, "cols", ">= 4"),
    # campaign: SystemError from cv2.aruco.GridBoard
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: 0\ndictionary: DICT_4X4_50\n",
     5, "separation", "positive"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: -0.01\ndictionary: DICT_4X4_50\n",
     5, "separation", "positive"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: 0.0\ndictionary: DICT_4X4_50\n",
     5, "separation", "positive"),
    ("kind: charuco\nrows: 2\ncols: 5\nsquare: 0.04\nmarker: 0.03\ndictionary: DICT_4X4_50\n",
     2, "rows", ">= 3"),
]


@pytest.mark.parametrize("text,line,field,words", BAD)
def test_bad_board_is_refused_by_the_loader(board_files, tmp_path, capsys, text, line,
                                             field, words):
    _, png, _, _, cam = board_files
    b = tmp_path / "b.yaml"
    b.write_text(text)
    refused(capsys, "find-board", png, "--board", b, "--camera", cam,
            words=(f"{b}, line {line}, column {field!r}", words))


@pytest.mark.parametrize("spec", [
    dict(kind="chessboard", rows=4, cols=5, square=0.03),
    dict(kind="grid", rows=1, cols=2, marker=0.05, separation=0.001, dictionary="DICT_4X4_50"),
    dict(kind="charuco", rows=3, cols=4, square=0.04, marker=0.03, dictionary="DICT_4X4_50"),
])
def test_smallest_boards_the_loader_accepts_reach_opencv_without_error(spec):
    """The neighbours on the accepted side: OpenCV builds and searches them (no board in a
    blank image is a typed 'no_board', not an exception)."""
    import numpy as np

    res = make_target(board_from_dict(spec), CAM).detect(np.full((360, 480), 128, np.uint8))
    assert not res.valid and res.reason in ("no_board", "too_few_corners")


@pytest.mark.parametrize("value", ["nan", "-1", "0", "inf", "-inf"])
def test_max_rms_must_be_a_positive_number(board_files, capsys, value):
    """campaign: --max-rms nan disabled the check; -1 and 0 read as 'no board found'."""
    _, png, _, board, cam = board_files
    refused(capsys, "find-board", png, "--board", board, "--camera", cam, f"--max-rms={value}",
            words=("--max-rms", "positive"))
    with pytest.raises(VisionError, match="max_rms_px"):
        make_target(board_from_dict(dict(kind="chessboard", rows=6, cols=9, square=0.03)),
                    CAM, max_rms_px=float(value))


def test_the_intact_board_image_gives_a_pose(board_files, capsys):
    _, png, jpg, board, cam = board_files
    for img in (png, jpg):
        code, out, err = run(capsys, "find-board", img, "--board", board, "--camera", cam,
                             "--max-rms", "3")
        assert code == 0, err
        assert "board pose in the camera frame" in out


def test_a_fifo_or_folder_as_the_board_file_is_named_and_never_blocks(board_files, tmp_path):
    """A neighbour of the image FIFO: every text reader (viscal.fileio.read_input) refuses
    a FIFO made with mkfifo instead of waiting for a writer (subprocess with a timeout)."""
    import os

    from faultcheck import run_sub
    _, png, _, _, cam = board_files
    os.mkfifo(tmp_path / "b.yaml")
    for board, words in ((tmp_path / "b.yaml", "FIFO"), (tmp_path, "folder")):
        r = run_sub("find-board", png, "--board", board, "--camera", cam, timeout=60)
        assert r.returncode == 2 and words in r.stderr and "board file" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
