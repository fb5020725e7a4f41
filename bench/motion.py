"""Issue 22: calibrating from motion on the simulated Robonaut (era head, 320x240).

1. ``observe --in-motion`` for ``--duration`` s (default 120) of simulated teleoperation at
   ``--speed`` rad/s (3 s dwells), the camera's frames exposed ``--offset`` s (default
   40 ms) after their stamps with ``--jitter`` s of jitter; frames every ``--period`` s.
2. The same configurations measured *still* by an active collection, no offset: the
   baseline.
3. A common test set: 200 random still configurations of the same day (no offset; those
   the BallFinder measures).
4. Daily calibrations from the day-0 as-built kinematics (an ideal full calibration; it
   also seeds the BallFinder): on the motion set with the offset free, with it held at 0
   (``--fixed time``), and on the still set; each one's mean distance on the test set.

Run: ``PYTHONPATH=src python bench/motion.py [--speed 1.0] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.evaluate import distances
from viscal.calibrate.selection import select
from viscal.capture.active import collect, measure
from viscal.capture.motion import observe_moving
from viscal.dataset import read_set
from viscal.errors import VisionError
from viscal.sim.robot import SimRobot
from viscal.sim.truth import sample_configurations
from viscal.vision.ballfinder import BallFinder, driver_noise, driver_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--speed", type=float, default=1.0, help="teleoperation speed, rad/s")
    ap.add_argument("--offset", type=float, default=0.040)
    ap.add_argument("--jitter", type=float, default=0.002)
    ap.add_argument("--period", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default="/tmp/viscal-motion-bench")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    def robot(offset=0.0, jitter=0.0):
        return SimRobot("robonaut-a", seed=a.seed, day=1, head="era", time_offset=offset,
                        stamp_jitter=jitter)

    def finder(d):
        return BallFinder(d.camera, init.fixture.radius, seed_error=0.1, noise=driver_noise(d),
                          **driver_params(d))

    d = robot(a.offset, a.jitter)
    init = d.as_built
    d.start_teleop(sample_configurations(init, 200, np.random.default_rng(a.seed + 1000)),
                   speed=a.speed, dwell=3.0)
    moving = os.path.join(a.out, "moving.csv")
    t0 = time.perf_counter()
    st = observe_moving(d, init, moving, finder(d), a.duration, period=a.period,
                        min_separation=0.03)
    print(f"observe --in-motion: {st.frames} frames in {a.duration:g} s, {st.done} samples "
          f"({st.valid} valid), refused {st.refused}, skipped as near {st.skipped_near} "
          f"({time.perf_counter() - t0:.0f} s wall)")
    cs = read_set(moving, init.joint_names)
    still_path = os.path.join(a.out, "still.csv")
    collect(robot(), init, cs.joints[cs.valid], still_path, finder(robot()))
    still = read_set(still_path, init.joint_names)
    d2 = robot()
    f2 = finder(d2)
    tq, ty = [], []
    for qc in sample_configurations(init, 200, np.random.default_rng(77)):
        d2.command(qc)
        d2.wait_settled()
        try:
            qq, _, _, res = measure(d2, init, f2)
        except VisionError:
            continue
        if res.valid:
            tq.append(qq)
            ty.append(res.center)
    tq, ty = np.array(tq), np.array(ty)
    print(f"still baseline: {int(still.valid.sum())} valid; test set: {len(tq)} still samples")
    runs = [("motion, offset free", calibrate_set(init, cs, "daily")),
            ("motion, offset held at 0",
             calibrate_set(init, cs, "daily", selection=select(init, "daily", fixed=["time"]))),
            ("still, no offset", calibrate_set(init, still, "daily"))]
    t = next(p for p in runs[0][1].parameters if p.name == "time.offset")
    print(f"time.offset {t.value * 1e3:.2f} +- {t.sigma * 1e3:.2f} ms (true {a.offset * 1e3:.2f})")
    base = float(distances(runs[2][1].model, tq, ty).mean())
    for name, r in runs:
        e = float(distances(r.model, tq, ty).mean())
        print(f"{name:26s} train rms {r.after_inliers['rms'] * 1e3:6.2f} mm, test-set mean "
              f"{e * 1e3:6.2f} mm ({e / base:.2f}x the still calibration)")


if __name__ == "__main__":
    main()
