"""Reaching (viscal.reach): round trips on DH, several-arm and URDF models, honest failures,
the posterior uncertainty at the reached point, the workspace correction, the CLI."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from viscal.cli import main
from viscal.reach.correction import WorkspaceCorrection
from viscal.reach.solve import Options, ReachError, arm_joints, reach
from viscal.reach.uncertainty import point_covariance, sigmas
from viscal.robots import load_robot

PANDA = Path(str(resources.files("viscal") / "data" / "panda" / "panda_eye_to_hand.urdf"))
MODELS = {name: load_robot(name) for name in ("robonaut-a", "robonaut-a+both")}


def _panda(target_link="board_link", target_pose=True):
    from viscal.robots.urdf import model_from_urdf
    return model_from_urdf(PANDA, "camera_optical_frame", target_link, setup="eye-to-hand",
                           target_pose=target_pose)


def _goal(model, rng, target=0, margin=0.1):
    """A configuration within the limits (less ``margin``) and its target's eye point."""
    lim = model.joint_limits
    q = rng.uniform(lim[:, 0] + margin, lim[:, 1] - margin)
    return q, model.predict(q[None], target=target).points[0]


def _near(model, q, target=0):
    """Mid-limits for the reaching arm, ``q`` for every other joint (the head's)."""
    near = q.copy()
    arm = arm_joints(model, target)
    near[arm] = model.joint_limits[arm].mean(axis=1)
    return near


def _check(model, r, goal, target=0):
    lim = model.joint_limits
    assert np.all(r.q >= lim[:, 0] - 1e-12) and np.all(r.q <= lim[:, 1] + 1e-12)
    got = model.predict(r.q[None], target=target).points[0]
    assert np.linalg.norm(got - goal) < 1e-6
    assert r.error < 1e-6


def test_random_reachable_points_are_reached_within_limits():
    m = MODELS["robonaut-a"]
    rng = np.random.default_rng(3)
    for _ in range(15):
        q, y = _goal(m, rng)
        near = _near(m, q)
        r = reach(m, y, near=near)
        _check(m, r, y)
        # the head is held where it saw the goal from
        head = [m.joint_names.index(n) for n in m.joints_of(m.head)]
        assert np.array_equal(r.q[head], q[head])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(MODELS)), seed=st.integers(0, 2**31 - 1),
       left=st.booleans())
def test_property_round_trip_any_model_any_arm(name, seed, left):
    m = MODELS[name]
    target = 1 if (left and len(m.fixtures) > 1) else 0
    q, y = _goal(m, np.random.default_rng(seed), target)
    r = reach(m, y, near=_near(m, q, target), target=target, options=Options(seed=seed % 97))
    _check(m, r, y, target)
    # only the reaching arm moved
    others = np.setdiff1d(np.arange(len(q)), arm_joints(m, target))
    assert np.array_equal(r.q[others], q[others])


def test_pose_goal_is_reached():
    m = MODELS["robonaut-a"]
    rng = np.random.default_rng(11)
    q, y = _goal(m, rng)
    rot = m.predict(q[None], orientation=True).rotations[0]
    r = reach(m, y, near=_near(m, q), rotation=rot)
    _check(m, r, y)
    got = m.predict(r.q[None], orientation=True).rotations[0]
    assert np.linalg.norm(got - rot) < 1e-5 and r.rot_error < 1e-6


def test_the_nearest_solution_is_chosen():
    # a redundant arm: starting near a known solution returns (close to) that one
    m = MODELS["robonaut-a"]
    rng = np.random.default_rng(5)
    q, y = _goal(m, rng, margin=0.3)
    near = q + rng.normal(0.0, 0.02, size=q.shape)
    near[7:] = q[7:]
    r = reach(m, y, near=near)
    _check(m, r, y)
    assert r.distance < 0.1


def test_unreachable_point_fails_with_its_distance():
    m = MODELS["robonaut-a"]
    q, y = _goal(m, np.random.default_rng(0))
    far = y + 3.0 * y / np.linalg.norm(y)  # 3 m further along the line of sight
    with pytest.raises(ReachError, match="out of reach by") as exc:
        reach(m, far, near=_near(m, q))
    assert 2.0 < exc.value.gap < 3.0 + 1e-9
    assert exc.value.q is not None


def test_a_joint_limit_in_the_way_is_named():
    m = load_robot("robonaut-a")
    q = m.joint_limits.mean(axis=1)
    q[3] = -1.2  # elbow pitch
    goal_q = q.copy()
    goal_q[3] = -0.6
    y = m.predict(goal_q[None]).points[0]
    lim = m.joint_limits.copy()
    lim[:7, 0], lim[:7, 1] = q[:7] - 0.02, q[:7] + 0.02  # every arm joint nearly locked
    m.joint_limits = lim
    with pytest.raises(ReachError, match="at a joint limit") as exc:
        reach(m, y, near=q)
    assert "arm.elbow_pitch" in exc.value.limits
    assert exc.value.gap > 0.05


def test_bad_goals_are_typed_errors():
    m = MODELS["robonaut-a"]
    with pytest.raises(ReachError, match="3 finite"):
        reach(m, [0.1, np.nan, 0.5])
    with pytest.raises(ReachError, match="--near must give 9"):
        reach(m, [0.1, 0.1, 0.5], near=[0.0] * 3)
    with pytest.raises(ReachError, match="rotation matrix"):
        reach(m, [0.1, 0.1, 0.5], rotation=np.ones((3, 3)))


def test_uncertainty_is_the_posterior_propagated():
    m = MODELS["robonaut-a"]
    q, y = _goal(m, np.random.default_rng(2))
    names = ["arm.shoulder_pitch.theta", "neck.yaw.theta", "left_fixture.x"]
    s = np.array([1e-3, 2e-3, 5e-3])
    cov = np.diag(s ** 2)
    c, left = point_covariance(m, q, names, cov)
    assert left == ["left_fixture.x"]  # not a parameter of this model
    # the same by central differences of the prediction
    jac = []
    for n in names[:2]:
        k, h = m.index[n], 1e-6
        vp, vm = m.values.copy(), m.values.copy()
        vp[k] += h
        vm[k] -= h
        jac.append((m.predict(q[None], vp).points[0] - m.predict(q[None], vm).points[0]) / (2 * h))
    jac = np.array(jac).T
    want = jac @ np.diag(s[:2] ** 2) @ jac.T
    assert np.allclose(c, want, rtol=1e-5, atol=1e-12)
    total, axes = sigmas(c)
    assert math.isclose(total, math.sqrt(np.trace(want)), rel_tol=1e-5)
    assert np.allclose(axes, np.sqrt(np.diag(want)), rtol=1e-5)


def test_workspace_correction_interpolates_bilinearly():
    seen = np.array([[0.1 * i, 0.1 * j, 0.6 + 0.01 * i] for i in range(3) for j in range(3)])
    field = lambda p: np.column_stack([0.02 * p[:, 0], -0.01 * p[:, 1], 0.03 + 0 * p[:, 0]])  # noqa: E731
    corr = WorkspaceCorrection(seen, field(seen))
    assert np.allclose(corr(seen), field(seen))
    inside = np.array([[0.05, 0.13, 0.605], [0.17, 0.02, 0.617]])
    assert np.allclose(corr(inside), field(inside), atol=1e-12)  # linear fields exactly
    outside = np.array([[0.5, 0.1, 0.6]])  # beyond the grid's edge: held at the edge
    assert np.allclose(corr(outside), field(np.array([[0.2, 0.1, 0.62]])))
    assert np.allclose(corr.corrected(inside), inside - field(inside))


def test_tool_link_reaches_with_the_calibrated_urdf():
    # the Panda eye-to-hand: calibrated on board poses, the gripper's grasp point reaches
    # a point the camera sees within the calibration's predicted error
    from viscal.calibrate.engine import calibrate_set
    from viscal.calibrate.selection import select
    from viscal.reach.tool import FIXTURE_PREFIX, tool_model
    from viscal.sim.handeye import scenario

    nominal = _panda()
    truth, _, cs = scenario(nominal, "camera+offsets", "camera_joint", "board_joint", n=60,
                            seed=4)
    res = calibrate_set(nominal, cs, "custom", select(nominal, "custom", ["offsets", "camera"]))
    tool, true_tool = tool_model(res.model, "panda_grasptarget"), tool_model(truth,
                                                                             "panda_grasptarget")
    nominal_tool = tool_model(nominal, "panda_grasptarget")
    assert tool.meta["tool_link"] == "panda_grasptarget"
    rng = np.random.default_rng(8)
    misses, nominal_misses, sig = [], [], []
    for _ in range(6):
        q, goal = _goal(true_tool, rng, margin=0.3)
        r = reach(tool, goal, near=q + rng.normal(0, 0.05, q.shape))
        misses.append(np.linalg.norm(true_tool.predict(r.q[None]).points[0] - goal))
        c, _ = point_covariance(tool, r.q, res.covariance_names, res.covariance,
                                skip=(FIXTURE_PREFIX,))
        sig.append(sigmas(c)[0])
        rn = reach(nominal_tool, goal, near=q)
        nominal_misses.append(np.linalg.norm(true_tool.predict(rn.q[None]).points[0] - goal))
    misses, sig = np.array(misses), np.array(sig)
    assert np.all(misses < 3 * sig + 1e-4), (misses, sig)
    assert np.mean(misses) < 0.2 * np.mean(nominal_misses)


def test_cli_end_to_end(tmp_path, capsys):
    m = MODELS["robonaut-a"]
    q, y = _goal(m, np.random.default_rng(9))
    near = ",".join(f"{n}={v}" for n, v in zip(m.joint_names[7:], q[7:]))
    point = ",".join(f"{v:.9f}" for v in y)
    assert main(["reach", "--robot", "robonaut-a", f"--point={point}", "--near", near,
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    qr = np.array([out["joints"][n] for n in m.joint_names])
    assert np.linalg.norm(m.predict(qr[None]).points[0] - np.round(y, 9)) < 1e-6
    assert out["sigma_m"] is None
    # with a covariance file (the history's JSON shape): sigma in the output
    cov = tmp_path / "cal.json"
    cov.write_text(json.dumps({"covariance": {"names": ["arm.shoulder_pitch.theta"],
                                              "matrix": [[1e-6]]}}))
    assert main(["reach", "--robot", "robonaut-a", f"--point={point}", "--near", near,
                 "--covariance", str(cov)]) == 0
    text = capsys.readouterr().out
    assert "predicted uncertainty" in text and "mm RMS" in text
    # out of reach: exit 2, one line, the distance
    assert main(["reach", "--robot", "robonaut-a", "--point", "0.1,0.1,3.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "out of reach by" in err[0] and " cm" in err[0]
    for args, needle in ((["--point", "0.1,0.1"], "expected 3"),
                         (["--point", "0.1,0.1,0.5", "--near", "arm.knee=1"], "no joint 'arm.knee'"),
                         (["--point", "0.1,0.1,0.5", "--covariance", str(tmp_path / "no.json")],
                          "no.json")):
        assert main(["reach", "--robot", "robonaut-a", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_cli_tool_link_and_target(tmp_path, capsys):
    from viscal.robots import save_model
    path = tmp_path / "panda.yaml"
    save_model(_panda(), path)
    tool = _panda("panda_grasptarget", target_pose=False)
    q, y = _goal(tool, np.random.default_rng(1), margin=0.3)
    point = ",".join(f"{v:.9f}" for v in y)
    assert main(["reach", "--robot", str(path), "--tool-link", "panda_grasptarget",
                 f"--point={point}", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    qr = np.array([out["joints"][n] for n in tool.joint_names])
    assert np.linalg.norm(tool.predict(qr[None]).points[0] - np.round(y, 9)) < 1e-6
    both = MODELS["robonaut-a+both"]
    q, y = _goal(both, np.random.default_rng(2), target=1)
    near = ",".join(f"{n}={v}" for n, v in zip(both.joint_names, q) if n.startswith("neck."))
    assert main(["reach", "--robot", "robonaut-a+both", "--target", "left_fixture",
                 "--point=" + ",".join(f"{v:.9f}" for v in y), "--near", near, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["target"] == "left_fixture"
    assert main(["reach", "--robot", "robonaut-a", "--tool-link", "x", "--point",
                 "0.1,0.1,0.5"]) == 2
    assert "not made from a URDF" in capsys.readouterr().err


def test_a_pose_only_model_is_refused():
    from viscal.robots.poses import model_from_poses
    m = model_from_poses("eye-to-hand")
    with pytest.raises(ReachError, match="pose-only"):
        reach(m, [0.1, 0.0, 0.8])
