"""Image files before a decoder sees them: what the path is, how large the header says the
image is, and whether the file is complete.

OpenCV decodes a JPEG cut short (the missing rows come out grey) and a PNG missing its last
chunks without a word, raises ``cv2.error`` on a header claiming more than
``CV_IO_MAX_IMAGE_PIXELS``, and blocks reading a FIFO. So every image viscal reads (board
images, intensity images, depth images) goes through :func:`read_image_bytes` first:

* the path must be a regular file: a folder, a FIFO (never opened, so nothing blocks), a
  device (``/dev/null``) or a socket is named as what it is;
* a file over :data:`MAX_BYTES` is refused before it is read;
* a PNG's IHDR and a JPEG's frame header (SOFn) give the size: more than
  :data:`MAX_PIXELS` pixels is refused before anything is decoded;
* a PNG must carry its IEND chunk, a JPEG its end-of-image marker (EOI) after its last
  scan: otherwise the file is truncated.

Other formats (TIFF, BMP, ...) pass to OpenCV as they are; the decoded size is checked
against the same limit by the caller.
"""

from __future__ import annotations

import os
import stat
import struct
from pathlib import Path

from viscal.errors import VisionError
from viscal.fileio import kind_of

MAX_PIXELS = 100_000_000  # 100 Mpx: a 300 MB colour image, above any calibration camera
MAX_BYTES = 1 << 30       # 1 GiB: larger than any image of MAX_PIXELS compresses to

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) px from a PNG's IHDR, None if the data are not a PNG."""
    if not data.startswith(PNG_SIGNATURE) or len(data) < 24 or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) px from a JPEG's first frame header (SOFn), walking the marker
    segments from the start (an EXIF thumbnail sits inside APP1 and is skipped); None if
    the data are not a JPEG or no frame header comes before the first scan."""
    if not data.startswith(b"\xff\xd8"):
        return None
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # stand-alone markers
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker in _SOF and i + 9 <= n:
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        if marker in (0xDA, 0xD9):  # a scan or the end before any frame header
            return None
        i += 2 + length
    return None


def truncation(data: bytes) -> str | None:
    """Why a PNG or JPEG is incomplete (None: complete, or another format)."""
    if data.startswith(PNG_SIGNATURE):
        if data.rfind(PNG_IEND) < 0:
            return "the PNG is truncated (no IEND chunk at its end)"
    elif data.startswith(b"\xff\xd8"):
        last_scan = data.rfind(b"\xff\xda")
        if last_scan < 0 or data.find(b"\xff\xd9", last_scan) < 0:
            return "the JPEG is truncated (no end-of-image marker after its last scan)"
    return None


def check_size(width: int, height: int, path: str) -> None:
    """Refuse an image of more than :data:`MAX_PIXELS` pixels (VisionError)."""
    if width * height > MAX_PIXELS:
        raise VisionError(f"the image is {width} x {height} px, more than the "
                          f"{MAX_PIXELS // 1_000_000} Mpx viscal reads", path=path)


def read_image_bytes(path: str | Path) -> bytes:
    """The bytes of an image file, after the checks of the module doc (VisionError naming
    the file otherwise)."""
    p = str(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise VisionError("image file not found", path=p) from None
    except OSError as exc:
        raise VisionError(f"cannot read: {exc.strerror or exc}", path=p) from None
    what = kind_of(p)
    if what:
        raise VisionError(f"is {what}, not an image file", path=p)
    if st.st_size > MAX_BYTES:
        raise VisionError(f"the file is {st.st_size} bytes, more than the "
                          f"{MAX_BYTES >> 20} MiB of any image viscal reads", path=p)
    try:
        # O_NONBLOCK: should the path have become a FIFO since the stat, open does not wait
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise VisionError("is not a regular file", path=p)
            with os.fdopen(fd, "rb", closefd=False) as fh:
                data = fh.read(MAX_BYTES + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise VisionError(f"cannot read: {exc.strerror or exc}", path=p) from None
    if not data:
        raise VisionError("the image file is empty", path=p)
    size = png_size(data) or jpeg_size(data)
    if size is not None:
        check_size(*size, path=p)
    why = truncation(data)
    if why:
        raise VisionError(why, path=p)
    return data
