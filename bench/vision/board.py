"""Board targets (issue 15): pose error against the PnP Cramer-Rao bound, detection rate and
time per frame, on boards rendered by :mod:`viscal.sim.board`.

    PYTHONPATH=src .venv/bin/python bench/vision/board.py [--frames 30] [--seed 0] [--json OUT]

Camera: 1024 x 768 px, f = 900 px (a 59 deg horizontal field of view), no distortion.
Boards (sizes in m): chessboard 6 x 9 squares of 0.03; ChArUco 5 x 7 squares of 0.04 with
0.03 markers (DICT_4X4_50); AprilTag grid 3 x 4 markers of 0.05, 0.01 apart
(DICT_APRILTAG_36h11); ArUco grid the same with DICT_4X4_50. Poses: the centre at a
distance uniform in 0.4-1.5 m, the normal tilted up to 50 deg from the optical axis, any
turn about it, the whole pattern in the central 90 % of the image. Image model: 0.7 px
blur, read noise 1.5 and shot noise 0.02 grey levels^2 per level, 8-bit, random
background and illumination (see the renderer).

Per detected frame, against the truth the renderer used:

* ``sigma_c``: RMS error of the detected corners (px per coordinate) against their true
  projections;
* the Cramer-Rao bound of the pose given those corners, ``CRB = sigma_c^2 (J^T J)^-1`` at
  the true pose (:func:`viscal.vision.targets.cramer_rao`);
* ratios ``|position error| / sqrt(trace CRB_pos)`` and ``|rotation error| /
  sqrt(trace CRB_rot)`` (rotation error ``log(R R_true^T)``), medians over frames (an
  efficient, unbiased estimator gives ~0.9);
* the reported covariance against the error: median ``sqrt(e^T Cov^-1 e / 6)`` (~0.94 if
  the covariance is right).

Time: our whole ``detect`` (grey conversion, OpenCV's detector, ordering / edge
refinement, PnP, covariance) against OpenCV's detector call alone on the same grey image.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from viscal.sim.board import BoardRenderer, random_pose
from viscal.vision.camera import PinholeCamera
from viscal.vision.targets import board_from_dict, cramer_rao, make_target
from viscal.vision.targets.base import to_gray
from viscal.vision.targets.pnp import rotation_error

CAMERA = PinholeCamera(1024, 768, 900.0, 900.0, 511.5, 383.5, name="bench")
BOARDS = {
    "chessboard": dict(kind="chessboard", rows=6, cols=9, square=0.03),
    "charuco": dict(kind="charuco", rows=5, cols=7, square=0.04, marker=0.03,
                    dictionary="DICT_4X4_50"),
    "apriltag grid": dict(kind="grid", rows=3, cols=4, marker=0.05, separation=0.01,
                          dictionary="DICT_APRILTAG_36h11"),
    "aruco grid": dict(kind="grid", rows=3, cols=4, marker=0.05, separation=0.01,
                       dictionary="DICT_4X4_50"),
}
BINS = ((0.4, 0.8), (0.8, 1.2), (1.2, 1.5))


def opencv_call(target):
    """OpenCV's own detector call for ``target`` (what the timing compares against)."""
    import cv2

    kind = target.board.kind
    if kind == "chessboard":
        return lambda g: cv2.findChessboardCornersSB(g, target.pattern, flags=target.flags)
    if kind == "charuco":
        return target.detector.detectBoard
    return target.detector.detectMarkers


def run(name: str, spec: dict, frames: int, seed: int) -> dict:
    board = board_from_dict(spec)
    renderer = BoardRenderer(board, CAMERA)
    target = make_target(board, CAMERA)
    raw = opencv_call(target)
    rng = np.random.default_rng([seed, len(name)])
    rows = []
    for _ in range(frames):
        t, R = random_pose(rng, board, CAMERA, distance=(0.4, 1.5))
        from scipy.spatial.transform import Rotation
        r_true = Rotation.from_matrix(R).as_rotvec()
        img = renderer.render(t, R, rng)
        gray = to_gray(img)
        t0 = time.perf_counter()
        raw(gray)
        t_cv = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = target.detect(img)
        t_ours = time.perf_counter() - t0
        row = {"z": float(t[2]), "valid": bool(res.valid), "reason": res.reason,
               "t_cv": t_cv, "t_ours": t_ours}
        if res.valid:
            true_px = CAMERA.project(res.object_points @ R.T + t)
            sc = float(np.sqrt(np.mean((res.image_points - true_px) ** 2)))
            crb = cramer_rao(res.object_points, t, r_true, CAMERA, sc)
            e = np.concatenate([res.position - t, rotation_error(res.rotvec, r_true)])
            row.update(
                n=res.n_corners, sigma_c=sc, sigma_fit=res.sigma_px,
                err_pos=float(np.linalg.norm(e[:3])), err_rot=float(np.linalg.norm(e[3:])),
                crb_pos=float(np.sqrt(np.trace(crb[:3, :3]))),
                crb_rot=float(np.sqrt(np.trace(crb[3:, 3:]))),
                maha_crb=float(np.sqrt(e @ np.linalg.solve(crb, e) / 6)),
                maha_cov=float(np.sqrt(e @ np.linalg.solve(res.cov, e) / 6)))
        rows.append(row)
    return {"board": name, "spec": spec, "rows": rows}


def summary(result: dict) -> dict:
    rows = result["rows"]
    ok = [r for r in rows if r["valid"]]

    def med(key, scale=1.0):
        return float(np.median([r[key] for r in ok]) * scale) if ok else math.nan

    rate = {f"{a:g}-{b:g}": (sum(r["valid"] for r in rows if a <= r["z"] < b + 1e-9),
                             sum(1 for r in rows if a <= r["z"] < b + 1e-9)) for a, b in BINS}
    return {"board": result["board"], "frames": len(rows), "detected": len(ok), "rate": rate,
            "sigma_c_px": med("sigma_c"), "err_pos_mm": med("err_pos", 1e3),
            "crb_pos_mm": med("crb_pos", 1e3), "err_rot_deg": med("err_rot", 180 / math.pi),
            "crb_rot_deg": med("crb_rot", 180 / math.pi),
            "ratio_pos": float(np.median([r["err_pos"] / r["crb_pos"] for r in ok])) if ok else math.nan,
            "ratio_rot": float(np.median([r["err_rot"] / r["crb_rot"] for r in ok])) if ok else math.nan,
            "maha_crb": med("maha_crb"), "maha_cov": med("maha_cov"),
            "ms_ours": float(np.median([r["t_ours"] for r in rows]) * 1e3),
            "ms_opencv": float(np.median([r["t_cv"] for r in rows]) * 1e3)}


def table(sums: list[dict]) -> str:
    head = ("| board | detected (0.4-0.8 / 0.8-1.2 / 1.2-1.5 m) | corner error px | position "
            "error / CRB mm | ratio | rotation error / CRB deg | ratio | Mahalanobis vs CRB | "
            "vs reported cov | ms ours | ms OpenCV call |\n|" + " --- |" * 11)
    lines = [head]
    for s in sums:
        rate = " / ".join(f"{a}/{b}" for a, b in s["rate"].values())
        lines.append(
            f"| {s['board']} | {s['detected']}/{s['frames']} ({rate}) | {s['sigma_c_px']:.3f} | "
            f"{s['err_pos_mm']:.3f} / {s['crb_pos_mm']:.3f} | {s['ratio_pos']:.2f} | "
            f"{s['err_rot_deg']:.4f} / {s['crb_rot_deg']:.4f} | {s['ratio_rot']:.2f} | "
            f"{s['maha_crb']:.2f} | {s['maha_cov']:.2f} | {s['ms_ours']:.1f} | {s['ms_opencv']:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--boards", default=",".join(BOARDS))
    ap.add_argument("--json")
    args = ap.parse_args()
    results = [run(n, BOARDS[n], args.frames, args.seed) for n in args.boards.split(",")]
    sums = [summary(r) for r in results]
    print(table(sums))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": sums, "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
