"""Accuracy of the BallFinder against the known-radius least-squares (Cramer-Rao) bound.

Rendered 640x480 depth, fixture at 0.5-1.5 m held by a hand in front of a floor, with white
disparity noise (sigma_d = 0.1 px, B = 7 cm: sigma_z = 2.7 mm at 1 m), dropouts and holes; no
occluder, no distractors (this measures accuracy, robustness.py measures the rest). The bound
is computed for exactly the points the fit used, along their pixel rays.

    .venv/bin/python bench/vision/accuracy.py --frames 300
"""

from __future__ import annotations

import argparse

import numpy as np

from common import MODEL, R, crb, finder, frames, machine, median_norm


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    f = finder()
    rng = np.random.default_rng(0)
    rows = []
    for i, depth, truth, scene, seed in frames(args.frames, args.seed, occlusion_probability=0.0,
                                              n_distractors=0):
        res = f.find(depth, seed)
        if not res.valid:
            continue
        cov, n = crb(res.inlier_points, scene.fixture_center, R, MODEL)
        err = float(np.linalg.norm(res.center - scene.fixture_center))
        err_h = float(np.linalg.norm(res.center_hough - scene.fixture_center))
        rows.append((scene.fixture_center[2], err, median_norm(cov, rng), np.trace(cov),
                     err_h, res.n_points))
    a = np.array(rows)
    print(f"# accuracy: {len(a)} valid of {args.frames} frames; {machine()}")
    print("| depth (m) | frames | points (median) | median error (mm) | median bound (mm) | "
          "ratio median/bound | RMS ratio | Hough-only median (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for lo, hi in ((0.5, 0.833), (0.833, 1.167), (1.167, 1.5), (0.5, 1.5)):
        m = (a[:, 0] >= lo) & (a[:, 0] < hi + 1e-9)
        b = a[m]
        med_e, med_b = np.median(b[:, 1]), np.median(b[:, 2])
        rms_ratio = np.sqrt(np.mean(b[:, 1] ** 2) / np.mean(b[:, 3]))
        print(f"| {lo:.2f}-{hi:.2f} | {m.sum()} | {np.median(b[:, 5]):.0f} | {med_e * 1e3:.3f} | "
              f"{med_b * 1e3:.3f} | {med_e / med_b:.2f} | {rms_ratio:.2f} | "
              f"{np.median(b[:, 4]) * 1e3:.2f} |")


if __name__ == "__main__":
    main()
