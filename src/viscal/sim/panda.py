"""The simulated Franka Panda with a ChArUco board (``viscal demo --target board``, the web
UI's board robot): its URDF files (shipped in ``viscal/data/panda/``), and per setup the
URDF, the camera (width px, height px, focal length px) and the camera-to-board working
distances (m); the board (m). Here, in the simulator, so that the demo and the simulated
board robot share it without one importing the other."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SETUPS = {
    "eye-in-hand": ("panda_eye_in_hand.urdf", (640, 480, 500.0), (0.35, 0.9)),
    "eye-to-hand": ("panda_eye_to_hand.urdf", (800, 600, 700.0), (0.5, 1.2)),
}
BOARD = dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03, dictionary="DICT_4X4_50")


def panda_urdf(name: str) -> Path:
    """The shipped Panda URDF file ``name`` (``viscal/data/panda/``)."""
    return Path(str(resources.files("viscal") / "data" / "panda" / name))
