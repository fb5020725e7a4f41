"""Faults of image files (issue 26), in find-board and ingest-images: a header claiming
100000 x 100000 px (cv2.error), an image cut to 60 % of its bytes (decoded partly, a pose
and no word), a folder, FIFO or device called "image file not found" (a FIFO must never
block). The image reader (viscal.vision.imagefile) checks before anything is decoded."""

from __future__ import annotations

import os
import struct
import zlib

import pytest

from faultcheck import digest, refused, run, run_sub
from viscal.vision.depth import read_depth, read_image


def huge_png(png: bytes, w=100_000, h=100_000) -> bytes:
    ihdr = bytearray(png[12:29])
    ihdr[4:12] = struct.pack(">II", w, h)
    return png[:12] + bytes(ihdr) + struct.pack(">I", zlib.crc32(bytes(ihdr))) + png[33:]


def huge_jpeg(jpg: bytes, w=60_000, h=60_000) -> bytes:
    i = next(i for i in range(2, len(jpg) - 1) if jpg[i] == 0xFF and jpg[i + 1] == 0xC0)
    return jpg[:i + 5] + struct.pack(">HH", h, w) + jpg[i + 9:]


def cut(data: bytes, fraction=0.6) -> bytes:
    return data[:int(len(data) * fraction)]


@pytest.fixture()
def bad_images(board_files, tmp_path):
    _, png, jpg, _, _ = board_files
    p, j = png.read_bytes(), jpg.read_bytes()
    out = {}
    for name, data in (("huge.png", huge_png(p)), ("huge.jpg", huge_jpeg(j)),
                       ("cut.png", cut(p)), ("cut.jpg", cut(j)), ("cut90.jpg", cut(j, 0.9)),
                       ("noend.jpg", j[:-2]), ("empty.png", b"")):
        (tmp_path / name).write_bytes(data)
        out[name] = tmp_path / name
    (tmp_path / "folder.png").mkdir()
    out["folder.png"] = tmp_path / "folder.png"
    os.mkfifo(tmp_path / "fifo.png")
    out["fifo.png"] = tmp_path / "fifo.png"
    out["/dev/null"] = "/dev/null"
    return out


WHY = {"huge.png": ("100000 x 100000 px", "100 Mpx"), "huge.jpg": ("60000 x 60000 px",),
       "cut.png": ("truncated", "IEND"), "cut.jpg": ("truncated",),
       "cut90.jpg": ("truncated",), "noend.jpg": ("truncated",), "empty.png": ("empty",),
       "folder.png": ("is a folder",), "fifo.png": ("is a FIFO",), "/dev/null": ("is a device",)}


@pytest.mark.parametrize("name", [n for n in WHY if n != "fifo.png"])
def test_find_board_refuses_the_image_saying_what_is_wrong(board_files, bad_images, capsys,
                                                           name):
    _, _, _, board, cam = board_files
    line = refused(capsys, "find-board", bad_images[name], "--board", board, "--camera", cam,
                   words=(str(bad_images[name]), *WHY[name]))
    assert "not found" not in line


def test_a_fifo_is_named_and_never_opened(board_files, bad_images):
    """In a subprocess with a timeout: a reader that opened the FIFO would wait forever."""
    _, _, _, board, cam = board_files
    r = run_sub("find-board", bad_images["fifo.png"], "--board", board, "--camera", cam,
                timeout=60)
    assert r.returncode == 2 and "is a FIFO" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def _joints(folder, image_names):
    from viscal.robots import load_robot
    names = load_robot("robonaut-a").joint_names
    rows = ["image," + ",".join(names)]
    rows += [f"{n}," + ",".join(f"{0.1 * k:.2f}" for k in range(len(names))) for n in image_names]
    (folder / "joints.csv").write_text("\n".join(rows) + "\n")
    return folder / "joints.csv"


@pytest.mark.parametrize("name", ["huge.png", "cut.jpg", "cut.png", "folder.png"])
def test_ingest_images_refuses_and_writes_nothing(board_files, bad_images, tmp_path, capsys,
                                                  name):
    d, png, _, board, cam = board_files
    good = tmp_path / "good.png"
    good.write_bytes(png.read_bytes())
    table = _joints(tmp_path, ["good.png", os.path.basename(bad_images[name]), "good.png"])
    out = tmp_path / "set.csv"
    refused(capsys, "ingest-images", table, "--robot", "robonaut-a", "--board", board,
            "--camera", cam, "-o", out, words=(os.path.basename(bad_images[name]), *WHY[name]))
    assert digest(out) is None
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".set.csv")]


def test_ingest_images_of_intact_images_works(board_files, tmp_path, capsys):
    _, png, jpg, board, cam = board_files
    for p in (png, jpg):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    table = _joints(tmp_path, [png.name, jpg.name])
    code, out, err = run(capsys, "ingest-images", table, "--robot", "robonaut-a", "--board",
                         board, "--camera", cam, "--max-rms", "3", "-o", tmp_path / "set.csv")
    assert code == 0, err
    from viscal.dataset import read_set
    assert read_set(tmp_path / "set.csv").valid.sum() == 2


def test_the_api_refuses_the_same_before_decoding(board_files, bad_images, tmp_path):
    from viscal.errors import VisionError
    for name in ("huge.png", "cut.png", "cut.jpg", "folder.png", "fifo.png", "/dev/null"):
        with pytest.raises(VisionError, match="|".join(WHY[name])):
            read_image(bad_images[name])
    # a 16-bit depth PNG goes through the same checks
    import cv2
    import numpy as np
    ok, buf = cv2.imencode(".png", np.full((40, 50), 1000, np.uint16))
    (tmp_path / "depth.png").write_bytes(cut(buf.tobytes(), 0.7))
    with pytest.raises(VisionError, match="truncated"):
        read_depth(tmp_path / "depth.png")
    (tmp_path / "depth.png").write_bytes(huge_png(buf.tobytes()))
    with pytest.raises(VisionError, match="100 Mpx"):
        read_depth(tmp_path / "depth.png")


def test_header_sizes_are_read_right(board_files):
    from viscal.vision import imagefile
    _, png, jpg, _, _ = board_files
    assert imagefile.png_size(png.read_bytes()) == (480, 360)
    assert imagefile.jpeg_size(jpg.read_bytes()) == (480, 360)
    assert imagefile.truncation(png.read_bytes()) is None
    assert imagefile.truncation(jpg.read_bytes()) is None
