"""Issue 14's bench: record and query 10,000 calibrations in the history store, on SQLite
and on PostgreSQL.

    python bench/history.py [--n 10000] [--single 200] [--pg postgresql://...]

Without ``--pg`` a throw-away PostgreSQL server is started on loopback from the local
binaries (as tests/history_db.py does), when there are any. Measured per store:

* ``record`` -- the real path, one transaction per calibration (``record``), ``--single``
  times: median and 90 % latency;
* ``fill`` -- the rest up to ``--n`` in transactions of 500 (``record_many``): per calibration;
* ``list`` -- all N calibrations of the robot; ``list --limit 20``;
* ``series`` -- one joint's offset over all N (the plot's data), and all free parameters;
* ``get`` + ``diff`` -- one calibration whole, and a diff of two (500 configurations).

The calibration recorded is a real daily one (Robonaut A, kinematic simulator, 80 samples at
2 mm), re-stamped one simulated hour apart.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _result():
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.dataset import CalibrationSet
    from viscal.robots import load_robot
    from viscal.sim.truth import as_built, measure, sample_configurations
    nom = load_robot("robonaut-a")
    base = as_built(nom, 0)
    rng = np.random.default_rng(1)
    q = sample_configurations(base, 80, rng)
    cs = CalibrationSet.from_arrays(nom.joint_names, q, measure(base, q, 0.002, rng),
                                    meta={"generator": "viscal simulate (kinematic)"})
    return calibrate_set(base, cs, "daily", options=Options(folds=3)), cs


def _t(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def bench(db: str, n: int, single: int, res, cs) -> dict:
    from datetime import datetime, timezone

    from viscal.history.compare import diff
    from viscal.history.query import get, list_calibrations, series
    from viscal.history.record import SetInfo, record, record_many
    from viscal.history.store import open_store

    sets = [SetInfo.of_set(cs)]
    t_start = 1.8e9

    def when(k):
        s = t_start + 3600.0 * k
        return datetime.fromtimestamp(s, timezone.utc).isoformat(), s

    out = {}
    with open_store(db) as st:
        lat = []
        for k in range(single):
            dt, _ = _t(lambda: record(st, res, robot_id="unit-a", sets=sets, when=when(k)))
            lat.append(dt)
        out["record median"] = statistics.median(lat)
        out["record p90"] = float(np.quantile(lat, 0.9))
        k = single
        fill = 0.0
        while k < n:
            m = min(500, n - k)
            dt, _ = _t(lambda: record_many(st, [dict(res=res, robot_id="unit-a", sets=sets,
                                                     when=when(k + i)) for i in range(m)]))
            fill += dt
            k += m
        out["fill per calibration"] = fill / max(n - single, 1)
        dt, rows = _t(lambda: list_calibrations(st, "unit-a"))
        assert len(rows) == n
        out[f"list all {n}"] = dt
        out["list --limit 20"] = _t(lambda: list_calibrations(st, "unit-a", 20))[0]
        dt, ser = _t(lambda: series(st, "unit-a", ["arm.elbow_pitch.theta"]))
        assert len(ser["arm.elbow_pitch.theta"]["id"]) == n
        out["series of one joint"] = dt
        out["series of all free"] = _t(lambda: series(st, "unit-a"))[0]
        ids = [rows[0].id, rows[-1].id]
        out["get one"] = _t(lambda: get(st, ids[-1]))[0]
        a, b = get(st, ids[0]), get(st, ids[1])
        diff(a, b)  # imports (scipy.stats) outside the timing
        out["diff two"] = _t(lambda: diff(a, b))[0]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--single", type=int, default=200)
    ap.add_argument("--pg", help="PostgreSQL server URL (a fresh database is made on it)")
    ap.add_argument("--no-pg", action="store_true")
    args = ap.parse_args(argv)
    res, cs = _result()
    results = {}
    with tempfile.TemporaryDirectory() as d:
        results["SQLite"] = bench(os.path.join(d, "h.sqlite"), args.n, args.single, res, cs)
    if not args.no_pg:
        import history_db
        started = False
        url = args.pg
        if url is None and history_db.pg_binaries():
            url, started = history_db.start_server(), True
        if url:
            try:
                results["PostgreSQL"] = bench(history_db.fresh_database(url), args.n,
                                              args.single, res, cs)
            finally:
                if started:
                    history_db.stop_server()
    keys = list(next(iter(results.values())))
    print(f"| operation ({args.n} calibrations) | " + " | ".join(results) + " |")
    print("|---|" + "---|" * len(results))
    for k in keys:
        print(f"| {k} | " + " | ".join(f"{r[k] * 1e3:.1f} ms" for r in results.values()) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
