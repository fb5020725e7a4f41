"""The as-built stereo head (viscal.sim.head), the SGBM-like matcher model, and the
BallFinder's centre covariance checked by Monte Carlo on rendered frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from viscal.errors import VisionError
from viscal.sim.head import TYPICAL_RIG_ERROR, AsBuiltHead, RigError, draw_rig_error
from viscal.sim.scene import Plane, Scene, StereoNoise, render_depth, render_stereo_pair
from viscal.vision.ballfinder import BallFinder, DepthNoiseModel
from viscal.vision.camera import PinholeCamera, StereoRig

CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5, name="t")
RIG = StereoRig(CAM, 0.07)
R = 0.035


def _scene(c):
    c = np.asarray(c, float)
    return Scene(c, R, floor=Plane(np.array([0.0, 0.0, -1.0]), -(c[2] + 0.4)))


def test_rig_errors_are_drawn_per_seed_within_their_clip():
    a, b, c = draw_rig_error(3), draw_rig_error(3), draw_rig_error(4)
    assert a == b and a != c
    for s in range(20):
        e = draw_rig_error(s)
        assert abs(e.focal) <= 2.5 * TYPICAL_RIG_ERROR.focal + 1e-15
        assert abs(e.baseline) <= 2.5 * TYPICAL_RIG_ERROR.baseline + 1e-15
        assert max(map(abs, e.principal)) <= 2.5 * 1.5 + 1e-12
        assert max(map(abs, e.right_rotation)) <= 2.5 * math.radians(0.03) + 1e-15
    assert AsBuiltHead(RIG).ideal and not AsBuiltHead(RIG, draw_rig_error(0)).ideal


def test_a_baseline_error_scales_depth_exactly():
    # true baseline 0.5 % longer: the true disparity is 0.5 % larger, depth with the
    # nominal baseline 0.5 % shorter, at every pixel
    head = AsBuiltHead(RIG, RigError(baseline=0.005))
    depth, truth = render_depth(_scene([0.05, 0.02, 0.8]), CAM, np.random.default_rng(0), None,
                                head=head)
    m = np.isfinite(truth.depth)
    np.testing.assert_allclose(depth[m], truth.depth[m] / 1.005, rtol=1e-5)
    # a right-camera yaw is a disparity offset: depth error grows as z^2
    yaw = AsBuiltHead(RIG, RigError(right_rotation=(0.0, math.radians(0.05), 0.0)))
    e = yaw.depth_error(np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0]]))[:, 2]
    assert abs(e[1]) / abs(e[0]) == pytest.approx(4.0, rel=0.05)
    assert abs(e[1]) > 0.005                           # 0.05 deg: ~0.46 px, ~1.2 cm at 1 m


def test_the_head_moves_the_measured_centre_by_its_rig_error():
    head = AsBuiltHead(RIG, draw_rig_error(1))
    c = np.array([-0.08, 0.05, 0.7])
    depth, _ = render_depth(_scene(c), CAM, np.random.default_rng(0), None, head=head)
    res = BallFinder(CAM, R).find(depth, c + 0.02)
    assert res.valid, res.detail
    # the finder fits the visible surface: it moves by the rig error at the front point
    front = c - R * c / np.linalg.norm(c)
    expected = c + head.depth_error(front[None])[0]
    assert np.linalg.norm(expected - c) > 0.003
    assert np.linalg.norm(res.center - expected) < 3e-4
    with pytest.raises(VisionError, match="nominal camera"):
        render_depth(_scene(c), CAM.with_name("other"), np.random.default_rng(0), None, head=head)


def test_ideal_head_renders_as_before_and_the_pair_follows_the_true_rig():
    sc = _scene([0.0, 0.0, 0.6])
    d0, _ = render_depth(sc, CAM, np.random.default_rng(1), StereoNoise())
    d1, _ = render_depth(sc, CAM, np.random.default_rng(1), StereoNoise(), head=AsBuiltHead(RIG))
    np.testing.assert_array_equal(d0, d1)
    head = AsBuiltHead(RIG, RigError(principal=(4.0, 0.0)))
    sc = Scene(np.array([0.0, 0.0, 0.6]), R)                  # the ball alone, black around
    l0, _, _ = render_stereo_pair(sc, RIG, np.random.default_rng(2), image_noise=0.0)
    l1, _, _ = render_stereo_pair(sc, RIG, np.random.default_rng(2), image_noise=0.0, head=head)
    # a principal point 4 px to the right moves the image 4 px to the right
    cols0 = np.nonzero((l0 > 0).any(axis=0))[0]
    cols1 = np.nonzero((l1 > 0).any(axis=0))[0]
    assert abs((cols1.mean() - cols0.mean()) - 4.0) < 0.5


def _mc(noise, c, n, gain=None):
    model = DepthNoiseModel.from_stereo_noise(CAM.fx, noise)
    finder = BallFinder(CAM, R, noise=model)
    rng = np.random.default_rng(7)
    centres, covs = [], []
    for _ in range(n):
        depth, _ = render_depth(_scene(c), CAM, rng, noise)
        res = finder.find(depth, np.asarray(c) + np.array([0.03, -0.02, 0.04]))
        if res.valid:
            centres.append(res.center)
            covs.append(res.center_cov)
    return model, np.array(centres), np.array(covs)


def test_center_covariance_matches_monte_carlo_spread_on_sgbm_like_frames():
    noise = StereoNoise.sgbm_like(0.07)
    c = np.array([-0.1, 0.05, 0.8])
    model, centres, covs = _mc(noise, c, 40)
    assert len(centres) >= 36
    ray = c / np.linalg.norm(c)
    # one fixed scene: its matcher bias is the same every frame, so the spread is the fit's
    common = (model.common_sigma(c[2]) * np.linalg.norm(c) / c[2]) ** 2
    assert common > 0
    fit = covs.mean(axis=0) - common * np.outer(ray, ray)
    emp = np.cov(centres.T)
    ratio = np.sqrt(np.diag(emp) / np.diag(fit))
    assert np.all((ratio > 0.5) & (ratio < 1.6)), ratio     # bench: 0.6-1.2 at 0.4-1.2 m
    # a covariance that took the pixels as independent would be several times too small
    white = np.sqrt(np.diag(fit) / model.correlation_gain)
    assert np.all(np.sqrt(np.diag(emp)) > 2.5 * white)
    # the reported covariance carries the common-mode term along the viewing ray
    for cov in covs[:3]:
        w, v = np.linalg.eigh(cov - common * np.outer(ray, ray))
        assert w.min() > 0
    assert np.all(np.linalg.eigvalsh(covs.mean(axis=0)) > 0)


def test_center_covariance_for_white_noise_is_the_plain_fit():
    noise = StereoNoise(0.07)
    c = np.array([0.05, -0.03, 0.9])
    model, centres, covs = _mc(noise, c, 30)
    assert model.correlation_gain == 1.0 and model.common_1m == 0.0
    ratio = np.sqrt(np.diag(np.cov(centres.T)) / np.diag(covs.mean(axis=0)))
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
