"""`viscal calibrate` records into the history and `viscal history ...` reads it, end to end
through the installed command, on temporary stores only (never the user's)."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from viscal.cli import main

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"


def run(*args, env=None):
    return subprocess.run([VISCAL, *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


@pytest.fixture(scope="module")
def hist(tmp_path_factory):
    """A store with a full calibration of robonaut-a and two daily ones of 'unit-a' on
    noise-only repeats (same day, other samples)."""
    d = tmp_path_factory.mktemp("hist")
    for k in (1, 2, 3):
        assert main(["simulate", "-n", "80", "--noise", "0.002", "--sample-seed", str(k),
                     "-o", str(d / f"s{k}.csv")]) == 0
    db = d / "h.sqlite"
    r = run("calibrate", d / "s1.csv", "--robot", "robonaut-a", "--mode", "full",
            "-o", d / "full.yaml", "--db", db, "--json")
    assert r.returncode == 0, r.stderr
    full = json.loads(r.stdout)
    assert full["history"]["id"] == 1 and full["history"]["robot"] == "robonaut-a"
    ids = []
    for k in (2, 3):
        r = run("calibrate", d / f"s{k}.csv", "--robot", "robonaut-a", "--initial",
                d / "full.yaml", "--mode", "daily", "--robot-id", "unit-a", "--db", db, "--json")
        assert r.returncode == 0, r.stderr
        ids.append(json.loads(r.stdout)["history"]["id"])
    return d, db, ids


def test_list_show_json(hist):
    d, db, ids = hist
    r = run("history", "list", "--db", db, "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert isinstance(rows, list) and [x["id"] for x in rows] == [1, *ids]
    assert [x["robot"] for x in rows] == ["robonaut-a", "unit-a", "unit-a"]
    r = run("history", "list", "--db", db, "--robot-id", "unit-a", "--json")
    assert [x["id"] for x in json.loads(r.stdout)] == ids and r.stderr == ""
    r = run("history", "show", ids[0], "--db", db, "--json")
    cal = json.loads(r.stdout)
    assert cal["mode"] == "daily" and cal["sets"][0]["provenance"] == "simulate"
    free = [p for p in cal["parameters"] if p["status"] == "free"]
    assert len(free) == len(cal["covariance"]["names"]) == 10
    assert all(p["sigma"] > 0 for p in free)
    r = run("history", "show", ids[0], "--db", db)
    assert r.returncode == 0 and "arm.elbow_pitch.theta" in r.stdout


def test_diff_of_noise_only_repeats_is_not_significant(hist):
    d, db, ids = hist
    r = run("history", "diff", *ids, "--db", db, "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["significant"] is False and rep["changed"] == []
    assert {p["name"] for p in rep["parameters"]} >= {"arm.elbow_pitch.theta", "neck.yaw.theta"}
    assert all(set(p) >= {"z", "p", "significant", "sigma", "change"} for p in rep["parameters"])
    assert 0 < rep["hand"]["mean"] < 0.002  # m: noise-level change at the hand
    r = run("history", "check", "--robot-id", "unit-a", "--db", db, "--fail-on-drift")
    assert r.returncode == 0 and "no drift alarm" in r.stdout


def test_plot_png_and_json(hist):
    d, db, ids = hist
    png = d / "p.png"
    r = run("history", "plot", "--db", db, "--robot-id", "unit-a", "--params", "neck.*", "-o", png)
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run("history", "plot", "--db", db, "--robot-id", "unit-a", "--json")
    data = json.loads(r.stdout)["series"]
    assert len(data) == 10 and data["neck.yaw.theta"]["id"] == ids


def test_old_robot_spelling_of_the_id_still_works_with_a_notice(hist):
    """`history list | plot --robot ID` (the spelling before --robot-id) gives the same
    answer as --robot-id for one release, and one line on stderr saying what to write."""
    d, db, ids = hist
    for cmd in ("list", "plot"):
        new = run("history", cmd, "--db", db, "--robot-id", "unit-a", "--json")
        old = run("history", cmd, "--db", db, "--robot", "unit-a", "--json")
        assert old.returncode == new.returncode == 0, old.stderr
        assert json.loads(old.stdout) == json.loads(new.stdout)
        notice = old.stderr.strip().splitlines()
        assert len(notice) == 1 and "--robot-id unit-a" in notice[0], old.stderr
        assert notice[0].startswith(f"viscal history {cmd}: notice:")


def test_no_record_and_default_store_from_env(hist, tmp_path):
    d, db, ids = hist
    env = {**os.environ, "VISCAL_HISTORY_DB": str(tmp_path / "env.sqlite")}
    r = run("calibrate", d / "s2.csv", "--robot", d / "full.yaml",
            "--mode", "daily", "--no-record", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["history"] is None and not (tmp_path / "env.sqlite").exists()
    r = run("calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode", "daily", env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "env.sqlite").exists()
    r = run("history", "list", "--json", env=env)
    assert len(json.loads(r.stdout)) == 1


def test_the_suite_never_uses_the_users_store():
    assert os.environ["VISCAL_HISTORY_DB"].startswith(os.path.realpath(os.environ.get(
        "TMPDIR", "/tmp"))) or "viscal-history-tests-" in os.environ["VISCAL_HISTORY_DB"]


def test_bad_stores_exit_2_untouched(hist, tmp_path):
    d, db, ids = hist
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all\n" * 100)
    before = junk.read_bytes()
    for args in (("history", "list", "--db", junk),
                 ("calibrate", d / "s2.csv", "--robot", d / "full.yaml", "--mode", "daily",
                  "--db", junk)):
        r = run(*args)
        assert r.returncode == 2, r.stderr
        assert "not a viscal history store" in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert junk.read_bytes() == before
    # a newer schema
    newer = tmp_path / "newer.sqlite"
    shutil.copy(db, newer)
    with sqlite3.connect(newer) as c:
        c.execute("insert into schema_version values (999, 'future')")
    c.close()
    before = newer.read_bytes()
    r = run("history", "list", "--db", newer)
    assert r.returncode == 2 and "newer than this viscal" in r.stderr
    assert newer.read_bytes() == before
    # an unknown robot, an unknown calibration, a store that does not exist
    for args, msg in ((("list", "--robot-id", "nope"), "no robot 'nope'"),
                      (("check", "--robot-id", "nope"), "no robot 'nope'"),
                      (("show", "99"), "no calibration 99"),
                      (("diff", "1", "99"), "no calibration 99")):
        r = run("history", *args, "--db", db)
        assert r.returncode == 2 and msg in r.stderr, r.stderr
    r = run("history", "list", "--db", tmp_path / "missing.sqlite")
    assert r.returncode == 2 and "no history store" in r.stderr
    assert not (tmp_path / "missing.sqlite").exists()


def test_unreachable_postgresql_exits_2():
    pytest.importorskip("psycopg")
    import socket
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = run("history", "list", "--db", f"postgresql://viscal:secret@127.0.0.1:{port}/none")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "secret" not in r.stderr
    r = run("history", "list", "--db", "mysql://x@127.0.0.1/db")
    assert r.returncode == 2 and "unknown database URL scheme" in r.stderr
