"""Pairing camera frames with joint states by their stamps, for samples taken in motion.

A frame stamped ``s`` (s) gets the joint angles linearly interpolated at ``s`` in the
joint stream (never the median of a still period) and the joint velocity there, the mean
of the one-sided differences over ``half_window`` s either side (rad/s; the window keeps
encoder noise from reading as speed). A frame is *refused*, with its reason, when

* ``outside``: ``s +- half_window`` is not inside the stream (before its first or after its
  last reading: no extrapolation);
* ``gap``: two consecutive readings within that window are more than ``max_gap`` s apart
  (a dropped stream: the interpolation would be a guess);
* ``accelerating``: the two one-sided velocities differ by more than ``max_accel *
  half_window`` (rad/s): the joints change speed there, where the first-order model of the
  time offset (``q + dq * offset``, :mod:`viscal.kinematics.timing`) stops being exact
  (a teleoperation script's corners).

Everything is vectorised over frames; stamps must come from one clock per stream (header
stamps, not receive times), so nothing drifts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HALF_WINDOW = 0.05  # s
MAX_GAP = 0.1       # s between joint readings around a frame
MAX_ACCEL = 2.0     # rad/s^2: above it a frame's velocity is not one velocity


@dataclass
class Pairing:
    """Per frame: joint angles ``q`` (K, J) rad and velocities ``dq`` (K, J) rad/s at its
    stamp (NaN where refused) and the refusal ``reason`` ('' where paired)."""

    q: np.ndarray
    dq: np.ndarray
    reason: list[str]

    @property
    def ok(self) -> np.ndarray:
        return np.array([r == "" for r in self.reason], dtype=bool)

    def counts(self) -> dict[str, int]:
        """How many frames were refused, by reason."""
        out: dict[str, int] = {}
        for r in self.reason:
            if r:
                key = r.split(":")[0]
                out[key] = out.get(key, 0) + 1
        return out


def _interp(stamps: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(stamps, s, side="right") - 1, 0, len(stamps) - 2)
    t0, t1 = stamps[k], stamps[k + 1]
    w = np.where(t1 > t0, (s - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)
    return q[k] + w[:, None] * (q[k + 1] - q[k])


def pair(stamps, positions, frame_stamps, *, half_window: float = HALF_WINDOW,
         max_gap: float = MAX_GAP, max_accel: float = MAX_ACCEL) -> Pairing:
    """Joint states of the stream (``stamps`` (M,) s increasing, ``positions`` (M, J) rad)
    at each of ``frame_stamps`` (K,) s; see the module doc for the refusals."""
    t = np.asarray(stamps, dtype=float)
    qs = np.asarray(positions, dtype=float)
    s = np.atleast_1d(np.asarray(frame_stamps, dtype=float))
    k, j = len(s), qs.shape[1] if qs.ndim == 2 else 0
    q, dq = np.full((k, j), np.nan), np.full((k, j), np.nan)
    reason = [""] * k
    if len(t) < 2:
        return Pairing(q, dq, ["outside: fewer than 2 joint readings"] * k)
    h = float(half_window)
    lo, hi = s - h, s + h
    outside = (lo < t[0]) | (hi > t[-1]) | ~np.isfinite(s)
    # the largest gap between readings bracketing [s - h, s + h]
    gaps = np.diff(t)
    a = np.clip(np.searchsorted(t, lo, side="right") - 1, 0, len(gaps) - 1)
    b = np.clip(np.searchsorted(t, hi, side="left"), 1, len(t) - 1)
    b = np.maximum(b, a + 1)
    span = np.arange(int((b - a).max()) if k else 0)  # the gaps of each window, as a matrix
    idx = np.minimum(a[:, None] + span[None, :], len(gaps) - 1)
    worst = np.where(span[None, :] < (b - a)[:, None], gaps[idx], -np.inf).max(axis=1, initial=-np.inf)
    ok = ~outside & (worst <= max_gap)
    if ok.any():
        sk = s[ok]
        q_mid = _interp(t, qs, sk)
        before = (q_mid - _interp(t, qs, sk - h)) / h
        after = (_interp(t, qs, sk + h) - q_mid) / h
        q[ok], dq[ok] = q_mid, 0.5 * (before + after)
        accel = np.max(np.abs(after - before), axis=1) / h
        for i, acc in zip(np.flatnonzero(ok), accel):
            if acc > max_accel:
                reason[i] = (f"accelerating: {acc:.2g} rad/s^2 > {max_accel:g} around the stamp "
                             "(the first-order time offset would be wrong)")
    for i in np.flatnonzero(outside):
        reason[i] = (f"outside: stamp {s[i]:.3f} s +- {h:g} s is not within the joint stream "
                     f"({t[0]:.3f} .. {t[-1]:.3f} s)")
    for i in np.flatnonzero(~outside & (worst > max_gap)):
        reason[i] = (f"gap: joint readings {worst[i]:.3g} s apart around the stamp "
                     f"(> {max_gap:g} s)")
    bad = np.array([r != "" for r in reason], dtype=bool)
    q[bad], dq[bad] = np.nan, np.nan
    return Pairing(q, dq, reason)
