"""The 3-D point residual: predicted minus measured target position (m, eye frame), 3 per
sample, whitened by each sample's covariance where it carries one. The engine's own
(:func:`viscal.calibrate.problem.sample_residuals` on data without rotations)."""

from __future__ import annotations

from viscal.calibrate.problem import sample_residuals


class PointResidual:
    name = "point"

    def applies(self, data) -> bool:
        return data.rot is None

    def evaluate(self, model, p, data, idx, jacobian=False, moving=None, matrix=None):
        """Residuals (n, 3) m of samples ``idx`` at parameters ``p`` and, with
        ``jacobian``, their Jacobian (n, 3, F) with respect to the free vector."""
        return sample_residuals(model, p, data, idx, jacobian, moving, matrix)
