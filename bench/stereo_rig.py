"""The stereo head's rig in the loop (issue 13; on demand):

    .venv/bin/python bench/stereo_rig.py [--seeds 0,1,2] [--train 150] [--test 100]

The simulated Robonaut Unit A with its as-built stereo head (the simulator's default: the
true rig off its nominal calibration by a factory calibration's amounts, an SGBM-like
matcher; docs/vision.md), rendered depth + BallFinder, each sample with the BallFinder's
covariance. Per seed, ``train`` configurations to calibrate and ``test`` held-out ones
(generated on the nominal model, the same day):

* ``full, rig at nominal``: the paper's full calibration, the rig held at its factory values;
* ``full + vision``: the same with the rig's 9 errors free (group ``vision``);
* ``optimum``: the same ``full + vision`` fit, its priors at the nominal model as before,
  started at the truth (its rig included) -- the noise-limited optimum the issue compares
  with;

each with the rig's default priors (a factory calibration's uncertainty,
``StereoRig.prior_sigmas``) and with loose ones (2 % scales, 0.005 rad angles).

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
from viscal.plan.generate import generate_configs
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
        path = tmp / f"{seed}-{n_train}-{n_test}-{name}.csv"
        if not path.exists():
            collect(robot, nominal, q, str(path), finder)
        sets[name] = read_set(path, nominal.joint_names)
    model = dataclasses.replace(nominal, rig=rig0)
    loose = dataclasses.replace(model, priors={"rig.s*": 0.02, "rig.o*": 0.005, "rig.dcx": 0.005,
                                               "rig.r*": 0.005})
    full = select(model, "full")
    rig_names = [n for n in model.names if n.startswith("rig.")]
    fits = {"full, rig at nominal": calibrate_set(model, sets["train"], "custom", full)}
    for label, m in (("factory rig priors", model), ("loose rig priors (2 %, 0.005 rad)", loose)):
        with_rig = Selection(m, [*full.free, *rig_names], list(full.ties))
        fits[f"full + vision, {label}"] = calibrate_set(m, sets["train"], "custom", with_rig)
        fits[f"optimum, {label} (started at the truth)"] = calibrate_set(
            m, sets["train"], "custom", with_rig, start=truth)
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
    ap.add_argument("--cache", help="folder that keeps the rendered sets for another run")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.cache or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        runs = [one(s, args.train, args.test, folder) for s in seeds]
    print(f"robonaut-a, as-built stereo head, rendered depth + BallFinder (covariance-weighted); "
          f"{args.train} training / {args.test} held-out configurations; seeds {args.seeds}")
    print("| calibration | seen error vs truth, held-out (mm), per seed | median | "
          "measured held-out error (mm), median |")
    print("|---|---|---|---|")
    for name in runs[0]:
        seen = [r[name][0] for r in runs]
        print(f"| {name} | {', '.join(f'{x:.2f}' for x in seen)} | {statistics.median(seen):.2f} "
              f"| {statistics.median(r[name][1] for r in runs):.2f} |")
    for label in ("factory rig priors", "loose rig priors (2 %, 0.005 rad)"):
        ratio = [r[f"full + vision, {label}"][0] / r[f"optimum, {label} (started at the truth)"][0]
                 for r in runs]
        print(f"\nfull + vision / optimum, {label}: {', '.join(f'{x:.3f}' for x in ratio)} "
              "(target ≤ 1.10)")

if __name__ == "__main__":
    main()
