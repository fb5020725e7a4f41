"""The ros2: backend over real DDS: message wire format, the ROBOT.yaml, and end to end
between processes (`viscal sim ros2` + `viscal collect --robot ros2:...`), restricted to
loopback (CYCLONEDDS_URI below; never any other address). Every DDS process a test
starts is killed in a finally. No timing assertions: timeouts are generous."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("cyclonedds", reason="the ros2 backend needs the cyclonedds package "
                                         "(pip install 'viscal[ros2]')")

from viscal.capture.backends.ros2 import msgs as m  # noqa: E402
from viscal.capture.backends.ros2.config import read_robot_config  # noqa: E402
from viscal.errors import DataError  # noqa: E402

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
LOOPBACK = ('<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" '
            'multicast="false"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
            '<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer '
            'Address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')
CONFIGS = Path(__file__).resolve().parents[1] / "src/viscal/data/robonaut-a-65.yaml"
LONG = 900  # s: the most any one DDS command may take on a loaded machine


@pytest.fixture
def dds_env(monkeypatch, dds_domain):
    """Loopback-only Cyclone DDS and a domain of this test's own (tests, the suite's other
    workers and other users of the machine must not see each other; tests/conftest.py)."""
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK)
    monkeypatch.setenv("ROS_DOMAIN_ID", dds_domain)
    return dict(os.environ)


@pytest.fixture
def bare_env(monkeypatch, dds_domain):
    """Nothing exported about DDS (a fresh shell) except a domain of this test's own: the
    robot file's ``local: true`` must put both sides on loopback by itself."""
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", dds_domain)
    return dict(os.environ)


class Procs:
    """DDS processes of a test, all killed at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def sim(self, tmp: Path, yaml_path: Path, *args) -> subprocess.Popen:
        if yaml_path.exists():
            yaml_path.unlink()
        log = open(tmp / f"sim{len(self.procs)}.log", "w")
        p = subprocess.Popen([VISCAL, "sim", "ros2", "--config-out", str(yaml_path),
                              "--max-speed", "6", *map(str, args)],
                             stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
        self.procs.append(p)
        end = time.monotonic() + 120
        while not yaml_path.exists():
            assert p.poll() is None, (tmp / f"sim{len(self.procs) - 1}.log").read_text()
            assert time.monotonic() < end, "the simulator wrote no ROBOT.yaml"
            time.sleep(0.1)
        return p

    def kill_all(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)


@pytest.fixture
def procs():
    ps = Procs()
    try:
        yield ps
    finally:
        ps.kill_all()


def viscal(*args, timeout=LONG):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ))


def configs(path: Path, k: int, change=None) -> Path:
    doc = yaml.safe_load(CONFIGS.read_text())
    doc["configurations"] = doc["configurations"][:k]
    if change:
        change(doc["configurations"])
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def rows(csv_path: Path) -> list[dict]:
    import csv
    lines = [ln for ln in csv_path.read_text().splitlines() if not ln.startswith("#")]
    return list(csv.DictReader(lines))


class Listener:
    """A subscriber in the test process on every command topic: what reached the wire."""

    def __init__(self, cfg_path: Path):
        from viscal.capture.backends.ros2 import dds

        cfg = read_robot_config(cfg_path)
        self.cfg = cfg
        self.dp = dds.participant(cfg.domain())
        self.readers = [(c.topic, dds.reader(self.dp, c.topic, m.JointTrajectory, dds.command_qos()))
                        for c in cfg.controllers]
        self.got: list[tuple[str, m.JointTrajectory]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        from viscal.capture.backends.ros2 import dds
        while not self._stop.is_set():
            for topic, rd in self.readers:
                self.got += [(topic, s) for s in dds.take(rd, m.JointTrajectory)]
            time.sleep(0.005)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=10)
        from viscal.capture.backends.ros2 import dds
        for topic, rd in self.readers:  # anything still queued
            self.got += [(topic, s) for s in dds.take(rd, m.JointTrajectory)]

    def positions_within_limits(self) -> bool:
        lim = dict(zip(self.cfg.ros_names, self.cfg.limits))
        return all(lim[n][0] <= v <= lim[n][1] for _, msg in self.got for pt in msg.points
                   for n, v in zip(msg.joint_names, pt.positions))


# ----- no DDS: wire format and the ROBOT.yaml ----------------------------------------------
def test_messages_have_ros2_cdr_bytes():
    """Our structs serialise to the bytes rosbags' independent ROS 2 CDR writer gives,
    including the bulk octet path of Image.data."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    d = np.random.default_rng(1).random((48, 64)).astype(np.float32)
    ours = m.Image(m.Header(m.Time(12, 5), "eye"), 48, 64, "32FC1", 0, 256, d).serialize()
    theirs = ts.serialize_cdr(ts.types["sensor_msgs/msg/Image"](
        header=H(stamp=T(sec=12, nanosec=5), frame_id="eye"), height=48, width=64,
        encoding="32FC1", is_bigendian=0, step=256, data=np.frombuffer(d.tobytes(), np.uint8)),
        "sensor_msgs/msg/Image")
    assert m.BULK["Image"] and ours == bytes(theirs)
    back = m.Image.deserialize(ours)
    assert np.array_equal(np.frombuffer(back.data, np.float32).reshape(48, 64), d)
    jt = m.JointTrajectory(m.Header(), ["a", "b"], [m.JointTrajectoryPoint(
        [0.5, -1.0], [0.0, 0.0], [], [], m.Duration(1, 5))])
    P = ts.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    theirs = ts.serialize_cdr(ts.types["trajectory_msgs/msg/JointTrajectory"](
        header=H(stamp=T(sec=0, nanosec=0), frame_id=""), joint_names=["a", "b"],
        points=[P(positions=np.array([0.5, -1.0]), velocities=np.zeros(2),
                  accelerations=np.zeros(0), effort=np.zeros(0),
                  time_from_start=ts.types["builtin_interfaces/msg/Duration"](sec=1, nanosec=5))]),
        "trajectory_msgs/msg/JointTrajectory")
    assert jt.serialize() == bytes(theirs)


def _sim_yaml(tmp_path) -> Path:
    from viscal.capture.backends.ros2.config import write_robot_config
    from viscal.sim.robot import SimRobot
    from viscal.capture.backends.ros2.simnode import sim_config
    p = tmp_path / "R.yaml"
    write_robot_config(p, sim_config(SimRobot("robonaut-a", surroundings=False), "robonaut-a"))
    return p


def test_robot_yaml_round_trip_and_errors(tmp_path):
    p = _sim_yaml(tmp_path)
    cfg = read_robot_config(p)
    assert cfg.joint_names[0] == "arm.shoulder_roll" and len(cfg.controllers) == 2
    text = p.read_text()

    def bad(new_text, *words):
        q = tmp_path / "bad.yaml"
        q.write_text(new_text)
        with pytest.raises(DataError) as exc:
            read_robot_config(q)
        msg = str(exc.value)
        assert str(q) in msg and "line" in msg, msg
        for w in words:
            assert w in msg, msg

    bad(text.replace("arm.wrist_yaw: {", "arm.wrist_yew: {"), "unknown joint 'arm.wrist_yew'",
        "joints.arm.wrist_yew")
    bad(text.replace("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
        "CompressedImage", "camera.depth.type")
    bad(text.replace("joints: [neck.yaw, neck.pitch]", "joints: [neck.yaw]"),
        "joints in no controller: neck.pitch")
    bad(text.replace("max_speed: 6", "max_speed: fast").replace("max_speed: 0.6", "max_speed: fast"),
        "max_speed")


def test_no_robot_times_out_with_a_clear_message(tmp_path, dds_env):
    p = _sim_yaml(tmp_path)
    p.write_text(p.read_text().replace("connect: 10.0", "connect: 3.0"))
    r = viscal("collect", "--robot", f"ros2:{p}", "--configs", configs(tmp_path / "c.yaml", 2),
               "-o", tmp_path / "s.csv", timeout=300)
    assert r.returncode == 2, r.stderr
    assert "no robot answered in DDS domain" in r.stderr and "/joint_states" in r.stderr, r.stderr


def test_local_field_round_trip_and_errors(tmp_path):
    """``local: true`` (what ``viscal sim ros2`` writes): read back, written only when true,
    anything but a boolean refused with the file, line and field."""
    from viscal.capture.backends.ros2.config import write_robot_config
    p = _sim_yaml(tmp_path)
    assert "\nlocal: true\n" in p.read_text()
    cfg = read_robot_config(p)
    assert cfg.local is True
    cfg.local = False
    write_robot_config(tmp_path / "remote.yaml", cfg)
    assert "local:" not in (tmp_path / "remote.yaml").read_text()
    assert read_robot_config(tmp_path / "remote.yaml").local is False
    q = tmp_path / "bad.yaml"
    q.write_text(p.read_text().replace("local: true", "local: yes please"))
    with pytest.raises(DataError, match="local") as exc:
        read_robot_config(q)
    assert str(q) in str(exc.value) and "line" in str(exc.value)


def test_the_timeout_says_what_to_set(tmp_path, monkeypatch):
    """When no robot answers, the message names what to set for where DDS looked: loopback
    (a local robot, CYCLONEDDS_URI unset), Cyclone's default (unset, not local: the exact
    loopback CYCLONEDDS_URI to export), or a CYCLONEDDS_URI of the user's."""
    from viscal.capture.backends.ros2 import dds
    from viscal.capture.backends.ros2.driver import discovery_hint
    cfg = read_robot_config(_sim_yaml(tmp_path))
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    text = discovery_hint(cfg, 7)
    assert "loopback only" in text and "local: true" in text and "domain 7" in text
    assert "ROS_DOMAIN_ID" in text and "viscal sim ros2" in text
    cfg.local = False
    text = discovery_hint(cfg, 7)
    assert f"CYCLONEDDS_URI='{dds.LOOPBACK_URI}'" in text and "local: true" in text
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK)
    cfg.local = True
    text = discovery_hint(cfg, 7)
    assert "CYCLONEDDS_URI is set" in text and "unset it" in text
    assert not dds.on_loopback(True)
    monkeypatch.setenv("CYCLONEDDS_URI", "  ")
    assert dds.on_loopback(True) and not dds.on_loopback(False)


def test_nothing_exported_times_out_on_loopback_with_what_to_set(tmp_path, bare_env):
    """A fresh shell (no CYCLONEDDS_URI), a local robot that is not running: collect looks on
    loopback only and says so, with the domain to match."""
    p = _sim_yaml(tmp_path)
    p.write_text(p.read_text().replace("connect: 10.0", "connect: 3.0"))
    r = viscal("collect", "--robot", f"ros2:{p}", "--configs", configs(tmp_path / "c.yaml", 2),
               "-o", tmp_path / "s.csv", timeout=300)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "no robot answered" in err[0], r.stderr
    assert "loopback only" in err[0] and f"domain {bare_env['ROS_DOMAIN_ID']}" in err[0]


# ----- two processes over DDS ---------------------------------------------------------------
def _calibrated_error(tmp_path, csv_path, name):
    r = viscal("calibrate", csv_path, "--robot", "robonaut-a", "--mode", "full", "--json",
               "--force")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["errors"]["after"]["train"]["mean"]


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_collect_65_over_dds_matches_the_in_process_simulator(tmp_path, dds_env, procs):
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path)
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs", CONFIGS, "-o",
               tmp_path / "dds.csv", "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    r2 = viscal("collect", "--robot", "sim:robonaut-a", "--configs", CONFIGS, "-o",
                tmp_path / "local.csv", "--quiet")
    assert r2.returncode == 0, r2.stderr
    a, b = rows(tmp_path / "dds.csv"), rows(tmp_path / "local.csv")
    assert len(a) == len(b) == 65
    va = np.array([x["valid"] == "1" for x in a])
    vb = np.array([x["valid"] == "1" for x in b])
    # the as-built head's matcher noise is drawn anew on each path: detections near the
    # BallFinder's fit threshold go either way (50 vs 54 seen)
    assert abs(int(va.sum()) - int(vb.sum())) <= 7
    both = va & vb
    xa = np.array([[float(x[k]) for k in "xyz"] for x in a])[both]
    xb = np.array([[float(x[k]) for k in "xyz"] for x in b])[both]
    # m: the same robot, other noise -- the as-built head's matcher (1-2 mm per axis, growing
    # with z^2; docs/vision.md) drawn twice differs by about sqrt(2) of it
    assert np.median(np.linalg.norm(xa - xb, axis=1)) < 0.008
    ea = _calibrated_error(tmp_path, tmp_path / "dds.csv", "dds")
    eb = _calibrated_error(tmp_path, tmp_path / "local.csv", "local")
    assert abs(ea - eb) < 0.25 * eb + 0.002, (ea, eb)


def test_sim_and_collect_on_one_machine_with_nothing_exported(tmp_path, bare_env, procs):
    """docs/ros2.md's first steps in two fresh shells: `viscal sim ros2 --config-out` writes
    local: true, and both processes meet on loopback without any CYCLONEDDS_URI."""
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path)
    assert "CYCLONEDDS_URI" not in os.environ
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs",
               configs(tmp_path / "c.yaml", 3), "-o", tmp_path / "s.csv", "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    got = rows(tmp_path / "s.csv")
    # every sample measured in a frame that came over DDS (valid or not is the BallFinder's)
    assert len(got) == 3 and all(" at " in x["source"] for x in got), got
    assert not any(x["reason"].startswith("no_frame") for x in got), got
    assert "loopback only" in (tmp_path / "sim0.log").read_text()


def _wait_rows(path: Path, n: int, proc, timeout=LONG):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and len(rows(path)) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError(f"{path} never reached {n} samples")


def test_kill_the_simulator_then_resume(tmp_path, dds_env, procs):
    yaml_path = tmp_path / "R.yaml"
    sim = procs.sim(tmp_path, yaml_path)
    out, cfgs = tmp_path / "s.csv", configs(tmp_path / "c.yaml", 8)
    col = subprocess.Popen([VISCAL, "collect", "--robot", f"ros2:{yaml_path}", "--configs",
                            str(cfgs), "-o", str(out), "--quiet"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    procs.procs.append(col)
    _wait_rows(out, 3, col)
    sim.send_signal(signal.SIGKILL)
    _, err = col.communicate(timeout=LONG)
    assert col.returncode == 2, err
    assert "--resume" in err and ("stale" in err or "no depth frame" in err), err
    kept = rows(out)
    assert len(kept) >= 3
    procs.sim(tmp_path, yaml_path)
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs", cfgs, "-o", out,
               "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    done = rows(out)
    assert len(done) == 8 and done[:len(kept)] == kept
    assert sorted(int(x["source"].split(";")[0].split()[1]) for x in done) == list(range(8))


def test_a_command_outside_limits_never_reaches_the_wire(tmp_path, dds_env, procs):
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path)
    listener = Listener(yaml_path)
    try:
        def beyond(cs):
            cs[1]["arm.elbow_pitch"] = 0.5  # limit 0.1745 rad
        r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs",
                   configs(tmp_path / "c.yaml", 3, beyond), "-o", tmp_path / "s.csv", "--quiet")
        assert r.returncode == 2 and "outside its limits" in r.stderr, r.stderr
        assert len(rows(tmp_path / "s.csv")) == 1
        # in this process, straight at the driver: neither the checked entry point nor the
        # primitive underneath publishes anything out of limits or too fast
        from viscal.capture.backends.ros2.driver import Ros2Robot
        from viscal.errors import RobotError
        drv = Ros2Robot(read_robot_config(yaml_path))
        try:
            q = drv.read_joints().positions.copy()
            bad = q.copy()
            bad[3] = 0.5
            with pytest.raises(RobotError):
                drv.command(bad)
            with pytest.raises(RobotError, match="refused before publishing"):
                drv._move(bad, drv.max_speed)
            far = q.copy()
            far[0] = -q[0] if abs(q[0]) > 0.5 else q[0] + 1.0
            with pytest.raises(RobotError, match="speed"):
                drv.command(far, speed=2 * drv.max_speed)
            with pytest.raises(RobotError, match="refused before publishing"):
                drv._move(far, 2 * drv.max_speed)
            assert drv.published == []
        finally:
            drv.close()
        time.sleep(2.0)  # let anything in flight arrive before looking
    finally:
        listener.stop()
    assert listener.positions_within_limits()
    assert all(len(msg.points) == 1 for _, msg in listener.got)
    assert len(listener.got) == 2  # the first configuration, one message per controller


def test_stale_joint_states_during_a_move_publish_a_hold(tmp_path, dds_env, procs):
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path, "--freeze-joints-after", 2)  # after the first move's 2
    listener = Listener(yaml_path)
    try:
        r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs",
                   configs(tmp_path / "c.yaml", 3), "-o", tmp_path / "s.csv", "--quiet")
        time.sleep(2.0)
    finally:
        listener.stop()
    assert r.returncode == 2, r.stderr
    assert "stale" in r.stderr and "hold" in r.stderr and "--resume" in r.stderr, r.stderr
    holds = [t for t, msg in listener.got if not msg.points]
    assert sorted(holds) == sorted(c.topic for c in listener.cfg.controllers), listener.got


def test_a_silent_camera_logs_the_sample_invalid_and_goes_on(tmp_path, dds_env, procs):
    """The simulator's camera stops after 3 frames; the joints keep answering: every later
    sample is logged invalid with reason no_frame (joints kept), and collect exits 0."""
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path, "--freeze-camera-after", 3)
    yaml_path.write_text(yaml_path.read_text().replace("frame: 10.0", "frame: 3.0"))
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs",
               configs(tmp_path / "c.yaml", 5), "-o", tmp_path / "s.csv", "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    got = rows(tmp_path / "s.csv")
    assert len(got) == 5
    silent = [x["reason"].startswith("no_frame:") for x in got]
    assert silent[3] and silent[4], [x["reason"] for x in got]
    first = silent.index(True)
    assert all(silent[first:]) and not any(x["valid"] == "1" for x in got[first:])
    assert "/head/depth/image_rect" in got[4]["reason"] and "timeouts.frame" in got[4]["reason"]
    want = yaml.safe_load((tmp_path / "c.yaml").read_text())["configurations"]
    for x, c in zip(got, want):  # the joint state of every sample is kept
        assert all(abs(float(x[n]) - float(v)) < 0.02 for n, v in c.items()), (x, c)


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_observe_over_dds_while_the_simulator_teleoperates(tmp_path, dds_env, procs):
    """`viscal observe` on a simulator that moves itself (its teleoperation script): the
    still poses are logged and calibrate to an error comparable to the in-process
    simulator's observation of the same script."""
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path, "--teleop")
    duration = 150
    r = viscal("observe", "--robot", f"ros2:{yaml_path}", "--duration", duration, "-o",
               tmp_path / "dds.csv", "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    r2 = viscal("observe", "--robot", "sim:robonaut-a", "--duration", duration, "-o",
                tmp_path / "local.csv", "--quiet")
    assert r2.returncode == 0, r2.stderr
    a, b = rows(tmp_path / "dds.csv"), rows(tmp_path / "local.csv")
    va, vb = sum(x["valid"] == "1" for x in a), sum(x["valid"] == "1" for x in b)
    assert va >= 5 and va >= 0.6 * vb, (va, vb, [x["reason"] for x in a])
    assert all(x["source"].startswith("passive; ros2 /head/depth/image_rect") for x in a)

    def err(p):
        r = viscal("calibrate", p, "--robot", "robonaut-a", "--mode", "daily", "--json",
                   "--force")
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)["errors"]["after"]["train"]["mean"]
    ea, eb = err(tmp_path / "dds.csv"), err(tmp_path / "local.csv")
    assert abs(ea - eb) < 0.5 * eb + 0.002, (ea, eb)  # measured: 4.273 cm vs 4.275 cm (daily)


def test_record_bag_while_collecting_then_ingest_it(tmp_path, dds_env, procs):
    """collect --record-bag writes each sample's raw topics into an MCAP ROS 2 bag; `viscal
    ingest` of that bag (joint names through the ROBOT.yaml) gives the same samples: every
    collected sample is found again, measured in the very frame it was (matched by the
    frame's stamp), with the same validity, joints and fixture centre up to the seed (the
    median joints of the still period).

    Nothing here depends on how the two processes are scheduled: the joint window of each
    sample is taken in the robot's clock (header stamps, not the frame's late receipt), the
    camera may take as long as it needs (timeouts.frame), and the live settle time (1 s)
    exceeds ingest's look-back (0.25 s) plus its --settle by far, so each frame lies inside
    the still period ingest finds around it whatever the delays."""
    from viscal.capture.backends.ros2.record import BEFORE
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path)
    doc = yaml.safe_load(yaml_path.read_text())
    doc["settle"]["duration"] = 1.0
    doc["timeouts"]["frame"] = float(LONG)
    yaml_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    stall = doc["timeouts"]["joint_states"]  # s: the longest joint silence the file accepts
    bag = tmp_path / "bag"
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs",
               configs(tmp_path / "c.yaml", 6), "-o", tmp_path / "s.csv", "--quiet",
               "--record-bag", bag)
    assert r.returncode == 0, r.stderr + r.stdout
    a = rows(tmp_path / "s.csv")
    assert len(a) == 6 and not any(x["reason"].startswith("no_frame") for x in a), a
    frames = np.array([float(x["source"].rsplit(" at ", 1)[1].split()[0]) for x in a])
    assert list(bag.glob("*.mcap")) and (bag / "metadata.yaml").exists()
    from rosbags.highlevel import AnyReader
    stamps: dict[str, list[float]] = {}
    with AnyReader([bag]) as rd:
        for conn, _, raw in rd.messages():
            msg = rd.deserialize(raw, conn.msgtype)
            stamps.setdefault(conn.topic, []).append(msg.header.stamp.sec
                                                     + msg.header.stamp.nanosec * 1e-9)
    depth, js = np.array(stamps["/head/depth/image_rect"]), np.sort(stamps["/joint_states"])
    assert len(stamps["/head/depth/camera_info"]) == 6
    assert np.allclose(np.sort(depth), np.sort(frames), atol=1e-3)  # each sample's frame, once
    for f in depth:  # the joint states of the BEFORE s up to the frame, and one after it
        window = js[(js >= f - BEFORE - 1e-6) & (js <= f + 1.0)]
        assert window.size and window[0] <= f - BEFORE + stall and window[-1] > f, (f, window)
    r = viscal("ingest", bag, "--robot", "robonaut-a", "--ros2-config", yaml_path,
               "--settle", "0.05", "-o", tmp_path / "i.csv")
    assert r.returncode == 0, r.stderr + r.stdout
    # still periods without a frame (the robot at home, before the first one) are rows too
    b = [y for y in rows(tmp_path / "i.csv") if "no camera frame" not in y["reason"]]
    assert len(b) == 6, [y["reason"] for y in rows(tmp_path / "i.csv")]
    names = read_robot_config(yaml_path).joint_names
    for x, f in zip(a, frames):
        y = min(b, key=lambda y: abs(float(y["stamp"]) - f))
        assert abs(float(y["stamp"]) - f) < 1e-3, (f, [y["stamp"] for y in b])
        assert all(abs(float(x[n]) - float(y[n])) < 2e-3 for n in names), (x, y)
        assert x["valid"] == y["valid"], (x["reason"], y["reason"])
        if x["valid"] == "1":
            gap = np.linalg.norm([float(x[k]) - float(y[k]) for k in "xyz"])
            assert gap < 0.002, (x, y)
    r = viscal("collect", "--robot", f"ros2:{yaml_path}", "--configs", tmp_path / "c.yaml",
               "-o", tmp_path / "s2.csv", "--quiet", "--record-bag", bag)
    assert r.returncode == 2 and "exists" in r.stderr and str(bag) in r.stderr, r.stderr


def test_ctrl_c_mid_move_holds_the_robot_and_keeps_every_sample(tmp_path, dds_env, procs):
    """SIGINT to collect while the robot moves (a slow simulator, 0.15 rad/s): a hold on
    every controller reaches the wire, exit code 2, every sample measured so far kept.

    The robot is slow enough that every move lasts many seconds (T = 1.5 |dq| / speed), so
    the signal sent once the listener has seen a move's commands lands inside that move
    however late the listener sees them (at 0.6 rad/s a loaded run once saw the collection
    finish first, exit 0)."""
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path, "--max-speed", 0.15)
    listener = Listener(yaml_path)
    out = tmp_path / "s.csv"
    try:
        col = subprocess.Popen([VISCAL, "collect", "--robot", f"ros2:{yaml_path}", "--configs",
                                str(configs(tmp_path / "c.yaml", 6)), "-o", str(out), "--quiet"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=dict(os.environ))
        procs.procs.append(col)
        _wait_rows(out, 1, col)
        n = len(rows(out))
        end = time.monotonic() + LONG  # the next move's commands are on the wire: moving
        while sum(1 for _, msg in listener.got if msg.points) < 2 * (n + 1):
            assert col.poll() is None and time.monotonic() < end, col.communicate()
            time.sleep(0.01)
        moves = len(listener.got)
        col.send_signal(signal.SIGINT)
        _, err = col.communicate(timeout=LONG)
        time.sleep(2.0)  # let anything in flight arrive
    finally:
        listener.stop()
    assert col.returncode == 2, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err, err
    holds = [t for t, msg in listener.got[moves:] if not msg.points]
    assert sorted(holds) == sorted(c.topic for c in listener.cfg.controllers), listener.got
    kept = rows(out)
    assert len(kept) >= n and f"the {len(kept)} samples" in err, err
    assert [int(x["source"].split(";")[0].split()[1]) for x in kept] == list(range(len(kept)))


@pytest.mark.slow  # the second tier (.ci/run, `python3 dev.py test -m slow`)
def test_observe_in_motion_over_dds_estimates_the_cameras_offset(tmp_path, dds_env, procs):
    """`viscal sim ros2 --in-motion --time-offset 0.04` stamps its frames 40 ms before their
    exposure; `observe --in-motion` pairs each with the joint states at its header stamp
    and a daily calibration finds the 40 ms (issue 22; measured 40.06 +- 0.31 ms)."""
    from viscal.robots import save_model
    from viscal.sim.robot import SimRobot
    yaml_path = tmp_path / "R.yaml"
    procs.sim(tmp_path, yaml_path, "--teleop", "--in-motion", "--time-offset", 0.04,
              "--stamp-jitter", 0.002, "--seed", 3, "--day", 1)
    init = tmp_path / "asbuilt.yaml"
    save_model(SimRobot("robonaut-a", seed=3, day=1).as_built, init)
    r = viscal("observe", "--robot", f"ros2:{yaml_path}", "--initial", init, "--in-motion",
               "--duration", 45, "--seed-error", 0.1, "-o", tmp_path / "m.csv")
    assert r.returncode == 0, r.stderr + r.stdout
    assert "refused:" in r.stdout
    a = rows(tmp_path / "m.csv")
    assert sum(x["valid"] == "1" for x in a) >= 12, [x["reason"] for x in a]
    assert any(abs(float(x["dq_arm.elbow_pitch"])) > 0.05 for x in a)
    r = viscal("calibrate", tmp_path / "m.csv", "--robot", "robonaut-a", "--initial", init,
               "--mode", "daily", "--json", "--no-record")
    assert r.returncode == 0, r.stderr
    est = {p["name"]: p for p in json.loads(r.stdout)["parameters"]}["time.offset"]
    assert est["status"] == "free" and abs(est["value"] - 0.040) < 0.003, est
