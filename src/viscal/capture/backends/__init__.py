"""Robot backends: each turns a ``--robot`` spec into a
:class:`~viscal.capture.driver.RobotDriver`.

``open_robot(spec)`` dispatches on the spec's prefix: ``sim:<robot>`` (the in-process
simulator, :mod:`.sim`) or ``ros2:<ROBOT.yaml>`` (a live robot over ROS 2's DDS wire
protocol, :mod:`.ros2`). A backend module exposes ``open_robot(rest, **options)``.
"""

from __future__ import annotations

import importlib

from viscal.errors import RobotError

BACKENDS = {
    "sim": ("viscal.capture.backends.sim", "sim:<robot> (the simulator, e.g. sim:robonaut-a)"),
    "ros2": ("viscal.capture.backends.ros2", "ros2:<ROBOT.yaml> (a robot over ROS 2; "
                                             "viscal sim ros2 writes one)"),
}
HELP = ", ".join(text for _, text in BACKENDS.values())


def open_robot(spec: str, seed: int = 0, day: int = 0, **options):
    """A robot driver from a backend spec (see the module doc). ``seed``, ``day`` and
    ``fail_after_frames`` are simulator options; other backends ignore them when unset
    (None / 0)."""
    kind, _, rest = str(spec).partition(":")
    if kind not in BACKENDS or not rest:
        raise RobotError(f"unknown robot backend {spec!r}; available: {HELP}")
    module = importlib.import_module(BACKENDS[kind][0])
    return module.open_robot(rest, seed=seed, day=day, **options)
