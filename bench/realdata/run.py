"""viscal against OpenCV's seven hand-eye closed forms on public real data (issue 23).

    python bench/realdata/run.py --franka /work/data/franka \
        [--set ienebuse:data_set_78=/work/data/ienebuse ...] [--protocol loo|every4|both] \
        [--pnp viscal|dataset] [--work DIR] [--json FILE]

Each dataset is read from the path given (never copied into the repository; loaders and
sources: ``loaders.py``, ``bench/README.md``). Per set: viscal's detector finds the board
in every image (``viscal ingest-images``), every method gets the same detections; OpenCV's
TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS, SHAH, LI and viscal as a new user runs it
(``viscal_runner.py``: ``--free camera,target``, and with joints also
``--free offsets,camera,target``) are scored by the held-out protocol (``protocols.py``).
The summary gives viscal (mounts only) / the best OpenCV method per set and metric, its
geometric mean over the sets, and the issue's bars: per set <= 1.10 in translation and
rotation, geometric mean <= 0.92 (translation) and <= 1.00 (rotation).
Work files (models, sets, a detection cache) go to ``--work`` (default: a folder under the
system's temporary directory).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import detect, hom  # noqa: E402
from loaders import load  # noqa: E402
from opencv_methods import METHODS  # noqa: E402
from protocols import PROTOCOLS, gmean, run_opencv, run_viscal  # noqa: E402
from viscal_runner import Runner  # noqa: E402

BARS = {"per_set": 1.10, "gmean_t": 0.92, "gmean_r": 1.00}


def cached_detections(rs, work: Path, use: str):
    path = work / f"detections-{use}.pkl"
    if path.exists():
        with open(path, "rb") as fh:  # our own cache, written below
            return pickle.load(fh)
    det = detect(rs, use)
    with open(path, "wb") as fh:
        pickle.dump(det, fh)
    return det


def bench_set(rs, work: Path, protocols, pnp: str) -> dict:
    from scipy.spatial.transform import Rotation

    work.mkdir(parents=True, exist_ok=True)
    det = cached_detections(rs, work, "viscal")  # corners (and the guess) from viscal's detector
    guess_det = det if pnp == "viscal" else cached_detections(rs, work, "dataset")
    runner = Runner(rs, guess_det, work, pnp)
    model, cs = runner.load()
    if len(cs) != len(rs.views) and pnp == "viscal":
        raise RuntimeError(f"{rs.name}: the set has {len(cs)} rows for {len(rs.views)} views")
    rows = np.flatnonzero(cs.valid)
    rv = cs.rotations()
    meas = np.stack([hom(Rotation.from_rotvec(rv[i]).as_matrix(), cs.measured[i]) for i in rows])
    view_of_row = rows if pnp == "viscal" else np.flatnonzero([v.dataset_pose is not None for v in rs.views])[rows]
    flanges = rs.flanges[view_of_row]
    used = det if pnp == "viscal" else guess_det
    corners = [used.corners[i] for i in view_of_row]
    points = [used.points[i] for i in view_of_row]
    if pnp == "viscal":
        same = np.abs(det.poses[view_of_row][:, :3, 3] - meas[:, :3, 3]).max()
        runner.notes.append(f"set vs bench detections: max |dt| {same * 1000:.3g} mm")
    variants = {"viscal mounts": ["camera", "target"]}
    if rs.joint_names is not None:
        variants["viscal offsets+mounts"] = ["offsets", "camera", "target"]
    out = {"name": rs.name, "setup": rs.setup, "source": rs.source, "views": len(rs.views),
           "valid": int(len(rows)), "pnp": pnp, "model": runner.model_kind,
           "notes": rs.notes + runner.notes, "protocols": {}}
    agree = runner.cli_agrees(variants["viscal mounts"])
    out["notes"].append(f"viscal calibrate (CLI) vs the API on all rows: {agree * 1000:.2g} mm")
    for proto in protocols:
        scores = run_opencv(rs.setup, flanges, meas, corners, points, rs.camera, proto)
        for label, free in variants.items():
            scores[label] = run_viscal(runner, rows, meas, corners, points, rs.camera, proto, free)
        out["protocols"][proto] = scores
    return out


def summary(results: list[dict], proto: str) -> list[str]:
    lines = [f"summary ({proto}): viscal mounts / best OpenCV (best per set and metric)"]
    rt, rr = [], []
    for r in results:
        s = r["protocols"][proto]
        bt = min(METHODS, key=lambda m: s[m]["t_mm"] if np.isfinite(s[m]["t_mm"]) else math.inf)
        br = min(METHODS, key=lambda m: s[m]["r_deg"] if np.isfinite(s[m]["r_deg"]) else math.inf)
        v = s["viscal mounts"]
        t, q = v["t_mm"] / s[bt]["t_mm"], v["r_deg"] / s[br]["r_deg"]
        rt.append(t)
        rr.append(q)
        ok = lambda x: "pass" if x <= BARS["per_set"] else "FAIL"  # noqa: E731
        lines.append(f"  {r['name']:<24} translation {t:5.2f} (best {bt} {s[bt]['t_mm']:.2f} mm) "
                     f"{ok(t)}; rotation {q:5.2f} (best {br} {s[br]['r_deg']:.3f} deg) {ok(q)}")
    gt, gr = gmean(rt), gmean(rr)
    lines.append(f"  geometric mean: translation {gt:.3f} (bar {BARS['gmean_t']}: "
                 f"{'pass' if gt <= BARS['gmean_t'] else 'FAIL'}), rotation {gr:.3f} "
                 f"(bar {BARS['gmean_r']}: {'pass' if gr <= BARS['gmean_r'] else 'FAIL'})")
    return lines


def table(results: list[dict], proto: str) -> list[str]:
    lines = [f"protocol {proto}: held-out target pose in the camera (RMS), same detections",
             f"  {'set':<24} {'method':<22} {'t mm':>7} {'r deg':>7} {'px':>7} {'ms/cal':>8}  refused"]
    for r in results:
        for m, s in r["protocols"][proto].items():
            lines.append(f"  {r['name']:<24} {m:<22} {s['t_mm']:7.2f} {s['r_deg']:7.3f} "
                         f"{s['px']:7.2f} {s['ms']:8.1f}  {s['refused']}"
                         + (f"  ({s['why']})" if s.get("why") else ""))
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--franka", help="the kvasios/franka-handeye tree")
    p.add_argument("--set", action="append", default=[], metavar="NAME=PATH",
                   help="another dataset: loader name (and :folder) = its path, e.g. "
                        "ienebuse:data_set_78=/data/ienebuse")
    p.add_argument("--protocol", choices=(*PROTOCOLS, "both"), default="both")
    p.add_argument("--pnp", choices=("viscal", "dataset"), default="viscal",
                   help="the target poses: viscal's detector (default) or the dataset's own PnP")
    p.add_argument("--work", help="folder for the work files (default: under the temp dir)")
    p.add_argument("--json", help="write the results here")
    a = p.parse_args(argv)
    specs = ([("franka", a.franka)] if a.franka else []) + [tuple(s.split("=", 1)) for s in a.set]
    if not specs:
        p.error("give --franka and/or --set NAME=PATH")
    work = Path(a.work or Path(tempfile.gettempdir()) / "viscal-realbench")
    protocols = PROTOCOLS if a.protocol == "both" else (a.protocol,)
    results, t0, start = [], time.time(), time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    for spec, path in specs:
        rs = load(spec, path)
        pnp = a.pnp if any(v.image is not None for v in rs.views) else "dataset"  # pose-only
        results.append(bench_set(rs, work / rs.name.replace(":", "-"), protocols, pnp))
    load1 = os.getloadavg()[0]
    print(f"viscal realdata bench, started {start}, "
          f"{time.time() - t0:.0f} s, load {load1:.1f}, pnp {a.pnp}")
    for r in results:
        print(f"  {r['name']}: {r['setup']}, {r['valid']} of {r['views']} views, poses {r['pnp']}, model {r['model']}; "
              + "; ".join(r["notes"]))
    for proto in protocols:
        print("\n".join(["", *table(results, proto), "", *summary(results, proto)]))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
