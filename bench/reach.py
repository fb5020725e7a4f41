"""Reaching (issue 21; on demand):

    .venv/bin/python bench/reach.py [--n 200] [--seed 0]            # speed
    .venv/bin/python bench/reach.py --grasp [--seeds 0,1,2] [--random 100]   # IV-D trials

Speed: ``n`` random reachable points of the Robonaut arm (``robonaut-a``: FK of uniform
configurations within the limits less 0.1 rad, the head where the point was seen from),
each reached from mid-limits by

* ``reach`` as shipped (8 restarts batched, the nearest solution),
* ``reach`` with one start (``--restarts 1``'s problem),
* the baseline: ``scipy.optimize.least_squares`` (``trf`` with the joint limits as bounds,
  the same analytic Jacobian, one start, ``xtol=ftol=gtol=1e-12``).

Reported per solver: median and 90th percentile wall time per goal, the share of goals
reached within 1e-7 m, and the time ratio against the baseline measured in the same run.

``--grasp``: the paper's IV-D experiment (:mod:`viscal.demo_grasp`) with the kinematic
simulator (1 cm per axis calibration data, 67 configurations on day 0 for the full
calibration, 150 on day 1 for the daily), over several as-built seeds and ``--random``
objects each: miss distance and success per method, pooled.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def speed(n: int, seed: int) -> None:
    from scipy.optimize import least_squares

    from viscal.reach.solve import Options, ReachError, _Problem, arm_joints, reach
    from viscal.robots import load_robot

    m = load_robot("robonaut-a")
    rng = np.random.default_rng(seed)
    lim = m.joint_limits
    arm = arm_joints(m)
    goals = []
    for _ in range(n):
        q = rng.uniform(lim[:, 0] + 0.1, lim[:, 1] - 0.1)
        near = q.copy()
        near[arm] = lim[arm].mean(axis=1)
        goals.append((near, m.predict(q[None]).points[0]))

    def ours(restarts):
        def run(near, y):
            try:
                return reach(m, y, near=near, options=Options(restarts=restarts)).error
            except ReachError as exc:
                return exc.gap
        return run

    def scipy_ls(near, y):
        prob = _Problem(m, y, None, 0, arm, near)
        lo, hi = lim[arm, 0], lim[arm, 1]
        x0 = np.clip(near[arm], lo + 1e-9, hi - 1e-9)
        r = least_squares(lambda x: -prob(x[None], False)[0][0], x0,
                          jac=lambda x: prob(x[None], True)[1][0], bounds=(lo, hi),
                          method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        return float(np.linalg.norm(r.fun))

    rows = {}
    for name, fn in (("scipy least_squares (trf, bounds, 1 start)", scipy_ls),
                     ("reach, 1 start", ours(1)), ("reach, 8 starts (default)", ours(8))):
        times, errs = [], []
        for near, y in goals:
            t0 = time.perf_counter()
            errs.append(fn(near, y))
            times.append(time.perf_counter() - t0)
        rows[name] = (statistics.median(times), float(np.percentile(times, 90)),
                      float(np.mean(np.array(errs) <= 1e-7)))
    base = rows["scipy least_squares (trf, bounds, 1 start)"][0]
    print(f"{n} random reachable points of robonaut-a's arm (seed {seed})")
    print(f"{'solver':<44}{'median ms':>10}{'p90 ms':>9}{'reached':>9}{'x baseline':>11}")
    for name, (med, p90, ok) in rows.items():
        print(f"{name:<44}{1e3 * med:10.2f}{1e3 * p90:9.2f}{100 * ok:8.0f}%{med / base:11.2f}")


def grasp(seeds: list[int], n_random: int) -> None:
    from viscal.calibrate.engine import calibrate_set
    from viscal.demo_grasp import TOLERANCES, experiment
    from viscal.robots import load_robot
    from viscal.sim.cli import simulate_set

    nominal = load_robot("robonaut-a")
    pooled: dict = {}
    for seed in seeds:
        _, truth0, cs0 = simulate_set("robonaut-a", 67, 0.01, seed, 0, 1)
        full = calibrate_set(nominal, cs0, "full").model
        _, truth1, cs1 = simulate_set("robonaut-a", 150, 0.01, seed, 1, 3)
        daily = calibrate_set(full, cs1, "daily").model
        res = experiment(nominal, {
            1: (truth1, {"(a) nominal": nominal, "(b) workspace correction": "correction",
                         "(c) daily": daily, "(d) full, a day old": full}),
            0: (truth0, {"(d) full, its own day": full})}, seed, n_random=n_random)
        for label, row in res.items():
            for where in ("taught", "random"):
                pooled.setdefault((label, where), []).append(row[where])
    print(f"IV-D over seeds {seeds}: 9 taught + {n_random} random objects per seed; kinematic "
          "calibration data (1 cm per axis); objects seen with 2 mm per axis")
    print(f"{'method':<28}{'where':<8}{'n':>5}{'mean cm':>9}{'p95 cm':>8}"
          + "".join(f"{'ok ' + format(100 * t, 'g') + 'cm':>9}" for t in TOLERANCES) + f"{'refused':>9}")
    for (label, where), rows in pooled.items():
        n = sum(r["n"] for r in rows)
        mean = sum(r["mean_m"] * r["n"] for r in rows) / n
        p95 = max(r["p95_m"] for r in rows)
        ok = [sum(r["success"][f"{100 * t:g}cm"] * r["n"] for r in rows) / n for t in TOLERANCES]
        print(f"{label:<28}{where:<8}{n:5d}{100 * mean:9.2f}{100 * p95:8.2f}"
              + "".join(f"{100 * v:8.0f}%" for v in ok) + f"{sum(r['refused'] for r in rows):9d}")
    print("(p95: the largest per-seed 95th percentile)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grasp", action="store_true")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--random", type=int, default=100)
    a = ap.parse_args()
    if a.grasp:
        grasp([int(s) for s in a.seeds.split(",")], a.random)
    else:
        speed(a.n, a.seed)


if __name__ == "__main__":
    main()
