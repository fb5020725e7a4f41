"""Issue 11's invariance targets: the answer must not depend on how the user names things,
and the exported URDF must not move what the data never saw (on demand).

    .venv/bin/python bench/invariance.py [--parts tiago,panda] [--folds 4] [--seed 0] [--n 60]

(i) TIAGo (``../shared/datasets/tiago-eye-hand``, the folds of ``bench/tiago.py``): the
chessboard named by ``--target-link arm_7_link`` (the link it is screwed to) and by
``hand_tool_link`` (a link fixed to it). Levels ``a`` (custom ``offsets,camera,target``)
and ``b`` (complete), point and pose measurements; held-out RMS of the 3-D position error
(mm, all held-out rows) per name, and their difference. Target: equal to 0.1 mm.

(ii) Panda eye-in-hand and eye-to-hand (``bench/handeye_sim.py``), simulated: truth =
nominal + known errors (camera mount 8 mm / 1.5 deg; + joint offsets ±0.5 deg; + board
mount 8 mm / 1.5 deg), 1 mm / 0.2 deg noise per axis, ``--n`` training configurations.
Calibrated at level ``mounts`` (custom ``camera,target``), ``a`` and ``b``; the calibrated
model and the truth are both exported into the URDF (``export_urdf``) and compared at 20
random configurations within limits: the tool centre point ``panda_grasptarget`` in the
base frame (what a user's motion planner uses; it includes the joint-offset estimates,
whose noise legitimately moves it), the same in the frame of ``panda_link7`` (the last
moving link: only corrections put on fixed joints the gripper hangs from move it), and the
largest base-frame position error over every link off the camera's and the board's paths.
Target (when only the camera was wrong): the TCP unchanged to 0.1 mm.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from handeye_sim import (SETUPS, TCP, corrected_mounts, exported_vs_truth,  # noqa: E402
                         panda, simulate, strip_pose)
from viscal.calibrate.engine import calibrate_set  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.errors import ViscalError  # noqa: E402
from viscal.sim.handeye import CASES  # noqa: E402

LEVELS = {"mounts": ["camera", "target"], "a": ["offsets", "camera", "target"], "b": None}


def fit(model, cs, level: str):
    free = LEVELS[level]
    mode = "complete" if free is None else "custom"
    return calibrate_set(model, cs, mode, select(model, mode, free=free))


# ----- (i) TIAGo ------------------------------------------------------------------------------

def tiago_heldout(target_link: str, level: str, pose: bool, folds: int = 4, seed: int = 0,
                  only_fold: int | None = None) -> list[float]:
    """Held-out RMS (m) per fold of level ``level`` with the board named by ``target_link``."""
    import tiago
    from viscal.capture.importcsv import import_csv, parse_mapping
    from viscal.robots.urdf import model_from_urdf
    model = model_from_urdf(tiago.DATA / "tiago_hey5.urdf", "xtion_rgb_optical_frame",
                            target_link, target_pose=pose)
    data = import_csv(tiago.DATA / "palhey5_401.csv", model, parse_mapping(tiago.MAP),
                      orientation="rpy")
    parts = np.array_split(np.random.default_rng(seed).permutation(len(data)), folds)
    out = []
    for k in range(folds) if only_fold is None else [only_fold]:
        train = np.sort(np.concatenate([f for j, f in enumerate(parts) if j != k]))
        tr, te = data.subset(train), data.subset(np.sort(parts[k]))
        res = fit(model, tr if pose else tiago._strip_pose(tr), level)
        out.append(tiago.rms_error(res.model, te))
    return out


def run_tiago(args) -> None:
    print(f"(i) TIAGo, 401 samples, {args.folds}-fold CV (seed {args.seed}): held-out RMS mm "
          "(mean over folds), board named by arm_7_link vs hand_tool_link\n")
    print("| level | measurements | arm_7_link | hand_tool_link | difference (target 0.1) |")
    print("|---|---|---|---|---|")
    for level in ("a", "b"):
        for pose in (False, True):
            a7 = tiago_heldout("arm_7_link", level, pose, args.folds, args.seed)
            ht = tiago_heldout("hand_tool_link", level, pose, args.folds, args.seed)
            diff = max(abs(x - y) for x, y in zip(a7, ht))
            print(f"| {level} | {'pose' if pose else 'point'} | {np.mean(a7) * 1000:.1f} "
                  f"(folds {', '.join(f'{v * 1000:.1f}' for v in a7)}) | {np.mean(ht) * 1000:.1f} "
                  f"(folds {', '.join(f'{v * 1000:.1f}' for v in ht)}) | "
                  f"{(np.mean(a7) - np.mean(ht)) * 1000:+.1f} (largest per fold {diff * 1000:.1f}) |")
    print()


# ----- (ii) Panda -----------------------------------------------------------------------------

def panda_row(setup: str, case: str, level: str, pose: bool, n: int, seed: int) -> dict:
    """Calibrate one simulated set and measure the exported URDF against the truth's."""
    nominal, truth, _, cs = simulate(setup, case, n, seed)
    model = nominal if pose else panda(setup, pose=False)
    res = fit(model, cs if pose else strip_pose(cs), level)
    base, _ = exported_vs_truth(res.model, truth, setup)
    hand, _ = exported_vs_truth(res.model, truth, setup, links=[TCP], root="panda_link7")
    return {"train": res.after["rms"], "tcp": base[TCP], "tcp7": hand[TCP],
            "worst": max(v[0] for v in base.values()), "where": corrected_mounts(res)}


def run_panda(args) -> None:
    print(f"(ii) Panda, simulated, {args.n} training configurations (seed {args.seed}), "
          "noise 1 mm / 0.2 deg per axis; exported URDF vs the truth's, 20 configurations\n")
    print("| setup | truth errors | level | meas. | train RMS mm | TCP in base mm / deg | "
          "TCP in link7 mm | worst unseen link mm | mount corrections on |")
    print("|---|---|---|---|---|---|---|---|---|")
    for setup in SETUPS:
        for case in CASES:
            for level in LEVELS:
                for pose in (True, False):
                    try:
                        r = panda_row(setup, case, level, pose, args.n, args.seed)
                    except ViscalError as exc:
                        print(f"| {setup} | {case} | {level} | {'pose' if pose else 'point'} | "
                              f"refused: {str(exc).split(' (groups')[0]} | | | | |")
                        continue
                    print(f"| {setup} | {case} | {level} | {'pose' if pose else 'point'} | "
                          f"{r['train'] * 1000:.2f} | {r['tcp'][0] * 1000:.2f} / "
                          f"{math.degrees(r['tcp'][1]):.3f} | {r['tcp7'][0] * 1000:.2f} | "
                          f"{r['worst'] * 1000:.2f} | {', '.join(r['where']) or '-'} |")
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="tiago,panda")
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, default=60, help="Panda training configurations")
    args = ap.parse_args()
    parts = args.parts.split(",")
    if "tiago" in parts:
        run_tiago(args)
    if "panda" in parts:
        run_panda(args)


if __name__ == "__main__":
    main()
