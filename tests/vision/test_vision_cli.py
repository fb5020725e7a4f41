"""``viscal find-ball`` end to end: real files, the real console command."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from viscal.cli import main
from viscal.sim.scene import Plane, Scene, render_depth
from viscal.vision.camera import PinholeCamera, save_camera
from viscal.vision.depth import write_depth

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5, name="head_left")
C = np.array([0.05, -0.03, 0.95])

ROS = """\
image_width: 640
image_height: 480
camera_name: head_left
camera_matrix: {rows: 3, cols: 3, data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.0, 0.0, 0.0, 0.0, 0.0]}
rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
projection_matrix: {rows: 3, cols: 4, data: [525.0, 0, 319.5, 0, 0, 525.0, 239.5, 0, 0, 0, 1, 0]}
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("findball")
    depth, _ = render_depth(Scene(C, 0.035, floor=Plane([0, 0, -1.0], -2.0)), CAM,
                            np.random.default_rng(0), noise=None)
    write_depth(d / "depth.png", depth)
    write_depth(d / "depth.npy", depth)
    save_camera(d / "cam.yaml", CAM)
    (d / "ros.yaml").write_text(ROS)
    small = PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5)
    save_camera(d / "small.yaml", small)
    write_depth(d / "nan.npy", np.full((480, 640), np.nan, np.float32))
    return d


def seed_arg(off=(0.05, -0.04, 0.06)):
    s = C + np.array(off)
    return "--seed=" + ",".join(f"{v:.4f}" for v in s)


def test_find_ball_json(files, capsys):
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               seed_arg(), "--radius", "0.035", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["valid"] is True and out["reason"] is None
    # 16UC1 millimetres: the centre is good to well under a millimetre
    assert np.linalg.norm(np.array(out["center"]) - C) < 5e-4
    for key in ("n_points", "rms", "inlier_ratio", "margin"):
        assert key in out


def test_find_ball_ros_camera_info_and_npy(files, capsys):
    rc = main(["find-ball", str(files / "depth.npy"), "--camera", str(files / "ros.yaml"),
               seed_arg(), "--radius", "0.035"])
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("valid: centre")


def test_find_ball_debug_png(files, capsys):
    png = files / "dbg.png"
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               seed_arg(), "--radius", "0.035", "--debug", str(png)])
    assert rc == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] == 480 and img.shape[1] > 640
    # red marks on the left panel near the projected centre, blue near the seed
    u, v = CAM.project(C)
    patch = img[int(v) - 3:int(v) + 4, int(u) - 3:int(u) + 4].reshape(-1, 3)
    assert np.any((patch[:, 2] > 200) & (patch[:, 0] < 80))


def test_invalid_result_exit_code_1(files, capsys):
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               seed_arg(), "--radius", "0.06", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["valid"] is False and out["reason"]


@pytest.mark.parametrize("args, message", [
    (["--camera", "small.yaml"], "camera is 320x240"),
    (["--seed=0,0,-1"], "behind the camera"),
    (["--seed=0,0"], "--seed must be X,Y,Z"),
    (["--radius", "-1"], "--radius must be positive"),
    (["--camera", "missing.yaml"], "not found"),
])
def test_bad_input_is_one_line_exit_2(files, capsys, args, message):
    base = {"--camera": str(files / "cam.yaml"), "--radius": "0.035"}
    argv = ["find-ball", str(files / "depth.png"), seed_arg()]
    for k, v in base.items():
        if k not in args:
            argv += [k, v]
    argv += [str(files / a) if a.endswith(".yaml") else a for a in args]
    argv = [a for a in argv if not (a.startswith("--seed=") and any(x.startswith("--seed=")
                                                                    for x in args) and a not in args)]
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert message in err and "\n" not in err and err.startswith("viscal find-ball: error:")


def test_all_nan_depth(files, capsys):
    rc = main(["find-ball", str(files / "nan.npy"), "--camera", str(files / "cam.yaml"),
               seed_arg(), "--radius", "0.035"])
    assert rc == 2 and "no valid pixels" in capsys.readouterr().err


def test_installed_command_end_to_end(files):
    ok = subprocess.run([VISCAL, "find-ball", str(files / "depth.png"), "--camera",
                         str(files / "ros.yaml"), seed_arg(), "--radius", "0.035", "--json"],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["valid"] is True
    bad = subprocess.run([VISCAL, "find-ball", str(files / "depth.png"), "--camera",
                          str(files / "small.yaml"), seed_arg(), "--radius", "0.035"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "camera is 320x240" in lines[0] and "Traceback" not in bad.stderr


def test_intensity_of_the_wrong_size(files, capsys):
    cv2.imwrite(str(files / "small.png"), np.zeros((240, 320), np.uint8))
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               seed_arg(), "--radius", "0.035", "--debug", str(files / "x.png"),
               "--intensity", str(files / "small.png")])
    assert rc == 2 and "camera is 640x480" in capsys.readouterr().err


def test_debug_view_of_a_run_that_stopped_early(files):
    from viscal.vision.ballfinder import BallFinder
    from viscal.vision.debug import debug_image
    from viscal.vision.depth import read_depth

    depth = read_depth(files / "depth.png")
    res = BallFinder(CAM, 0.035).find(depth, [0.0, -1.0, 0.5], debug=True)
    assert res.reason == "no_points" and res.debug is None
    img = debug_image(depth, CAM, res)
    assert img.shape[0] == 480 and img.dtype == np.uint8
    intensity = np.full((480, 640), 128, np.uint8)
    assert debug_image(depth, CAM, res, intensity=intensity).shape == img.shape


def test_find_ball_negative_seed_as_two_words(files, capsys):
    """``--seed -0.1,0.2,1``: argparse would take the value for an option (issue 12)."""
    seed = C + np.array([-0.07, -0.04, 0.06])          # x = -0.02 m
    words = ["--seed", ",".join(f"{v:.4f}" for v in seed)]
    assert words[1].startswith("-")
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               *words, "--radius", "0.035", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["valid"] is True
    rc = main(["find-ball", str(files / "depth.png"), "--camera", str(files / "cam.yaml"),
               "--seed", "-0.1,0.2,-1", "--radius", "0.035"])
    assert rc == 2 and "behind the camera" in capsys.readouterr().err
