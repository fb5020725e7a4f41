"""Server-side images of the displays (OpenCV): the camera view with the paper's overlays.

The paper's conventions (section II-A): visual measurements in **red**; kinematic
predictions with the *previous* calibration in **blue**, in the left image of a split
display; predictions with the *updated* calibration in **green**, in the right image.
:func:`split_view` draws exactly that from one camera image. Everything passed in is SI
(eye-frame points in m); only the labels drawn on the image are in cm.

With several arms, every hand's fixture is predicted: the measured target's predictions as
above, labelled with its name, and the other targets' (``Overlay.others``) in the same
colours, thinner and labelled, without a measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viscal.vision.camera import PinholeCamera

# BGR for OpenCV; the pages use the same colours (see static/viscal.css)
RED = (40, 40, 230)
BLUE = (255, 110, 30)
GREEN = (60, 200, 40)
WHITE = (240, 240, 240)
GREY = (150, 150, 150)
HEX = {"measured": "#e62828", "previous": "#1e6eff", "updated": "#28c83c"}
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


@dataclass
class Overlay:
    """What to draw on one camera view (eye-frame points, m; NaN/None = absent)."""

    measured: np.ndarray | None = None     # the visual measurement (red)
    previous: np.ndarray | None = None     # prediction with the previous calibration (blue)
    updated: np.ndarray | None = None      # prediction with the updated calibration (green)
    radius: float = 0.0                    # fixture radius, m (outline size)
    stale: bool = False                    # the measurement is older than the image
    label: str = ""                        # several arms: the measured target's name
    # several arms: the other targets' (name, previous, updated) predictions, eye frame, m
    others: tuple = ()


def depth_to_bgr(depth: np.ndarray, around: float | None = None) -> np.ndarray:
    """A depth map (m, NaN = none) as a shaded grey BGR image: near = bright, none = black.

    ``around`` (m) centres the grey range on that depth (e.g. the fixture's)."""
    z = np.asarray(depth, dtype=np.float32)
    ok = np.isfinite(z) & (z > 0)
    if not ok.any():
        return np.zeros(z.shape + (3,), np.uint8)
    if around is not None and np.isfinite(around):
        lo, hi = around - 0.35, around + 0.8
    else:
        lo, hi = 0.2, 2.0
    g = np.clip((np.where(ok, z, hi) - lo) * (1.0 / (hi - lo)), 0.0, 1.0)  # NaN: none
    g = (45.0 + 200.0 * (1.0 - g)).astype(np.uint8)
    g[~ok] = 0
    import cv2

    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def _finite(p) -> bool:
    return p is not None and bool(np.all(np.isfinite(np.asarray(p, dtype=float))))


def _pixel(camera: PinholeCamera, p: np.ndarray, scale: float):
    if not _finite(p) or p[2] <= 0:
        return None
    uv = camera.project(np.asarray(p, dtype=float))
    if not np.all(np.isfinite(uv)):
        return None
    return (int(round((uv[0] + 0.5) * scale - 0.5)), int(round((uv[1] + 0.5) * scale - 0.5)))


def _radius_px(camera: PinholeCamera, p: np.ndarray, r: float, scale: float) -> int:
    return max(3, int(round(camera.fx * r / max(float(p[2]), 1e-3) * scale)))


def text(img: np.ndarray, s: str, org, colour=WHITE, scale: float = 0.45) -> None:
    """Label with a dark box behind it, readable on any background."""
    import cv2

    (w, h), base = cv2.getTextSize(s, _FONT, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), (0, 0, 0), -1)
    cv2.putText(img, s, (x, y), _FONT, scale, colour, 1, cv2.LINE_AA)


def draw_overlay(img: np.ndarray, camera: PinholeCamera, ov: Overlay, which: str,
                 scale: float = 1.0) -> None:
    """Draw the measurement (red) and one prediction (``which``: 'previous' blue or
    'updated' green) on ``img`` (BGR, camera size times ``scale``), joined by a line."""
    import cv2

    pred = ov.previous if which == "previous" else ov.updated
    colour = BLUE if which == "previous" else GREEN
    m_px = _pixel(camera, ov.measured, scale)
    p_px = _pixel(camera, pred, scale)
    for name, o_prev, o_upd in ov.others:
        o = o_prev if which == "previous" else o_upd
        o_px = _pixel(camera, o, scale)
        if o_px is not None:
            cv2.circle(img, o_px, _radius_px(camera, o, ov.radius, scale), colour, 1, cv2.LINE_AA)
            cv2.drawMarker(img, o_px, colour, cv2.MARKER_TILTED_CROSS, 8, 1, cv2.LINE_AA)
            text(img, name, (o_px[0] + 8, o_px[1] - 8), colour, 0.38)
    if m_px is not None and p_px is not None:
        cv2.line(img, m_px, p_px, WHITE, 1, cv2.LINE_AA)
    if p_px is not None:
        r = _radius_px(camera, pred, ov.radius, scale)
        cv2.circle(img, p_px, r, colour, 2, cv2.LINE_AA)
        cv2.drawMarker(img, p_px, colour, cv2.MARKER_TILTED_CROSS, 12, 2, cv2.LINE_AA)
        if ov.label:
            text(img, f"{ov.label} (measured)", (p_px[0] + 10, p_px[1] + 18), colour, 0.38)
    if m_px is not None:
        r = _radius_px(camera, ov.measured, ov.radius, scale)
        c = tuple(int(0.55 * x) for x in RED) if ov.stale else RED
        cv2.circle(img, m_px, r, c, 2, cv2.LINE_AA)
        cv2.circle(img, m_px, 4, c, -1, cv2.LINE_AA)


def _err_cm(a, b) -> str:
    if not (_finite(a) and _finite(b)):
        return "n/a"
    return f"{np.linalg.norm(np.asarray(a) - np.asarray(b)) * 100:.2f} cm"


def split_view(base: np.ndarray, camera: PinholeCamera, ov: Overlay, *,
               scale: float = 1.0, caption: str = "", legend: bool = True) -> np.ndarray:
    """The paper's split display: the same camera image twice, side by side; left with
    the measurement (red) and the previous calibration's prediction (blue), right with
    the measurement and the updated calibration's prediction (green)."""
    import cv2

    h, w = int(round(camera.height * scale)), int(round(camera.width * scale))
    if base.shape[:2] != (h, w):
        base = cv2.resize(base, (w, h), interpolation=cv2.INTER_LINEAR)
    out = np.zeros((h, 2 * w + 4, 3), np.uint8)
    out[:, w:w + 4] = 90
    for k, which in enumerate(("previous", "updated")):
        panel = base.copy()
        draw_overlay(panel, camera, ov, which, scale)
        if legend:
            pred = ov.previous if which == "previous" else ov.updated
            colour = BLUE if which == "previous" else GREEN
            name = "blue: previous calibration" if which == "previous" else \
                "green: updated calibration"
            text(panel, name, (8, 18), colour)
            text(panel, "red: visual measurement" + (" (stale)" if ov.stale else ""),
                 (8, 38), RED)
            text(panel, f"error {_err_cm(ov.measured, pred)}", (8, 58))
        out[:, k * (w + 4):k * (w + 4) + w] = panel
    if caption:
        text(out, caption, (8, h - 10), WHITE)
    return out


def encode_jpeg(img: np.ndarray, quality: int = 80) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 BGR image
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def preview_camera(camera: PinholeCamera, scale: float) -> PinholeCamera:
    """The same camera at ``scale`` times the resolution (pixel centres kept consistent)."""
    w = max(16, int(round(camera.width * scale)))
    h = max(12, int(round(camera.height * scale)))
    sx, sy = w / camera.width, h / camera.height
    return PinholeCamera(w, h, camera.fx * sx, camera.fy * sy, (camera.cx + 0.5) * sx - 0.5,
                         (camera.cy + 0.5) * sy - 0.5, name=f"{camera.name or 'camera'}-preview")
