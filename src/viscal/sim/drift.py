"""A simulated robot's kinematics changing over days: what the calibration history must
detect (docs/history.md).

* **Power cycles** re-draw every joint offset by the homing repeatability ``homing`` (rad,
  Gaussian per joint and day; a robot with absolute encoders repeats within a few
  thousandths of a degree, Robonaut's incremental ones by 1-4 deg: ``viscal.sim.truth.
  drift_offsets``).
* **Drifts**: parameters that move by a rate every day (a slipping encoder: rad/day; a
  creeping mount: m/day).
* **Jumps**: parameters that step by an amount from a day on (a camera knocked on day k:
  its mount angles).

Days may be fractional (``watch``: a day's time as the fraction of it that has passed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from viscal.kinematics.model import RobotModel


@dataclass
class Changes:
    """How the truth changes: ``homing`` rad per power cycle, ``rates`` {parameter: SI unit
    per day}, ``jumps`` [(day, parameter, step in SI units)]."""

    homing: float = 0.0
    rates: dict[str, float] = field(default_factory=dict)
    jumps: list[tuple[float, str, float]] = field(default_factory=list)

    def check(self, model: RobotModel) -> None:
        from viscal.errors import ModelError
        for name in [*self.rates, *(n for _, n, _ in self.jumps)]:
            if name not in model.index:
                raise ModelError(f"no parameter {name!r} in model {model.name!r} to drift or jump")


def truth_on(base: RobotModel, day: float, changes: Changes, seed: int = 0,
             power_cycle: int | None = None) -> RobotModel:
    """The true model on ``day`` from ``base`` (the as-built robot): the drifts and jumps
    so far plus the homing re-draw of power cycle ``power_cycle`` (default: the day's
    integer part; 0 = as built)."""
    changes.check(base)
    values = base.values.copy()
    cycle = int(np.floor(day)) if power_cycle is None else int(power_cycle)
    if changes.homing > 0 and cycle:
        rng = np.random.default_rng([seed, cycle, 0x40E])
        active = sorted({op.param for chain in (base.arm, base.head) for op in base.ops(chain)
                         if op.joint is not None and op.kind == "r"})
        values[active] += rng.normal(0.0, changes.homing, len(active))
    for name, rate in changes.rates.items():
        values[base.index[name]] += rate * day
    for start, name, step in changes.jumps:
        if day >= start:
            values[base.index[name]] += step
    return base.with_values(values, name=f"{base.name}, day {day:g}")
