"""Is the BallFinder's ``center_cov`` right? Monte Carlo against rendered frames.

1. **Fixed scenes** (a fixture in front of a wall at 0.4-1.2 m): the same scene rendered
   ``--repeats`` times with fresh noise of the head (default the SGBM-like one, ideal rig);
   the spread of the found centres against the mean reported covariance *without* its
   common-mode term (for one fixed scene the matcher's bias is the same in every frame,
   so it is not in this spread). Ratios empirical / reported sigma per axis of the eye
   frame and along the viewing ray; also what a white-noise covariance (gain 1) would say.
2. **Random scenes** (``random_scene``, 0.5-1.5 m): the error against the truth normalised
   by the full reported covariance: mean ``e' C^-1 e`` (3 if consistent) and the share of
   frames inside the 95 % ellipsoid (``e' C^-1 e < 7.81``).

    .venv/bin/python bench/vision/covariance.py --repeats 60 --frames 200
"""

from __future__ import annotations

import argparse

import numpy as np

from common import CAM, R, machine
from viscal.sim.scene import Plane, Scene, StereoNoise, perturbed_seed, random_scene, \
    render_depth
from viscal.vision.ballfinder import BallFinder, DepthNoiseModel


def fixed_scene_check(noise: StereoNoise, center, repeats: int, seed: int) -> dict:
    """Spread of the centre over ``repeats`` renders of one scene vs the reported
    covariance (fit part, and what gain 1 would give)."""
    model = DepthNoiseModel.from_stereo_noise(CAM.fx, noise)
    f = BallFinder(CAM, R, noise=model)
    c = np.asarray(center, float)
    scene = Scene(c, R, floor=Plane(np.array([0.0, 0.0, -1.0]), -(c[2] + 0.4)))
    rng = np.random.default_rng(seed)
    cs, covs = [], []
    for _ in range(repeats):
        depth, _ = render_depth(scene, CAM, rng, noise)
        res = f.find(depth, c + np.array([0.03, -0.02, 0.04]))
        if res.valid:
            cs.append(res.center)
            covs.append(res.center_cov)
    cs, covs = np.array(cs), np.array(covs)
    ray = c / np.linalg.norm(c)
    s = model.common_sigma(c[2]) * np.linalg.norm(c) / c[2]
    fit = covs.mean(axis=0) - s * s * np.outer(ray, ray)
    emp = np.cov(cs.T)
    return {"n": len(cs), "emp_sigma": np.sqrt(np.diag(emp)), "rep_sigma": np.sqrt(np.diag(fit)),
            "emp_ray": float(np.sqrt(ray @ emp @ ray)), "rep_ray": float(np.sqrt(ray @ fit @ ray)),
            "white_sigma": np.sqrt(np.diag(fit) / model.correlation_gain),
            "bias": cs.mean(axis=0) - c}


def random_scene_check(noise: StereoNoise, frames: int, seed: int) -> dict:
    model = DepthNoiseModel.from_stereo_noise(CAM.fx, noise)
    f = BallFinder(CAM, R, noise=model)
    rng = np.random.default_rng(seed)
    nees, depth_z = [], []
    for _ in range(frames):
        scene = random_scene(rng, CAM, fixture_radius=R, occlusion_probability=0.0)
        depth, _ = render_depth(scene, CAM, rng, noise)
        res = f.find(depth, perturbed_seed(rng, scene.fixture_center, (0.05, 0.15)))
        if res.valid:
            e = res.center - scene.fixture_center
            nees.append(float(e @ np.linalg.solve(res.center_cov, e)))
            depth_z.append(scene.fixture_center[2])
    nees = np.array(nees)
    return {"n": len(nees), "mean": float(nees.mean()), "median": float(np.median(nees)),
            "in95": float((nees < 7.81).mean())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=60)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    print(f"# BallFinder covariance vs Monte Carlo; {machine()}\n")
    for name, noise in (("SGBM-like head", StereoNoise.sgbm_like(0.07)),
                        ("white 0.1 px head", StereoNoise(0.07))):
        print(f"## {name}\n")
        print("| centre (m) | valid | empirical σ x, y, z (mm) | reported σ x, y, z (mm) | "
              "along the ray emp / rep (mm) | white-noise σ z (mm) | mean bias z (mm) |")
        print("|---|---|---|---|---|---|---|")
        for c in ((0.05, -0.03, 0.4), (-0.1, 0.05, 0.7), (0.1, 0.1, 1.0), (-0.05, 0.0, 1.2)):
            r = fixed_scene_check(noise, c, args.repeats, args.seed)
            f3 = lambda v: ", ".join(f"{1e3 * x:.3f}" for x in v)  # noqa: E731
            print(f"| {c} | {r['n']}/{args.repeats} | {f3(r['emp_sigma'])} | "
                  f"{f3(r['rep_sigma'])} | {1e3 * r['emp_ray']:.3f} / {1e3 * r['rep_ray']:.3f} | "
                  f"{1e3 * r['white_sigma'][2]:.3f} | {1e3 * r['bias'][2]:+.3f} |")
        r = random_scene_check(noise, args.frames, args.seed)
        print(f"\nrandom scenes: {r['n']} valid of {args.frames}; e' C^-1 e mean {r['mean']:.2f} "
              f"(3 if consistent), median {r['median']:.2f} (2.37), inside the 95 % ellipsoid "
              f"{100 * r['in95']:.0f} %\n")


if __name__ == "__main__":
    main()
