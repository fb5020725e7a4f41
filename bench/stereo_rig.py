"""The stereo head's rig in the loop (issue 13; on demand):

    .venv/bin/python bench/stereo_rig.py [--seeds 0,1,2] [--train 150] [--test 100]

The simulated Robonaut Unit A with its as-built stereo head (the simulator's default: the
true rig off its nominal calibration by a factory calibration's amounts, an SGBM-like
matcher; docs/vision.md), rendered depth + BallFinder, each sample with the BallFinder's
covariance. Per seed, ``train`` configurations to calibrate and ``test`` held-out ones
(generated on the nominal model, the same day):

* ``full, rig at nominal``: the paper's full calibration, the rig held at its factory values;
* ``full + vision``: the same with the rig's 9 errors free (group ``vision``);
* ``optimum``: the ``full + vision`` fit started at the truth (its rig included) -- the
  noise-limited optimum the issue compares with.

Errors against the simulated truth on the held-out configurations, noise-free: the mean
distance between where each model expects the head to see the fixture and where the true
head sees it (mm), and the held-out measured error (mm) beside them.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

import numpy as np

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.evaluate import distances
from viscal.calibrate.selection import Selection, select
from viscal.capture.active import collect
from viscal.capture.generate import generate_configs
from viscal.dataset import read_set
from viscal.kinematics.elements import StereoRig
from viscal.robots import load_robot
from viscal.sim.head import rig_parameters
from viscal.sim.robot import SimRobot
from viscal.vision.ballfinder import BallFinder


def one(seed: int, n_train: int, n_test: int, tmp: Path) -> dict:
    nominal = load_robot("robonaut-a")
    robot = SimRobot("robonaut-a", seed=seed)
    c = robot.head.nominal.left
    rig0 = StereoRig(c.fx, c.fy, c.cx, c.cy, robot.head.nominal.baseline)
    truth = dataclasses.replace(robot.truth, rig=dataclasses.replace(rig0, **rig_parameters(robot.head)))
    finder = BallFinder(robot.camera, nominal.fixture.radius, seed_error=0.25, noise=robot.depth_noise)
    sets = {}
    for name, n, s in (("train", n_train, 1), ("test", n_test, 2)):
        q = generate_configs(nominal, n, np.random.default_rng([seed, s]))
        path = tmp / f"{seed}-{name}.csv"
        collect(robot, nominal, q, str(path), finder)
        sets[name] = read_set(path, nominal.joint_names)
    model = dataclasses.replace(nominal, rig=rig0)
    full = select(model, "full")
    rig_names = [n for n in model.names if n.startswith("rig.")]
    with_rig = Selection(model, [*full.free, *rig_names], list(full.ties))
    start = truth.with_values(truth.values)
    fits = {"full, rig at nominal": calibrate_set(model, sets["train"], "custom", full),
            "full + vision": calibrate_set(model, sets["train"], "custom", with_rig),
            "optimum (started at the truth)": calibrate_set(start, sets["train"], "custom",
                                                           Selection(start, with_rig.free,
                                                                     list(full.ties)))}
    test = sets["test"]
    v = np.flatnonzero(test.valid)
    q = test.joint_matrix(nominal.joint_names)[v]
    out = {}
    for name, res in fits.items():
        seen = np.linalg.norm(res.model.predict(q).points - truth.predict(q).points, axis=1).mean()
        meas = distances(res.model, q, test.measured[v]).mean()
        out[name] = (seen * 1000, meas * 1000)
    out["truth (floor)"] = (0.0, distances(truth, q, test.measured[v]).mean() * 1000)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--train", type=int, default=150)
    ap.add_argument("--test", type=int, default=100)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        runs = [one(s, args.train, args.test, Path(tmp)) for s in seeds]
    print(f"robonaut-a, as-built stereo head, rendered depth + BallFinder (covariance-weighted); "
          f"{args.train} training / {args.test} held-out configurations; seeds {args.seeds}")
    print("| calibration | seen error vs truth, held-out (mm), per seed | median | "
          "measured held-out error (mm), median |")
    print("|---|---|---|---|")
    for name in runs[0]:
        seen = [r[name][0] for r in runs]
        print(f"| {name} | {', '.join(f'{x:.2f}' for x in seen)} | {statistics.median(seen):.2f} "
              f"| {statistics.median(r[name][1] for r in runs):.2f} |")
    ratio = [r["full + vision"][0] / r["optimum (started at the truth)"][0] for r in runs]
    print(f"\nfull + vision / optimum: {', '.join(f'{x:.3f}' for x in ratio)} (target ≤ 1.10)")


if __name__ == "__main__":
    main()
