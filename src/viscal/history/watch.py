"""Continuous calibration (``viscal watch``): observe the robot passively (the paper's
GenVisCalData, :func:`viscal.capture.passive.observe`), keep a rolling estimate of the
daily parameters over a sliding window of the last ``window`` valid samples (the engine's
maximum a posteriori fit, with its sigma and covariance), record it every ``record_every``
s of robot time, and alarm when it drifts.

The reference is the first estimate on a full window. Each new sample refits the window
and compares the estimate with the reference by :func:`viscal.history.compare.drift` (the
joint chi-squared test and the per-parameter z-tests -- either may make the change
significant -- and the effect at the hand over a fixed workspace sample), the change's
covariance counting the samples both windows share (:func:`cross_covariance`). An alarm is printed, recorded at once, and the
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
    """The sliding-window estimate of ``mode``'s parameters of ``model``.

    Every sample gets an id (the count of samples added before it), so that two window
    fits can tell which samples they share (:func:`cross_covariance`)."""

    def __init__(self, model, window: int = 40, mode: str = "daily"):
        from viscal.calibrate.engine import Options
        self.model, self.window, self.mode = model, int(window), mode
        self.q: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.ids: list[int] = []
        self.count = 0
        self.opts = Options(folds=0)

    def reset(self) -> None:
        self.q.clear()
        self.y.clear()
        self.ids.clear()

    def add(self, q: np.ndarray, y: np.ndarray):
        """Add one sample; the window's :class:`WindowFit` once it holds ``window``
        samples (None before)."""
        from viscal.calibrate.engine import calibrate
        self.q.append(np.asarray(q, dtype=float))
        self.y.append(np.asarray(y, dtype=float))
        self.ids.append(self.count)
        self.count += 1
        del self.q[:-self.window], self.y[:-self.window], self.ids[:-self.window]
        if len(self.q) < self.window:
            return None
        res = calibrate(self.model, np.array(self.q), np.array(self.y), self.mode,
                        options=self.opts, sample_ids=np.array(self.ids))
        out = {int(i) for i, _ in res.rejected}
        return WindowFit(res, {i: q for i, q in zip(self.ids, self.q) if i not in out})


@dataclass
class WindowFit:
    """One window's fit and the samples it used (id -> joint angles, rad; the rejected
    ones left out)."""

    res: object
    used: dict[int, np.ndarray]


def cross_covariance(a: WindowFit, b: WindowFit) -> tuple[list[str], np.ndarray] | None:
    """``Cov(x_a, x_b)`` (F, F) of two window estimates that share samples, over ``a``'s
    covariance names (None: no shared sample, or not the same free parameters).

    Linearised, the maximum a posteriori estimate of a window is
    ``x = S (J^T y / s^2 + P x0)`` with ``S = (J^T J / s^2 + P)^-1`` its covariance, ``s``
    its fitted noise and the prior ``P x0`` fixed, so that two windows sharing the
    samples ``k`` (each of covariance ``s_a s_b I``) have
    ``Cov(x_a, x_b) = S_a J_k,a^T J_k,b S_b / (s_a s_b)``, the Jacobians at each window's
    own solution. Without it the change ``x_b - x_a`` of overlapping windows gets the
    variance of independent ones, ``S_a + S_b``: conservative by far while they share
    most of their samples, which delays the alarm (docs/history.md)."""
    ra, rb = a.res, b.res
    names = list(ra.covariance_names)
    if (ra.covariance is None or rb.covariance is None or names != list(rb.covariance_names)
            or any(n not in ra.model.index or n not in rb.model.index for n in names)):
        return None
    shared = sorted(a.used.keys() & b.used.keys())
    if not shared:
        return None
    q = np.array([a.used[i] for i in shared])

    def jac(res):
        wrt = np.array([res.model.index[n] for n in names])
        return res.model.predict(q, jacobian=True, wrt=wrt).d_params.reshape(-1, len(names))

    x = (np.asarray(ra.covariance) @ jac(ra).T @ jac(rb) @ np.asarray(rb.covariance)
         / (ra.noise * rb.noise))
    return names, x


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


class Detector:
    """The rolling estimate and its drift test, one valid sample at a time (the part of
    :func:`watch` that needs no robot: :func:`replay` runs it over a logged set).

    ``add`` returns the estimate's row of the report (None while the window fills) and the
    window's fit; after an alarm (``row["alarm"]``) the window starts afresh and the next
    full window's estimate is the new reference."""

    def __init__(self, model, window: int = 40, threshold: float = 2e-3,
                 alpha: float = 0.01, robot_id: str = ""):
        from viscal.history.compare import workspace
        self.roll = Rolling(model, window)
        from viscal.history.compare import check_alpha, check_threshold
        from viscal.history.schema import check_robot_id
        self.threshold, self.alpha, self.robot_id = (check_threshold(threshold),
                                                     check_alpha(alpha), robot_id)
        if robot_id:
            check_robot_id(robot_id)
        self.configs = workspace(model, 200, 0)
        self.ref = None
        self.ref_fit: WindowFit | None = None

    def add(self, q: np.ndarray, y: np.ndarray, t: float, sample: int):
        from viscal.history.compare import drift
        from viscal.history.query import from_result
        fit = self.roll.add(q, y)
        if fit is None:
            return None, None
        res = fit.res
        cur = from_result(res, self.robot_id, stamp=t)
        row = {"t": t, "sample": sample, "window": len(self.roll.q),
               "train_mean": float(res.after["mean"]), "noise": float(res.noise)}
        if self.ref is None:
            self.ref, self.ref_fit = cur, fit
            row["reference"] = True
            return row, fit
        d = drift(self.ref, cur, self.threshold, self.alpha, configs=self.configs,
                  cross=cross_covariance(self.ref_fit, fit), per_parameter=True)
        row.update({"p": d["p"], "effect": d["effect"], "alarm": d["alarm"],
                    "changed": d["changed"], "joints": d["joints"]})
        if d["alarm"]:
            self.ref = self.ref_fit = None
            self.roll.reset()
        return row, fit


def replay(model, cs, window: int = 40, threshold: float = 2e-3,
           alpha: float = 0.01) -> WatchReport:
    """:class:`Detector` over the valid samples of a logged set ``cs`` (a
    :class:`~viscal.dataset.CalibrationSet`, e.g. ``watch``'s ``-o``; sample numbers count
    its rows from 1, robot time its ``stamp`` column, else the row's index): what ``watch``
    would have reported on those samples, recording nothing."""
    det = Detector(model, window, threshold, alpha)
    rep = WatchReport(samples=len(cs))
    q = cs.joint_matrix(model.joint_names)
    for i in np.flatnonzero(cs.valid):
        rep.used += 1
        t = float(cs.stamp[i]) if np.isfinite(cs.stamp[i]) else float(i)
        row, _ = det.add(q[i], cs.measured[i], t, int(i) + 1)
        if row is not None:
            rep.estimates.append(row)
            if row.get("alarm"):
                rep.alarms.append(_alarm(row))
    return rep


def _alarm(row: dict) -> dict:
    return {k: row[k] for k in ("t", "sample", "joints", "changed", "effect", "p")}


def watch(driver, model, path: str, finder, duration: float, *, window: int = 40,
          record_every: float = 600.0, store=None, robot_id: str = "",
          threshold: float = 2e-3, alpha: float = 0.01,
          before_poll: Callable[[float], None] | None = None,
          say: Callable[[str], None] = lambda s: print(s, file=sys.stderr)) -> WatchReport:
    """Watch ``driver`` for ``duration`` s of robot time (see the module's docstring);
    ``store``: a history store to record into (None: record nothing)."""
    from viscal.capture.passive import observe
    from viscal.history.record import SetInfo, record

    det = Detector(model, window, threshold, alpha, robot_id)
    rep = WatchReport()
    state = {"seen": 0, "last_rec": -1e18}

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
        row, fit = det.add(st.logged[-1], st.last.center, now, st.done)
        if row is None:
            return
        rep.estimates.append(row)
        if row.get("alarm"):
            rep.alarms.append(_alarm(row))
            say(f"viscal watch: warning: drift at t = {now:.0f} s (sample {st.done}): "
                f"{row['effect'] * 1e3:.2g} mm at the hand, p = {row['p']:.1e}; joints: "
                f"{', '.join(row['joints']) or '-'}")
            rec(fit.res, "drift alarm")
            state["last_rec"] = now
        elif det.ref is not None and now - state["last_rec"] >= record_every:
            rec(fit.res, f"every {record_every:g} s")
            state["last_rec"] = now

    if hasattr(driver, "start_teleop"):
        from viscal.sim.truth import sample_configurations
        rng = np.random.default_rng(1000 + getattr(driver, "seed", 0))
        driver.start_teleop(sample_configurations(model, 400, rng), speed=0.4, dwell=3.0)
    observe(driver, model, path, finder, duration, meta={"backend": "watch"}, on_poll=on_poll)
    return rep
