"""The camera-to-joints time offset: the one parameter of group ``time``, in every model.

A camera frame and the joint states it is paired with are stamped by different clocks
and pipelines. ``time.offset`` (s) is the time the image was exposed minus the stamp the
joint states were interpolated at; a sample in motion, with joint angles ``q`` (rad) and
velocities ``dq`` (rad/s) at its stamp, is predicted at

    q_seen = q + dq * offset

(first order). The neglected term is ``ddq * offset^2 / 2``: at a joint acceleration of
1 rad/s^2 and an offset of 0.1 s that is 5 mrad (about 5 mm at 1 m), comparable with the
measurement noise of a stereo head, so the model stays exact enough up to ~0.1 s for a
teleoperated arm and ~30 ms for one that accelerates at 10 rad/s^2. Its Jacobian is the
kinematics' joint Jacobian times ``dq`` (:meth:`viscal.kinematics.model.RobotModel.predict`);
with joint compliance the change of the gravity torques along ``dq * offset`` is neglected
too (second order in the compliance and the offset).

Samples without velocities (a still set, or a set with no ``dq_*`` columns) cannot see the
offset: the parameter is then held and named by the calibration
(:mod:`viscal.calibrate.timing`).
"""

from __future__ import annotations

from dataclasses import dataclass

from viscal.kinematics.elements import TIME

NAME = "time.offset"


@dataclass
class TimeOffset:
    """The camera-to-joints time offset ``offset`` (s): exposure time minus the stamp the
    joint states were taken at (positive: the image was exposed after its stamp)."""

    name: str = "time"
    offset: float = 0.0

    def fields(self) -> list[tuple[str, float, str]]:
        return [("offset", self.offset, TIME)]
