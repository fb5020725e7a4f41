"""The ``sim:<robot>`` backend: the in-process simulated robot (:class:`~viscal.sim.robot.SimRobot`),
or, for ``sim:panda-board`` / ``sim:panda-board-eye-to-hand``, the simulated board hand-eye
robot (:class:`~viscal.sim.boardrobot.SimBoardRobot`)."""

from __future__ import annotations


def open_robot(robot: str, seed: int = 0, day: int = 0, **options):
    """``SimRobot(robot, seed, day, **options)``: ``robot`` a built-in name or model file;
    a board robot's name gives ``SimBoardRobot(robot, seed)``."""
    from viscal.sim.boardrobot import ROBOTS

    if robot in ROBOTS:
        from viscal.sim.boardrobot import SimBoardRobot

        return SimBoardRobot(robot, seed=seed)
    from viscal.sim.robot import SimRobot

    return SimRobot(robot, seed=seed, day=day, **options)
