"""The full stereo path against ground truth: rendered textured pair -> OpenCV SGBM -> depth
-> BallFinder, on the scenes of robustness.py (same camera, B = 7 cm, seeds 5-15 cm off).

Honest about the matcher: SGBM's disparity is not the white noise of the depth renderer; it
pixel-locks (sub-pixel estimates pulled towards integers), fattens foreground edges and fills
holes. The finder's noise model is set from a disparity sigma (``--sigma-d``) and the measured
SGBM error on the fixture's pixels is reported beside the centre errors. SGBM fattens
foreground edges, so the continuation ring starts 3.5 px outside the outline (``--ring``).

    .venv/bin/python bench/vision/stereo.py --frames 100
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from common import CAM, NOISE, R, machine
from viscal.sim.scene import FIXTURE, perturbed_seed, random_scene, render_stereo_pair
from viscal.vision.ballfinder import BallFinder, DepthNoiseModel
from viscal.vision.camera import StereoRig
from viscal.vision.depth import SGBMParams, stereo_depth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--sigma-d", type=float, default=0.25,
                    help="disparity noise (px) assumed by the finder for SGBM depth")
    ap.add_argument("--mode", default="sgbm")
    ap.add_argument("--ring", type=float, nargs=2, default=(3.5, 7.0),
                    help="ring (px outside the outline) of the continuation check; SGBM fattens "
                         "foreground edges by about half its block, so it starts farther out "
                         "than the finder's default (1.5, 5)")
    args = ap.parse_args()
    rig = StereoRig(CAM, NOISE.baseline)
    params = SGBMParams(num_disparities=96, block_size=5, mode=args.mode)
    model = DepthNoiseModel.from_stereo(CAM.fx, rig.baseline, args.sigma_d)
    finder = BallFinder(CAM, R, noise=model, ring_px=tuple(args.ring))
    rng = np.random.default_rng(args.seed)
    t_sgbm, errs, dz, reasons, dpx = [], [], [], Counter(), []
    n_vis = ok_vis = 0
    vis_reasons: Counter = Counter()
    for i in range(args.frames):
        scene = random_scene(rng, CAM, fixture_radius=R)
        left, right, truth = render_stereo_pair(scene, rig, rng)
        seed = perturbed_seed(rng, scene.fixture_center, (0.05, 0.15))
        t0 = time.perf_counter()
        depth = stereo_depth(left, right, rig, params)
        t_sgbm.append(time.perf_counter() - t0)
        fx = truth.labels == FIXTURE
        ok = fx & np.isfinite(depth)
        if ok.sum() > 20:
            d_err = rig.depth_to_disparity(depth[ok]) - rig.depth_to_disparity(truth.depth[ok])
            dpx.append(np.median(np.abs(d_err)) * 1.4826)
        res = finder.find(depth, seed)
        reasons[res.reason or "valid"] += 1
        if truth.visible_fraction >= 0.5:
            n_vis += 1
            ok_vis += bool(res.valid and np.linalg.norm(res.center - scene.fixture_center) < 0.01)
            if not res.valid:
                vis_reasons[res.detail.split(" (")[0][:60] if res.reason == "poor_fit"
                            else res.reason] += 1
        if res.valid:
            e = res.center - scene.fixture_center
            errs.append(np.linalg.norm(e))
            dz.append(e[2])
    errs = np.array(errs) * 1e3
    print(f"# stereo path: {args.frames} frames, SGBM {params.mode} {params.num_disparities} "
          f"disparities block {params.block_size}; finder assumes sigma_d = {args.sigma_d} px, "
          f"ring_px = {tuple(args.ring)}; "
          f"{machine()}")
    print(f"- SGBM time per 640x480 pair: median {1e3 * np.median(t_sgbm):.1f} ms")
    print(f"- SGBM disparity error on fixture pixels (robust sigma per frame): median "
          f"{np.median(dpx):.3f} px")
    print(f"- frames with >= 50 % of the fixture visible: {n_vis}; valid and < 1 cm among them: "
          f"{ok_vis}; all frames by result: {dict(reasons)}")
    print(f"- visible but not valid, by reason: {dict(vis_reasons)}")
    if len(errs):
        print(f"- valid centres: {len(errs)}; error vs ground truth: median {np.median(errs):.2f} "
              f"mm, p90 {np.percentile(errs, 90):.2f} mm, max {errs.max():.2f} mm; mean z error "
              f"{1e3 * np.mean(dz):+.2f} mm; > 1 cm: {(errs > 10).sum()}, > 2 cm: "
              f"{(errs > 20).sum()}")


if __name__ == "__main__":
    main()
