"""Shared set-up of the vision benchmarks: the camera, the noise, rendered frames."""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))

from viscal.sim.scene import StereoNoise, perturbed_seed, random_scene, render_depth  # noqa: E402
from viscal.vision.ballfinder import BallFinder, DepthNoiseModel  # noqa: E402
from viscal.vision.camera import PinholeCamera  # noqa: E402

CAM = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5, name="bench")
R = 0.035                                   # fixture radius (m), about a tennis ball
NOISE = StereoNoise()                       # B = 7 cm, sigma_d = 0.1 px + dropouts etc.
MODEL = DepthNoiseModel.from_stereo(CAM.fx, NOISE.baseline, NOISE.disparity_sigma)


def finder(**over) -> BallFinder:
    return BallFinder(CAM, R, noise=MODEL, **over)


def frames(n: int, seed: int, *, noise: StereoNoise | None = NOISE, **scene_kw):
    """Yield ``(i, depth, truth, scene, seed_point)`` for ``n`` random rendered frames."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        scene = random_scene(rng, CAM, fixture_radius=R, **scene_kw)
        depth, truth = render_depth(scene, CAM, rng, noise)
        yield i, depth, truth, scene, perturbed_seed(rng, scene.fixture_center, (0.05, 0.15))


def machine() -> str:
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or "unknown CPU"
    import os

    import cv2
    return (f"{os.cpu_count()} cores ({cpu}), shared and noisy; Python "
            f"{platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}; "
            f"{date.today().isoformat()}")


def crb(points: np.ndarray, center: np.ndarray, radius: float, model: DepthNoiseModel):
    """Cramer-Rao covariance (3x3) of the centre from depth measurements along the pixel rays
    of ``points`` (each noisy in z with ``model.sigma(z)``), the sphere being known."""
    d = points / points[:, 2:3]                      # rays with d_z = 1 (t = z)
    a = np.einsum("ij,ij->i", d, d)
    b = d @ center
    q = center @ center - radius ** 2
    disc = b * b - a * q
    ok = disc > 0
    d, a, b, disc = d[ok], a[ok], b[ok], disc[ok]
    z = (b - np.sqrt(disc)) / a                      # true surface depth on this ray
    p = d * z[:, None]
    n = (p - center) / radius
    g = n / np.einsum("ij,ij->i", n, d)[:, None]     # dz / dc
    s = model.sigma(z)
    F = (g / s[:, None]).T @ (g / s[:, None])
    return np.linalg.inv(F), int(ok.sum())


def median_norm(cov: np.ndarray, rng: np.random.Generator, n: int = 4000) -> float:
    """Median of |e| for e ~ N(0, cov)."""
    L = np.linalg.cholesky(cov + 1e-30 * np.eye(3))
    return float(np.median(np.linalg.norm(rng.standard_normal((n, 3)) @ L.T, axis=1)))


def git_rev() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                              capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def timer():
    return time.perf_counter()
