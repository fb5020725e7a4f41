"""The ``ros2:<ROBOT.yaml>`` backend: a robot over ROS 2's own wire protocol (DDS/RTPS)
through the ``cyclonedds`` package (extra ``viscal[ros2]``), no ROS install needed.

* :mod:`.msgs` -- the ROS 2 message types as IDL structs with ROS 2's type names;
* :mod:`.config` -- the ROBOT.yaml (topics, joint names, limits, speed, settle test,
  timeouts);
* :mod:`.driver` -- the :class:`~viscal.capture.driver.RobotDriver` over DDS;
* :mod:`.simnode` -- the simulator as a ROS 2 robot (``viscal sim ros2``).
"""

from __future__ import annotations

from viscal.errors import RobotError


def require_cyclonedds() -> None:
    """RobotError naming the extra when the ``cyclonedds`` package is missing."""
    try:
        import cyclonedds  # noqa: F401
        import cyclonedds.domain  # noqa: F401
    except ImportError as exc:
        raise RobotError("the ros2 backend needs the 'cyclonedds' package: "
                         f"pip install 'viscal[ros2]' ({exc})") from None


def open_robot(path: str, seed: int = 0, day: int = 0, fail_after_frames=None,
               ideal_head: bool = False, **options):
    """A :class:`~.driver.Ros2Robot` for the ROBOT.yaml at ``path``; the simulator's
    options (``seed``, ``day``, ``fail_after_frames``) belong to ``viscal sim ros2``."""
    if seed or day or fail_after_frames is not None or ideal_head:
        raise RobotError("--sim-seed, --day, --ideal-head and --sim-fail-after are options of "
                         "the simulator; "
                         "give them to `viscal sim ros2`, not to a ros2: robot")
    from viscal.capture.backends.ros2.config import read_robot_config

    cfg = read_robot_config(path)
    require_cyclonedds()
    from viscal.capture.backends.ros2.driver import Ros2Robot

    return Ros2Robot(cfg, **options)
