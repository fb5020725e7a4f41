"""The paper's IV-D in simulation: grasping objects the head sees (Robonaut's wrench).

The experiment, on one day of the simulated robot (its truth: :mod:`viscal.sim.truth`):

* The head holds one posture looking at the workspace in front of the chest (the neck
  joints of the shipped 65 configurations' mean). The workspace is where the true arm can
  put its grasp point (the fixture centre: the point the hand holds) in view: the true
  grasp points of 4000 random arm configurations inside the camera's view.
* **Seeing** an object: its true grasp point in the eye frame, through the head's
  systematic rig error when the calibration data came through it (the demo's rendered
  mode: :meth:`viscal.sim.head.AsBuiltHead.depth_error`; none in ``--kinematic`` mode,
  whose data had none), plus Gaussian noise of ``sigma`` m per axis (default 2 mm: a
  stereo head's estimate of a large object's grasp point). No image is rendered.
* **Reaching**: :func:`viscal.reach.solve.reach` on each method's model from one ready
  configuration; the simulated truth then says where the grasp point really went. A
  goal the method's model thinks out of reach is sent to its closest approach and
  counted (``refused``).
* **Methods**: (a) the nominal model (Table I); (b) the paper's workspace correction on
  the nominal model: nine taught locations on a 3 x 3 grid over the middle of the
  workspace, the mismatch recorded there by teleoperation (the true arm put on each, the
  hand seen by the head as an object is), interpolated bilinearly
  (:class:`viscal.reach.correction.WorkspaceCorrection`); (c) a daily calibration
  (that day's offsets on the full calibration); (d) a full calibration -- given
  per day, so that a full calibration from an earlier day (offsets drifted since) shows.
* **Objects**: at the nine taught locations (fresh noise) and at ``n_random`` random
  locations across the workspace. A grasp succeeds when the grasp point ends within
  ``tolerance`` (default 2 cm: the lateral capture range we assume for a hand closing
  on a wrench handle; 1 cm and 3 cm are reported too).

Units: m, rad (the printed table: cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from viscal.kinematics.model import RobotModel
from viscal.reach.correction import WorkspaceCorrection
from viscal.reach.solve import Options, ReachError, reach
from viscal.sim.truth import View

TOLERANCES = (0.01, 0.02, 0.03)
TOLERANCE = 0.02


@dataclass
class Workspace:
    """A day's scene: the head posture and ready configuration ``near`` (J,), the true
    grasp points of the workspace ``points`` (M, 3) (eye frame), the nine taught locations
    ``taught`` (9, 3) and the teleoperated configurations there ``taught_q`` (9, J)."""

    near: np.ndarray
    points: np.ndarray
    taught: np.ndarray
    taught_q: np.ndarray


def head_posture(model: RobotModel) -> np.ndarray:
    """The neck joints of the shipped 65 configurations' mean (rad), by joint name."""
    from viscal.capture.configs import read_configs
    from viscal.capture.configs import shipped_configs_path
    q, _ = read_configs(shipped_configs_path(), model.joint_names)
    return q.mean(axis=0)


def workspace(truth: RobotModel, seed: int, draws: int = 4000) -> Workspace:
    """The workspace of ``truth`` with the head at :func:`head_posture` (see module doc)."""
    rng = np.random.default_rng([seed, 0x6A5])
    mean = head_posture(truth)
    arm = [truth.joint_names.index(n) for n in truth.joints_of(truth.arm)]
    lo, hi = truth.joint_limits[arm, 0] + 0.1, truth.joint_limits[arm, 1] - 0.1
    q = mean[None].repeat(draws, axis=0)
    q[:, arm] = rng.uniform(lo, hi, size=(draws, len(arm)))
    eye = truth.predict(q).points
    ok = View().visible(eye, truth.hand_point_base(q))
    q, eye = q[ok], eye[ok]
    if len(eye) < 50:
        raise ReachError(f"only {len(eye)} of {draws} arm configurations put the hand in view")
    centre = np.median(eye, axis=0)
    near = q[int(np.argmin(np.linalg.norm(eye - centre, axis=1)))]
    # the taught 3 x 3 grid over the middle of the workspace (its 25th-75th percentiles in
    # the image plane, at the median depth), each put into the true arm's reach
    xs = np.percentile(eye[:, 0], [25, 50, 75])
    ys = np.percentile(eye[:, 1], [25, 50, 75])
    taught, taught_q = [], []
    for x in xs:
        for y in ys:
            goal = np.array([x, y, centre[2]])
            r = reach(truth, goal, near=near, options=Options(restarts=8, seed=seed))
            taught.append(goal)
            taught_q.append(r.q)
    return Workspace(near, eye, np.array(taught), np.array(taught_q))


class Eyes:
    """What the head reports for true eye-frame points: through the rig error ``head``
    (an :class:`~viscal.sim.head.AsBuiltHead`, or None) plus ``sigma`` m per axis."""

    def __init__(self, head, sigma: float, rng: np.random.Generator):
        self.head, self.sigma, self.rng = head, float(sigma), rng

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(points)
        out = p + (self.head.depth_error(p) if self.head is not None else 0.0)
        return out + self.rng.normal(0.0, self.sigma, size=p.shape)


def teach(nominal: RobotModel, truth: RobotModel, ws: Workspace, eyes: Eyes) -> WorkspaceCorrection:
    """The workspace correction: at each taught configuration the eyes see the true hand;
    the nominal model predicts it at the recorded joints."""
    seen = eyes(truth.predict(ws.taught_q).points)
    return WorkspaceCorrection(seen, seen - nominal.predict(ws.taught_q).points)


def grasp(truth: RobotModel, model: RobotModel, goals_true: np.ndarray, seen: np.ndarray,
          near: np.ndarray, correction: WorkspaceCorrection | None = None,
          seed: int = 0) -> tuple[np.ndarray, int]:
    """(miss distances (N,) m of the true grasp point from the true objects, how many
    goals ``model`` refused as out of reach), reaching for ``seen`` (N, 3)."""
    goals = seen if correction is None else correction.corrected(seen)
    qs, refused = [], 0
    for g in goals:
        try:
            qs.append(reach(model, g, near=near, options=Options(restarts=4, seed=seed)).q)
        except ReachError as exc:
            refused += 1
            qs.append(exc.q)
    got = truth.predict(np.array(qs)).points
    return np.linalg.norm(got - goals_true, axis=1), refused


def summary(miss: np.ndarray, refused: int) -> dict:
    """Mean, 95th percentile and maximum miss (m), success rates per tolerance."""
    return {"n": int(len(miss)), "mean_m": float(miss.mean()),
            "p95_m": float(np.percentile(miss, 95)), "max_m": float(miss.max()),
            "refused": int(refused),
            "success": {f"{100 * t:g}cm": float((miss <= t).mean()) for t in TOLERANCES}}


def experiment(nominal: RobotModel, days: dict, seed: int, head=None, sigma: float = 0.002,
               n_random: int = 50) -> dict:
    """The experiment (module doc). ``days``: {day: (truth, {method label: model or
    "correction"})}; on each day the workspace and the objects are drawn once (seeded) and
    every method reaches for the same seen objects. Returns {label: {"taught": summary,
    "random": summary, "day": day}}."""
    out = {}
    for day, (truth, methods) in days.items():
        ws = workspace(truth, seed)
        rng = np.random.default_rng([seed, day, 0x9A5])
        eyes = Eyes(head, sigma, rng)
        pick = rng.choice(len(ws.points), size=min(n_random, len(ws.points)), replace=False)
        objects = {"taught": ws.taught, "random": ws.points[pick]}
        seen = {k: eyes(v) for k, v in objects.items()}
        correction = teach(nominal, truth, ws, eyes) if "correction" in methods.values() else None
        for label, m in methods.items():
            row = {"day": day}
            for where in ("taught", "random"):
                if isinstance(m, str):
                    miss, ref = grasp(truth, nominal, objects[where], seen[where], ws.near,
                                      correction, seed)
                else:
                    miss, ref = grasp(truth, m, objects[where], seen[where], ws.near, None, seed)
                row[where] = summary(miss, ref)
            out[label] = row
    return out


def table(results: dict, tolerance: float = TOLERANCE) -> list[str]:
    """The printed table (cm, %)."""
    key = f"{100 * tolerance:g}cm"
    lines = [f"  {'method':<44}{'taught locations':>24}{'random locations':>26}",
             f"  {'':<44}{'mean':>7}{'p95':>7}{'ok':>8}  {'mean':>7}{'p95':>7}{'ok':>8}"
             f"   (cm; ok = within {100 * tolerance:g} cm)"]
    for label, row in results.items():
        t, r = row["taught"], row["random"]
        cells = [f"{100 * s['mean_m']:7.2f}{100 * s['p95_m']:7.2f}{100 * s['success'][key]:7.0f}%"
                 for s in (t, r)]
        refused = t["refused"] + r["refused"]
        lines.append(f"  {label:<44}{cells[0]}  {cells[1]}"
                     + (f"   ({refused} refused as out of reach)" if refused else ""))
    return lines


def demo_rows(results: dict) -> list[tuple[str, float, None]]:
    """Summary rows (label, mean miss at the random locations m, no paper number)."""
    return [(f"IV-D miss, {label.split(') ', 1)[-1]}", row["random"]["mean_m"], None)
            for label, row in results.items()]
