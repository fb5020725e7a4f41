"""Active collection of the shipped 65 configurations in the simulator: where the time goes.

    .venv/bin/python bench/collection.py

Issue 4's target: the time is dominated by simulated motion and rendering, not by our
code. Reports simulated robot time (motion + settling, on the simulator's virtual clock),
and the wall time of rendering, of the BallFinder and of viscal's own bookkeeping
(joint reading, prediction, appending + fsync of every sample), with their shares.
"""

import tempfile
import time
from pathlib import Path

from viscal.capture.active import collect
from viscal.capture.configs import read_configs
from viscal.demo import shipped_configs_path
from viscal.sim.robot import SimRobot
from viscal.vision.ballfinder import BallFinder


def main():
    robot = SimRobot("robonaut-a", seed=0)
    q, _ = read_configs(shipped_configs_path(), robot.joint_names)
    finder = BallFinder(robot.camera, robot.nominal.fixture.radius, seed_error=0.25)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        prog = collect(robot, robot.nominal, q, str(Path(d) / "set.csv"), finder)
        wall = time.perf_counter() - t0
    sec = prog.seconds
    motion = sec["motion (simulated or real robot time)"]
    ours = wall - sec["frame grab / render"] - sec["ballfinder"]
    print(f"{prog.done} configurations, {prog.valid} valid detections, wall {wall:.1f} s")
    print(f"  simulated robot time (motion + settling): {motion:.1f} s "
          f"(the paper: ~10 min for 65 on the real robot)")
    for label, v in (("rendering (simulator)", sec["frame grab / render"]),
                     ("BallFinder", sec["ballfinder"]),
                     ("viscal bookkeeping + I/O (rest of the wall time)", ours)):
        print(f"  {label:<48} {v:6.2f} s  {100 * v / wall:5.1f} % of wall")
    print(f"  bookkeeping per sample: {1000 * ours / prog.done:.2f} ms; "
          f"rendering / bookkeeping = {sec['frame grab / render'] / max(ours, 1e-9):.0f}x")


if __name__ == "__main__":
    main()
