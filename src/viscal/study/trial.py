"""One trial of the measurement study: simulate, choose configurations, calibrate, evaluate.

For repetition ``rep`` of a study with seed ``seed``:

* the simulated robot is ``as_built(nominal, 1000 * seed + rep)`` (Robonaut: Table II plus
  1 mm / 0.1 deg unmodelled errors). ``full`` and ``complete`` calibrations start from the
  nominal model (Table I) and estimate against that truth. A ``daily`` calibration starts
  from the as-built robot of day 0 (as after a full calibration) and estimates the offsets
  of day 1 (each encoder offset moved by 1-4 deg);
* the candidate pool is ``n_candidates`` configurations usable by the model the
  calibration starts from (:func:`viscal.plan.candidates.generate`; ``view`` ``central``:
  with the capture generator's central field of view, which leaves room for the model's
  error), shared by the strategies, with one noise draw per candidate: ``random`` takes the
  first ``n`` of a seeded permutation of the pool (so the random sets of one repetition are
  nested), ``planned`` the ``n`` the planner picks from the same pool (criterion of the
  study, at the model the calibration starts from) -- the two differ only in which
  candidates they use; ``staged`` measures the first third of the random order (more if
  fewer than enough to calibrate were seen), calibrates on what it got, and plans the rest
  at that first calibration from the candidates it predicts usable (given the
  configurations already measured) -- what one does with a robot whose model is far off;
  ``staged-random``, the control, takes the rest at random from those candidates instead,
  which separates what the design gains from what a better model's view prediction gains;
* with ``seen`` ``camera`` (the default) only the chosen configurations at which the
  simulated camera sees the ball *on the true robot* are measured (:func:`camera_sees`):
  configurations are chosen with the model the calibration starts from, and an
  uncalibrated Robonaut puts the ball ~13 cm from where it believes, so configurations near
  the edge of the view are lost -- as they are in a real collection. ``all`` measures every
  chosen configuration (the idealisation of earlier versions);
* the held-out set is ``n_test`` further usable configurations (their own draw), the same
  for every mode, strategy and ``n`` of the repetition;
* the chosen configurations are measured and calibrated ``draws`` times, with independent
  noise (draw k is the same for every strategy and ``n``: common random numbers), and the
  errors are averaged over the draws. The spread of a trial's error is mostly the noise
  draw's -- one draw of 65 configurations at 1 cm varies its error by ~20 % -- so a few draws
  per trial cost little (the plan is made once) and sharpen the comparison a lot.

The result records the held-out error of the calibrated model against the truth (noise-free,
over the draws: ``err_mean`` the mean distance, ``err_rms`` the RMS, ``err_max`` the largest;
``err_rms_draws`` each draw's RMS), the held-out mean distance to noisy measurements
(``heldout_mean``, whose floor is 1.596 sigma), the training error, the number of parameters
estimated and held (of the last draw), of samples rejected (mean over draws) and of
configurations measured (``n_seen``), and times (``calib_seconds`` per calibration).
Lengths in m.

Workers cache the pools, the truth and the identification blocks per repetition, so a worker
that runs many tasks of one repetition draws them once. Everything here is a plain function
of plain data, importable by process-pool and Dask workers.
"""

from __future__ import annotations

import math
import time
import traceback
from functools import lru_cache

import numpy as np

from viscal.calibrate.engine import calibrate
from viscal.calibrate.selection import select
from viscal.errors import ViscalError
from viscal.plan.generate import CENTRAL_VIEW
from viscal.plan.candidates import CandidateSet, Workspace, check, generate, usable
from viscal.plan.planner import PlanOptions, identifiable_blocks, plan, predict
from viscal.robots import load_robot
from viscal.sim.truth import View, as_built, drift_offsets
from viscal.study.spec import Task

_MODE_CODE = {"daily": 1, "full": 2, "complete": 3}
_VIEWS = {"full": View(), "central": CENTRAL_VIEW}
# the simulated camera (640 x 480, f = 525 px) less a 20 px border: the whole ball inside it
CAMERA_VIEW = View(half_fov_x=math.atan(300 / 525), half_fov_y=math.atan(220 / 525))


def camera_sees(truth, q: np.ndarray) -> np.ndarray:
    """Mask (N,) of configurations at which the simulated camera sees the ball on the true
    robot ``truth``: the whole ball inside the image less a 20 px border, 0.35-1.2 m away,
    the line of sight clear of the arm's capsules. No facing test: the BallFinder finds the
    ball past the hand. On the shipped 65 configurations of the simulated Unit A this keeps
    54, where rendering and the BallFinder give 57 valid detections: slightly conservative."""
    c = check(truth, q, Workspace(view=CAMERA_VIEW, max_facing=math.pi))
    return c["view"] & c["occlusion"]


@lru_cache(maxsize=4)
def _nominal(robot: str):
    return load_robot(robot)


@lru_cache(maxsize=16)
def _models(robot: str, seed: int, rep: int, daily: bool):
    """(prior the calibration starts from, truth)."""
    nominal = _nominal(robot)
    built = as_built(nominal, 1000 * seed + rep)
    if daily:
        return built, drift_offsets(built, 1000 * seed + rep, 1)
    return nominal, built


@lru_cache(maxsize=8)
def _pool(robot: str, seed: int, rep: int, n_candidates: int, view: str = "full",
          daily: bool = False):
    # usable by the model the calibration starts from: what its user can predict
    prior, _ = _models(robot, seed, rep, daily)
    cs = generate(prior, n_candidates, np.random.default_rng([seed, rep, 0x9001]),
                  Workspace(view=_VIEWS[view]))
    rng = np.random.default_rng([seed, rep, 0x9002])
    perm = rng.permutation(n_candidates)
    unit_noise = rng.normal(size=(n_candidates, 3))
    return cs, perm, unit_noise


def _noise(unit_noise: np.ndarray, seed: int, rep: int, draw: int) -> np.ndarray:
    """Unit noise of every candidate for noise draw ``draw`` (draw 0: the pool's own)."""
    if draw == 0:
        return unit_noise
    return np.random.default_rng([seed, rep, 0x9003, draw]).normal(size=unit_noise.shape)


@lru_cache(maxsize=8)
def _test(robot: str, seed: int, rep: int, n_test: int):
    nominal = _nominal(robot)
    cs = generate(nominal, n_test, np.random.default_rng([seed, rep, 0x7E57]))
    unit_noise = np.random.default_rng([seed, rep, 0x7E58]).normal(size=(n_test, 3))
    return cs.q, unit_noise


@lru_cache(maxsize=24)
def _blocks(robot: str, seed: int, rep: int, n_candidates: int, mode: str, view: str = "full"):
    prior, _ = _models(robot, seed, rep, mode == "daily")
    cs, _, _ = _pool(robot, seed, rep, n_candidates, view, mode == "daily")
    return identifiable_blocks(prior, select(prior, mode), cs.q)


def _staged(t: Task, prior, truth, cs, perm, unit_noise, bl, opts, out) -> np.ndarray:
    """Pool indices of a staged collection: the first third of the random order -- or more,
    until enough are measured to calibrate, as one collects on a robot -- measured (what the
    camera sees, noise draw 0) and calibrated; then the rest planned at that first
    calibration (``staged-random``: drawn at random) from the candidates it predicts usable,
    given the configurations already measured."""
    need = -(-len(bl.selection) // 3) + 2   # measured configurations a first calibration needs
    seen = (camera_sees(truth, cs.q[perm]) if t.seen == "camera"
            else np.ones(len(perm), dtype=bool))
    enough = int(np.searchsorted(np.cumsum(seen), need)) + 1   # visits until `need` are seen
    n1 = min(t.n, max(-(-t.n // 3), enough))
    first = perm[:n1][seen[:n1]]
    y = truth.predict(cs.q[first]).points + t.noise * unit_noise[first]
    model1 = calibrate(prior, cs.q[first], y, t.mode).model
    out["n_first"] = int(len(first))
    out["n_first_visited"] = int(n1)
    if n1 == t.n:
        return perm[:t.n]
    rest = np.setdiff1d(np.flatnonzero(usable(model1, cs.q, opts.workspace)), perm[:n1])
    if t.strategy == "staged-random":  # the control: the same two stages, no design
        in_rest = np.isin(perm, rest)
        return np.concatenate([perm[:n1], perm[in_rest][:t.n - n1]])
    sub = CandidateSet(cs.q[rest], len(rest), {})
    bl1 = identifiable_blocks(model1, select(model1, t.mode), sub.q)
    p = plan(model1, t.mode, t.n - n1, opts, candidates=sub, selection=bl1.selection, blocks=bl1,
             given=cs.q[first])
    return np.concatenate([perm[:n1], rest[p.candidate_index]])


def run_task(task: dict | Task) -> dict:
    """Run one trial; never raises for a failed calibration (``status`` says why)."""
    t = task if isinstance(task, Task) else Task(**task)
    out = {"key": t.key, "mode": t.mode, "noise": t.noise, "strategy": t.strategy, "n": t.n,
           "rep": t.rep}
    t0 = time.perf_counter()
    try:
        prior, truth = _models(t.robot, t.seed, t.rep, t.mode == "daily")
        cs, perm, unit_noise = _pool(t.robot, t.seed, t.rep, t.n_candidates, t.view,
                                     t.mode == "daily")
        bl = _blocks(t.robot, t.seed, t.rep, t.n_candidates, t.mode, t.view)
        tp = time.perf_counter()
        opts = PlanOptions(criterion=t.criterion, noise=t.noise, n_candidates=t.n_candidates,
                           bound=False, workspace=Workspace(view=_VIEWS[t.view]))
        if t.strategy == "planned":
            p = plan(prior, t.mode, t.n, opts, candidates=cs, selection=bl.selection, blocks=bl)
            idx = p.candidate_index
            out["criterion_gain"] = float(p.result.value - p.result.greedy_value)
        elif t.strategy in ("staged", "staged-random"):
            idx = _staged(t, prior, truth, cs, perm, unit_noise, bl, opts, out)
        else:
            idx = perm[:t.n]
        out["plan_seconds"] = time.perf_counter() - tp
        out["predicted_rms"] = predict(bl.blocks[idx], bl.blocks, bl.selection, t.noise).rms_error
        if t.seen == "camera":
            idx = idx[camera_sees(truth, cs.q[idx])]
        out["n_seen"] = int(len(idx))
        q = cs.q[idx]
        y_true = truth.predict(q).points
        qt, test_noise = _test(t.robot, t.seed, t.rep, t.n_test)
        true_t = truth.predict(qt).points
        rms, means, maxes, helds, trains, rejected, secs = [], [], [], [], [], [], []
        for draw in range(t.draws):
            y = y_true + t.noise * _noise(unit_noise, t.seed, t.rep, draw)[idx]
            tc = time.perf_counter()
            res = calibrate(prior, q, y, t.mode)
            secs.append(time.perf_counter() - tc)
            pred_t = res.model.predict(qt).points
            err = np.linalg.norm(pred_t - true_t, axis=1)
            held = np.linalg.norm(pred_t - (true_t + t.noise * test_noise), axis=1)
            rms.append(float(np.sqrt(np.mean(err ** 2))))
            means.append(float(err.mean()))
            maxes.append(float(err.max()))
            helds.append(float(held.mean()))
            trains.append(float(res.after["mean"]))
            rejected.append(len(res.rejected))
        out.update(status="ok", err_mean=float(np.mean(means)),
                   err_rms=float(np.sqrt(np.mean(np.square(rms)))), err_max=float(max(maxes)),
                   err_rms_draws=rms, heldout_mean=float(np.mean(helds)),
                   train_mean=float(np.mean(trains)), n_free=int(res.n_free),
                   n_held=len(res.unidentifiable), n_rejected=float(np.mean(rejected)),
                   calib_seconds=float(np.mean(secs)))
    except ViscalError as exc:
        out.update(status="failed", error=str(exc))
    except Exception as exc:  # a bug must not kill a long study; it is recorded and shown
        out.update(status="error", error=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=5))
    out["seconds"] = time.perf_counter() - t0
    return out
