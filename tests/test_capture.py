"""Capture: the simulated robot behind the driver interface, active and passive
collection with resume, re-measurement, configuration generation, and the visual demo."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viscal.capture.active import collect, remeasure
from viscal.capture.configs import read_configs, write_configs
from viscal.capture.generate import generate_configs, occluded_fraction
from viscal.capture.passive import observe
from viscal.dataset import read_set
from viscal.demo import shipped_configs_path
from viscal.errors import RobotError
from viscal.robots import load_robot
from viscal.sim.robot import SimRobot
from viscal.sim.scene import render_depth
from viscal.vision.ballfinder import BallFinder

VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def configs():
    return generate_configs(load_robot("robonaut-a"), 8, np.random.default_rng(5))


def test_driver_refuses_unsafe_commands_before_moving():
    r = SimRobot()
    before = r.actual()
    bad = before.copy()
    bad[3] = r.limits[3, 1] + 0.1
    with pytest.raises(RobotError, match="arm.elbow_pitch target .* outside its limits"):
        r.command(bad)
    with pytest.raises(RobotError, match="speed"):
        r.command(before, speed=10 * r.max_speed)
    with pytest.raises(RobotError, match="missing joints"):
        r.command({"arm.shoulder_roll": 0.0})
    np.testing.assert_array_equal(r.actual(), before)


def test_motion_takes_time_in_proportion_and_power_cycles_move_offsets(configs):
    r = SimRobot(encoder_noise=0.0)
    q0 = r.actual()
    t0 = r.now()
    r.command(configs[0])
    r.wait_settled()
    expected = np.max(np.abs(configs[0] - q0)) / r.max_speed + r.settle_time
    assert r.now() - t0 == pytest.approx(expected)
    np.testing.assert_allclose(r.read_joints().positions, configs[0])
    theta = r.truth.value("arm.elbow_pitch.theta")
    r.power_cycle(3)
    moved = abs(r.truth.value("arm.elbow_pitch.theta") - theta)
    assert np.radians(1) - 1e-9 <= moved <= np.radians(4) + 1e-9
    assert r.truth.value("neck.roll.theta") == r.as_built.value("neck.roll.theta")  # no encoder


def test_frames_are_reproducible_and_show_the_true_fixture(configs):
    a, b = SimRobot(seed=0), SimRobot(seed=0)
    for r in (a, b):
        r.command(configs[0])
        r.wait_settled()
    fa, fb = a.grab_frame(), b.grab_frame()
    np.testing.assert_array_equal(fa.depth, fb.depth)
    res = BallFinder(a.camera, a.nominal.fixture.radius, seed_error=0.25,
                     noise=a.depth_noise).find(fa.depth, a.nominal.predict(configs[0]).points[0])
    assert res.valid, res.detail
    true_c = fa.truth["fixture_center"]
    # the as-built head measures the fixture where its rig error puts the visible surface
    front = true_c - a.nominal.fixture.radius * true_c / np.linalg.norm(true_c)
    rig = a.head.depth_error(front[None])[0]
    assert np.linalg.norm(rig) > 0.003
    assert np.linalg.norm(res.center - (true_c + rig)) < 0.0015
    # the ideal head measures the truth itself
    c = SimRobot(seed=0, ideal_head=True)
    c.command(configs[0])
    c.wait_settled()
    fc = c.grab_frame()
    res = BallFinder(c.camera, c.nominal.fixture.radius, seed_error=0.25).find(
        fc.depth, c.nominal.predict(configs[0]).points[0])
    assert res.valid, res.detail
    assert np.linalg.norm(res.center - fc.truth["fixture_center"]) < 0.001


def test_generated_configs_keep_the_fixture_visible(configs):
    m = load_robot("robonaut-a")
    r = SimRobot(seed=0, surroundings=False)
    r.truth = m  # render with the model the configurations were planned for
    lo, hi = m.joint_limits[:, 0], m.joint_limits[:, 1]
    assert ((configs >= lo) & (configs <= hi)).all()
    for q in configs:
        assert occluded_fraction(m, q) <= 0.05
        _, truth = render_depth(r.scene(q), r.camera, np.random.default_rng(0), None)
        assert truth.visible_fraction > 0.9
    gaps = np.max(np.abs(configs[:, None] - configs[None]), axis=2) + np.eye(len(configs)) * 9
    assert gaps.min() >= 0.15


def test_collection_survives_a_fault_and_resumes_without_loss(tmp_path, configs):
    path = tmp_path / "set.csv"
    model = load_robot("robonaut-a")
    r = SimRobot(fail_after_frames=3)
    finder = BallFinder(r.camera, model.fixture.radius, seed_error=0.25, noise=r.depth_noise)
    with pytest.raises(RobotError, match="stopped answering"):
        collect(r, model, configs, str(path), finder)
    assert len(read_set(path)) == 3
    prog = collect(SimRobot(), model, configs, str(path), finder, resume=True)
    cs = read_set(path, model.joint_names)
    assert len(cs) == len(configs) and prog.done == len(configs)
    np.testing.assert_allclose(cs.joints, configs, atol=1e-3)   # encoder noise only
    assert cs.valid.sum() >= 6
    assert all(r for r, v in zip(cs.reason, cs.valid) if not v)  # invalid ones say why
    assert {"n_points", "rms", "inlier_ratio", "margin"} <= set(cs.quality)
    # re-measure one configuration in place
    old = cs.measured[2].copy()
    res = remeasure(SimRobot(), model, str(path), 2, finder)
    cs2 = read_set(path, model.joint_names)
    assert len(cs2) == len(cs) and cs2.source[2].startswith("config 2; re-measured")
    if res.valid and cs.valid[2]:
        assert np.linalg.norm(cs2.measured[2] - old) < 0.003


def test_passive_observation_logs_still_poses_once(tmp_path, configs):
    model = load_robot("robonaut-a")
    r = SimRobot()
    duration = r.start_teleop(np.vstack([configs[:4], configs[1:2]]), speed=0.5, dwell=3.0)
    st = observe(r, model, str(tmp_path / "p.csv"),
                 BallFinder(r.camera, model.fixture.radius, seed_error=0.25,
                            noise=r.depth_noise), duration + 1.0)
    cs = read_set(tmp_path / "p.csv", model.joint_names)
    assert len(cs) == 4 and st.skipped_near == 1          # the revisited pose is skipped
    np.testing.assert_allclose(cs.joints, configs[:4], atol=2e-3)
    with pytest.raises(RobotError, match="external control"):
        r2 = SimRobot()
        r2.start_teleop(configs[:2])
        r2.command(configs[2])


def test_cli_collect_fault_resume_and_generate(tmp_path):
    cfg = tmp_path / "c.yaml"
    r = subprocess.run([VISCAL, "configs", "generate", "--robot", "robonaut-a", "-n", "5",
                        "--seed", "3", "-o", cfg], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    q, meta = read_configs(cfg, load_robot("robonaut-a").joint_names)
    assert q.shape == (5, 9) and meta["robot"] == "robonaut-a"
    out = tmp_path / "d.csv"
    r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a", "--configs", cfg,
                        "-o", out, "--sim-fail-after", "2", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "stopped answering" in r.stderr and "--resume" in r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a", "--configs", cfg,
                        "-o", out, "--resume", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(read_set(out)) == 5
    r = subprocess.run([VISCAL, "collect", "--robot", "ros:robonaut", "--configs", cfg, "-o",
                        tmp_path / "x.csv"], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown robot backend" in r.stderr


def test_shipped_configuration_set():
    q, meta = read_configs(shipped_configs_path(), load_robot("robonaut-a").joint_names)
    assert q.shape == (65, 9) and meta["robot"] == "robonaut-a"


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_visual_demo_end_to_end(tmp_path):
    """The README's main job: the whole paper in the simulator, with vision."""
    r = subprocess.run([VISCAL, "demo", "-o", tmp_path / "demo"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    for needle in ("TABLE I.", "TABLE II.", "TABLE III.", "TABLE IV.", "held-out",
                   "BallFinder", "Collection time"):
        assert needle in r.stdout
    res = json.loads((tmp_path / "demo" / "results.json").read_text())
    s = {row["experiment"]: row["viscal_m"] for row in res["summary"]}
    assert s["IV-A nominal, training"] > 0.08                   # Table I is ~10 cm off
    assert s["IV-A full, held-out"] < 0.01                     # calibrated to below 1 cm
    assert s["IV-B before daily, training"] > 3 * s["IV-B daily, training"]
    assert s["IV-C daily, held-out"] < 1.5 * s["IV-C daily, training"] + 0.002
    # the default head is the era's (Unit A as of 2003), as built: its rig error makes a
    # floor of millimetres (the first simulator's ideal head gave 0.3 mm; measured 1.25 cm
    # for seed 0) and its 0.3 px matcher residuals of millimetres (measured 0.54 cm held-out;
    # the factory head's 0.17 cm), and the demo says so
    assert res["head"]["name"] == "era" and res["head"]["ideal"] is False
    assert res["head"]["rig_error"]["baseline"] != 0.0
    assert s["IV-A true model, held-out (floor)"] > 0.001
    assert s["IV-A full, held-out"] > 0.003
    assert "era head" in r.stdout and "--head era" in r.stdout


def test_cli_ideal_head_measures_the_truth_and_the_default_head_does_not(tmp_path):
    cfg = tmp_path / "c.yaml"
    model = load_robot("robonaut-a")
    q, _ = read_configs(shipped_configs_path(), model.joint_names)
    write_configs(cfg, model.joint_names, q[1:4], {"robot": "robonaut-a"})
    sets = {}
    for name, extra in (("ideal", ["--ideal-head"]), ("as-built", [])):
        out = tmp_path / f"{name}.csv"
        r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a", "--configs", cfg,
                            "-o", out, "--quiet", *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        sets[name] = read_set(out, model.joint_names)
    truth = SimRobot().truth
    for name, cs in sets.items():
        assert cs.valid.sum() >= 2, cs.reason
        # the measured centre against the true fixture centre in the eye frame
        pred = truth.predict(cs.joint_matrix(model.joint_names)[cs.valid]).points
        err = np.linalg.norm(cs.measured[cs.valid] - pred, axis=1)
        sets[name] = err
    assert sets["ideal"].max() < 0.002         # encoder noise and 0.1 px white noise only
    # the rig error of robot seed 0 (2-6 mm on these configurations) on top
    assert sets["as-built"].mean() > max(0.003, 3 * sets["ideal"].mean())


def test_cli_head_option_picks_the_simulated_head(tmp_path):
    cfg = tmp_path / "c.yaml"
    model = load_robot("robonaut-a")
    q, _ = read_configs(shipped_configs_path(), model.joint_names)
    write_configs(cfg, model.joint_names, q[3:7], {"robot": "robonaut-a"})
    errs = {}
    for head in ("ideal", "era"):
        out = tmp_path / f"{head}.csv"
        r = subprocess.run([VISCAL, "collect", "--robot", "sim:robonaut-a", "--configs", cfg,
                            "-o", out, "--quiet", "--head", head], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        cs = read_set(out, model.joint_names)
        assert cs.valid.sum() >= 2, cs.reason
        pred = SimRobot().truth.predict(cs.joint_matrix(model.joint_names)[cs.valid]).points
        errs[head] = np.linalg.norm(cs.measured[cs.valid] - pred, axis=1).mean()
    # the era head (0.3 px at 320x240, its rig error) measures centimetre-grade, the ideal
    # head sub-millimetre
    assert errs["ideal"] < 0.002 and errs["era"] > 3 * errs["ideal"]
    r = subprocess.run([VISCAL, "collect", "--robot", "ros2:robot.yaml", "--configs", cfg,
                        "-o", tmp_path / "x.csv", "--head", "era"], capture_output=True, text=True)
    assert r.returncode == 2 and "not a sim: robot" in r.stderr and "Traceback" not in r.stderr


def test_resume_refuses_another_configuration_list(tmp_path, configs):
    from viscal.errors import DataError
    path = tmp_path / "set.csv"
    model = load_robot("robonaut-a")
    finder = BallFinder(SimRobot().camera, model.fixture.radius, seed_error=0.25,
                        noise=SimRobot().depth_noise)
    with pytest.raises(RobotError):
        collect(SimRobot(fail_after_frames=2), model, configs, str(path), finder)
    with pytest.raises(DataError, match="other configurations"):
        collect(SimRobot(), model, configs[::-1], str(path), finder, resume=True)
    assert len(read_set(path)) == 2
