"""Bag ingestion in motion: every camera frame of the bag (at most one per ``period`` s)
paired with the joint states interpolated at its *header* stamp
(:mod:`viscal.capture.pairing`; one clock per stream, so nothing drifts), with the joint
velocities written to the set (``dq_<joint>``, rad/s). Frames outside the joint stream,
in a gap of it longer than ``max_gap`` s, around sharp changes of speed, or (with
``max_speed``) whose fixture moves faster than that in the eye frame (m/s: motion blur)
are refused, and the report says how many, by reason."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viscal.capture.active import QUALITY
from viscal.capture.motion import fixture_speed, velocity_columns
from viscal.capture.pairing import MAX_GAP, pair
from viscal.setwriter import SetWriter


def ingest_moving(path, model, out, stamps, q, first, depth_of, finder, *, period: float,
                  max_speed: float | None, max_gap: float = MAX_GAP,
                  min_separation: float = 0.0, resume: bool = False,
                  session=None, start=None, topic: str = ""):
    """Write the set ``out`` from the joint stream (``stamps`` (M,) s, ``q`` (M, J) rad, the
    model's order) and the frames ``first`` ((stamp, message) in time order); ``depth_of``
    turns (stamp, message) into a depth map. Returns (samples, valid, refused counts)."""
    names = model.joint_names
    vcols = velocity_columns(names)
    frames, last = [], -np.inf
    for s, m in sorted(first, key=lambda sm: sm[0]):
        if s >= last + period:
            frames.append((s, m))
            last = s
    pr = pair(stamps, q, [s for s, _ in frames], max_gap=max_gap)
    refused = pr.counts()
    writer = SetWriter(out, names, {"robot": model.name, "capture": "bag, in motion",
                                    "bag": Path(path).name},
                       quality_names=(*QUALITY, *vcols), resume=resume, session=session,
                       default_session=start)
    ok = np.flatnonzero(pr.ok)
    if max_speed is not None and len(ok):
        fast = fixture_speed(model, pr.q[ok], pr.dq[ok]) > max_speed
        if fast.any():
            refused["fast"] = int(fast.sum())
        ok = ok[~fast]
    n_valid, logged = 0, []
    with writer:
        for n, i in enumerate(ok):
            if n < len(writer):
                continue  # already ingested (resume)
            qk, dqk = pr.q[i], pr.dq[i]
            if min_separation > 0 and logged and \
                    np.min(np.max(np.abs(np.array(logged) - qk), axis=1)) < min_separation:
                refused["near"] = refused.get("near", 0) + 1
                continue
            s, msg = frames[i]
            seed = model.predict(qk[None], dq=dqk[None]).points[0]
            if not seed[2] > 0.05:
                refused["out_of_view"] = refused.get("out_of_view", 0) + 1
                continue
            res = finder.find(depth_of(s, msg), seed)
            writer.append(qk, res.center if res.valid else None, valid=bool(res.valid),
                          reason="" if res.valid else f"{res.reason}: {res.detail}", stamp=s,
                          source=f"bag {Path(path).name} {topic} @ {s:.3f}",
                          quality={**res.quality(), **dict(zip(vcols, dqk))})
            logged.append(qk)
            n_valid += bool(res.valid)
    return len(logged), n_valid, refused
