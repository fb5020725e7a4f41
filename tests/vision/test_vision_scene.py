"""The analytic renderer: exact geometry, occlusion, the noise model, reproducibility."""

import math

import numpy as np
import pytest

from viscal.errors import VisionError
from viscal.sim.scene import (CLUTTER, DISTRACTOR, FIXTURE, FLOOR, HAND, Box, Capsule, Cylinder,
                              Plane, Scene, Sphere, StereoNoise, random_scene, render_depth,
                              render_stereo_pair)
from viscal.vision.camera import PinholeCamera, StereoRig

CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)
R = 0.035


def points(depth, mask=None):
    pts = CAM.depth_to_points(depth)
    m = np.isfinite(depth) if mask is None else mask & np.isfinite(depth)
    return pts[m]


def test_sphere_is_exact():
    c = np.array([0.08, -0.05, 0.9])
    depth, truth = render_depth(Scene(c, R), CAM, np.random.default_rng(0), noise=None)
    p = points(depth)
    assert len(p) > 1000
    assert np.abs(np.linalg.norm(p - c, axis=1) - R).max() < 1e-6   # float32 storage
    assert truth.fixture_pixels == truth.fixture_pixels_unoccluded == len(p)
    assert (truth.labels == FIXTURE).sum() == len(p)
    # only the near half is seen
    assert np.all(p[:, 2] <= c[2] + 1e-6)


def test_plane_depth_is_analytic():
    n = np.array([0.0, -0.8, -0.6])
    scene = Scene([9, 9, 1.0], R, floor=Plane(n, -1.2))
    depth, truth = render_depth(scene, CAM, np.random.default_rng(0), noise=None)
    p = points(depth, truth.labels == FLOOR)
    assert len(p) > 10000
    assert np.abs(p @ (n / np.linalg.norm(n)) + 1.2).max() < 1e-5


def test_capsule_box_cylinder_surfaces():
    cap = Capsule([-0.2, 0.0, 1.0], [0.2, 0.05, 1.1], 0.04)
    box = Box([0.0, 0.25, 1.2], [0.05, 0.04, 0.06],
              np.array([[math.cos(0.4), 0, math.sin(0.4)], [0, 1, 0],
                        [-math.sin(0.4), 0, math.cos(0.4)]]))
    cyl = Cylinder([0.0, -0.25, 1.0], [0.1, -0.25, 1.1], 0.03)
    for solid in (cap, box, cyl):
        scene = Scene([9, 9, 1.0], R, clutter=(solid,))
        depth, truth = render_depth(scene, CAM, np.random.default_rng(0), noise=None)
        p = points(depth, truth.labels == CLUTTER)
        assert len(p) > 300
        if isinstance(solid, Capsule):
            d = solid.p1 - solid.p0
            s = np.clip((p - solid.p0) @ d / (d @ d), 0, 1)
            dist = np.linalg.norm(p - (solid.p0 + s[:, None] * d), axis=1)
            assert np.abs(dist - 0.04).max() < 1e-5
        elif isinstance(solid, Box):
            q = np.abs((p - solid.center) @ solid.rotation) / solid.half_extents
            assert np.abs(q.max(axis=1) - 1).max() < 1e-4
        else:
            axis = (solid.p1 - solid.p0) / np.linalg.norm(solid.p1 - solid.p0)
            s = (p - solid.p0) @ axis
            rad = np.linalg.norm((p - solid.p0) - s[:, None] * axis, axis=1)
            on_side = np.abs(rad - 0.03) < 1e-5
            on_cap = (np.abs(s) < 1e-5) | (np.abs(s - np.linalg.norm(solid.p1 - solid.p0)) < 1e-5)
            assert np.all(on_side | on_cap)


def test_occlusion_keeps_the_nearest_surface():
    c = np.array([0.0, 0.0, 1.0])
    occ = Capsule([-0.1, 0.0, 0.9], [0.1, 0.0, 0.9], 0.01)
    depth, truth = render_depth(Scene(c, R, occluders=(occ,), floor=Plane([0, 0, -1], -2.0)),
                                CAM, np.random.default_rng(0), noise=None)
    assert (truth.labels == HAND).sum() > 0
    assert truth.fixture_pixels < truth.fixture_pixels_unoccluded
    assert 0.5 < truth.visible_fraction < 1.0
    assert np.all(depth[truth.labels == HAND] < 0.92)
    assert np.allclose(depth[truth.labels == FLOOR], 2.0, atol=1e-5)


def test_transformed_scene_renders_the_same():
    rng = np.random.default_rng(5)
    scene = random_scene(rng, CAM, fixture_radius=R)
    a = 0.3
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.3]
    back = scene.transformed(T).transformed(np.linalg.inv(T))
    d1, _ = render_depth(scene, CAM, np.random.default_rng(0), noise=None)
    d2, _ = render_depth(back, CAM, np.random.default_rng(0), noise=None)
    both = np.isfinite(d1) & np.isfinite(d2)
    assert np.array_equal(np.isfinite(d1), np.isfinite(d2)) or \
        (np.isfinite(d1) != np.isfinite(d2)).sum() < 10
    assert np.abs(d1[both] - d2[both]).max() < 1e-4


def test_noise_grows_with_depth_squared():
    sig = []
    noise = StereoNoise.ideal(baseline=0.07, disparity_sigma=0.2)
    for z in (0.6, 1.2):
        scene = Scene([9, 9, 1.0], R, floor=Plane([0, 0, -1.0], -z))
        d, truth = render_depth(scene, CAM, np.random.default_rng(1), noise)
        err = (d - truth.depth)[np.isfinite(d)]
        sig.append(err.std())
        expected = z * z * 0.2 / (525 * 0.07)
        assert abs(err.std() - expected) / expected < 0.05
    assert 3.6 < sig[1] / sig[0] < 4.4


def test_noise_is_reproducible_and_seeded():
    scene = random_scene(np.random.default_rng(2), CAM, fixture_radius=R)
    a, _ = render_depth(scene, CAM, np.random.default_rng(9))
    b, _ = render_depth(scene, CAM, np.random.default_rng(9))
    c, _ = render_depth(scene, CAM, np.random.default_rng(10))
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)
    with pytest.raises(VisionError, match="Generator"):
        render_depth(scene, CAM, 42)


def test_edge_dropouts_holes_and_occlusion_shadows():
    c = np.array([0.0, 0.0, 0.8])
    scene = Scene(c, R, floor=Plane([0, 0, -1.0], -1.5))
    clean, truth = render_depth(scene, CAM, np.random.default_rng(0), None)
    shadow_only = StereoNoise(edge_dropout=0, flying_pixels=0, holes=0, speckle=0)
    d, _ = render_depth(scene, CAM, np.random.default_rng(0), shadow_only)
    lost = np.isnan(d) & np.isfinite(clean)
    # the right camera (at +x) cannot see the background just left of the ball
    v, u = np.nonzero(lost)
    assert len(u) > 50
    uc = CAM.project(c)[0]
    assert np.median(u) < uc
    # its width is the disparity difference, 525 * 0.07 * (1/0.8 - 1/1.5) = 21 px (at most)
    assert lost.sum(axis=1).max() <= 23
    full = StereoNoise(holes=10, speckle=0.01)
    d2, _ = render_depth(scene, CAM, np.random.default_rng(0), full)
    assert np.isnan(d2).sum() > np.isnan(d).sum() + 0.005 * d.size


def test_stereo_pair_is_consistent():
    rig = StereoRig(PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5), 0.07)
    scene = Scene([0.0, 0.0, 0.8], R, floor=Plane([0, 0, -1.0], -1.5))
    left, right, truth = render_stereo_pair(scene, rig, np.random.default_rng(0), image_noise=0)
    assert left.shape == right.shape == (240, 320) and left.dtype == np.uint8
    # a floor pixel appears in the right image shifted by its disparity
    d = 262.5 * 0.07 / 1.5
    v, u = 30, 200
    ur = u - d
    i0 = int(math.floor(ur))
    interp = (1 - (ur - i0)) * right[v, i0] + (ur - i0) * right[v, i0 + 1]
    assert abs(float(left[v, u]) - interp) < 40
    a, b, _ = render_stereo_pair(scene, rig, np.random.default_rng(0))
    assert np.array_equal(a, render_stereo_pair(scene, rig, np.random.default_rng(0))[0])


def test_random_scene_contents():
    rng = np.random.default_rng(3)
    for _ in range(5):
        s = random_scene(rng, CAM, fixture_radius=R, n_distractors=3)
        assert s.fixture_radius == R
        assert 0.5 <= s.fixture_center[2] <= 1.5
        assert all(d.radius / R <= 0.75 or d.radius / R >= 1.4 for d in s.distractors)
        assert s.floor is not None and s.hand is not None
        fl = s.floor
        assert fl.normal @ s.fixture_center - fl.offset >= R + 0.05 - 1e-9
    d, truth = render_depth(s, CAM, rng)
    assert set(np.unique(truth.labels)) <= {0, FIXTURE, HAND, FLOOR, CLUTTER, DISTRACTOR}


def test_solid_validation():
    with pytest.raises(VisionError):
        Sphere([0, 0], 1.0)
    with pytest.raises(VisionError):
        Capsule([0, 0, 0], [1, 0, 0], -0.1)
    with pytest.raises(VisionError):
        Box([0, 0, 0], [1, 1, 0])
    with pytest.raises(VisionError):
        Scene([0, 0, 1], 0.0)


@pytest.mark.parametrize("seed", range(12))
def test_hull_windows_render_exactly_what_full_windows_do(seed, monkeypatch):
    """Rendering each solid only inside its projected hull's window loses no pixel."""
    import viscal.sim.scene as scene_mod
    cam = PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5)
    rng = np.random.default_rng(seed)
    sc = random_scene(rng, cam, fixture_radius=0.035, distance=(0.4, 1.2), n_clutter=6)
    fast, t_fast = render_depth(sc, cam, np.random.default_rng(0), None)
    monkeypatch.setattr(scene_mod, "_window", lambda s, c, o, pad=2: (0, 0, c.width, c.height))
    slow, t_slow = render_depth(sc, cam, np.random.default_rng(0), None)
    np.testing.assert_array_equal(np.nan_to_num(fast, nan=-1), np.nan_to_num(slow, nan=-1))
    np.testing.assert_array_equal(t_fast.labels, t_slow.labels)
