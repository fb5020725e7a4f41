"""The camera-to-joints time offset: its prediction and Jacobian, its estimation from
samples in motion, and its being held and named on still data."""


import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.calibrate.engine import calibrate
from viscal.calibrate.selection import select
from viscal.calibrate.timing import set_velocities
from viscal.dataset import CalibrationSet
from viscal.errors import DataError
from viscal.robots import load_model, load_robot, save_model
from viscal.sim.truth import as_built, drift_offsets, measure, sample_configurations

NAME = "time.offset"


@pytest.fixture(scope="module")
def robot():
    return load_robot("robonaut-a")


def _moving(truth, n, offset, noise, seed):
    """Samples in motion: stamped joints q, velocities dq, and what the camera saw at
    q + dq * offset (the exposure) with noise (m)."""
    rng = np.random.default_rng(seed)
    q = sample_configurations(truth, n, rng)
    dq = rng.normal(0.0, 0.3, q.shape)
    return q, dq, measure(truth, q + dq * offset, noise, rng)


def test_every_model_has_the_offset_in_group_time(robot):
    info = robot.infos[robot.index[NAME]]
    assert (info.group, info.kind) == ("time", "time") and robot.value(NAME) == 0.0


@settings(max_examples=15, deadline=None)
@given(st.floats(-0.1, 0.1), st.integers(0, 10_000))
def test_prediction_moves_along_dq_and_the_jacobian_matches(offset, seed):
    m = load_robot("robonaut-a")
    rng = np.random.default_rng(seed)
    q = sample_configurations(m, 4, rng)
    dq = rng.normal(0, 0.4, q.shape)
    p = m.values.copy()
    p[m.index[NAME]] = offset
    # the prediction is that of the shifted configurations
    assert np.allclose(m.predict(q, p, dq=dq).points, m.predict(q + dq * offset).points,
                       atol=1e-12)
    # without velocities the offset does nothing
    assert np.array_equal(m.predict(q, p).points, m.predict(q).points)
    k = m.index[NAME]
    full = m.predict(q, p, jacobian=True, dq=dq)
    only = m.predict(q, p, jacobian=True, wrt=np.array([0, k]), dq=dq)
    h = 1e-6
    p2 = p.copy()
    p2[k] += h
    num = (m.predict(q, p2, dq=dq).points - m.predict(q, p, dq=dq).points) / h
    assert np.allclose(full.d_params[:, :, k], num, atol=1e-5)
    assert np.allclose(only.d_params[:, :, 1], full.d_params[:, :, k], atol=1e-12)
    # the column is the joint Jacobian times dq
    assert np.allclose(full.d_params[:, :, k], np.einsum("nij,nj->ni", full.d_joints, dq),
                       atol=1e-12)


def test_offset_is_estimated_from_samples_in_motion(robot):
    truth = drift_offsets(as_built(robot, 1), 1, 1)
    start = as_built(robot, 1)
    q, dq, y = _moving(truth, 120, 0.040, 0.002, 5)
    res = calibrate(start, q, y, "daily", velocities=dq)
    est = next(p for p in res.parameters if p.name == NAME)
    assert est.status == "free"
    assert abs(est.value - 0.040) < 3 * est.sigma and abs(est.value - 0.040) < 0.003
    held = calibrate(start, q, y, "daily", select(start, "daily", fixed=["time"]), velocities=dq)
    assert NAME not in {p.name for p in held.parameters if p.status == "free"}
    assert held.after_inliers["rms"] > 1.5 * res.after_inliers["rms"]


def test_still_data_hold_and_name_the_offset(robot):
    truth = drift_offsets(as_built(robot, 1), 1, 1)
    rng = np.random.default_rng(2)
    q = sample_configurations(truth, 80, rng)
    y = measure(truth, q, 0.002, rng)
    res = calibrate(as_built(robot, 1), q, y, "complete")
    held = dict(res.unidentifiable)
    assert NAME in held and "no joint velocities" in held[NAME]
    res = calibrate(as_built(robot, 1), q, y, "custom", select(robot, "custom", ["offsets", "time"]),
                    velocities=np.zeros_like(q))
    assert "taken still" in dict(res.unidentifiable)[NAME]
    # daily on still data: the offset is not part of the calibration at all
    daily = calibrate(as_built(robot, 1), q, y, "daily")
    assert NAME not in dict(daily.unidentifiable)
    assert next(p for p in daily.parameters if p.name == NAME).status == "fixed"


def test_set_velocities_columns(robot, tmp_path):
    rng = np.random.default_rng(0)
    q = sample_configurations(robot, 5, rng)
    dq = rng.normal(0, 0.2, q.shape)
    quality = {f"dq_{j}": dq[:, k] for k, j in enumerate(robot.joint_names)}
    cs = CalibrationSet.from_arrays(robot.joint_names, q, robot.predict(q).points,
                                    quality=quality)
    assert np.array_equal(set_velocities(cs, robot.joint_names), dq)
    del quality[f"dq_{robot.joint_names[3]}"]
    cs = CalibrationSet.from_arrays(robot.joint_names, q, robot.predict(q).points,
                                    quality=quality)
    with pytest.raises(DataError, match=f"dq_{robot.joint_names[3]}"):
        set_velocities(cs, robot.joint_names)
    plain = CalibrationSet.from_arrays(robot.joint_names, q, robot.predict(q).points)
    assert set_velocities(plain, robot.joint_names) is None


def test_calibrated_offset_round_trips_through_the_model_file(robot, tmp_path):
    m = robot.with_values(np.where(np.array(robot.names) == NAME, 0.0375, robot.values))
    save_model(m, tmp_path / "m.yaml")
    assert load_model(tmp_path / "m.yaml").value(NAME) == 0.0375
    save_model(robot, tmp_path / "z.yaml")
    assert "time:" not in (tmp_path / "z.yaml").read_text()


def _motion_set(robot, tmp_path, drop=None):
    from viscal.dataset import write_set
    truth = drift_offsets(as_built(robot, 1), 1, 1)
    q, dq, y = _moving(truth, 100, 0.040, 0.002, 9)
    quality = {f"dq_{j}": dq[:, k] for k, j in enumerate(robot.joint_names) if j != drop}
    cs = CalibrationSet.from_arrays(robot.joint_names, q, y, quality=quality,
                                    meta={"robot": robot.name})
    path = tmp_path / "moving.csv"
    write_set(path, cs)
    init = tmp_path / "init.yaml"
    save_model(as_built(robot, 1), init)
    return path, init


@pytest.mark.slow
def test_cli_estimates_the_offset_and_holds_it_with_fixed_time(robot, tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path
    viscal = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
    path, init = _motion_set(robot, tmp_path)
    base = [viscal, "calibrate", str(path), "--robot", "robonaut-a", "--initial", str(init),
            "--mode", "daily", "--no-record", "--json"]
    import json
    free = subprocess.run(base, capture_output=True, text=True, timeout=300)
    assert free.returncode == 0, free.stderr
    doc = json.loads(free.stdout)
    est = {p["name"]: p for p in doc["parameters"]}["time.offset"]
    assert est["status"] == "free" and abs(est["value"] - 0.040) < 0.003
    held = subprocess.run(base + ["--fixed", "time"], capture_output=True, text=True, timeout=300)
    assert held.returncode == 0, held.stderr
    assert {p["name"]: p for p in json.loads(held.stdout)["parameters"]}["time.offset"]["status"] \
        != "free"
    # a set with some dq_* columns but not all: exit 2, one line naming the column
    bad, _ = _motion_set(robot, tmp_path / "b" if (tmp_path / "b").mkdir() is None else tmp_path,
                         drop=robot.joint_names[2])
    r = subprocess.run(base[:2] + [str(bad)] + base[3:], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"dq_{robot.joint_names[2]}" in r.stderr


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_time_column_of_poses_and_rotations_matches_finite_differences(setup):
    """A pose-only model with a board (oriented target) and a strain: the offset's point
    and rotation columns (the flange-pose joint Jacobians times dq) against differences."""
    from viscal.calibrate.problem import rotvec
    from viscal.robots.poses import model_from_poses
    m = model_from_poses(setup)
    rng = np.random.default_rng(3)
    p = m.values + rng.normal(0, 0.05, m.n_params)
    k = m.index[NAME]
    p[k] = 0.02
    q = np.column_stack([rng.normal(0, 0.3, (6, 3)) + [0.4, 0, 0.5], rng.normal(0, 0.5, (6, 3))])
    dq = rng.normal(0, 0.5, q.shape)
    pred = m.predict(q, p, jacobian=True, wrt=np.array([0, k]), orientation=True, dq=dq)
    h = 1e-6
    p2 = p.copy()
    p2[k] += h
    hi = m.predict(q, p2, orientation=True, dq=dq)
    lo = m.predict(q, p, orientation=True, dq=dq)
    assert np.allclose(pred.d_params[:, :, 1], (hi.points - lo.points) / h, atol=1e-5)
    d_rot = rotvec(hi.rotations @ np.swapaxes(lo.rotations, 1, 2)) / h
    assert np.allclose(pred.d_rot_params[:, :, 1], d_rot, atol=1e-5)


def test_time_column_of_an_oriented_target_on_a_dh_arm():
    from viscal.calibrate.problem import rotvec
    m = load_robot("robonaut-a")
    m.fixture.rx = m.fixture.ry = m.fixture.rz = 0.0  # a board on the hand: oriented
    m._compile()
    rng = np.random.default_rng(4)
    q = sample_configurations(m, 5, rng)
    dq = rng.normal(0, 0.4, q.shape)
    p = m.values.copy()
    k = m.index[NAME]
    p[k] = -0.03
    pred = m.predict(q, p, jacobian=True, orientation=True, dq=dq)
    h = 1e-6
    p2 = p.copy()
    p2[k] += h
    hi, lo = m.predict(q, p2, orientation=True, dq=dq), m.predict(q, p, orientation=True, dq=dq)
    d_rot = rotvec(hi.rotations @ np.swapaxes(lo.rotations, 1, 2)) / h
    assert np.allclose(pred.d_rot_params[:, :, k], d_rot, atol=1e-5)
    assert np.abs(d_rot).max() > 0.05
