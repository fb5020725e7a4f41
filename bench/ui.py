#!/usr/bin/env python3
"""Benchmarks of issue 5's targets, each against a baseline measured in the same run.

1. Live page: frames per second of image + overlays from the simulator, received over
   the real server's event stream (and, if Chromium is there, counted by the page itself),
   against the baseline of the simulator's own full-resolution ``grab_frame`` rate.
   Target >= 10 fps.
2. Report for a 150-sample set: wall time of ``write_report`` (4 figures + HTML), against
   the baseline of the calibration it reports on. Target < 3 s.

    python bench/ui.py [--seconds 8]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import urllib.request

import numpy as np


def sim_robot():
    from viscal.capture.configs import read_configs
    from viscal.demo import shipped_configs_path
    from viscal.sim.robot import SimRobot

    r = SimRobot("robonaut-a", seed=0)
    q, _ = read_configs(shipped_configs_path(), r.joint_names)
    r.command(q[2])
    r.wait_settled()
    r.start_teleop(q[1:40], speed=0.4, dwell=0.5)
    return r


def baseline_grab(seconds: float) -> float:
    r = sim_robot()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        r.grab_frame()
        n += 1
    return n / (time.perf_counter() - t0)


def live_stream_fps(seconds: float, **kw) -> tuple[float, dict]:
    from viscal.robots import load_robot
    from viscal.ui.server import Server, create_app
    from viscal.ui.session import Session

    s = Session(sim_robot(), load_robot("robonaut-a"), **kw)
    stats = {"render_ms": [], "bytes": []}
    try:
        with Server(create_app(s, max_fps=60)) as srv:
            with urllib.request.urlopen(srv.url + "/api/live/stream", timeout=30) as r:
                r.readline()  # first frame (warm-up)
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds:
                    line = r.readline()
                    if line.startswith(b"data: "):
                        info = json.loads(line[6:])
                        stats["render_ms"].append(info["render_seconds"] * 1e3)
                        stats["bytes"].append(len(info["image"]) * 3 // 4)
                        n += 1
                fps = n / (time.perf_counter() - t0)
            det = s.detection
    finally:
        s.close()
    return fps, {"render_ms_median": float(np.median(stats["render_ms"])),
                 "jpeg_kb": float(np.median(stats["bytes"]) / 1024),
                 "detection_ms": det.seconds * 1e3 if det else None}


def browser_fps(seconds: float) -> float | None:
    if not os.path.exists("/usr/bin/chromium"):
        return None
    from playwright.sync_api import sync_playwright

    from viscal.robots import load_robot
    from viscal.ui.server import Server, create_app
    from viscal.ui.session import Session

    s = Session(sim_robot(), load_robot("robonaut-a"))
    try:
        with Server(create_app(s, max_fps=60)) as srv, sync_playwright() as pw, \
                tempfile.TemporaryDirectory() as prof:
            ctx = pw.chromium.launch_persistent_context(
                prof, executable_path="/usr/bin/chromium", headless=True,
                args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                      "--disable-component-update", "--disable-sync"])
            page = ctx.new_page()
            page.goto(srv.url + "/live")
            page.wait_for_function("document.body.dataset.frames >= 3", timeout=30000)
            f0, t0 = int(page.evaluate("document.body.dataset.frames")), time.perf_counter()
            page.wait_for_timeout(seconds * 1000)
            f1, t1 = int(page.evaluate("document.body.dataset.frames")), time.perf_counter()
            ctx.close()
        return (f1 - f0) / (t1 - t0)
    finally:
        s.close()


def report_time(repeats: int = 3) -> tuple[float, float]:
    from viscal.calibrate.engine import calibrate_set
    from viscal.report.html import write_report
    from viscal.sim.cli import simulate_set

    nominal, _, cs = simulate_set("robonaut-a", 150, 0.01, 0, 0, 1, outliers=0.03)
    t_cal, t_rep = [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeats):
            t0 = time.perf_counter()
            res = calibrate_set(nominal, cs, "full")
            t1 = time.perf_counter()
            write_report(res, cs, os.path.join(d, f"r{k}"))
            t2 = time.perf_counter()
            t_cal.append(t1 - t0)
            t_rep.append(t2 - t1)
    return t_rep[0], float(np.median(t_rep[1:])) if repeats > 1 else t_rep[0], \
        float(np.median(t_cal))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0)
    a = ap.parse_args()
    base = baseline_grab(a.seconds / 2)
    print(f"baseline: simulator grab_frame (640x480, noisy, full scene): {base:.2f} fps")
    for label, kw in (("live stream, preview 0.375 (default)", {}),
                      ("live stream, preview 0.5", {"live_scale": 0.5}),
                      ("live stream, preview 1.0 (full resolution)", {"live_scale": 1.0})):
        fps, st = live_stream_fps(a.seconds, **kw)
        print(f"{label}: {fps:.1f} fps = {fps / base:.1f}x baseline; render+overlay+JPEG "
              f"{st['render_ms_median']:.1f} ms median, JPEG {st['jpeg_kb']:.0f} kB, "
              f"BallFinder frame {st['detection_ms'] or float('nan'):.0f} ms")
    bf = browser_fps(a.seconds)
    if bf is not None:
        print(f"live page in headless Chromium (page's own frame count): {bf:.1f} fps = "
              f"{bf / base:.1f}x baseline")
    cold, warm, cal = report_time()
    print(f"report, 150 samples: first {cold:.2f} s (includes importing matplotlib), then "
          f"{warm:.2f} s; the full calibration it reports on: {cal * 1e3:.0f} ms "
          f"(report/calibration = {warm / cal:.0f}x)")


if __name__ == "__main__":
    main()
