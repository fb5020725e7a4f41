"""Cameras: projection / back-projection, YAML files, ROS CameraInfo import."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from viscal.errors import VisionError
from viscal.vision.camera import (PinholeCamera, StereoRig, camera_from_dict, camera_to_dict,
                                  from_camera_info, load_camera, load_stereo_rig, save_camera)

CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)

ROS_YAML = """\
image_width: 640
image_height: 480
camera_name: head_left
camera_matrix:
  rows: 3
  cols: 3
  data: [520.5, 0.0, 321.2, 0.0, 519.8, 241.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.12, 0.05, 0.001, -0.0005, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [510.0, 0.0, 320.0, 0.0, 0.0, 510.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

finite = dict(allow_nan=False, allow_infinity=False)


def cameras(distortion: bool):
    dist = st.tuples(st.floats(-0.2, 0.2, **finite), st.floats(-0.05, 0.05, **finite),
                     st.floats(-0.002, 0.002, **finite), st.floats(-0.002, 0.002, **finite),
                     st.floats(-0.01, 0.01, **finite)) if distortion else st.just(())
    return st.builds(PinholeCamera, st.integers(16, 2000), st.integers(16, 2000),
                     st.floats(100, 2000, **finite), st.floats(100, 2000, **finite),
                     st.floats(-50, 700, **finite), st.floats(-50, 500, **finite), dist)


@settings(max_examples=200, deadline=None)
@given(cam=cameras(False), x=st.floats(-2, 2, **finite), y=st.floats(-2, 2, **finite),
       z=st.floats(0.05, 20, **finite))
def test_project_backproject_round_trip(cam, x, y, z):
    p = np.array([x, y, z])
    uv = cam.project(p)
    back = cam.backproject(uv[0], uv[1], z)
    assert np.allclose(back, p, atol=1e-9 * max(1.0, abs(x), abs(y), z))


@settings(max_examples=200, deadline=None)
@given(cam=cameras(True), x=st.floats(-0.5, 0.5, **finite), y=st.floats(-0.4, 0.4, **finite),
       z=st.floats(0.2, 5, **finite))
def test_round_trip_with_distortion(cam, x, y, z):
    # within ~27 deg of the axis, where mild plumb_bob distortion is invertible
    p = np.array([x * z, y * z, z])
    uv = cam.project(p)
    back = cam.backproject(uv[0], uv[1], z)
    assert np.allclose(back, p, atol=1e-7 * z)


def test_distortion_moves_points_and_pixel_rays_undo_it():
    cam = PinholeCamera(640, 480, 500, 500, 320, 240, (-0.2, 0.05, 0, 0, 0))
    p = np.array([0.3, -0.2, 1.0])
    assert not np.allclose(cam.project(p), CAM.project(p), atol=1.0)
    uv = cam.project(p)
    rays = cam.pixel_rays()
    u, v = int(round(uv[0])), int(round(uv[1]))
    direct = cam.backproject(u, v, 1.0)
    assert np.allclose(rays[v, u], direct[:2], atol=1e-12)


def test_projection_of_points_behind_is_nan():
    uv = CAM.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert np.all(np.isnan(uv[0])) and np.allclose(uv[1], [319.5, 239.5])


def test_depth_to_points_uses_z_not_range():
    depth = np.full(CAM.shape, 2.0, np.float32)
    pts = CAM.depth_to_points(depth)
    assert np.allclose(pts[..., 2], 2.0)
    assert np.allclose(pts[0, 0], [(0 - 319.5) / 525 * 2, (0 - 239.5) / 525 * 2, 2.0])
    with pytest.raises(VisionError, match="camera is 640x480"):
        CAM.depth_to_points(np.zeros((240, 320)))


def test_sphere_pixel_count_matches_rendered_area():
    from viscal.sim.scene import Scene, render_depth

    for c in ([0.0, 0.0, 1.0], [0.3, -0.2, 0.8], [-0.4, 0.3, 1.5]):
        depth, _ = render_depth(Scene(c, 0.035), CAM, np.random.default_rng(0), noise=None)
        n = np.isfinite(depth).sum()
        assert abs(n - CAM.sphere_pixel_count(c, 0.035)) / n < 0.03


def test_sphere_window_contains_sphere_image():
    from viscal.sim.scene import Scene, render_depth

    c = [0.25, 0.15, 0.7]
    depth, _ = render_depth(Scene(c, 0.05), CAM, np.random.default_rng(0), noise=None)
    v, u = np.nonzero(np.isfinite(depth))
    u0, v0, u1, v1 = CAM.sphere_window(c, 0.05)
    assert u0 <= u.min() and u.max() < u1 and v0 <= v.min() and v.max() < v1
    assert CAM.sphere_window([0, 0, -1], 0.1) is None
    assert CAM.sphere_window([50, 0, 1], 0.1) is None


@settings(max_examples=100, deadline=None)
@given(cam=cameras(True), baseline=st.one_of(st.none(), st.floats(0.01, 1.0, **finite)),
       name=st.text(alphabet="abcdefghij_-0123456789", max_size=12))
def test_yaml_round_trip(tmp_path_factory, cam, baseline, name):
    cam = cam.with_name(name)
    path = tmp_path_factory.mktemp("cam") / "cam.yaml"
    save_camera(path, cam, baseline=baseline)
    back = load_camera(path)
    assert back == cam
    data = yaml.safe_load(path.read_text())
    assert camera_from_dict(data)[1] == baseline


def test_ros_camera_info_yaml(tmp_path):
    path = tmp_path / "left.yaml"
    path.write_text(ROS_YAML)
    raw = load_camera(path)
    assert (raw.width, raw.height, raw.fx, raw.fy, raw.cx, raw.cy) == (640, 480, 520.5, 519.8,
                                                                        321.2, 241.7)
    assert raw.distortion == (-0.12, 0.05, 0.001, -0.0005, 0.0)
    assert raw.name == "head_left"
    rect = load_camera(path, rectified=True)
    assert (rect.fx, rect.cx, rect.distortion) == (510.0, 320.0, ())


def test_ros_right_camera_gives_baseline(tmp_path):
    text = ROS_YAML.replace("data: [510.0, 0.0, 320.0, 0.0,", "data: [510.0, 0.0, 320.0, -61.2,")
    path = tmp_path / "right.yaml"
    path.write_text(text)
    rig = load_stereo_rig(path)
    assert math.isclose(rig.baseline, 0.12) and rig.left.fx == 510.0 and not rig.left.distortion


@settings(max_examples=200, deadline=None)
@given(fx=st.floats(100, 2000, **finite), fy=st.floats(100, 2000, **finite),
       cx=st.floats(0, 1000, **finite), cy=st.floats(0, 1000, **finite),
       d=st.lists(st.floats(-0.3, 0.3, **finite), min_size=5, max_size=5),
       baseline=st.floats(0.01, 1.0, **finite), w=st.integers(1, 4000), h=st.integers(1, 4000))
def test_camera_info_fields(fx, fy, cx, cy, d, baseline, w, h):
    K = [fx, 0, cx, 0, fy, cy, 0, 0, 1]
    P = [fx, 0, cx, -fx * baseline, 0, fy, cy, 0, 0, 0, 1, 0]
    cam, b = from_camera_info(K, d, [1, 0, 0, 0, 1, 0, 0, 0, 1], P, w, h)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (fx, fy, cx, cy, w, h)
    assert cam.distortion == (tuple(d) if any(d) else ())
    assert math.isclose(b, baseline, rel_tol=1e-9)
    rect, _ = from_camera_info(K, d, None, P, w, h, rectified=True)
    assert rect.distortion == () and rect.fx == fx


def test_camera_info_lowercase_ros2_keys():
    cam, b = camera_from_dict({"width": 640, "height": 480, "k": [500, 0, 320, 0, 500, 240, 0, 0, 1],
                               "d": [], "p": [500, 0, 320, 0, 0, 500, 240, 0, 0, 0, 1, 0]})
    assert cam.fx == 500 and b is None


@pytest.mark.parametrize("text, field", [
    ("viscal_camera: 1\nwidth: 640\nheight: 480\nfx: abc\nfy: 525\ncx: 1\ncy: 1\n", "fx"),
    ("viscal_camera: 1\nwidth: 640\nheight: 480\nfy: 525\ncx: 1\ncy: 1\n", "fx"),
    ("viscal_camera: 1\nwidth: -3\nheight: 480\nfx: 1\nfy: 525\ncx: 1\ncy: 1\n", "width"),
    ("viscal_camera: 1\nwidth: 640\nheight: 480\nfx: -5\nfy: 525\ncx: 1\ncy: 1\n", "fx"),
    ("viscal_camera: 1\nwidth: 640\nheight: 480\nfx: 5\nfy: 525\ncx: 1\ncy: 1\nbaseline: 0\n",
     "baseline"),
    ("viscal_camera: 7\nwidth: 640\nheight: 480\nfx: 5\nfy: 525\ncx: 1\ncy: 1\n", "viscal_camera"),
    (ROS_YAML.replace("data: [520.5, 0.0, 321.2, 0.0, 519.8, 241.7, 0.0, 0.0, 1.0]",
                      "data: [520.5, 0.0, 321.2]"), "camera_matrix"),
    (ROS_YAML.replace("image_width: 640", "image_width: wide"), "image_width"),
])
def test_malformed_camera_yaml_names_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(VisionError) as info:
        load_camera(path)
    assert info.value.column == field
    assert field in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_malformed_yaml_syntax_and_missing_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("width: [640\nheight: 480\n")
    with pytest.raises(VisionError, match="not valid YAML") as info:
        load_camera(path)
    assert info.value.line is not None
    with pytest.raises(VisionError, match="not found"):
        load_camera(tmp_path / "nope.yaml")
    path.write_text("- 1\n- 2\n")
    with pytest.raises(VisionError, match="mapping"):
        load_camera(path)


def test_field_errors_carry_the_line(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text("viscal_camera: 1\nwidth: 640\nheight: 480\nfx: 525\nfy: [1]\ncx: 1\ncy: 1\n")
    with pytest.raises(VisionError) as info:
        load_camera(path)
    assert info.value.line == 5 and info.value.column == "fy"


def test_stereo_rig_depth_disparity():
    rig = StereoRig(CAM, 0.07)
    z = np.array([0.5, 1.0, 2.0, np.nan])
    d = rig.depth_to_disparity(z)
    assert np.allclose(d[:3], 525 * 0.07 / z[:3]) and np.isnan(d[3])
    assert np.allclose(rig.disparity_to_depth(d)[:3], z[:3], rtol=1e-6)
    assert np.isnan(rig.disparity_to_depth(np.array([0.0, -1.0]))).all()
    with pytest.raises(VisionError):
        StereoRig(CAM, -0.1)


def test_camera_validation():
    with pytest.raises(VisionError, match="fx"):
        PinholeCamera(640, 480, 0.0, 525, 320, 240)
    with pytest.raises(VisionError, match="width"):
        PinholeCamera(0, 480, 525, 525, 320, 240)
    assert camera_to_dict(CAM)["fx"] == 525.0
