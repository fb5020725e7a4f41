"""Continuous calibration (``viscal watch``): observe the robot passively (the paper's
GenVisCalData, :func:`viscal.capture.passive.observe`), keep a rolling estimate of the
daily parameters over a sliding window of the last ``window`` valid samples (the engine's
maximum a posteriori fit, with its sigma and covariance), record it every ``record_every``
s of robot time, and alarm when it drifts.

The reference is the first estimate on a full window. Each new sample refits the window
and compares the estimate with the reference by :func:`viscal.history.compare.drift` (the
joint chi-squared test and the per-parameter z-tests on both covariances, and the effect
at the hand over a fixed workspace sample). An alarm is printed, recorded at once, and the
window starts afresh, so that the next reference is the robot as it is after the change.

A sliding window rather than recursive least squares with forgetting: the window's fit is
the calibration engine itself (priors, outlier rejection, identifiability, covariance),
its sigma is that of ``window`` samples exactly, and the refit of a 40-sample daily
calibration takes a fraction of the time between two still poses.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class WatchReport:
    """What a watch saw: samples logged and used, the estimates (robot time, window size,
    mean training error m), alarms and recorded calibration ids."""

    samples: int = 0
    used: int = 0
    estimates: list[dict] = field(default_factory=list)
    alarms: list[dict] = field(default_factory=list)
    recorded: list[int] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"samples": self.samples, "used": self.used, "estimates": self.estimates,
                "alarms": self.alarms, "recorded": self.recorded}


class Rolling:
    """The sliding-window estimate of ``mode``'s parameters of ``model``."""

    def __init__(self, model, window: int = 40, mode: str = "daily"):
        from viscal.calibrate.engine import Options
        self.model, self.window, self.mode = model, int(window), mode
        self.q: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.opts = Options(folds=0)

    def reset(self) -> None:
        self.q.clear()
        self.y.clear()

    def add(self, q: np.ndarray, y: np.ndarray):
        """Add one sample; the window's CalibrationResult once it holds ``window`` samples
        (None before)."""
        from viscal.calibrate.engine import calibrate
        self.q.append(np.asarray(q, dtype=float))
        self.y.append(np.asarray(y, dtype=float))
        del self.q[:-self.window], self.y[:-self.window]
        if len(self.q) < self.window:
            return None
        return calibrate(self.model, np.array(self.q), np.array(self.y), self.mode,
                         options=self.opts)


def sim_changes(driver, drifts: dict[str, float], jumps: list[tuple[str, float, float]]):
    """A callback that moves the simulated robot's truth with its clock: ``drifts``
    {parameter: rate, SI unit per s}, ``jumps`` [(parameter, step, at robot time s)]."""
    from viscal.sim.drift import Changes, truth_on
    base = driver.truth
    ch = Changes(rates={n: r * 86400.0 for n, r in drifts.items()},
                 jumps=[(t / 86400.0, n, s) for n, s, t in jumps])
    ch.check(base)

    def apply(now: float) -> None:
        driver.truth = truth_on(base, now / 86400.0, ch, power_cycle=0)
    return apply


def watch(driver, model, path: str, finder, duration: float, *, window: int = 40,
          record_every: float = 600.0, store=None, robot_id: str = "",
          threshold: float = 2e-3, alpha: float = 0.01,
          before_poll: Callable[[float], None] | None = None,
          say: Callable[[str], None] = lambda s: print(s, file=sys.stderr)) -> WatchReport:
    """Watch ``driver`` for ``duration`` s of robot time (see the module's docstring);
    ``store``: a history store to record into (None: record nothing)."""
    from viscal.capture.passive import observe
    from viscal.history.compare import drift, workspace
    from viscal.history.query import from_result
    from viscal.history.record import SetInfo, record

    roll = Rolling(model, window)
    rep = WatchReport()
    configs = workspace(model, 200, 0)
    state = {"seen": 0, "ref": None, "last_rec": -1e18, "res": None}

    def rec(res, why: str) -> None:
        if store is None:
            return
        from viscal.dataset import read_set
        cs = read_set(path, model.joint_names)
        cid = record(store, res, robot_id=robot_id, sets=[SetInfo.of_file(path, cs)])
        rep.recorded.append(cid)
        say(f"viscal watch: recorded calibration {cid} of {robot_id} ({why})")

    def on_poll(st) -> None:
        now = driver.now()
        if before_poll is not None:
            before_poll(now)
        if st.done == state["seen"]:
            return
        state["seen"] = st.done
        rep.samples = st.done
        if st.last is None or not st.last.valid:
            return
        rep.used += 1
        res = roll.add(st.logged[-1], st.last.center)
        if res is None:
            return
        state["res"] = res
        cur = from_result(res, robot_id, stamp=now)
        est = {"t": now, "sample": st.done, "window": len(roll.q),
               "train_mean": float(res.after["mean"])}
        if state["ref"] is None:
            state["ref"] = cur
            est["reference"] = True
        else:
            d = drift(state["ref"], cur, threshold, alpha, configs=configs)
            est.update({"p": d["p"], "effect": d["effect"], "alarm": d["alarm"]})
            if d["alarm"]:
                alarm = {"t": now, "sample": st.done, "joints": d["joints"],
                         "changed": d["changed"], "effect": d["effect"], "p": d["p"]}
                rep.alarms.append(alarm)
                say(f"viscal watch: warning: drift at t = {now:.0f} s (sample {st.done}): "
                    f"{d['effect'] * 1e3:.2g} mm at the hand, p = {d['p']:.1e}; joints: "
                    f"{', '.join(d['joints']) or '-'}")
                rec(res, "drift alarm")
                state["last_rec"] = now
                state["ref"] = None
                roll.reset()
        rep.estimates.append(est)
        if state["ref"] is not None and now - state["last_rec"] >= record_every:
            rec(res, f"every {record_every:g} s")
            state["last_rec"] = now

    if hasattr(driver, "start_teleop"):
        from viscal.sim.truth import sample_configurations
        rng = np.random.default_rng(1000 + getattr(driver, "seed", 0))
        driver.start_teleop(sample_configurations(model, 400, rng), speed=0.4, dwell=3.0)
    observe(driver, model, path, finder, duration, meta={"backend": "watch"}, on_poll=on_poll)
    return rep
