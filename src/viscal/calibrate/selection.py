"""Which parameters a calibration estimates: free names, tied names, and the modes.

One code path serves every calibration: a :class:`Selection` maps a vector ``x`` of free
("leader") values to the model's full parameter vector, ``p = base + M x`` where ``M``
(P, F) has a 1 at each leader and ``factor`` at each follower tied to it
(``follower = factor * leader``, the paper's symmetric pairs).

Modes:

* ``daily``    -- the joint-angle offsets (group ``offsets``), the paper's II-B;
* ``full``     -- offsets plus every DH length that is not zero and every DH angle that is
  not 0 or +-90 deg, with the model's designed ties (the paper's II-C); on URDF chains,
  offsets plus every origin correction and the target offset;
* ``complete`` -- every parameter: DH, base transforms, camera mounting, fixture offset;
  identifiability analysis then keeps those the data can determine;
* ``custom``   -- names the user frees: group names (``offsets``, ``geometry``, ``base``,
  ``camera``, ``target``, ``compliance``, ``vision``, ``time``) and glob patterns over names (``arm.*.theta``), minus ``fixed``
  patterns, with the user's ties.

The camera-to-joints time offset (group ``time``) is in none of the mode selections: the
engine adds it where the samples can see it (:mod:`viscal.calibrate.timing`).
"""

from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.elements import Tie, URDFJoint
from viscal.kinematics.model import RobotModel
from viscal.robots.checks import tie_problem  # noqa: F401  (a model file's ties, as data)

MODES = ("daily", "full", "complete", "custom")
GROUPS = ("offsets", "geometry", "base", "camera", "target", "compliance", "vision", "time")
# When parameters are confounded, the one earlier in this order is kept (estimated): the
# target's and the camera's mounting are unknown nuisances with a large prior uncertainty,
# joint offsets are small encoder errors, so a joint offset that acts exactly like a
# rotation of the target (or camera) mounting is the one held at its prior.
# The camera's measurement strain (vision) comes before the geometry: an isotropic scale of
# the measurements is also every length scaled, and a camera a fraction of a percent off in
# focal length is likelier than every link made too long by the same fraction.
PRIORITY = {"target": 0, "camera": 1, "offsets": 2, "vision": 2.5, "geometry": 3,
            "compliance": 3.5, "base": 4, "time": 4.5}


@dataclass
class Selection:
    """Free (leader) parameter names and ties for one model; ``fixed``: the names the
    user held (``--fixed``), which the engine does not add back (the time offset,
    :mod:`viscal.calibrate.timing`)."""

    model: RobotModel
    free: list[str]
    ties: list[Tie] = field(default_factory=list)
    fixed: tuple[str, ...] = ()

    def __post_init__(self):
        idx = self.model.index
        self.free_index = np.array([idx[n] for n in self.free], dtype=int)
        m = np.zeros((self.model.n_params, len(self.free)))
        m[self.free_index, np.arange(len(self.free))] = 1.0
        col = {n: k for k, n in enumerate(self.free)}
        for t in self.ties:
            m[idx[t.follower], col[t.leader]] = t.factor
        self.matrix = m
        self._moving = m.any(axis=1)
        self.moving = np.flatnonzero(self._moving)  # indices of the parameters x moves

    def __len__(self) -> int:
        return len(self.free)

    def x_of(self, params: np.ndarray) -> np.ndarray:
        """Free values of a full parameter vector."""
        return params[self.free_index].copy()

    def expand(self, x: np.ndarray, base: np.ndarray) -> np.ndarray:
        """The full parameter vector with free values ``x``; tied followers follow."""
        p = base.copy()
        p[self._moving] = (self.matrix @ x)[self._moving]
        return p

    def restrict(self, keep: list[str]) -> "Selection":
        """The same selection with only the ``keep`` leaders free (ties of dropped leaders
        are dropped too: their followers stay at their current values)."""
        ks = set(keep)
        return Selection(self.model, [n for n in self.free if n in ks],
                         [t for t in self.ties if t.leader in ks])

    def priority(self) -> list[float]:
        """Rank of each free parameter when confounded ones compete (lower is kept): by
        group; within the target group the fixture's own offset first; within a group,
        URDF joints nearest the end of their chain (the camera or target link) first --
        a correction there moves the least of the rest of the robot, and never a link
        that merely hangs from an earlier joint (a gripper beside a flange camera)."""
        info = {i.name: i for i in self.model.infos}
        depth = {}
        for cname, spec in self.model.chains.items():
            n = len(spec.elements)
            for k, el in enumerate(spec.elements):
                if isinstance(el, URDFJoint):
                    depth[(cname, el.name)] = 0.4 * (k + 1) / (n + 1)
        return [PRIORITY.get(info[n].group, 9) + (0.0 if info[n].chain is None else
                                                  0.5 - depth.get((info[n].chain, info[n].element), 0.0))
                for n in self.free]


def _is_right_angle_or_zero(v: float, tol: float = np.radians(1.0)) -> bool:
    return abs(np.remainder(v + np.pi / 4, np.pi / 2) - np.pi / 4) < tol


def parse_tie(text: str, model: RobotModel) -> Tie:
    """``"arm.shoulder_pitch.a = -arm.shoulder_roll.a"`` or ``"b = 0.5*a"`` -> Tie."""
    m = re.fullmatch(r"\s*([\w.\-]+)\s*=\s*([+-]?\s*[0-9.eE+-]*)\s*\*?\s*([\w.\-]+)\s*", text)
    if not m:
        raise CalibrationError(f"cannot read tie {text!r}: write 'follower = [factor*]leader'")
    follower, factor_txt, leader = m.group(1), m.group(2).replace(" ", ""), m.group(3)
    factor = {"": 1.0, "+": 1.0, "-": -1.0}.get(factor_txt)
    if factor is None:
        try:
            factor = float(factor_txt)
        except ValueError:
            raise CalibrationError(f"cannot read the factor {factor_txt!r} of tie {text!r}") from None
    if not math.isfinite(factor) or factor == 0.0:
        raise CalibrationError(f"the factor of tie {text!r} must be finite and non-zero")
    for n in (follower, leader):
        if n not in model.index:
            raise CalibrationError(f"tie {text!r} names unknown parameter {n!r}")
    if follower == leader:
        raise CalibrationError(f"tie {text!r} ties {follower!r} to itself")
    return Tie(follower, leader, factor)


def check_ties(ties: list[Tie]) -> list[Tie]:
    """``ties`` if they form leader-follower pairs a :class:`Selection` can use, else a
    CalibrationError naming the first bad one (see :func:`tie_problem`)."""
    for i in range(len(ties)):
        problem = tie_problem(ties, i)
        if problem:
            raise CalibrationError(problem)
    return ties


def expand_patterns(model: RobotModel, patterns: list[str], freeing: bool = False) -> list[str]:
    """Parameter names matching group names or glob patterns, in model order; ``freeing``:
    a group the model cannot have (a pose-only robot's offsets) is refused with why."""
    chosen: set[str] = set()
    for pat in patterns:
        pat = pat.strip()
        if not pat:
            continue
        if pat in GROUPS:
            from viscal.robots.poses import refusal
            why = refusal(model, pat) if freeing else None
            if why is not None:
                raise CalibrationError(why)
            hits = [i.name for i in model.infos if i.group == pat]
        else:
            hits = fnmatch.filter(model.names, pat)
        if not hits:
            raise CalibrationError(f"{pat!r} matches no parameter of model {model.name!r} "
                                   f"(groups: {', '.join(GROUPS)}; or a glob such as 'arm.*.theta')")
        chosen.update(hits)
    return [n for n in model.names if n in chosen]


def select(model: RobotModel, mode: str, free: list[str] | None = None,
           fixed: list[str] | None = None, ties: list[str] | None = None) -> Selection:
    """The parameters a ``mode`` calibration estimates on ``model``."""
    if mode not in MODES:
        raise CalibrationError(f"unknown calibration mode {mode!r} ({', '.join(MODES)})")
    if mode != "custom" and (free or ties):
        raise CalibrationError(f"free parameters and ties are chosen by --mode {mode}; "
                               "give them with --mode custom")
    tie_list: list[Tie] = []
    from viscal.robots.poses import check_mode
    check_mode(model, mode)
    if mode == "daily":
        names = [i.name for i in model.infos if i.group == "offsets"]
    elif mode == "full":
        # designed zeros and right angles stay fixed; a calibrated model (--initial) whose
        # values moved a little off them (< 1 mm, < 1 deg) frees the same parameters
        names = []
        urdf = {e.name for c in model.chains.values() for e in c.elements if isinstance(e, URDFJoint)}
        for i, v in zip(model.infos, model.values):
            if i.group == "offsets":
                names.append(i.name)
            elif i.group == "time":
                continue  # added by the engine for samples in motion (calibrate.timing)
            elif i.element in urdf or (urdf and i.chain is None):
                # URDF chains: every origin correction and the target offset (the DH rule of
                # designed zeros and right angles has no meaning for origin corrections)
                names.append(i.name)
            elif i.group == "geometry" and i.field in ("d", "a") and abs(v) >= 1e-3:
                names.append(i.name)
            elif i.group == "geometry" and i.field in ("alpha", "beta") and not _is_right_angle_or_zero(v):
                names.append(i.name)
        tie_list = list(model.ties)
    elif mode == "complete":
        # every parameter but the time offset, which the engine adds (with a reason when
        # the samples cannot see it: viscal.calibrate.timing)
        names = [i.name for i in model.infos if i.group != "time"]
        tie_list = []
    else:
        if not free:
            raise CalibrationError("custom mode needs the parameters to free (--free GROUP,PATTERN,...)")
        names = expand_patterns(model, free, freeing=True)
        tie_list = check_ties([parse_tie(t, model) for t in (ties or [])])
    drop: set[str] = set()
    if fixed:
        drop = set(expand_patterns(model, fixed))
        names = [n for n in names if n not in drop]
    chosen = set(names)
    tie_list = [t for t in tie_list if t.leader in chosen and t.follower in chosen]
    followers = {t.follower for t in tie_list}
    leaders = [n for n in names if n not in followers]
    if not leaders:
        raise CalibrationError(f"mode {mode!r} leaves no parameter of model {model.name!r} free")
    return Selection(model, leaders, tie_list, fixed=tuple(n for n in model.names if n in drop))


def read_selection_file(path: str) -> dict[str, list[str]]:
    """A custom selection from YAML: ``free``, ``fixed`` (groups or glob patterns) and
    ``ties`` (``"follower = [factor*]leader"``) lists, each optional."""
    from viscal.yamlfile import read_yaml

    doc = read_yaml(path, CalibrationError, "parameter file")
    data = doc.data
    if not isinstance(data, dict):
        raise CalibrationError("a parameter file is a mapping with free, fixed and ties lists",
                               path=path, line=doc.line(()))
    unknown = sorted(set(data) - {"free", "fixed", "ties"})
    if unknown:
        raise doc.error((unknown[0],), f"unknown key {unknown[0]!r} (free, fixed, ties)")
    out = {}
    for key in ("free", "fixed", "ties"):
        val = data.get(key, [])
        if val is None:
            val = []
        if not isinstance(val, list):
            raise doc.error((key,), f"{key!r} must be a list of strings, got {val!r}")
        for i, v in enumerate(val):
            if not isinstance(v, str):
                raise doc.error((key, i), f"{key!r} must be a list of strings, got {v!r}")
        out[key] = val
    return out
