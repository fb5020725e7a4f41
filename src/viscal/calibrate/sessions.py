"""Per-session mounts: one target (or camera) mount per session, shared robot parameters.

A calibration set may hold several sessions (a ``session`` label per row): the fixture
re-grasped, the board re-taped, the camera knocked. With ``per_session=("target",)`` each
session label gets its own copy of the free target-mount parameters, named
``<name>@<label>`` (``fixture.x@day2``), while every other parameter is shared. The
calibrated model carries the last session's mount (the one a robot most likely still
has); every session's mount goes to the model's ``meta["sessions"]``.

:class:`Plan` builds the :class:`~viscal.calibrate.problem.Layout` that maps the free
vector to one parameter vector per session.
"""

from __future__ import annotations

import numpy as np

from viscal.calibrate.problem import Layout
from viscal.calibrate.selection import Selection
from viscal.errors import CalibrationError
from viscal.kinematics.model import RobotModel

PER_SESSION_GROUPS = ("target", "camera")


class Plan:
    """Session labels (first-appearance order), each sample's session index (N,), and the
    model parameters that get a copy per session."""

    def __init__(self, labels: list[str], index: np.ndarray, mounts: set[str]):
        self.labels = labels
        self.index = index
        self.mounts = mounts

    @property
    def active(self) -> bool:
        """Whether any parameter has a copy per session (mounts are empty without)."""
        return bool(self.mounts)

    @property
    def last_label(self) -> str | None:
        return self.labels[-1] if self.active else None

    def _split(self, sel: Selection) -> tuple[list[int], list[int]]:
        per = [k for k, n in enumerate(sel.free) if n in self.mounts] if self.active else []
        shared = [k for k in range(len(sel.free)) if k not in per]
        return shared, per

    def layout(self, model: RobotModel, sel: Selection, values: np.ndarray,
               sigma: np.ndarray) -> Layout:
        """The layout of ``sel`` with per-session copies; prior mean ``values`` (P,)."""
        from viscal.calibrate.priors import default_sigmas
        shared, per = self._split(sel)
        free_idx = sel.free_index
        names = [sel.free[k] for k in shared]
        cols = list(shared)
        n_s = len(self.labels) if per else 1
        if per:
            for lab in self.labels:
                names += [f"{sel.free[k]}@{lab}" for k in per]
                cols += per
        mats = []
        for s in range(n_s):
            m = np.zeros((model.n_params, len(names)))
            m[:, :len(shared)] = sel.matrix[:, shared]
            if per:
                start = len(shared) + s * len(per)
                m[:, start:start + len(per)] = sel.matrix[:, per]
            mats.append(m)
        idx = free_idx[cols]
        return Layout(names, mats, values.copy(), values[idx].copy(), sigma[idx].copy(),
                      default_sigmas(model)[idx], sigma.copy())

    def priority(self, sel: Selection) -> list[float]:
        """Identifiability priority of each layout column: its parameter's (copies alike)."""
        pr = sel.priority()
        shared, per = self._split(sel)
        out = [pr[k] for k in shared]
        if per:
            for _ in self.labels:
                out += [pr[k] for k in per]
        return out

    def final_params(self, layout: Layout, x: np.ndarray) -> np.ndarray:
        """The calibrated model's parameters: shared values and the last session's mount."""
        return layout.params(x, len(layout.matrices) - 1)

    def session_values(self, layout: Layout, x: np.ndarray) -> dict:
        """label -> {parameter name: value} of each session's mount (empty without)."""
        if len(layout.matrices) <= 1:
            return {}
        out = {}
        for s, lab in enumerate(self.labels):
            suffix = f"@{lab}"
            out[lab] = {n[:-len(suffix)]: float(v) for n, v in zip(layout.names, x)
                        if n.endswith(suffix)}
        return out


def plan(model: RobotModel, sel: Selection, sessions, per_session, n: int) -> Plan:
    """The session plan of a calibration on ``n`` samples labelled ``sessions`` (N,) (or
    None), with a mount per session for the groups in ``per_session``."""
    per_session = tuple(per_session or ())
    bad = [g for g in per_session if g not in PER_SESSION_GROUPS]
    if bad:
        raise CalibrationError(f"--per-session takes {', '.join(PER_SESSION_GROUPS)}, not "
                               f"{', '.join(bad)}")
    if sessions is None or not per_session:
        return Plan([None], np.zeros(n, dtype=int), set())
    sessions = np.asarray(sessions)
    if sessions.shape != (n,):
        raise CalibrationError(f"sessions must label each of the {n} samples")
    labels, first, index = np.unique(sessions, return_index=True, return_inverse=True)
    order = np.argsort(first)  # first-appearance order
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    labels = [str(labels[k]) for k in order]
    index = rank[index.ravel()]
    infos = {i.name: i for i in model.infos}
    mounts = {nm for nm in sel.free if infos[nm].group in per_session}
    if not mounts:
        raise CalibrationError(f"--per-session {','.join(per_session)}: the calibration frees "
                               "no parameter of that group")
    return Plan(labels, index, mounts)


def check_counts(plan_: Plan, ids=None) -> None:
    """Every session must have at least as many samples as its mount has parameters (a
    mount fitted to fewer could not be told from noise, even with a pose per sample); the
    error names the session and its first sample (an index into ``ids`` if given)."""
    if not plan_.active:
        return
    n_mount = len(plan_.mounts)
    counts = np.bincount(plan_.index, minlength=len(plan_.labels))
    for s, (lab, c) in enumerate(zip(plan_.labels, counts)):
        if c < n_mount:
            first = int(np.flatnonzero(plan_.index == s)[0])
            row = int(ids[first]) if ids is not None else first
            raise CalibrationError(
                f"session {lab!r} (first at sample {row}) has {c} sample(s), fewer than the "
                f"{n_mount} parameters of its own mount",
                column="session")
