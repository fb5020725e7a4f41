"""Distance errors between measured and predicted fixture centres (metres)."""

from __future__ import annotations

import numpy as np

from viscal.kinematics.model import RobotModel


def distances(model: RobotModel, q: np.ndarray, measured: np.ndarray,
              params: np.ndarray | None = None, target: np.ndarray | None = None) -> np.ndarray:
    """Per-sample distance |P_v,i - P_e,i| (N,) in metres (``target`` (N,): each sample's
    target index, for several arms)."""
    if len(q) == 0:
        return np.zeros(0)
    return np.linalg.norm(measured - model.predict(q, params, target=target).points, axis=1)


def set_targets(model: RobotModel, cs, idx: np.ndarray | None = None) -> np.ndarray | None:
    """The target index of each sample ``idx`` of set ``cs`` (None: no ``target`` column,
    every sample measures the primary target); an unknown name is a ModelError."""
    labels = getattr(cs, "targets", None)
    if labels is None:
        return None
    labels = np.asarray(labels, dtype=object)
    return model.target_index(list(labels if idx is None else labels[idx]))


def stats(d: np.ndarray) -> dict[str, float | int]:
    """Mean, median, RMS and max of distances ``d`` (m), and their count."""
    if d.size == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "rms": float("nan"),
                "max": float("nan")}
    return {"n": int(d.size), "mean": float(d.mean()), "median": float(np.median(d)),
            "rms": float(np.sqrt(np.mean(d ** 2))), "max": float(d.max())}
