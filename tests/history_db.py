"""Test databases for the history store: an SQLite file, or a fresh database on a real
PostgreSQL server -- the one ``$VISCAL_TEST_PG_URL`` names (CI's ``.ci/run`` starts it),
else a throw-away server on loopback started here from the local PostgreSQL binaries
(Debian's package); the PostgreSQL cases skip only when no server binary exists. The
fixtures ``pg_server`` and ``db`` are in tests/conftest.py (one server per session)."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import uuid

_server = {}


def pg_binaries() -> str | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return os.path.dirname(found[-1])
    initdb = shutil.which("initdb")
    return os.path.dirname(initdb) if initdb else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server() -> str:
    """Start a throw-away server on 127.0.0.1 (as user postgres when run as root); returns
    its URL. Stopped by :func:`stop_server`."""
    bindir = pg_binaries()
    d = tempfile.mkdtemp(prefix="viscal-pg-")
    port = _free_port()
    os.chmod(d, 0o755)
    cmd = (f"{bindir}/initdb -D {d}/db -A trust -U postgres >/dev/null && "
           f"{bindir}/pg_ctl -D {d}/db -o \"-k {d} -h 127.0.0.1 -p {port} -F\" -l {d}/log -w start >/dev/null")
    if os.geteuid() == 0:
        shutil.chown(d, "postgres")
        subprocess.run(["su", "postgres", "-s", "/bin/bash", "-c", cmd], check=True)
    else:
        subprocess.run(["bash", "-c", cmd], check=True)
    _server.update(dir=d, bindir=bindir)
    return f"postgresql://postgres@127.0.0.1:{port}/postgres"


def stop_server() -> None:
    if not _server:
        return
    d, bindir = _server["dir"], _server["bindir"]
    cmd = f"{bindir}/pg_ctl -D {d}/db -m immediate stop >/dev/null"
    if os.geteuid() == 0:
        subprocess.run(["su", "postgres", "-s", "/bin/bash", "-c", cmd], check=False)
    else:
        subprocess.run(["bash", "-c", cmd], check=False)
    shutil.rmtree(d, ignore_errors=True)
    _server.clear()


def fresh_database(server_url: str) -> str:
    """A new, empty database on the server; its URL."""
    import psycopg
    name = "viscal_" + uuid.uuid4().hex[:12]
    with psycopg.connect(server_url, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return server_url.rsplit("/", 1)[0] + "/" + name
