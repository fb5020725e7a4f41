"""Errors per target, for a calibration of a model with several arms (each sample's target
in the set's ``target`` column): the distance statistics before and after, on the training
samples and on held-out ones, of every target the samples measure -- so that one arm's
large error is not hidden in the mean over both. Distances in metres.
"""

from __future__ import annotations

import numpy as np

from viscal.calibrate.evaluate import distances, set_targets, stats


def training_targets(res, cs) -> np.ndarray | None:
    """The target index of every training sample of ``res`` (computed on set ``cs``), in
    the order of ``res.distances_before``; None without a ``target`` column."""
    if getattr(cs, "targets", None) is None or len(res.initial.fixtures) == 1:
        return None
    ids = np.asarray(res.sample_ids, dtype=int)
    if len(ids) != len(res.distances_before):
        return None
    return set_targets(res.initial, cs, ids)


def test_targets(model, test_set) -> tuple[np.ndarray, np.ndarray | None]:
    """(valid rows, their target indices or None) of a held-out set."""
    idx = np.flatnonzero(test_set.valid)
    return idx, set_targets(model, test_set, idx)


def target_errors(res, cs, test_set=None) -> dict | None:
    """``{target name: {"before": {"train": st, "test": st}, "after": {...}}}`` (``st`` the
    distance statistics of :func:`viscal.calibrate.evaluate.stats`, m; ``test`` only with a
    ``test_set``), targets in the model's order; None when the set measures one target of a
    one-target model (the overall errors say it all). Held-out 'after' uses the
    per-session mounts as the overall held-out errors do."""
    model = res.initial
    t_train = training_targets(res, cs)
    t_test = None
    if test_set is not None and len(model.fixtures) > 1:
        idx, t_test = test_targets(model, test_set)
    if t_train is None and t_test is None:
        return None
    out: dict = {}
    present = set() if t_train is None else set(t_train.tolist())
    if t_test is not None:
        present |= set(t_test.tolist())
    for k in sorted(present):
        name = model.fixtures[k].name
        row = {"before": {}, "after": {}}
        if t_train is not None:
            sel = t_train == k
            row["before"]["train"] = stats(res.distances_before[sel])
            row["after"]["train"] = stats(res.distances_after[sel])
        out[name] = row
    if t_test is not None:
        from viscal.calibrate.sessiontest import test_distances

        q = test_set.joint_matrix(model.joint_names)[idx]
        y = test_set.measured[idx]
        labels = getattr(test_set, "sessions", None)
        labels = None if labels is None else np.asarray(labels)[idx]
        d_after, tested, _ = test_distances(res, q, y, labels, target=t_test)
        d_before = distances(model, q, y, target=t_test)
        for k in sorted(set(t_test.tolist())):
            sel = tested & (t_test == k)
            row = out[model.fixtures[k].name]
            row["before"]["test"] = stats(d_before[sel])
            row["after"]["test"] = stats(d_after[sel])
    return out


def target_lines(by_target: dict | None, error_line) -> list[str]:
    """Text lines of :func:`target_errors` (cm, through the report's ``error_line``)."""
    if not by_target:
        return []
    out = ["", "Errors by target (each arm's fixture):"]
    for name, row in by_target.items():
        for when in ("before", "after"):
            for part, label in (("train", "training"), ("test", "held-out")):
                if part in row[when]:
                    out.append(error_line(f"  {name}, {when}, {label}", row[when][part]))
    return out
