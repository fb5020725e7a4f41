"""Which matcher model for the simulated head: real OpenCV SGBM on rendered textured pairs,
or the parametric SGBM-like model of ``StereoNoise.sgbm_like()`` on rendered depth?

On the same random scenes (fixture at 0.5-1.5 m, ``random_scene``; the rig ideal, so only
the matcher differs) it measures, for each path: time per frame (render + match), the
disparity error on the fixture's pixels (robust sigma and median = bias), the BallFinder's
centre error (median, p90, mean z = bias) and its valid rate; the first simulator's white
noise (``StereoNoise()``) for reference.

    .venv/bin/python bench/vision/head.py --frames 40 [--skip-real]

The scenes and each path's noise draws do not depend on which paths run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import CAM, R, machine
from viscal.sim.scene import FIXTURE, StereoNoise, perturbed_seed, random_scene, render_depth, \
    render_stereo_pair
from viscal.vision.ballfinder import BallFinder, DepthNoiseModel
from viscal.vision.camera import StereoRig
from viscal.vision.depth import SGBMParams, stereo_depth


ORDER = ("real SGBM", "SGBM-like model", "white 0.1 px (old)")


def _summary(name, rows, times):
    rows = np.array(rows, dtype=float) if rows else np.zeros((0, 4))
    valid = rows[:, 0] > 0 if len(rows) else np.zeros(0, bool)
    e = rows[valid, 1] * 1e3
    ez = rows[valid, 2] * 1e3
    dsig = np.nanmedian(rows[:, 3]) if len(rows) else float("nan")
    dbias = np.nanmedian(rows[:, 4]) if len(rows) else float("nan")
    print(f"| {name} | {1e3 * np.median(times):.0f} | {dsig:.3f} | {dbias:+.3f} | "
          f"{valid.sum()}/{len(rows)} | {np.median(e):.2f} | {np.percentile(e, 90):.2f} | "
          f"{ez.mean():+.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--skip-real", action="store_true",
                    help="leave out real SGBM (12 s per frame on a loaded machine)")
    args = ap.parse_args()
    rig = StereoRig(CAM, 0.07)
    sgbm = SGBMParams(num_disparities=96, block_size=5)
    model_sgbm = StereoNoise.sgbm_like(0.07)
    finders = {
        "real SGBM": BallFinder(CAM, R, noise=DepthNoiseModel.from_stereo(CAM.fx, 0.07, 0.25),
                                ring_px=(3.5, 7.0)),
        "SGBM-like model": BallFinder(CAM, R, noise=DepthNoiseModel.from_stereo_noise(
            CAM.fx, model_sgbm)),
        "white 0.1 px (old)": BallFinder(CAM, R, noise=DepthNoiseModel.from_stereo(CAM.fx, 0.07,
                                                                                  0.1)),
    }
    if args.skip_real:
        del finders["real SGBM"]
    rows = {k: [] for k in finders}
    times = {k: [] for k in finders}
    rng = np.random.default_rng(args.seed)
    for _ in range(args.frames):
        scene = random_scene(rng, CAM, fixture_radius=R, occlusion_probability=0.0)
        seed = perturbed_seed(rng, scene.fixture_center, (0.05, 0.15))
        frame_seed = int(rng.integers(1 << 31))
        for k, (name, f) in enumerate(finders.items()):
            sub = np.random.default_rng([frame_seed, len(ORDER) + ORDER.index(name)])
            t0 = time.perf_counter()
            if name == "real SGBM":
                left, right, truth = render_stereo_pair(scene, rig, sub)
                depth = stereo_depth(left, right, rig, sgbm)
            else:
                noise = model_sgbm if name == "SGBM-like model" else StereoNoise(0.07)
                depth, truth = render_depth(scene, CAM, sub, noise)
            times[name].append(time.perf_counter() - t0)
            m = (truth.labels == FIXTURE) & np.isfinite(depth) & np.isfinite(truth.depth)
            if m.sum() > 20:
                de = rig.depth_to_disparity(depth[m]) - rig.depth_to_disparity(truth.depth[m])
                dsig = 1.4826 * np.median(np.abs(de - np.median(de)))
                dbias = float(np.median(de))
            else:
                dsig = dbias = float("nan")
            res = f.find(depth, seed)
            e = res.center - scene.fixture_center if res.valid else np.full(3, np.nan)
            rows[name].append((float(res.valid), np.linalg.norm(e), e[2], dsig, dbias))
    print(f"# matcher models, {args.frames} random scenes (0.5-1.5 m, no occluder), ideal rig; "
          f"{machine()}\n")
    print("| depth path | ms / frame | disparity σ on fixture (px) | disparity bias (px) | "
          "valid | centre error median (mm) | p90 (mm) | mean z error (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in finders:
        _summary(name, rows[name], times[name])


if __name__ == "__main__":
    main()
