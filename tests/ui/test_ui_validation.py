"""The web API validates what it is sent (issue 12): strict booleans and integers, finite
numbers, body size and depth limits -- always a 4xx with a JSON error, never a 500, and
nothing moves or changes on a refused request."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from starlette.testclient import TestClient  # noqa: E402

from helpers_ui import copy_set, robot  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.ui.server import MAX_BODY, MAX_DEPTH, RequestError, create_app, parse_body  # noqa: E402
from viscal.ui.session import Session  # noqa: E402

JSON = {"Content-Type": "application/json"}


@pytest.fixture()
def session(tmp_path, visual_set):
    s = Session(robot(), load_robot("robonaut-a"), data=copy_set(visual_set, tmp_path))
    yield s
    s.close()


@pytest.fixture()
def client(session):
    return TestClient(create_app(session), base_url="http://127.0.0.1",
                      raise_server_exceptions=False)


def _unchanged(session, before, q0):
    after = read_set(session.data)
    assert len(after) == len(before) and np.array_equal(after.valid, before.valid)
    assert not session.job.running
    session.driver.sleep(5.0)
    assert np.allclose(session.driver.actual(), q0), "the robot moved on a refused request"


@pytest.mark.parametrize("url, raw, status, needle", [
    ("/api/collect", b'{"resume": "no"}', 400, "'resume' must be true or false"),
    ("/api/collect", b'{"resume": 0}', 400, "'resume'"),
    ("/api/robot/move", b'{"sample": true}', 400, "'sample' must be an integer"),
    ("/api/robot/move", b'{"sample": 2.0}', 400, "'sample' must be an integer"),
    ("/api/robot/move", b'{"sample": "2"}', 400, "'sample' must be an integer"),
    ("/api/robot/move", b'{"sample": Infinity}', 400, "finite"),
    ("/api/robot/move", b'{"sample": NaN}', 400, "finite"),
    ("/api/robot/move", b'{"sample": 1e400}', 400, "integer"),
    ("/api/robot/move", b'{"sample": 99999999999999999999999}', 400, "does not exist"),
    ("/api/robot/move", b'{"q": [0, 0, 0, 0, 0, 0, 0, 0, Infinity]}', 400, "finite"),
    ("/api/robot/move", b'{"q": [0, 0, 0, 0, 0, 0, 0, 0, 1e999]}', 400, "finite"),
    ("/api/robot/move", b'{"q": [0, 0, 0, 0, 0, 0, 0, 0, true]}', 400, "number"),
    ("/api/robot/move", b'{"q": {"neck.yaw": "0.1"}}', 400, "number"),
    ("/api/robot/move", b'{"q": [0], "sample": 1}', 400, "not both"),
    ("/api/set/1/valid", b'{"valid": "false"}', 400, "'valid' must be true or false"),
    ("/api/set/1/valid", b'{"valid": 0}', 400, "'valid'"),
    ("/api/set/1/valid", b'{"reason": "x"}', 400, "'valid'"),
    ("/api/set/1/valid", b'{"valid": false, "reason": ["x"]}', 400, "'reason' must be a string"),
    ("/api/set/x1/valid", b'{"valid": false}', 400, "integer"),
    ("/api/set/%EF%BC%91/valid", b'{"valid": false}', 400, "integer"),   # a full-width 1
    ("/api/calibrate", b'{"mode": ["daily"]}', 400, "'mode' must be a string"),
    ("/api/collect", b'[' * 100_000 + b']' * 100_000, 413, "exceeds"),
    ("/api/collect", b'{"a":' + b'[' * 30_000 + b']' * 30_000 + b'}', 400, "nested"),
    ("/api/collect", b'{"a": [[[[[[[[[[1]]]]]]]]]]}', 400, "nested"),
    ("/api/collect", b'\xff\xfe{}', 400, "JSON"),
    ("/api/collect", b'"resume"', 400, "object"),
])
def test_bad_bodies_are_4xx_and_change_nothing(session, client, url, raw, status, needle):
    before = read_set(session.data)
    q0 = session.driver.actual().copy()
    r = client.post(url, content=raw, headers=JSON)
    assert r.status_code == status, (url, raw[:40], r.status_code, r.text[:200])
    assert needle in r.json()["error"], r.json()
    _unchanged(session, before, q0)


def test_declared_size_is_refused_before_reading(client):
    r = client.post("/api/collect", content=b"{}",
                    headers={**JSON, "Content-Length": str(MAX_BODY + 1)})
    assert r.status_code in (400, 413)  # the client may refuse a lying length itself


def test_static_names_that_are_never_files(client):
    for name in ("%00", "a%00b.js", ".hidden", "%2e%2e%2fserver.py", "viscal.js%00",
                 "x" * 300, "%C0%AE%C0%AE"):
        r = client.get(f"/static/{name}")
        assert r.status_code == 404, (name, r.status_code)
    assert client.get("/static/viscal.js").status_code == 200


def test_good_requests_still_work(session, client):
    r = client.post("/api/set/1/valid", json={"valid": False, "reason": "blurred"})
    assert r.status_code == 200 and r.json()["valid"] is False
    r = client.post("/api/robot/move", json={"sample": 3})
    assert r.status_code == 200, r.text
    r = client.post("/api/robot/move", json={"q": [0.1, -0.2, 0.3, -0.4, 0.0, 0.1, 0.0, 0.0, 0.0]})
    assert r.status_code in (200, 409), r.text     # 409: out of view or limits, a real check


_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                     lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c,
                                                                          max_size=3),
                     max_leaves=12)


@given(st.dictionaries(st.sampled_from(["q", "sample", "resume", "valid", "reason", "mode", "x"]),
                       _json, max_size=3))
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_no_body_makes_a_500(client, body):
    """Arbitrary JSON objects to every endpoint that reads its body: never a server error.
    (Bodies that would start a collection or a calibration are kept off: they are valid.)"""
    import json as _json_mod
    raw = _json_mod.dumps(body).encode()
    for url in ("/api/robot/move", "/api/set/1/valid"):
        r = client.post(url, content=raw, headers=JSON)
        assert r.status_code < 500, (url, raw, r.text)


def test_parse_body_limits():
    assert parse_body(b"") == {}
    assert parse_body(b'{"a": [1, 2.5]}') == {"a": [1, 2.5]}
    deep = b'{"a":' + b"[" * (MAX_DEPTH - 1) + b"]" * (MAX_DEPTH - 1) + b"}"
    assert parse_body(deep)
    for raw in (b'{"a":' + b"[" * MAX_DEPTH + b"]" * MAX_DEPTH + b"}", b'{"a": -Infinity}',
                b"[]", b"{", b" " * (MAX_BODY + 1)):
        with pytest.raises(RequestError):
            parse_body(raw)
