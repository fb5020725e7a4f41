"""Server unit tests (Starlette's test client, no browser): endpoints, the token on every
state-changing request, JSON-only POSTs, loopback Host checks, typed errors."""

from __future__ import annotations

import json
import urllib.request

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from starlette.testclient import TestClient  # noqa: E402

from helpers_ui import copy_set, robot  # noqa: E402
from viscal.cli import main  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.errors import ViscalError  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.ui.server import Server, check_bind, create_app  # noqa: E402
from viscal.ui.session import Session  # noqa: E402

TOKEN = "s3cret-token-123"
BASE = "http://127.0.0.1"


@pytest.fixture()
def session(tmp_path, visual_set):
    s = Session(robot(), load_robot("robonaut-a"), data=copy_set(visual_set, tmp_path))
    yield s
    s.close()


def client(session, token=None):
    return TestClient(create_app(session, token=token), base_url=BASE)


STATE_CHANGING = [
    ("/api/live/log", {}),
    ("/api/robot/move", {"sample": 2}),
    ("/api/set/1/valid", {"valid": False, "reason": "x"}),
    ("/api/set/1/remeasure", {}),
    ("/api/collect", {}),
    ("/api/calibrate", {"mode": "daily"}),
]


@pytest.mark.parametrize("url,body", STATE_CHANGING)
def test_state_changing_requests_need_the_token(session, url, body):
    c = client(session, TOKEN)
    before = read_set(session.data)
    q0 = session.driver.actual().copy()
    for headers in ({}, {"X-Viscal-Token": "wrong-token-000"}):
        r = c.post(url, json=body, headers=headers)
        assert r.status_code == 403, (url, r.text)
        assert "token" in r.json()["error"]
    assert not session.job.running
    after = read_set(session.data)
    assert len(after) == len(before) and np.array_equal(after.valid, before.valid)
    session.driver.sleep(5.0)
    assert np.allclose(session.driver.actual(), q0), "the robot moved without the token"


def test_token_accepted_and_reads_need_none(session):
    c = client(session, TOKEN)
    assert c.get("/api/state").json()["token_required"] is True
    assert c.get("/api/set").status_code == 200
    r = c.post("/api/set/1/valid", json={"valid": False, "reason": "blurred"},
               headers={"X-Viscal-Token": TOKEN})
    assert r.status_code == 200, r.text
    assert r.json()["valid"] is False
    cs = read_set(session.data)
    assert not cs.valid[1] and "blurred" in cs.reason[1]


def test_posts_must_be_json_and_host_loopback(session):
    c = client(session)
    r = c.post("/api/live/log", content=b"a=1", headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    r = c.post("/api/robot/move", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and "JSON" in r.json()["error"]
    evil = TestClient(create_app(session), base_url="http://evil.example")
    assert evil.get("/api/state").status_code == 400


def test_pages_static_and_state(session):
    c = client(session)
    for p in ("/live", "/summary", "/review"):
        r = c.get(p)
        assert r.status_code == 200 and "legend" in r.text and "viscal.js" in r.text
    assert c.get("/", follow_redirects=False).headers["location"] == "/live"
    assert c.get("/static/viscal.js").status_code == 200
    assert c.get("/static/..%2F..%2Fserver.py").status_code == 404
    st = c.get("/api/state").json()
    assert st["simulated"] and st["robot"] == "robonaut-a" and len(st["joint_names"]) == 9


def test_live_frame_is_a_jpeg_with_si_numbers(session):
    c = client(session)
    r = c.get("/api/live/frame.jpg")
    assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"
    info = json.loads(r.headers["X-Viscal-Info"])
    assert set(info["joints"]) == set(session.previous.joint_names)
    assert 0.1 < info["previous"][2] < 3.0  # metres in front of the camera
    import cv2
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    h, w = img.shape[:2]
    assert w > 2 * h  # the split view: two camera images side by side
    left, right = img[:, : w // 2], img[:, w // 2:]
    # blue prediction on the left only, green on the right only (BGR)
    blue = lambda a: ((a[..., 0] > 200) & (a[..., 1] < 140) & (a[..., 2] < 80)).sum()  # noqa: E731
    green = lambda a: ((a[..., 1] > 170) & (a[..., 0] < 100) & (a[..., 2] < 100)).sum()  # noqa: E731
    assert blue(left) > 50 and blue(right) < 10
    assert green(right) > 50 and green(left) < 10


def test_summary_sample_and_image(session):
    c = client(session)
    d = c.get("/api/set").json()
    assert d["n"] == 6 and d["n_valid"] == 5
    assert not d["samples"][0]["valid"] and d["samples"][0]["reason"]
    ok = [s for s in d["samples"] if s["valid"]]
    assert all(s["measured_px"] and s["previous_px"] for s in ok)
    errs = [s["error_previous"] for s in ok]
    assert d["mean_previous"] == pytest.approx(np.mean(errs))
    s = c.get("/api/set/2").json()
    assert s["index"] == 2 and s["error_previous"] > 0 and s["quality"]["n_points"] > 100
    assert c.get("/api/set/2/image.jpg").content[:2] == b"\xff\xd8"
    assert c.get("/api/set/99").status_code == 400
    assert "does not exist" in c.get("/api/set/99").json()["error"]
    assert c.get("/api/set/abc").status_code == 400


def test_log_mark_remeasure_calibrate(session):
    c = client(session)
    n0 = len(read_set(session.data))
    r = c.post("/api/live/log", json={})
    assert r.status_code == 200, r.text
    assert r.json()["index"] == n0 and len(read_set(session.data)) == n0 + 1
    r = c.post("/api/set/3/valid", json={"valid": "no"})
    assert r.status_code == 400
    r = c.post("/api/set/0/valid", json={"valid": True})  # no measurement there
    assert r.status_code == 400 and "re-measure" in r.json()["error"]
    r = c.post("/api/set/2/remeasure", json={})
    assert r.status_code == 200, r.text
    assert "re-measured" in r.json()["source"]  # after its "config i;" id
    r = c.post("/api/calibrate", json={"mode": "sideways"})
    assert r.status_code == 400
    assert session.model_version == 0


def test_robot_motion_is_checked(session):
    c = client(session)
    q = [9.0] * 9  # far outside the joint limits
    r = c.post("/api/robot/move", json={"q": q})
    assert r.status_code == 409 and "outside its limits" in r.json()["error"]
    r = c.post("/api/robot/move", json={"q": "up"})
    assert r.status_code == 400
    target = read_set(session.data).joints[3]
    r = c.post("/api/robot/move", json={"sample": 3})
    assert r.status_code == 200
    session.driver.sleep(30.0)
    assert np.allclose(session.driver.actual(), target, atol=1e-9)


def test_no_set_is_a_clear_conflict(tmp_path):
    s = Session(robot(), load_robot("robonaut-a"), data=None)
    try:
        c = client(s)
        r = c.post("/api/live/log", json={})
        assert r.status_code == 409 and "--data" in r.json()["error"]
        assert c.get("/api/set").json()["n"] == 0
    finally:
        s.close()


def test_binding_needs_a_token():
    check_bind("127.0.0.1", None)
    check_bind("::1", None)
    with pytest.raises(ViscalError, match="--token"):
        check_bind("0.0.0.0", None)
    with pytest.raises(ViscalError, match="8 characters"):
        check_bind("0.0.0.0", "short")
    check_bind("0.0.0.0", TOKEN)


def test_cli_refuses_non_loopback_without_token(capsys):
    assert main(["serve", "--host", "0.0.0.0", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--token" in err[0]
    assert main(["serve", "--live-scale", "7", "--port", "0"]) == 2


def test_real_server_on_a_free_loopback_port(session):
    with Server(create_app(session)) as srv:
        assert srv.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(srv.url + "/api/state", timeout=10) as r:
            assert json.load(r)["robot"] == "robonaut-a"
        # the live stream sends frames as server-sent events
        with urllib.request.urlopen(srv.url + "/api/live/stream", timeout=20) as r:
            assert r.headers["content-type"].startswith("text/event-stream")
            line = r.readline()
            assert line.startswith(b"data: ")
            info = json.loads(line[6:])
            assert info["frame"] == 1 and info["image"]
