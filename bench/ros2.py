"""ROS 2 transport benchmark (loopback-only Cyclone DDS, two processes).

    PYTHONPATH=src python bench/ros2.py [--seconds 8] [--collect]

* depth-frame rate through the reader: a 640x480 32FC1 sensor_msgs/Image published as
  fast as the publisher can, (a) with the binding's per-element sequence<octet> encoder,
  (b) with viscal's bulk octet encoder (same bytes on the wire); frames/s received;
* joint-state rate: a 9-joint JointState published as fast as possible, messages/s received;
* latency from a published frame to a measured sample: the simulator's rendered frame is
  published with its stamp; the reader converts it and runs the BallFinder; time from
  the stamp to the fixture centre (median of 20);
* with --collect: wall time of the shipped 65-configuration collection over DDS
  (`viscal sim ros2` + `collect --robot ros2:`) against the in-process simulator's;
* with --live: the live page's preview rate through DDS -- the web session's
  ``live_frame`` (newest DDS frame, overlays, JPEG) called as fast as it goes while its
  background BallFinder runs, against a camera robot publishing a rendered 640x480 frame at
  30 Hz with joint states at 50 Hz: views/s and distinct DDS frames shown per second.
Sets CYCLONEDDS_URI to loopback only and a domain of its own.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LOOPBACK = ('<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" '
            'multicast="false"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
            '<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer '
            'Address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')
os.environ["CYCLONEDDS_URI"] = LOOPBACK
os.environ.setdefault("ROS_DOMAIN_ID", "213")
DOMAIN = int(os.environ["ROS_DOMAIN_ID"])


def _publisher(kind: str, seconds: float, bulk: bool) -> None:
    from viscal.capture.backends.ros2 import dds, msgs as m
    if not bulk:  # the binding's own per-element encoder
        from cyclonedds.idl._builder import Builder
        idl = m.Image.__idl__
        idl.v1_machine, idl.v2_machine, *_ = Builder.build_machines(m.Image)
    dp = dds.participant(DOMAIN)
    if kind == "image":
        w = dds.writer(dp, "/bench/image", m.Image, dds.sensor_qos(1))
        d = np.random.default_rng(0).random((480, 640)).astype(np.float32)
        data = d if bulk else list(d.tobytes())
        make = lambda: m.Image(m.Header(m.Time.from_seconds(time.time()), "eye"), 480, 640,
                               "32FC1", 0, 2560, data)
    else:
        w = dds.writer(dp, "/bench/joints", m.JointState, dds.sensor_qos(10))
        names = [f"j{i}" for i in range(9)]
        make = lambda: m.JointState(m.Header(m.Time.from_seconds(time.time())), names,
                                    list(np.random.random(9)), [], [])
    while dds.matched(w) == 0:
        time.sleep(0.01)
    end = time.monotonic() + seconds + 1.0
    while time.monotonic() < end:
        w.write(make())
        if kind != "image":
            time.sleep(0.0002)


def rate(kind: str, seconds: float, bulk: bool = True) -> float:
    from viscal.capture.backends.ros2 import dds, msgs as m
    dp = dds.participant(DOMAIN)
    typ, topic = (m.Image, "/bench/image") if kind == "image" else (m.JointState, "/bench/joints")
    rd = dds.reader(dp, topic, typ, dds.sensor_qos(100))
    p = mp.get_context("spawn").Process(target=_publisher, args=(kind, seconds, bulk))
    p.start()
    try:
        while not dds.take(rd, typ, 100):
            time.sleep(0.005)
        t0, n = time.monotonic(), 0
        while time.monotonic() - t0 < seconds:
            got = dds.take(rd, typ, 100)
            if kind == "image":
                for s in got:
                    np.frombuffer(s.data, np.float32)
            n += len(got)
            if not got:
                time.sleep(0.001)
        return n / (time.monotonic() - t0)
    finally:
        p.join(timeout=seconds + 30)
        if p.is_alive():
            p.kill()


def _frame_publisher(n: int) -> None:
    from viscal.capture.backends.ros2 import dds, msgs as m
    from viscal.sim.robot import SimRobot
    from viscal.capture.backends.ros2.simnode import depth_image
    from viscal.sim.scene import render_depth
    robot = SimRobot("robonaut-a")
    q = np.array([2.0, -1.2, 1.9, -1.5, -1.2, 0.0, 0.0, -0.3, 0.0])
    robot.command(robot.limits.mean(axis=1) * 0 + np.clip(q, robot.limits[:, 0], robot.limits[:, 1]))
    robot.wait_settled()
    depth, _ = render_depth(robot.scene(), robot.camera, np.random.default_rng(0), robot.noise)
    dp = dds.participant(DOMAIN)
    w = dds.writer(dp, "/bench/frame", m.Image, dds.sensor_qos(1))
    while dds.matched(w) == 0:
        time.sleep(0.01)
    for _ in range(n):
        w.write(depth_image(depth, time.time()))
        time.sleep(0.5)


def latency(n: int = 20) -> list[float]:
    from viscal.capture.backends.ros2 import dds, msgs as m
    from viscal.capture.ingest import depth_from_image
    from viscal.robots import load_robot
    from viscal.sim.robot import DEFAULT_CAMERA, SimRobot
    from viscal.vision.ballfinder import BallFinder
    model = load_robot("robonaut-a")
    sim = SimRobot("robonaut-a")
    q = np.clip(np.array([2.0, -1.2, 1.9, -1.5, -1.2, 0.0, 0.0, -0.3, 0.0]), sim.limits[:, 0],
                sim.limits[:, 1])
    seed = model.predict(q[None]).points[0]
    finder = BallFinder(DEFAULT_CAMERA, model.fixture.radius, seed_error=0.25)
    dp = dds.participant(DOMAIN)
    rd = dds.reader(dp, "/bench/frame", m.Image, dds.sensor_qos(1))
    p = mp.get_context("spawn").Process(target=_frame_publisher, args=(n,))
    p.start()
    out = []
    try:
        end = time.monotonic() + 60 + n
        while len(out) < n and time.monotonic() < end:
            for s in dds.take(rd, m.Image, 4):
                from types import SimpleNamespace
                view = SimpleNamespace(**{k: getattr(s, k) for k in s.__dataclass_fields__})
                view.data = np.frombuffer(s.data, np.uint8)
                res = finder.find(depth_from_image(view), seed)
                out.append((time.time() - s.header.stamp.seconds(), bool(res.valid)))
            time.sleep(0.001)
    finally:
        p.join(timeout=60)
        if p.is_alive():
            p.kill()
    return out


def _camera_robot(seconds: float, fps: float = 30.0) -> None:
    """A robot that only publishes: the simulator's joint names at a visible pose (50 Hz),
    CameraInfo (2 Hz), one rendered depth frame re-stamped at ``fps``; it subscribes the
    command topics so that a driver connects."""
    from viscal.capture.backends.ros2 import dds, msgs as m
    from viscal.sim.robot import SimRobot
    from viscal.capture.backends.ros2.simnode import camera_info, depth_image, sim_config
    from viscal.sim.scene import render_depth
    robot = SimRobot("robonaut-a")
    q = np.clip(np.array([2.0, -1.2, 1.9, -1.5, -1.2, 0.0, 0.0, -0.3, 0.0]), robot.limits[:, 0],
                robot.limits[:, 1])
    robot.command(q)
    robot.wait_settled()
    depth, _ = render_depth(robot.scene(), robot.camera, np.random.default_rng(0), robot.noise)
    cfg = sim_config(robot, "robonaut-a")
    dp = dds.participant(DOMAIN)
    js = dds.writer(dp, cfg.joint_states.topic, m.JointState, dds.sensor_qos(10))
    img = dds.writer(dp, cfg.depth.topic, m.Image, dds.sensor_qos(1))
    info = dds.writer(dp, cfg.info.topic, m.CameraInfo, dds.sensor_qos(1))
    _cmd = [dds.reader(dp, c.topic, m.JointTrajectory, dds.command_qos()) for c in cfg.controllers]
    names, pos = list(cfg.ros_names), [float(v) for v in robot.read_joints().positions]
    end = time.monotonic() + seconds + 30.0
    t_js = t_img = t_info = time.monotonic()
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= t_js:
            js.write(m.JointState(m.Header(m.Time.from_seconds(time.time())), names, pos, [], []))
            t_js += 0.02
        if now >= t_info:
            info.write(camera_info(robot.camera, time.time()))
            t_info += 0.5
        if now >= t_img:
            img.write(depth_image(depth, time.time()))
            t_img += 1.0 / fps
        time.sleep(max(0.0, min(t_js, t_img, t_info) - time.monotonic()))


def live_rate(seconds: float) -> tuple[float, float, int]:
    """(views/s, distinct frames shown/s, detections) of the live session over DDS."""
    from viscal.capture.backends.ros2.config import read_robot_config, write_robot_config
    from viscal.capture.backends.ros2.driver import Ros2Robot
    from viscal.robots import load_robot
    from viscal.sim.robot import SimRobot
    from viscal.capture.backends.ros2.simnode import sim_config
    from viscal.ui.session import Session
    p = mp.get_context("spawn").Process(target=_camera_robot, args=(seconds + 30,))
    p.start()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            y = os.path.join(tmp, "R.yaml")
            write_robot_config(y, sim_config(SimRobot("robonaut-a", surroundings=False),
                                             "robonaut-a"))
            drv = Ros2Robot(read_robot_config(y))
            s = Session(drv, load_robot("robonaut-a"))
            s.live_client(+1)
            try:
                while drv.latest_frame() is None:
                    time.sleep(0.01)
                t0, n, stamps = time.monotonic(), 0, set()
                while time.monotonic() - t0 < seconds:
                    _, info = s.live_frame()
                    n += 1
                    stamps.add(drv.latest_frame().stamp)
                dt = time.monotonic() - t0
                det = s.detection
                return n / dt, len(stamps) / dt, int(det is not None and det.result.valid)
            finally:
                s.close()
                drv.close()
    finally:
        p.kill()
        p.join(timeout=30)


def collect_times() -> tuple[float, float]:
    viscal = str(Path(sys.executable).parent / "viscal")
    configs = str(Path(__file__).resolve().parents[1] / "src/viscal/data/robonaut-a-65.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        y = os.path.join(tmp, "R.yaml")
        sim = subprocess.Popen([viscal, "sim", "ros2", "--config-out", y, "--max-speed", "6"],
                               stderr=subprocess.DEVNULL)
        try:
            while not os.path.exists(y):
                time.sleep(0.1)
            t = time.monotonic()
            subprocess.run([viscal, "collect", "--robot", f"ros2:{y}", "--configs", configs,
                            "-o", os.path.join(tmp, "a.csv"), "--quiet"], check=True)
            t_dds = time.monotonic() - t
        finally:
            sim.kill()
            sim.wait()
        t = time.monotonic()
        subprocess.run([viscal, "collect", "--robot", "sim:robonaut-a", "--max-speed", "6",
                        "--configs", configs, "-o", os.path.join(tmp, "b.csv"), "--quiet"]
                       if False else
                       [viscal, "collect", "--robot", "sim:robonaut-a", "--configs", configs,
                        "-o", os.path.join(tmp, "b.csv"), "--quiet"], check=True)
        return t_dds, time.monotonic() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--collect", action="store_true")
    ap.add_argument("--live", action="store_true")
    ap.add_argument("--only", action="store_true", help="skip the rate and latency benches")
    a = ap.parse_args()
    if a.live:
        views, shown, valid = live_rate(a.seconds)
        print(f"live view over DDS (30 Hz camera): {views:.1f} views/s, {shown:.1f} distinct "
              f"frames shown/s, background BallFinder valid: {bool(valid)}")
    if a.only:
        if a.collect:
            t_dds, t_local = collect_times()
            print(f"65-configuration collection: over DDS {t_dds:.0f} s, in-process simulator "
                  f"{t_local:.0f} s")
        return
    print(f"depth 640x480 32FC1, per-element encoder: {rate('image', a.seconds, bulk=False):6.1f} frames/s")
    print(f"depth 640x480 32FC1, bulk octet encoder:  {rate('image', a.seconds, bulk=True):6.1f} frames/s")
    print(f"JointState (9 joints):                    {rate('joints', a.seconds):6.0f} messages/s")
    lat = latency(20)
    ms = np.array([x for x, _ in lat]) * 1e3
    print(f"published frame -> measured sample: median {np.median(ms):.0f} ms, max {ms.max():.0f} ms "
          f"over {len(ms)} frames ({sum(v for _, v in lat)} valid)")
    if a.collect:
        t_dds, t_local = collect_times()
        print(f"65-configuration collection: over DDS {t_dds:.0f} s, in-process simulator {t_local:.0f} s")


if __name__ == "__main__":
    main()
