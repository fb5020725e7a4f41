"""Drawing for the board pages: detected corners and the board's axes on a camera image,
the paper's split view on corners (detected red; predicted by the previous calibration
blue, left; by the new one green, right), thumbnails. Images are BGR uint8; points px.
"""

from __future__ import annotations

import numpy as np

RED, BLUE, GREEN = (0, 0, 255), (255, 0, 0), (0, 190, 0)
AXES = ((0, 0, 255), (0, 200, 0), (255, 64, 0))  # x red, y green, z blue (the usual colours)


def _colour(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()


def _pts(uv) -> list[tuple[int, int]]:
    uv = np.asarray(uv, float).reshape(-1, 2)
    ok = np.all(np.isfinite(uv), axis=1) & (np.abs(uv) < 1e5).all(axis=1)
    return [(int(round(u)), int(round(v))) for u, v in uv[ok]]


def corners(img: np.ndarray, uv, colour, radius: int = 4, cross: bool = False) -> None:
    """Mark pixels ``uv`` (K, 2) on ``img`` in place: circles, or crosses."""
    import cv2

    for p in _pts(uv):
        if cross:
            cv2.drawMarker(img, p, colour, cv2.MARKER_CROSS, 2 * radius + 2, 1, cv2.LINE_AA)
        else:
            cv2.circle(img, p, radius, colour, 1, cv2.LINE_AA)


def axes(img: np.ndarray, camera, position, rotation, length: float) -> None:
    """The board frame's axes (``length`` m) at pose ``(position, rotation)`` in place."""
    import cv2

    ends = np.vstack([np.zeros(3), np.eye(3) * length]) @ np.asarray(rotation).T + position
    if (ends[:, 2] <= 1e-3).any():
        return
    uv = camera.project(ends)
    o = _pts(uv[:1])
    if not o:
        return
    for k in range(3):
        e = _pts(uv[k + 1:k + 2])
        if e:
            cv2.arrowedLine(img, o[0], e[0], AXES[k], 2, cv2.LINE_AA, tipLength=0.15)


def caption(img: np.ndarray, text: str, line: int = 0) -> None:
    import cv2

    y = 18 + 18 * line
    cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)


def live_view(image: np.ndarray, camera, pose, board_length: float, lines: list[str],
              scale: float = 1.0) -> np.ndarray:
    """The live camera image with the detected corners (red), the board's axes and
    ``lines`` of text; ``pose`` a BoardPose or None."""
    import cv2

    img = _colour(image)
    if pose is not None and len(pose.image_points):
        corners(img, pose.image_points, RED)
        if pose.valid:
            axes(img, camera, pose.position, pose.rotation, board_length)
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    for k, t in enumerate(lines):
        caption(img, t, k)
    return img


def split_corners(image: np.ndarray | None, size: tuple[int, int], detected, previous, updated,
                  text: str, scale: float = 0.75) -> np.ndarray:
    """The paper's split view on corners: left the detected corners (red) with those the
    previous calibration predicts (blue crosses), right with the new one's (green)."""
    import cv2

    w, h = size
    base = _colour(image) if image is not None else np.zeros((h, w, 3), np.uint8)
    halves = []
    for pred, col, name in ((previous, BLUE, "previous (blue)"), (updated, GREEN, "new (green)")):
        half = base.copy()
        corners(half, detected, RED)
        if pred is not None:
            corners(half, pred, col, cross=True)
        half = cv2.resize(half, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        caption(half, name)
        halves.append(half)
    bar = np.full((halves[0].shape[0], 4, 3), 255, np.uint8)
    out = np.hstack([halves[0], bar, halves[1]])
    strip = np.zeros((24, out.shape[1], 3), np.uint8)
    caption(strip, text)
    return np.vstack([out, strip])


def thumbnail(image: np.ndarray, detected, width: int = 160) -> np.ndarray:
    """A small copy of a sample's image with its detected corners."""
    import cv2

    img = _colour(image)
    corners(img, detected, RED, radius=6)
    s = width / img.shape[1]
    return cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
