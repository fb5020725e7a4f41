"""Recorded logs: turn a ROS 1 or ROS 2 bag into a calibration set (no ROS install needed).

The bag is read with the ``rosbags`` library (optional extra ``viscal[ros]``). It must hold
``sensor_msgs/JointState`` (the joints, by name) and the camera's view of the fixture as a
depth ``sensor_msgs/Image`` (``32FC1`` m or ``16UC1`` mm, 0/NaN = no data), an organised
``sensor_msgs/PointCloud2`` (x, y, z float32 in the camera frame), or a rectified stereo
pair of ``mono8`` images; the camera comes from a ``sensor_msgs/CameraInfo`` topic or a
camera file.

Still periods: the joint speed at each message is ``max |dq| / dt`` against the message
a quarter of a second earlier (so encoder noise does not read as motion); the robot is
still while it stays below ``still_speed`` rad/s, and a period counts once it has lasted
``settle`` s. In each still period the first camera frame
stamped after the settling time (and before the period ends) is measured with the
BallFinder, seeded by the model's prediction at the period's median joint angles, and
logged as one sample (invalid ones with the reason). Time stamps are the messages' header
stamps (the bag's receive time where a header stamp is zero).

In motion (``in_motion``, :mod:`viscal.capture.ingest_motion`): every frame instead, each
paired with the joint states interpolated at its header stamp, with the joint velocities.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viscal.capture.active import QUALITY
from viscal.dataset import check_session_label, utc_session_label
from viscal.setwriter import SetWriter
from viscal.errors import DataError
from viscal.kinematics.model import RobotModel
from viscal.vision.ballfinder import BallFinder
from viscal.vision.camera import PinholeCamera, StereoRig, from_camera_info

IMAGE = "sensor_msgs/msg/Image"
JOINTS = "sensor_msgs/msg/JointState"
CLOUD = "sensor_msgs/msg/PointCloud2"
INFO = "sensor_msgs/msg/CameraInfo"


def _reader(path: str):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise DataError("reading bags needs the 'rosbags' package: pip install 'viscal[ros]'",
                        path=path) from None
    p = Path(path)
    if not p.exists():
        raise DataError("no such bag file or folder", path=path)
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own types for unreadable bags
        raise DataError(f"not a readable ROS bag: {exc}", path=path) from None
    return reader


def _stamp(msg, t_ns: int) -> float:
    st = msg.header.stamp
    s = st.sec + st.nanosec * 1e-9
    return s if s > 0 else t_ns * 1e-9


def depth_from_image(msg, path: str = "") -> np.ndarray:
    """A depth map (H, W) float32 m, NaN = no data, from a sensor_msgs/Image."""
    h, w, enc = int(msg.height), int(msg.width), msg.encoding.lower()
    raw = np.asarray(msg.data, dtype=np.uint8)
    big = bool(msg.is_bigendian)
    if enc == "32fc1":
        d = raw.view(">f4" if big else "<f4").reshape(h, -1)[:, :w].astype(np.float32)
        d[~np.isfinite(d) | (d <= 0)] = np.nan
    elif enc in ("16uc1", "mono16"):
        d = raw.view(">u2" if big else "<u2").reshape(h, -1)[:, :w].astype(np.float32) * 0.001
        d[d <= 0] = np.nan
    else:
        raise DataError(f"depth image encoding {msg.encoding!r} is not 32FC1 or 16UC1", path=path)
    return d


def depth_from_cloud(msg, camera: PinholeCamera, path: str = "") -> np.ndarray:
    """A depth map of ``camera`` from a PointCloud2 in the camera frame (x, y, z float32)."""
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields for k in "xyz") or any(fields[k].datatype != 7 for k in "xyz"):
        raise DataError("PointCloud2 needs float32 fields x, y, z", path=path)
    n = int(msg.width) * int(msg.height)
    raw = np.asarray(msg.data, dtype=np.uint8).reshape(n, int(msg.point_step))
    dt = ">f4" if msg.is_bigendian else "<f4"
    xyz = np.stack([raw[:, fields[k].offset:fields[k].offset + 4].copy().view(dt)[:, 0]
                    for k in "xyz"], axis=1).astype(float)
    ok = np.isfinite(xyz).all(axis=1) & (xyz[:, 2] > 0)
    uv = np.rint(camera.project(xyz[ok])).astype(int)
    depth = np.full(camera.shape, np.inf, dtype=np.float32)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
    np.minimum.at(depth, (uv[inside, 1], uv[inside, 0]), xyz[ok][inside, 2].astype(np.float32))
    depth[~np.isfinite(depth)] = np.nan
    return depth


def _mono(msg, path: str) -> np.ndarray:
    if msg.encoding.lower() not in ("mono8", "8uc1"):
        raise DataError(f"stereo images must be mono8, not {msg.encoding!r}", path=path)
    return np.asarray(msg.data, dtype=np.uint8).reshape(int(msg.height), -1)[:, :int(msg.width)]


@dataclass
class IngestReport:
    """What an ingestion found: joint messages, still periods, samples (valid)."""

    joint_messages: int
    still_periods: int
    samples: int
    valid: int
    skipped: list[str]
    session: str | None = None  # the label written with this run's samples
    refused: dict | None = None  # in motion: frames refused, by reason


def joint_speed(stamps: np.ndarray, q: np.ndarray, lag: float) -> np.ndarray:
    """Largest joint speed (rad/s) at each message, measured against the message at least
    ``lag`` s earlier: over a lag of a few tenths of a second encoder noise averages out,
    while any real motion shows (between consecutive messages at 20-100 Hz, noise of
    1e-4 rad alone reads as 0.01-0.05 rad/s)."""
    j = np.searchsorted(stamps, stamps - lag, side="right") - 1
    j = np.clip(j, 0, None)
    dt = stamps - stamps[j]
    speed = np.max(np.abs(q - q[j]), axis=1) / np.where(dt > 0, dt, np.inf)
    speed[dt <= 0] = np.inf  # the first messages have no history yet
    return speed


def still_periods(stamps: np.ndarray, q: np.ndarray, still_speed: float,
                  settle: float, lag: float = 0.25) -> list[tuple[float, float, np.ndarray]]:
    """(start, end, message indices) of the periods in which the joints stayed still for at
    least ``settle`` s; a period starts when the speed over ``lag`` s drops below
    ``still_speed``."""
    if len(stamps) < 2:
        return []
    still = joint_speed(stamps, q, lag) <= still_speed
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    out = [(float(stamps[a]), float(stamps[b]), np.arange(a, b + 1))
           for a, b in zip(starts, ends) if stamps[b] - stamps[a] >= settle]
    return out


def ingest_bag(path: str, model: RobotModel, out: str, *, joint_topic: str | None = None,
               depth_topic: str | None = None, cloud_topic: str | None = None,
               stereo_topics: tuple[str, str] | None = None, info_topic: str | None = None,
               camera: PinholeCamera | None = None, baseline: float | None = None,
               still_speed: float = 0.01, settle: float = 0.5, seed_error: float = 0.25,
               resume: bool = False, session: str | None = None,
               rename: dict[str, str] | None = None, noise=None, in_motion: bool = False,
               period: float = 0.25, max_speed: float | None = None,
               max_gap: float = 0.1) -> IngestReport:
    """Read the bag at ``path`` and write the calibration set ``out`` (see the module doc).
    ``noise``: the depth camera's :class:`~viscal.vision.ballfinder.DepthNoiseModel` for the
    BallFinder (default: its own; ``ingest --ros2-config`` takes the ROBOT.yaml's).

    ``rename``: the robot's joint name -> the model's (e.g. a ROBOT.yaml's ``joints``
    mapping, for a bag recorded by ``collect --record-bag``); names not in it are kept.

    ``in_motion``: a sample from every frame (at most one per ``period`` s), paired by its
    header stamp, refusing frames outside the joint stream or in a gap of it longer than
    ``max_gap`` s, and (``max_speed``, m/s) frames motion blur would spoil.

    Samples get the session label ``session``; by default the ingestion's start time in
    UTC, or on ``resume`` the label of the file's last sample."""
    path = str(path)
    start = utc_session_label()
    if session is not None:
        check_session_label(session, "--session", out)  # before reading a large bag
    reader = _reader(path)
    try:
        return _ingest(reader, path, model, out, joint_topic, depth_topic, cloud_topic,
                       stereo_topics, info_topic, camera, baseline, still_speed, settle,
                       seed_error, resume, session, start, rename or {}, noise,
                       (in_motion, period, max_speed, max_gap))
    finally:
        reader.close()


def read_joint_states(reader, connections, names: list[str], path: str,
                      rename: dict[str, str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The bag's ``sensor_msgs/JointState`` messages on ``connections`` as time-sorted
    stamps (M,) s and positions (M, J) rad of the joints ``names`` (the model's order).
    A message lacking one of them is skipped (e.g. a gripper's own JointState);
    ``rename`` maps the robot's joint names to the model's. Names without positions, no
    usable message, or a non-finite position are DataErrors naming the bag."""
    rename = rename or {}
    stamps, rows = [], []
    for conn, t, raw in reader.messages(connections=connections):
        msg = reader.deserialize(raw, conn.msgtype)
        where = {rename.get(n, n): k for k, n in enumerate(msg.name)}
        if not all(n in where for n in names):
            continue
        pos = np.asarray(msg.position, dtype=float)
        if len(pos) != len(msg.name):
            raise DataError(f"a JointState message on {conn.topic} has {len(msg.name)} names "
                            f"but {len(pos)} positions", path=path)
        rows.append([pos[where[n]] for n in names])
        stamps.append(_stamp(msg, t))
    if not rows:
        raise DataError(f"no JointState message names all of the model's joints {names}",
                        path=path)
    order = np.argsort(stamps, kind="stable")
    st, q = np.asarray(stamps)[order], np.asarray(rows, dtype=float)[order]
    if not np.isfinite(q).all():
        raise DataError("a JointState message holds a non-finite position", path=path)
    return st, q


def _depth(kind, msg, stamp, frames, conns, camera, baseline, path):
    """The depth map (H, W) m of one frame message (a stereo pair: with the right image
    nearest in stamp)."""
    if kind == "depth":
        return depth_from_image(msg, path)
    if kind == "cloud":
        return depth_from_cloud(msg, camera, path)
    from viscal.vision.depth import stereo_depth
    right = min(frames[conns[1].topic], key=lambda sm: abs(sm[0] - stamp))[1]
    return stereo_depth(_mono(msg, path), _mono(right, path), StereoRig(camera, baseline))


def _ingest(reader, path, model, out, joint_topic, depth_topic, cloud_topic, stereo_topics,
            info_topic, camera, baseline, still_speed, settle, seed_error, resume, session,
            start, rename, noise=None, motion=(False, 0.25, None, 0.1)):
    by_type: dict[str, list] = {}
    for c in reader.connections:
        by_type.setdefault(c.msgtype, []).append(c)

    def pick(msgtype, topic, what):
        conns = by_type.get(msgtype, [])
        if topic is not None:
            conns = [c for c in conns if c.topic == topic]
            if not conns:
                raise DataError(f"no {msgtype} topic {topic!r} in the bag", path=path)
        return conns

    jconns = pick(JOINTS, joint_topic, "joints")
    if not jconns:
        raise DataError("the bag has no sensor_msgs/JointState topic", path=path)
    names = model.joint_names
    stamps_a, q = read_joint_states(reader, jconns, names, path, rename)

    if camera is None:
        iconns = pick(INFO, info_topic, "camera info")
        if not iconns:
            raise DataError("no camera: give a camera file or record a CameraInfo topic",
                            path=path)
        conn, t, raw = next(reader.messages(connections=iconns[:1]))
        info = reader.deserialize(raw, conn.msgtype)
        camera, base = from_camera_info(info.k, info.d, info.r, info.p, info.width, info.height)
        baseline = baseline or base
    if stereo_topics:
        kind, conns = "stereo", [pick(IMAGE, t, "stereo")[0] for t in stereo_topics]
        if baseline is None:
            raise DataError("stereo pairs need the baseline (from the right CameraInfo or "
                            "--baseline)", path=path)
    elif cloud_topic or (not depth_topic and by_type.get(CLOUD) and not by_type.get(IMAGE)):
        kind, conns = "cloud", pick(CLOUD, cloud_topic, "cloud")[:1]
    else:
        kind, conns = "depth", pick(IMAGE, depth_topic, "depth")[:1]
    if not conns:
        raise DataError("the bag has no depth image, point cloud or stereo pair", path=path)
    frames: dict[str, list] = {c.topic: [] for c in conns}
    for conn, t, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        frames[conn.topic].append((_stamp(msg, t), msg))

    finder = BallFinder(camera, model.fixture.radius, seed_error=seed_error,
                        **({} if noise is None else {"noise": noise}))
    if motion[0]:
        from viscal.capture.ingest_motion import ingest_moving

        def depth_of(stamp, msg):
            return _depth(kind, msg, stamp, frames, conns, camera, baseline, path)
        n, n_ok, refused = ingest_moving(path, model, out, stamps_a, q, frames[conns[0].topic],
                                         depth_of, finder, period=motion[1],
                                         max_speed=motion[2], max_gap=motion[3],
                                         resume=resume, session=session, start=start,
                                         topic=conns[0].topic)
        return IngestReport(len(stamps_a), 0, n, n_ok, [], session or start, refused)
    periods = still_periods(stamps_a, q, still_speed, settle)
    writer = SetWriter(out, names, {"robot": model.name, "capture": "bag",
                                    "bag": Path(path).name}, quality_names=QUALITY,
                       resume=resume, session=session, default_session=start)
    skipped: list[str] = []
    n_valid = 0
    first = frames[conns[0].topic]
    with writer:
        for k, (t0, t1, idx) in enumerate(periods):
            if k < len(writer):
                continue  # already ingested (resume)
            cand = [(s, m) for s, m in first if t0 + settle <= s <= t1]
            if not cand:
                skipped.append(f"still period {t0:.2f}-{t1:.2f} s has no camera frame")
                writer.append(np.median(q[idx], axis=0), None, valid=False,
                              reason="no camera frame in the still period", stamp=t0,
                              source=f"bag {Path(path).name} still {t0:.3f}-{t1:.3f}")
                continue
            stamp, msg = cand[0]
            depth = _depth(kind, msg, stamp, frames, conns, camera, baseline, path)
            qk = np.median(q[idx], axis=0)
            res = finder.find(depth, model.predict(qk[None]).points[0])
            writer.append(qk, res.center if res.valid else None, valid=bool(res.valid),
                          reason="" if res.valid else f"{res.reason}: {res.detail}",
                          stamp=stamp, source=f"bag {Path(path).name} {conns[0].topic} @ {stamp:.3f}",
                          quality=res.quality())
            n_valid += bool(res.valid)
    return IngestReport(len(stamps_a), len(periods), len(periods), n_valid, skipped,
                        writer.session)
