"""Several arms sharing one head: Robonaut's left arm as the mirror of the right, a target
per hand, the set's ``target`` column, and joint calibration of both arms."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.calibrate.engine import Options, calibrate, calibrate_set
from viscal.dataset import CalibrationSet, SetWriter, read_set, write_set
from viscal.errors import CalibrationError, DataError
from viscal.robots import load_model, load_robot, save_model
from viscal.sim.truth import as_built, sample_configurations

VISCAL = str(Path(sys.executable).with_name("viscal"))
SHARED = ("neck.", "neck_base.", "eye_mount.")


@pytest.fixture(scope="module")
def both():
    return load_robot("robonaut-a+both")


def collect(truth, n, seed, noise=0.003):
    """``n`` samples per arm: configurations with that hand's fixture in view."""
    rng = np.random.default_rng(seed)
    qs, ys, ts = [], [], []
    for t in range(len(truth.fixtures)):
        q = sample_configurations(truth, n, rng, target=t)
        qs.append(q)
        ys.append(truth.predict(q, target=t).points + rng.normal(0, noise, (n, 3)))
        ts.append(np.full(n, t))
    return np.concatenate(qs), np.concatenate(ys), np.concatenate(ts)


def test_the_left_arm_is_the_mirror_of_the_right(both):
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (50, len(both.joint_names)))
    right = [both.joint_names.index(f"arm.{n.split('.', 1)[1]}") for n in both.joint_names
             if n.startswith("left_arm.")]
    left = [k for k, n in enumerate(both.joint_names) if n.startswith("left_arm.")]
    qm = q.copy()
    qm[:, left] = -q[:, right]
    p_right = both.hand_point_base(q, target=0)
    p_left = both.hand_point_base(qm, target=1)
    np.testing.assert_allclose(p_left, p_right * [1, -1, 1], atol=1e-12)
    lim = both.joint_limits
    np.testing.assert_allclose(lim[left], -lim[right][:, ::-1])
    # the single-arm model is untouched: same names, same predictions
    one = load_robot("robonaut-a")
    assert [n for n in both.names if n in one.index] == one.names
    np.testing.assert_allclose(one.predict(q[:, [both.joint_names.index(n) for n in one.joint_names]]).points,
                               both.predict(q).points)


def test_prediction_jacobian_per_target_matches_finite_differences(both):
    rng = np.random.default_rng(1)
    q = sample_configurations(both, 6, rng, target=1)
    q = np.concatenate([q, sample_configurations(both, 6, rng, target=0)])
    t = np.repeat([1, 0], 6)
    pred = both.predict(q, jacobian=True, target=t)
    h = 1e-7
    for k in rng.choice(both.n_params, 12, replace=False):
        e = np.zeros(both.n_params)
        e[k] = h
        fd = (both.predict(q, both.values + e, target=t).points
              - both.predict(q, both.values - e, target=t).points) / (2 * h)
        np.testing.assert_allclose(pred.d_params[:, :, k], fd, atol=1e-6)


def test_model_file_round_trip_and_errors(both, tmp_path):
    path = tmp_path / "both.yaml"
    save_model(both, path)
    back = load_model(path)
    assert back.names == both.names and [f.name for f in back.fixtures] == ["fixture", "left_fixture"]
    np.testing.assert_array_equal(back.values, both.values)
    text = path.read_text().replace("arm: left_arm", "arm: right_arm")
    path.write_text(text)
    with pytest.raises(Exception) as exc:
        load_model(path)
    assert "right_arm" in str(exc.value) and "line" in str(exc.value)


def test_target_column_round_trip_and_resume(both, tmp_path):
    q, y, t = collect(as_built(both, 1), 5, 2)
    names = np.array(["", "left_fixture"], dtype=object)[t]
    cs = CalibrationSet.from_arrays(both.joint_names, q, y, meta={"robot": "robonaut-a+both"},
                                    targets=names)
    path = tmp_path / "s.csv"
    write_set(path, cs)
    back = read_set(path, both.joint_names)
    assert list(back.targets) == list(names)
    assert "target" in path.read_text().splitlines()[3].split(",")
    w = SetWriter(tmp_path / "w.csv", both.joint_names, {"robot": "r"}, target="left_fixture")
    w.append(q[0], y[0])
    w.close()
    w = SetWriter(tmp_path / "w.csv", both.joint_names, {"robot": "r"}, resume=True)
    w.append(q[1], y[1])
    w.close()
    assert list(read_set(tmp_path / "w.csv").targets) == ["left_fixture"] * 2
    bad = path.read_text().replace("left_fixture", "left fixture!", 1)
    path.write_text(bad)
    with pytest.raises(DataError, match="target"):
        read_set(path)


def test_both_arms_jointly_determine_the_shared_head_better(both):
    """Both arms calibrated together vs each arm alone, on the same samples: the shared
    neck and camera parameters are better determined, and neither arm's held-out error
    against the truth is worse. (A truth the full model can represent: with the
    simulator's unmodelled 1 mm / 0.1 deg errors each arm alone bends the shared neck
    towards its own workspace, and the joint fit is only as good -- bench/multiarm.py.)"""
    truth = as_built(both, 3, 0.0, 0.0)
    q, y, t = collect(truth, 60, 4)
    rng = np.random.default_rng(9)
    qt = np.concatenate([sample_configurations(truth, 200, rng, target=k) for k in (0, 1)])
    tt = np.repeat([0, 1], 200)
    opts = Options(folds=0)
    joint = calibrate(both, q, y, "full", options=opts, targets=t)
    sig_joint = {p.name: p.sigma for p in joint.parameters if p.free}
    for k in (0, 1):
        alone = calibrate(both, q[t == k], y[t == k], "full", options=opts, targets=t[t == k])
        sig_alone = {p.name: p.sigma for p in alone.parameters if p.free}
        shared = [n for n in sig_alone if n.startswith(SHARED) and n in sig_joint]
        assert shared
        assert np.median([sig_joint[n] / sig_alone[n] for n in shared]) < 0.85
        truth_pts = truth.predict(qt[tt == k], target=k).points
        e_joint = np.linalg.norm(joint.model.predict(qt[tt == k], target=k).points - truth_pts,
                                 axis=1).mean()
        e_alone = np.linalg.norm(alone.model.predict(qt[tt == k], target=k).points - truth_pts,
                                 axis=1).mean()
        assert e_joint <= 1.05 * e_alone, (k, e_joint, e_alone)
        # the other arm, never seen alone, is held with a reason rather than guessed
        other = "left_arm." if k == 0 else "arm."
        assert all(not p.free for p in alone.parameters if p.name.startswith(other))


def test_unknown_target_name_is_a_clear_error(both, tmp_path):
    q, y, t = collect(as_built(both, 1), 10, 5)
    with pytest.raises(CalibrationError, match="no target 'middle_fixture'"):
        calibrate(both, q, y, "daily", targets=np.array(["middle_fixture"] * len(q), dtype=object))
    cs = CalibrationSet.from_arrays(both.joint_names, q, y, meta={"robot": "robonaut-a+both"},
                                    targets=["nope"] * len(q))
    path = tmp_path / "s.csv"
    write_set(path, cs)
    out = subprocess.run([VISCAL, "calibrate", str(path), "--robot", "robonaut-a+both",
                          "--mode", "daily"], capture_output=True, text=True)
    assert out.returncode == 2 and "no target 'nope'" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr


def test_cli_calibrates_both_arms_from_one_set(both, tmp_path):
    truth = as_built(both, 2)
    q, y, t = collect(truth, 50, 6)
    cs = CalibrationSet.from_arrays(both.joint_names, q, y, meta={"robot": "robonaut-a+both"},
                                    targets=np.array(["fixture", "left_fixture"], dtype=object)[t])
    path = tmp_path / "s.csv"
    write_set(path, cs)
    res = calibrate_set(both, read_set(path, both.joint_names), "daily")
    assert res.after["mean"] < 0.5 * res.before["mean"]
    out = subprocess.run([VISCAL, "calibrate", str(path), "--robot", "robonaut-a+both", "--mode",
                          "full", "-o", str(tmp_path / "cal.yaml")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    cal = load_model(tmp_path / "cal.yaml")
    assert len(cal.fixtures) == 2
    assert math.isfinite(cal.value("left_arm.elbow_roll.theta"))


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_collect_each_arm_in_the_simulator_then_calibrate_both(tmp_path):
    """The whole path on the simulated two-armed Robonaut: configurations per arm (the
    other arm parked), rendered depth + BallFinder, one set per arm with its target
    column, both calibrated together."""
    sets = []
    for target in ("fixture", "left_fixture"):
        cfg, out = tmp_path / f"{target}.yaml", tmp_path / f"{target}.csv"
        r = subprocess.run([VISCAL, "configs", "generate", "--robot", "robonaut-a+both", "-n", "30",
                            "--seed", "3", "--target", target, "-o", str(cfg)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a+both", "--configs",
                            str(cfg), "--target", target, "-o", str(out), "--quiet"],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        cs = read_set(out)
        assert set(cs.targets) == {target} and cs.valid.mean() > 0.7, cs.reason
        sets.append(str(out))
    r = subprocess.run([VISCAL, "calibrate", *sets, "--robot", "robonaut-a+both", "--mode", "daily",
                        "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import json
    res = json.loads(r.stdout)
    assert res["errors"]["after"]["train"]["mean"] < 0.5 * res["errors"]["before"]["train"]["mean"]


def _dual_arm_urdf(torso: bool = False) -> str:
    """A small two-armed robot with a pan-tilt camera head on its base (and, with
    ``torso``, a waist joint both arms hang from but the head does not)."""
    def joint(name, parent, child, xyz, axis="0 0 1", kind="revolute"):
        lim = '<limit lower="-2" upper="2" effort="1" velocity="1"/>' if kind != "fixed" else ""
        ax = f'<axis xyz="{axis}"/>' if kind != "fixed" else ""
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
                f'<child link="{child}"/><origin xyz="{xyz}" rpy="0 0 0"/>{ax}{lim}</joint>')
    links = ["base", "waist", "neck", "camera", "optical", "l1", "l2", "l3", "lhand", "r1", "r2",
             "r3", "rhand"]
    body = "waist" if torso else "base"
    joints = [joint("waist_joint", "base", "waist", "0 0 0.1", kind="revolute" if torso else "fixed"),
              joint("pan", "base", "neck", "0 0 0.5"), joint("tilt", "neck", "camera", "0 0 0.1", "0 1 0"),
              '<joint name="optical_joint" type="fixed"><parent link="camera"/><child link="optical"/>'
              '<origin xyz="0.05 0 0" rpy="-1.5708 0 -1.5708"/></joint>']
    for side, y in (("l", 0.2), ("r", -0.2)):
        joints += [joint(f"{side}_j1", body, f"{side}1", f"0 {y} 0.3", "0 1 0"),
                   joint(f"{side}_j2", f"{side}1", f"{side}2", "0.3 0 0", "0 0 1"),
                   joint(f"{side}_j3", f"{side}2", f"{side}3", "0.3 0 0", "0 1 0"),
                   joint(f"{side}_hand_joint", f"{side}3", f"{side}hand", "0.1 0 0", kind="fixed")]
    return ('<?xml version="1.0"?><robot name="duo">' + "".join(f'<link name="{n}"/>' for n in links)
            + "".join(joints) + "</robot>")


def test_urdf_with_two_target_links_calibrates_both_arms(tmp_path):
    urdf = tmp_path / "duo.urdf"
    urdf.write_text(_dual_arm_urdf())
    r = subprocess.run([VISCAL, "model", "from-urdf", str(urdf), "--camera-link", "optical",
                        "--target-link", "lhand", "--target-link", "rhand", "-o",
                        str(tmp_path / "duo.yaml")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = load_model(tmp_path / "duo.yaml")
    assert [f.name for f in m.fixtures] == ["fixture", "fixture2"] and len(m.arms) == 2
    assert m.meta["fixtures"] == {"fixture": "lhand", "fixture2": "rhand"}
    # truth: joint offsets of both arms and the head; both arms' samples calibrate them all
    truth = m.with_values(m.values + np.where([i.group == "offsets" for i in m.infos],
                                              np.random.default_rng(3).uniform(-0.01, 0.01, m.n_params), 0))
    rng = np.random.default_rng(4)
    lim = m.joint_limits
    q = rng.uniform(lim[:, 0] * 0.5, lim[:, 1] * 0.5, (80, len(lim)))
    t = np.repeat([0, 1], 40)
    y = truth.predict(q, target=t).points + rng.normal(0, 1e-4, (80, 3))
    res = calibrate(m, q, y, "daily", targets=t, options=Options(folds=0))
    est = {p.name: p.value for p in res.parameters if p.free}
    for n in ("l_j2.offset", "r_j2.offset", "tilt.offset"):
        assert abs(est[n] - truth.value(n)) < 2e-3, (n, est[n], truth.value(n))
    # arms hanging from one waist joint are not separate chains: refused, naming it
    urdf.write_text(_dual_arm_urdf(torso=True))
    r = subprocess.run([VISCAL, "model", "from-urdf", str(urdf), "--camera-link", "optical",
                        "--target-link", "lhand", "--target-link", "rhand", "-o",
                        str(tmp_path / "duo2.yaml")], capture_output=True, text=True)
    assert r.returncode == 2 and "waist" in r.stderr and "Traceback" not in r.stderr, r.stderr
