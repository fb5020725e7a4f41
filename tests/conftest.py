"""Suite-wide settings: no test may write into the user's real data directory, so the
calibration history's default store points into a temporary folder for the whole run
(subprocesses inherit it)."""

import os
import shutil
import tempfile

_HISTORY_TMP = None


def pytest_configure(config):
    global _HISTORY_TMP
    _HISTORY_TMP = tempfile.mkdtemp(prefix="viscal-history-tests-")
    os.environ["VISCAL_HISTORY_DB"] = os.path.join(_HISTORY_TMP, "history.sqlite")


def pytest_unconfigure(config):
    if _HISTORY_TMP:
        shutil.rmtree(_HISTORY_TMP, ignore_errors=True)
