"""The demo's section "Beyond the paper: both arms and the stereo head" (the paper's future
work, its section V; until the paper's own IV-D joined the demo, this section was labelled
IV-D): both arms and the stereo head's rig
calibrated together, against each arm alone with the rig as calibrated at the factory.

The simulated robot is ``robonaut-a+both`` (the left arm assumed the mirror of Table I; its
as-built truth Table II's errors mirrored) with the same as-built stereo head as IV-A to
IV-C. One collection per arm (the other arm parked), and a held-out collection per arm.

* *both arms + vision*: one full calibration on both arms' samples, with the rig's 9 errors
  free (group ``vision``: :mod:`viscal.kinematics.stereo`), each sample weighted by the
  BallFinder's covariance;
* *each arm alone*: a full calibration per arm on its own samples, the rig held at its
  nominal (factory) calibration;
* *true model (floor)*: the simulated truth, its rig included, on the same held-out
  measurements -- what is left is the matcher's noise.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.evaluate import distances, set_targets, stats
from viscal.calibrate.selection import Selection, select
from viscal.dataset import concat_sets, read_set, write_set
from viscal.kinematics.elements import StereoRig
from viscal.robots import load_robot, save_model

ROBOT = "robonaut-a+both"
TARGETS = ("fixture", "left_fixture")


def _err(model, cs) -> dict:
    v = np.flatnonzero(cs.valid)
    return stats(distances(model, cs.joint_matrix(model.joint_names)[v], cs.measured[v],
                           target=set_targets(model, cs, v)))


def _with_rig(model, rig: StereoRig):
    return dataclasses.replace(model, rig=rig, name=model.name)


class _Sets:
    """Collections per arm: rendered (the simulated robot) or kinematic."""

    def __init__(self, seed: int, kinematic: bool, noise: float, quiet: bool, ideal_head: bool,
                 head: str | None = None):
        from viscal.sim.head import rig_parameters
        from viscal.sim.robot import SimRobot
        head = head or ("ideal" if ideal_head else "factory")
        self.robot = SimRobot(ROBOT, seed=seed, day=0, head=head)
        c = self.robot.head.nominal.left
        self.nominal_rig = StereoRig(c.fx, c.fy, c.cx, c.cy, self.robot.head.nominal.baseline)
        self.true_rig = dataclasses.replace(self.nominal_rig, **rig_parameters(self.robot.head))
        self.truth = _with_rig(self.robot.truth, self.true_rig)
        self.seed, self.kinematic, self.noise, self.quiet = seed, kinematic, noise, quiet

    def collect(self, model, target: str, n: int, sample_seed: int, path: Path):
        from viscal.plan.generate import generate_configs
        k = int(model.target_index([target])[0])
        q = generate_configs(model, n, np.random.default_rng([self.seed, sample_seed, k]),
                             target=k)
        if path.exists():
            path.unlink()
        if self.kinematic:
            from viscal.dataset import CalibrationSet
            rng = np.random.default_rng([self.seed, sample_seed, k, 7])
            y = self.truth.predict(q, target=k).points + rng.normal(0, self.noise, (len(q), 3))
            write_set(path, CalibrationSet.from_arrays(model.joint_names, q, y,
                                                       meta={"robot": ROBOT}, targets=[target] * len(q)))
        else:
            from viscal.capture.active import collect, terminal_progress
            from viscal.vision.ballfinder import BallFinder
            finder = BallFinder(self.robot.camera, model.fixtures[k].radius, seed_error=0.25,
                                noise=self.robot.depth_noise, **self.robot.finder_params)
            if not self.quiet:
                sys.stderr.write(f"both arms, {target}: collecting {len(q)} configurations\n")
            collect(self.robot, model, q, str(path), finder, meta={"demo": "both arms + stereo head"},
                    on_sample=None if self.quiet else terminal_progress, target=target)
        return read_set(path, model.joint_names)


def run(out: Path, seed: int, kinematic: bool, noise: float, quiet: bool,
        ideal_head: bool = False, n_train: int = 60, n_test: int = 30, head: str | None = None):
    """The both-arms section: prints its table; returns (summary rows, JSON results). ``head``: the
    simulated head preset (:data:`viscal.sim.head.HEADS`; default ``factory``, or ``ideal``
    with ``ideal_head``)."""
    src = _Sets(seed, kinematic, noise, quiet, ideal_head, head)
    nominal = load_robot(ROBOT)
    train = {t: src.collect(nominal, t, n_train, 11, out / f"both-arms-{t}-train.csv") for t in TARGETS}
    test = {t: src.collect(nominal, t, n_test, 12, out / f"both-arms-{t}-test.csv") for t in TARGETS}
    with_rig = _with_rig(nominal, src.nominal_rig)
    full = select(with_rig, "full")
    rig_names = [n for n in with_rig.names if n.startswith(f"{src.nominal_rig.name}.")]
    sel = Selection(with_rig, [*full.free, *rig_names], list(full.ties))
    both = calibrate_set(with_rig, concat_sets([train[t] for t in TARGETS]), "custom", sel)
    save_model(both.model, out / "both-arms-vision.yaml")
    alone = {t: calibrate_set(nominal, train[t], "full") for t in TARGETS}
    test_all = concat_sets([test[t] for t in TARGETS])
    rows = [("Beyond: both arms + vision, held-out", _err(both.model, test_all)["mean"], None)]
    lines = ["=== Beyond the paper: both arms and the stereo head calibrated together (its future work) ===", "",
             f"  {ROBOT}: {n_train} training and {n_test} held-out configurations per arm; "
             + (f"kinematic, σ = {noise * 100:g} cm per axis" if kinematic
                else f"rendered depth + BallFinder, {src.robot.head_name} head"),
             f"  {'held-out mean distance, cm':<44}{'right':>8}{'left':>8}"]
    for label, models in (("both arms + vision (one calibration)", {t: both.model for t in TARGETS}),
                          ("each arm alone, rig at factory", {t: alone[t].model for t in TARGETS}),
                          ("true model, rig included (floor)", {t: src.truth for t in TARGETS}),
                          ("nominal", {t: nominal for t in TARGETS})):
        e = [_err(models[t], test[t])["mean"] for t in TARGETS]
        lines.append(f"  {label:<44}{e[0] * 100:8.2f}{e[1] * 100:8.2f}")
        if label.startswith("each"):
            rows += [(f"Beyond: {arm} arm alone, rig at factory, held-out", v, None)
                     for arm, v in zip(("right", "left"), e)]
        if label.startswith("both"):
            rows += [(f"Beyond: both arms + vision, {arm} arm held-out", v, None)
                     for arm, v in zip(("right", "left"), e)]
    rows.append(("Beyond: true model, held-out (floor)", _err(src.truth, test_all)["mean"], None))
    est = {p.name.split(".", 1)[1]: p for p in both.parameters if p.name in rig_names}
    truth_rig = dataclasses.asdict(src.true_rig)
    lines.append("  rig errors, true / estimated ± σ: " + ", ".join(
        f"{k} {truth_rig[k]:+.4f} / {est[k].value:+.4f}"
        + (f" ± {est[k].sigma:.4f}" if np.isfinite(est[k].sigma) else " (held)")
        for k in StereoRig.FIELDS))
    print("\n" + "\n".join(lines))
    from viscal.report.summary import result_dict
    return rows, {"both arms + stereo head": result_dict(both, None, _err(both.model, test_all))}
