"""Suite-wide settings: no test may write into the user's real data directory, so the
calibration history's default store points into a temporary folder for the whole run
(subprocesses inherit it)."""

import os
import shutil
import tempfile

import pytest

_HISTORY_TMP = None


def pytest_configure(config):
    global _HISTORY_TMP
    _HISTORY_TMP = tempfile.mkdtemp(prefix="viscal-history-tests-")
    os.environ["VISCAL_HISTORY_DB"] = os.path.join(_HISTORY_TMP, "history.sqlite")


def pytest_unconfigure(config):
    if _HISTORY_TMP:
        shutil.rmtree(_HISTORY_TMP, ignore_errors=True)


# ----- the history store's databases (tests/history_db.py), defined once for the session
@pytest.fixture(scope="session")
def pg_server():
    """The URL of a real PostgreSQL server: $VISCAL_TEST_PG_URL (CI), else one started here
    from the local binaries and stopped after the session; skips only without binaries."""
    from history_db import pg_binaries, start_server, stop_server
    url = os.environ.get("VISCAL_TEST_PG_URL")
    if url:
        yield url
        return
    if pg_binaries() is None:
        pytest.skip("no PostgreSQL server binary here (CI's .ci/run installs Debian's)")
    pytest.importorskip("psycopg")
    url = start_server()
    try:
        yield url
    finally:
        stop_server()


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request, tmp_path):
    """A --db value of an empty history store of each kind."""
    from history_db import fresh_database
    if request.param == "sqlite":
        return str(tmp_path / "h.sqlite")
    return fresh_database(request.getfixturevalue("pg_server"))
