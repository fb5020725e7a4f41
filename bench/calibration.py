"""Benchmark of the calibration engine against issue 2's targets (run on demand).

    .venv/bin/python bench/calibration.py [--trials 10] [--nm-maxfev 20000]

Simulated Robonaut Unit A: truth = Table II (+ 1 mm / 0.1 deg unmodelled errors),
nominal = Table I, measurement noise sigma = 1 cm per axis. For each trial (as-built seed
and sample seed) it measures:

* accuracy: nominal error, and the held-out error (75 fresh configurations of the same day)
  of full and complete calibrations on 67 configurations, against the noise-limited
  optimum -- the same calibration started at the true parameters;
* robustness: 10 % of the 67 samples replaced by gross outliers (10-40 cm), compared with
  the clean calibration by the error against the simulated truth (noise-free), which is
  what the outliers spoil;
* daily: 150 configurations after a new day's offset drift (1-4 deg per joint), started
  from that trial's full calibration;
* speed: median wall time of full (67 samples) and daily (150 samples) solves, and the
  paper's Nelder-Mead on the same data in the same run (ratio).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from viscal.calibrate.engine import Options, calibrate
from viscal.calibrate.evaluate import distances
from viscal.robots import load_robot
from viscal.sim.truth import as_built, drift_offsets, measure, sample_configurations

NOISE = 0.01
FLOOR = math.sqrt(8 / math.pi) * NOISE


def timed(fn, repeat=7):
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def trial(seed: int, nm_maxfev: int, time_it: bool):
    nominal = load_robot("robonaut-a")
    truth = as_built(nominal, seed)
    rng = np.random.default_rng([seed, 1])
    q, y = (qq := sample_configurations(truth, 67, rng)), measure(truth, qq, NOISE, rng)
    qt = sample_configurations(truth, 75, rng)
    yt = measure(truth, qt, NOISE, rng)
    row = {"nominal": distances(nominal, q, y).mean()}
    for mode in ("full", "complete"):
        res = calibrate(nominal, q, y, mode)
        opt = calibrate(truth, q, y, mode)
        row[f"{mode}_train"] = res.after["mean"]
        row[f"{mode}_test"] = distances(res.model, qt, yt).mean()
        row[f"{mode}_opt_test"] = distances(opt.model, qt, yt).mean()
        row[f"{mode}_truth"] = np.linalg.norm(res.model.predict(qt).points - truth.predict(qt).points, axis=1).mean()
        if mode == "full":
            full = res
    # gross outliers
    k = int(round(0.1 * len(q)))
    bad = rng.choice(len(q), k, replace=False)
    d = rng.normal(size=(k, 3))
    yo = y.copy()
    yo[bad] += d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.10, 0.40, (k, 1))
    rob = calibrate(nominal, q, yo, "full")
    plain = calibrate(nominal, q, yo, "full", options=Options(reject=False))
    vs_truth = lambda m: np.linalg.norm(m.predict(qt).points - truth.predict(qt).points, axis=1).mean()
    row["outlier_truth"] = vs_truth(rob.model)
    row["outlier_plain_truth"] = vs_truth(plain.model)
    row["clean_truth"] = vs_truth(full.model)
    row["outlier_found"] = len(set(bad) & {i for i, _ in rob.rejected}) / k
    row["outlier_test"] = distances(rob.model, qt, yt).mean()
    # daily after a power cycle
    day = drift_offsets(truth, seed, 1)
    q2 = sample_configurations(day, 150, rng)
    y2 = measure(day, q2, NOISE, rng)
    q2t = sample_configurations(day, 150, rng)
    y2t = measure(day, q2t, NOISE, rng)
    daily = calibrate(full.model, q2, y2, "daily")
    row["daily_before"] = daily.before["mean"]
    row["daily_train"] = daily.after["mean"]
    row["daily_test"] = distances(daily.model, q2t, y2t).mean()
    if time_it:
        _, row["t_full"] = timed(lambda: calibrate(nominal, q, y, "full"))
        _, row["t_daily"] = timed(lambda: calibrate(full.model, q2, y2, "daily"))
        nm_opts = Options(solver="nelder-mead", nm_maxfev=nm_maxfev, nm_restarts=1)
        nmf, row["t_nm_full"] = timed(lambda: calibrate(nominal, q, y, "full", options=nm_opts), 1)
        nmd, row["t_nm_daily"] = timed(lambda: calibrate(full.model, q2, y2, "daily", options=nm_opts), 1)
        row["nm_full_train"] = nmf.after["mean"]
        row["nm_daily_train"] = nmd.after["mean"]
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--nm-maxfev", type=int, default=20000)
    args = ap.parse_args()
    rows = [trial(s, args.nm_maxfev, time_it=(s == 0)) for s in range(args.trials)]
    mean = {k: float(np.mean([r[k] for r in rows if k in r])) for k in rows[0]}
    cm = lambda v: f"{v * 100:.2f} cm"
    print(f"Simulated Robonaut Unit A, {args.trials} trials (as-built seeds 0..{args.trials - 1}), "
          f"sigma = 1 cm per axis, floor of the mean distance {cm(FLOOR)}\n")
    print("| quantity | mean over trials |\n|---|---|")
    print(f"| nominal (Table I) error, training, 67 samples | {cm(mean['nominal'])} (paper: 13.75 cm) |")
    for mode in ("full", "complete"):
        ratios = [r[f"{mode}_test"] / r[f"{mode}_opt_test"] for r in rows]
        print(f"| {mode}: training / held-out (75) / vs truth | {cm(mean[mode + '_train'])} / "
              f"{cm(mean[mode + '_test'])} / {cm(mean[mode + '_truth'])} |")
        print(f"| {mode}: held-out / held-out of the fit started at the truth | "
              f"{np.mean(ratios):.3f} (worst trial {max(ratios):.3f}; target <= 1.10) |")
    r_out = [r["outlier_truth"] / r["clean_truth"] for r in rows]
    print(f"| 10 % gross outliers: error vs truth, robust / clean | {np.mean(r_out):.3f} "
          f"(worst {max(r_out):.3f}; target <= 1.2); without rejection "
          f"{np.mean([r['outlier_plain_truth'] / r['clean_truth'] for r in rows]):.2f} |")
    print(f"| 10 % gross outliers: fraction found and rejected | {mean['outlier_found']:.3f} |")
    print(f"| 10 % gross outliers: held-out error | {cm(mean['outlier_test'])} |")
    print(f"| daily, 150 samples after drift: before / training / held-out (150) | "
          f"{cm(mean['daily_before'])} / {cm(mean['daily_train'])} / {cm(mean['daily_test'])} "
          f"(floor {cm(FLOOR)}; paper 7.94 -> 2.02 cm) |")
    r0 = rows[0]
    print(f"\nSpeed (trial 0, median of 7 runs; Nelder-Mead one run, maxfev {args.nm_maxfev}):\n")
    print("| solve | viscal LM | Nelder-Mead (paper's method) | ratio | NM training error | LM training error |")
    print("|---|---|---|---|---|---|")
    for k, label, tr in (("full", "full, 67 samples (target < 100 ms)", "full_train"),
                         ("daily", "daily, 150 samples (target < 20 ms)", "daily_train")):
        print(f"| {label} | {r0['t_' + k] * 1000:.1f} ms | {r0['t_nm_' + k]:.2f} s | "
              f"{r0['t_nm_' + k] / r0['t_' + k]:.0f}x | {cm(r0['nm_' + k + '_train'])} | {cm(r0[tr])} |")


if __name__ == "__main__":
    main()
