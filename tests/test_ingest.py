"""ROS bags: bags written with rosbags (ROS 2 sqlite, ROS 1) from the simulated robot, read
back into calibration sets, through the API and the CLI."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from viscal.plan.generate import generate_configs  # noqa: E402
from viscal.capture.ingest import ingest_bag, still_periods  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.errors import DataError  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.sim.bag import record_bag  # noqa: E402
from viscal.sim.robot import SimRobot  # noqa: E402

VISCAL = str(Path(sys.executable).with_name("viscal"))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    model = load_robot("robonaut-a")
    configs = generate_configs(model, 3, np.random.default_rng(1))
    d = tmp_path_factory.mktemp("bags")
    out = {}
    for name, ros1, cloud in (("ros2-depth", False, False), ("ros1-cloud.bag", True, True)):
        # the ideal head: ingestion's finder assumes the default depth noise, and the test
        # checks each measurement against the truth at 5 mm (the as-built rig is off by more)
        robot = SimRobot(seed=4, ideal_head=True)
        record_bag(robot, configs, d / name, ros1=ros1, cloud=cloud, frame_rate=1.0, dwell=2.5)
        out[name] = (d / name, robot)
    return model, configs, out


@pytest.mark.parametrize("name", ["ros2-depth", "ros1-cloud.bag"])
def test_bag_becomes_a_calibration_set(recorded, tmp_path, name):
    model, configs, bags = recorded
    path, robot = bags[name]
    rep = ingest_bag(str(path), model, str(tmp_path / "set.csv"))
    cs = read_set(tmp_path / "set.csv", model.joint_names)
    assert rep.still_periods == 3 and len(cs) == 3
    np.testing.assert_allclose(cs.joints, configs, atol=1e-3)      # median of noisy readings
    assert cs.valid.sum() >= 2
    for q, p, ok in zip(cs.joints, cs.measured, cs.valid):
        if ok:   # the measurement is the true fixture centre seen by the camera
            truth = robot.truth.predict(q[None]).points[0]
            assert np.linalg.norm(p - truth) < 0.005
    assert all(s.startswith("bag ") for s in cs.source)
    # the run's session label: its start time in UTC; a resumed ingestion continues it
    assert re.fullmatch(r"\d{8}T\d{6}Z", rep.session)
    assert cs.sessions.tolist() == [rep.session] * 3
    again = ingest_bag(str(path), model, str(tmp_path / "set.csv"), resume=True)
    assert again.session == rep.session and len(read_set(tmp_path / "set.csv")) == 3


def test_still_periods_ignore_encoder_noise():
    t = np.arange(0, 10, 0.01)
    q = np.zeros((len(t), 2))
    q[t < 3, 0] = t[t < 3] * 0.5
    q[t >= 3, 0] = 1.5
    q[t >= 7, 0] = 1.5 + (t[t >= 7] - 7) * 0.5
    q += np.random.default_rng(0).normal(0, 2e-4, q.shape)
    periods = still_periods(t, q, 0.01, 0.5)
    assert len(periods) == 1
    start, end, _ = periods[0]
    assert 3.0 <= start < 3.5 and 6.7 < end <= 7.05


def test_cli_ingest_and_bad_bags(recorded, tmp_path):
    model, configs, bags = recorded
    r = subprocess.run([VISCAL, "ingest", bags["ros2-depth"][0], "--robot", "robonaut-a",
                        "--session", "bag:day1", "-o", tmp_path / "c.csv"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "3 still periods" in r.stdout and "session bag:day1" in r.stdout
    assert read_set(tmp_path / "c.csv").sessions.tolist() == ["bag:day1"] * 3
    r = subprocess.run([VISCAL, "ingest", tmp_path / "nope.bag", "--robot", "robonaut-a",
                        "-o", tmp_path / "d.csv"], capture_output=True, text=True)
    assert r.returncode == 2 and "no such bag" in r.stderr and "Traceback" not in r.stderr
    with pytest.raises(DataError, match="no sensor_msgs/msg/Image topic '/nope'"):
        ingest_bag(str(bags["ros2-depth"][0]), model, str(tmp_path / "e.csv"), depth_topic="/nope")
