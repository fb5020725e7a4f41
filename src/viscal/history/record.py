"""Recording a calibration into the history store, and reading calibrations back.

A recording is one transaction: the robot and the sets are registered if new (by name and
by content hash: a set calibrated on twice is stored once), then the calibration, its
parameters and its covariance are inserted. Concurrent recorders of the same new robot or
set both succeed: the insert is ``ON CONFLICT DO NOTHING`` followed by a select.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from viscal.history import schema as S
from viscal.history.store import Store, StoreError, utc_now

PROVENANCES = ("collect", "observe", "ingest", "import", "simulate", "unknown")


def provenance(meta: dict) -> str:
    """Where a set came from, from its ``#`` metadata (what each capture command writes)."""
    cap = str(meta.get("capture", "")).lower()
    gen = str(meta.get("generator", "")).lower()
    if cap == "passive":
        return "observe"
    if cap == "bag":
        return "ingest"
    if "imported-from" in meta:
        return "import"
    if "simulate" in gen or gen.startswith("viscal.sim"):
        return "simulate"
    if "configs-sha256" in meta or cap == "active":
        return "collect"
    return "unknown"


@dataclass
class SetInfo:
    """A calibration set to register: its file's SHA-256, provenance, size, metadata."""

    sha256: str
    provenance: str
    n_samples: int
    path: str | None
    meta: dict
    role: str = "train"

    @classmethod
    def of_file(cls, path: str, cs, role: str = "train") -> "SetInfo":
        """The set read from ``path`` as ``cs`` (a CalibrationSet)."""
        try:
            with open(path, "rb") as fh:
                digest = hashlib.sha256(fh.read()).hexdigest()
        except OSError as exc:
            raise StoreError(f"cannot read the set to register it: {exc.strerror}", path=path) from None
        return cls(digest, provenance(cs.meta), len(cs), str(path), dict(cs.meta), role)

    @classmethod
    def of_set(cls, cs, role: str = "train") -> "SetInfo":
        """A set held in memory (API use): hashed over its rows and metadata."""
        h = hashlib.sha256()
        h.update(json.dumps(cs.meta, sort_keys=True).encode())
        for a in (cs.joints, cs.measured, cs.valid):
            h.update(np.ascontiguousarray(a).tobytes())
        return cls(h.hexdigest(), provenance(cs.meta), len(cs), cs.path, dict(cs.meta), role)


def _num(v) -> float | None:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items() if not isinstance(v, np.ndarray)}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return _num(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _upsert_id(conn, table, key: dict, values: dict) -> int:
    """The id of the row with ``key``, inserted with ``values`` if absent (race-free)."""
    from sqlalchemy import select
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    conn.execute(insert(table).values(**key, **values).on_conflict_do_nothing(
        index_elements=list(key)))
    cond = [table.c[k] == v for k, v in key.items()]
    return int(conn.execute(select(table.c.id).where(*cond)).scalar_one())


PAUSE_ENV = "VISCAL_HISTORY_TEST_PAUSE"


def _fault_point() -> None:
    """For the crash tests only: with ``$VISCAL_HISTORY_TEST_PAUSE`` naming a file, create
    it and wait in the middle of the recording transaction, to be killed there."""
    marker = os.environ.get(PAUSE_ENV)
    if marker:
        with open(marker, "w") as fh:
            fh.write(str(os.getpid()))
        time.sleep(120)


def record(store: Store, res, *, robot_id: str, sets: list[SetInfo],
           test_after: dict | None = None, when: tuple[str, float] | None = None,
           tool_version: str | None = None) -> int:
    """Record the calibration ``res`` (a CalibrationResult) of robot ``robot_id`` on
    ``sets``; ``test_after``: its held-out error statistics (m) when a test set was given.
    Returns the new calibration's id."""
    item = _prepare(store, res, robot_id, sets, test_after, when, tool_version)
    with store.write() as conn:
        return _insert(conn, *item)


def record_many(store: Store, items: list[dict]) -> list[int]:
    """Record several calibrations (each a dict of :func:`record`'s keyword arguments and
    ``res``) in one transaction: an import of a past history, or a benchmark's fill."""
    prepared = [_prepare(store, it["res"], it["robot_id"], it["sets"], it.get("test_after"),
                         it.get("when"), it.get("tool_version")) for it in items]
    with store.write() as conn:
        return [_insert(conn, *item) for item in prepared]


def _prepare(store, res, robot_id, sets, test_after, when, tool_version) -> tuple:
    from viscal import __version__
    from viscal.robots.modelfile import model_to_dict

    S.check_robot_id(robot_id, store.where)
    created, stamp = when or utc_now()
    pred = res.predicted or {}
    errors = _clean({"train": res.after, "train_inliers": res.after_inliers,
                     "before": res.before, "test": test_after,
                     "predicted": {k: v for k, v in pred.items() if k != "regions"},
                     "predicted_regions": pred.get("regions")})
    free = [p.name for p in res.parameters if p.status == "free"]
    text = json.dumps(model_to_dict(res.model))  # JSON: 100x faster than the YAML emitter
    row = dict(created=created, stamp=stamp, mode=res.mode, free=json.dumps(free),
               tool_version=tool_version or __version__, model_name=res.initial.name,
               n_train=int(len(res.distances_after)),
               train_mean=_num(res.after.get("mean")), train_rms=_num(res.after.get("rms")),
               test_mean=_num((test_after or {}).get("mean")),
               test_rms=_num((test_after or {}).get("rms")),
               predicted_mean=_num(pred.get("mean")), predicted_rms=_num(pred.get("rms")),
               noise=_num(res.noise), errors=json.dumps(errors), model=text)
    params = [dict(name=p.name, idx=k, value=float(p.value), sigma=_num(p.sigma), status=p.status,
                   kind=p.kind, grp=p.group) for k, p in enumerate(res.parameters)]
    cov = None
    if res.covariance is not None and len(res.covariance_names):
        c = np.asarray(res.covariance, dtype=float)
        cov = dict(names=json.dumps(list(res.covariance_names)),
                   matrix=json.dumps([_num(v) for v in c.ravel()]))
    return robot_id, created, row, sets, params, cov


def _insert(conn, robot_id, created, row, sets, params, cov) -> int:
    from sqlalchemy import insert
    rid = _upsert_id(conn, S.robots, {"name": str(robot_id)}, {"created": created})
    cid = int(conn.execute(insert(S.calibrations).values(robot_id=rid, **row)
                           .returning(S.calibrations.c.id)).scalar_one())
    seen = set()
    for s in sets:
        sid = _upsert_id(conn, S.sets, {"sha256": s.sha256},
                         dict(provenance=s.provenance, n_samples=int(s.n_samples),
                              path=s.path, meta=json.dumps(s.meta, sort_keys=True),
                              created=created))
        if (sid, s.role) not in seen:
            seen.add((sid, s.role))
            conn.execute(insert(S.calibration_sets).values(calibration_id=cid, set_id=sid,
                                                           role=s.role))
    conn.execute(insert(S.parameters), [dict(calibration_id=cid, **p) for p in params])
    _fault_point()
    if cov is not None:
        conn.execute(insert(S.covariances).values(calibration_id=cid, **cov))
    return cid
