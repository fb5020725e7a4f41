"""Depth images: reading and writing them as RGB-D drivers produce them, and depth from a
rectified stereo pair with OpenCV's StereoSGBM.

In memory a depth map is ``float32`` ``(H, W)`` holding ``z`` in metres, NaN = no data.
On disk:

* 16-bit PNG (or ``uint16`` ``.npy`` / TIFF) in millimetres, 0 = no data (ROS ``16UC1``);
* ``float32`` / ``float64`` ``.npy`` or TIFF in metres, 0, NaN, inf or negative = no data
  (ROS ``32FC1``).
"""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from viscal.errors import VisionError
from viscal.fileio import atomic_write_bytes
from viscal.vision.camera import PinholeCamera, StereoRig

__all__ = ["read_depth", "write_depth", "normalize_depth", "SGBMParams", "compute_disparity",
           "stereo_depth", "read_image"]

_PNG = {".png"}
_TIFF = {".tif", ".tiff"}
_NPY = {".npy"}


def normalize_depth(raw: np.ndarray, *, depth_scale: float = 0.001,
                    path: str | None = None) -> np.ndarray:
    """Convert a raw depth array to float32 metres with NaN = no data.

    Integer arrays are taken as ``16UC1`` units of ``depth_scale`` metres (default mm) with 0 =
    no data; float arrays as metres (``32FC1``) with 0, NaN, inf and negatives = no data.
    """
    a = np.asarray(raw)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise VisionError(f"a depth image must be single-channel 2-D, got shape {a.shape}",
                          path=path)
    if a.dtype.kind in "ui":
        if a.dtype.itemsize == 1:
            raise VisionError("an 8-bit image is not a depth image (16UC1 mm or 32FC1 m "
                              "expected)", path=path)
        z = a.astype(np.float32) * np.float32(depth_scale)
        z[a <= 0] = np.nan
        return z
    if a.dtype.kind == "f":
        z = a.astype(np.float32, copy=True)
        z[~np.isfinite(z) | (z <= 0)] = np.nan
        return z
    raise VisionError(f"unsupported depth dtype {a.dtype}", path=path)


def _quiet_imread(cv2, path: Path, flags: int | None = None) -> tuple[np.ndarray | None, str]:
    """The image file decoded by OpenCV, after :func:`viscal.vision.imagefile.read_image_bytes`
    checked what the path is, the header's size and truncation (VisionError), with what
    libpng, libtiff and OpenCV print on the process's stderr caught (so a bad file gives one
    line, not C-library chatter before it): the image (or None) and the first line the
    libraries printed (or OpenCV's error)."""
    import os
    import sys
    import tempfile

    from viscal.vision.imagefile import check_size, read_image_bytes

    buf = np.frombuffer(read_image_bytes(path), np.uint8)
    if flags is None:
        flags = cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH

    def decode():
        try:
            return cv2.imdecode(buf, flags), ""
        except cv2.error as exc:  # e.g. a TIFF header beyond CV_IO_MAX_IMAGE_PIXELS
            return None, (str(exc).strip().splitlines() or [""])[-1]

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable fd 2: read without capturing
        raw, first = decode()
    else:
        with tempfile.TemporaryFile() as sink:
            os.dup2(sink.fileno(), 2)
            try:
                raw, err = decode()
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            sink.seek(0)
            said = sink.read(4096).decode("utf-8", "replace")
        first = err or next((line.strip() for line in said.splitlines() if line.strip()), "")
    if raw is not None:
        check_size(raw.shape[1], raw.shape[0], str(path))
    return raw, first[:200]


def read_depth(path: str | Path, *, depth_scale: float = 0.001) -> np.ndarray:
    """Read a depth image (16-bit PNG/TIFF in mm, float ``.npy``/TIFF in m) as float32 metres."""
    import cv2

    p = Path(path)
    ext = p.suffix.lower()
    if not p.exists():
        raise VisionError("depth file not found", path=str(path))
    if ext in _NPY:
        if not p.is_file():
            raise VisionError("depth path is not a regular file", path=str(path))
        try:
            raw = np.load(p, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - any failure is unreadable input
            raise VisionError(f"cannot read .npy depth: {exc.__class__.__name__}: {exc}",
                              path=str(path)) from None
        if not isinstance(raw, np.ndarray):
            raise VisionError("a .npy depth file must hold one array", path=str(path))
    elif ext in _PNG | _TIFF:
        raw, said = _quiet_imread(cv2, p)
        if raw is None:
            why = f" ({said})" if said else ""
            raise VisionError(f"cannot decode depth image (corrupt or not an image){why}",
                              path=str(path))
        if ext in _PNG and raw.dtype != np.uint16:
            raise VisionError(f"a PNG depth image must be 16-bit (16UC1, mm), got {raw.dtype} "
                              f"with {1 if raw.ndim == 2 else raw.shape[2]} channel(s)",
                              path=str(path))
    else:
        raise VisionError(f"unknown depth format {ext or '(no extension)'!r} "
                          "(.png 16-bit mm, .npy, .tif/.tiff)", path=str(path))
    return normalize_depth(raw, depth_scale=depth_scale, path=str(path))


def write_depth(path: str | Path, depth: np.ndarray, *, depth_scale: float = 0.001) -> None:
    """Write a depth map (m, NaN = none): ``.png`` as 16UC1 (units of ``depth_scale``, 0 =
    none), ``.npy``/``.tif``/``.tiff`` as float32 metres (NaN = none). Atomic."""
    import cv2

    p = Path(path)
    ext = p.suffix.lower()
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise VisionError(f"a depth map must be 2-D, got shape {z.shape}", path=str(path))
    if ext in _PNG:
        units = np.where(np.isfinite(z) & (z > 0), np.rint(z / depth_scale), 0)
        if units.max(initial=0) > 65535:
            raise VisionError(f"depth beyond {65535 * depth_scale:g} m does not fit 16UC1",
                              path=str(path))
        ok, buf = cv2.imencode(".png", units.astype(np.uint16))
    elif ext in _TIFF:
        ok, buf = cv2.imencode(".tiff", z.astype(np.float32))
    elif ext in _NPY:
        fh = io.BytesIO()
        np.save(fh, z.astype(np.float32))
        ok, buf = True, np.frombuffer(fh.getvalue(), dtype=np.uint8)
    else:
        raise VisionError(f"unknown depth format {ext!r} (.png, .npy, .tif, .tiff)",
                          path=str(path))
    if not ok:
        raise VisionError("cannot encode the depth image", path=str(path))
    atomic_write_bytes(p, buf.tobytes(), VisionError)


def read_image(path: str | Path, camera: PinholeCamera | None = None) -> np.ndarray:
    """Read an 8-bit grey or colour image (for overlays and stereo) as ``uint8``."""
    import cv2

    p = Path(path)
    img, said = _quiet_imread(cv2, p, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise VisionError("cannot decode image" + (f" ({said})" if said else ""),
                          path=str(path))
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise VisionError(f"expected an 8-bit image, got {img.dtype}", path=str(path))
    if camera is not None:
        camera.check_image(img.shape, path=str(path))
    return img


@dataclass(frozen=True)
class SGBMParams:
    """Parameters of OpenCV's ``StereoSGBM`` (see its documentation); ``P1``/``P2`` of 0 mean
    the usual ``8 * c * block^2`` / ``32 * c * block^2`` with ``c`` channels."""

    min_disparity: int = 0
    num_disparities: int = 96          # multiple of 16
    block_size: int = 5                # odd
    P1: int = 0
    P2: int = 0
    disp12_max_diff: int = 1
    pre_filter_cap: int = 31
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    mode: str = "sgbm"                 # sgbm | hh | sgbm_3way | hh4

    def as_dict(self) -> dict:
        return asdict(self)


_MODES = {"sgbm": "STEREO_SGBM_MODE_SGBM", "hh": "STEREO_SGBM_MODE_HH",
          "sgbm_3way": "STEREO_SGBM_MODE_SGBM_3WAY", "hh4": "STEREO_SGBM_MODE_HH4"}


def compute_disparity(left: np.ndarray, right: np.ndarray,
                      params: SGBMParams = SGBMParams()) -> np.ndarray:
    """Disparity (px, float32, NaN = invalid) of a rectified pair of ``uint8`` images, with
    OpenCV's 1/16 px sub-pixel disparity."""
    import cv2

    left = np.asarray(left)
    right = np.asarray(right)
    if left.shape != right.shape:
        raise VisionError(f"left and right images differ in shape: {left.shape} vs {right.shape}")
    if left.dtype != np.uint8 or right.dtype != np.uint8:
        raise VisionError("stereo images must be uint8")
    if params.num_disparities <= 0 or params.num_disparities % 16:
        raise VisionError("num_disparities must be a positive multiple of 16",
                          column="num_disparities")
    if params.block_size < 1 or params.block_size % 2 == 0:
        raise VisionError("block_size must be odd and positive", column="block_size")
    if params.mode not in _MODES:
        raise VisionError(f"mode must be one of {', '.join(_MODES)}", column="mode")
    channels = 1 if left.ndim == 2 else left.shape[2]
    bs = params.block_size
    p1 = params.P1 or 8 * channels * bs * bs
    p2 = params.P2 or 32 * channels * bs * bs
    matcher = cv2.StereoSGBM_create(
        minDisparity=params.min_disparity, numDisparities=params.num_disparities,
        blockSize=bs, P1=p1, P2=p2, disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap, uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window_size, speckleRange=params.speckle_range,
        mode=getattr(cv2, _MODES[params.mode]))
    raw = matcher.compute(left, right)
    disp = raw.astype(np.float32) / 16.0
    disp[raw <= (params.min_disparity - 1) * 16] = np.nan
    disp[disp <= 0] = np.nan
    return disp


def stereo_depth(left: np.ndarray, right: np.ndarray, rig: StereoRig,
                 params: SGBMParams = SGBMParams()) -> np.ndarray:
    """Depth (m, float32, NaN = none) of the left camera from a rectified pair."""
    rig.left.check_image(np.asarray(left).shape, what="left image")
    rig.left.check_image(np.asarray(right).shape, what="right image")
    return rig.disparity_to_depth(compute_disparity(left, right, params))
