"""Faults of tables (issue 26): import-csv's foreign tables and ingest-images' joints
tables -- a duplicated column (the last one won), a header-only joints table (an empty
set, exit 0), ``--map x=y`` (column y fed to both), a 100,000-character bad cell quoted
whole in the one-line error."""

from __future__ import annotations

import pytest

from faultcheck import digest, refused, run
from viscal.errors import DataError, ViscalError
from viscal.robots import load_robot

NAMES = load_robot("robonaut-a").joint_names
BIG = "9" * 50_000 + "x" + "9" * 50_000  # a 100,001-character cell that is not a number


def foreign(rows=3, head=None, cell=None) -> str:
    head = head or [*NAMES, "x", "y", "z"]
    lines = [",".join(head)]
    for i in range(rows):
        vals = [f"{0.1 * k + 0.01 * i:.3f}" for k in range(len(NAMES))]
        vals += [f"{0.3 + 0.01 * i:.3f}", f"{0.1 * i:.3f}", f"{0.6 + 0.02 * i:.3f}"]
        lines.append(",".join(vals[:len(head)]))
    if cell is not None:
        parts = lines[2].split(",")
        parts[1] = cell
        lines[2] = ",".join(parts)
    return "\n".join(lines) + "\n"


def test_a_100k_cell_is_cut_in_the_one_line_error(tmp_path, capsys):
    src = tmp_path / "t.csv"
    src.write_text(foreign(cell=BIG))
    out = tmp_path / "set.csv"
    line = refused(capsys, "import-csv", src, "--robot", "robonaut-a", "-o", out,
                   words=(f"{src}, line 3, column {NAMES[1]!r}", "characters", "not a number"))
    assert len(line) < 800 and digest(out) is None


def test_every_message_is_bounded_and_on_one_line():
    e = ViscalError("bad " + "x" * 100_000 + " because\nof this", path="f.csv", line=3,
                    column="c" * 10_000)
    text = str(e)
    assert "\n" not in text and len(text) < 800
    assert text.startswith("f.csv, line 3, column ") and text.endswith("of this")
    from viscal.errors import one_line
    assert one_line("short") == "short"


@pytest.mark.parametrize("mapping,fed,words", [
    ("x=y", "y", ("would feed both x and y",)),
    ("x=z,y=z", "z", ("would feed both",)),
    (f"{NAMES[0]}={NAMES[1]}", NAMES[1], ("would feed both",)),
])
def test_one_foreign_column_feeds_one_set_column(tmp_path, capsys, mapping, fed, words):
    src = tmp_path / "t.csv"
    src.write_text(foreign())
    out = tmp_path / "set.csv"
    refused(capsys, "import-csv", src, "--robot", "robonaut-a", "--map", mapping, "-o", out,
            words=(str(src), "line 1", f"column {fed!r}", *words))
    assert digest(out) is None


def test_a_swap_of_two_columns_is_allowed(tmp_path, capsys):
    from viscal.dataset import read_set
    src = tmp_path / "t.csv"
    src.write_text(foreign())
    code, _, err = run(capsys, "import-csv", src, "--robot", "robonaut-a", "--map", "x=y,y=x",
                       "-o", tmp_path / "set.csv")
    assert code == 0, err
    cs = read_set(tmp_path / "set.csv")
    assert cs.measured[0, 0] == pytest.approx(0.0) and cs.measured[0, 1] == pytest.approx(0.3)


# ----- joints tables of ingest-images ------------------------------------------------------

def _ingest(capsys, table, board_files, out, words):
    _, _, _, board, cam = board_files
    return refused(capsys, "ingest-images", table, "--robot", "robonaut-a", "--board", board,
                   "--camera", cam, "-o", out, words=words)


@pytest.mark.parametrize("text,line,words", [
    # a duplicated joint column: the last one won
    ("image," + ",".join(NAMES) + f",{NAMES[2]}\nboard.png," + ",".join(["0.1"] * 10) + "\n",
     1, (f"column {NAMES[2]!r}", "duplicate column")),
    ("image,image," + ",".join(NAMES) + "\nboard.png,board.png," + ",".join(["0.1"] * 9) + "\n",
     1, ("column 'image'", "duplicate column")),
    ("image,," + ",".join(NAMES) + "\n", 1, ("column 2 has no name",)),
    # header only: an empty set was written, exit 0 (import-csv refused it)
    ("# joints of nothing\nimage," + ",".join(NAMES) + "\n", 2, ("no data rows",)),
    ("image," + ",".join(NAMES) + "\nboard.png," + BIG + "," + ",".join(["0.1"] * 8) + "\n",
     2, (f"column {NAMES[0]!r}", "characters", "not a finite")),
])
def test_bad_joints_table_is_refused_and_nothing_written(board_files, tmp_path, capsys, text,
                                                         line, words):
    d = board_files[0]
    table = d / f"joints-{abs(hash(text)) % 10**8}.csv"
    table.write_text(text)
    out = tmp_path / "set.csv"
    msg = _ingest(capsys, table, board_files, out, (str(table), f"line {line}", *words))
    assert len(msg) < 800
    assert digest(out) is None


def test_the_reader_api_refuses_them_too(tmp_path):
    from viscal.capture.boards import read_image_table
    (tmp_path / "j.csv").write_text("image," + ",".join(NAMES) + "\n")
    with pytest.raises(DataError, match="no data rows"):
        read_image_table(tmp_path / "j.csv", NAMES)


def test_a_fifo_as_any_table_never_blocks(board_files, tmp_path):
    """import-csv's table, ingest-images' joints table, calibrate's set: refused at once
    (a subprocess with a timeout: a reader that opened it would wait for a writer)."""
    import os

    from faultcheck import run_sub
    _, _, _, board, cam = board_files
    fifo = tmp_path / "t.csv"
    os.mkfifo(fifo)
    for args, what in ((["import-csv", fifo, "--robot", "robonaut-a", "-o", tmp_path / "o.csv"],
                        "table"),
                       (["ingest-images", fifo, "--robot", "robonaut-a", "--board", board,
                         "--camera", cam, "-o", tmp_path / "o.csv"], "joints table"),
                       (["calibrate", fifo, "--robot", "robonaut-a", "--no-record"],
                        "calibration set")):
        r = run_sub(*args, timeout=60)
        assert r.returncode == 2 and "FIFO" in r.stderr and what in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]
