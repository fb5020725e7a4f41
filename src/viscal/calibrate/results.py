"""What a calibration is asked (:class:`Options`) and what it answers
(:class:`CalibrationResult`, one :class:`ParameterEstimate` per parameter): the plain data
that the engine (:mod:`viscal.calibrate.engine`) fills in and reports, JSON and the history
read. SI units throughout."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from viscal.errors import CalibrationError
from viscal.kinematics.model import RobotModel

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
SOLVERS = ("lm", "trf", "nelder-mead")
PRIOR_DECIDED = 0.5  # prior's share of the posterior variance above which the prior decided


@dataclass
class Options:
    """Solver settings.

    ``priors``: maximum a posteriori with the prior standard deviations of
    :mod:`viscal.calibrate.priors` (``prior_files``: extra ``--priors`` YAML files;
    ``prior_sigma``: a (P,) array that replaces them all). Without priors, a parameter the
    data determine worse than ``prior_sigma_angle`` (rad) / ``prior_sigma_length`` (m) is
    held at its prior value. ``noise_guess`` (m) is the measurement noise assumed for the
    first fit, before the data give theirs. ``folds``: the k of the cross-validation that
    predicts the held-out error (0: none); ``choose``: complete mode picks its parameter
    set by that prediction, ``choose_by`` the rule (:func:`viscal.calibrate.choose._climbs`:
    'both' or the more conservative 'regions')."""

    solver: str = "lm"
    loss: str = "linear"
    reject: bool = True
    reject_k: float = 8.0
    max_reject_fraction: float = 0.3
    priors: bool = True
    prior_files: tuple[str, ...] = ()
    prior_sigma: np.ndarray | None = None
    prior_sigma_angle: float = math.radians(10.0)
    prior_sigma_length: float = 0.05
    noise_guess: float = 0.01
    folds: int = 3
    choose: bool = True
    choose_by: str = "both"
    max_nfev: int | None = None
    nm_restarts: int = 3
    nm_maxfev: int = 20000
    seed: int = 0
    rotation_weight: float | None = None  # m per rad for pose measurements; None = from the data
    weights: str = "auto"  # viscal.calibrate.weighting: auto | covariance | covariance+floor | floor | none

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise CalibrationError(f"unknown solver {self.solver!r} ({', '.join(SOLVERS)})")
        if self.loss not in LOSSES:
            raise CalibrationError(f"unknown loss {self.loss!r} ({', '.join(LOSSES)})")
        if not self.reject_k > 0:
            raise CalibrationError(f"the outlier threshold must be positive, got {self.reject_k}")
        if not 0 <= self.max_reject_fraction < 1:
            raise CalibrationError("max_reject_fraction must be in [0, 1)")
        if self.solver == "nelder-mead" and self.loss != "linear":
            raise CalibrationError("the Nelder-Mead reference solver minimises the sum of "
                                   "distances; it takes no robust loss")
        if self.choose_by not in ("both", "regions"):
            raise CalibrationError(f"choose_by must be 'both' or 'regions', not {self.choose_by!r}")
        from viscal.calibrate.noisemodel import WEIGHTS
        if self.weights not in WEIGHTS:
            raise CalibrationError(f"unknown weighting {self.weights!r} ({', '.join(WEIGHTS)})")
        if self.folds < 0 or self.folds == 1:
            raise CalibrationError(f"folds must be 0 (none) or at least 2, got {self.folds}")


@dataclass
class ParameterEstimate:
    """One parameter after calibration (SI units). ``sigma`` is NaN unless estimated;
    ``status``: 'free', 'tied' (follows ``tied_to``), 'held' (selected but not
    determinable: held at prior) or 'fixed' (not selected). ``prior_sigma`` is its prior
    standard deviation (inf: none) and ``prior_share`` the prior's share of its posterior
    variance (0: the data decided, 1: the prior alone)."""

    name: str
    value: float
    prior: float
    sigma: float
    status: str
    kind: str
    group: str
    tied_to: str | None = None
    prior_sigma: float = math.inf
    prior_share: float = 0.0

    @property
    def free(self) -> bool:
        return self.status in ("free", "tied")


@dataclass
class CalibrationResult:
    """Everything a calibration found, for printing, JSON and reports."""

    mode: str
    model: RobotModel
    initial: RobotModel
    parameters: list[ParameterEstimate]
    unidentifiable: list[tuple[str, str]]
    rejected: list[tuple[int, str]]
    inliers: np.ndarray
    observability: dict[str, float]
    correlated: list[tuple[str, str, float]]
    before: dict
    after: dict
    after_inliers: dict
    distances_before: np.ndarray
    distances_after: np.ndarray
    solver: str
    loss: str
    nfev: int
    seconds: float
    message: str = ""
    sample_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    rotation: dict | None = None  # pose measurements: angle errors (rad) before / after
    noise: float = math.nan  # m: measurement noise the fit estimated (per residual component)
    priors: bool = True
    predicted: dict | None = None  # cross-validated held-out error (see crossval)
    levels: list[dict] = field(default_factory=list)  # complete mode: the sets it chose among
    sessions: dict | None = None  # per-session mounts: label -> {name: value}
    # (names, matrix): the posterior correlation of the free (estimated) parameters
    correlation: tuple[list[str], np.ndarray] | None = None
    # posterior covariance (F, F) of the free parameters, SI units, in the order of
    # ``covariance_names`` (session copies are named ``name@label``); for the history store
    covariance: np.ndarray | None = None
    covariance_names: list[str] = field(default_factory=list)
    # the weighting used, the noise floor estimated, each candidate's predicted held-out
    # error (viscal.calibrate.weighting.choose)
    noise_model: dict | None = None
    closed_form: object | None = None  # the closed-form hand-eye answer (closedform.ClosedForm)
    board_scale: dict | None = None  # pose targets: the scale the data give (calibrate.boardscale)

    @property
    def n_free(self) -> int:
        return sum(p.status == "free" for p in self.parameters)

    @property
    def prior_decided(self) -> list[ParameterEstimate]:
        """Free parameters whose estimate the prior, not the data, decided."""
        return [p for p in self.parameters if p.status == "free" and p.prior_share > PRIOR_DECIDED]
