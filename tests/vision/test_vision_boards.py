"""Board targets (issue 15): the board file, detection and pose with covariance on rendered
images, the covariance against Monte Carlo, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from viscal.errors import VisionError
from viscal.sim.board import BoardRenderer, random_pose
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets import board_from_dict, load_board, make_target, solve_pose
from viscal.vision.targets.pnp import cramer_rao, left_jacobian, rotation_error

CAM = PinholeCamera(480, 360, 450.0, 450.0, 239.5, 179.5)
SPECS = {
    "chessboard": dict(kind="chessboard", rows=6, cols=9, square=0.03),
    "charuco": dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03,
                    dictionary="DICT_4X4_50"),
    "apriltag": dict(kind="grid", rows=3, cols=4, marker=0.05, separation=0.01,
                     dictionary="DICT_APRILTAG_36h11"),
    "aruco": dict(kind="grid", rows=3, cols=4, marker=0.05, separation=0.01,
                  dictionary="DICT_4X4_50"),
}


def _mahalanobis(res, t, R):
    from scipy.spatial.transform import Rotation

    e = np.concatenate([res.position - t,
                        rotation_error(res.rotvec, Rotation.from_matrix(R).as_rotvec())])
    return float(np.sqrt(e @ np.linalg.solve(res.cov, e))), e


# ----- the board file ----------------------------------------------------------------------

def test_board_frame_and_corner_count():
    b = board_from_dict(SPECS["chessboard"])
    p = b.chessboard_corners()
    assert p.shape == (40, 3) and b.n_corners == 40
    np.testing.assert_allclose(p.mean(axis=0), 0, atol=1e-12)     # origin at the centre
    assert p[0, 0] < p[1, 0] and p[0, 1] > p[8, 1]                # x right, y up, row by row
    assert b.size == pytest.approx((0.27, 0.18))


@pytest.mark.parametrize("text, field, words", [
    ("kind: chessboard\nrows: 6\ncols: 9\nsquare: -0.03\n", "square", "positive"),
    ("kind: chessboard\nrows: 6\ncols: 9\nsquare: 30\n", "square", "millimetres"),
    ("kind: chessboard\nrows: 7\ncols: 9\nsquare: 0.03\n", "rows", "half a turn"),
    ("kind: chessboard\nrows: 2\ncols: 9\nsquare: 0.03\n", "rows", ">= 4"),
    ("kind: charuco\nrows: 5\ncols: 7\nsquare: 0.03\nmarker: 0.04\ndictionary: DICT_4X4_50\n",
     "marker", "smaller than the square"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: 0.01\ndictionary: DICT_9X9_7\n",
     "dictionary", "unknown dictionary"),
    ("kind: grid\nrows: 10\ncols: 10\nmarker: 0.05\nseparation: 0.01\ndictionary: DICT_4X4_50\n",
     "rows", "only 50"),
    ("kind: hexagons\nrows: 3\ncols: 4\n", "kind", "one of"),
    ("kind: chessboard\nrows: 6\ncols: 9\nsquare: 0.03\nsqare: 0.03\n", "sqare", "unknown field"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\ndictionary: DICT_4X4_50\n", "separation",
     "missing"),
])
def test_impossible_board_files_name_file_line_and_field(tmp_path, text, field, words):
    path = tmp_path / "board.yaml"
    path.write_text(text)
    with pytest.raises(VisionError) as err:
        load_board(path)
    msg = str(err.value)
    assert str(path) in msg and f"'{field}'" in msg and words in msg
    line = next(i + 1 for i, ln in enumerate(text.splitlines()) if ln.startswith(field + ":")) \
        if any(ln.startswith(field + ":") for ln in text.splitlines()) else None
    assert err.value.line == line or (line is None and err.value.line is None)


def test_board_file_round_trip_and_dictionary_names(tmp_path):
    path = tmp_path / "b.yaml"
    path.write_text("viscal_board: 1\nkind: grid\nrows: 3\ncols: 4\nmarker: 0.05\n"
                    "separation: 0.01\ndictionary: tag36h11\ncorner_sigma: 0.2\n")
    b = load_board(path)
    assert b.dictionary == "APRILTAG_36H11" and b.corner_sigma == 0.2 and b.n_corners == 48


# ----- PnP covariance: the maths --------------------------------------------------------------

def test_left_jacobian_matches_finite_differences():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    for _ in range(5):
        r = rng.normal(size=3) * 1.2
        dr = rng.normal(size=3) * 1e-6
        lhs = (Rotation.from_rotvec(r + dr) * Rotation.from_rotvec(r).inv()).as_rotvec()
        np.testing.assert_allclose(lhs, left_jacobian(r) @ dr, rtol=1e-4, atol=1e-12)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_covariance_agrees_with_monte_carlo_spread(seed):
    """Synthetic corners with Gaussian noise of a known sigma (0.4-1.2 m; at 1.5 m and
    0.3 px the spread measured up to 28 % above the linearised bound: the nonlinear
    regime): the spread of the PnP pose over 400 draws matches sigma^2 (J^T J)^-1 in the camera frame (each standard deviation
    within 15 %, the correlation structure within 0.15)."""
    rng = np.random.default_rng(seed)
    b = board_from_dict(SPECS["chessboard"])
    t, R = random_pose(rng, b, CAM, distance=(0.4, 1.2))
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(R).as_rotvec()
    obj = b.chessboard_corners()
    true = CAM.project(obj @ R.T + t)
    sigma = 0.1  # px: the corner error measured on rendered boards is 0.03-0.04 px
    errs = []
    for _ in range(400):
        sol = solve_pose(obj, true + rng.normal(0, sigma, true.shape), CAM, sigma)
        errs.append(np.concatenate([sol["position"] - t, rotation_error(sol["rotvec"], r)]))
    emp = np.cov(np.array(errs).T)
    pred = cramer_rao(obj, t, r, CAM, sigma)
    sd_e, sd_p = np.sqrt(np.diag(emp)), np.sqrt(np.diag(pred))
    np.testing.assert_allclose(sd_e, sd_p, rtol=0.15)
    np.testing.assert_allclose(emp / np.outer(sd_e, sd_e), pred / np.outer(sd_p, sd_p), atol=0.15)


# ----- rendered boards ---------------------------------------------------------------------

@pytest.mark.parametrize("name", list(SPECS))
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_rendered_board_pose_within_a_few_sigma_of_the_truth(name, seed):
    """Render at a known pose (0.4-1.0 m, tilt up to 50 deg, any turn about the normal, so
    the chessboard's half-turn ambiguity is exercised; ChArUco to 0.8 m, where its 5 mm
    marker cells still cover 2.8 px) -> detect -> every component of the pose error within
    5 reported standard deviations."""
    rng = np.random.default_rng(seed)
    b = board_from_dict(SPECS[name])
    t, R = random_pose(rng, b, CAM, distance=(0.4, 0.8 if name == "charuco" else 1.0))
    img = BoardRenderer(b, CAM, supersample=3).render(t, R, rng)
    res = make_target(b, CAM).detect(img)
    assert res.valid, (res.reason, res.detail)
    d, e = _mahalanobis(res, t, R)
    assert (np.abs(e) < 5 * res.sigma).all(), (e, res.sigma, d)
    assert np.linalg.norm(e[3:]) < math.radians(2)  # never the half-turned board


def test_mono_image_and_board_seen_at_a_distance():
    rng = np.random.default_rng(11)
    b = board_from_dict(SPECS["charuco"])
    t, R = random_pose(rng, b, CAM, distance=(0.6, 0.6), tilt=0.3)
    img = BoardRenderer(b, CAM, color=False, supersample=3).render(t, R, rng)
    assert img.ndim == 2
    res = make_target(b, CAM).detect(img)
    assert res.valid and res.n_corners == b.n_corners
    assert _mahalanobis(res, t, R)[0] < 6


def test_image_without_a_board_is_a_typed_failure():
    rng = np.random.default_rng(2)
    for name, spec in SPECS.items():
        b = board_from_dict(spec)
        img = BoardRenderer(b, CAM).render(np.array([0, 0, -1.0]), np.eye(3), rng)  # behind
        res = make_target(b, CAM).detect(img)
        assert not res.valid and res.reason == "no_board", (name, res.reason)
        assert np.isnan(res.position).all()


def test_wrong_image_size_is_bad_input():
    b = board_from_dict(SPECS["chessboard"])
    with pytest.raises(VisionError, match="camera is"):
        make_target(b, CAM).detect(np.zeros((100, 100), np.uint8))
    with pytest.raises(VisionError, match="8-bit"):
        make_target(b, CAM).detect(np.zeros((360, 480), np.float32))


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_rendered_covariance_agrees_with_the_spread_over_noise():
    """One pose rendered 25 times with fresh sensor noise and lighting: the spread of the
    detected pose is at most 1.5x the reported standard deviations (residual-based sigma)
    and not below a quarter of them. (Measured: 0.44-0.62 of them -- the residuals also
    hold the fixed-pattern part of the corner error, which repeating one pose does not
    sample, so the reported covariance errs on the safe side.)"""
    rng = np.random.default_rng(7)
    b = board_from_dict(SPECS["chessboard"])
    t, R = random_pose(rng, b, CAM, distance=(0.7, 0.7), tilt=0.5)
    renderer = BoardRenderer(b, CAM, supersample=3, read_noise=3.0)
    target = make_target(b, CAM)
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(R).as_rotvec()
    errs, sds = [], []
    for _ in range(25):
        res = target.detect(renderer.render(t, R, rng))
        assert res.valid
        errs.append(np.concatenate([res.position, rotation_error(res.rotvec, r)]))
        sds.append(res.sigma)
    spread = np.std(np.array(errs), axis=0, ddof=1)
    ratio = spread / np.median(sds, axis=0)
    assert ((ratio > 0.25) & (ratio < 1.5)).all(), ratio


def test_edge_refinement_removes_the_inward_bias_of_opencv_marker_corners():
    """A frontal ArUco grid at 0.6 m: OpenCV's sub-pixel marker corners lie inside the true
    ones (measured 0.26 px); the edge refinement's are within 0.05 px of the truth on
    average and not biased inwards."""
    from viscal.vision.targets.base import to_gray
    from viscal.vision.targets.edges import refine_marker_corners

    rng = np.random.default_rng(5)
    b = board_from_dict(SPECS["aruco"])
    t, R = random_pose(rng, b, CAM, distance=(0.6, 0.6), tilt=0.01)
    gray = to_gray(BoardRenderer(b, CAM, supersample=3).render(t, R, rng))
    target = make_target(b, CAM)
    corners, ids, _ = target.detector.detectMarkers(gray)
    raw = np.asarray(corners, float).reshape(-1, 4, 2)
    obj = target.marker_points[ids.ravel() - b.first_id]
    true = CAM.project(obj.reshape(-1, 3) @ R.T + t).reshape(-1, 4, 2)

    def inward(c):
        out = (true - true.mean(axis=1, keepdims=True))
        out /= np.linalg.norm(out, axis=2, keepdims=True)
        return float(-np.mean(np.sum((c - true) * out, axis=2)))

    fine = refine_marker_corners(gray, raw, b.opencv_dictionary().markerSize)
    assert inward(raw) > 0.15
    assert abs(inward(fine)) < 0.05
    assert np.sqrt(np.mean((fine - true) ** 2)) < 0.05
