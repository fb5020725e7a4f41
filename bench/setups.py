"""Where a level-a calibration's mount corrections land with ``--setup head`` and with the
named setup (``eye-in-hand``, ``eye-to-hand``), on the Panda fixtures.

    .venv/bin/python bench/setups.py

Data: :func:`handeye_sim.simulate`, case ``camera+offsets+target`` (both mounts 8 mm / 1.5
deg off, joint offsets uniform in +-0.5 deg), 60 poses, noise 1 mm / 0.2 deg per axis,
seed 0; ``--free offsets,camera,target``. Printed per set-up and setup: the training rms,
the joints whose mount corrections changed, and the exported URDF's links vs the exported
truth -- the mount that moves with the hand and the TCP in the frame of ``panda_link7``,
the world-fixed mount in the base frame (max over 20 random configurations). Results in
docs/urdf.md, *Setups and mount joints*.
"""

from __future__ import annotations

import numpy as np

from handeye_sim import SETUPS, TCP, corrected_mounts, exported_vs_truth, simulate
from viscal.calibrate.engine import calibrate_set
from viscal.calibrate.selection import select
from viscal.robots.urdf import model_from_urdf


def _text(v) -> str:
    return f"{v[0] * 1e3:.2f} mm / {np.degrees(v[1]):.3f} deg"


def main():
    for s in ("eye-in-hand", "eye-to-hand", "eye-to-hand-link"):
        spec = SETUPS[s]
        hand = [TCP, "camera_optical_frame" if s == "eye-in-hand" else "board_link"]
        world = ["board_link" if s == "eye-in-hand" else "camera_optical_frame"]
        for setup in ("head", s.replace("-link", "")):
            _, truth, _, cs = simulate(s, "camera+offsets+target", n=60, seed=0)
            m = model_from_urdf(spec["urdf"], spec["camera_link"], spec["target_link"],
                                target_pose=True, setup=setup, name=f"panda-{s}")
            res = calibrate_set(m, cs, "custom", select(m, "custom",
                                                        free=["offsets", "camera", "target"]))
            vh, _ = exported_vs_truth(res.model, truth, s, links=hand, root="panda_link7")
            vw, _ = exported_vs_truth(res.model, truth, s, links=world)
            held = sorted({p.name for p in res.parameters if p.status == "held"
                           and p.name.endswith(".offset")})
            print(f"{s:<17} --setup {setup:<12} rms {res.after['rms'] * 1e3:.2f} mm  landed on "
                  f"{', '.join(corrected_mounts(res))}")
            print("    " + "; ".join(f"{k} {_text(v)}" for k, v in {**vh, **vw}.items())
                  + f"; held offsets {', '.join(held)}")


if __name__ == "__main__":
    main()
