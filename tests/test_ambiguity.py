"""A single marker's two PnP solutions chosen by the robot's motion (issue 24, item 2;
viscal.calibrate.ambiguity): a property test of the choice on synthetic rotations, and a
rendered single-AprilTag eye-in-hand set -- the flipped views set right wherever the
truth says they can be, wrong views rejected and listed by the calibration."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st
from scipy.spatial.transform import Rotation

from viscal.calibrate.ambiguity import resolve, resolve_set
from viscal.dataset import read_set, write_set

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
VISCAL = str(Path(sys.executable).with_name("viscal"))
DEG = math.pi / 180


def _rot(rng, n, angle=None):
    """n random rotations (of a given angle about random axes)."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang = rng.uniform(0, math.pi, n) if angle is None else np.broadcast_to(angle, (n,))
    return Rotation.from_rotvec(axis * np.asarray(ang)[:, None])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), n=st.integers(12, 40),
       flipped=st.floats(0.0, 0.4), noise=st.floats(0.05, 1.0))
@example(seed=1281, n=13, flipped=0.0, noise=1.0)
def test_the_motion_picks_the_true_solution_and_rejects_what_it_cannot_tell(seed, n, flipped,
                                                                            noise):
    """R_i = X P_i Z with unknown mount rotations X, Z and noise of ``noise`` deg per
    axis; each view's other solution is the truth turned by 0-60 deg, and the set's first
    solution is the wrong one in a fraction ``flipped`` of the views; three views are
    wrong altogether (both solutions 20-40 deg off). The choice never takes the wrong
    solution of a view whose wrong solution is beyond twice the threshold; the wrong views
    are rejected as flipped; a view is called ambiguous only when its two solutions are
    within twice the threshold of each other."""
    rng = np.random.default_rng(seed)
    x, z = _rot(rng, 1)[0], _rot(rng, 1)[0]
    pred = _rot(rng, n)
    truth = x * pred * z
    meas = Rotation.from_rotvec(rng.normal(0, noise * DEG, (n, 3))) * truth
    sep = rng.uniform(0, 60 * DEG, n)
    other = _rot(rng, n, sep) * meas
    bad = rng.choice(n, 3, replace=False)
    meas_v, other_v = meas.as_rotvec(), other.as_rotvec()
    # both solutions of a wrong view 20-40 deg from the truth (turning the measured ones
    # again could bring one back near the truth: seed 1281 did)
    turn = _rot(rng, 3, rng.uniform(20 * DEG, 40 * DEG, 3))
    meas_v[bad] = (turn * truth[bad]).as_rotvec()
    other_v[bad] = (_rot(rng, 3, rng.uniform(20 * DEG, 40 * DEG, 3)) * truth[bad]).as_rotvec()
    swap = rng.uniform(size=n) < flipped
    swap[bad] = False
    first, second = np.where(swap[:, None], other_v, meas_v), np.where(swap[:, None], meas_v, other_v)
    res = resolve(pred.as_matrix(), first, second, seed=1)
    thr = res.threshold
    assert thr < max(8 * noise * DEG, 0.25 * DEG) + 1e-12   # 5 sigma, sigma from the data
    good = np.setdiff1d(np.arange(n), bad)
    truth_index = swap.astype(int)         # where the true solution sits (0: first)
    margin = 2 * thr + 6 * noise * DEG
    clear = good[sep[good] > margin]
    assert len(clear) >= 3
    assert (res.choice[clear] == truth_index[clear]).all()
    assert (res.choice[bad] == -2).all()
    assert all("flipped marker pose" in res.reasons[i] for i in bad)
    amb = np.flatnonzero(res.choice == -1)
    assert (sep[amb] < margin).all()
    assert all("ambiguous marker pose: both PnP solutions agree" in res.reasons[i] for i in amb)
    wrong = good[(res.choice[good] >= 0) & (res.choice[good] != truth_index[good])]
    assert (sep[wrong] < margin).all()   # a wrong pick only where the two are close anyway


def test_too_few_views_or_no_other_solution_leave_the_set_alone():
    rng = np.random.default_rng(0)
    pred = _rot(rng, 5)
    assert resolve(pred.as_matrix(), pred.as_rotvec(), pred.as_rotvec()) is None
    from handeye_sim import simulate
    nominal, _, _, cs = simulate("eye-in-hand", "camera", n=12, seed=1)
    out, rejected = resolve_set(nominal, cs)               # no alt_* columns
    assert out is cs and rejected == []


# ----- a rendered single-tag set ---------------------------------------------------------

@pytest.mark.parametrize("setup, case, free", [("eye-in-hand", "camera+offsets", "offsets,camera"),
                                               ("eye-to-hand", "camera", "camera")])
def test_rendered_single_apriltag_set_flips_resolved_and_wrong_views_listed(tmp_path, setup,
                                                                            case, free):
    """Panda, the camera mount 8 mm / 1.5 deg off (eye-in-hand: and the joint offsets up
    to 0.5 deg); one 3 cm AprilTag (36h11, id 5) on the table (eye-in-hand) or the hand
    (eye-to-hand) rendered at 60 reachable configurations by a noisy camera (read noise 6
    grey levels), ingested by ``viscal ingest-images`` (both PnP solutions kept), two
    views made wrong (both solutions turned by 15 deg), calibrated by ``viscal calibrate``.
    Measured: eye-in-hand 50 views detected, 2 with the wrong solution first; eye-to-hand
    42 and 4 -- every one set right; the two wrong views rejected as flipped and listed;
    the camera frame within 0.03 mm / 0.004 deg of the truth."""
    import cv2

    from handeye_sim import exported_vs_truth, panda
    from viscal.robots import load_model, save_model
    from viscal.sim.board import BoardRenderer
    from viscal.sim.handeye import scenario
    from viscal.sim.truth import View
    from viscal.vision.camera import PinholeCamera, save_camera

    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
    save_camera(tmp_path / "cam.yaml", cam)
    (tmp_path / "tag.yaml").write_text("kind: marker\ndictionary: DICT_APRILTAG_36h11\n"
                                       "id: 5\nsize: 0.03\n")
    from viscal.vision.targets import load_board
    board = load_board(tmp_path / "tag.yaml")
    nominal = panda(setup)
    save_model(nominal, tmp_path / "m.yaml")
    view = View(z_min=0.35, z_max=1.0, half_fov_x=20 * DEG, half_fov_y=15 * DEG,
                front_min=-math.inf)
    truth, _, sim = scenario(nominal, case, "camera_joint", "board_joint", n=60,
                             seed=2, view=view)
    pred = truth.predict(sim.joints, orientation=True)
    rng = np.random.default_rng(9)
    renderer = BoardRenderer(board, cam, supersample=2, read_noise=6.0)
    rows = ["image," + ",".join(nominal.joint_names)]
    for k, q in enumerate(sim.joints):
        assert cv2.imwrite(str(tmp_path / f"f{k:02d}.png"),
                           renderer.render(pred.points[k], pred.rotations[k], rng))
        rows.append(f"f{k:02d}.png," + ",".join(f"{v:.12g}" for v in q))
    (tmp_path / "j.csv").write_text("\n".join(rows) + "\n")
    r = subprocess.run([VISCAL, "ingest-images", tmp_path / "j.csv", "--robot", tmp_path / "m.yaml",
                        "--board", tmp_path / "tag.yaml", "--camera", tmp_path / "cam.yaml",
                        "-o", tmp_path / "s.csv"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cs = read_set(tmp_path / "s.csv", nominal.joint_names)
    assert cs.valid.sum() >= 35
    true_rot = Rotation.from_matrix(pred.rotations)

    def err(cols):
        rv = np.nan_to_num(np.column_stack([cs.quality[c] for c in cols]))
        return (Rotation.from_rotvec(rv) * true_rot.inv()).magnitude()

    e_first, e_other = err(("rx", "ry", "rz")), err(("alt_rx", "alt_ry", "alt_rz"))
    has = cs.valid & np.isfinite(cs.quality["alt_rx"])
    flipped = np.flatnonzero(has & (e_other < e_first))
    assert len(flipped) >= 1                               # the ambiguity is there
    # two wrong views: both solutions turned by 15 deg
    bad = np.flatnonzero(cs.valid & ~np.isin(np.arange(len(cs)), flipped))[[4, 17]]
    turn = Rotation.from_rotvec([15 * DEG, 0, 0])
    for k in bad:
        for pre in ("", "alt_"):
            cols = [pre + c for c in ("rx", "ry", "rz")]
            rv = (turn * Rotation.from_rotvec([cs.quality[c][k] for c in cols])).as_rotvec()
            for c, v in zip(cols, rv):
                cs.quality[c][k] = v
    write_set(tmp_path / "s2.csv", cs)

    out, rejected = resolve_set(nominal, cs)
    e_chosen = (Rotation.from_rotvec(np.nan_to_num(out.rotations())) * true_rot.inv()).magnitude()
    # the truth can tell: one solution within 4 deg of it, the other more than 10 deg away
    tellable = np.flatnonzero(has & (np.minimum(e_first, e_other) < 4 * DEG)
                              & (np.maximum(e_first, e_other) > 10 * DEG))
    tellable = np.setdiff1d(tellable, bad)
    assert len(tellable) >= 30 and set(flipped) - set(tellable) == set()
    assert out.valid[tellable].all()
    assert (e_chosen[tellable] < 4 * DEG).all()            # every one set right
    assert sorted(i for i, _ in rejected) == sorted(bad.tolist())

    r = subprocess.run([VISCAL, "calibrate", tmp_path / "s2.csv", "--robot", tmp_path / "m.yaml",
                        "--mode", "custom", "--free", free, "-o", tmp_path / "cal.yaml",
                        "--json", "--no-record"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    listed = {d["index"]: d["reason"] for d in json.loads(r.stdout)["rejected"]}
    for k in bad:
        assert "flipped marker pose: no PnP solution agrees with the robot's motion" in listed[k]
    after, _ = exported_vs_truth(load_model(tmp_path / "cal.yaml"), truth, setup,
                                 links=["camera_optical_frame"], workdir=str(tmp_path))
    assert after["camera_optical_frame"][0] < 0.2e-3
    assert after["camera_optical_frame"][1] < 0.02 * DEG
