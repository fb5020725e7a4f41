"""The residual family of a calibration: what a sample's measurement is compared with.

One small interface (:class:`Residual`): a member has a ``name``, says which data it
``applies`` to, and gives each measurement's residuals with their analytic Jacobian.
One module per member:

================  =========================================================================
member            residual (units)
================  =========================================================================
``point``         :mod:`.point`: predicted minus measured target position, 3 per sample (m,
                  eye frame; whitened by the sample's covariance where it has one)
``pose``          :mod:`.pose`: the point residual plus the eye-frame rotation residual
                  ``log(R_pred R_meas^T)`` (rad, on the position scale), 6 per sample
``corners``       :mod:`.corners`: each detected board corner's pixel minus the board corner
                  moved by the predicted board pose, a per-view 6-DOF nuisance pose (the
                  robot's error in that view) and projected through the camera model with
                  its distortion (px), 2 per corner
================  =========================================================================

The point and pose members are the engine's own residuals (:func:`viscal.calibrate.problem.
sample_residuals`), named here; the corner member is solved by :mod:`viscal.calibrate.cornerfit`,
which adds its nuisance poses and the ``intrinsics`` group.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

NAMES = ("point", "pose", "corners")


class Residual(Protocol):
    """A residual member: ``name``; ``applies(data)`` whether it can be formed from the
    data; ``evaluate(...)`` the residuals and, when asked, their Jacobians."""

    name: str

    def applies(self, data) -> bool: ...

    def evaluate(self, *args, jacobian: bool = False, **kw) -> tuple[np.ndarray, object]: ...


def member(name: str) -> Residual:
    """The residual member called ``name`` (one of :data:`NAMES`)."""
    from viscal.errors import CalibrationError

    if name == "point":
        from viscal.calibrate.residuals.point import PointResidual
        return PointResidual()
    if name == "pose":
        from viscal.calibrate.residuals.pose import PoseResidual
        return PoseResidual()
    if name == "corners":
        from viscal.calibrate.residuals.corners import CornerResidual
        return CornerResidual
    raise CalibrationError(f"unknown residual {name!r} ({', '.join(NAMES)})")
