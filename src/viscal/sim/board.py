"""Render a calibration board (chessboard, ChArUco, marker grid) into a pinhole colour or
mono camera image at a known pose, for the board detectors' tests and benchmarks.

The board is drawn procedurally in its own plane, so there is no texture to resample:
every pixel of the board's image is integrated over ``supersample^2`` sample points on a
regular grid (``jitter`` moves each at random within its cell) (each pixel's ray through a sub-pixel position, lens distortion removed by
:meth:`PinholeCamera.normalized`, intersected with the board plane -- the plane-to-image
homography, generalised to distorted cameras), each looking up the printed albedo
(black 0.05, white 0.85; ArUco / AprilTag bits from OpenCV's own marker images, the
marker and square positions from OpenCV's board objects). Around the pattern is a white
margin (``margin`` m), around the board a random smooth colour background. Then: uneven
illumination (a gain of 0.55-1.0 with a linear gradient across the image), optical blur
(a Gaussian PSF of ``blur_px``), shot and read noise (``sigma^2 = read^2 + shot * level``,
grey levels), 8-bit quantisation. The back of the board is plain grey.

Poses are ``x_cam = R x_board + t`` in the board frame of
:mod:`viscal.vision.targets.geometry`. Every random draw comes from the generator passed
in. Units: m, rad, px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from viscal.vision.camera import PinholeCamera
from viscal.vision.targets.geometry import BoardGeometry

BLACK, WHITE, BACK = 0.05, 0.85, 0.5


class BoardPattern:
    """The printed albedo of a board as a function of the point in OpenCV's board frame
    (origin top-left of the pattern, x right, y down, m)."""

    def __init__(self, board: BoardGeometry, margin: float):
        import cv2

        self.board, self.margin = board, float(margin)
        self.width, self.height = board.size
        if board.kind == "chessboard":
            return
        d = board.opencv_dictionary()
        bits = d.markerSize + 2
        ids = range(board.first_id, board.first_id + board.n_markers)
        self.cells = bits
        self.bits = np.stack([cv2.aruco.generateImageMarker(d, i, bits, borderBits=1) > 127
                              for i in ids])  # (M, bits, bits) True = white
        if board.kind == "charuco":
            from viscal.vision.targets.charuco import opencv_board
        else:
            from viscal.vision.targets.grid import opencv_board
        obj = np.asarray(opencv_board(board).getObjPoints(), float)  # (M, 4, 3)
        self.marker_origin = obj[:, 0, :2]  # top-left corner of each marker
        if board.kind == "charuco":
            s = board.square
            sq = np.floor((self.marker_origin + board.marker / 2) / s).astype(int)  # (M, 2) col,row
            self.marker_at = np.full((board.rows, board.cols), -1)
            self.marker_at[sq[:, 1], sq[:, 0]] = np.arange(len(sq))

    def albedo(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Albedo at board points (OpenCV frame, m); NaN outside the board and its margin."""
        b, m = self.board, self.margin
        out = np.full(x.shape, np.nan)
        on_board = (x >= -m) & (x <= self.width + m) & (y >= -m) & (y <= self.height + m)
        out[on_board] = WHITE
        inside = on_board & (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        xi, yi = x[inside], y[inside]
        val = np.full(xi.shape, WHITE)
        if b.kind == "chessboard":
            black = (np.floor(xi / b.square) + np.floor(yi / b.square)) % 2 == 0
            val[black] = BLACK
        else:
            if b.kind == "charuco":
                c = np.minimum((xi / b.square).astype(int), b.cols - 1)
                r = np.minimum((yi / b.square).astype(int), b.rows - 1)
                k = self.marker_at[r, c]
                val[k < 0] = BLACK  # squares without a marker are the black ones
            else:
                pitch = b.marker + b.separation
                c = np.minimum((xi / pitch).astype(int), b.cols - 1)
                r = np.minimum((yi / pitch).astype(int), b.rows - 1)
                k = r * b.cols + c
            has = k >= 0
            kk = np.where(has, k, 0)
            lx = (xi - self.marker_origin[kk, 0]) / b.marker
            ly = (yi - self.marker_origin[kk, 1]) / b.marker
            in_marker = has & (lx >= 0) & (lx < 1) & (ly >= 0) & (ly < 1)
            cx = np.clip((lx * self.cells).astype(int), 0, self.cells - 1)
            cy = np.clip((ly * self.cells).astype(int), 0, self.cells - 1)
            white = self.bits[kk, cy, cx]
            val[in_marker] = np.where(white[in_marker], WHITE, BLACK)
        out[inside] = val
        return out


def _background(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """A smooth random colour texture (H, W, 3) in [0, 1]: octaves of bilinear value noise."""
    import cv2

    h, w = shape
    img = np.zeros((h, w, 3), np.float32)
    for cells, weight in ((4, 0.5), (16, 0.3), (64, 0.2)):
        small = rng.uniform(0, 1, (max(2, cells * h // w), cells, 3)).astype(np.float32)
        img += weight * cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(0.15 + 0.7 * img, 0, 1)


@dataclass
class BoardRenderer:
    """Render ``board`` as ``camera`` sees it (see the module doc for the image model).

    ``margin`` (m) white border around the pattern (default: one square, or one marker);
    ``blur_px`` PSF sigma; ``read_noise`` grey levels; ``shot`` grey levels of variance per
    grey level; ``supersample`` samples per pixel side; ``color`` BGR (H, W, 3) or mono."""

    board: BoardGeometry
    camera: PinholeCamera
    margin: float | None = None
    blur_px: float = 0.7
    read_noise: float = 1.5
    shot: float = 0.02
    supersample: int = 4
    color: bool = True
    jitter: bool = False

    def __post_init__(self):
        if self.margin is None:
            self.margin = self.board.square if self.board.square > 0 else self.board.marker
        self.pattern = BoardPattern(self.board, self.margin)

    def outline(self) -> np.ndarray:
        """(4, 3) corners of the whole board (pattern and margin) in the board frame."""
        w, h = self.board.size
        m = self.margin
        return np.array([[-w / 2 - m, -h / 2 - m, 0], [w / 2 + m, -h / 2 - m, 0],
                         [w / 2 + m, h / 2 + m, 0], [-w / 2 - m, h / 2 + m, 0]])

    def render(self, position: np.ndarray, rotation: np.ndarray,
               rng: np.random.Generator) -> np.ndarray:
        """The 8-bit image of the board at pose ``(position (3,) m, rotation (3, 3))``."""
        import cv2

        cam = self.camera
        t, R = np.asarray(position, float), np.asarray(rotation, float)
        h, w = cam.height, cam.width
        bg = _background(rng, (h, w))
        tint = rng.uniform(0.85, 1.0, 3)  # the light's colour
        level = bg.copy()
        box = self._box(t, R)
        if box is not None:
            u0, u1, v0, v1 = box
            s = self.supersample
            vv, uu = np.mgrid[v0:v1, u0:u1]
            sub = (np.arange(s) + 0.5) / s - 0.5
            su = uu[..., None, None] + sub[None, None, None, :] + np.zeros((s, 1))
            sv = vv[..., None, None] + sub[None, None, :, None] + np.zeros((1, s))
            if self.jitter:
                su = su + rng.uniform(-0.5 / s, 0.5 / s, su.shape)
                sv = sv + rng.uniform(-0.5 / s, 0.5 / s, sv.shape)
            x, y = cam.normalized(su.ravel(), sv.ravel())
            d = np.stack([x, y, np.ones_like(x)], axis=1)
            n = R[:, 2]
            dist = float(n @ t)  # the plane n . x = n . t
            denom = d @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = dist / denom
                pb = (lam[:, None] * d - t) @ R  # board coordinates, our frame
            ahead = lam > 0
            a = self.pattern.albedo(pb[:, 0] + self.board.size[0] / 2,
                                    self.board.size[1] / 2 - pb[:, 1])
            a[~ahead] = np.nan
            if n @ t > 0:  # the board's z away from the camera: its back is seen
                a[np.isfinite(a)] = BACK
            a = a.reshape(uu.shape + (s * s,))
            hit = np.isfinite(a)
            cover = hit.mean(axis=-1)
            board_level = np.where(hit, a, 0).sum(axis=-1) / np.maximum(hit.sum(axis=-1), 1)
            patch = level[v0:v1, u0:u1]
            patch[:] = (cover * board_level)[..., None] * tint + (1 - cover)[..., None] * patch
        gain = rng.uniform(0.55, 1.0)
        g = rng.normal(0, 0.25, 2)
        vv, uu = np.mgrid[0:h, 0:w]
        light = gain * (1 + g[0] * (uu / w - 0.5) + g[1] * (vv / h - 0.5))
        grey = level * np.clip(light, 0.2, 1.5)[..., None] * 255.0
        if self.blur_px > 0:
            grey = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), self.blur_px)
        var = self.read_noise ** 2 + self.shot * np.maximum(grey, 0)
        if not self.color:
            grey = grey @ np.array([0.114, 0.587, 0.299])  # BGR -> luma
            var = self.read_noise ** 2 + self.shot * np.maximum(grey, 0)
        noisy = grey + rng.normal(size=grey.shape) * np.sqrt(var)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    def _box(self, t: np.ndarray, R: np.ndarray):
        """Pixel window (u0, u1, v0, v1) holding the board's image, or None if unseen."""
        cam = self.camera
        pts = self.outline() @ R.T + t
        if (pts[:, 2] <= 1e-3).any():  # part of the board behind the camera: everything
            return 0, cam.width, 0, cam.height
        # the edges of a distorted image bow: sample them densely
        f = np.linspace(0, 1, 17)[:, None]
        edge = np.concatenate([pts[i] + f * (pts[(i + 1) % 4] - pts[i]) for i in range(4)])
        uv = cam.project(edge)
        if not np.isfinite(uv).all():
            return 0, cam.width, 0, cam.height
        u0 = int(np.clip(np.floor(uv[:, 0].min()) - 2, 0, cam.width))
        u1 = int(np.clip(np.ceil(uv[:, 0].max()) + 3, 0, cam.width))
        v0 = int(np.clip(np.floor(uv[:, 1].min()) - 2, 0, cam.height))
        v1 = int(np.clip(np.ceil(uv[:, 1].max()) + 3, 0, cam.height))
        return None if u1 <= u0 or v1 <= v0 else (u0, u1, v0, v1)


def random_pose(rng: np.random.Generator, board: BoardGeometry, camera: PinholeCamera,
                distance: tuple[float, float] = (0.4, 1.5), tilt: float = 50 * math.pi / 180,
                fill: float = 0.9, tries: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """A random pose (position (3,) m, rotation (3, 3)) of ``board`` facing ``camera``:
    its centre at a distance uniform in ``distance`` m, its normal tilted up to ``tilt`` rad
    from the optical axis (a uniformly random direction of tilt, any turn about the
    normal), the whole pattern inside the central ``fill`` of the image."""
    w, h = board.size
    corners = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0],
                        [-w / 2, h / 2, 0]])
    margin = (1 - fill) / 2
    for _ in range(tries):
        z = rng.uniform(*distance)
        # facing the camera: the board's z towards -z_cam, then tilted and turned
        face = Rotation.from_euler("x", math.pi)
        turn = Rotation.from_euler("z", rng.uniform(-math.pi, math.pi))
        axis_angle = rng.uniform(0, 2 * math.pi)
        tilt_rot = Rotation.from_rotvec(rng.uniform(0, tilt) * np.array(
            [math.cos(axis_angle), math.sin(axis_angle), 0.0]))
        R = (tilt_rot * face * turn).as_matrix()
        half = np.array([camera.width / camera.fx, camera.height / camera.fy]) / 2 * (1 - 2 * margin)
        t = np.array([*(rng.uniform(-1, 1, 2) * half * z * 0.6), 0.0])
        t[2] = z
        uv = camera.project(corners @ R.T + t)
        if np.isfinite(uv).all() and (uv[:, 0] > margin * camera.width).all() \
                and (uv[:, 0] < (1 - margin) * camera.width).all() \
                and (uv[:, 1] > margin * camera.height).all() \
                and (uv[:, 1] < (1 - margin) * camera.height).all():
            return t, R
    raise ValueError(f"no pose of the board within {distance} m fits the image in {tries} tries")
