"""What a model file may say about its priors and ties, checked as data: a prior's standard
deviation (SI units, or inf for none), the parameters a name / glob / group designates, a
tie that cannot join the others. The model reader (:mod:`.modelfile`) and the engine's
:mod:`viscal.calibrate.priors` and :mod:`viscal.calibrate.selection` share them; the model
never imports the engine that turns its priors into residuals."""

from __future__ import annotations

import fnmatch
import math

from viscal.errors import CalibrationError
from viscal.kinematics.elements import Tie
from viscal.kinematics.model import RobotModel


def match(model: RobotModel, pattern: str) -> list[int]:
    """Indices of the parameters a name, glob or group name designates."""
    groups = {i.group for i in model.infos}
    if pattern in groups:
        return [k for k, i in enumerate(model.infos) if i.group == pattern]
    names = set(fnmatch.filter(model.names, pattern))
    return [k for k, n in enumerate(model.names) if n in names]


def check_sigma(value, where: str, path: str | None = None, line: int | None = None) -> float:
    """A prior standard deviation from a file: a positive number, or inf / None (no prior)."""
    if value is None:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"prior sigma must be a positive number (SI units) or .inf, "
                               f"got {value!r}", path=path, line=line, column=where)
    v = float(value)
    if not v > 0:  # also refuses NaN
        raise CalibrationError(f"prior sigma must be positive, got {value!r}", path=path,
                               line=line, column=where)
    return v


def check_patterns(model: RobotModel, overrides: dict, path: str | None = None,
                   lines: dict[str, int] | None = None) -> None:
    """Every key of ``overrides`` (prior pattern -> sigma) designates a parameter of
    ``model``; CalibrationError naming the first that does not (a typo must not silently
    leave the default)."""
    for pattern in overrides:
        if not match(model, pattern):
            raise CalibrationError(f"prior {pattern!r} matches no parameter of model "
                                   f"{model.name!r} (a name, a glob such as 'arm_*.offset', "
                                   "or a group)", path=path, line=(lines or {}).get(pattern),
                                   column=pattern)


def tie_problem(ties: list[Tie], i: int) -> str | None:
    """Why ``ties[i]`` cannot join the others, or None: a parameter tied to itself, a
    follower tied twice, or a leader that is itself a follower (a chain or a cycle of
    ties: tie every follower to one leader instead)."""
    t = ties[i]
    if t.follower == t.leader:
        return f"tie {t.follower} = {t.factor:g} * {t.leader} ties a parameter to itself"
    for j, u in enumerate(ties):
        if j == i:
            continue
        if u.follower == t.follower and j < i:
            return f"{t.follower!r} is tied twice (to {u.leader!r} and {t.leader!r})"
        if u.follower == t.leader:
            kind = "a cycle" if u.leader == t.follower else "a chain"
            return (f"tie {t.follower} = {t.factor:g} * {t.leader}: its leader is itself tied "
                    f"to {u.leader!r} ({kind} of ties); tie every follower to one leader")
    return None
