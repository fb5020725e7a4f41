"""Distance errors between measured and predicted fixture centres (metres)."""

from __future__ import annotations

import numpy as np

from viscal.kinematics.model import RobotModel


def distances(model: RobotModel, q: np.ndarray, measured: np.ndarray,
              params: np.ndarray | None = None) -> np.ndarray:
    """Per-sample distance |P_v,i - P_e,i| (N,) in metres."""
    if len(q) == 0:
        return np.zeros(0)
    return np.linalg.norm(measured - model.predict(q, params).points, axis=1)


def stats(d: np.ndarray) -> dict[str, float | int]:
    """Mean, median, RMS and max of distances ``d`` (m), and their count."""
    if d.size == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "rms": float("nan"),
                "max": float("nan")}
    return {"n": int(d.size), "mean": float(d.mean()), "median": float(np.median(d)),
            "rms": float(np.sqrt(np.mean(d ** 2))), "max": float(d.max())}
