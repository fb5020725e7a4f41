"""The /history page and its read-only API (Starlette's test client) over a real store."""

from __future__ import annotations

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from starlette.testclient import TestClient  # noqa: E402

from helpers_ui import robot  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.ui.server import create_app  # noqa: E402
from viscal.ui.session import Session  # noqa: E402


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """Two daily calibrations of 'unit-a' (noise-only repeats) in an SQLite store."""
    from viscal.calibrate.engine import Options, calibrate_set
    from viscal.history.record import SetInfo, record
    from viscal.history.store import open_store
    from viscal.sim.cli import simulate_set
    from viscal.sim.truth import as_built
    db = str(tmp_path_factory.mktemp("hist") / "h.sqlite")
    with open_store(db) as st:
        for k in (1, 2):
            nominal, _, cs = simulate_set("robonaut-a", 60, 0.002, 0, 1, k)
            res = calibrate_set(as_built(nominal, 0), cs, "daily", options=Options(folds=0))
            record(st, res, robot_id="unit-a", sets=[SetInfo.of_set(cs)])
    return db


@pytest.fixture()
def client(store):
    s = Session(robot(), load_robot("robonaut-a"))
    yield TestClient(create_app(s, history_db=store), base_url="http://127.0.0.1")
    s.close()


def test_page_and_api(client):
    r = client.get("/history")
    assert r.status_code == 200 and "Calibration history" in r.text
    assert client.get("/api/history/robots").json() == {"robots": ["unit-a"]}
    rows = client.get("/api/history/list?robot=unit-a").json()
    assert [c["id"] for c in rows] == [1, 2] and rows[0]["mode"] == "daily"
    ser = client.get("/api/history/series").json()["series"]  # the only robot
    assert ser["neck.yaw.theta"]["id"] == [1, 2]
    png = client.get("/api/history/plot.png?robot=unit-a&params=neck.*")
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    d = client.get("/api/history/diff?a=1&b=2").json()
    assert d["significant"] is False and len(d["parameters"]) == 10


def test_bad_requests_are_400(client, tmp_path):
    assert client.get("/api/history/list?robot=nope").status_code == 400
    assert "no calibration 9" in client.get("/api/history/diff?a=1&b=9").json()["error"]
    assert client.get("/api/history/diff?a=1&b=x;drop").status_code == 400
    assert client.get("/api/history/plot.png?params=nothing.*").status_code == 400
    s = Session(robot(), load_robot("robonaut-a"))
    try:
        missing = str(tmp_path / "none.sqlite")
        c = TestClient(create_app(s, history_db=missing), base_url="http://127.0.0.1")
        r = c.get("/api/history/robots")
        assert r.status_code == 400 and "no history store" in r.json()["error"]
    finally:
        s.close()
    assert not (tmp_path / "none.sqlite").exists()


def test_history_page_in_chromium(page, store):
    """The page in real headless Chromium: the table, the plot image and the diff of two
    ticked rows, without console errors."""
    pytest.importorskip("uvicorn")
    from helpers_ui import shot
    from viscal.ui.server import Server
    s = Session(robot(), load_robot("robonaut-a"))
    try:
        with Server(create_app(s, history_db=store)) as srv:
            page.goto(srv.url + "/history")
            page.wait_for_selector("#calibrations tbody tr >> nth=1")
            assert page.locator("#calibrations tbody tr").count() == 2
            page.wait_for_function("document.getElementById('plot').naturalWidth > 0")
            boxes = page.locator("#calibrations input[type=checkbox]")
            boxes.nth(0).check()
            boxes.nth(1).check()
            page.wait_for_selector("#verdict")
            assert "not significant" in page.inner_text("#verdict")
            assert page.locator("#diff tr").count() == 10
            shot(page, "history")
    finally:
        s.close()
    assert page.errors == []
