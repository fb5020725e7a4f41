"""BallFinder: accuracy, the validity flag and its reasons, bad input."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viscal.errors import VisionError
from viscal.sim.scene import (Box, Capsule, Plane, Scene, Sphere, StereoNoise, perturbed_seed,
                              random_scene, render_depth)
from viscal.vision.ballfinder import BallFinder, BallFinderParams, DepthNoiseModel, find_ball
from viscal.vision.camera import PinholeCamera

CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)
R = 0.035
NOISE = StereoNoise()                      # baseline 7 cm, 0.1 px disparity noise
MODEL = DepthNoiseModel.from_stereo(525.0, NOISE.baseline, NOISE.disparity_sigma)
FINDER = BallFinder(CAM, R, noise=MODEL)
WALL = Plane([0, 0, -1.0], -2.5)


def render(scene, noise=NOISE, seed=0):
    return render_depth(scene, CAM, np.random.default_rng(seed), noise)[0]


def test_exact_on_clean_depth_from_a_seed_15_cm_off():
    c = np.array([0.1, -0.05, 1.0])
    depth = render(Scene(c, R, floor=WALL), None)
    for off in ([0.15, 0, 0], [0, 0, -0.15], [0.0, 0.1, 0.1], [-0.08, -0.08, 0.08]):
        res = FINDER.find(depth, c + np.array(off))
        assert res.valid, res.detail
        assert np.linalg.norm(res.center - c) < 2e-5
        assert res.reason is None and res.detail == "ok"
        assert res.rms < 1e-5 and res.inlier_ratio > 0.99 and res.margin > 0.5
        assert abs(res.radius_fit - R) < 1e-4


def test_noisy_depth_reaches_millimetre_accuracy_with_honest_uncertainty():
    c = np.array([-0.05, 0.04, 1.0])
    errs, sig = [], []
    for k in range(8):
        res = FINDER.find(render(Scene(c, R, floor=WALL), seed=k), c + [0.06, -0.04, 0.05])
        assert res.valid, res.detail
        errs.append(res.center - c)
        sig.append(np.sqrt(np.diag(res.center_cov)))
        assert 0.7 < res.noise_ratio < 1.3
    errs, sig = np.array(errs), np.array(sig)
    assert np.abs(errs).max() < 1.5e-3
    # the reported sigma is the real scatter, within the sampling error of 8 trials
    ratio = np.sqrt((errs ** 2).mean(axis=0)) / sig.mean(axis=0)
    assert np.all((0.4 < ratio) & (ratio < 2.0)), ratio


def test_partial_occlusion_by_a_finger():
    c = np.array([0.0, 0.0, 0.9])
    finger = Capsule([-0.1, 0.01, 0.84], [0.1, 0.01, 0.84], 0.012)
    hand = Box(c + [0.0, 0.12, 0.02], [0.045, 0.035, 0.05])
    scene = Scene(c, R, links=(Capsule(c + [0, 0.03, 0], c + [0, 0.08, 0.01], 0.012),),
                  hand=hand, occluders=(finger,), floor=WALL)
    res = FINDER.find(render(scene), c + [0.05, 0.05, -0.05])
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - c) < 3e-3


def test_no_points_near_the_seed():
    depth = render(Scene([0.0, 0.0, 1.0], R, floor=WALL))
    res = FINDER.find(depth, [0.0, 0.0, 0.5])
    assert not res.valid and res.reason == "no_points"
    assert np.isnan(res.center).all()
    res = FINDER.find(depth, [50.0, 0.0, 1.0])            # search sphere outside the image
    assert not res.valid and res.reason == "no_points"


def test_region_too_small():
    depth = render(Scene([0.0, 0.0, 1.0], 0.009, floor=WALL))   # a marble, not the fixture
    res = FINDER.find(depth, [0.0, 0.0, 1.0])
    assert not res.valid and res.reason == "region_too_small"


@pytest.mark.parametrize("actual", [0.05, 0.025])
def test_a_sphere_of_another_radius_is_not_reported(actual):
    c = np.array([0.0, 0.0, 1.0])
    res = FINDER.find(render(Scene(c, actual, floor=WALL)), c + [0.03, 0, 0])
    assert not res.valid
    assert res.reason in ("radius_mismatch", "poor_fit")


def test_two_identical_spheres_are_ambiguous():
    a, b = np.array([-0.07, 0.0, 1.0]), np.array([0.07, 0.0, 1.0])
    depth = render(Scene(a, R, distractors=(Sphere(b, R),), floor=WALL))
    res = FINDER.find(depth, [0.0, 0.0, 1.0])
    assert not res.valid and res.reason == "ambiguous_peak"
    assert res.margin < 0.25
    # a seed close to one of them does not make the other go away: still ambiguous
    assert not FINDER.find(depth, a + [0.02, 0, 0]).valid


def test_distractors_of_other_sizes_and_an_arm_do_not_fool_it():
    c = np.array([0.0, 0.05, 1.1])
    scene = Scene(c, R, links=(Capsule(c + [0.05, 0.08, 0.05], c + [0.3, 0.15, 0.2], 0.05),),
                  distractors=(Sphere(c + [-0.14, 0.0, 0.02], 0.06),
                               Sphere(c + [0.0, -0.12, -0.03], 0.02)),
                  clutter=(Box(c + [0.1, -0.1, 0.1], [0.05, 0.05, 0.05]),), floor=WALL)
    res = FINDER.find(render(scene), c + [-0.06, 0.06, 0.06])
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - c) < 3e-3


def test_near_the_image_border():
    u_edge = (0 - CAM.cx) / CAM.fx
    c = np.array([u_edge * 1.0 + 0.01, 0.0, 1.0])      # centre 10 mm inside the left edge
    res = FINDER.find(render(Scene(c, R, floor=WALL), None), c + [0.05, 0, 0])
    assert not res.valid and res.reason == "near_border"


def test_a_plane_alone_is_not_a_ball():
    depth = render(Scene([9, 9, 1.0], R, floor=Plane([0, -0.6, -0.8], -1.0)))
    for seed in ([0.0, 0.3, 1.0], [0.1, 0.1, 1.1]):
        assert not FINDER.find(depth, seed).valid


def test_bad_input_raises_vision_error():
    depth = render(Scene([0.0, 0.0, 1.0], R, floor=WALL))
    with pytest.raises(VisionError, match="camera is 640x480"):
        FINDER.find(depth[:, :320], [0, 0, 1])
    with pytest.raises(VisionError, match="no valid pixels"):
        FINDER.find(np.full(CAM.shape, np.nan, np.float32), [0, 0, 1])
    with pytest.raises(VisionError, match="no valid pixels"):
        FINDER.find(np.zeros(CAM.shape, np.float32), [0, 0, 1])
    with pytest.raises(VisionError, match="behind the camera"):
        FINDER.find(depth, [0, 0, -1.0])
    with pytest.raises(VisionError, match="finite"):
        FINDER.find(depth, [0, np.nan, 1.0])
    with pytest.raises(VisionError, match="3 finite"):
        FINDER.find(depth, [0, 1.0])
    with pytest.raises(VisionError, match="float metres"):
        FINDER.find(np.nan_to_num(depth * 1000).astype(np.uint16), [0, 0, 1.0])
    with pytest.raises(VisionError, match="radius"):
        BallFinder(CAM, 0.0)
    with pytest.raises(VisionError, match="mm"):
        BallFinder(CAM, 35.0)
    with pytest.raises(VisionError, match="unknown BallFinder parameter"):
        BallFinder(CAM, R, cell=0.01)


def test_deterministic_and_serialisable():
    scene = random_scene(np.random.default_rng(11), CAM, fixture_radius=R)
    depth = render(scene)
    seed = scene.fixture_center + [0.05, 0.05, 0.05]
    a, b = FINDER.find(depth, seed), FINDER.find(depth, seed)
    assert np.array_equal(a.center, b.center, equal_nan=True) and a.reason == b.reason
    d = json.loads(json.dumps(a.as_dict()))
    assert set(["valid", "center", "reason", "n_points", "rms", "inlier_ratio", "margin"]) <= set(d)
    assert set(a.quality()) == {"n_points", "rms", "inlier_ratio", "margin", "cov_x_x", "cov_x_y",
                                "cov_x_z", "cov_y_y", "cov_y_z", "cov_z_z"}
    assert np.isfinite([a.quality()[k] for k in ("cov_x_x", "cov_y_y", "cov_z_z")]).all() == a.valid
    assert find_ball(depth, CAM, seed, R, noise=MODEL).as_dict()["center"] == d["center"]


def test_lens_distortion_is_handled():
    cam = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5, (-0.25, 0.08, 0.001, 0.0, 0.0))
    c = np.array([0.3, 0.2, 1.0])                      # off-axis, where distortion bites
    depth, _ = render_depth(Scene(c, R, floor=WALL), cam, np.random.default_rng(0), None)
    res = BallFinder(cam, R, noise=MODEL).find(depth, c + [0.05, 0.0, 0.05])
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - c) < 5e-5


@settings(max_examples=25, deadline=None)
@given(u=st.floats(0.15, 0.85), v=st.floats(0.15, 0.85), z=st.floats(0.5, 1.5),
       offset=st.floats(0.0, 0.15), seed=st.integers(0, 2 ** 31))
def test_property_finds_any_lone_ball_from_any_seed_within_15_cm(u, v, z, offset, seed):
    rng = np.random.default_rng(seed)
    x, y = CAM.normalized(u * CAM.width, v * CAM.height)
    c = np.array([x * z, y * z, z])
    depth = render(Scene(c, R, floor=WALL), None)
    res = FINDER.find(depth, perturbed_seed(rng, c, (offset, offset)))
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - c) < 1e-4


def test_random_scenes_never_valid_and_wrong():
    rng = np.random.default_rng(2024)
    n_valid = 0
    for _ in range(25):
        scene = random_scene(rng, CAM, fixture_radius=R)
        depth = render_depth(scene, CAM, rng, NOISE)[0]
        res = FINDER.find(depth, perturbed_seed(rng, scene.fixture_center))
        if res.valid:
            n_valid += 1
            assert np.linalg.norm(res.center - scene.fixture_center) < 0.01
    assert n_valid >= 15


def test_params_are_validated_and_overridable():
    f = BallFinder(CAM, R, BallFinderParams(cell_size=0.004), min_margin=0.3)
    assert f.params.cell_size == 0.004 and f.params.min_margin == 0.3
    with pytest.raises(VisionError):
        BallFinder(CAM, R, seed_error=-1.0)
    assert math.isclose(MODEL.sigma(1.0), 0.1 / (525 * 0.07))


def test_fitting_without_edge_pixels_still_finds_the_ball():
    c = np.array([0.02, 0.03, 0.8])
    res = BallFinder(CAM, R, noise=MODEL, fit_edges=False).find(
        render(Scene(c, R, floor=WALL)), c + [0.05, 0.0, 0.05])
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - c) < 1.5e-3
