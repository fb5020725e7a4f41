"""Sanity gates around a calibration: refuse data and results no real calibration produces.

A calibration that runs to completion is not necessarily a calibration: measurements in
decimetres, one configuration repeated, x and z columns swapped or a third of the rows
mixed up all "converge" and write a model. The gates below catch those before (on the
data, :func:`check_data`) and after solving (on the :class:`CalibrationResult`,
:func:`check_result`). Each failing gate is a :class:`Finding` with a one-line message;
:func:`calibrate_checked` raises :class:`GateError` (a CalibrationError, exit code 2 in the
CLI) unless ``force`` is set, in which case the findings are returned as warnings.

The limits (SI units), and why:

* ``UNIT_RATIO = 2.5`` -- the median distance of the measured points from the eye must be
  within a factor 2.5 of the one the model predicts. A model off by 10-15 cm (Robonaut's
  Table I) changes it by ~10 %; a unit mistake by 3.28 (feet) to 1000 (millimetres).
* ``SWAP_GAIN = 2`` -- if some other order of the x, y, z columns brings the measurements
  at least twice as close to the model's predictions (median distance) as the given order,
  and the given order is more than ``SWAP_MIN = 5 cm`` off, the columns are swapped. The
  model's predictions fix the frame, so this needs no camera convention; the message also
  says how many points lie behind the camera (z <= 0, the eye frame looks along +z) where
  the model puts them in front.
* ``CONFIG_TOL = 1e-3`` rad -- configurations whose joint vectors agree to 1 mrad in every
  joint are one configuration: a repeat adds no equation, it only averages noise. Each
  distinct configuration gives 3 independent equations (6 with a measured orientation);
  there must be more of those than parameters to estimate (before solving: the selected
  ones, outside the complete mode; after: those estimated).
* ``CONDITION_LIMIT = 1e4`` -- the condition number of the column-scaled Jacobian of the
  estimated parameters. Measured here: 35 for a full Robonaut calibration on 67 random
  configurations, 177-514 on the TIAGo data, 1.9e7 for one configuration repeated 67
  times. Beyond 1e4 a relative measurement error of 1e-4 (0.1 mm at 1 m) moves the
  estimates by up to 100 %.
* ``RESIDUAL_LIMIT = 0.10`` m -- the RMS residual distance of the inliers after calibration.
  Measurement noise of a fixture centre is millimetres to ~2 cm; a calibrated model that
  still misses by more than 10 cm RMS has wrong units, columns, robot or gross errors.
* Robust rejection (``HEAVY_TAIL = 1.6``): the engine rejects outliers with the linear loss;
  with many gross errors the first fit is dragged so far that the outliers do not stand
  out (30 % of rows swapped: 1-5 of 20 rejected, 7-10 cm held-out). Signs of that: the
  engine's message (more than 30 % would be rejected), an inlier RMS beyond
  ``RESIDUAL_LIMIT``, or an inlier RMS distance more than 1.6 times the median (1.13 for
  Gaussian noise, 1.3-1.4 for TIAGo's real tails, 1.8-2.1 at breakdown). Then the
  calibration is re-run with the robust loss ``soft_l1`` and that result kept if it fits the
  bulk of the samples better (median inlier distance at least 10 % lower), and said so.
* Nothing estimable: a calibration that estimates no parameter has calibrated nothing.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from viscal.errors import CalibrationError

UNIT_RATIO = 2.5
SWAP_GAIN = 2.0
SWAP_MIN = 0.05  # m
CONFIG_TOL = 1e-3  # rad
CONDITION_LIMIT = 1e4
RESIDUAL_LIMIT = 0.10  # m
HEAVY_TAIL = 1.6
ROBUST_LOSS = "soft_l1"
ROBUST_GAIN = 0.9  # the robust fit is kept if its median inlier residual is 10 % lower

_UNITS = {10.0: "decimetres", 100.0: "centimetres", 1000.0: "millimetres",
          1 / 0.3048: "feet", 1 / 0.0254: "inches"}


class GateError(CalibrationError):
    """A sanity gate refused the data or the result (``gate`` names which)."""

    def __init__(self, finding: "Finding"):
        super().__init__(f"{finding.message} (--force to calibrate anyway)")
        self.gate = finding.gate


@dataclass(frozen=True)
class Finding:
    """One failed gate: its name and a one-line message."""

    gate: str
    message: str


def distinct_configurations(q: np.ndarray, tol: float = CONFIG_TOL) -> int:
    """Number of distinct joint vectors in ``q`` (N, J) rad, equal to ``tol`` per joint."""
    q = np.asarray(q, dtype=float)
    if len(q) == 0:
        return 0
    return len(np.unique(np.round(q / tol).astype(np.int64), axis=0))


def _unit_hint(ratio: float) -> str:
    scale, name = min(_UNITS.items(), key=lambda kv: abs(math.log(ratio / kv[0])))
    return f" (are they in {name}?)" if abs(math.log(ratio / scale)) < math.log(1.3) else ""


def check_units(predicted: np.ndarray, measured: np.ndarray) -> Finding | None:
    """Measured points (N, 3) m at the distance from the eye the model predicts?"""
    dm = float(np.median(np.linalg.norm(measured, axis=1)))
    dp = float(np.median(np.linalg.norm(predicted, axis=1)))
    if dp <= 0 or dm <= 0:
        return None
    ratio = dm / dp
    if 1 / UNIT_RATIO <= ratio <= UNIT_RATIO:
        return None
    return Finding("units", f"the measured points are {ratio:.3g} times as far from the eye as "
                            f"the model predicts (median {dm:.3g} m vs {dp:.3g} m): lengths "
                            f"must be in metres{_unit_hint(ratio)}")


def check_columns(predicted: np.ndarray, measured: np.ndarray) -> Finding | None:
    """Would another order of the x, y, z columns fit the model's predictions far better?"""
    given = float(np.median(np.linalg.norm(measured - predicted, axis=1)))
    if given <= SWAP_MIN:
        return None
    best, order = min((float(np.median(np.linalg.norm(measured[:, list(p)] - predicted, axis=1))),
                       p) for p in itertools.permutations(range(3)) if p != (0, 1, 2))
    if best * SWAP_GAIN > given:
        return None
    names = ",".join("xyz"[k] for k in order)
    behind = int(((measured[:, 2] <= 0) & (predicted[:, 2] > 0)).sum())
    return Finding("columns", f"the measured x, y, z columns look swapped: read as {names} they "
                              f"are {best * 100:.3g} cm from the model's predictions (median), "
                              f"as given {given * 100:.3g} cm; {behind} of {len(measured)} "
                              "points are behind the camera (z <= 0) where the model puts them "
                              "in front")


def check_configurations(q: np.ndarray, n_params: int, width: int = 3,
                         when: str = "to estimate") -> Finding | None:
    """More independent equations (``width`` per distinct configuration) than parameters?
    Without repeats the engine's own count of samples applies (and its error)."""
    n = distinct_configurations(q)
    if n_params == 0 or width * n > n_params or n == len(q):
        return None
    plural = "" if n == 1 else "s"
    return Finding("configurations",
                   f"{len(q)} samples but only {n} distinct configuration{plural} (joints "
                   f"equal to {CONFIG_TOL:g} rad): {width * n} independent equations for "
                   f"{n_params} parameters {when}; measure more distinct configurations")


def check_data(model, q: np.ndarray, measured: np.ndarray, n_params: int | None = None,
               width: int = 3, target: np.ndarray | None = None,
               params: np.ndarray | None = None) -> list[Finding]:
    """Pre-checks on configurations ``q`` (N, J) rad and measured centres (N, 3) m:
    units, column order and (given the number of selected parameters) distinct
    configurations. ``params``: the model's values to predict with (the closed-form start;
    default the model's own)."""
    q = np.asarray(q, dtype=float)
    measured = np.asarray(measured, dtype=float)
    found = []
    if len(q):
        pred = model.predict(q, params, target=target).points
        found += [f for f in (check_units(pred, measured), check_columns(pred, measured)) if f]
    if n_params is not None:
        f = check_configurations(q, n_params, width, "selected")
        if f:
            found.append(f)
    return found


def _inlier_distances(res) -> np.ndarray:
    return np.asarray(res.distances_after)[np.asarray(res.inliers, dtype=bool)]


def breakdown(res) -> str:
    """Why the outlier rejection of ``res`` looks broken down ('' if it does not)."""
    if res.message:
        return res.message
    d = _inlier_distances(res)
    if d.size == 0:
        return ""
    rms, med = float(np.sqrt(np.mean(d ** 2))), float(np.median(d))
    if rms > RESIDUAL_LIMIT:
        return f"inlier RMS {rms * 100:.3g} cm after calibration"
    if med > 0 and rms > HEAVY_TAIL * med:
        return (f"inlier RMS {rms * 100:.3g} cm is {rms / med:.2g} times the median "
                f"{med * 100:.3g} cm (gross errors left among the inliers)")
    return ""


def check_result(res, q: np.ndarray | None = None, width: int = 3) -> list[Finding]:
    """Post-checks on a :class:`CalibrationResult`: something estimated, enough distinct
    configurations for the parameters estimated (with ``q``, the calibrated
    configurations), a bounded condition number, a plausible residual, and no breakdown of
    the outlier rejection -- in that order (the first is what the CLI reports)."""
    found = []
    by_data = res.n_free - len(res.prior_decided)
    if by_data <= 0:
        held = len(res.unidentifiable)
        decided = len(res.prior_decided)
        found.append(Finding("estimable", "no parameter could be estimated from these data"
                                          + (f" ({held} held at their prior values)" if held
                                             else "")
                                          + (f" ({decided} decided by their priors alone)"
                                             if decided else "")))
        return found
    if q is not None:  # the root cause first: it explains the condition and residual
        f = check_configurations(np.asarray(q)[np.asarray(res.inliers, dtype=bool)],
                                 res.n_free, width, "estimated")
        if f:
            found.append(f)
    cond = float(res.observability.get("condition", float("nan")))
    if not cond <= CONDITION_LIMIT:
        found.append(Finding("condition", f"condition number {cond:.3g} of the estimated "
                                          f"parameters exceeds {CONDITION_LIMIT:g}: the data "
                                          "cannot separate them (too few or too similar "
                                          "configurations)"))
    d = _inlier_distances(res)
    rms = float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan")
    scale = getattr(res, "board_scale", None)
    if not rms <= RESIDUAL_LIMIT and scale and scale["warning"]:
        # the one reading that explains the data: the board is not its declared size
        found.append(Finding("scale", f"RMS residual {rms * 100:.3g} cm after calibration, "
                                      f"and the measured positions are {scale['scale']:.4g} "
                                      f"± {scale['sigma']:.2g} times what the robot's motion "
                                      "says: the board is not the size its file declares "
                                      "(measure its squares and fix the board file)"))
    elif not rms <= RESIDUAL_LIMIT:
        found.append(Finding("residual", f"RMS residual {rms * 100:.3g} cm after calibration "
                                         f"is beyond any plausible measurement noise (limit "
                                         f"{RESIDUAL_LIMIT * 100:g} cm): check the units "
                                         "(metres), the x, y, z columns and --robot"))
    if res.message:
        found.append(Finding("rejection", f"{res.message} (loss {res.loss})"))
    return found


def _start(model, cs, q, measured, width, target, per_session):
    """The closed-form hand-eye answer of pose data (None for points, several targets,
    per-session mounts or a setup without one) and the parameter values it starts the
    mounts at (None when it explains the data no better than the model's own)."""
    if width != 6 or target is not None or per_session:
        return None, None
    from viscal.calibrate import closedform

    rot = cs.rotations()[np.flatnonzero(cs.valid)]
    cf = closedform.estimate(model, q, measured, rot)
    if cf is None:
        return None, None
    free = [n for n in model.names if model.infos[model.index[n]].group in ("camera", "target")]
    return cf, closedform.start_values(model, q, measured, rot, free, cf)[0]


_READINGS = {"columns": "the columns swapped", "units": "the lengths in another unit"}


def _read_as(f: Finding, measured: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """The measured positions as the cause ``f`` names would correct them."""
    if f.gate == "columns":
        best = min(itertools.permutations(range(3)), key=lambda p: float(np.median(
            np.linalg.norm(measured[:, list(p)] - pred, axis=1))))
        return measured[:, list(best)]
    ratio = float(np.median(np.linalg.norm(measured, axis=1)) /
                  np.median(np.linalg.norm(pred, axis=1)))
    scale = min(_UNITS, key=lambda k: abs(math.log(ratio / k)))
    return measured / scale


def judged(findings: list[Finding], model, q, measured, rot, cf, params) -> list[Finding]:
    """Keep a finding that names a cause (swapped columns, units) only when reading the data
    that way explains them better (closed-form residual at most half) than the closed-form
    start does; otherwise say what was measured and how far the start is from explaining it."""
    if cf is None:
        return findings
    from viscal.calibrate import closedform

    pred = model.predict(q, params).points
    out = []
    for f in findings:
        if f.gate not in _READINGS:
            out.append(f)
            continue
        alt = closedform.estimate(model, q, _read_as(f, measured, pred), rot)
        if alt is not None and alt.best.cost <= 0.25 * cf.best.cost:  # half the RMS
            out.append(f)
            continue
        b = cf.best
        out.append(Finding("start", f"the closed-form start (OpenCV {b.method}) is "
                                    f"{b.rms_position * 1000:.3g} mm / "
                                    f"{math.degrees(b.rms_rotation):.3g} deg RMS from the "
                                    f"measured poses, and reading them with "
                                    f"{_READINGS[f.gate]} explains them no better ({f.message})"))
    return out


def _data_arrays(model, cs):
    idx = np.flatnonzero(cs.valid)
    q = cs.joint_matrix(model.joint_names)[idx]
    pose = model.fixture.oriented and cs.rotations() is not None
    return q, cs.measured[idx], 6 if pose else 3


def calibrate_checked(model, cs, mode: str = "full", selection=None, options=None,
                      force: bool = False, note=lambda text: None, per_session=()):
    """:func:`~viscal.calibrate.engine.calibrate_set` with the sanity gates around it.

    Returns ``(result, warnings)``; raises :class:`GateError` on the first failed gate
    unless ``force`` (then every failed gate is a warning). ``note(text)`` is told when the
    robust loss replaces a broken-down linear one (also recorded in ``result.message``)."""
    from viscal.calibrate.engine import Options, calibrate_set

    options = options or Options()
    warnings: list[Finding] = []

    def gate(findings):
        for f in findings:
            if not force:
                raise GateError(f)
            warnings.append(f)

    from viscal.calibrate.ambiguity import resolve_set  # single markers: the motion chooses
    cs, ambiguous = resolve_set(model, cs)
    q, measured, width = _data_arrays(model, cs)
    if selection is None:
        from viscal.calibrate.selection import select

        selection = select(model, mode)  # what the engine would select
    n_sel = None if mode == "complete" else len(selection)
    from viscal.calibrate.evaluate import set_targets
    target = set_targets(model, cs, np.flatnonzero(cs.valid))  # names file, line and field
    # start, then judge: pose data are judged against the closed-form start, not the
    # model's rough first guess of its mounts
    cf, start = _start(model, cs, q, measured, width, target, per_session)
    found = check_data(model, q, measured, n_sel, width, target, start)
    if cf is not None:
        rot = cs.rotations()[np.flatnonzero(cs.valid)]
        found = judged(found, model, q, measured, rot, cf, start)
    gate(found)
    res = calibrate_set(model, cs, mode, selection, options, per_session=per_session,
                        closed_form=cf)
    text = ""
    if (res.n_free and options.loss == "linear" and options.reject
            and options.solver != "nelder-mead"):
        why = breakdown(res)
        if why:
            robust = calibrate_set(model, cs, mode, selection, replace(options, loss=ROBUST_LOSS),
                                   per_session=per_session, closed_form=cf)
            if robust.n_free and (robust.after_inliers["median"]
                                  < ROBUST_GAIN * res.after_inliers["median"]):
                text = (f"outlier rejection broke down with the linear loss ({why}); re-ran "
                        f"with the robust loss {ROBUST_LOSS}: median inlier residual "
                        f"{res.after_inliers['median'] * 100:.3g} -> "
                        f"{robust.after_inliers['median'] * 100:.3g} cm, "
                        f"{len(robust.rejected)} samples rejected")
                res = robust
    if text:
        note(text)
    gate(check_result(res, q, width))
    res.rejected = sorted(res.rejected + ambiguous)
    if text:
        res.message = "; ".join(t for t in (res.message, text) if t)
    return res, warnings
