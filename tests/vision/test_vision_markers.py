"""Single markers and the chessboard's detector chain (issue 24, items 2 and 3): the board
file's ``kind: marker`` and ``detector_flags``, a rendered AprilTag's two PnP solutions,
the ids a wrong board names, and the fallback chain finding whatever each single
detector finds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viscal.errors import VisionError
from viscal.sim.board import BoardRenderer, random_pose
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets import board_from_dict, load_board, make_target, solve_pose
from viscal.vision.targets.pnp import rotation_error

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
TAG = dict(kind="marker", id=3, size=0.04, dictionary="DICT_APRILTAG_36h11")


# ----- the board file ------------------------------------------------------------------------

def test_marker_board_file_is_a_one_by_one_grid(tmp_path):
    path = tmp_path / "tag.yaml"
    path.write_text("kind: marker\ndictionary: tag36h11\nid: 7\nsize: 0.05\n")
    b = load_board(path)
    assert (b.kind, b.rows, b.cols, b.marker, b.first_id) == ("marker", 1, 1, 0.05, 7)
    assert b.n_corners == 4 and b.size == pytest.approx((0.05, 0.05)) and b.ids_text() == "id 7"
    grid = board_from_dict(dict(kind="grid", rows=1, cols=1, marker=0.05, separation=0,
                                dictionary="DICT_APRILTAG_36h11", first_id=7))
    assert grid.n_corners == 4 and grid.ids_text() == "id 7"


@pytest.mark.parametrize("text, field, words", [
    ("kind: marker\ndictionary: DICT_4X4_50\nid: 3\n", "size", "missing field 'size'"),
    ("kind: marker\ndictionary: DICT_4X4_50\nsize: 0.05\n", "id", "missing field 'id'"),
    ("kind: marker\ndictionary: DICT_4X4_50\nid: 50\nsize: 0.05\n", "id", "ids 0-49"),
    ("kind: marker\ndictionary: DICT_4X4_50\nid: 1\nsize: 50\n", "size", "millimetres"),
    ("kind: marker\ndictionary: DICT_4X4_50\nid: 1\nsize: 0.05\nrows: 2\n", "rows",
     "does not apply"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: 0.01\ndictionary: DICT_4X4_50\n"
     "id: 2\n", "id", "does not apply"),
    ("kind: chessboard\nrows: 6\ncols: 9\nsquare: 0.03\ndetector_flags: [normalise]\n",
     "detector_flags", "normalize, exhaustive, accuracy"),
    ("kind: grid\nrows: 3\ncols: 4\nmarker: 0.05\nseparation: 0.01\ndictionary: DICT_4X4_50\n"
     "detector_flags: [exhaustive]\n", "detector_flags", "chessboard only"),
])
def test_bad_marker_and_flag_fields_name_file_line_and_field(tmp_path, text, field, words):
    path = tmp_path / "board.yaml"
    path.write_text(text)
    with pytest.raises(VisionError) as err:
        load_board(path)
    msg = str(err.value)
    assert str(path) in msg and f"'{field}'" in msg and words in msg, msg
    lines = [i + 1 for i, ln in enumerate(text.splitlines()) if ln.startswith(field + ":")]
    assert err.value.line == (lines[0] if lines else None)


# ----- a single marker -----------------------------------------------------------------------

def _tag_views(n, seed, board=None):
    board = board or board_from_dict(TAG)
    rng = np.random.default_rng(seed)
    r = BoardRenderer(board, CAM, supersample=2)
    for _ in range(n):
        t, R = random_pose(rng, board, CAM, distance=(0.6, 1.2), tilt=0.6)
        yield t, R, r.render(t, R, rng)


def test_one_apriltag_is_a_target_with_both_pnp_solutions():
    """Before: "too_few_corners: 4 corners (at least 6)". Now a pose from the four corners
    (within a few sigma of the truth where it is the nearer solution) and the other
    IPPE solution kept; of 12 views one has the wrong one first (measured) -- the
    ambiguity the robot's motion resolves (viscal.calibrate.ambiguity)."""
    target = make_target(board_from_dict(TAG), CAM)
    wrong_first = kept = 0
    for t, R, img in _tag_views(12, seed=4):
        p = target.detect(img)
        assert p.valid, p.detail
        assert p.n_corners == 4 and p.detector == "aruco" and set(p.ids) == {3}
        assert np.linalg.norm(p.position - t) < 0.04 * t[2]   # a 17-33 px tag
        rv = Rotation.from_matrix(R).as_rotvec()
        e = np.linalg.norm(rotation_error(p.rotvec, rv))
        if not np.isfinite(p.alt_rotvec).all():   # the other solution fits no better than 2 px
            assert e < math.radians(3)
            continue
        kept += 1
        e_alt = np.linalg.norm(rotation_error(p.alt_rotvec, rv))
        tilt = math.acos(-R[2, 2])
        # a tag seen nearly face on is ambiguous in itself (both solutions ~10 deg off at
        # 1.2 m); tilted, one of the two is the truth
        assert min(e, e_alt) < math.radians(4 if tilt > math.radians(15) else 20)
        wrong_first += e_alt < e
        assert p.alt_rms_px >= p.rms_px
        q = p.alt_quality()
        assert list(q) == ["alt_x", "alt_y", "alt_z", "alt_rx", "alt_ry", "alt_rz"]
    assert kept >= 8 and wrong_first >= 1


def test_square_pnp_agrees_with_the_generic_planar_solver():
    """IPPE_SQUARE (four corners of one marker, also off the board's centre) and plain IPPE
    give the same two refined poses."""
    rng = np.random.default_rng(2)
    obj = np.array([[0.1, 0.05, 0], [0.14, 0.05, 0], [0.14, 0.01, 0], [0.1, 0.01, 0]])
    R = Rotation.from_rotvec([2.9, 0.3, 0.2]).as_matrix()
    t = np.array([0.02, -0.01, 0.8])
    img = CAM.project(obj @ R.T + t) + rng.normal(0, 0.2, (4, 2))
    sq = solve_pose(obj, img, CAM)
    import cv2

    o = obj.reshape(-1, 1, 3).astype(float)
    i = img.reshape(-1, 1, 2).astype(float)
    _, rv, tv, _ = cv2.solvePnPGeneric(o, i, CAM.K, np.zeros(5), flags=cv2.SOLVEPNP_IPPE)
    generic = [cv2.solvePnPRefineLM(o, i, CAM.K, np.zeros(5), r, t_) for r, t_ in zip(rv, tv)]
    assert len(generic) == 2 and np.isfinite(sq["alt_rotvec"]).all()
    for r, t_ in generic:
        d = [np.linalg.norm(rotation_error(r.ravel(), x)) for x in (sq["rotvec"], sq["alt_rotvec"])]
        k = int(np.argmin(d))
        assert d[k] < 1e-4                       # the same minimum (LM tolerance)
        np.testing.assert_allclose(t_.ravel(), sq["position" if k == 0 else "alt_position"],
                                   atol=1e-5)


@pytest.mark.parametrize("spec, words", [
    (dict(TAG, id=11), "marker 3 found, none on this board (id 11)"),
    (dict(kind="grid", rows=5, cols=7, marker=0.03, separation=0.005,
          dictionary="DICT_APRILTAG_36h11", first_id=100), "none on this board (ids 100-134)"),
])
def test_a_board_with_the_wrong_ids_names_the_ids_it_saw(spec, words):
    """Before: "markers found, none of them on this board"."""
    _, _, img = next(_tag_views(1, seed=4))
    p = make_target(board_from_dict(spec), CAM).detect(img)
    assert not p.valid and p.reason == "no_board" and words in p.detail, p.detail


def test_a_charuco_board_with_the_wrong_first_id_names_the_ids_it_saw():
    """Before: "too_few_corners: 17 markers but no ChArUco corner interpolated"."""
    spec = dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03,
                dictionary="DICT_4X4_100")
    board = board_from_dict(spec)
    rng = np.random.default_rng(3)
    t, R = random_pose(rng, board, CAM, distance=(0.6, 0.6), tilt=0.3)
    img = BoardRenderer(board, CAM, supersample=2).render(t, R, rng)
    p = make_target(board_from_dict(dict(spec, first_id=40)), CAM).detect(img)
    assert p.reason == "no_board"
    assert p.detail == "markers 0-16 found, none on this board (ids 40-56)", p.detail
    assert board.foreign_markers([3, 7, 8, 9, 12, 13]) == \
        "markers 3, 7-9, 12, 13 found, none on this board (ids 0-16)"


# ----- the chessboard's detector chain -------------------------------------------------------

CHESS = dict(kind="chessboard", rows=7, cols=10, square=0.03)
FLAGS = {"sb": [], "sb+exhaustive": ["exhaustive"],
         "sb+normalize+exhaustive": ["normalize", "exhaustive"], "sb+normalize": ["normalize"]}


def test_the_fallback_chain_finds_what_each_single_detector_finds():
    """Eight rendered boards (blur 0.7-3.5 px, tilts up to 63 deg, 0.6-2.2 m): wherever
    findChessboardCornersSB with one of the flag sets finds the board, the default chain
    finds it too, and names the first detector of the chain that did. One of them
    (blur 2.5 px) is found with EXHAUSTIVE but not with flags 0: the chain goes on."""
    board = board_from_dict(CHESS)
    singles = {n: make_target(board_from_dict(dict(CHESS, detector_flags=f)), CAM)
               for n, f in FLAGS.items()}
    chain = make_target(board, CAM)
    assert [name for name, _ in chain.chain] == ["sb", "sb+exhaustive",
                                                 "sb+normalize+exhaustive", "classic"]
    rng = np.random.default_rng(1)
    went_on = 0
    for k in range(8):
        r = BoardRenderer(board, CAM, blur_px=[0.7, 1.5, 2.5, 3.5][k % 4], supersample=2)
        t, R = random_pose(rng, board, CAM, distance=(0.6, 2.2), tilt=1.1)
        img = r.render(t, R, rng)
        found = {n: s.detect(img) for n, s in singles.items()}
        got = chain.detect(img)
        assert got.valid == any(p.valid for p in found.values())
        if got.valid:
            first = next(n for n in ("sb", "sb+exhaustive", "sb+normalize+exhaustive")
                         if found[n].valid)
            assert got.detector == first
            went_on += first != "sb"
            assert np.linalg.norm(got.position - t) < 0.02 * t[2]
        else:
            assert "tried sb, sb+exhaustive, sb+normalize+exhaustive, classic" in got.detail
    assert went_on >= 1


def test_detector_flags_choose_one_detector_and_the_classic_one_works(tmp_path):
    path = tmp_path / "b.yaml"
    path.write_text("kind: chessboard\nrows: 7\ncols: 10\nsquare: 0.03\n"
                    "detector_flags: [exhaustive]\n")
    board = load_board(path)
    assert board.detector_flags == ("exhaustive",)
    target = make_target(board, CAM)
    assert [n for n, _ in target.chain] == ["sb+exhaustive"]
    rng = np.random.default_rng(3)
    t, R = random_pose(rng, board, CAM, distance=(0.7, 0.7), tilt=0.4)
    img = BoardRenderer(board, CAM, supersample=2).render(t, R, rng)
    p = target.detect(img)
    assert p.valid and p.detector == "sb+exhaustive"
    classic = make_target(board_from_dict(CHESS), CAM)
    classic.chain = classic.chain[3:]
    c = classic.detect(img)
    assert c.valid and c.detector == "classic"
    np.testing.assert_allclose(c.position, p.position, atol=1e-3)
    assert p.as_dict()["detector"] == "sb+exhaustive"
