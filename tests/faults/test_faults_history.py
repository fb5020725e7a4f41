"""Faults of the history CLI and store (issue 26): option values that raised or were taken
silently (--configs 0 / 1e8, --alpha -1, --limit -1, --drift-mm nan, a robot id with a
line break, --db ""), stores that were written into or read partly (an empty file, a
device, one damaged b-tree page) and misleading messages (sqlite:///, a read-only folder).
History option spellings: those of today (``history list/plot --robot``)."""

from __future__ import annotations

import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from faultcheck import device, digest, listing, refused, run, run_sub


@pytest.fixture(scope="module")
def hist(tmp_path_factory):
    """A store with a full calibration of robonaut-a and two daily ones of 'unit-a'."""
    from viscal.cli import main
    d = tmp_path_factory.mktemp("faults-hist")
    for k in (1, 2, 3):
        assert main(["simulate", "-n", "40", "--noise", "0.002", "--sample-seed", str(k),
                     "-o", str(d / f"s{k}.csv")]) == 0
    db = d / "h.sqlite"
    assert main(["calibrate", str(d / "s1.csv"), "--robot", "robonaut-a", "--mode", "full",
                 "-o", str(d / "full.yaml"), "--db", str(db)]) == 0
    for k in (2, 3):
        assert main(["calibrate", str(d / f"s{k}.csv"), "--robot", "robonaut-a", "--initial",
                     str(d / "full.yaml"), "--mode", "daily", "--robot-id", "unit-a",
                     "--db", str(db)]) == 0
    with sqlite3.connect(db) as c:  # everything in the main file: a copy is the whole store
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    c.close()
    return d, db


def _copy(db: Path, folder: Path, name="c.sqlite") -> Path:
    out = folder / name
    shutil.copy(db, out)
    return out


@pytest.mark.parametrize("args,words", [
    (["--configs", "0"], ("--configs", "1 to 20000")),
    (["--configs", "-5"], ("--configs",)),
    (["--alpha", "-1"], ("--alpha", "(0, 1)")),
    (["--alpha", "2"], ("--alpha",)),
    (["--alpha", "nan"], ("--alpha",)),
    (["--alpha", "0"], ("--alpha",)),
])
def test_diff_options_out_of_range(hist, capsys, args, words):
    d, db = hist
    refused(capsys, "history", "diff", "2", "3", "--db", db, *args, words=words)


def test_diff_configs_is_bounded(hist):
    """campaign: --configs 100000000 grew to 8.9 GB in 41 s; a subprocess with a timeout
    so that a regression fails instead of eating the machine."""
    d, db = hist
    r = run_sub("history", "diff", "1", "1", "--db", db, "--configs", "100000000", timeout=90)
    assert r.returncode == 2 and "--configs" in r.stderr, r.stderr[-1000:]
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_small_configs_still_runs(hist, capsys):
    d, db = hist
    code, out, err = run(capsys, "history", "diff", "2", "3", "--db", db, "--configs", "2")
    assert code == 0, err


@pytest.mark.parametrize("args,words", [
    (["list", "--limit", "-1"], ("--limit", "positive")),
    (["list", "--limit", "0"], ("--limit",)),
    (["check", "--robot-id", "unit-a", "--drift-mm", "nan", "--fail-on-drift"], ("--drift-mm",)),
    (["check", "--robot-id", "unit-a", "--drift-mm", "-1", "--fail-on-drift"], ("--drift-mm",)),
    (["check", "--robot-id", "unit-a", "--drift-mm", "0"], ("--drift-mm",)),
    (["list", "--robot-id", "x" * 100_000], ("characters long",)),
    (["list", "--robot-id", "unit\na"], ("control character",)),
])
def test_history_option_values(hist, capsys, args, words):
    d, db = hist
    refused(capsys, "history", *args[:1], "--db", db, *args[1:], words=words)


@pytest.mark.parametrize("extra,words", [
    (["--drift-mm", "nan"], ("--drift-mm",)),
    (["--drift-mm", "-1"], ("--drift-mm",)),
    (["--robot-id", "unit\nb"], ("--robot-id", "control character")),
    (["--robot-id", "\t"], ("--robot-id", "empty")),
    (["--robot-id", "r" * 300], ("--robot-id", "300 characters")),
])
def test_calibrate_refuses_bad_history_options_before_any_work(hist, tmp_path, capsys, extra,
                                                               words):
    d, db = hist
    store = _copy(db, tmp_path)
    before = digest(store)
    out = tmp_path / "out.yaml"
    refused(capsys, "calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode", "daily",
            "--db", store, "-o", out, *extra, words=words)
    assert digest(store) == before and digest(out) is None


def test_empty_db_value_is_not_the_default_store(hist, tmp_path, capsys):
    d, db = hist
    default = Path(os.environ["VISCAL_HISTORY_DB"])
    before = digest(default)
    for args in (["history", "list", "--db", ""],
                 ["calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode", "daily",
                  "--db", "", "-o", tmp_path / "o.yaml"]):
        refused(capsys, *args, words=("--db is empty",))
    assert digest(default) == before and not (tmp_path / "o.yaml").exists()


def test_sqlite_url_without_a_file_is_named(capsys):
    refused(capsys, "history", "list", "--db", "sqlite:///", words=("sqlite:///: ",
                                                                   "needs a file"))


def test_reading_creates_nothing(tmp_path, capsys):
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    refused(capsys, "history", "list", "--db", empty, words=(str(empty), "empty file"))
    assert empty.read_bytes() == b"" and listing(tmp_path) == {"empty.sqlite"}
    blank = tmp_path / "blank.sqlite"  # an SQLite database without any table
    sqlite3.connect(blank).execute("PRAGMA user_version = 0").connection.close()
    with sqlite3.connect(blank) as c:
        c.execute("create table t(x)")
        c.execute("drop table t")
    c.close()
    before = digest(blank)
    refused(capsys, "history", "list", "--db", blank, words=(str(blank), "empty database"))
    assert digest(blank) == before


def _pages(db: Path) -> tuple[int, int]:
    with sqlite3.connect(db) as c:
        size = c.execute("PRAGMA page_size").fetchone()[0]
    c.close()
    return size, db.stat().st_size // size


def test_a_damaged_page_anywhere_is_refused_and_left_untouched(hist, tmp_path, capsys):
    """campaign: of 17 stores with one b-tree page damaged, `history list` exited 0 on 15
    and `calibrate --db` recorded into 7. Every page but the header page, in turn."""
    d, db = hist
    size, n = _pages(db)
    assert n >= 10
    for k in range(1, n):
        bad = tmp_path / f"d{k}.sqlite"
        data = bytearray(db.read_bytes())
        data[k * size:k * size + 64] = bytes((i * 37 + 11) % 256 for i in range(64))
        bad.write_bytes(bytes(data))
        before = digest(bad)
        for args in (["history", "list", "--db", bad],
                     ["calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode",
                      "daily", "--db", bad, "-o", tmp_path / "o.yaml"]):
            refused(capsys, *args, words=(str(bad),))
        assert digest(bad) == before, k
        assert not (tmp_path / "o.yaml").exists()
        assert not [p for p in listing(tmp_path) if p.startswith(f"d{k}.sqlite-")]


def test_a_device_is_never_a_store(hist, tmp_path, capsys):
    """campaign: `calibrate --db <device>` exited 2 but left `<device>-journal`."""
    d, db = hist
    dev = device(tmp_path, "dev", 3)
    for args in (["history", "list", "--db", dev],
                 ["calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode", "daily",
                  "--db", dev]):
        refused(capsys, *args, words=(str(dev), "is a device"))
    assert listing(tmp_path) == {"dev"}


def test_a_store_in_a_read_only_folder_says_so(hist, tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    d, db = hist
    ro = tmp_path / "ro"
    ro.mkdir()
    _copy(db, ro, "h.sqlite")
    ro.chmod(0o555)
    try:
        for target in (ro / "h.sqlite", ro / "new.sqlite"):
            refused(capsys, "calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode",
                    "daily", "--db", target, words=("not writable",))
    finally:
        ro.chmod(0o755)


def test_the_intact_store_still_works(hist, tmp_path, capsys):
    d, db = hist
    store = _copy(db, tmp_path)
    code, out, err = run(capsys, "history", "list", "--db", store, "--limit", "2")
    assert code == 0, err
    assert len([ln for ln in out.splitlines() if ln.strip()]) == 3  # header + 2
    code, out, err = run(capsys, "calibrate", d / "s3.csv", "--robot", d / "full.yaml",
                         "--mode", "daily", "--robot-id", "unit-a", "--db", store)
    assert code == 0 and "recorded as calibration 4" in err, err
