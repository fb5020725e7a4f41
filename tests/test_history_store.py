"""The history store on SQLite and on a real PostgreSQL server: schema, recording, sets
registered once, reading back exactly, bad stores refused with nothing changed, and
concurrent writers from several processes."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sqlite3

import numpy as np
import pytest

from viscal.errors import ViscalError

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def daily():
    """A daily calibration of the kinematic simulator and the set it used (written)."""
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.sim.cli import simulate_set
    from viscal.sim.truth import as_built

    nominal, truth, cs = simulate_set("robonaut-a", 80, 0.002, 0, 1, 3)
    init = as_built(nominal, 0)
    res = calibrate_set(init, cs, "daily", options=Options(folds=3))
    return res, cs


def _write_set(tmp_path, cs, name="s.csv"):
    from viscal.dataset import write_set
    p = tmp_path / name
    write_set(p, cs)
    return str(p)


def test_record_and_read_back(db, daily, tmp_path):
    from viscal.history.query import get, list_calibrations, series
    from viscal.history.record import SetInfo, record
    from viscal.history.store import open_store

    res, cs = daily
    path = _write_set(tmp_path, cs)
    with open_store(db) as st:
        a = record(st, res, robot_id="unit-a", sets=[SetInfo.of_file(path, cs)])
        b = record(st, res, robot_id="unit-a", sets=[SetInfo.of_file(path, cs)])
        rows = list_calibrations(st)
        cal = get(st, b)
        ser = series(st, "unit-a")
        from sqlalchemy import func, select
        from viscal.history import schema as S
        with st.read() as conn:
            n_sets = conn.execute(select(func.count()).select_from(S.sets)).scalar()
            n_robots = conn.execute(select(func.count()).select_from(S.robots)).scalar()
    assert [r.id for r in rows] == [a, b]
    assert n_sets == 1 and n_robots == 1  # registered by hash and name, never duplicated
    assert cal.sets[0]["provenance"] == "simulate" and cal.sets[0]["n_samples"] == len(cs)
    assert cal.mode == "daily" and cal.robot == "unit-a"
    for p in res.parameters:  # exact round trip of every value and sigma
        got = cal.params[p.name]
        assert got["value"] == p.value and got["status"] == p.status
        assert (got["sigma"] is None) == (not np.isfinite(p.sigma))
        if got["sigma"] is not None:
            assert got["sigma"] == p.sigma
    assert cal.cov_names == res.covariance_names
    np.testing.assert_array_equal(cal.cov, res.covariance)
    assert cal.errors["train"]["mean"] == res.after["mean"]
    free = [p.name for p in res.parameters if p.status == "free"]
    assert sorted(ser) == sorted(free) and ser[free[0]]["id"] == [a, b]
    np.testing.assert_allclose(cal.model().values, res.model.values, rtol=0, atol=1e-12)


def test_provenance_from_metadata():
    from viscal.history.record import provenance
    assert provenance({"capture": "passive"}) == "observe"
    assert provenance({"capture": "bag"}) == "ingest"
    assert provenance({"imported-from": "x.csv"}) == "import"
    assert provenance({"generator": "viscal simulate (kinematic)"}) == "simulate"
    assert provenance({"configs-sha256": "ab"}) == "collect"
    assert provenance({}) == "unknown"


def test_newer_schema_refused_untouched(db):
    from sqlalchemy import insert
    from viscal.history import schema as S
    from viscal.history.store import StoreError, open_store

    with open_store(db) as st:
        with st.write() as conn:
            conn.execute(insert(S.schema_version).values(version=S.SCHEMA_VERSION + 1,
                                                         applied="future"))
    before = open(db, "rb").read() if not db.startswith("postgresql") else None
    with pytest.raises(StoreError, match="newer than this viscal"):
        open_store(db)
    if before is not None:
        assert open(db, "rb").read() == before


def test_corrupt_file_refused_untouched(tmp_path):
    from viscal.history.store import StoreError, open_store
    p = tmp_path / "h.sqlite"
    junk = os.urandom(4096)
    p.write_bytes(junk)
    with pytest.raises(StoreError, match="not a viscal history store"):
        open_store(str(p))
    assert p.read_bytes() == junk
    # an SQLite database whose pages are damaged after the header
    good = tmp_path / "g.sqlite"
    with sqlite3.connect(good) as c:
        c.execute("create table t (x)")
        c.executemany("insert into t values (?)", [(i,) for i in range(2000)])
    data = bytearray(good.read_bytes())
    data[100:4096] = os.urandom(3996)
    good.write_bytes(bytes(data))
    with pytest.raises(ViscalError):
        open_store(str(good))
    assert good.read_bytes() == bytes(data)


def test_foreign_database_refused(tmp_path):
    from viscal.history.store import StoreError, open_store
    p = tmp_path / "other.sqlite"
    with sqlite3.connect(p) as c:
        c.execute("create table customers (x)")
    before = p.read_bytes()
    with pytest.raises(StoreError, match="not a viscal history store"):
        open_store(str(p))
    assert p.read_bytes() == before


def test_unknown_robot_and_calibration(db, daily, tmp_path):
    from viscal.history.query import get, list_calibrations
    from viscal.history.record import SetInfo, record
    from viscal.history.store import StoreError, open_store
    res, cs = daily
    with open_store(db) as st:
        record(st, res, robot_id="unit-a", sets=[SetInfo.of_set(cs)])
        with pytest.raises(StoreError, match="no robot 'unit-b'.*known: unit-a"):
            list_calibrations(st, "unit-b")
        with pytest.raises(StoreError, match="no calibration 999"):
            get(st, 999)


def _writer(db, k, n, out):
    """Record ``n`` calibrations from one process (its own store connection)."""
    import pickle
    from viscal.history.record import SetInfo, record
    from viscal.history.store import open_store
    with open(out, "rb") as fh:
        res, cs = pickle.load(fh)
    with open_store(db) as st:
        for i in range(n):
            record(st, res, robot_id=f"robot-{i % 2}", sets=[SetInfo.of_set(cs)])


def test_concurrent_writers(db, daily, tmp_path):
    """Four processes each record 5 calibrations into one new store at once (all open it,
    and create it, together): all 20 land, robots and the set once each."""
    import pickle
    from sqlalchemy import func, select
    from viscal.history import schema as S
    from viscal.history.store import open_store
    blob = tmp_path / "res.pkl"
    blob.write_bytes(pickle.dumps(daily))
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(db, k, 5, str(blob))) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(240)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    with open_store(db) as st, st.read() as conn:
        count = lambda t: conn.execute(select(func.count()).select_from(t)).scalar()
        assert count(S.calibrations) == 20
        assert count(S.robots) == 2 and count(S.sets) == 1
        assert count(S.calibration_sets) == 20
        assert count(S.parameters) == 20 * len(daily[0].parameters)
        if st.dialect == "sqlite":
            assert conn.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
