#!/usr/bin/env python3
"""Issue 25's live-page target: frames served per second at 640x480 with board detection
(ChArUco, every frame) by the board pages' live stream, beside the frame rate offered
(the server's cap, ``--fps``), on the simulated Panda (``sim:panda-board``).

Rows: the robot still (the simulator re-renders only when the robot moves; each frame
gets fresh sensor noise and a fresh detection), the robot moving between the suggested
views (a full render per frame), and the baselines measured in the same run: the
renderer's full render and the detector alone on one 640x480 image.

    PYTHONPATH=src python bench/ui_board.py [--seconds 8]
"""

from __future__ import annotations

import argparse
import json
import threading
import time
import urllib.request

import numpy as np


def stream(offered: float, seconds: float, moving: bool) -> dict:
    from viscal.sim.boardrobot import SimBoardRobot
    from viscal.ui.boardsession import BoardSession
    from viscal.ui.server import Server, create_app

    r = SimBoardRobot("panda-board", seed=0, max_speed=0.3)
    s = BoardSession(r, r.nominal)
    stop = threading.Event()

    def tour():
        k = 1
        while not stop.is_set():
            if not r.moving():
                r.command(r.views[k % len(r.views)])
                k += 1
            time.sleep(0.05)
    if moving:
        threading.Thread(target=tour, daemon=True).start()
    ms, found = [], 0
    with Server(create_app(s, max_fps=offered)) as srv:
        with urllib.request.urlopen(srv.url + "/api/live/stream", timeout=60) as resp:
            resp.readline()
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                line = resp.readline()
                if line.startswith(b"data: "):
                    info = json.loads(line[6:])
                    ms.append(info["render_seconds"] * 1e3)
                    found += info["detection"]["found"]
                    n += 1
            fps = n / (time.perf_counter() - t0)
    stop.set()
    return {"fps": fps, "frame_ms_median": float(np.median(ms)), "found": found, "n": n}


def baselines(repeats: int = 10) -> dict:
    from viscal.sim.boardrobot import SimBoardRobot
    from viscal.vision.targets import make_target

    r = SimBoardRobot("panda-board", seed=0)
    tg = make_target(r.board, r.camera)
    t_r, t_d = [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        img = r.render(r.views[k])
        t1 = time.perf_counter()
        tg.detect(img)
        t_d.append(time.perf_counter() - t1)
        t_r.append(t1 - t0)
    return {"render_ms": 1e3 * float(np.median(t_r)), "detect_ms": 1e3 * float(np.median(t_d))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0)
    a = ap.parse_args()
    import os
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    b = baselines()
    print(f"baseline: full render {b['render_ms']:.0f} ms, detection alone {b['detect_ms']:.0f} ms "
          "(median, 640x480)")
    for offered in (20.0, 30.0):
        for moving in (False, True):
            out = stream(offered, a.seconds, moving)
            print(f"offered {offered:4.0f} fps, robot {'moving' if moving else 'still '}: served "
                  f"{out['fps']:.1f} fps ({out['found']} of {out['n']} frames with the board "
                  f"found; grab + detect + draw + JPEG {out['frame_ms_median']:.0f} ms median)")


if __name__ == "__main__":
    main()
