"""Record the simulated robot into a ROS 1 or ROS 2 bag (with ``rosbags``), as a real robot's
logging would: ``/joint_states`` (sensor_msgs/JointState) at ``joint_rate`` Hz, the head
camera's depth (``/camera/depth/image``, 32FC1 m, or organised ``/camera/depth/points``,
PointCloud2) at ``frame_rate`` Hz, and ``/camera/depth/camera_info``. The robot is moved
by its teleoperation script, so the bag has still periods and motion between them. A frame's
header stamp is the camera's own (``SimRobot.time_offset`` / ``stamp_jitter``: the
exposure minus the offset, plus jitter), its receive time the robot's clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viscal.sim.robot import SimRobot


def record_bag(robot: SimRobot, waypoints: np.ndarray, path: str | Path, *, ros1: bool = False,
               cloud: bool = False, joint_rate: float = 20.0, frame_rate: float = 2.0,
               dwell: float = 3.0, speed: float = 0.4) -> float:
    """Drive ``robot`` through ``waypoints`` and write what it reports; returns the
    recorded duration (s)."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    duration = robot.start_teleop(waypoints, speed=speed, dwell=dwell) + 1.0
    cam = robot.camera

    def header(t):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000), frame_id="eye")

    if ros1:
        from rosbags.rosbag1 import Writer
        writer, ser = Writer(Path(path)), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer
        writer, ser = Writer(Path(path), version=8), ts.serialize_cdr
    t0 = robot.now()
    with writer:
        add = lambda topic, mt: writer.add_connection(topic, mt, typestore=ts)  # noqa: E731
        cj = add("/joint_states", "sensor_msgs/msg/JointState")
        ci = add("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo")
        cd = add("/camera/depth/points" if cloud else "/camera/depth/image",
                 "sensor_msgs/msg/PointCloud2" if cloud else "sensor_msgs/msg/Image")
        k = [cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1]
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(t0 + 1e-3), height=cam.height, width=cam.width,
            distortion_model="plumb_bob", d=np.zeros(5), k=np.array(k, float),
            r=np.eye(3).ravel(), p=np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], float),
            binning_x=0, binning_y=0, roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        writer.write(ci, int((t0 + 1e-3) * 1e9), ser(info, ci.msgtype))
        next_frame = t0
        dt = 1.0 / joint_rate
        while robot.now() - t0 < duration:
            robot.sleep(dt)
            t = robot.now() + 1.0  # stamps from 1 s on (0 means "no stamp")
            r = robot.read_joints()
            js = T["sensor_msgs/msg/JointState"](header=header(t), name=list(robot.joint_names),
                                                 position=r.positions, velocity=np.zeros(0),
                                                 effort=np.zeros(0))
            writer.write(cj, int(t * 1e9), ser(js, cj.msgtype))
            if robot.now() >= next_frame:
                next_frame += 1.0 / frame_rate
                frame = robot.grab_frame()
                depth, stamp = frame.depth, frame.stamp + 1.0
                if cloud:
                    msg = _cloud(T, header(stamp), cam, depth)
                else:
                    msg = T["sensor_msgs/msg/Image"](
                        header=header(stamp), height=cam.height, width=cam.width, encoding="32FC1",
                        is_bigendian=0, step=cam.width * 4,
                        data=np.nan_to_num(depth, nan=0.0).astype("<f4").view(np.uint8).ravel())
                writer.write(cd, int(t * 1e9), ser(msg, cd.msgtype))
    return duration


def _cloud(T, header, cam, depth):
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    pts = cam.backproject(u.ravel().astype(float), v.ravel().astype(float),
                          depth.ravel().astype(float)).astype("<f4")
    fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1)
              for i, n in enumerate("xyz")]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header, height=cam.height, width=cam.width, fields=fields, is_bigendian=False,
        point_step=12, row_step=12 * cam.width, data=pts.view(np.uint8).ravel(), is_dense=False)
