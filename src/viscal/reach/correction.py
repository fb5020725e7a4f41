"""The paper's workspace correction (IV-D): vision/kinematics mismatches recorded at taught
locations, interpolated between them.

Before the calibration, Robonaut's wrench grasping used "a 6DOF Cartesian-space
vision-workspace correction ... a linear interpolation between vision/workspace mismatches
recorded at several locations using teleoperator data". Here the goals are points (the
grasp point of an object), so the correction is 3-DOF: at each of nine taught locations
on a 3 x 3 grid a teleoperator has put the hand on the object, and the mismatch
``m_k = seen_k - predicted_k`` (the hand as the eyes see it minus where the nominal model
puts it at the recorded joint angles, eye frame, m) is kept. For a new goal ``y`` the
correction is the mismatch interpolated *bilinearly* over the grid, in the grid's own
coordinates ``(u, v)`` in [0, 2]^2 (an affine least-squares map from the eye frame fitted
to the nine locations: the plane they span), held constant beyond the grid's edges and
along the direction off that plane. The model is then asked for ``y - m(y)``: where it
must believe the hand is for the eyes to see it at ``y``.
"""

from __future__ import annotations

import numpy as np

from viscal.errors import ModelError


class WorkspaceCorrection:
    """Mismatches ``mismatch`` (9, 3) m recorded at ``seen`` (9, 3) m (eye frame), the
    locations of a 3 x 3 grid in row-major order (``k = 3 i + j``: grid coordinates
    ``(u, v) = (i, j)``)."""

    def __init__(self, seen: np.ndarray, mismatch: np.ndarray):
        seen = np.asarray(seen, dtype=float)
        mismatch = np.asarray(mismatch, dtype=float)
        if seen.shape != (9, 3) or mismatch.shape != (9, 3):
            raise ModelError("a workspace correction needs 9 taught locations and 9 "
                             f"mismatches (3 x 3 grid), got {seen.shape} and {mismatch.shape}")
        self.seen, self.mismatch = seen, mismatch
        uv = np.array([(i, j) for i in range(3) for j in range(3)], dtype=float)
        a = np.column_stack([seen, np.ones(9)])
        self._map, *_ = np.linalg.lstsq(a, uv, rcond=None)  # (4, 2): eye point -> (u, v)
        self._grid = mismatch.reshape(3, 3, 3)

    def grid_coordinates(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) grid coordinates of eye-frame points (N, 3) (unclamped)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return np.column_stack([p, np.ones(len(p))]) @ self._map

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """The interpolated mismatch (N, 3) m at eye-frame points (N, 3)."""
        uv = np.clip(self.grid_coordinates(points), 0.0, 2.0)
        i0 = np.minimum(np.floor(uv[:, 0]).astype(int), 1)
        j0 = np.minimum(np.floor(uv[:, 1]).astype(int), 1)
        fu, fv = (uv[:, 0] - i0)[:, None], (uv[:, 1] - j0)[:, None]
        g = self._grid
        return ((1 - fu) * (1 - fv) * g[i0, j0] + fu * (1 - fv) * g[i0 + 1, j0]
                + (1 - fu) * fv * g[i0, j0 + 1] + fu * fv * g[i0 + 1, j0 + 1])

    def corrected(self, points: np.ndarray) -> np.ndarray:
        """The goals to give the uncorrected model: ``y - m(y)`` (N, 3)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return p - self(p)
