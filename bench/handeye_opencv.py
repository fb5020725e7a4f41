"""Hand-eye against OpenCV (issue 15): viscal's calibration vs OpenCV's five
``cv2.calibrateHandEye`` methods (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS) on the same
noisy data.

    .venv/bin/python bench/handeye_opencv.py [--seeds 5] [--n 50] [--json FILE]

Data (:func:`handeye_sim.simulate`, i.e. :mod:`viscal.sim.handeye`): pybullet's Franka
Panda with a camera on the flange (eye-in-hand) or fixed in front of it (eye-to-hand) and
a board fixed in the world or on the hand; truth = nominal + the camera mount wrong by
8 mm / 1.5 deg + the board mount wrong by 8 mm / 1.5 deg + (in the cells "offsets
0.5 deg") every joint offset uniform in +-0.5 deg; measurements: the board pose in the
camera frame with 1 mm and 0.2 deg of Gaussian noise per axis, at configurations where
the camera sees the board. Every method gets the same samples.

* **viscal**: ``calibrate --mode custom --free offsets,camera,target`` from the nominal
  model, as a user would.
* **OpenCV**: each method on the gripper poses of the *nominal* kinematics (what the
  robot reports) and the measured board poses, through
  :func:`viscal.calibrate.closedform.estimate` (eye-in-hand: the flange poses; eye-to-hand:
  their inverses, OpenCV's documented recipe).

Error measure: the camera mount -- the pose of the camera optical frame in the frame
before the camera chain's first rigid element (``panda_link7`` eye-in-hand, ``panda_link0``
eye-to-hand) -- against the truth, as translation (mm) and rotation (deg).

What the data cannot separate from the mount is folded into it, for every method alike,
using that method's own value of it (OpenCV's: zero, it knows no offsets):

* eye-in-hand, the last joint's offset d7: the camera pose in the flange is
  ``Rot(axis7, q7 + d7) M``, so only ``E = Rot(axis7, d7) M`` is seen; compared: E.
* eye-to-hand, the first joint's offset d1: the board pose in the camera is
  ``M^-1 O1 Rot(axis1, q1 + d1) ...``, with O1 the joint's origin (and correction), so
  only ``E = (O1 Rot(axis1, d1) O1^-1)^-1 M`` is seen; compared: E.

Each cell is the median over the seeds; ``best OpenCV`` is the lowest of the five
methods' medians (translation and rotation separately: possibly two different methods,
a choice no user could make without the truth), and the ratio is best OpenCV / viscal.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from handeye_sim import SETUPS as PANDA_SETUPS, panda  # noqa: E402
from viscal.calibrate import closedform  # noqa: E402
from viscal.calibrate.engine import calibrate_set  # noqa: E402
from viscal.calibrate.mounts import difference, mount_elements, segment  # noqa: E402
from viscal.calibrate.selection import select  # noqa: E402
from viscal.kinematics.elements import URDFJoint  # noqa: E402
from viscal.robots.urdf import _origin_matrix  # noqa: E402
from viscal.sim.handeye import DEG, scenario  # noqa: E402

METHODS = closedform.HAND_EYE
SETUPS = ("eye-in-hand", "eye-to-hand")


def _axis_rotation(axis, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()
    return t


def _correction(el: URDFJoint) -> np.ndarray:
    return _origin_matrix((el.dx, el.dy, el.dz), (el.drx, el.dry, el.drz))


def folded(model, setup: str, mount: np.ndarray) -> np.ndarray:
    """The camera mount ``mount`` (4x4, from the frame before the camera chain's first
    rigid element) with the joint offset the data cannot separate from it folded in, at
    ``model``'s value of that offset (see the module doc)."""
    if setup == "eye-in-hand":
        els = model.chains[model.head].elements
        last = [e for e in els if isinstance(e, URDFJoint) and e.moving][-1]
        return _axis_rotation(last.axis, last.offset) @ mount
    first = [e for e in model.chains[model.arm].elements if isinstance(e, URDFJoint) and e.moving][0]
    o = _origin_matrix(first.xyz, first.rpy) @ _correction(first)
    g = o @ _axis_rotation(first.axis, first.offset) @ np.linalg.inv(o)
    return np.linalg.inv(g) @ mount


def one(setup: str, offsets: float, seed: int, n: int) -> dict:
    """Errors (mm, deg) of viscal and each OpenCV method on one simulated set."""
    nominal = panda(setup)
    s = PANDA_SETUPS[setup]
    truth, _, cs = scenario(nominal, "camera+offsets+target", s["camera_joint"], s["target_joint"],
                            n=n, seed=seed, offsets=offsets)
    start = mount_elements(nominal, "camera")[0]
    true_mount = folded(truth, setup, segment(truth, "camera", start))
    out = {}
    t0 = time.perf_counter()
    res = calibrate_set(nominal, cs, "custom", select(nominal, "custom",
                                                      free=["offsets", "camera", "target"]))
    out["viscal_seconds"] = time.perf_counter() - t0
    est = folded(res.model, setup, segment(res.model, "camera", start))
    t, r = difference(est, true_mount)
    out["viscal"] = (t * 1000, math.degrees(r))
    t0 = time.perf_counter()
    cf = closedform.estimate(nominal, cs.joints, cs.measured, cs.rotations(), methods=METHODS)
    out["opencv_seconds"] = time.perf_counter() - t0
    for e in cf.estimates:
        t, r = difference(folded(nominal, setup, e.camera), true_mount)
        out[e.method] = (t * 1000, math.degrees(r))
    for m in cf.failed:
        out[m] = (math.nan, math.nan)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--json", help="also write every run (JSON) here")
    args = ap.parse_args()
    rows, runs = [], []
    for setup in SETUPS:
        for off in (0.0, 0.5 * DEG):
            per = [one(setup, off, seed, args.n) for seed in range(args.seeds)]
            runs.append({"setup": setup, "offsets_deg": math.degrees(off), "runs": per})
            med = {k: np.median(np.array([p[k] for p in per]), axis=0)
                   for k in ("viscal", *METHODS)}
            best_t = min(med[m][0] for m in METHODS)  # the best method by its median
            best_r = min(med[m][1] for m in METHODS)
            rows.append((setup, math.degrees(off), med, best_t, best_r,
                         np.median([p["viscal_seconds"] for p in per]),
                         np.median([p["opencv_seconds"] for p in per])))
    head = ("| setup | joint offsets | viscal mm / deg | " + " | ".join(METHODS) +
            " | best OpenCV mm / deg | ratio (best / viscal) |")
    print(f"Panda, {args.n} poses, noise 1 mm / 0.2 deg per axis, camera mount 8 mm / 1.5 deg "
          f"and board mount 8 mm / 1.5 deg wrong; medians over {args.seeds} seeds; camera-mount "
          "error vs truth (mm / deg)\n")
    print(head)
    print("|" + " --- |" * (len(METHODS) + 5))
    for setup, off, med, bt, br, sv, so in rows:
        v = med["viscal"]
        cells = " | ".join(f"{med[m][0]:.2f} / {med[m][1]:.3f}" for m in METHODS)
        print(f"| {setup} | ±{off:.1f}° | **{v[0]:.2f} / {v[1]:.3f}** | {cells} | {bt:.2f} / {br:.3f} "
              f"| {bt / v[0]:.1f}× / {br / v[1]:.1f}× |")
    print("\nmedian time per set: " + ", ".join(f"{r[0]} ±{r[1]:.1f}°: viscal {r[5] * 1000:.0f} ms, "
                                                 f"OpenCV (five methods) {r[6] * 1000:.0f} ms"
                                                 for r in rows))
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
