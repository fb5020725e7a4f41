"""The check that a ROS ``camera_info`` matrix is a pinhole matrix (row-major K 3x3 or
P 3x4): positive focal lengths (px), no skew, a last row of ``0 0 1`` (and ``0`` in P).
Used by :func:`viscal.vision.camera.from_camera_info` for ``K`` always and for ``P`` when
it is set, so a file whose ``K`` has fx 0, skew or ``K[2,2] = 2`` is refused even when the
camera built is the rectified one of ``P``."""

from __future__ import annotations

import numpy as np

from viscal.errors import VisionError


def check_matrix(M: np.ndarray, name: str, focal: tuple[int, int], zero: tuple[int, ...],
                 one: int) -> None:
    """A pinhole matrix (row-major K 3x3 or P 3x4): positive focal lengths, no skew, a last
    row of (0, 0, 1[, 0]); VisionError naming the element otherwise."""
    cols = 3 if M.size == 9 else 4
    where = lambda i: f"{name}[{i // cols},{i % cols}]"  # noqa: E731
    for i in focal:
        if not M[i] > 0:
            raise VisionError(f"{where(i)} (a focal length) must be positive (px), got {M[i]:g}",
                              column=name)
    if M[1] != 0.0:
        raise VisionError(f"skewed cameras ({where(1)} != 0) are not supported, got {M[1]:g}",
                          column=name)
    for i in zero:
        if M[i] != 0.0:
            raise VisionError(f"{where(i)} must be 0 (a pinhole matrix), got {M[i]:g}",
                              column=name)
    if M[one] != 1.0:
        raise VisionError(f"{where(one)} must be 1 (a pinhole matrix), got {M[one]:g}",
                          column=name)
