"""Active collection (the paper's SumVisCal / RoboVisCal): drive the robot through
prerecorded configurations and measure the fixture at each.

For every configuration: command it (the driver checks limits and speed), wait until the
robot has settled, read the joints, grab a frame, run the BallFinder seeded by the current
model's prediction, and append the sample to the calibration set at once (flushed and
fsynced by :class:`~viscal.setwriter.SetWriter`). Detection failures are logged as invalid
samples with the reason, and so is a frame that never came while the joints still answer
(:class:`~viscal.capture.driver.FrameTimeout`, reason ``no_frame: ...``): the camera
stopped, the collection goes on. An interrupted run keeps every sample; ``resume`` continues with
the configurations not yet in the file -- known by the configuration id each row carries in
its source (``config i; ...``), or for a row without one by its joint angles -- not by the
number of rows: a duplicated row must not make one configuration collected twice and the
next never. The progress (and the CLI's summary) counts the whole file.
"""

from __future__ import annotations

import hashlib
import re
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from viscal.capture.driver import Frame, FrameTimeout, RobotDriver
from viscal.dataset import read_set, utc_session_label, write_set
from viscal.setwriter import SetWriter
from viscal.errors import DataError, ModelError, RobotError
from viscal.kinematics.model import RobotModel
from viscal.vision.ballfinder import BallFinder, BallResult

QUALITY = ("n_points", "rms", "inlier_ratio", "margin",
           "cov_x_x", "cov_x_y", "cov_x_z", "cov_y_y", "cov_y_z", "cov_z_z")  # covariance: m^2
CONFIG_ID = re.compile(r"config (\d+);")
MATCH_TOL = 0.01  # rad: a row without a configuration id is that configuration within this


@dataclass
class Progress:
    """Running state of a collection, for progress displays."""

    done: int = 0
    total: int = 0
    valid: int = 0
    errors: list[float] = field(default_factory=list)  # m, measured vs the old model
    last: BallResult | None = None
    session: str | None = None  # the label written with this run's samples
    repeated: dict[int, int] = field(default_factory=dict)  # config id -> rows, if > 1
    seconds: dict[str, float] = field(default_factory=lambda: {
        "motion (simulated or real robot time)": 0.0, "frame grab / render": 0.0,
        "ballfinder": 0.0, "viscal bookkeeping": 0.0})

    @property
    def mean_error(self) -> float:
        return float(np.mean(self.errors)) if self.errors else float("nan")


def measure(driver: RobotDriver, model: RobotModel, finder: BallFinder,
            progress: Progress | None = None,
            target: int = 0) -> tuple[np.ndarray, float, Frame, BallResult]:
    """Read the joints, grab a frame and find the fixture (of target ``target``, for
    several arms), seeded by ``model``'s prediction. Returns (joint angles in the model's
    order, stamp, frame, result)."""
    t0 = time.perf_counter()
    reading = driver.read_joints()
    q = _model_order(driver, model, reading.positions)
    seed = model.predict(q[None, :], target=target).points[0]
    t1 = time.perf_counter()
    try:
        frame = driver.grab_frame()
    except FrameTimeout as exc:  # the camera is silent, the joints answer: log, go on
        t2 = time.perf_counter()
        if progress is not None:
            progress.seconds["frame grab / render"] += t2 - t1
            progress.seconds["viscal bookkeeping"] += t1 - t0
        return q, reading.stamp, Frame(reading.stamp, source="no frame"), no_frame(exc, seed)
    t2 = time.perf_counter()
    if frame.depth is None:
        raise RobotError("the driver's frame has no depth map (stereo pairs need "
                         "viscal.vision.depth.stereo_depth first)")
    result = finder.find(frame.depth, seed)
    t3 = time.perf_counter()
    if progress is not None:
        progress.seconds["frame grab / render"] += t2 - t1
        progress.seconds["ballfinder"] += t3 - t2
        progress.seconds["viscal bookkeeping"] += t1 - t0
    return q, reading.stamp, frame, result


def no_frame(exc: FrameTimeout, seed: np.ndarray) -> BallResult:
    """The invalid result of a sample whose camera frame never came (reason ``no_frame``)."""
    return BallResult(False, np.full(3, np.nan), "no_frame", str(exc),
                      seed=np.asarray(seed, dtype=float).copy())


def aim(driver: RobotDriver, model: RobotModel, target: str | None) -> int:
    """The index of target ``target`` (a fixture name; None = the primary) of ``model``,
    told to a driver that renders several arms (a simulator: which hand's fixture its
    frames' truth is)."""
    t_index = 0 if target is None else int(model.target_index([target])[0])
    if hasattr(driver, "target"):
        driver.target = t_index
    return t_index


def _model_order(driver: RobotDriver, model: RobotModel, positions: np.ndarray) -> np.ndarray:
    where = {n: k for k, n in enumerate(driver.joint_names)}
    missing = [n for n in model.joint_names if n not in where]
    if missing:
        raise RobotError(f"the robot does not report joints {missing} of model {model.name!r}")
    return np.asarray(positions, dtype=float)[[where[n] for n in model.joint_names]]


def _sample(writer: SetWriter, q, stamp, frame: Frame, result: BallResult, source: str) -> None:
    reason = "" if result.valid else f"{result.reason}: {result.detail}"
    writer.append(q, result.center if result.valid else None, valid=bool(result.valid),
                  reason=reason, stamp=stamp, source=source, quality=result.quality())


def config_ids(cs, configs: np.ndarray) -> np.ndarray:
    """The configuration index (into ``configs`` (N, J) rad, in ``cs``'s joint order) of each
    row of the set ``cs``: from its source's ``config i;`` or, without one (a set written by
    another tool), the configuration its joints match within MATCH_TOL; -1 for none."""
    ids = np.array([int(m.group(1)) if (m := CONFIG_ID.match(s)) else -1 for s in cs.source],
                   dtype=int)
    ids[ids >= len(configs)] = -1
    todo = np.flatnonzero(ids < 0)
    if todo.size and len(configs):
        gap = np.abs(cs.joints[todo][:, None, :] - configs[None, :, :]).max(axis=2)
        best = gap.argmin(axis=1)
        ok = gap[np.arange(todo.size), best] <= MATCH_TOL
        ids[todo[ok]] = best[ok]
    return ids


def _resumed(prog: Progress, path: str, model: RobotModel, configs_model: np.ndarray,
             target: int = 0) -> np.ndarray:
    """Fill ``prog`` with the whole file's counts; the configurations still to measure."""
    cs = read_set(path, model.joint_names)
    ids = config_ids(cs, configs_model)
    unknown = np.flatnonzero(ids < 0)
    if unknown.size:
        raise DataError(f"sample {int(unknown[0])} (source {cs.source[unknown[0]]!r}) is none "
                        "of the configurations: cannot tell which remain; resume with the "
                        "configuration list the collection was started with", path=path)
    counts = np.bincount(ids, minlength=len(configs_model))
    prog.repeated = {int(i): int(c) for i, c in enumerate(counts) if c > 1}
    prog.done = len(cs)
    prog.valid = int(cs.valid.sum())
    if prog.valid:
        v = np.flatnonzero(cs.valid)
        pred = model.predict(cs.joints[v], target=target).points
        prog.errors = list(np.linalg.norm(cs.measured[v] - pred, axis=1))
    return np.flatnonzero(counts == 0)


def collect(driver: RobotDriver, model: RobotModel, configs: np.ndarray, path: str,
            finder: BallFinder, *, resume: bool = False, meta: dict | None = None,
            on_sample: Callable[[Progress], None] | None = None,
            session: str | None = None, target: str | None = None) -> Progress:
    """Drive ``driver`` through ``configs`` (N, J) rad (in ``driver.joint_names`` order) and
    log a sample per configuration into the calibration set at ``path``.

    ``target``: the fixture (name) measured, for a model with several arms; every row then
    names it in the set's ``target`` column.

    Every sample gets the session label ``session``; by default the run's start time in
    UTC (:func:`~viscal.dataset.utc_session_label`), or on ``resume`` the label of the
    file's last sample (an interrupted run continues its session)."""
    configs = np.asarray(configs, dtype=float)
    digest = hashlib.sha256(np.ascontiguousarray(configs).tobytes()).hexdigest()[:16]
    meta = {"robot": model.name, **(meta or {}), "configs-sha256": digest}
    t_index = aim(driver, model, target)
    writer = SetWriter(path, model.joint_names, meta, quality_names=QUALITY, resume=resume,
                       session=session, default_session=utc_session_label(), target=target)
    if resume and len(writer) and writer.meta.get("configs-sha256", digest) != digest:
        writer.close()
        raise DataError("resuming with other configurations than the collection was started "
                        "with (configs-sha256 differs): give the same configuration list",
                        path=path)
    prog = Progress(total=len(configs), session=writer.session)
    todo = np.arange(len(configs))
    if len(writer):
        try:
            todo = _resumed(prog, path, model, _model_order(driver, model, configs.T).T, t_index)
        except BaseException:
            writer.close()
            raise
        prog.total = prog.done + len(todo)
    with writer:
        for i in todo:
            t_motion = driver.now()
            driver.command(configs[i])
            driver.wait_settled()
            prog.seconds["motion (simulated or real robot time)"] += driver.now() - t_motion
            q, stamp, frame, res = measure(driver, model, finder, prog, t_index)
            _sample(writer, q, stamp, frame, res, f"config {i}; {frame.source}")
            prog.done += 1
            prog.last = res
            if res.valid:
                prog.valid += 1
                pred = model.predict(q[None], target=t_index).points[0]
                prog.errors.append(float(np.linalg.norm(res.center - pred)))
            if on_sample is not None:
                on_sample(prog)
    return prog


def remeasure(driver: RobotDriver, model: RobotModel, path: str, index: int,
              finder: BallFinder) -> BallResult:
    """RoboVisCal's "actuate to this configuration and update this point": drive to the
    joint angles of sample ``index`` of the set at ``path``, measure again, and replace
    that sample (the file is rewritten atomically)."""
    cs = read_set(path)
    if not 0 <= index < len(cs):
        raise DataError(f"sample {index} does not exist (the set has {len(cs)})", path=path)
    target = dict(zip(cs.joint_names, cs.joints[index]))
    missing = [n for n in driver.joint_names if n not in target]
    if missing:
        raise DataError(f"the set lacks joints {missing} that the robot needs", path=path)
    t_index = 0
    if cs.targets is not None:  # the target this sample measures (several arms)
        try:
            t_index = int(model.target_index([cs.targets[index]])[0])
        except ModelError as exc:
            raise DataError(exc.detail, path=path, column="target") from None
        if hasattr(driver, "target"):
            driver.target = t_index
    driver.command({n: target[n] for n in driver.joint_names})
    driver.wait_settled()
    q, stamp, frame, res = measure(driver, model, finder, target=t_index)
    by_name = dict(zip(model.joint_names, q))
    cs.joints[index] = [by_name.get(n, old) for n, old in zip(cs.joint_names, cs.joints[index])]
    cs.measured[index] = res.center if res.valid else np.nan
    cs.valid[index] = bool(res.valid)
    cs.reason[index] = "" if res.valid else f"{res.reason}: {res.detail}"
    cs.stamp[index] = stamp
    kept = CONFIG_ID.match(cs.source[index])  # the configuration id survives (for --resume)
    cs.source[index] = f"{kept.group(0) + ' ' if kept else ''}re-measured; {frame.source}"
    for k, v in res.quality().items():
        if k in cs.quality:
            cs.quality[k][index] = v
    write_set(path, cs)
    return res


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def terminal_progress(prog: Progress, stream=sys.stderr) -> None:
    """A one-line progress bar with the running mean error against the old model, redrawn
    in place on a terminal; into a log or a pipe (not a terminal), a plain line at every
    tenth of the collection and at its end instead -- no carriage returns."""
    width = 30
    frac = prog.done / prog.total if prog.total else 1.0
    err = f"{prog.mean_error * 100:6.2f} cm" if prog.errors else "   n/a  "
    if not _is_terminal(stream):
        step = max(1, prog.total // 10)
        if prog.done % step == 0 or prog.done >= prog.total:
            stream.write(f"{prog.done}/{prog.total} samples  valid {prog.valid}  "
                         f"mean error (old model) {err.strip()}\n")
            stream.flush()
        return
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    stream.write(f"\r[{bar}] {prog.done}/{prog.total}  valid {prog.valid}  "
                 f"mean error (old model) {err}")
    if prog.done >= prog.total:
        stream.write("\n")
    stream.flush()
