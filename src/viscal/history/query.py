"""Reading the history: lists, one calibration whole, one parameter's series."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from viscal.history import schema as S
from viscal.history.store import Store


@dataclass
class Calibration:
    """One recorded calibration (SI units)."""

    id: int
    robot: str
    created: str
    stamp: float
    mode: str
    free: list[str]
    tool_version: str
    model_name: str
    n_train: int
    errors: dict
    noise: float | None
    params: dict[str, dict] = field(default_factory=dict)  # name -> value, sigma, status, kind, grp
    cov_names: list[str] = field(default_factory=list)
    cov: np.ndarray | None = None
    sets: list[dict] = field(default_factory=list)
    model_text: str = ""

    means: dict | None = None  # train / test / predicted mean errors (m), from the columns

    def summary(self) -> dict:
        e = self.errors
        means = self.means or {"train_mean": (e.get("train") or {}).get("mean"),
                               "test_mean": (e.get("test") or {}).get("mean"),
                               "predicted_mean": (e.get("predicted") or {}).get("mean")}
        return {"id": self.id, "robot": self.robot, "created": self.created, "mode": self.mode,
                "n_free": len(self.free), "n_train": self.n_train, **means,
                "tool_version": self.tool_version}

    def as_dict(self) -> dict:
        out = self.summary()
        out.update({"model_name": self.model_name, "free": self.free, "errors": self.errors,
                    "noise": self.noise, "sets": self.sets,
                    "parameters": [{"name": n, **p} for n, p in self.params.items()],
                    "covariance": None if self.cov is None else
                    {"names": self.cov_names, "matrix": self.cov.tolist()}})
        return out

    def model(self):
        """The calibrated robot model."""
        if getattr(self, "_model", None) is not None:
            return self._model
        import yaml

        from viscal.robots.modelfile import load_model_text
        text = yaml.safe_dump(json.loads(self.model_text), sort_keys=False)
        return load_model_text(text, f"history calibration {self.id}")


def from_result(res, robot: str = "", cid: int = 0, stamp: float = 0.0) -> Calibration:
    """A calibration not (yet) recorded, from a CalibrationResult: for comparisons in
    memory (``viscal watch``)."""
    from viscal.robots.modelfile import model_to_dict
    cal = Calibration(cid, robot, "", stamp, res.mode,
                      [p.name for p in res.parameters if p.status == "free"], "",
                      res.initial.name, int(len(res.distances_after)), {"train": res.after},
                      res.noise)
    cal.params = {p.name: {"value": p.value, "sigma": p.sigma, "status": p.status,
                           "kind": p.kind, "group": p.group} for p in res.parameters}
    cal.cov_names = list(res.covariance_names)
    cal.cov = None if res.covariance is None else np.asarray(res.covariance, dtype=float)
    cal.model_text = json.dumps(model_to_dict(res.model))
    cal._model = res.model
    return cal


def robot_names(conn) -> list[str]:
    from sqlalchemy import select
    return list(conn.execute(select(S.robots.c.name).order_by(S.robots.c.name)).scalars())


def _robot_id(store: Store, conn, robot: str) -> int:
    from sqlalchemy import select
    S.check_robot_id(robot, store.where)  # a name no robot can have is not echoed back whole
    rid = conn.execute(select(S.robots.c.id).where(S.robots.c.name == robot)).scalar()
    if rid is None:
        known = robot_names(conn)
        raise store.error(f"no robot {robot!r} in the history (known: "
                          f"{', '.join(known) if known else 'none'})")
    return int(rid)


def _base_select(errors: bool = True):
    from sqlalchemy import select
    c = S.calibrations.c
    cols = [c.id, S.robots.c.name.label("robot"), c.created, c.stamp, c.mode, c.free,
            c.tool_version, c.model_name, c.n_train, c.noise, c.train_mean, c.test_mean,
            c.predicted_mean] + ([c.errors] if errors else [])
    return select(*cols).join(S.robots, S.robots.c.id == c.robot_id)


def _cal(row, light: bool = False) -> Calibration:
    """A calibration from its row; ``light``: without parsing the full error statistics
    (lists: the summary's means come from their own columns)."""
    cal = Calibration(int(row.id), row.robot, row.created, float(row.stamp), row.mode,
                      json.loads(row.free), row.tool_version, row.model_name, int(row.n_train),
                      {} if light else json.loads(row.errors), row.noise)
    cal.means = {"train_mean": row.train_mean, "test_mean": row.test_mean,
                 "predicted_mean": row.predicted_mean}
    return cal


def list_calibrations(store: Store, robot: str | None = None, limit: int | None = None,
                      mode: str | None = None) -> list[Calibration]:
    """Calibrations in time order (oldest first), of one robot or all; ``limit``: the last N
    (a positive number; StoreError otherwise)."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise store.error(f"--limit must be a positive number of calibrations, got {limit!r}")
    c = S.calibrations.c
    with store.read() as conn:
        q = _base_select(errors=False)
        if robot is not None:
            q = q.where(c.robot_id == _robot_id(store, conn, robot))
        if mode is not None:
            q = q.where(c.mode == mode)
        q = q.order_by(c.stamp.desc(), c.id.desc())
        if limit is not None:
            q = q.limit(limit)
        rows = [_cal(r, light=True) for r in conn.execute(q)]
    return rows[::-1]


def get(store: Store, cid: int) -> Calibration:
    """Calibration ``cid`` whole: parameters, covariance, sets, model."""
    from sqlalchemy import select
    c = S.calibrations.c
    with store.read() as conn:
        row = conn.execute(_base_select().where(c.id == int(cid))).first()
        if row is None:
            raise store.error(f"no calibration {cid} in the history")
        cal = _cal(row)
        cal.model_text = conn.execute(select(c.model).where(c.id == cal.id)).scalar_one()
        p = S.parameters.c
        for r in conn.execute(select(p.name, p.value, p.sigma, p.status, p.kind, p.grp)
                              .where(p.calibration_id == cal.id).order_by(p.idx)):
            cal.params[r.name] = {"value": r.value, "sigma": r.sigma, "status": r.status,
                                  "kind": r.kind, "group": r.grp}
        cv = conn.execute(select(S.covariances.c.names, S.covariances.c.matrix)
                          .where(S.covariances.c.calibration_id == cal.id)).first()
        if cv is not None:
            cal.cov_names = json.loads(cv.names)
            m = np.array([np.nan if v is None else v for v in json.loads(cv.matrix)], dtype=float)
            cal.cov = m.reshape(len(cal.cov_names), len(cal.cov_names))
        s, cs = S.sets.c, S.calibration_sets.c
        for r in conn.execute(select(s.id, s.sha256, s.provenance, s.n_samples, s.path, cs.role)
                              .join(S.calibration_sets, cs.set_id == s.id)
                              .where(cs.calibration_id == cal.id).order_by(cs.role, s.id)):
            cal.sets.append({"id": int(r.id), "sha256": r.sha256, "provenance": r.provenance,
                             "n_samples": int(r.n_samples), "path": r.path, "role": r.role})
    return cal


def last_before(store: Store, cal: Calibration, mode: str | None = None) -> Calibration | None:
    """The latest calibration of ``cal``'s robot recorded before it (same mode if given)."""
    from sqlalchemy import and_, or_
    c = S.calibrations.c
    with store.read() as conn:
        q = _base_select().where(
            c.robot_id == _robot_id(store, conn, cal.robot),
            or_(c.stamp < cal.stamp, and_(c.stamp == cal.stamp, c.id < cal.id)))
        if mode is not None:
            q = q.where(c.mode == mode)
        row = conn.execute(q.order_by(c.stamp.desc(), c.id.desc()).limit(1)).first()
    return None if row is None else get(store, int(row.id))


def series(store: Store, robot: str, names: list[str] | None = None) -> dict:
    """Parameters over time of one robot: {name: {"kind": ..., "id": [...], "stamp": [...], "value":
    [...], "sigma": [...], "status": [...]}}, only parameters free in some calibration
    unless ``names`` are given."""
    from sqlalchemy import select
    c, p = S.calibrations.c, S.parameters.c
    out: dict[str, dict] = {}
    with store.read() as conn:
        rid = _robot_id(store, conn, robot)
        q = (select(p.name, p.kind, c.id, c.stamp, p.value, p.sigma, p.status)
             .join(S.calibrations, c.id == p.calibration_id).where(c.robot_id == rid))
        if names:
            q = q.where(p.name.in_(list(names)))
        else:
            q = q.where(p.status == "free")
        for r in conn.execute(q.order_by(p.name, c.stamp, c.id)):
            d = out.setdefault(r.name, {"kind": r.kind, "id": [], "stamp": [], "value": [],
                                        "sigma": [], "status": []})
            d["id"].append(int(r.id))
            d["stamp"].append(float(r.stamp))
            d["value"].append(float(r.value))
            d["sigma"].append(r.sigma)
            d["status"].append(r.status)
    return out
