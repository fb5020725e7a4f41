"""Robustness of the BallFinder's validity flag over many rendered frames.

Each frame: the fixture (r = 35 mm) at 0.5-1.5 m held on a handle by a hand with a forearm
and upper arm, a floor, 4 clutter boxes, 2 distractor spheres of other sizes (0.45-0.75 r or
1.4-2.5 r) near it, an occluder crossing in front of it in 30 % of frames, full stereo noise
(sigma_d = 0.1 px at B = 7 cm, occlusion shadows, edge dropouts, mixed pixels, holes,
speckle), and a seed 5-15 cm off in a random direction.

"Visible" = at least half of the fixture's pixels have data and its outline is inside the
image (2 px margin). Reports valid-and-correct (< 1 cm) among visible frames and, over all
frames, valid-but-wrong (> 2 cm), which must be 0.

    .venv/bin/python bench/vision/robustness.py --frames 1000
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from dataclasses import replace

from common import CAM, NOISE, R, finder, frames, machine


def outline_inside(c: np.ndarray, margin: int = 2) -> bool:
    win = CAM.sphere_window(c, R, pad=0)
    if win is None:
        return False
    u0, v0, u1, v1 = win
    # the conservative window is larger than the outline, so this is strict
    return u0 > margin and v0 > margin and u1 < CAM.width - margin and v1 < CAM.height - margin


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--visible", type=float, default=0.5)
    ap.add_argument("--correlated", type=float, default=0.0,
                    help="share of the disparity noise variance that is spatially correlated")
    args = ap.parse_args()
    f = finder()
    n_vis = n_ok_vis = 0
    wrong_valid = []
    reasons_vis: Counter = Counter()
    reasons_all: Counter = Counter()
    valid_all = 0
    errs = []
    large = []
    by_vis = Counter()
    ok_by_vis = Counter()
    noise = replace(NOISE, correlated_fraction=args.correlated)
    for i, depth, truth, scene, seed in frames(args.frames, args.seed, noise=noise):
        res = f.find(depth, seed)
        c = scene.fixture_center
        err = float(np.linalg.norm(res.center - c)) if res.valid else float("nan")
        visible = truth.visible_fraction >= args.visible and outline_inside(c)
        bucket = min(int(truth.visible_fraction * 10), 9) / 10
        by_vis[bucket] += 1
        if res.valid:
            valid_all += 1
            errs.append(err)
            if err > 0.02:
                wrong_valid.append((i, err, res.detail))
            if err > 0.003:
                large.append((i, round(err * 1e3, 2), round(truth.visible_fraction, 2),
                              round(float(c[2]), 2), res.rank, round(res.noise_ratio, 2),
                              round(res.coverage, 2)))
            ok_by_vis[bucket] += err < 0.01
        reasons_all[res.reason or "valid"] += 1
        if visible:
            n_vis += 1
            good = res.valid and err < 0.01
            n_ok_vis += good
            if not good:
                reasons_vis[res.reason or f"valid but {err * 1e3:.1f} mm off"] += 1
    errs = np.array(errs)
    print(f"# robustness: {args.frames} frames, seed {args.seed}, correlated noise share "
          f"{args.correlated:g}; {machine()}")
    print(f"- frames with the fixture visible (>= {args.visible:.0%} of its pixels with data, "
          f"outline inside the image): {n_vis}")
    print(f"- valid and correct (< 1 cm) among them: {n_ok_vis} = {100 * n_ok_vis / n_vis:.2f} %")
    print(f"- not valid-and-correct among visible, by reason: {dict(reasons_vis)}")
    print(f"- valid over all frames: {valid_all}; valid but wrong by > 2 cm: {len(wrong_valid)}"
          f"; largest error of a valid centre: {1e3 * errs.max():.2f} mm; median "
          f"{1e3 * np.median(errs):.3f} mm")
    print(f"- all frames by result: {dict(reasons_all)}")
    print("- valid-and-correct by visible fraction: " + ", ".join(
        f"{k:.1f}-{k + 0.1:.1f}: {ok_by_vis[k]}/{by_vis[k]}" for k in sorted(by_vis)))
    errs_mm = 1e3 * errs
    print(f"- valid centres off by > 3 mm: {(errs_mm > 3).sum()}, > 5 mm: {(errs_mm > 5).sum()}, "
          f"> 1 cm: {(errs_mm > 10).sum()}")
    for w in large:
        print("  > 3 mm (frame, mm, visible, z, rank, noise ratio, coverage):", w)
    for w in wrong_valid:
        print("  WRONG", w)


if __name__ == "__main__":
    main()
