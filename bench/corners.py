"""Corner residual vs pose residual on a real Franka Panda eye-in-hand set (ChArUco board,
joint angles, factory intrinsics), in leave-one-out over all views.

    python bench/corners.py /path/to/franka-handeye [--free offsets,camera,target]
                            [--intrinsics] [--solver sparse|dense] [--folds K]

The dataset is github kvasios/franka-handeye at commit 0b9fe295 (the last that holds its
images): ``data/captured-data/pose_*/image.png`` with ``data.json`` (``joint_pose`` rad,
``camera_intrinsics``, ``dist_coeffs``), ``config/calibration_board_parameters.yaml``
(ChArUco 5 x 7, squares 34 mm, markers 28 mm; DICT_6X6_250 as its scripts say). It ships
no licence: this script reads it from the path given and writes only to a temporary
folder (never into the repository). The robot model is viscal's Panda URDF
(``viscal/data/panda/panda_eye_in_hand.urdf``) with the camera on the flange and the board
in the world, both mounts free (their starts from the closed form).

Printed: for the pose-residual and the corner-residual fit, the held-out board pose
translation RMS (mm), rotation RMS (deg) and corner reprojection RMS (px), and the times.

    python bench/corners.py --solvers [--views 12,50,200]

times the corner fit's solvers (schur, dense, sparse) on simulated Panda sets instead
(tests/test_corners.py's projected corners, 0.3 px, 0.05 deg joint noise per view; one
solve with the noise fixed).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def build_set(root: Path, out: Path):
    """The set and its corner sidecar from the dataset at ``root``, written under ``out``."""
    import yaml

    from viscal.capture.boards import detect_images
    from viscal.sim.panda import panda_urdf
    from viscal.robots.urdf import model_from_urdf
    from viscal.vision.camera import PinholeCamera
    from viscal.vision.targets import board_from_dict

    params = yaml.safe_load((root / "config" / "calibration_board_parameters.yaml").read_text())
    cols, rows = params["board_size"]
    board = board_from_dict(dict(kind="charuco", rows=rows, cols=cols,
                                 square=float(params["square_length"]),
                                 marker=float(params["marker_length"]),
                                 dictionary="DICT_6X6_250"))
    views = sorted((root / "data" / "captured-data").glob("pose_*"))
    meta = [json.loads((v / "data.json").read_text()) for v in views]
    k = np.asarray(meta[0]["camera_intrinsics"], float)
    camera = PinholeCamera(1280, 720, k[0, 0], k[1, 1], k[0, 2], k[1, 2],
                           tuple(meta[0]["dist_coeffs"]))
    model = model_from_urdf(panda_urdf("panda_eye_in_hand.urdf"), "camera_optical_frame",
                            "board_link", target_pose=True, setup="eye-in-hand",
                            camera_joint="camera_joint", target_joint="board_joint",
                            name="panda-eye-in-hand")
    names = model.joint_names
    lines = ["image," + ",".join(names)]
    for v, m in zip(views, meta):
        q = list(m["joint_pose"]) + [0.0] * (len(names) - len(m["joint_pose"]))
        lines.append(f"{v / 'image.png'}," + ",".join(f"{x:.12g}" for x in q))
    (out / "joints.csv").write_text("\n".join(lines) + "\n")
    detect_images(out / "joints.csv", model, board, camera, out=str(out / "views.csv"))
    return model, camera


def solvers(views: list[int], skip_dense_above: int = 100) -> None:
    """Time each solver on projected sets of ``views`` views (module doc)."""
    import math

    from scipy.spatial.transform import Rotation

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import test_corners as t

    from viscal.calibrate.cornerfit import fit_corners
    from viscal.calibrate.cornerset import _layout, pose_floor
    from viscal.calibrate.engine import Options, calibrate
    from viscal.calibrate.selection import select

    for n in views:
        nominal, _, q, poses, res = t._projected_set(4, math.radians(0.05), n=n)
        sel = select(nominal, "custom", ["offsets", "camera", "target"])
        opts = Options(folds=0)
        pr = calibrate(nominal, q, poses[:, :3], "custom", sel, opts, rotations=poses[:, 3:])
        model, lay, x = _layout(pr, sel, opts)
        floor = pose_floor(model, pr.model.values, q,
                           Rotation.from_rotvec(poses[:, 3:]).as_matrix(), poses[:, :3])
        for solver in ("schur", "dense", "sparse"):
            if solver == "dense" and n > skip_dense_above:
                continue
            t0 = time.perf_counter()
            f = fit_corners(model, lay, x, q, res, t.CAM, sigma_n=floor, solver=solver,
                            estimate_floor=False)
            print(f"{n:4d} views {len(res.view):5d} corners  {solver:<6} "
                  f"{time.perf_counter() - t0:7.3f} s  {f.nfev:3d} evaluations  "
                  f"training RMS {f.rms_px:.5f} px", flush=True)


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if "--solvers" in argv:
        sp = argparse.ArgumentParser()
        sp.add_argument("--solvers", action="store_true")
        sp.add_argument("--views", default="12,50,200")
        b = sp.parse_args(argv)
        solvers([int(v) for v in b.views.split(",")])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--free", default="offsets,camera,target")
    ap.add_argument("--intrinsics", action="store_true", help="also free the intrinsics")
    ap.add_argument("--solver", default="auto", choices=("auto", "sparse", "dense"))
    ap.add_argument("--folds", type=int, default=-1, help="k-fold (default: leave-one-out)")
    ap.add_argument("--every4", action="store_true",
                    help="hold out every 4th view once instead (the issue's split)")
    a = ap.parse_args(argv)
    from viscal.calibrate.cornerset import corner_stage
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.calibrate.selection import select
    from viscal.dataset import read_set

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model, camera = build_set(a.root, tmp)
        cs = read_set(tmp / "views.csv", model.joint_names)
        sel = select(model, "custom", a.free.split(","))
        opts = Options()
        t0 = time.perf_counter()
        res = calibrate_set(model, cs, "custom", sel, opts)
        t_pose = time.perf_counter() - t0
        t0 = time.perf_counter()
        n_in = int(np.asarray(res.inliers).sum())
        split = (np.arange(n_in) % 4 == 3) if a.every4 else None
        _, rep = corner_stage(res, cs, sel, opts, "corners", free_intrinsics=a.intrinsics,
                              folds=a.folds, solver=a.solver, split=split)
        t_corner = time.perf_counter() - t0
    how = "every 4th view held out" if a.every4 else \
        f"{rep.folds} folds ({'leave-one-out' if a.folds < 2 else 'k-fold'})"
    print(f"Franka eye-in-hand, {int(cs.valid.sum())} of {len(cs)} views detected; --free "
          f"{a.free}; {how}")
    print("\n".join(rep.lines()))
    print(f"  time: pose calibration {t_pose:.2f} s; corner fit + both cross-validations "
          f"{t_corner:.2f} s ({a.solver}; corner fit alone {rep.fit.nfev} evaluations)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
