"""The debug view of one BallFinder run, after the paper's Fig. 5.

Left: the input image (intensity if given, else the depth map colour-mapped) with the search
window, the seed (blue) and the found centre (red: the fixture's outline and its centre)
projected with the camera model. Right: the slice of the Hough accumulator through the winning
vote (the plane of constant eye-frame z that contains it), colour-mapped and upscaled, with the
winner and the seed marked. Written with OpenCV only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viscal.errors import VisionError
from viscal.fileio import atomic_write_bytes
from viscal.vision.ballfinder import BallResult
from viscal.vision.camera import PinholeCamera

__all__ = ["debug_image", "write_debug_png"]

RED = (0, 0, 255)
BLUE = (255, 80, 0)
WHITE = (255, 255, 255)
GREY = (0, 190, 255)
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def _depth_grey(depth: np.ndarray, around: float | None = None) -> np.ndarray:
    """Depth as a grey BGR image, near = bright, no data = black; ``around`` (m) centres
    the range on the fixture's depth so it stands out."""
    z = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(z) & (z > 0)
    img = np.zeros(z.shape + (3,), np.uint8)
    if ok.any():
        if around is not None and np.isfinite(around):
            lo, hi = around - 0.3, around + 0.6
        else:
            lo, hi = np.percentile(z[ok], [2, 98])
        hi = hi if hi > lo else lo + 1e-3
        g = np.clip(np.where(ok, (z - lo) / (hi - lo), 1.0), 0, 1)
        g = (40 + 215 * (1 - g)).astype(np.uint8)
        g[~ok] = 0
        img = np.repeat(g[..., None], 3, axis=2)
    return img


def _text(img, s, org, colour=WHITE, scale=0.45):
    import cv2

    (w, h), base = cv2.getTextSize(s, _FONT, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), (0, 0, 0), -1)
    cv2.putText(img, s, org, _FONT, scale, colour, 1, cv2.LINE_AA)


def _cross(img, uv, colour, size=7, thickness=2):
    import cv2

    if uv is None or not np.all(np.isfinite(uv)):
        return
    p = (int(round(uv[0])), int(round(uv[1])))
    cv2.line(img, (p[0] - size, p[1]), (p[0] + size, p[1]), colour, thickness, cv2.LINE_AA)
    cv2.line(img, (p[0], p[1] - size), (p[0], p[1] + size), colour, thickness, cv2.LINE_AA)


def debug_image(depth: np.ndarray, camera: PinholeCamera, result: BallResult, *,
                intensity: np.ndarray | None = None, panel_height: int = 480) -> np.ndarray:
    """The Fig. 5 view as a BGR ``uint8`` image (see the module docstring)."""
    import cv2

    camera.check_image(np.asarray(depth).shape, what="depth image")
    if intensity is not None:
        intensity = np.asarray(intensity)
        camera.check_image(intensity.shape, what="intensity image")
        if intensity.dtype != np.uint8:
            raise VisionError("the intensity image must be 8-bit")
        left = cv2.cvtColor(intensity, cv2.COLOR_GRAY2BGR) if intensity.ndim == 2 else \
            intensity[..., :3].copy()
    else:
        c0 = np.asarray(result.center, dtype=float)
        left = _depth_grey(depth, float(c0[2]) if np.all(np.isfinite(c0)) else None)
    if result.window is not None:
        u0, v0, u1, v1 = result.window
        cv2.rectangle(left, (u0, v0), (u1 - 1, v1 - 1), GREY, 1)
    seed_uv = camera.project(result.seed) if np.all(np.isfinite(result.seed)) else None
    _cross(left, seed_uv, BLUE)
    c = np.asarray(result.center, dtype=float)
    if np.all(np.isfinite(c)) and c[2] > 0:
        # outline of the fitted sphere: project points of its silhouette circle
        r = result.radius
        d = float(np.linalg.norm(c))
        if d > r:
            axis = c / d
            a = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
            a /= np.linalg.norm(a)
            b = np.cross(axis, a)
            rho = r * np.sqrt(d * d - r * r) / d                # silhouette circle radius
            back = r * r / d                                     # its offset towards the eye
            t = np.linspace(0, 2 * np.pi, 90)
            ring = c - axis * back + rho * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
            uv = camera.project(ring)
            if np.all(np.isfinite(uv)):
                cv2.polylines(left, [np.round(uv).astype(np.int32)], True, RED, 2, cv2.LINE_AA)
        _cross(left, camera.project(c), RED)
    # legend
    status = "VALID" if result.valid else f"INVALID: {result.reason}"
    _text(left, status, (8, 18), (80, 255, 80) if result.valid else (80, 80, 255), 0.55)
    _text(left, "orange: search window", (8, 92), GREY)
    if np.all(np.isfinite(c)):
        _text(left, f"red: centre ({c[0]:+.4f}, {c[1]:+.4f}, {c[2]:.4f}) m", (8, 38), RED)
    _text(left, "blue: seed ({:+.3f}, {:+.3f}, {:.3f}) m".format(*np.asarray(result.seed)),
          (8, 56), BLUE)
    if np.isfinite(result.rms):
        _text(left, f"n {result.n_points}  rms {result.rms * 1e3:.2f} mm  inliers "
              f"{result.inlier_ratio:.2f}  margin {result.margin:.2f}", (8, 74))
    # right panel: accumulator slice through the winner
    h = panel_height
    if left.shape[0] != h:
        left = cv2.resize(left, (int(round(left.shape[1] * h / left.shape[0])), h),
                          interpolation=cv2.INTER_AREA)
    dbg = result.debug
    if dbg is None:
        right = np.zeros((h, h, 3), np.uint8)
        _text(right, "no Hough accumulator", (10, h // 2))
        _text(right, f"(stopped before voting: {result.reason})", (10, h // 2 + 20))
    else:
        i, j, k = dbg.winner
        sl = np.asarray(dbg.accumulator[:, :, k], dtype=np.float64).T   # rows y, cols x
        top = sl.max() if sl.max() > 0 else 1.0
        g = (255 * sl / top).astype(np.uint8)
        col = cv2.applyColorMap(g, cv2.COLORMAP_JET)
        n = sl.shape[0]
        s = max(1, h // n)
        col = cv2.resize(col, (n * s, n * s), interpolation=cv2.INTER_NEAREST)
        right = np.zeros((h, max(h, n * s), 3), np.uint8)
        right[:n * s, :n * s] = col
        cv2.rectangle(right, (i * s, j * s), (i * s + s - 1, j * s + s - 1), RED, 2)
        sc = np.floor((np.asarray(result.seed) - dbg.origin) / dbg.cell_size).astype(int)
        if np.all((sc >= 0) & (sc < n)):
            _cross(right, ((sc[0] + 0.5) * s, (sc[1] + 0.5) * s), BLUE, 6, 1)
        z = dbg.origin[2] + (k + 0.5) * dbg.cell_size
        _text(right, f"Hough votes, slice z = {z:.3f} m (cell {dbg.cell_size * 1e3:.0f} mm)",
              (8, 18))
        _text(right, f"x right, y down; max {top:.0f} (smoothed); red: winner, blue: seed",
              (8, 36))
    out = np.zeros((h, left.shape[1] + right.shape[1] + 4, 3), np.uint8)
    out[:, :left.shape[1]] = left
    out[:, left.shape[1] + 4:] = right[:h]
    return out


def write_debug_png(path: str | Path, depth: np.ndarray, camera: PinholeCamera,
                    result: BallResult, *, intensity: np.ndarray | None = None) -> None:
    """Write :func:`debug_image` as a PNG."""
    import cv2

    img = debug_image(depth, camera, result, intensity=intensity)
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise VisionError("the debug image must be a .png file", path=str(path))
    if p.parent and not p.parent.exists():
        raise VisionError("the debug image's folder does not exist", path=str(path))
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise VisionError("cannot encode the debug image", path=str(path))
    atomic_write_bytes(p, png.tobytes(), VisionError)
