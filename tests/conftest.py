"""Suite-wide settings.

* No test may write into the user's real data directory: the calibration history's default
  store points into a temporary folder of each test process (the xdist controller and every
  worker have their own, so parallel tests never share a store; subprocesses inherit it).
* Hypothesis profiles: ``dev`` (the default) draws new examples every run; ``ci``
  (``HYPOTHESIS_PROFILE=ci``, set by .ci/run) is derandomized -- the same examples on every
  run, from each test's own digest -- with no example database. Both print the failing
  example's reproduction blob and have no deadline and no too-slow health check: those
  measure wall time, which on a shared machine is the scheduler's, not the code's (a
  counterexample found once is kept as an explicit ``@example``).
* pytest-randomly shuffles the order and reseeds ``random`` and ``numpy.random`` before each
  test from ``--randomly-seed`` (printed in the header: rerun a failing order with it).
  Hypothesis keeps its own seeding (above); the tests' own generators are seeded explicitly.
* ``dds_domain``: a DDS domain id of the test's own for the ROS 2 tests, different between
  the suite's parallel workers.
"""

import os
import random
import shutil
import tempfile
import time

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("dev", deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("ci", parent=settings.get_profile("dev"), derandomize=True,
                          database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

_HISTORY_TMP = None


def _worker() -> tuple[int, int]:
    """(index, count) of this xdist worker; (0, 1) without xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    index = int(name[2:]) if name[2:].isdigit() else 0
    return index, max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1))


def pytest_configure(config):
    global _HISTORY_TMP
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    _HISTORY_TMP = tempfile.mkdtemp(prefix=f"viscal-history-tests-{worker}-")
    os.environ["VISCAL_HISTORY_DB"] = os.path.join(_HISTORY_TMP, "history.sqlite")


def pytest_unconfigure(config):
    if _HISTORY_TMP:
        shutil.rmtree(_HISTORY_TMP, ignore_errors=True)


@pytest.fixture
def dds_domain() -> str:
    """A ROS_DOMAIN_ID (1-200) for one test: random (other users of the machine), and in a
    residue class of this worker's index (the suite's other workers never draw it)."""
    index, count = _worker()
    draw = random.Random(os.getpid() * 7919 + time.time_ns()).randrange(200 // count)
    return str(1 + index + count * draw)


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
