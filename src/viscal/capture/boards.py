"""Board pose samples from images: a folder of image files with a joints table, or a ROS bag
with a colour / mono ``sensor_msgs/Image`` topic (no ROS install needed).

Every image is searched for the board of a board file (:mod:`viscal.vision.targets`); a
found board is a 6-D sample: ``x, y, z`` the board origin in the camera optical frame (m)
and ``rx, ry, rz`` the board's rotation vector in that frame (rad) -- the set file's pose
columns -- with the quality columns ``n_points`` (corners), ``rms`` (px), ``sigma_pos``
(m) and ``sigma_rot`` (rad) (root-mean-square standard deviations from the pose
covariance). An image without a board is an invalid sample with the reason.

Marker boards (``grid``, ``marker``) add the quality columns ``alt_x .. alt_rz``: the other
PnP solution of a view where it fits too (a single square marker), NaN elsewhere; the
calibration chooses between the two by the robot's motion
(:mod:`viscal.calibrate.ambiguity`). Chessboards add ``detector``: the index of the
detector of the fallback chain that found the board (:mod:`viscal.vision.targets.chessboard`;
the set's metadata ``detectors`` lists them, e.g. ``0 sb, 1 sb+exhaustive, ...``).

Each sample's full 6x6 covariance is written too, as the set's covariance columns
``cov_x_x ... cov_rz_rz`` (:mod:`viscal.covariance`): ``BoardPose.cov``, the position
error and the rotation error ``log(R_meas R_true^T)`` in the camera frame -- the form of
the calibration's rotation residual ``log(R_pred R_meas^T)`` -- so calibration weights
every board view by its own uncertainty. The detections (with their covariances) are
also returned by :func:`detect_images` and :func:`board_poses_from_bag`.

**Images from files.** A CSV table (``joints.csv``) with a column ``image`` (the file name,
relative to the table's folder) and one column per joint of the model (rad); optional
``stamp`` (s). Lines starting with ``#`` are comments. Each sample's ``source`` is its image
file as the table names it; ``resume=True`` continues a set file whose first rows are the
table's first images (those images are not read again). Refused (DataError with
file, line, column): an empty or duplicated column name, a missing column, a header without
data rows (no empty set is written), a row of the wrong length, a joint value that is not
a finite angle.

**Bags.** As :mod:`viscal.capture.ingest` (still periods of the joints; the first image
after settling in each), with the board detector instead of the BallFinder.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from viscal.corners import CornerWriter, default_name
from viscal.covariance import columns, to_quality
from viscal.errors import DataError
from viscal.kinematics.model import RobotModel
from viscal.setchecks import FLANGE_LENGTHS, MAX_ANGLE, MAX_LENGTH
from viscal.setwriter import SetWriter
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets import BoardGeometry, BoardPose, make_target

COV = tuple(columns(6))
QUALITY = ("rx", "ry", "rz", "n_points", "rms", "sigma_pos", "sigma_rot", *COV)
ALT = ("alt_x", "alt_y", "alt_z", "alt_rx", "alt_ry", "alt_rz")
IMAGE = "sensor_msgs/msg/Image"


def quality_names(board: BoardGeometry) -> tuple[str, ...]:
    """The set's quality columns for samples of ``board`` (module doc)."""
    from viscal.vision.targets.geometry import MARKERS

    if board.kind in MARKERS:
        return (*QUALITY, *ALT)
    return (*QUALITY, "detector") if board.kind == "chessboard" else QUALITY


def _board_meta(board: BoardGeometry, target) -> dict:
    """The set's metadata of the board (its file name; the chessboard's detectors)."""
    meta = {"board": Path(board.path).name or board.kind}
    chain = getattr(target, "chain", None)
    if chain:
        meta["detectors"] = ", ".join(f"{k} {name}" for k, (name, _) in enumerate(chain))
    return meta


def image_from_msg(msg, path: str = "") -> np.ndarray:
    """An 8-bit grey (H, W) or BGR (H, W, 3) image from a sensor_msgs/Image
    (mono8, 8UC1, mono16, 16UC1, bgr8, rgb8, bgra8, rgba8)."""
    h, w, enc = int(msg.height), int(msg.width), msg.encoding.lower()
    raw = np.asarray(msg.data, dtype=np.uint8)
    step = int(msg.step) if getattr(msg, "step", 0) else None
    channels = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4,
                "8uc3": 3}.get(enc)
    if enc in ("mono16", "16uc1"):
        rows = raw.reshape(h, -1)[:, :2 * w].copy()
        img = rows.view(">u2" if msg.is_bigendian else "<u2")
        return (img >> 8).astype(np.uint8)
    if channels is None:
        raise DataError(f"image encoding {msg.encoding!r} is not mono8, mono16, bgr8, rgb8, "
                        "bgra8 or rgba8", path=path)
    if raw.size < h * w * channels or (step is not None and step < w * channels):
        raise DataError(f"an image message holds {raw.size} bytes, too few for {w} x {h} "
                        f"{msg.encoding}", path=path)
    img = raw.reshape(h, -1)[:, :w * channels].reshape(h, w, channels) if channels > 1 \
        else raw.reshape(h, -1)[:, :w]
    if enc.startswith("rgb"):
        img = img[:, :, [2, 1, 0]]
    elif channels == 4:
        img = img[:, :, [2, 1, 0]] if enc.startswith("rgba") else img[:, :, :3]
    return np.ascontiguousarray(img)


def _row(pose: BoardPose, names=QUALITY, target=None) -> tuple[np.ndarray | None, dict, str]:
    if pose.valid:
        q = pose.quality()
        q.update({k: float(v[0]) for k, v in to_quality(pose.cov[None]).items()})
        if "alt_x" in names:
            q.update(pose.alt_quality())
        if "detector" in names:
            found = [n for n, _ in getattr(target, "chain", ())]
            q["detector"] = float(found.index(pose.detector)) if pose.detector in found else math.nan
        return pose.position, q, ""
    q = {k: math.nan for k in names}
    return None, q, f"{pose.reason}: {pose.detail}"


def _corner_writer(out: str, camera: PinholeCamera, resume: bool = False) -> CornerWriter:
    """The set ``out``'s corner sidecar (:mod:`viscal.corners`), beside it (continued with
    ``resume``, as the set is)."""
    return CornerWriter(Path(out).parent / default_name(out), camera, resume=resume,
                        replace=not resume)


def _append_corners(writer: CornerWriter, sample: int, pose: BoardPose | None) -> None:
    """A valid detection's corners, as set row ``sample``, into the sidecar (written
    before the set's row, so a set row never lacks its corners)."""
    if pose is not None and pose.valid:
        writer.append(sample, pose.ids, pose.image_points, pose.object_points)


def read_image_table(path: str | Path, joint_names: list[str]) -> list[dict]:
    """Rows ``{"image": Path, "joints": (J,) rad, "stamp": float}`` of a joints table (see
    the module doc); DataError naming the file, line and column otherwise."""
    from viscal.fileio import read_input

    path = Path(path)
    try:
        text = read_input(path, DataError, "joints table").decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"cannot read the joints table: {exc}", path=str(path)) from None
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DataError("the joints table is empty", path=str(path))
    header_line, header = lines[0]
    names = [c.strip() for c in next(csv.reader(io.StringIO(header)))]
    for k, n in enumerate(names):
        if not n:
            raise DataError(f"column {k + 1} has no name", path=str(path), line=header_line)
        if n in names[:k]:  # which of the two would hold the joint?
            raise DataError("duplicate column name", path=str(path), line=header_line,
                            column=n)
    if len(lines) == 1:
        raise DataError("no data rows (only a header)", path=str(path), line=header_line)
    missing = [c for c in ["image", *joint_names] if c not in names]
    if missing:
        raise DataError(f"missing columns {', '.join(map(repr, missing))} (columns: image, "
                        "the model's joints in rad, optional stamp)", path=str(path),
                        line=header_line)
    col = {n: k for k, n in enumerate(names)}
    out = []
    for line, text_line in lines[1:]:
        cells = [c.strip() for c in next(csv.reader(io.StringIO(text_line)))]
        if len(cells) != len(names):
            raise DataError(f"{len(cells)} cells, the header has {len(names)}", path=str(path),
                            line=line)
        q = []
        for n in joint_names:
            try:
                v = float(cells[col[n]])
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise DataError(f"joint value {cells[col[n]]!r} is not a finite number",
                                path=str(path), line=line, column=n)
            if n in FLANGE_LENGTHS and abs(v) > MAX_LENGTH:
                raise DataError(f"flange position {cells[col[n]]!r} looks like millimetres "
                                "(pose columns are in m)", path=str(path), line=line, column=n)
            if n not in FLANGE_LENGTHS and abs(v) > MAX_ANGLE:
                raise DataError(f"joint value {cells[col[n]]!r} looks like degrees (joint and "
                                "pose angles are in rad)", path=str(path), line=line, column=n)
            q.append(v)
        stamp = math.nan
        if "stamp" in col and cells[col["stamp"]]:
            try:
                stamp = float(cells[col["stamp"]])
            except ValueError:
                raise DataError(f"stamp {cells[col['stamp']]!r} is not a number (s)",
                                path=str(path), line=line, column="stamp") from None
        if not cells[col["image"]]:
            raise DataError("empty image name", path=str(path), line=line, column="image")
        out.append({"image": path.parent / cells[col["image"]], "name": cells[col["image"]],
                    "joints": np.array(q), "stamp": stamp, "line": line})
    return out


def check_output(out, resume: bool) -> None:
    """An existing set at ``out`` needs ``resume``; a folder is never a set (DataError)."""
    import os

    if out is None:
        return
    if os.path.isdir(out):
        raise DataError("is a folder, not a calibration set file: give a file name with -o",
                        path=str(out))
    if os.path.lexists(out) and not resume:
        raise DataError("the calibration set already exists: use --resume to continue it, "
                        "or choose another output", path=str(out))


def _check_resumed(out, model: RobotModel, rows: list[dict]) -> None:
    """The resumed set's samples must be the table's first images (by their sources)."""
    from viscal.dataset import read_set

    have = read_set(out, model.joint_names).source
    for k, (r, name) in enumerate(zip(rows, have)):
        if name != r["name"]:
            raise DataError(f"sample {k} of the set is image {name!r}, line {r['line']} of the "
                            f"joints table names {r['name']!r}: resume with the table the set "
                            "was made from", path=str(out))


def detect_images(table: str | Path, model: RobotModel, board: BoardGeometry,
                  camera: PinholeCamera, out: str | None = None, resume: bool = False,
                  **options) -> list[BoardPose]:
    """Detect the board in every image of the joints table ``table`` and (with ``out``)
    write the calibration set; returns the detections (with their covariances) in the
    table's order -- with ``resume``, of the images not yet in the set only. ``options``
    go to the detector (:class:`BoardTarget`)."""
    from viscal.vision.depth import read_image

    rows = read_image_table(table, model.joint_names)
    target = make_target(board, camera, **options)
    check_output(out, resume)
    from viscal.vision.imagefile import read_image_bytes
    for r in rows:  # every file checked (not decoded) first: a bad one writes nothing
        read_image_bytes(r["image"])
    if out is None:
        return [target.detect(read_image(r["image"], camera), path=str(r["image"]))
                for r in rows]
    names = quality_names(board)
    writer = SetWriter(out, model.joint_names, {"robot": model.name, "capture": "images",
                                                 **_board_meta(board, target),
                                                 "corners": default_name(out)},
                       quality_names=names, resume=resume)
    poses = []
    with writer, _corner_writer(out, camera, resume) as corners:
        done = len(writer)
        if done > len(rows):
            raise DataError(f"the set has {done} samples, the joints table only {len(rows)} "
                            "images: resume it with its own table", path=str(out))
        corners.keep_first(done)
        if done:
            _check_resumed(out, model, rows[:done])
        for r in rows[done:]:
            p = target.detect(read_image(r["image"], camera), path=str(r["image"]))
            y, q, reason = _row(p, names, target)
            _append_corners(corners, len(writer), p)
            writer.append(r["joints"], y, valid=p.valid, reason=reason, stamp=r["stamp"],
                          source=r["name"], quality=q)
            poses.append(p)
    return poses


def board_poses_from_bag(path: str, model: RobotModel, board: BoardGeometry, out: str, *,
                         image_topic: str | None = None, joint_topic: str | None = None,
                         info_topic: str | None = None, camera: PinholeCamera | None = None,
                         still_speed: float = 0.01, settle: float = 0.5,
                         session: str | None = None, rename: dict[str, str] | None = None,
                         **options):
    """Read the bag at ``path`` and write the set ``out`` of board samples (module doc).
    Returns ``(IngestReport, detections)``; the detections (with their covariances) are
    in the order of the set's samples (None where a still period had no image).
    ``rename``: the robot's joint name -> the model's, as for ``ingest_bag``."""
    from viscal.capture.ingest import (INFO, JOINTS, IngestReport, _reader, _stamp,
                                       read_joint_states,
                                       still_periods)
    from viscal.dataset import utc_session_label
    from viscal.vision.camera import from_camera_info

    path = str(path)
    reader = _reader(path)
    try:
        conns = {c.topic: c for c in reader.connections}
        by_type: dict[str, list] = {}
        for c in reader.connections:
            by_type.setdefault(c.msgtype, []).append(c)

        def pick(msgtype, topic):
            if topic is not None:
                if topic not in conns or conns[topic].msgtype != msgtype:
                    raise DataError(f"no {msgtype} topic {topic!r} in the bag", path=path)
                return [conns[topic]]
            return by_type.get(msgtype, [])

        jconns = pick(JOINTS, joint_topic)
        if not jconns:
            raise DataError("the bag has no sensor_msgs/JointState topic", path=path)
        names = model.joint_names
        st, q = read_joint_states(reader, jconns, names, path, rename)
        if camera is None:
            iconns = pick(INFO, info_topic)
            if not iconns:
                raise DataError("no camera: give a camera file or record a CameraInfo topic",
                                path=path)
            conn, t, raw = next(reader.messages(connections=iconns[:1]))
            info = reader.deserialize(raw, conn.msgtype)
            camera, _ = from_camera_info(info.k, info.d, info.r, info.p, info.width, info.height)
        iconns = pick(IMAGE, image_topic)
        if len(iconns) != 1:
            raise DataError(f"the bag has {len(iconns)} sensor_msgs/Image topics: name the "
                            "board camera's with --image-topic" if iconns else
                            "the bag has no sensor_msgs/Image topic", path=path)
        frames = []
        for conn, t, raw in reader.messages(connections=iconns):
            msg = reader.deserialize(raw, conn.msgtype)
            frames.append((_stamp(msg, t), msg))
        topic = iconns[0].topic
    finally:
        reader.close()
    target = make_target(board, camera, **options)
    periods = still_periods(st, q, still_speed, settle)
    start = utc_session_label()
    qnames = quality_names(board)
    writer = SetWriter(out, names, {"robot": model.name, "capture": "bag", "bag": Path(path).name,
                                    **_board_meta(board, target),
                                    "corners": default_name(out)},
                       quality_names=qnames, session=session, default_session=start)
    skipped, poses, n_valid = [], [], 0
    with writer, _corner_writer(out, camera) as corners:
        for t0, t1, idx in periods:
            qk = np.median(q[idx], axis=0)
            cand = [(s, m) for s, m in frames if t0 + settle <= s <= t1]
            if not cand:
                skipped.append(f"still period {t0:.2f}-{t1:.2f} s has no image")
                writer.append(qk, None, valid=False, reason="no image in the still period",
                              stamp=t0, source=f"bag {Path(path).name} still {t0:.3f}-{t1:.3f}",
                              quality={k: math.nan for k in qnames})
                poses.append(None)
                continue
            stamp, msg = cand[0]
            pose = target.detect(image_from_msg(msg, path), path=f"{path} {topic} @ {stamp:.3f}")
            y, qual, reason = _row(pose, qnames, target)
            _append_corners(corners, len(writer), pose)
            writer.append(qk, y, valid=pose.valid, reason=reason, stamp=stamp,
                          source=f"bag {Path(path).name} {topic} @ {stamp:.3f}", quality=qual)
            poses.append(pose)
            n_valid += pose.valid
    report = IngestReport(len(st), len(periods), len(periods), n_valid, skipped, writer.session)
    return report, poses
