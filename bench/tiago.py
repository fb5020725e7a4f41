"""The TIAGo benchmark: calibrate real eye-hand data, k-fold cross-validated (on demand).

    .venv/bin/python bench/tiago.py [--folds 4] [--seed 0]

Data: ../shared/datasets/tiago-eye-hand (401 samples: chessboard pose in the head
camera's optical frame, 7 arm + 2 head joint angles) and the robot's nominal URDF.

Protocol: the 401 samples are shuffled once (``--seed``) and split into ``--folds`` folds
(4 folds: ~301 training / ~100 held-out samples each, like the anchors' 301/100 split).
Each level is calibrated on the training part of every fold and evaluated on its held-out
part. Errors are the RMS of the 3-D position error norm (mm), over *all* samples of a part
(rejected outliers included, so held-out numbers are not flattered); the training error
over the inliers is shown too. Times are wall-clock seconds per solve on this 2-core
machine, median over the folds.

Levels:
* ``a``  -- joint offsets + camera mounting + target offset (FIGAROH's joint-offset level),
  point measurements;
* ``b``  -- complete: every identifiable parameter (FIGAROH's full level), point measurements;
* ``a6``, ``b6`` -- the same with the 6-D pose (position + orientation, weighted by the noise
  each shows); ``b6-cauchy`` -- with a Cauchy loss as well;
* ``LEVEL+compliance`` (e.g. ``a+compliance``, ``b+compliance``) -- the same on the model
  with joint compliance under gravity (torques from the URDF's inertials): ``a`` frees the
  group ``compliance`` too, ``b`` (complete) includes it anyway.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from viscal.calibrate.engine import Options, calibrate_set
from viscal.calibrate.selection import select
from viscal.capture.importcsv import import_csv, parse_mapping
from viscal.robots.urdf import model_from_urdf

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago-eye-hand"
MAP = "x=x1,y=y1,z=z1,rx=phix1,ry=phiy1,rz=phiz1"


def _strip_pose(cs):
    out = cs.subset(np.arange(len(cs)))
    for k in ("rx", "ry", "rz"):
        out.quality.pop(k, None)
    return out


def rms_error(model, cs) -> float:
    d = np.linalg.norm(model.predict(cs.joints).points - cs.measured, axis=1)
    return float(np.sqrt(np.mean(d ** 2)))


A_FREE = ["offsets", "camera", "target"]
LEVELS = {  # name: (free groups or None for complete, pose measurements, options, vision group)
    "a": (A_FREE, False, Options(), False),
    "a-nopriors": (A_FREE, False, Options(priors=False), False),
    "a_vision": (A_FREE + ["vision"], False, Options(), True),
    "b": (None, False, Options(), True),
    "b-novision": (None, False, Options(), False),
    "b-nopriors": (None, False, Options(priors=False), True),
    "b-all": (None, False, Options(choose=False), True),
    "a6": (A_FREE, True, Options(), False),
    "b6": (None, True, Options(), True),
    "b6-cauchy": (None, True, Options(loss="cauchy"), True),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--levels", default="a,b,a6,b6",
                    help=f"of {', '.join(LEVELS)}, each optionally with +compliance")
    args = ap.parse_args()
    models = {(c, v): model_from_urdf(DATA / "tiago_hey5.urdf", "xtion_rgb_optical_frame",
                                      "hand_tool_link", target_pose=True, compliance=c, vision=v)
              for c in (False, True) for v in (False, True)}
    model = models[(False, False)]
    data = import_csv(DATA / "palhey5_401.csv", model, parse_mapping(MAP), orientation="rpy")
    perm = np.random.default_rng(args.seed).permutation(len(data))
    folds = np.array_split(perm, args.folds)
    nominal = rms_error(model, data)
    print(f"TIAGo, {len(data)} samples, {args.folds}-fold CV (seed {args.seed}); nominal URDF with "
          f"the target at the hand frame origin: {nominal * 1000:.1f} mm RMS\n")
    print("| level | free | train RMS (all / inliers) mm | held-out RMS mm | predicted held-out "
          "(CV: random / regions) mm | rejected (train) | s per solve |")
    print("|---|---|---|---|---|---|---|")
    for level in args.levels.split(","):
        base, _, extra = level.partition("+")
        if base not in LEVELS or extra not in ("", "compliance"):
            raise SystemExit(f"unknown level {level!r} (of {', '.join(LEVELS)}, each optionally "
                             "with +compliance)")
        free, pose, opts, vision = LEVELS[base]
        model = models[(bool(extra), vision)]
        if free and extra:
            free = free + ["compliance"]
        train_all, train_in, test, times, nfree, nrej, pred = [], [], [], [], [], [], []
        for k in range(args.folds):
            test_idx = folds[k]
            train_idx = np.concatenate([f for j, f in enumerate(folds) if j != k])
            tr, te = data.subset(np.sort(train_idx)), data.subset(np.sort(test_idx))
            if not pose:
                tr = _strip_pose(tr)
            sel = select(model, "custom", free=free) if free else select(model, "complete")
            t = time.perf_counter()
            res = calibrate_set(model, tr, "custom" if free else "complete", sel, opts)
            times.append(time.perf_counter() - t)
            train_all.append(res.after["rms"])
            train_in.append(res.after_inliers["rms"])
            test.append(rms_error(res.model, te))
            nfree.append(res.n_free)
            nrej.append(len(res.rejected))
            pr = res.predicted or {}
            pred.append((pr.get("rms", float("nan")), (pr.get("regions") or {}).get("rms", float("nan"))))
        print(f"| {level} | {statistics.median(nfree):.0f} | {np.mean(train_all) * 1000:.1f} / "
              f"{np.mean(train_in) * 1000:.1f} | {np.mean(test) * 1000:.1f} "
              f"(folds {', '.join(f'{v * 1000:.1f}' for v in test)}) | {np.mean([p[0] for p in pred]) * 1000:.1f} / {np.mean([p[1] for p in pred]) * 1000:.1f} | "
              f"{np.mean(nrej):.0f} | {statistics.median(times):.2f} |", flush=True)


if __name__ == "__main__":
    main()
