"""Does the one-step cross-validation agree with re-fitting every fold? (on demand)

    .venv/bin/python bench/crossval.py [--folds 3]

viscal predicts a calibration's held-out error by k-fold cross-validation in which each
fold is re-fitted by one Gauss-Newton step of the MAP problem from the full solution
(:mod:`viscal.calibrate.crossval`). This benchmark compares it, on the real TIAGo data
(401 samples, point measurements) and on the simulated Robonaut (150 samples, 1 cm noise),
with the same folds re-fitted from scratch by the full engine (``calibrate`` on each
fold's training part, evaluated on its held-out part), for the random folds and the
workspace-region folds, at the joint-offset level and the complete parameter set (no
ladder choice). Reported: RMS predicted held-out error (mm) both ways, and the time of
each (the one-step CV is part of every calibration; the re-fit costs k calibrations).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiago import DATA, MAP, _strip_pose  # noqa: E402

from viscal.calibrate.crossval import fold_labels  # noqa: E402
from viscal.calibrate.engine import Options, calibrate  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.capture.importcsv import import_csv, parse_mapping  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.robots.urdf import model_from_urdf  # noqa: E402
from viscal.sim.truth import as_built, measure, sample_configurations  # noqa: E402


def refit_cv(model, q, y, mode, sel, folds, k):
    """RMS held-out distance (m) with every fold re-fitted by the full engine."""
    d = np.full(len(q), np.nan)
    for f in range(k):
        te = folds == f
        res = calibrate(model, q[~te], y[~te], mode, sel, Options(folds=0, choose=False, reject=False))
        d[te] = np.linalg.norm(res.model.predict(q[te]).points - y[te], axis=1)
    return float(np.sqrt(np.nanmean(d ** 2)))


def case(name, model, q, y, k):
    for level, mode, free in (("joint offsets + mounts", "custom", ["offsets", "camera", "target"]),
                              ("complete (all)", "complete", None)):
        sel = select(model, mode, free=free)
        t = time.perf_counter()
        res = calibrate(model, q, y, mode, sel, Options(folds=k, choose=False, reject=False))
        t_one = time.perf_counter() - t
        p = res.predicted
        rng_folds = np.random.default_rng(0).permutation(len(q)) % k
        reg_folds = fold_labels(q, np.zeros(len(q), dtype=int), k, 0, False)
        t = time.perf_counter()
        full_rand = refit_cv(model, q, y, mode, sel, rng_folds, k)
        full_reg = refit_cv(model, q, y, mode, sel, reg_folds, k)
        t_full = time.perf_counter() - t
        print(f"| {name} | {level} | {res.n_free} | {p['rms'] * 1000:.2f} / {full_rand * 1000:.2f} | "
              f"{p['regions']['rms'] * 1000:.2f} / {full_reg * 1000:.2f} | "
              f"{t_one:.2f} (whole calibration) | {t_full:.2f} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folds", type=int, default=3)
    args = ap.parse_args()
    print("| data | level | free | random folds: one-step / re-fit mm | regions: one-step / "
          "re-fit mm | s, one-step | s, re-fits (2 x k) |")
    print("|---|---|---|---|---|---|---|")
    tiago = model_from_urdf(DATA / "tiago_hey5.urdf", "xtion_rgb_optical_frame", "hand_tool_link",
                            target_pose=True)
    cs = _strip_pose(import_csv(DATA / "palhey5_401.csv", tiago, parse_mapping(MAP),
                                orientation="rpy"))
    case("TIAGo 401 (real)", tiago, cs.joint_matrix(tiago.joint_names), cs.measured, args.folds)
    robot = load_robot("robonaut-a")
    truth = as_built(robot, 0)
    rng = np.random.default_rng(1)
    q = sample_configurations(truth, 150, rng)
    case("Robonaut sim, 150, 1 cm", robot, q, measure(truth, q, 0.01, rng), args.folds)


if __name__ == "__main__":
    main()
