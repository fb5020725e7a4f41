"""Planning calibration poses: candidates -> identifiable parameters -> optimal design -> order.

``plan(model, mode, n)``:

1. draws ``n_candidates`` usable configurations (:mod:`viscal.plan.candidates`);
2. computes every candidate's identification Jacobian block for the ``mode``'s free
   parameters (ties applied, as the engine does) at the model's values, and keeps the
   parameters the whole candidate pool can identify (:func:`viscal.calibrate.identify.identifiable`,
   the engine's priority order) -- the others are held and listed;
3. picks ``n`` configurations greedily and improves them by DETMAX for the criterion
   (:mod:`viscal.plan.design`);
4. orders them for short motion (:mod:`viscal.plan.order`);
5. bounds what any plan could achieve (:class:`Limits`: the plan's efficiency against the
   optimal approximate design, the smallest error any ``n`` candidates can give, and how
   many times fewer configurations than random ones a plan can need at most);
6. predicts what a calibration on them will achieve at measurement noise ``noise`` (m per
   axis): the parameters' standard deviations ``sigma (J^T J)^-1`` at the model's values,
   the RMS error of the calibrated model against the truth over the candidate pool (taken
   as the workspace the robot will be used in), ``sqrt(mean_t trace(J_t C J_t^T))``, the
   expected held-out mean distance (noise included) and, for comparison, the same for
   ``n`` configurations drawn at random from the same candidates. The prediction is
   linear (first order at the model's values) and ignores errors the mode does not model.

Several arms (``model.fixtures``): candidates are drawn for every target (``n_candidates``
each, the other arms parked), each candidate's block is its own target's prediction
Jacobian, and the design criterion is of the information of all targets together -- the
shared neck and camera parameters are determined by every arm's samples, so the design
splits the ``n`` configurations between the arms as the criterion prefers (reported as
``Plan.targets``); each target's configurations are ordered as one path (an arm is
collected at a time). ``PlanOptions.targets`` restricts the plan to some targets.

Units: m, rad.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from viscal.calibrate import identify
from viscal.calibrate.selection import Selection, select
from viscal.errors import CalibrationError
from viscal.kinematics.elements import ANGLE
from viscal.kinematics.model import RobotModel
from viscal.plan import design
from viscal.plan.candidates import CandidateSet, Workspace, generate, park
from viscal.plan.order import order_path, path_cost

# mean distance of an isotropic 3-D Gaussian error over its RMS: sqrt(8/pi)/sqrt(3)
MEAN_OVER_RMS = math.sqrt(8.0 / (3.0 * math.pi))


@dataclass
class PlanOptions:
    """Planner settings (SI units)."""

    criterion: str = "D"
    n_candidates: int = 5000
    seed: int = 0
    noise: float = 0.01
    max_excursion: int = 3
    order: bool = True
    speeds: tuple[float, ...] | None = None
    workspace: Workspace = field(default_factory=Workspace)
    bound: bool = True   # compute the best approximate designs (efficiency, error floor)
    targets: tuple[int, ...] | None = None  # target indices to plan for (None: every target)

    def __post_init__(self):
        self.criterion = design.criterion_name(self.criterion)
        if self.noise <= 0 or not math.isfinite(self.noise):
            raise CalibrationError(f"measurement noise must be a positive length in m, got {self.noise}")


@dataclass
class Blocks:
    """Identification Jacobian blocks of candidates for the identifiable free leaders."""

    selection: Selection           # restricted to the identifiable leaders
    blocks: np.ndarray             # (C, 3, F) unscaled, SI
    scale: np.ndarray              # (F,) column scale (RMS column norm over the candidates)
    held: dict[str, str]           # not identifiable from the pool: name -> reason


def jacobian_blocks(model: RobotModel, sel: Selection, q: np.ndarray,
                    target: np.ndarray | None = None) -> np.ndarray:
    """(N, 3, F) derivatives of the eye-frame fixture centre (of each configuration's
    target, ``target`` (N,) indices) w.r.t. the selection's leaders."""
    pred = model.predict(q, jacobian=True, wrt=sel.moving, target=target)
    return pred.d_params @ sel.matrix[sel.moving]


def identifiable_blocks(model: RobotModel, sel: Selection, q: np.ndarray,
                        target: np.ndarray | None = None) -> Blocks:
    jac = jacobian_blocks(model, sel, q, target)
    kept, dep = identify.identifiable(jac.reshape(-1, len(sel)), sel.free, sel.priority())
    held = {d.name: d.reason() for d in dep}
    cur = sel.restrict([sel.free[k] for k in kept])
    for t in sel.ties:
        if t.leader in held:
            held[t.follower] = f"tied to {t.leader}, which is not identifiable"
    b = jac[:, :, kept]
    scale = np.sqrt(np.mean(np.sum(b ** 2, axis=1), axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    return Blocks(cur, b, scale, held)


@dataclass
class Prediction:
    """Predicted calibration quality of a set of configurations (SI units)."""

    sigma: dict[str, float]
    rms_error: float          # calibrated model vs truth, RMS over the reference configurations
    heldout_mean: float       # expected held-out mean distance, measurement noise included
    noise: float
    rms_by_target: dict[int, float] = field(default_factory=dict)  # several targets: each one's


def predict(blocks_set: np.ndarray, blocks_ref: np.ndarray, sel: Selection,
            noise: float, ref_target: np.ndarray | None = None) -> Prediction:
    """Linear prediction of a calibration on configurations with blocks ``blocks_set``;
    with ``ref_target`` (the reference configurations' target indices) also each target's
    RMS error against the truth over its own reference configurations."""
    f = blocks_set.shape[-1]
    m = design.information(blocks_set)
    s = np.linalg.svd(m, compute_uv=False)
    if s.size == 0 or s[-1] <= s[0] * 1e-13:
        nan = float("nan")
        by = {} if ref_target is None else {int(k): nan for k in np.unique(ref_target)}
        return Prediction({n: nan for n in sel.free}, nan, nan, noise, by)
    cov = noise ** 2 * np.linalg.inv(m)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    sigma = {n: float(v) for n, v in zip(sel.free, sd)}
    for t in sel.ties:
        sigma[t.follower] = abs(t.factor) * sigma[t.leader]
    jc = blocks_ref.reshape(-1, f) @ cov
    e2 = np.sum(jc.reshape(blocks_ref.shape) * blocks_ref, axis=(1, 2))
    rms = float(np.sqrt(np.mean(e2)))
    heldout = MEAN_OVER_RMS * math.sqrt(3 * noise ** 2 + rms ** 2)
    by = {} if ref_target is None else {int(k): float(np.sqrt(np.mean(e2[ref_target == k])))
                                        for k in np.unique(ref_target)}
    return Prediction(sigma, rms, heldout, noise, by)


@dataclass
class Limits:
    """What no plan of ``n`` configurations from these candidates can beat (linear theory,
    from the optimal approximate designs of :func:`viscal.plan.design.approximate`):

    * ``efficiency`` -- the share (0..1] of the best possible criterion value this plan
      reaches (D: ``(det M / det M_opt)^(1/F)``; I: ``phi_opt / phi``); None for O3/O5;
    * ``best_rms_error`` -- the smallest RMS error against the truth over the candidates
      that any n of them can give at the plan's noise (m), ``sigma sqrt(phi_I* / n)``;
    * ``ceiling`` -- ``F / phi_I*``: for large n, random configurations from the same
      candidates need at most this many times as many configurations as the best plan for
      the same error (their information is ``n W``, ``phi = F``); at small n random sets
      lose more (the inverse of a random information matrix is inflated by roughly
      ``3n / (3n - F - 1)``), so the attainable ratio is about ``ceiling + (F + 1) / 3n``.
    """

    efficiency: float | None
    best_rms_error: float
    ceiling: float
    ceiling_at_n: float


def limits(scaled: np.ndarray, chosen: list[int], criterion: str, noise: float) -> Limits:
    """:class:`Limits` of the design ``chosen`` from column-scaled candidate blocks."""
    n, f = len(chosen), scaled.shape[-1]
    m = design.information(scaled[chosen])
    w = design.information(scaled) / len(scaled)
    ia = design.approximate(scaled, "I")
    if criterion == "I":
        eff = ia.efficiency(m, n, w)
    elif criterion == "D":
        eff = design.approximate(scaled, "D").efficiency(m, n)
    else:
        eff = None
    if ia.bound <= 0:  # the iteration stopped before its certificate meant anything
        return Limits(eff, 0.0, math.inf, math.inf)
    return Limits(eff, noise * math.sqrt(ia.bound / n), f / ia.bound,
                  f / ia.bound + (f + 1) / (3 * n))


@dataclass
class Plan:
    """A planned set of configurations and what it should achieve."""

    model: RobotModel
    mode: str
    q: np.ndarray                 # (n, J) rad, in visiting order (target by target)
    candidate_index: np.ndarray   # (n,) rows of candidates.q, in visiting order
    candidates: CandidateSet
    selection: Selection
    held: dict[str, str]
    result: design.DesignResult
    observability: dict[str, float]
    predicted: Prediction
    random_predicted: Prediction
    motion_selected: float
    motion_ordered: float
    seconds: dict[str, float]
    options: PlanOptions
    limits: Limits | None = None

    @property
    def targets(self) -> np.ndarray:
        """(n,) the target index each configuration measures (visiting order)."""
        return self.candidates.targets[self.candidate_index]

    def target_names(self) -> list[str]:
        """The fixture names of the targets this plan measures, in index order."""
        return [self.model.fixtures[k].name for k in np.unique(self.targets)]

    def meta(self) -> dict:
        """Metadata for the configuration file (plain YAML types, SI units)."""
        info = {i.name: i for i in self.model.infos}
        unit = {n: ("rad" if info[n].kind == ANGLE else "m") for n in self.predicted.sigma}
        o = self.options
        return {
            "robot": self.model.name,
            "planner": {"generator": "viscal plan", "mode": self.mode, "criterion": o.criterion,
                        "candidates": len(self.candidates), "drawn": int(self.candidates.drawn),
                        "rejected": {k: int(v) for k, v in self.candidates.rejected.items()},
                        "seed": int(o.seed), "max_excursion": int(o.max_excursion),
                        "exchanges": int(self.result.exchanges),
                        **({} if len(self.model.fixtures) == 1 else {
                            "configurations_by_target": {
                                self.model.fixtures[k].name: int(np.sum(self.targets == k))
                                for k in range(len(self.model.fixtures))}}),
                        "seconds": {k: round(float(v), 4) for k, v in self.seconds.items()}},
            "criterion": {"name": o.criterion, "greedy": float(self.result.greedy_value),
                          "final": float(self.result.value),
                          "efficiency": (None if self.limits is None or self.limits.efficiency is None
                                         else float(self.limits.efficiency))},
            "observability": {k: float(v) for k, v in self.observability.items()},
            "predicted": {
                "noise": float(o.noise),
                "rms_error_vs_truth": float(self.predicted.rms_error),
                "heldout_mean_distance": float(self.predicted.heldout_mean),
                "random_rms_error_vs_truth": float(self.random_predicted.rms_error),
                "random_heldout_mean_distance": float(self.random_predicted.heldout_mean),
                **({} if len(self.model.fixtures) == 1 else {
                    "rms_error_vs_truth_by_target": {
                        self.model.fixtures[k].name: float(v)
                        for k, v in self.predicted.rms_by_target.items()}}),
                **({} if self.limits is None else {
                    "best_possible_rms_error_vs_truth": float(self.limits.best_rms_error),
                    "random_ratio_ceiling": float(self.limits.ceiling),
                    "random_ratio_ceiling_at_n": float(self.limits.ceiling_at_n)}),
                "sigma": {n: float(v) for n, v in self.predicted.sigma.items()},
                "sigma_units": unit,
                "held": dict(self.held),
                "note": "linear prediction at the model's values; lengths m, angles rad; "
                        "errors over the candidate pool",
            },
            "motion": {"metric": "sum of max_j |dq_j| / v_j (s; v = 1 rad/s unless given)",
                       "as_selected": float(self.motion_selected),
                       "ordered": float(self.motion_ordered)},
            "workspace": {"margin": o.workspace.margin,
                          "max_facing": o.workspace.max_facing,
                          "z_range": [o.workspace.view.z_min, o.workspace.view.z_max],
                          "half_fov": [o.workspace.view.half_fov_x, o.workspace.view.half_fov_y],
                          "link_radius": o.workspace.link_radius,
                          "clearance": o.workspace.clearance},
        }


def _home(model: RobotModel, home: np.ndarray, target: int, several: bool) -> np.ndarray:
    """Where a target's run starts: ``home`` with the other arms parked (several arms)."""
    return park(model, home[None], int(target))[0] if several else home


def _motion(model: RobotModel, q: np.ndarray, target: np.ndarray, home: np.ndarray, speeds,
            several: bool) -> float:
    """Motion of visiting ``q`` in order, each target's run starting from its home."""
    return float(sum(path_cost(q[target == k], np.arange(int(np.sum(target == k))),
                               _home(model, home, k, several), speeds)
                     for k in np.unique(target)))


def plan(model: RobotModel, mode: str, n: int, options: PlanOptions | None = None,
         candidates: CandidateSet | None = None, selection: Selection | None = None,
         blocks: Blocks | None = None, given: np.ndarray | None = None,
         given_targets: np.ndarray | None = None) -> Plan:
    """Plan ``n`` configurations for a ``mode`` calibration of ``model``. ``candidates``
    and their ``blocks`` (:func:`identifiable_blocks`) may be given to reuse them.
    ``given`` (G, J) rad: configurations already measured (a first calibration set); the
    plan adds ``n`` to them, and the prediction is for all G + n together (no limits are
    computed then: they bound designs of n configurations alone); ``given_targets`` (G,)
    their target indices (default the primary)."""
    o = options or PlanOptions()
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    rng = np.random.default_rng([o.seed, 0x91A4])
    if candidates is None:
        wanted = range(len(model.fixtures)) if o.targets is None else o.targets
        parts = [generate(model, o.n_candidates, rng, o.workspace, target=int(k)) for k in wanted]
        candidates = parts[0] if len(parts) == 1 else CandidateSet.join(parts)
    times["candidates"] = time.perf_counter() - t0
    t = time.perf_counter()
    sel = selection or select(model, mode)
    several = candidates.target is not None
    ctarget = candidates.target
    bl = blocks if blocks is not None else identifiable_blocks(model, sel, candidates.q, ctarget)
    f = len(bl.selection)
    if f == 0:
        raise CalibrationError(f"no parameter of a {mode} calibration is identifiable from "
                               "these candidates")
    n_given = 0 if given is None else len(given)
    need = math.ceil(f / 3) - n_given
    if n < max(need, 1):
        raise CalibrationError(f"-n {n}: a {mode} calibration of {f} identifiable parameters "
                               f"needs at least {math.ceil(f / 3)} configurations (3 equations "
                               f"each)" + (f", {n_given} given" if n_given else ""))
    if n > len(candidates):
        raise CalibrationError(f"-n {n} is more than the {len(candidates)} candidates")
    scaled = bl.blocks / bl.scale
    given_blocks = np.zeros((0, 3, f))
    base = None
    if n_given:
        given_blocks = jacobian_blocks(model, bl.selection, model.check_joints(given),
                                       given_targets)
        base = design.information(given_blocks / bl.scale)
    times["jacobian"] = time.perf_counter() - t
    t = time.perf_counter()
    start = design.greedy(scaled, n, base=base)
    times["greedy"] = time.perf_counter() - t
    t = time.perf_counter()
    res = design.detmax(scaled, start, o.criterion, max_excursion=o.max_excursion, base=base)
    times["exchange"] = time.perf_counter() - t
    lim = None
    if o.bound and not n_given:
        t = time.perf_counter()
        lim = limits(scaled, res.chosen, o.criterion, o.noise)
        times["bound"] = time.perf_counter() - t
    t = time.perf_counter()
    chosen = np.array(res.chosen, dtype=int)
    speeds = None if o.speeds is None else np.asarray(o.speeds, float)
    home = model.joint_limits.mean(axis=1)
    if several:  # one path per target (an arm at a time), targets in index order
        chosen = chosen[np.argsort(ctarget[chosen], kind="stable")]
    q_sel = candidates.q[chosen]
    moved_sel = _motion(model, q_sel, candidates.targets[chosen], home, speeds, several)
    if o.order:
        tc = candidates.targets[chosen]
        for k in np.unique(tc):
            idx = np.flatnonzero(tc == k)
            chosen[idx] = chosen[idx][order_path(q_sel[idx], _home(model, home, k, several),
                                                 speeds)]
    q = candidates.q[chosen]
    moved = _motion(model, q, candidates.targets[chosen], home, speeds, several)
    times["order"] = time.perf_counter() - t
    mine = np.concatenate([given_blocks, bl.blocks[chosen]])
    obs = identify.observability(mine.reshape(-1, f))
    pred = predict(mine, bl.blocks, bl.selection, o.noise, ctarget)
    rnd = np.random.default_rng([o.seed, 0xA11]).choice(len(candidates), n, replace=False)
    rpred = predict(np.concatenate([given_blocks, bl.blocks[rnd]]), bl.blocks, bl.selection,
                    o.noise, ctarget)
    times["total"] = time.perf_counter() - t0
    return Plan(model=model, mode=mode, q=q, candidate_index=chosen, candidates=candidates,
                selection=bl.selection, held=bl.held, result=res, observability=obs,
                predicted=pred, random_predicted=rpred, motion_selected=moved_sel,
                motion_ordered=moved, seconds=times, options=o, limits=lim)
