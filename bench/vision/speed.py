"""Speed of the BallFinder against RANSAC sphere fits on the same frames, in the same run.

All start from the same depth image and seed. The baselines get the same preprocessing as the
BallFinder's stage 2 (the window around the seed, back-projection, the pruning sphere), then a
random subset of at most ``--subset`` points (the BallFinder votes with at most 4000), then

* ``pyransac3d.Sphere().fit`` (free radius, as that library fits it; ``--thresh``,
  ``--iterations``);
* a known-radius RANSAC written here in vectorised numpy (3-point hypotheses: the two centres
  at distance r from three points, the one farther from the camera; inliers within
  ``--thresh``; then a known-radius least-squares polish on the inliers), as the stronger,
  fairer baseline.

Neither baseline has a validity flag, so their errors are over all frames. Frames as in
robustness.py. Times are wall-clock medians per frame (the BallFinder: best of 3 runs per
frame; the baselines: 1 run) on a shared 2-core machine, with CPU time beside them: read the
ratios, not the absolute numbers.

    .venv/bin/python bench/vision/speed.py --frames 200
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import CAM, R, finder, frames, machine


def prune(depth, seed, radius):
    win = CAM.sphere_window(seed, radius)
    u0, v0, u1, v1 = win
    Z = depth[v0:v1, u0:u1].astype(np.float64)
    rays = CAM.pixel_rays()[v0:v1, u0:u1]
    P = np.stack([rays[..., 0] * Z, rays[..., 1] * Z, Z], axis=-1)
    with np.errstate(invalid="ignore"):
        m = np.sum((P - seed) ** 2, axis=-1) < radius * radius
    return P[m]


def known_radius_ransac(pts: np.ndarray, r: float, thresh: float, hypotheses: int,
                        rng: np.random.Generator) -> np.ndarray:
    """Vectorised RANSAC for a sphere of known radius; returns the centre (NaN if none)."""
    n = len(pts)
    if n < 3:
        return np.full(3, np.nan)
    idx = rng.integers(0, n, (hypotheses, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    ab, ac = b - a, c - a
    nrm = np.cross(ab, ac)
    n2 = np.einsum("ij,ij->i", nrm, nrm)
    ok = n2 > 1e-14
    # circumcentre of the triangle
    cc = a + (np.cross(nrm, ab) * np.einsum("ij,ij->i", ac, ac)[:, None]
              + np.cross(ac, nrm) * np.einsum("ij,ij->i", ab, ab)[:, None]) / (
                  2 * np.where(ok, n2, 1.0)[:, None])
    rho2 = np.einsum("ij,ij->i", cc - a, cc - a)
    ok &= rho2 < r * r
    h = np.sqrt(np.clip(r * r - rho2, 0, None))
    un = nrm / np.sqrt(np.where(ok, n2, 1.0))[:, None]
    cand = np.stack([cc + h[:, None] * un, cc - h[:, None] * un], axis=1)   # (H, 2, 3)
    far = np.argmax(cand[:, :, 2], axis=1)                                  # away from camera
    centres = cand[np.arange(hypotheses), far][ok]
    if len(centres) == 0:
        return np.full(3, np.nan)
    d = np.linalg.norm(pts[None, :, :] - centres[:, None, :], axis=2)        # (H', n)
    score = (np.abs(d - r) < thresh).sum(axis=1)
    cbest = centres[int(np.argmax(score))]
    for _ in range(10):                                                     # LS polish
        diff = pts - cbest
        dist = np.linalg.norm(diff, axis=1)
        inl = np.abs(dist - r) < thresh
        if inl.sum() < 4:
            break
        J = -diff[inl] / dist[inl, None]
        step = np.linalg.lstsq(J, -(dist[inl] - r), rcond=None)[0]
        cbest = cbest + step
        if np.linalg.norm(step) < 1e-7:
            break
    return cbest


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--thresh", type=float, default=0.005, help="RANSAC inlier threshold (m)")
    ap.add_argument("--iterations", type=int, default=1000, help="pyransac3d iterations")
    ap.add_argument("--hypotheses", type=int, default=500, help="known-radius RANSAC")
    ap.add_argument("--subset", type=int, default=3000, help="points given to the baselines")
    args = ap.parse_args()
    import pyransac3d

    f = finder()
    ours, base, ours_err, base_err, base_r, ours_cpu = [], [], [], [], [], []
    kr, kr_err = [], []
    n_valid = 0
    for i, depth, truth, scene, seed in frames(args.frames, args.seed):
        c = scene.fixture_center
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            c0 = time.process_time()
            res = f.find(depth, seed)
            times.append(time.perf_counter() - t0)
            ours_cpu.append(time.process_time() - c0)
        ours.append(min(times))
        if res.valid:
            n_valid += 1
            ours_err.append(np.linalg.norm(res.center - c))
        rng = np.random.default_rng(i)
        np.random.seed(i)                      # pyransac3d draws from numpy's global state
        t0 = time.perf_counter()
        pts = prune(depth, seed, f.params.seed_error + 1.5 * R)
        if len(pts) > args.subset:
            pts = pts[rng.choice(len(pts), args.subset, replace=False)]
        t_prep = time.perf_counter() - t0
        t0 = time.perf_counter()
        if len(pts) >= 4:
            center, radius, _inl = pyransac3d.Sphere().fit(pts, thresh=args.thresh,
                                                            maxIteration=args.iterations)
        else:
            center, radius = [np.nan] * 3, np.nan
        base.append(t_prep + time.perf_counter() - t0)
        base_err.append(np.linalg.norm(np.asarray(center, float) - c))
        base_r.append(radius)
        t0 = time.perf_counter()
        ck = known_radius_ransac(pts, R, args.thresh, args.hypotheses, rng)
        kr.append(t_prep + time.perf_counter() - t0)
        kr_err.append(np.linalg.norm(ck - c))
    ours, base, kr = np.array(ours) * 1e3, np.array(base) * 1e3, np.array(kr) * 1e3
    be, ke = np.array(base_err), np.array(kr_err)
    print(f"# speed: {args.frames} frames 640x480, seed {args.seed}; {machine()}")
    print("| method | median ms/frame | p90 ms | centre error: median / share < 1 cm | notes |")
    print("|---|---|---|---|---|")
    oe = np.array(ours_err)
    print(f"| BallFinder | {np.median(ours):.2f} | {np.percentile(ours, 90):.2f} | "
          f"{1e3 * np.median(oe):.2f} mm / {np.mean(oe < 0.01):.1%} of its {n_valid} valid "
          f"frames | valid on {n_valid}/{args.frames}; CPU median "
          f"{1e3 * np.median(ours_cpu):.2f} ms |")
    print(f"| pyransac3d Sphere (thresh {args.thresh * 1e3:g} mm, {args.iterations} it.) | "
          f"{np.median(base):.2f} | {np.percentile(base, 90):.2f} | "
          f"{1e3 * np.nanmedian(be):.1f} mm / {np.mean(be < 0.01):.1%} of all frames | "
          f"free radius: median {1e3 * np.nanmedian(base_r):.1f} mm; no validity flag |")
    print(f"| known-radius RANSAC, numpy ({args.hypotheses} hypotheses, thresh "
          f"{args.thresh * 1e3:g} mm) | {np.median(kr):.2f} | {np.percentile(kr, 90):.2f} | "
          f"{1e3 * np.nanmedian(ke):.1f} mm / {np.mean(ke < 0.01):.1%} of all frames | "
          f"no validity flag |")
    print(f"- ratio of medians, pyransac3d / BallFinder: {np.median(base) / np.median(ours):.1f}x;"
          f" known-radius RANSAC / BallFinder: {np.median(kr) / np.median(ours):.1f}x")


if __name__ == "__main__":
    main()
