"""Passive collection (the paper's GenVisCalData): observe the robot while something else
moves it, and log a sample whenever it holds still somewhere new.

The joints are polled every ``poll`` s. The robot is *still* when every joint's speed
(difference to the reading at least ``lag`` s earlier over their time difference, so that
encoder noise does not read as motion) stays below ``still_speed`` rad/s for ``settle`` s; then, once per still period, the fixture is
measured and the sample appended at once (fsynced) -- unless the configuration is within
``min_separation`` rad (largest joint difference) of one already logged. The callback
gets every poll, for a live view of the current calibration's error.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from viscal.capture.active import QUALITY, Progress, _model_order, _sample, aim, measure
from viscal.capture.driver import RobotDriver
from viscal.dataset import read_set, utc_session_label
from viscal.setwriter import SetWriter
from viscal.kinematics.model import RobotModel
from viscal.vision.ballfinder import BallFinder


@dataclass
class ObserveState(Progress):
    """Progress of a passive collection; ``moving`` says whether the robot moves now."""

    moving: bool = True
    skipped_near: int = 0
    current: np.ndarray | None = None
    logged: list = field(default_factory=list)


def observe(driver: RobotDriver, model: RobotModel, path: str, finder: BallFinder,
            duration: float, *, poll: float = 0.1, still_speed: float = 0.01,
            settle: float = 1.0, min_separation: float = 0.1, lag: float = 0.3,
            resume: bool = False,
            meta: dict | None = None,
            on_poll: Callable[[ObserveState], None] | None = None,
            session: str | None = None, target: str | None = None) -> ObserveState:
    """Watch ``driver`` for ``duration`` s (robot clock) and log still configurations.

    Samples get the session label ``session`` (default as for
    :func:`~viscal.capture.active.collect`: the start time, or continued on resume);
    ``target`` names the fixture observed, for a model with several arms."""
    meta = {"robot": model.name, "capture": "passive", **(meta or {})}
    t_index = aim(driver, model, target)
    writer = SetWriter(path, model.joint_names, meta, quality_names=QUALITY, resume=resume,
                       session=session, default_session=utc_session_label(), target=target)
    state = ObserveState(session=writer.session)
    if len(writer):  # resumed: the state counts the whole file, not only this session
        cs = read_set(path, model.joint_names)
        state.logged = list(cs.joints)
        state.done = len(cs)
        state.valid = int(cs.valid.sum())
        if state.valid:
            v = np.flatnonzero(cs.valid)
            pred = model.predict(cs.joints[v], target=t_index).points
            state.errors = list(np.linalg.norm(cs.measured[v] - pred, axis=1))
    t_end = driver.now() + duration
    history = deque([driver.read_joints()])
    still_since: float | None = None
    measured_this_stop = False
    with writer:
        while driver.now() < t_end:
            driver.sleep(poll)
            cur = driver.read_joints()
            while len(history) > 1 and cur.stamp - history[1].stamp >= lag:
                history.popleft()
            ref = history[0]
            dt = max(cur.stamp - ref.stamp, 1e-9)
            speed = float(np.max(np.abs(cur.positions - ref.positions))) / dt
            history.append(cur)
            state.current = _model_order(driver, model, cur.positions)
            if speed > still_speed:
                still_since, measured_this_stop, state.moving = None, False, True
            else:
                still_since = cur.stamp if still_since is None else still_since
                state.moving = False
                if not measured_this_stop and cur.stamp - still_since >= settle:
                    measured_this_stop = True
                    q = state.current
                    if state.logged and np.min(np.max(np.abs(np.array(state.logged) - q),
                                                      axis=1)) < min_separation:
                        state.skipped_near += 1
                    else:
                        q, stamp, frame, res = measure(driver, model, finder, state, t_index)
                        _sample(writer, q, stamp, frame, res, f"passive; {frame.source}")
                        state.logged.append(q)
                        state.done += 1
                        state.last = res
                        if res.valid:
                            state.valid += 1
                            state.errors.append(float(np.linalg.norm(
                                res.center - model.predict(q[None], target=t_index).points[0])))
            if on_poll is not None:
                on_poll(state)
    return state
