"""Faults of the camera file (issue 26): silently accepted cameras (distortion with
``distortion_model: none``, a ROS camera_matrix that is not a pinhole matrix, our format
mixed with a ROS key) and a misleading message (P with fx 0 called "missing")."""

from __future__ import annotations

import pytest

from faultcheck import refused, run
from viscal.errors import VisionError
from viscal.vision.camera import from_camera_info, load_camera

K = [450.0, 0.0, 239.5, 0.0, 450.0, 179.5, 0.0, 0.0, 1.0]
P = [450.0, 0.0, 239.5, 0.0, 0.0, 450.0, 179.5, 0.0, 0.0, 0.0, 1.0, 0.0]


def ros(k=K, p=P, d=(0.0,) * 5, extra="") -> str:
    def m(rows, cols, data):
        return f"\n  rows: {rows}\n  cols: {cols}\n  data: [{', '.join(map(str, data))}]"
    return ("image_width: 480\nimage_height: 360\ncamera_name: eye\n"
            f"camera_matrix:{m(3, 3, k)}\ndistortion_model: plumb_bob\n"
            f"distortion_coefficients:{m(1, 5, d)}\n"
            f"rectification_matrix:{m(3, 3, [1, 0, 0, 0, 1, 0, 0, 0, 1])}\n"
            f"projection_matrix:{m(3, 4, p)}\n{extra}")


OURS = ("viscal_camera: 1\nwidth: 480\nheight: 360\nfx: 450.0\nfy: 450.0\ncx: 239.5\n"
        "cy: 179.5\n")


def _k(i, v):
    k = list(K)
    k[i] = v
    return k


BAD = [
    # (file text, --rectified, words of the one line)
    (OURS + "distortion_model: none\ndistortion: [0.1, 0, 0, 0, 0]\n", False,
     ("line 9, column 'distortion'", "none")),
    (ros(k=_k(0, 0.0)), False, ("line 4, column 'camera_matrix'", "K[0,0]", "positive")),
    (ros(k=_k(4, -450.0)), False, ("column 'camera_matrix'", "K[1,1]")),
    (ros(k=_k(1, 3.0)), False, ("column 'camera_matrix'", "skew", "K[0,1]")),
    (ros(k=_k(8, 2.0)), False, ("column 'camera_matrix'", "K[2,2] must be 1")),
    (ros(k=_k(6, 0.5)), False, ("column 'camera_matrix'", "K[2,0] must be 0")),
    # K is checked even when P is the camera used (rectified)
    (ros(k=_k(1, 3.0)), True, ("column 'camera_matrix'", "skew")),
    # our format plus a ROS key: the pose moved from z 0.60 to 1.075 m
    (OURS + "camera_matrix: {rows: 3, cols: 3, data: [900.0, 0.0, 239.5, 0.0, 900.0, "
            "179.5, 0.0, 0.0, 1.0]}\n", False, ("viscal_camera", "one format per file")),
    (ros(extra="fx: 900.0\n"), False, ("column 'fx'", "one format per file")),
    (ros(extra="distorsion: [0.1]\n"), False, ("unknown field 'distorsion'",)),
    # campaign: "rectified camera requested but P is missing"
    (ros(p=[0.0] + P[1:]), True, ("column 'projection_matrix'", "P[0,0]", "positive")),
    (ros(p=P[:10] + [2.0, 0.0]), True, ("column 'projection_matrix'", "P[2,2] must be 1")),
    (ros(p=[0.0] * 12, d=(0.1, 0, 0, 0, 0)), True, ("P is missing (or all zero)",)),
]


@pytest.mark.parametrize("text,rectified,words", BAD)
def test_bad_camera_file_is_refused(board_files, tmp_path, capsys, text, rectified, words):
    _, png, _, board, _ = board_files
    c = tmp_path / "cam.yaml"
    c.write_text(text)
    line = refused(capsys, "find-board", png, "--board", board, "--camera", c,
                   *(["--rectified"] if rectified else []), words=(str(c), *words))
    assert "P is missing" not in line or "all zero" in line


def test_the_api_checks_k_whether_or_not_p_is_used():
    for k, msg in ((_k(0, 0.0), "K\\[0,0\\]"), (_k(1, 3.0), "skew"), (_k(8, 2.0), "K\\[2,2\\]")):
        for rectified in (None, True, False):
            with pytest.raises(VisionError, match=msg):
                from_camera_info(k, [0.0] * 5, None, P, 480, 360, rectified=rectified)


def test_good_files_still_load(tmp_path, board_files, capsys):
    """The neighbours on the accepted side: a camera_calibration file, an all-zero P (a
    driver's "unset") with the raw K, our file with distortion_model none and zeros, a
    vertical rig's P[1,3]."""
    (tmp_path / "ros.yaml").write_text(ros())
    assert load_camera(tmp_path / "ros.yaml").fx == 450.0
    (tmp_path / "unset-p.yaml").write_text(ros(p=[0.0] * 12))
    assert load_camera(tmp_path / "unset-p.yaml").fx == 450.0
    (tmp_path / "none.yaml").write_text(OURS + "distortion_model: none\ndistortion: [0, 0, 0, 0, 0]\n")
    assert load_camera(tmp_path / "none.yaml").distortion == ()
    (tmp_path / "vert.yaml").write_text(ros(p=P[:7] + [-31.5] + P[8:]))
    assert load_camera(tmp_path / "vert.yaml", rectified=True).fy == 450.0
    _, png, _, board, _ = board_files
    code, out, err = run(capsys, "find-board", png, "--board", board, "--camera",
                         tmp_path / "ros.yaml")
    assert code == 0, err


def test_a_fifo_as_the_camera_file_never_blocks(board_files, tmp_path):
    import os

    from faultcheck import run_sub
    _, png, _, board, _ = board_files
    os.mkfifo(tmp_path / "cam.yaml")
    r = run_sub("find-board", png, "--board", board, "--camera", tmp_path / "cam.yaml",
                timeout=60)
    assert r.returncode == 2 and "FIFO" in r.stderr and "camera file" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
