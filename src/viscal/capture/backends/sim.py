"""The ``sim:<robot>`` backend: the in-process simulated robot (:class:`~viscal.sim.robot.SimRobot`)."""

from __future__ import annotations


def open_robot(robot: str, seed: int = 0, day: int = 0, **options):
    """``SimRobot(robot, seed, day, **options)``: ``robot`` a built-in name or model file."""
    from viscal.sim.robot import SimRobot

    return SimRobot(robot, seed=seed, day=day, **options)
