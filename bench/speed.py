"""How long does a TIAGo calibration take with priors and cross-validation? (on demand)

    .venv/bin/python bench/speed.py [--repeats 5]

The real TIAGo data (401 samples, point measurements; ``bench/tiago.py``), the whole
calibration call (``calibrate_set``: identifiability, MAP solve, outlier loop, posterior,
the cross-validated predicted error; complete mode its whole ladder), median and minimum
wall-clock seconds over ``--repeats`` runs on this machine. The baseline, measured in the
same run, is the same call with plain least squares and no cross-validation
(``Options(priors=False, folds=0)``; complete then frees every identifiable parameter, as
before issue 11). FIGAROH's times are from its own run (``bench/README.md``, 2026-12-14):
6.31 s per solve at its joint-offset level, 12.03 s at its full level.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiago import DATA, MAP, _strip_pose  # noqa: E402

from viscal.calibrate.engine import Options, calibrate_set  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.capture.importcsv import import_csv, parse_mapping  # noqa: E402
from viscal.robots.urdf import model_from_urdf  # noqa: E402


def timed(fn, repeats):
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out), min(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    model = model_from_urdf(DATA / "tiago_hey5.urdf", "xtion_rgb_optical_frame", "hand_tool_link",
                            target_pose=True)
    data = _strip_pose(import_csv(DATA / "palhey5_401.csv", model, parse_mapping(MAP),
                                  orientation="rpy"))
    print("| level | with priors + CV: median / min s | baseline (no priors, no CV): median / "
          "min s | ratio (medians) | FIGAROH s per solve (its run) |")
    print("|---|---|---|---|---|")
    for name, mode, free, figaroh in (("offsets + camera + target", "custom",
                                       ["offsets", "camera", "target"], 6.31),
                                      ("complete (ladder)", "complete", None, 12.03)):
        sel = select(model, mode, free=free)
        new = timed(lambda: calibrate_set(model, data, mode, sel, Options()), args.repeats)
        old = timed(lambda: calibrate_set(model, data, mode, sel,
                                          Options(priors=False, folds=0)), args.repeats)
        print(f"| {name} | {new[0]:.2f} / {new[1]:.2f} | {old[0]:.2f} / {old[1]:.2f} | "
              f"{new[0] / old[0]:.2f} | {figaroh:.2f} |", flush=True)


if __name__ == "__main__":
    main()
