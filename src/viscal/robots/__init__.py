"""Robot models: the built-in Robonaut units and model files.

``load_robot(spec)`` takes a built-in name (``robonaut-a``, ``robonaut-b``, optionally with
design variants joined by ``+``, e.g. ``robonaut-a+shoulder32.94+neck27.31``, or ``+both`` for
both arms) or the path of
a model file (YAML).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from viscal._lazy import lazy
from viscal.errors import ModelError

if TYPE_CHECKING:
    from viscal.kinematics.model import RobotModel

# imported on first use (numpy, YAML): `import viscal.robots.cli` stays light
__getattr__ = lazy(__name__, {"load_model": "modelfile", "save_model": "modelfile"})

BUILTIN = ("robonaut-a", "robonaut-b")

__all__ = ["BUILTIN", "load_robot", "load_model", "save_model", "load_robot_and_initial"]


def load_robot(spec: str) -> RobotModel:
    """A built-in model by name, or a model file by path."""
    from viscal.robots.modelfile import load_model
    from viscal.robots.robonaut import VARIANTS, robonaut

    base, *variants = spec.split("+")
    if base.lower() in BUILTIN:
        return robonaut(base[-1], tuple(variants))
    if Path(spec).suffix.lower() in (".yaml", ".yml") or Path(spec).exists():
        return load_model(spec)
    raise ModelError(f"unknown robot {spec!r}: use one of {', '.join(BUILTIN)} "
                     f"(variants: +{', +'.join(sorted([*VARIANTS, 'both']))}) or a model file (.yaml)")


def load_robot_and_initial(robot: str, initial: str | None) -> RobotModel:
    """The robot ``robot``, or -- given ``initial``, a model file such as a previous
    calibration -- that file, checked to have the same parameters as the robot."""
    from viscal.robots.modelfile import load_model

    model = load_robot(robot)
    if initial:
        init = load_model(initial)
        if init.names != model.names:
            raise ModelError(f"initial model {initial!r} does not have the parameters of "
                             f"robot {robot!r}", path=initial)
        model = init
    return model
