"""The 6-D pose residual: the point residual (m) and the eye-frame rotation residual
``log(R_pred R_meas^T)`` (rad) times ``w_rot`` (m per rad), or both whitened by the
sample's 6x6 covariance. The engine's own (:func:`viscal.calibrate.problem.sample_residuals`
on data with rotations)."""

from __future__ import annotations

from viscal.calibrate.problem import sample_residuals


class PoseResidual:
    name = "pose"

    def applies(self, data) -> bool:
        return data.rot is not None

    def evaluate(self, model, p, data, idx, jacobian=False, moving=None, matrix=None):
        """Residuals (n, 6) of samples ``idx`` at parameters ``p`` and, with ``jacobian``,
        their Jacobian (n, 6, F) with respect to the free vector."""
        return sample_residuals(model, p, data, idx, jacobian, moving, matrix)
