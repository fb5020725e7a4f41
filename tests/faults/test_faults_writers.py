"""Faults of the -o writers (issue 26): every writer renamed its temporary file over
whatever was at the path -- a symbolic link became a file, a device node (run as root,
`history plot -o /dev/full` replaced the device with a PNG, exit 0) was replaced. The one
atomic writer (viscal.fileio) now writes through a link to its target, straight into a
device or FIFO, and refuses a folder; the device nodes here are clones in a temporary
folder, never the system's."""

from __future__ import annotations

import os

import pytest

from faultcheck import device, digest, is_char_device, refused, run
from viscal.errors import ViscalError
from viscal.fileio import atomic_write_bytes


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A set, a foreign table, a store with two calibrations of one robot."""
    from viscal.cli import main
    d = tmp_path_factory.mktemp("faults-writers")
    assert main(["simulate", "-n", "40", "--noise", "0.002", "-o", str(d / "s.csv")]) == 0
    assert main(["export-csv", str(d / "s.csv"), "--orientation", "none",
                 "-o", str(d / "t.csv")]) == 0
    db = d / "h.sqlite"
    for _ in range(2):
        assert main(["calibrate", str(d / "s.csv"), "--robot", "robonaut-a", "--mode", "full",
                     "--robot-id", "unit-a", "--db", str(db)]) == 0
    return d, db


def _commands(d, db, out):
    return {
        "history plot": ["history", "plot", "--db", db, "--robot-id", "unit-a",
                         "--params", "neck.*", "-o", out],
        "calibrate": ["calibrate", d / "s.csv", "--robot", "robonaut-a", "--no-record",
                      "-o", out],
        "import-csv": ["import-csv", d / "t.csv", "--robot", "robonaut-a", "-o", out],
        "export-csv": ["export-csv", d / "s.csv", "-o", out],
        "simulate": ["simulate", "-n", "5", "-o", out],
    }


WRITERS = ["history plot", "calibrate", "import-csv", "export-csv", "simulate"]


@pytest.mark.parametrize("writer", WRITERS)
def test_a_symlink_is_written_through_and_stays_a_link(inputs, tmp_path, capsys, writer):
    d, db = inputs
    target = tmp_path / "real" / "target.out"
    target.parent.mkdir()
    target.write_bytes(b"old contents\n")
    link = tmp_path / "link.out"
    link.symlink_to(os.path.relpath(target, tmp_path))
    code, _, err = run(capsys, *_commands(d, db, link)[writer])
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == os.path.relpath(target, tmp_path)
    assert target.read_bytes() not in (b"", b"old contents\n")
    assert sorted(p.name for p in target.parent.iterdir()) == ["target.out"]


@pytest.mark.parametrize("writer", WRITERS)
def test_a_full_device_is_an_error_and_stays_a_device(inputs, tmp_path, capsys, writer):
    d, db = inputs
    full = device(tmp_path, "full", 7)
    refused(capsys, *_commands(d, db, full)[writer], words=(str(full), "No space left"))
    assert is_char_device(full)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]


@pytest.mark.parametrize("writer", ["history plot", "export-csv"])
def test_a_null_device_takes_the_data_and_stays_a_device(inputs, tmp_path, capsys, writer):
    d, db = inputs
    null = device(tmp_path, "null", 3)
    code, _, err = run(capsys, *_commands(d, db, null)[writer])
    assert code == 0, err
    assert is_char_device(null)


@pytest.mark.parametrize("writer", ["history plot", "export-csv", "import-csv"])
def test_a_fifo_without_reader_and_a_folder_are_refused(inputs, tmp_path, capsys, writer):
    d, db = inputs
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    refused(capsys, *_commands(d, db, fifo)[writer], words=(str(fifo), "FIFO"))
    folder = tmp_path / "folder"
    folder.mkdir()
    refused(capsys, *_commands(d, db, folder)[writer], words=(str(folder),))
    assert folder.is_dir() and not any(folder.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "folder"]


def test_the_atomic_writer_itself(tmp_path):
    """Chains of links, a dangling link (creates its target), a FIFO with a reader."""
    (tmp_path / "a").write_text("A")
    (tmp_path / "l1").symlink_to("a")
    (tmp_path / "l2").symlink_to("l1")
    atomic_write_bytes(tmp_path / "l2", b"new")
    assert (tmp_path / "a").read_bytes() == b"new"
    assert (tmp_path / "l2").is_symlink() and (tmp_path / "l1").is_symlink()
    (tmp_path / "dangling").symlink_to("sub-missing.txt")
    atomic_write_bytes(tmp_path / "dangling", b"made")
    assert (tmp_path / "sub-missing.txt").read_bytes() == b"made"
    assert (tmp_path / "dangling").is_symlink()
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    rfd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        atomic_write_bytes(fifo, b"through the pipe")
        assert os.read(rfd, 100) == b"through the pipe"
    finally:
        os.close(rfd)
    with pytest.raises(ViscalError, match="folder"):
        atomic_write_bytes(tmp_path, b"x")
    assert digest(tmp_path / "a") is not None
