"""The history store: one database (SQLite file or PostgreSQL server) through SQLAlchemy
Core, with its schema version checked before anything is written.

* ``open_store(target)`` -- ``target`` is a file path (SQLite), a ``sqlite:///`` or
  ``postgresql://`` URL, or None for the default: ``$VISCAL_HISTORY_DB`` or
  ``$XDG_DATA_HOME/viscal/history.sqlite`` (``~/.local/share/viscal/history.sqlite``).
* A store of a newer schema than this viscal knows, a file that is not a database, a
  damaged one (SQLite's ``quick_check`` runs before use), a device, FIFO or folder, a
  folder SQLite cannot write its journal into, a server that cannot be reached:
  :class:`StoreError` (exit 2), nothing written. Reading (``create=False``) creates
  nothing: a missing or empty file, or an empty database, is refused as it is.
* Every recording is one transaction; on SQLite it takes the write lock at its start
  (``BEGIN IMMEDIATE``) and waits up to ``busy_timeout`` s for other writers, with the
  journal in WAL mode (readers never block writers). A process killed mid-recording
  leaves the calibration whole or absent: that is the database's atomic commit.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

from viscal.errors import DataError

ENV = "VISCAL_HISTORY_DB"
BUSY_TIMEOUT = 60.0  # s a writer waits for another's lock


class StoreError(DataError):
    """The history store cannot be used (newer schema, not a database, unreachable,
    unknown robot or calibration)."""


def default_location() -> str:
    """Where the history is kept when no ``--db`` is given."""
    env = os.environ.get(ENV)
    if env:
        return env
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return os.path.join(base, "viscal", "history.sqlite")


def _url(target: str) -> tuple[str, str, str | None]:
    """(SQLAlchemy URL, display name, SQLite file or None) of a --db value."""
    if target.startswith(("postgresql://", "postgres://")):
        rest = target.split("://", 1)[1]
        return "postgresql+psycopg://" + rest, _hide_password(target), None
    if target.startswith("postgresql+"):
        return target, _hide_password(target), None
    if target.startswith("sqlite:///"):
        path = target[len("sqlite:///"):]
        if not path.strip():
            raise StoreError("a sqlite:/// URL needs a file after it (sqlite:///PATH, "
                             "sqlite:////absolute/PATH)", path=target)
        return target, path, path
    if "://" in target:
        raise StoreError(f"unknown database URL scheme (use a file path, sqlite:/// or "
                         f"postgresql://): {target.split('://')[0]}://", path=_hide_password(target))
    return "sqlite:///" + os.path.abspath(target), target, os.path.abspath(target)


def _hide_password(url: str) -> str:
    head, sep, rest = url.partition("://")
    if "@" in rest.split("/")[0]:
        cred, host = rest.split("@", 1)
        user = cred.split(":")[0]
        return f"{head}{sep}{user}:***@{host}" if ":" in cred else url
    return url


def utc_now() -> tuple[str, float]:
    now = datetime.now(timezone.utc)
    return now.isoformat(timespec="microseconds"), now.timestamp()


class Store:
    """An open history store (use :func:`open_store`)."""

    def __init__(self, engine, where: str, sqlite_file: str | None):
        self.engine = engine
        self.where = where
        self.sqlite_file = sqlite_file

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    def error(self, message: str) -> StoreError:
        return StoreError(message, path=self.where)

    def read(self):
        """A connection in a read transaction (``with store.read() as conn``)."""
        try:
            conn = self.engine.connect()
        except Exception as exc:
            raise _translate(self.where, exc) from None
        return _Txn(self, conn)

    def write(self):
        """A connection in one write transaction, committed on success (``with store.write()
        as conn``); on SQLite the write lock is taken at its start."""
        eng = self.engine
        if self.dialect == "sqlite":
            eng = eng.execution_options(sqlite_immediate=True)
        return _Txn(self, eng.begin())

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Txn:
    """A connection context that turns database errors into :class:`StoreError`."""

    def __init__(self, store: Store, ctx):
        self.store, self.ctx = store, ctx

    def __enter__(self):
        try:
            return self.ctx.__enter__()
        except Exception as exc:
            raise _translate(self.store.where, exc) from None

    def __exit__(self, et, ev, tb):
        from sqlalchemy.exc import SQLAlchemyError
        try:
            out = self.ctx.__exit__(et, ev, tb)
        except SQLAlchemyError as exc:
            raise _translate(self.store.where, exc) from None
        if isinstance(ev, SQLAlchemyError):
            raise _translate(self.store.where, ev) from None
        return out


def _translate(where: str, exc: Exception) -> Exception:
    import sqlite3

    from sqlalchemy.exc import SQLAlchemyError
    if isinstance(exc, StoreError) or not isinstance(exc, (SQLAlchemyError, sqlite3.Error)):
        return exc
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip().splitlines()[0] if str(orig).strip() else type(orig).__name__
    if "not a database" in text or "malformed" in text:
        text = f"not a viscal history store (or a corrupt one): {text}"
    return StoreError(text, path=where)


def _engine(url: str, sqlite_file: str | None):
    try:
        from sqlalchemy import create_engine, event
        from sqlalchemy.pool import NullPool
    except ImportError:
        raise StoreError("the calibration history needs SQLAlchemy (pip install "
                         "'SQLAlchemy>=2.0'), or calibrate with --no-record",
                         path=sqlite_file or _hide_password(url)) from None

    if sqlite_file is None:
        try:
            return create_engine(url, poolclass=NullPool, connect_args={"connect_timeout": 10})
        except ImportError:
            raise StoreError("a PostgreSQL store needs psycopg: pip install 'viscal[history-pg]'",
                             path=_hide_password(url)) from None
    eng = create_engine(url, poolclass=NullPool, connect_args={"timeout": BUSY_TIMEOUT})

    @event.listens_for(eng, "connect")
    def _connect(dbapi_conn, record):
        dbapi_conn.isolation_level = None  # transactions are begun below, not by the driver
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT * 1000)}")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.execute("PRAGMA synchronous = FULL")  # a commit survives a power cut
        cur.close()

    @event.listens_for(eng, "begin")
    def _begin(conn):
        immediate = conn.get_execution_options().get("sqlite_immediate")
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return eng


def open_store(target: str | None = None, *, create: bool = True) -> Store:
    """Open (and create or migrate) the store at ``target`` (see the module's docstring).
    ``create=False``: a missing SQLite file is a StoreError instead of a new store."""
    from viscal.history import schema

    if target is None:
        target = default_location()
    if not str(target).strip():
        raise StoreError("--db is empty: give a file path or URL (or leave --db out for the "
                         f"default store, {default_location()})")
    url, where, sqlite_file = _url(str(target))
    if sqlite_file is not None:
        _check_sqlite_file(Path(sqlite_file), where, create)
    store = Store(_engine(url, sqlite_file), where, sqlite_file)
    try:
        if sqlite_file is not None and _nonempty(sqlite_file):
            _check_integrity(store)
        _migrate(store, schema, create)
    except BaseException:
        store.close()
        raise
    return store


def probe(target: str | None = None) -> None:
    """The checks :func:`open_store` makes before it writes, without creating anything: a
    recording command runs them before its work so that a bad ``--db`` fails first."""
    if target is None:
        target = default_location()
    if not str(target).strip():
        raise StoreError("--db is empty: give a file path or URL (or leave --db out for the "
                         f"default store, {default_location()})")
    url, where, sqlite_file = _url(str(target))
    if sqlite_file is None:
        return
    p = Path(sqlite_file)
    from viscal.fileio import kind_of
    if kind_of(p) is None and not p.exists():
        folder = next((f for f in p.parents if f.exists()), Path("."))
        if not os.access(folder, os.W_OK | os.X_OK):
            raise StoreError(f"cannot create the store: its folder {str(folder)!r} is not "
                             "writable", path=where)
        return
    _check_sqlite_file(p, where, True)
    if p.stat().st_size:
        store = Store(_engine(url, sqlite_file), where, sqlite_file)
        try:
            _check_integrity(store)
        finally:
            store.close()


def _check_sqlite_file(p: Path, where: str, create: bool) -> None:
    """Before SQLite opens ``p``: not a folder, device or FIFO (SQLite would put a journal
    beside it), a folder it can write its journal into, an SQLite header; reading
    (``create=False``) needs an existing, non-empty file. StoreError, nothing written."""
    from viscal.fileio import kind_of

    kind = kind_of(p)
    if kind is not None:
        raise StoreError(f"is {kind}, not a history store (nothing was changed)", path=where)
    folder = p.parent
    if not p.exists():
        if not create:
            raise StoreError("no history store here (nothing recorded yet?)", path=where)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot create its folder: {exc.strerror}", path=where) from None
    elif not p.stat().st_size:
        if not create:  # reading creates nothing: an empty file stays empty
            raise StoreError("an empty file, not a history store (nothing recorded yet?); "
                             "nothing was changed", path=where)
    elif _header(p) != b"SQLite format 3\x00":
        raise StoreError("not a viscal history store (not an SQLite database); nothing "
                         "was changed", path=where)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise StoreError(f"its folder {str(folder) or '.'!r} is not writable (SQLite keeps "
                         "its journal beside the store)", path=where)
    if p.exists() and not os.access(p, os.R_OK | os.W_OK):
        raise StoreError("the store file is not readable and writable by this user",
                         path=where)


def _check_integrity(store: Store) -> None:
    """SQLite's ``PRAGMA quick_check`` (every b-tree page, read only) before the store is
    used: a damaged store is refused (StoreError, exit 2) and left untouched, rather than
    read partly or written into."""
    try:
        raw = store.engine.raw_connection()
    except Exception as exc:
        raise _translate(store.where, exc) from None
    try:
        try:
            rows = raw.driver_connection.execute("PRAGMA quick_check(3)").fetchall()
        except Exception as exc:
            raise _translate(store.where, exc) from None
    finally:
        raw.close()
    found = [line.strip() for r in rows for line in str(r[0]).splitlines()
             if line.strip() and not line.startswith("***")]
    if found != ["ok"]:
        raise store.error(f"the store is damaged (SQLite quick_check: {'; '.join(found[:2])}); "
                          "nothing was changed: restore it from a backup")


def _nonempty(path: str) -> bool:
    try:
        return os.path.getsize(path) > 0
    except OSError:
        return False


def _header(p: Path) -> bytes:
    try:
        with open(p, "rb") as fh:
            return fh.read(16)
    except OSError as exc:
        raise StoreError(f"cannot read: {exc.strerror}", path=str(p)) from None


def _version(conn) -> int | None:
    """The store's schema version, None for an empty database; a database with tables but
    no schema_version table is not ours."""
    from sqlalchemy import inspect, select, func

    from viscal.history.schema import schema_version
    names = set(inspect(conn).get_table_names())
    if "schema_version" not in names:
        if names:
            raise StoreError(f"a database that is not a viscal history store (tables: "
                             f"{', '.join(sorted(names)[:5])}); nothing was changed")
        return None
    return conn.execute(select(func.max(schema_version.c.version))).scalar()


def _migrate(store: Store, schema, create: bool = True) -> None:
    """Check the version read-only first; apply the missing migrations in one write
    transaction each (concurrent openers: the second finds them applied). ``create=False``
    (a reader): an empty database is refused, not given a schema."""
    with store.read() as conn:
        try:
            v = _version(conn)
        except StoreError as exc:
            raise store.error(exc.detail) from None
    if v is None and not create:
        raise store.error("an empty database, not a history store (nothing recorded yet?); "
                          "nothing was changed")
    if v is not None and v > schema.SCHEMA_VERSION:
        raise store.error(f"the store has schema version {v}, newer than this viscal's "
                          f"{schema.SCHEMA_VERSION}: upgrade viscal to use it (nothing was "
                          "changed)")
    if v == schema.SCHEMA_VERSION:
        return
    if store.dialect == "sqlite":
        raw = store.engine.raw_connection()  # outside a transaction; persistent in the file
        try:
            raw.driver_connection.execute("PRAGMA journal_mode = WAL")
        except Exception as exc:
            raise _translate(store.where, exc) from None
        finally:
            raw.close()
    if store.dialect == "postgresql":
        _migrate_pg(store, schema)
        return
    with store.write() as conn:
        _apply(conn, schema)


def _migrate_pg(store: Store, schema) -> None:
    """On PostgreSQL, concurrent first openers are serialised by an advisory lock."""
    from sqlalchemy import text
    with store.write() as conn:
        conn.execute(text("SELECT pg_advisory_xact_lock(7431025)"))
        _apply(conn, schema)


def _apply(conn, schema) -> None:
    from sqlalchemy import insert
    v = _version(conn) or 0  # again, inside the lock: another process may have migrated
    for k in range(v, schema.SCHEMA_VERSION):
        schema.MIGRATIONS[k](conn)
        conn.execute(insert(schema.schema_version).values(version=k + 1, applied=utc_now()[0]))
