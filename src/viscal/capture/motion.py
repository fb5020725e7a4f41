"""Passive collection in motion: observe the robot while something else moves it, and
log a sample from camera frames taken *while it moves*, each paired with the joint states
interpolated at the frame's stamp (:mod:`viscal.capture.pairing`).

The joints are polled every ``poll`` s into a stream of the last few seconds (a live
backend with a ``joint_stream()``, the ROS 2 driver, gives every message it received
instead, with its header stamp); a frame is
grabbed every ``period`` s. Once the stream covers a frame's stamp plus the pairing
window, the frame gets its joint angles and velocities there, or is refused (outside the
stream, a gap in it, accelerating joints; counted by reason). A paired frame is skipped
when its configuration is within ``min_separation`` rad of one logged already, refused as
``fast`` when the fixture moves faster than ``max_speed`` m/s in the eye frame (motion
blur; the speed is the model's joint Jacobian times the velocities), and otherwise
measured with the BallFinder (seeded at the model's prediction for the stamp) and
appended with its velocities in ``dq_<joint>`` columns (rad/s), which make the
camera-to-joints time offset observable (docs/calibration.md).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from viscal.capture.active import QUALITY, Progress, _model_order, aim
from viscal.capture.driver import FrameTimeout, RobotDriver
from viscal.capture.pairing import HALF_WINDOW, MAX_ACCEL, MAX_GAP, pair
from viscal.dataset import utc_session_label
from viscal.setwriter import SetWriter
from viscal.errors import RobotError
from viscal.kinematics.model import RobotModel
from viscal.kinematics.timing import NAME
from viscal.vision.ballfinder import BallFinder

STREAM = 3.0  # s of joint readings kept


@dataclass
class MotionState(Progress):
    """Progress of a collection in motion: frames grabbed, refused (by reason) and
    skipped as near a logged configuration."""

    frames: int = 0
    refused: dict = field(default_factory=dict)
    skipped_near: int = 0
    logged: list = field(default_factory=list)
    moving: bool = True


def velocity_columns(joint_names) -> tuple[str, ...]:
    """The set's quality columns of the joint velocities (rad/s)."""
    return tuple(f"dq_{j}" for j in joint_names)


def fixture_speed(model: RobotModel, q: np.ndarray, dq: np.ndarray, target: int = 0) -> np.ndarray:
    """The fixture's speed (N,) m/s in the eye frame at configurations ``q`` (N, J) moving
    at ``dq`` (N, J) rad/s: the time offset's Jacobian column is exactly that velocity."""
    pred = model.predict(q, jacobian=True, wrt=np.array([model.index[NAME]]), dq=dq,
                         target=target)
    return np.linalg.norm(pred.d_params[:, :, 0], axis=1)


def observe_moving(driver: RobotDriver, model: RobotModel, path: str, finder: BallFinder,
                   duration: float, *, poll: float = 0.02, period: float = 1.0,
                   min_separation: float = 0.05, max_speed: float | None = None,
                   half_window: float = HALF_WINDOW, max_gap: float = MAX_GAP,
                   max_accel: float = MAX_ACCEL, resume: bool = False,
                   meta: dict | None = None,
                   on_poll: Callable[[MotionState], None] | None = None,
                   session: str | None = None, target: str | None = None) -> MotionState:
    """Watch ``driver`` for ``duration`` s (robot clock), logging samples in motion (see
    the module doc). Samples get the session label ``session`` (default: the start time)."""
    meta = {"robot": model.name, "capture": "passive, in motion", **(meta or {})}
    t_index = aim(driver, model, target)
    vcols = velocity_columns(model.joint_names)
    writer = SetWriter(path, model.joint_names, meta, quality_names=(*QUALITY, *vcols),
                       resume=resume, session=session, default_session=utc_session_label(),
                       target=target)
    state = MotionState(session=writer.session)
    stream: deque = deque()
    pending: list = []
    t_end = driver.now() + duration
    next_frame = driver.now()
    with writer:
        while driver.now() < t_end:
            driver.sleep(poll)
            r = driver.read_joints()
            stream.append((r.stamp, _model_order(driver, model, r.positions)))
            while stream and stream[0][0] < r.stamp - STREAM:
                stream.popleft()
            if driver.now() >= next_frame:
                next_frame += period
                try:  # a live backend: the next frame, whatever its stamp (paired below)
                    pending.append(getattr(driver, "grab_next_frame", driver.grab_frame)())
                    state.frames += 1
                except FrameTimeout:
                    state.refused["no_frame"] = state.refused.get("no_frame", 0) + 1
            ready = [f for f in pending if f.stamp + half_window <= r.stamp]
            if ready:
                pending = [f for f in pending if f.stamp + half_window > r.stamp]
                _log(ready, stream, model, finder, writer, state, t_index, vcols,
                     min_separation, max_speed, half_window, max_gap, max_accel, driver)
            if on_poll is not None:
                on_poll(state)
    return state


def _log(frames, stream, model, finder, writer, state, t_index, vcols, min_separation,
         max_speed, half_window, max_gap, max_accel, driver=None) -> None:
    stamps = np.array([s for s, _ in stream])
    qs = np.array([q for _, q in stream])
    whole = getattr(driver, "joint_stream", None)  # a live backend: every message it got
    if whole is not None:
        stamps, raw = whole()
        qs = np.array([_model_order(driver, model, r) for r in raw]).reshape(len(raw), -1)
    pr = pair(stamps, qs, [f.stamp for f in frames], half_window=half_window,
              max_gap=max_gap, max_accel=max_accel)
    for key, n in pr.counts().items():
        state.refused[key] = state.refused.get(key, 0) + n
    for f, q, dq, why in zip(frames, pr.q, pr.dq, pr.reason):
        if why:
            continue
        state.moving = bool(np.max(np.abs(dq)) > 0.01)
        if max_speed is not None and fixture_speed(model, q[None], dq[None], t_index)[0] > max_speed:
            state.refused["fast"] = state.refused.get("fast", 0) + 1
            continue
        if state.logged and np.min(np.max(np.abs(np.array(state.logged) - q), axis=1)) < min_separation:
            state.skipped_near += 1
            continue
        if f.depth is None:
            raise RobotError("the driver's frame has no depth map (stereo pairs need "
                             "viscal.vision.depth.stereo_depth first)")
        seed = model.predict(q[None], target=t_index, dq=dq[None]).points[0]
        if not seed[2] > 0.05:  # the fixture behind the camera on the way between poses
            state.refused["out_of_view"] = state.refused.get("out_of_view", 0) + 1
            continue
        res = finder.find(f.depth, seed)
        quality = {**res.quality(), **dict(zip(vcols, dq))}
        writer.append(q, res.center if res.valid else None, valid=bool(res.valid),
                      reason="" if res.valid else f"{res.reason}: {res.detail}",
                      stamp=f.stamp, source=f"passive in motion; {f.source}", quality=quality)
        state.logged.append(q)
        state.done += 1
        state.last = res
        if res.valid:
            state.valid += 1
            state.errors.append(float(np.linalg.norm(res.center - seed)))
