"""``viscal find-ball``: run the BallFinder on one depth image.

Exit codes: 0 = a valid centre was found, 1 = the finder ran but reports no valid centre
(the reason is printed), 2 = bad input (a one-line message on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import re

from viscal.errors import VisionError

# a value such as "-0.1,0.2,1" (a seed with a negative x) is a value, not an option: argparse
# takes only plain negative numbers as values by default (numpy and OpenCV are imported in
# _find_ball, when the command runs)
_NUMBER_LIST = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?([, ]+[-+]?(\d+\.?\d*|\.\d+)"
                          r"([eE][-+]?\d+)?)*$")

__all__ = ["register"]


def _seed(text: str):
    """The seed X,Y,Z (m, eye frame) as a (3,) array."""
    import numpy as np

    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise VisionError(f"--seed must be X,Y,Z in metres (eye frame), got {text!r}")
    return np.array(vals)


def _positive(name: str, value: float | None) -> None:
    if value is not None and (not math.isfinite(value) or value <= 0):
        raise VisionError(f"{name} must be positive, got {value!r}")


def _find_ball(args: argparse.Namespace) -> int:
    from viscal.vision.ballfinder import BallFinder, BallFinderParams, DepthNoiseModel
    from viscal.vision.camera import load_camera
    from viscal.vision.depth import read_depth, read_image

    seed = _seed(args.seed)
    _positive("--radius", args.radius)
    _positive("--noise", args.noise)
    _positive("--seed-error", args.seed_error)
    _positive("--depth-scale", args.depth_scale)
    camera = load_camera(args.camera, rectified=args.rectified or None)
    depth = read_depth(args.depth, depth_scale=args.depth_scale)
    camera.check_image(depth.shape, path=args.depth, what="depth image")
    intensity = read_image(args.intensity, camera) if args.intensity else None
    params = BallFinderParams()
    over = {}
    if args.noise is not None:
        over["noise"] = DepthNoiseModel(args.noise, params.noise.sigma_min)
    if args.seed_error is not None:
        over["seed_error"] = args.seed_error
    finder = BallFinder(camera, args.radius, params, **over)
    result = finder.find(depth, seed, debug=bool(args.debug), path=args.depth)
    if args.debug:
        from viscal.vision.debug import write_debug_png

        write_debug_png(args.debug, depth, camera, result, intensity=intensity)
    if args.json:
        print(json.dumps(result.as_dict()))
    elif result.valid:
        x, y, z = result.center
        print(f"valid: centre {x:+.4f} {y:+.4f} {z:.4f} m; {result.n_points} points, rms "
              f"{result.rms * 1e3:.2f} mm, inlier ratio {result.inlier_ratio:.2f}, margin "
              f"{result.margin:.2f}")
    else:
        print(f"invalid ({result.reason}): {result.detail}")
    return 0 if result.valid else 1


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "find-ball", help="locate the spherical fixture in a depth image (BallFinder)",
        description="Locate the spherical fixture of known radius in a depth image near a seed "
                    "(the kinematic prediction), in the eye frame (x right, y down, z forward; "
                    "metres). Exit code 0 = valid centre, 1 = none valid, 2 = bad input. "
                    "A negative seed is fine: --seed -0.1,0.2,1.0.")
    p._negative_number_matcher = _NUMBER_LIST  # argparse's own test of "a negative number"
    p.add_argument("depth", metavar="DEPTH",
                   help="depth image: 16-bit PNG in mm (ROS 16UC1, 0 = none), or float "
                        ".npy / .tiff in metres (32FC1, 0/NaN = none)")
    p.add_argument("--camera", required=True, metavar="CAM.yaml",
                   help="our camera YAML or a ROS camera_info YAML (camera_calibration format)")
    p.add_argument("--seed", required=True, metavar="X,Y,Z",
                   help="predicted fixture centre in the eye frame (m)")
    p.add_argument("--radius", required=True, type=float, metavar="R",
                   help="fixture radius (m), e.g. the model's fixture.radius")
    p.add_argument("--debug", metavar="OUT.png",
                   help="write the Fig. 5 debug view (accumulator slice and projected centre)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--intensity", metavar="IMG",
                   help="8-bit image of the same camera to draw the debug view on")
    p.add_argument("--depth-scale", type=float, default=0.001, metavar="M",
                   help="metres per unit of integer depth images (default 0.001: mm)")
    p.add_argument("--noise", type=float, metavar="SIGMA_1M",
                   help="expected depth noise at 1 m (m; grows with z^2), default 0.0027")
    p.add_argument("--seed-error", type=float, metavar="M",
                   help="largest expected seed error (m), default 0.15")
    p.add_argument("--rectified", action="store_true",
                   help="with a ROS camera_info: use the rectified camera (projection_matrix)")
    p.set_defaults(func=_find_ball)
