"""Depth images as drivers write them, and the SGBM stereo path."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from viscal.errors import VisionError
from viscal.sim.scene import Box, Plane, Scene, render_stereo_pair
from viscal.vision.camera import PinholeCamera, StereoRig
from viscal.vision.depth import (SGBMParams, compute_disparity, normalize_depth, read_depth,
                                 stereo_depth, write_depth)


def test_png_16uc1_millimetres(tmp_path):
    raw = np.array([[0, 1000, 1500], [65535, 1, 0]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), raw)
    z = read_depth(tmp_path / "d.png")
    assert z.dtype == np.float32
    assert np.isnan(z[0, 0]) and np.isnan(z[1, 2])
    assert np.allclose(z[0, 1:], [1.0, 1.5]) and np.isclose(z[1, 0], 65.535)
    assert np.isclose(read_depth(tmp_path / "d.png", depth_scale=0.0001)[0, 1], 0.1)


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(np.float64, (7, 9), elements=st.one_of(
    st.floats(0.001, 60.0, allow_nan=False), st.just(np.nan), st.just(0.0))))
def test_png_round_trip_to_the_millimetre(tmp_path_factory, z):
    path = tmp_path_factory.mktemp("d") / "d.png"
    write_depth(path, z)
    back = read_depth(path)
    gone = ~np.isfinite(z) | (z <= 0) | (np.rint(z * 1000) == 0)
    assert np.array_equal(np.isnan(back), gone)
    assert np.all(np.abs(back[~gone] - z[~gone]) <= 0.0005 + 1e-6)


@pytest.mark.parametrize("ext", [".npy", ".tiff", ".tif"])
def test_float_metres_round_trip(tmp_path, ext):
    z = np.array([[0.5, np.nan, 1.25], [2.0, 0.0, 3.5]], np.float32)
    write_depth(tmp_path / f"d{ext}", z)
    back = read_depth(tmp_path / f"d{ext}")
    assert back.dtype == np.float32
    assert np.array_equal(np.isnan(back), [[False, True, False], [False, True, False]])
    assert np.allclose(back[np.isfinite(back)], [0.5, 1.25, 2.0, 3.5])


def test_32fc1_no_data_values():
    z = normalize_depth(np.array([[np.inf, -1.0, 0.0, 1.0]], np.float32))
    assert np.isnan(z[0, :3]).all() and z[0, 3] == 1.0


def test_uint16_npy_is_millimetres(tmp_path):
    np.save(tmp_path / "d.npy", np.array([[1234, 0]], np.uint16))
    z = read_depth(tmp_path / "d.npy")
    assert np.isclose(z[0, 0], 1.234) and np.isnan(z[0, 1])


def test_bad_depth_files(tmp_path):
    with pytest.raises(VisionError, match="not found"):
        read_depth(tmp_path / "none.png")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(VisionError, match="cannot decode"):
        read_depth(tmp_path / "junk.png")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(VisionError, match="16-bit"):
        read_depth(tmp_path / "rgb.png")
    (tmp_path / "d.npy").write_bytes(b"garbage")
    with pytest.raises(VisionError, match=".npy"):
        read_depth(tmp_path / "d.npy")
    np.save(tmp_path / "c.npy", np.zeros((4, 4, 3), np.float32))
    with pytest.raises(VisionError, match="single-channel"):
        read_depth(tmp_path / "c.npy")
    (tmp_path / "d.jpg").write_bytes(b"x")
    with pytest.raises(VisionError, match="unknown depth format"):
        read_depth(tmp_path / "d.jpg")
    with pytest.raises(VisionError, match="16UC1"):
        write_depth(tmp_path / "far.png", np.full((2, 2), 100.0))


def test_sgbm_recovers_a_textured_plane():
    cam = PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5)
    rig = StereoRig(cam, 0.07)
    # a fronto-parallel wall at 1 m, seen through a (tiny, far) fixture placed out of view
    scene = Scene([5.0, 5.0, 1.0], 0.035, floor=Plane([0, 0, -1.0], -1.0))
    left, right, truth = render_stereo_pair(scene, rig, np.random.default_rng(3))
    assert left.dtype == np.uint8 and left.shape == (240, 320)
    z = stereo_depth(left, right, rig, SGBMParams(num_disparities=32))
    inner = z[20:-20, 60:-20]
    ok = np.isfinite(inner)
    assert ok.mean() > 0.8
    # SGBM pixel-locks: 18.375 px of disparity comes out near 18.19 px, 1 cm at 1 m
    assert abs(np.median(inner[ok]) - 1.0) < 0.02


def test_sgbm_parameter_errors():
    a = np.zeros((32, 64), np.uint8)
    with pytest.raises(VisionError, match="multiple of 16"):
        compute_disparity(a, a, SGBMParams(num_disparities=20))
    with pytest.raises(VisionError, match="odd"):
        compute_disparity(a, a, SGBMParams(block_size=4))
    with pytest.raises(VisionError, match="shape"):
        compute_disparity(a, a[:, :32])
    with pytest.raises(VisionError, match="uint8"):
        compute_disparity(a.astype(np.float32), a.astype(np.float32))
    cam = PinholeCamera(64, 32, 50, 50, 32, 16)
    with pytest.raises(VisionError, match="camera is 64x32"):
        stereo_depth(a[:, :32], a[:, :32], StereoRig(cam, 0.1))


def test_sgbm_box_depth_against_truth():
    cam = PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5)
    rig = StereoRig(cam, 0.07)
    scene = Scene([5.0, 5.0, 1.0], 0.035, floor=Plane([0, 0, -1.0], -1.4),
                  clutter=(Box([0.0, 0.0, 0.9], [0.12, 0.1, 0.05]),))
    left, right, truth = render_stereo_pair(scene, rig, np.random.default_rng(4))
    z = stereo_depth(left, right, rig, SGBMParams(num_disparities=32))
    face = (truth.labels == 4) & np.isfinite(z)
    assert face.sum() > 1000
    assert np.median(np.abs(z[face] - truth.depth[face])) < 0.015
