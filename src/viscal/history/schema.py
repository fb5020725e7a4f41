"""The history store's schema (one definition for SQLite and PostgreSQL) and its migrations.

Tables (SI units throughout; times are UTC, ISO 8601 text and seconds since the epoch):

* ``schema_version`` -- one row per migration applied; the store's version is the largest.
* ``robots`` -- a robot id (``--robot-id``, default the model's name), once.
* ``sets`` -- a calibration set, registered by the SHA-256 of its file's bytes, once,
  with its provenance (collect / observe / ingest / import / simulate / unknown, from the
  set's metadata), its number of samples and the metadata itself.
* ``calibrations`` -- one calibration: robot, time, mode, free parameters, tool version,
  errors (training, held-out, predicted held-out; m), noise, and the calibrated model
  (the model file's data as JSON) (so that the comparison can evaluate it anywhere in the workspace).
* ``calibration_sets`` -- which sets a calibration used, as training or test data.
* ``parameters`` -- every parameter of a calibration: value, sigma (NULL when not
  estimated), status (free / tied / held / fixed), kind, group.
* ``covariances`` -- the posterior covariance of the free parameters (names and the
  row-major matrix, as JSON: exact for IEEE doubles).

A migration is a function of a connection that takes the store from version k-1 to k;
:data:`MIGRATIONS` lists them in order and :data:`SCHEMA_VERSION` is their count.
"""

from __future__ import annotations

from sqlalchemy import (BigInteger, Column, Float, ForeignKey, Index, Integer, MetaData,
                        String, Table, Text)

metadata = MetaData()
# integer keys: BIGINT on PostgreSQL, INTEGER (the rowid alias) on SQLite
Key = BigInteger().with_variant(Integer(), "sqlite")

schema_version = Table(
    "schema_version", metadata,
    Column("version", Integer, primary_key=True, autoincrement=False),
    Column("applied", String(40), nullable=False),
)

robots = Table(
    "robots", metadata,
    Column("id", Key, primary_key=True, autoincrement=True),
    Column("name", String(200), nullable=False, unique=True),
    Column("created", String(40), nullable=False),
)

sets = Table(
    "sets", metadata,
    Column("id", Key, primary_key=True, autoincrement=True),
    Column("sha256", String(64), nullable=False, unique=True),
    Column("provenance", String(20), nullable=False),
    Column("n_samples", Integer, nullable=False),
    Column("path", Text, nullable=True),       # where it was first seen (informative)
    Column("meta", Text, nullable=False),      # JSON of the set's '#' metadata
    Column("created", String(40), nullable=False),
)

calibrations = Table(
    "calibrations", metadata,
    Column("id", Key, primary_key=True, autoincrement=True),
    Column("robot_id", Key, ForeignKey("robots.id"), nullable=False),
    Column("created", String(40), nullable=False),       # ISO 8601 UTC
    Column("stamp", Float, nullable=False),              # s since the epoch (ordering)
    Column("mode", String(20), nullable=False),
    Column("free", Text, nullable=False),                # JSON list of the free names
    Column("tool_version", String(40), nullable=False),
    Column("model_name", String(200), nullable=False),
    Column("n_train", Integer, nullable=False),
    Column("train_mean", Float), Column("train_rms", Float),
    Column("test_mean", Float), Column("test_rms", Float),
    Column("predicted_mean", Float), Column("predicted_rms", Float),
    Column("noise", Float),
    Column("errors", Text, nullable=False),              # JSON: the full error statistics
    Column("model", Text, nullable=False),               # the calibrated model (model file as JSON)
    Index("calibrations_robot_stamp", "robot_id", "stamp"),
)

calibration_sets = Table(
    "calibration_sets", metadata,
    Column("calibration_id", Key, ForeignKey("calibrations.id"), primary_key=True),
    Column("set_id", Key, ForeignKey("sets.id"), primary_key=True),
    Column("role", String(10), primary_key=True),        # train / test
)

parameters = Table(
    "parameters", metadata,
    Column("calibration_id", Key, ForeignKey("calibrations.id"), primary_key=True),
    Column("name", String(200), primary_key=True),
    Column("idx", Integer, nullable=False),             # position in the model
    Column("value", Float, nullable=False),
    Column("sigma", Float, nullable=True),
    Column("status", String(10), nullable=False),
    Column("kind", String(20), nullable=False),
    Column("grp", String(40), nullable=False),
    Index("parameters_name", "name", "calibration_id"),
)

covariances = Table(
    "covariances", metadata,
    Column("calibration_id", Key, ForeignKey("calibrations.id"), primary_key=True),
    Column("names", Text, nullable=False),   # JSON list of F names
    Column("matrix", Text, nullable=False),  # JSON list of F*F values, row-major
)

def _v1(conn) -> None:
    """The first schema: every table above. (A later migration alters tables with its own
    statements; when one does, this function must keep creating version 1's tables.)"""
    metadata.create_all(conn)


MIGRATIONS = [_v1]
SCHEMA_VERSION = len(MIGRATIONS)


MAX_ROBOT_ID = 200  # characters


def check_robot_id(robot_id, where: str | None = None) -> str:
    """A robot id is a non-empty name on one line, at most :data:`MAX_ROBOT_ID` characters
    (a line break would split every table that lists it); StoreError otherwise."""
    from viscal.history.store import StoreError
    text = "" if robot_id is None else str(robot_id)
    if not text.strip():
        raise StoreError("the robot id (--robot-id) is empty", path=where)
    bad = next((ch for ch in text if ord(ch) < 32 or ord(ch) == 127), None)
    if bad is not None:
        raise StoreError(f"the robot id (--robot-id) {text!r} holds a control character "
                         f"({bad!r}): one line of printable text", path=where)
    if len(text) > MAX_ROBOT_ID:
        raise StoreError(f"the robot id (--robot-id) is {len(text)} characters long, more "
                         f"than {MAX_ROBOT_ID}", path=where)
    return text
