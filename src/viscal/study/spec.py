"""What a measurement study runs: its settings and its tasks (one simulated calibration each)."""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field

from viscal.errors import CalibrationError
from viscal.plan.design import criterion_name

MODES = ("daily", "full", "complete")
STRATEGIES = ("random", "planned", "staged", "staged-random")
# settings a task's result depends on besides its own coordinates: a results folder holds
# one value of each (the lists -- modes, ns, noises, strategies, reps -- may grow on resume)
FIXED = ("robot", "seed", "n_candidates", "n_test", "criterion", "draws", "seen", "view")
# what a folder written before a setting existed used
LEGACY = {"draws": 1, "seen": "all", "view": "full"}
SEEN = ("camera", "all")
VIEWS = ("full", "central")


@dataclass(frozen=True)
class Task:
    """One trial: calibrate ``mode`` on ``n`` configurations chosen by ``strategy`` at noise
    ``noise`` (m per axis), repetition ``rep`` (the simulated robot and candidate pool), once
    per measurement-noise draw (``draws``: the errors are averaged over them). ``seen``:
    ``camera`` measures only the configurations where the simulated camera sees the ball on
    the true robot, ``all`` every one (an idealisation); ``view``: the candidates' field of
    view, ``full`` (the planner's default) or ``central`` (the capture generator's)."""

    mode: str
    noise: float
    strategy: str
    n: int
    rep: int
    robot: str = "robonaut-a"
    seed: int = 0
    n_candidates: int = 5000
    n_test: int = 200
    criterion: str = "D"
    draws: int = 1
    seen: str = "camera"
    view: str = "full"

    @property
    def key(self) -> str:
        return f"{self.mode}|{self.noise:g}|{self.strategy}|{self.n}|{self.rep}"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class StudySpec:
    """A Monte-Carlo measurement study (SI units)."""

    robot: str = "robonaut-a"
    modes: tuple[str, ...] = MODES
    ns: tuple[int, ...] = (10, 15, 20, 30, 45, 65, 100, 150, 200)
    noises: tuple[float, ...] = (0.01,)
    strategies: tuple[str, ...] = ("random", "planned", "staged")
    reps: int = 10
    seed: int = 0
    n_candidates: int = 5000
    n_test: int = 200
    criterion: str = "D"
    draws: int = 1
    seen: str = "camera"
    view: str = "full"
    accuracies: tuple[float, ...] = field(default=(0.03, 0.02, 0.01, 0.007, 0.005))

    def __post_init__(self):
        self.modes = tuple(self.modes)
        self.ns = tuple(sorted(set(int(n) for n in self.ns)))
        self.noises = tuple(float(s) for s in self.noises)
        self.strategies = tuple(self.strategies)
        self.accuracies = tuple(float(a) for a in self.accuracies)
        self.criterion = criterion_name(self.criterion)
        for m in self.modes:
            if m not in MODES:
                raise CalibrationError(f"unknown study mode {m!r} ({', '.join(MODES)})")
        for s in self.strategies:
            if s not in STRATEGIES:
                raise CalibrationError(f"unknown strategy {s!r} ({', '.join(STRATEGIES)})")
        if not self.ns or min(self.ns) < 1:
            raise CalibrationError("the numbers of configurations must be positive integers")
        if max(self.ns) > self.n_candidates:
            raise CalibrationError(f"{max(self.ns)} configurations exceed the "
                                   f"{self.n_candidates} candidates")
        if not self.noises or min(self.noises) <= 0 or max(self.noises) >= 1.0:
            raise CalibrationError(f"noise levels must be positive lengths in m per axis, below "
                                   f"1 m (got {', '.join(f'{s:g}' for s in self.noises)}; "
                                   "centimetres or millimetres?)")
        if self.seen not in SEEN:
            raise CalibrationError(f"unknown --seen {self.seen!r} ({', '.join(SEEN)})")
        if self.view not in VIEWS:
            raise CalibrationError(f"unknown --view {self.view!r} ({', '.join(VIEWS)})")
        if self.reps < 1 or self.n_test < 1 or self.draws < 1:
            raise CalibrationError("--reps, --test and --draws must be at least 1")

    def tasks(self) -> list[Task]:
        settings = {k: getattr(self, k) for k in FIXED}  # a task's fields besides its coordinates
        return [Task(mode, noise, strategy, n, rep, **settings)
                for rep, mode, noise, strategy, n in itertools.product(
                    range(self.reps), self.modes, self.noises, self.strategies, self.ns)]

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "StudySpec":
        known = set(cls.__dataclass_fields__)
        return cls(**{**LEGACY, **{k: v for k, v in d.items() if k in known}})
