"""``viscal find-ball``: run the BallFinder on one depth image; ``viscal find-board``: the
pose of a calibration board in one grey or colour image.

find-ball exit codes: 0 = a valid centre was found, 1 = the finder ran but reports no valid
centre (the reason is printed), 2 = bad input (a one-line message on stderr).
find-board: 0 = a valid pose, 2 = bad input or no board in the image (one line on stderr).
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
    _register_find_board(subparsers)


def _intrinsics(text: str, shape) -> "object":
    """A distortion-free camera of the image's size from ``fx,fy,cx,cy`` (px)."""
    from viscal.vision.camera import PinholeCamera

    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals) or vals[0] <= 0 or vals[1] <= 0:
        raise VisionError(f"--intrinsics must be fx,fy,cx,cy in px (fx, fy > 0), got {text!r}")
    return PinholeCamera(int(shape[1]), int(shape[0]), *vals)


def _find_board(args: argparse.Namespace) -> int:
    import numpy as np

    from viscal.vision.camera import load_camera
    from viscal.vision.depth import read_image
    from viscal.vision.targets import load_board, make_target

    if (args.camera is None) == (args.intrinsics is None):
        raise VisionError("give the camera: --camera CAMERA.yaml or --intrinsics fx,fy,cx,cy")
    board = load_board(args.board)
    image = read_image(args.image)
    camera = (load_camera(args.camera, rectified=args.rectified or None) if args.camera
              else _intrinsics(args.intrinsics, image.shape))
    options = {} if args.max_rms is None else {"max_rms_px": args.max_rms}
    result = make_target(board, camera, **options).detect(image, path=args.image)
    if not result.valid:
        raise VisionError(f"no board found ({result.reason}: {result.detail})", path=args.image)
    if args.json:
        print(json.dumps(result.as_dict()))
        return 0
    x, y, z = result.position
    rx, ry, rz = result.rotvec
    s = result.sigma
    print(f"board pose in the camera frame: position {x:+.4f} {y:+.4f} {z:.4f} m, rotation "
          f"vector {rx:+.4f} {ry:+.4f} {rz:+.4f} rad")
    print(f"sigma: position {s[0] * 1e3:.2f} {s[1] * 1e3:.2f} {s[2] * 1e3:.2f} mm, rotation "
          f"{np.degrees(s[3]):.3f} {np.degrees(s[4]):.3f} {np.degrees(s[5]):.3f} deg; "
          f"{result.n_corners} corners, reprojection rms {result.rms_px:.3f} px"
          + (f", found by {result.detector}" if result.detector else ""))
    if np.isfinite(result.alt_rotvec).all():
        ax, ay, az = result.alt_position
        arx, ary, arz = result.alt_rotvec
        print(f"other PnP solution (a single square: the robot's motion decides): position "
              f"{ax:+.4f} {ay:+.4f} {az:.4f} m, rotation vector {arx:+.4f} {ary:+.4f} "
              f"{arz:+.4f} rad, reprojection rms {result.alt_rms_px:.3f} px")
    return 0


def _register_find_board(subparsers) -> None:
    p = subparsers.add_parser(
        "find-board", help="the pose of a calibration board in an image (chessboard, ChArUco, "
                           "ArUco/AprilTag grid)",
        description="Detect the board described by BOARD.yaml in a grey or colour image and "
                    "print its pose in the camera optical frame (x right, y down, z forward; "
                    "m, rad) with standard deviations from the corner residuals. Exit code 0 "
                    "= a valid pose, 2 = bad input or no board in the image.")
    p.add_argument("image", metavar="IMAGE", help="8-bit (or 16-bit) grey or colour image")
    p.add_argument("--board", required=True, metavar="BOARD.yaml",
                   help="board geometry (kind, rows, cols, sizes in m, dictionary; "
                        "docs/vision.md, Board targets)")
    p.add_argument("--camera", metavar="CAMERA.yaml",
                   help="our camera YAML or a ROS camera_info YAML")
    p.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                   help="a distortion-free camera instead of --camera (px)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object "
                   "(position, rotvec, cov: 6x6 of position and rotation errors, camera frame)")
    p.add_argument("--max-rms", type=float, metavar="PX",
                   help="largest reprojection RMS of a valid pose (default 2 px)")
    p.add_argument("--rectified", action="store_true",
                   help="with a ROS camera_info: use the rectified camera (projection_matrix)")
    p.set_defaults(func=_find_board)
