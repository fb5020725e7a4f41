"""Speed of a mounts-only board hand-eye calibration (issue 23: 200 views <= 0.3 s beside
start-up), with the default weighting (``auto``: the floor, light re-fits of the others)
against, in the same run, the covariance weighting alone (one fit) and one OpenCV
``calibrateHandEye`` (TSAI) call on the same views.

Data: the simulated Panda (``bench/handeye_sim.py``), camera and board mounts 8 mm / 1.5 deg
off, joint offsets 0.5 deg unmodelled, 1 mm / 0.2 deg pose noise, PnP-like covariance
columns 30x smaller than the noise and 10x uneven between views (``tests/test_noise_model``).

    python bench/handeye_speed.py [--views 200] [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

import numpy as np  # noqa: E402

from handeye_sim import SETUPS, panda  # noqa: E402


def _median_time(fn, repeat: int) -> float:
    fn()  # warm: imports, caches
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    import cv2

    from test_noise_model import _pnp_like
    from viscal.calibrate import closedform
    from viscal.calibrate.engine import Options
    from viscal.calibrate.gates import calibrate_checked
    from viscal.calibrate.selection import select
    from viscal.sim.handeye import DEG, scenario

    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores; {args.views} views, "
          f"median of {args.repeat}")
    print(f"{'setup':<12} {'weights':<10} {'calibrate (s)':>14} {'TSAI call (s)':>14} "
          f"{'ratio':>7}  chosen")
    for setup in ("eye-in-hand", "eye-to-hand"):
        s = SETUPS[setup]
        nominal = panda(setup)
        _, _, cs = scenario(nominal, "camera+offsets+target", s["camera_joint"], s["target_joint"],
                            n=args.views, seed=3, noise=(0.001, 0.2 * DEG))
        cs = _pnp_like(cs, np.random.default_rng(1))
        free = [n for n in nominal.names
                if nominal.infos[nominal.index[n]].group in ("camera", "target")]
        sel = select(nominal, "custom", free)
        q, y = cs.joints, cs.measured
        cf = closedform.estimate(nominal, q, y, cs.rotations())
        h = closedform._prefix(nominal, "camera", cf.starts[0], q)
        a = closedform._prefix(nominal, "target", cf.starts[1], q)
        from scipy.spatial.transform import Rotation
        yt = np.repeat(np.eye(4)[None], len(q), axis=0)
        yt[:, :3, :3], yt[:, :3, 3] = Rotation.from_rotvec(cs.rotations()).as_matrix(), y
        moving = h if setup == "eye-in-hand" else closedform._inv(a)
        tsai = _median_time(lambda: cv2.calibrateHandEye(
            *closedform._cv(moving), *closedform._cv(yt), method=cv2.CALIB_HAND_EYE_TSAI),
            args.repeat)
        for w in ("auto", "covariance"):
            got = {}

            def run():
                got["res"] = calibrate_checked(nominal, cs, "custom", sel, Options(weights=w))[0]

            t = _median_time(run, args.repeat)
            print(f"{setup:<12} {w:<10} {t:>14.3f} {tsai:>14.3f} {t / tsai:>7.2f}  "
                  f"{got['res'].noise_model['weights']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
