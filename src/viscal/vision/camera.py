"""Pinhole cameras and rectified stereo rigs, their YAML files and ROS CameraInfo import.

Conventions (shared by all of viscal):

* The **eye frame** is the camera optical frame: x right, y down, z forward along the optical
  axis, origin at the (left) camera's optical centre. Units are metres.
* Pixel coordinates ``(u, v)`` are in px, ``u`` along the image columns, ``v`` along the rows;
  the centre of the top-left pixel is ``(0, 0)`` (the ROS / OpenCV convention).
* Depth maps hold ``z`` (not the ray length), in metres, NaN where there is no data.

A camera may carry ``plumb_bob`` distortion (k1, k2, p1, p2, k3) as ROS stores it:
:meth:`PinholeCamera.project` applies it and :meth:`PinholeCamera.pixel_rays` removes it, so
raw (unrectified) depth images from RGB-D drivers are handled exactly. Rectified stereo images
use the distortion-free camera of the projection matrix ``P`` (see :func:`from_camera_info`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from viscal.errors import VisionError

__all__ = [
    "PinholeCamera", "StereoRig", "from_camera_info", "load_camera", "load_stereo_rig",
    "save_camera", "camera_to_dict", "camera_from_dict",
]

FORMAT_KEY = "viscal_camera"
FORMAT_VERSION = 1
_DIST_MODELS = ("plumb_bob", "rational_polynomial", "none")
_OUR_KEYS = (FORMAT_KEY, "name", "width", "height", "fx", "fy", "cx", "cy", "distortion_model",
             "distortion", "baseline", "sigma")  # sigma: intrinsics' prior sd (calibrate.cornercli)
# a ROS camera_info YAML (camera_calibration's file, or a ROS 1 / ROS 2 message dump)
_ROS_KEYS = ("image_width", "image_height", "width", "height", "camera_name", "camera_matrix",
             "K", "k", "distortion_model", "distortion_coefficients", "D", "d",
             "rectification_matrix", "R", "r", "projection_matrix", "P", "p", "header",
             "binning_x", "binning_y", "roi", "sigma")  # sigma: as in our format


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera: image size (px), focal lengths and principal point (px), distortion.

    ``distortion`` holds OpenCV / ROS ``plumb_bob`` coefficients ``(k1, k2, p1, p2, k3)``
    (fewer are padded with zeros; an empty tuple means none).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    name: str = ""
    _rays: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise VisionError(f"camera {key} must be a positive integer (px), got {value!r}",
                                  column=key)
            object.__setattr__(self, key, int(value))
        for key in ("fx", "fy", "cx", "cy"):
            value = getattr(self, key)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise VisionError(f"camera {key} must be a number (px), got {value!r}",
                                  column=key) from None
            if not math.isfinite(value) or (key in ("fx", "fy") and value <= 0):
                raise VisionError(f"camera {key} must be {'positive and ' if key in ('fx', 'fy') else ''}"
                                  f"finite (px), got {value!r}", column=key)
            object.__setattr__(self, key, value)
        dist = tuple(float(d) for d in (self.distortion or ()))
        if len(dist) > 5 and any(d != 0.0 for d in dist[5:]):
            raise VisionError("only plumb_bob distortion (k1, k2, p1, p2, k3) is supported; "
                              f"got {len(dist)} non-zero coefficients", column="distortion")
        if not all(math.isfinite(d) for d in dist):
            raise VisionError("distortion coefficients must be finite", column="distortion")
        dist = dist[:5]
        if all(d == 0.0 for d in dist):
            dist = ()
        object.__setattr__(self, "distortion", dist)

    # ------------------------------------------------------------------ basics
    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as numpy orders it: ``(height, width)``."""
        return (self.height, self.width)

    @property
    def K(self) -> np.ndarray:
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return bool(self.distortion)

    def _dist5(self) -> np.ndarray:
        d = np.zeros(5)
        d[:len(self.distortion)] = self.distortion
        return d

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PinholeCamera):
            return NotImplemented
        return (self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion,
                self.name) == (other.width, other.height, other.fx, other.fy, other.cx, other.cy,
                               other.distortion, other.name)

    def __hash__(self) -> int:
        return hash((self.width, self.height, self.fx, self.fy, self.cx, self.cy,
                     self.distortion, self.name))

    def check_image(self, shape: Sequence[int], *, path: str | None = None,
                    what: str = "image") -> None:
        """Raise :class:`VisionError` unless ``shape`` starts with ``(height, width)``."""
        if len(shape) < 2 or tuple(shape[:2]) != self.shape:
            got = "x".join(str(s) for s in shape[:2][::-1]) if len(shape) >= 2 else str(shape)
            raise VisionError(f"{what} is {got} px (w x h) but the camera is "
                              f"{self.width}x{self.height}", path=path)

    # ------------------------------------------------------------------ geometry
    def _distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = self._dist5()
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return xd, yd

    def _undistort(self, xd: np.ndarray, yd: np.ndarray,
                   iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
        """Invert :meth:`_distort` by fixed-point iteration (exact to ~1e-12 for mild lenses)."""
        k1, k2, p1, p2, k3 = self._dist5()
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            x = (xd - dx) / radial
            y = (yd - dy) / radial
        return x, y

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project eye-frame points ``(..., 3)`` (m) to pixels ``(..., 2)`` (px).

        Points with ``z <= 0`` (at or behind the camera) project to NaN.
        """
        p = np.asarray(points, dtype=float)
        if p.shape[-1] != 3:
            raise VisionError(f"points must have shape (..., 3), got {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            zz = np.where(z > 0, z, np.nan)
            x = p[..., 0] / zz
            y = p[..., 1] / zz
        if self.distortion:
            x, y = self._distort(x, y)
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)

    def normalized(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalised coordinates ``(x/z, y/z)`` of pixels ``(u, v)``."""
        x = (np.asarray(u, dtype=float) - self.cx) / self.fx
        y = (np.asarray(v, dtype=float) - self.cy) / self.fy
        if self.distortion:
            x, y = self._undistort(x, y)
        return x, y

    def backproject(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Eye-frame points ``(..., 3)`` (m) of pixels ``(u, v)`` (px) at depth ``z`` (m)."""
        x, y = self.normalized(u, v)
        z = np.asarray(z, dtype=float)
        x, y, z = np.broadcast_arrays(x, y, z)
        return np.stack([x * z, y * z, z], axis=-1)

    def pixel_rays(self) -> np.ndarray:
        """``(height, width, 2)`` undistorted normalised coordinates ``(x/z, y/z)`` of every
        pixel centre; cached. The ray of pixel ``(v, u)`` is ``(x, y, 1)`` (so ``t = z``)."""
        if self._rays is None:
            v, u = np.mgrid[0:self.height, 0:self.width]
            x, y = self.normalized(u, v)
            rays = np.stack([x, y], axis=-1)
            rays.setflags(write=False)
            object.__setattr__(self, "_rays", rays)
        return self._rays

    def depth_to_points(self, depth: np.ndarray) -> np.ndarray:
        """Back-project a whole depth map ``(H, W)`` (m, NaN = no data) to ``(H, W, 3)`` points."""
        depth = np.asarray(depth, dtype=float)
        self.check_image(depth.shape, what="depth image")
        rays = self.pixel_rays()
        return np.concatenate([rays * depth[..., None], depth[..., None]], axis=-1)

    def sphere_window(self, center: Sequence[float], radius: float,
                      pad: int = 1) -> tuple[int, int, int, int] | None:
        """Pixel window ``(u0, v0, u1, v1)`` (half-open) that contains the image of a sphere.

        Conservative: the bounding box of the projected corners of the sphere's bounding cube
        (a convex hull argument, valid when the cube lies in front of the camera; otherwise the
        whole image). ``None`` when the window misses the image or the sphere is behind it.
        """
        c = np.asarray(center, dtype=float)
        r = float(radius)
        if c[2] + r <= 1e-6:
            return None
        if c[2] - r <= 1e-3 or self.distortion:
            # too close to (or around) the camera, or a lens: the whole image
            u0, v0, u1, v1 = 0, 0, self.width, self.height
            if c[2] - r > 1e-3:
                # a lens bends lines; pad the pinhole bound generously instead of giving up
                box = self._cube_box(c, r)
                w = box[2] - box[0]
                h = box[3] - box[1]
                u0, v0 = box[0] - 0.25 * w - 4, box[1] - 0.25 * h - 4
                u1, v1 = box[2] + 0.25 * w + 4, box[3] + 0.25 * h + 4
        else:
            u0, v0, u1, v1 = self._cube_box(c, r)
        u0 = max(0, int(math.floor(u0)) - pad)
        v0 = max(0, int(math.floor(v0)) - pad)
        u1 = min(self.width, int(math.ceil(u1)) + pad + 1)
        v1 = min(self.height, int(math.ceil(v1)) + pad + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return (u0, v0, u1, v1)

    def _cube_box(self, c: np.ndarray, r: float) -> tuple[float, float, float, float]:
        corners = c + r * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                    for sz in (-1, 1)], dtype=float)
        x = corners[:, 0] / corners[:, 2]
        y = corners[:, 1] / corners[:, 2]
        return (self.fx * x.min() + self.cx, self.fy * y.min() + self.cy,
                self.fx * x.max() + self.cx, self.fy * y.max() + self.cy)

    def sphere_pixel_count(self, center: Sequence[float], radius: float) -> float:
        """Expected number of pixels covered by a sphere's image (its projected ellipse area).

        Area of the conic image of a sphere of radius ``r`` whose centre is at distance ``d``
        and depth ``z``: ``pi fx fy r^2 sqrt(d^2 - r^2) / (z^2 - r^2)^(3/2)`` (pinhole).
        """
        c = np.asarray(center, dtype=float)
        r = float(radius)
        d2 = float(c @ c)
        z2 = float(c[2] ** 2)
        if z2 <= r * r or d2 <= r * r:
            return float(self.width * self.height)
        return float(math.pi * self.fx * self.fy * r * r * math.sqrt(d2 - r * r)
                     / (z2 - r * r) ** 1.5)

    def with_name(self, name: str) -> "PinholeCamera":
        return PinholeCamera(self.width, self.height, self.fx, self.fy, self.cx, self.cy,
                             self.distortion, name)


@dataclass(frozen=True)
class StereoRig:
    """A rectified stereo rig: both cameras share the (distortion-free) intrinsics of ``left``;
    the right camera's optical centre is at ``(baseline, 0, 0)`` in the left eye frame.
    Disparity ``d = u_left - u_right = fx * baseline / z`` (px)."""

    left: PinholeCamera
    baseline: float

    def __post_init__(self) -> None:
        try:
            b = float(self.baseline)
        except (TypeError, ValueError):
            raise VisionError(f"baseline must be a number (m), got {self.baseline!r}",
                              column="baseline") from None
        if not math.isfinite(b) or b <= 0:
            raise VisionError(f"baseline must be positive (m), got {self.baseline!r}",
                              column="baseline")
        object.__setattr__(self, "baseline", b)
        if self.left.has_distortion:
            raise VisionError("a rectified stereo rig has no distortion; use the rectified "
                              "camera (ROS projection_matrix)", column="distortion")

    @property
    def camera(self) -> PinholeCamera:
        return self.left

    @property
    def fB(self) -> float:
        """``fx * baseline`` (px m): ``z = fB / d``."""
        return self.left.fx * self.baseline

    def disparity_to_depth(self, disparity: np.ndarray) -> np.ndarray:
        """Depth (m, NaN = none) from a disparity map (px; <= 0 or NaN = none)."""
        d = np.asarray(disparity, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(d > 0, self.fB / d, np.nan)
        return z.astype(np.float32)

    def depth_to_disparity(self, depth: np.ndarray) -> np.ndarray:
        z = np.asarray(depth, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(z > 0, self.fB / z, np.nan)

    def depth_sigma(self, z: np.ndarray | float, disparity_sigma: float) -> np.ndarray | float:
        """First-order depth noise: ``sigma_z = z^2 sigma_d / (fx B)`` (m)."""
        return np.asarray(z, dtype=float) ** 2 * disparity_sigma / self.fB


# ---------------------------------------------------------------------- dict / YAML forms

def camera_to_dict(camera: PinholeCamera, baseline: float | None = None) -> dict[str, Any]:
    """Our YAML form of a camera (and optionally the stereo baseline)."""
    out: dict[str, Any] = {FORMAT_KEY: FORMAT_VERSION}
    if camera.name:
        out["name"] = camera.name
    out.update(width=camera.width, height=camera.height, fx=camera.fx, fy=camera.fy,
               cx=camera.cx, cy=camera.cy)
    if camera.distortion:
        out["distortion_model"] = "plumb_bob"
        out["distortion"] = list(camera._dist5().tolist())
    if baseline is not None:
        out["baseline"] = float(baseline)
    return out


def _field(data: Mapping[str, Any], key: str, kind: type, *, path: str | None,
           lines: Mapping[str, int], required: bool = True, default: Any = None) -> Any:
    if key not in data or data[key] is None:
        if required:
            raise VisionError(f"missing field {key!r}", path=path, column=key)
        return default
    value = data[key]
    line = lines.get(key)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise VisionError(f"field {key!r} must be a positive integer, got {value!r}",
                              path=path, line=line, column=key)
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise VisionError(f"field {key!r} must be a finite number, got {value!r}",
                              path=path, line=line, column=key)
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise VisionError(f"field {key!r} must be a string, got {value!r}",
                              path=path, line=line, column=key)
        return value
    return value


def _numbers(value: Any, n: int | None, key: str, *, path: str | None, line: int | None) -> list[float]:
    if isinstance(value, Mapping):  # ROS {rows, cols, data}
        if "data" not in value:
            raise VisionError(f"field {key!r} has no 'data'", path=path, line=line, column=key)
        rows, cols = value.get("rows"), value.get("cols")
        value = value["data"]
        if isinstance(rows, int) and isinstance(cols, int) and isinstance(value, list) \
                and len(value) != rows * cols:
            raise VisionError(f"field {key!r} has {len(value)} numbers, rows x cols = "
                              f"{rows * cols}", path=path, line=line, column=key)
    if not isinstance(value, (list, tuple)):
        raise VisionError(f"field {key!r} must be a list of numbers, got {value!r}",
                          path=path, line=line, column=key)
    out = []
    for item in value:
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise VisionError(f"field {key!r} must hold finite numbers, got {item!r}",
                              path=path, line=line, column=key)
        out.append(float(item))
    if n is not None and len(out) != n:
        raise VisionError(f"field {key!r} must hold {n} numbers, got {len(out)}",
                          path=path, line=line, column=key)
    return out


def camera_from_dict(data: Mapping[str, Any], *, path: str | None = None,
                     lines: Mapping[str, int] | None = None,
                     rectified: bool | None = None) -> tuple[PinholeCamera, float | None]:
    """A camera (and baseline or None) from our YAML form or a ROS ``camera_info`` YAML.

    ROS form (as written by ``camera_calibration``): ``image_width``, ``image_height``,
    ``camera_name``, ``camera_matrix``, ``distortion_model``, ``distortion_coefficients``,
    ``rectification_matrix``, ``projection_matrix``; see :func:`from_camera_info`.
    """
    lines = lines or {}
    if not isinstance(data, Mapping):
        raise VisionError("a camera file must be a YAML mapping", path=path)
    if "camera_matrix" in data or "image_width" in data or "K" in data or "k" in data:
        return _ros_from_dict(data, path=path, lines=lines, rectified=rectified)
    if FORMAT_KEY in data:
        version = data[FORMAT_KEY]
        if version != FORMAT_VERSION:
            raise VisionError(f"unsupported {FORMAT_KEY} version {version!r} (this viscal "
                              f"reads {FORMAT_VERSION})", path=path, line=lines.get(FORMAT_KEY),
                              column=FORMAT_KEY)
    elif "fx" not in data:
        raise VisionError(f"not a camera file: neither our format ({FORMAT_KEY!r}, fx, ...) nor "
                          "a ROS camera_info (image_width, camera_matrix, ...)", path=path)
    unknown = [k for k in data if k not in _OUR_KEYS]
    if unknown:  # a typo (distortion -> distorsion) must not silently drop a field
        raise VisionError(f"unknown field {unknown[0]!r} (expected one of "
                          f"{', '.join(_OUR_KEYS)})", path=path, line=lines.get(unknown[0]),
                          column=unknown[0])
    if ("distortion_model" in data) != ("distortion" in data):
        have, miss = (("distortion_model", "distortion") if "distortion_model" in data
                      else ("distortion", "distortion_model"))
        raise VisionError(f"field {have!r} without {miss!r} (viscal writes both or neither: "
                          "a file cut short?)", path=path, line=lines.get(have), column=miss)
    kw: dict[str, Any] = {}
    for key in ("width", "height"):
        kw[key] = _field(data, key, int, path=path, lines=lines)
    for key in ("fx", "fy", "cx", "cy"):
        kw[key] = _field(data, key, float, path=path, lines=lines)
    model = _field(data, "distortion_model", str, path=path, lines=lines, required=False,
                   default="plumb_bob")
    if model not in _DIST_MODELS:
        raise VisionError(f"field 'distortion_model' must be one of {', '.join(_DIST_MODELS)}, "
                          f"got {model!r}", path=path, line=lines.get("distortion_model"),
                          column="distortion_model")
    dist = data.get("distortion")
    dist_list = [] if dist is None else _numbers(dist, None, "distortion", path=path,
                                                  line=lines.get("distortion"))
    if len(dist_list) > 5 and any(dist_list[5:]):
        raise VisionError("field 'distortion': only plumb_bob (k1, k2, p1, p2, k3) is supported",
                          path=path, line=lines.get("distortion"), column="distortion")
    if model == "none" and any(dist_list):
        raise VisionError("field 'distortion' holds non-zero coefficients but "
                          "'distortion_model' is none (which is it?)", path=path,
                          line=lines.get("distortion"), column="distortion")
    name = _field(data, "name", str, path=path, lines=lines, required=False, default="")
    baseline = _field(data, "baseline", float, path=path, lines=lines, required=False)
    if baseline is not None and baseline <= 0:
        raise VisionError(f"field 'baseline' must be positive (m), got {baseline!r}",
                          path=path, line=lines.get("baseline"), column="baseline")
    try:
        cam = PinholeCamera(distortion=tuple(dist_list[:5]), name=name, **kw)
    except VisionError as exc:
        raise VisionError(exc.detail, path=path, line=lines.get(exc.column or ""),
                          column=exc.column) from None
    return cam, baseline


def _ros_from_dict(data: Mapping[str, Any], *, path: str | None, lines: Mapping[str, int],
                   rectified: bool | None) -> tuple[PinholeCamera, float | None]:
    unknown = [k for k in data if k not in _ROS_KEYS]
    if unknown:  # e.g. our fx beside a ROS camera_matrix: which one holds the camera?
        key = unknown[0]
        why = (f"field {key!r} is viscal's camera format, but this file is a ROS camera_info "
               "(camera_matrix, image_width, ...): one format per file" if key in _OUR_KEYS
               else f"unknown field {key!r} in a ROS camera_info (expected one of "
                    f"{', '.join(_ROS_KEYS)})")
        raise VisionError(why, path=path, line=lines.get(key), column=key)

    def pick(*keys: str) -> tuple[str, Any]:
        for k in keys:
            if k in data and data[k] is not None:
                return k, data[k]
        return keys[0], None

    kw_key, width = pick("image_width", "width")
    kh_key, height = pick("image_height", "height")
    for key, value in ((kw_key, width), (kh_key, height)):
        if value is None:
            raise VisionError(f"missing field {key!r}", path=path, column=key)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise VisionError(f"field {key!r} must be a positive integer, got {value!r}",
                              path=path, line=lines.get(key), column=key)
    k_key, K = pick("camera_matrix", "K", "k")
    if K is None:
        raise VisionError("missing field 'camera_matrix'", path=path, column="camera_matrix")
    K = _numbers(K, 9, k_key, path=path, line=lines.get(k_key))
    d_key, D = pick("distortion_coefficients", "D", "d")
    D = [] if D is None else _numbers(D, None, d_key, path=path, line=lines.get(d_key))
    r_key, R = pick("rectification_matrix", "R", "r")
    R = None if R is None else _numbers(R, 9, r_key, path=path, line=lines.get(r_key))
    p_key, P = pick("projection_matrix", "P", "p")
    P = None if P is None else _numbers(P, 12, p_key, path=path, line=lines.get(p_key))
    m_key, model = pick("distortion_model")
    if model is not None and not isinstance(model, str):
        raise VisionError(f"field 'distortion_model' must be a string, got {model!r}",
                          path=path, line=lines.get(m_key), column=m_key)
    if model not in (None, "", "plumb_bob", "rational_polynomial", "none") and any(D):
        raise VisionError(f"unsupported distortion_model {model!r} (plumb_bob only)",
                          path=path, line=lines.get(m_key), column=m_key)
    name = data.get("camera_name") or ""
    try:
        return from_camera_info(K=K, D=D, R=R, P=P, width=width, height=height,
                                rectified=rectified, name=str(name))
    except VisionError as exc:
        key = {"K": k_key, "P": p_key, "D": d_key, "R": r_key}.get(exc.column or "", exc.column)
        raise VisionError(exc.detail, path=path, line=lines.get(key or ""), column=key) from None


def from_camera_info(K: Sequence[float], D: Sequence[float] | None = None,
                     R: Sequence[float] | None = None, P: Sequence[float] | None = None,
                     width: int = 0, height: int = 0, *, rectified: bool | None = None,
                     name: str = "") -> tuple[PinholeCamera, float | None]:
    """A camera from ROS ``sensor_msgs/CameraInfo`` fields (row-major K 3×3, D, R 3×3, P 3×4).

    ``rectified``: ``True`` builds the distortion-free camera of ``P`` (for ``image_rect``
    topics and rectified stereo); ``False`` builds the raw camera of ``K`` and ``D``; ``None``
    (default) picks ``P`` when it is given and ``D`` is all zero, else ``K`` and ``D``.
    Returns ``(camera, baseline)`` where ``baseline = -P[0,3] / P[0,0]`` (m) for a right
    camera of a rectified pair and ``None`` when ``P[0,3]`` is 0.
    """
    K = np.asarray(K, dtype=float).reshape(-1)
    if K.size != 9:
        raise VisionError(f"K must hold 9 numbers, got {K.size}", column="K")
    D = [] if D is None else [float(d) for d in D]
    Pm = None if P is None else np.asarray(P, dtype=float).reshape(-1)
    if Pm is not None and Pm.size != 12:
        raise VisionError(f"P must hold 12 numbers, got {Pm.size}", column="P")
    from viscal.vision.pinhole import check_matrix

    check_matrix(K, "K", (0, 4), (3, 6, 7), 8)  # checked even when P is used: a bad file
    if Pm is not None and not Pm.any():
        Pm = None  # an unset P (all zero) as some drivers publish
    if Pm is not None:
        check_matrix(Pm, "P", (0, 5), (4, 8, 9), 10)
    if R is not None and np.asarray(R, dtype=float).size != 9:
        raise VisionError("R must hold 9 numbers", column="R")
    use_p = rectified if rectified is not None else (Pm is not None and not any(D))
    if use_p and Pm is None:
        raise VisionError("rectified camera requested but P is missing (or all zero)",
                          column="P")
    baseline = None
    if use_p:
        fx, fy, cx, cy = Pm[0], Pm[5], Pm[2], Pm[6]
        cam = PinholeCamera(int(width), int(height), fx, fy, cx, cy, (), name)
    else:
        fx, fy, cx, cy = K[0], K[4], K[2], K[5]
        cam = PinholeCamera(int(width), int(height), fx, fy, cx, cy, tuple(D[:5]), name)
        if len(D) > 5 and any(D[5:]):
            raise VisionError("only plumb_bob distortion (5 coefficients) is supported",
                              column="D")
    if Pm is not None and Pm[3] != 0.0:
        baseline = -Pm[3] / Pm[0]
        if baseline <= 0:
            baseline = None  # a left camera of a rig whose origin is elsewhere
    return cam, baseline


# ---------------------------------------------------------------------- files

def _read_yaml(path: str | Path) -> tuple[Any, dict[str, int]]:
    """The camera file's data (through the hardened reader of :mod:`viscal.yamlfile`) and
    the line of each top-level key."""
    from viscal.yamlfile import parse_yaml

    from viscal.fileio import read_input

    raw = read_input(path, VisionError, "camera file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise VisionError(f"camera file is not UTF-8 text (byte 0x{raw[exc.start]:02x})",
                          path=str(path), line=raw[:exc.start].count(b"\n") + 1) from None
    if text.startswith("%YAML:1."):  # OpenCV FileStorage header; PyYAML rejects it
        text = "\n" + text.split("\n", 1)[1] if "\n" in text else ""
    doc = parse_yaml(text, str(path), VisionError)
    lines = {w[0]: line for w, line in doc.lines.items() if len(w) == 1}
    return doc.data, lines


def load_camera(path: str | Path, *, rectified: bool | None = None) -> PinholeCamera:
    """Read a camera from our YAML file or a ROS ``camera_info`` YAML (see :func:`camera_from_dict`)."""
    data, lines = _read_yaml(path)
    cam, _ = camera_from_dict(data, path=str(path), lines=lines, rectified=rectified)
    return cam


def load_stereo_rig(path: str | Path, *, baseline: float | None = None) -> StereoRig:
    """A rectified stereo rig from our YAML (with ``baseline``) or a ROS right-camera
    ``camera_info`` (baseline from ``P``); ``baseline`` overrides the file."""
    data, lines = _read_yaml(path)
    cam, b = camera_from_dict(data, path=str(path), lines=lines, rectified=None)
    if cam.has_distortion and isinstance(data, Mapping) and "projection_matrix" in data:
        cam, b = camera_from_dict(data, path=str(path), lines=lines, rectified=True)
    b = baseline if baseline is not None else b
    if b is None:
        raise VisionError("missing field 'baseline' (m) for a stereo rig", path=str(path),
                          column="baseline")
    try:
        return StereoRig(cam, b)
    except VisionError as exc:
        raise VisionError(exc.detail, path=str(path), column=exc.column) from None


def save_camera(path: str | Path, camera: PinholeCamera, *, baseline: float | None = None) -> None:
    """Write our camera YAML atomically (temporary file, fsync, rename)."""
    import yaml

    from viscal.fileio import atomic_write_text
    text = ("# viscal camera: pinhole intrinsics in px, image size in px, baseline in m\n"
            + yaml.safe_dump(camera_to_dict(camera, baseline), sort_keys=False))
    atomic_write_text(path, text, VisionError)