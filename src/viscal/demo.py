"""``viscal demo``: the paper's experiments on a simulated Robonaut Unit A.

1. Table I, the as-designed model. The simulated robot's true kinematics are the
   paper's Table II plus small errors in what the paper did not calibrate.
2. IV-A: 67 configurations, full calibration (Table II's counterpart), errors on the
   training set and on 75 held-out configurations of the same day.
3. IV-B: a new day (power cycle, new joint offsets), 150 configurations, error with the
   full calibration, then a daily calibration started from it (Table III's counterpart).
4. IV-C: another day, 150 configurations split in halves; a daily calibration on the
   first half (Table IV's counterpart), errors on both halves.

Measurements come from the kinematic simulator: the true fixture centre plus Gaussian
noise of ``--noise`` m per axis. Every number printed says whether it is a training or a
held-out error; the error against the simulated truth (known only in simulation) is
printed beside them.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.evaluate import distances, stats
from viscal.dataset import write_set
from viscal.report.tables import dh_table, error_line
from viscal.report.summary import result_text
from viscal.robots import save_model
from viscal.sim.cli import simulate_set

PAPER = {"IV-A before": 13.75, "IV-A after": 1.85, "IV-B before": 7.94, "IV-B after": 2.02,
         "IV-C before": 7.87, "IV-C train": 2.04, "IV-C test": 2.35}


def _truth_error(model, truth, cs) -> dict:
    return stats(np.linalg.norm(model.predict(cs.joints).points - truth.predict(cs.joints).points, axis=1))


def _err(model, cs) -> dict:
    return stats(distances(model, cs.joints, cs.measured))


def run_demo(args) -> int:
    t0 = time.perf_counter()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    noise, seed, robot = args.noise, args.seed, "robonaut-a"
    floor = math.sqrt(8 / math.pi) * noise
    print(f"viscal demo: simulated Robonaut Unit A (as-built seed {seed}), measurement noise "
          f"σ = {noise * 100:g} cm per axis; noise floor of the mean distance "
          f"√(8/π)·σ = {floor * 100:.2f} cm.\nOutputs in {out}/\n")

    nominal, truth0, train = simulate_set(robot, 67, noise, seed, day=0, sample_seed=1)
    _, _, test0 = simulate_set(robot, 75, noise, seed, day=0, sample_seed=2)
    write_set(out / "day0-train.csv", train)
    write_set(out / "day0-test.csv", test0)
    save_model(truth0, out / "truth-day0.yaml")
    print(dh_table(nominal, "TABLE I. AS-DESIGNED D-H PARAMETERS FOR ROBONAUT, UNIT A. "
                            "ANGLES ARE IN DEGREES AND LENGTHS IN CM."))

    print("\n=== IV-A: full calibration, 67 configurations (day 0) ===\n")
    full = calibrate_set(nominal, train, "full")
    save_model(full.model, out / "full.yaml")
    print(result_text(full, "TABLE II. D-H PARAMETERS AFTER FULL CALIBRATION", _err(nominal, test0),
                      _err(full.model, test0), f"σ = {noise * 100:g} cm"))
    print(error_line("  after, vs simulated truth (test)", _truth_error(full.model, truth0, test0)))
    print(f"  paper: {PAPER['IV-A before']} cm before, {PAPER['IV-A after']} cm after (training set)")

    print("\n=== IV-B: a new day, daily calibration from the full one, 150 configurations ===\n")
    _, truth1, day1 = simulate_set(robot, 150, noise, seed, day=1, sample_seed=3)
    write_set(out / "day1.csv", day1)
    daily = calibrate_set(full.model, day1, "daily")
    save_model(daily.model, out / "daily-day1.yaml")
    print(result_text(daily, "TABLE III. D-H PARAMETERS AFTER DAILY CALIBRATION",
                      noise_note=f"σ = {noise * 100:g} cm"))
    print(error_line("  after, vs simulated truth (train)", _truth_error(daily.model, truth1, day1)))
    print(f"  paper: {PAPER['IV-B before']} cm before, {PAPER['IV-B after']} cm after (training set)")

    print("\n=== IV-C: another day, daily calibration on 75, tested on the other 75 ===\n")
    _, truth2, day2 = simulate_set(robot, 150, noise, seed, day=2, sample_seed=4)
    first, second = day2.subset(np.arange(75)), day2.subset(np.arange(75, 150))
    write_set(out / "day2.csv", day2)
    split = calibrate_set(full.model, first, "daily")
    save_model(split.model, out / "daily-day2.yaml")
    print(result_text(split, "TABLE IV. D-H PARAMETERS AFTER DAILY CALIBRATION",
                      _err(full.model, second), _err(split.model, second),
                      f"σ = {noise * 100:g} cm"))
    print(error_line("  after, vs simulated truth (test)", _truth_error(split.model, truth2, second)))
    print(f"  paper: {PAPER['IV-C before']} cm before, {PAPER['IV-C train']} cm training, "
          f"{PAPER['IV-C test']} cm held-out")

    print("\n=== Summary (mean distance error, cm; σ = "
          f"{noise * 100:g} cm per axis, floor {floor * 100:.2f} cm) ===")
    rows = [("IV-A nominal, training", full.before["mean"], PAPER["IV-A before"]),
            ("IV-A full, training", full.after["mean"], PAPER["IV-A after"]),
            ("IV-A full, held-out", _err(full.model, test0)["mean"], None),
            ("IV-B before daily, training", daily.before["mean"], PAPER["IV-B before"]),
            ("IV-B daily, training", daily.after["mean"], PAPER["IV-B after"]),
            ("IV-C daily, training", split.after["mean"], PAPER["IV-C train"]),
            ("IV-C daily, held-out", _err(split.model, second)["mean"], PAPER["IV-C test"])]
    print(f"  {'experiment':<30}{'viscal':>8}{'paper':>8}")
    for label, v, p in rows:
        print(f"  {label:<30}{v * 100:8.2f}{'' if p is None else f'{p:8.2f}'}")
    print(f"\nDone in {time.perf_counter() - t0:.1f} s.")
    return 0


def register(sub) -> None:
    p = sub.add_parser("demo", help="the paper's experiments on a simulated Robonaut",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--output", default="out/demo", help="folder for sets and models")
    p.add_argument("--seed", type=int, default=0, help="the simulated robot's as-built errors")
    p.add_argument("--noise", type=float, default=0.01, help="measurement noise, m per axis")
    p.set_defaults(func=run_demo)
