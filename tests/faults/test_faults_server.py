"""Faults of `viscal serve` (issue 26), against the real command (uvicorn) over raw
sockets: a POST announcing Content-Length 1000 that sends 7 bytes and closes printed
"ERROR: Exception in ASGI application" with a ClientDisconnect traceback; a 100 KB
`?robot=` was echoed back whole. The server must stay up and print no traceback."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from faultcheck import VISCAL  # noqa: E402


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """(base URL, process) of `viscal serve` on a free loopback port with a history store;
    yields, then stops it and returns its stderr through the process' attribute."""
    from viscal.cli import main
    d = tmp_path_factory.mktemp("faults-serve")
    assert main(["simulate", "-n", "30", "--noise", "0.002", "-o", str(d / "s.csv")]) == 0
    assert main(["calibrate", str(d / "s.csv"), "--robot", "robonaut-a", "--mode", "full",
                 "--robot-id", "unit-a", "--db", str(d / "h.sqlite")]) == 0
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([VISCAL, "serve", "--robot", "sim:robonaut-a", "--port", "0",
                             "--db", str(d / "h.sqlite")], stdout=subprocess.PIPE,
                            stderr=open(d / "stderr.txt", "w"), text=True, env=env)
    line = ""
    deadline = time.monotonic() + 120
    while "http://" not in line and time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], 1.0)
        if ready:
            line = proc.stdout.readline()
    if "http://" not in line:
        proc.kill()
        pytest.fail(f"viscal serve did not start: {(d / 'stderr.txt').read_text()[-2000:]}")
    base = line.split("http://", 1)[1].split("/", 1)[0]
    host, port = base.rsplit(":", 1)
    proc.address = (host, int(port))
    proc.stderr_path = d / "stderr.txt"
    yield proc
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _get(proc, path: str, timeout: float = 30):
    host, port = proc.address
    try:
        with urllib.request.urlopen(f"http://{host}:{port}{path}", timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def _stderr(proc) -> str:
    return proc.stderr_path.read_text()


def test_a_client_that_goes_away_mid_body_leaves_no_traceback(server):
    host, port = server.address
    for _ in range(3):
        with socket.create_connection((host, port), timeout=10) as s:
            s.sendall(b"POST /api/live/log HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      b"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n"
                      b'{"a": 1')
        time.sleep(0.3)
    status, body = _get(server, "/api/state")
    assert status == 200 and "joint_names" in json.loads(body)
    time.sleep(0.5)
    err = _stderr(server)
    assert "Traceback" not in err and "Exception in ASGI" not in err, err[-3000:]
    assert server.poll() is None


def test_a_100k_robot_value_is_not_echoed(server):
    status, body = _get(server, "/api/history/list?robot=" + "x" * 100_000)
    assert 400 <= status < 500
    assert len(body) < 2000 and b"x" * 400 not in body
    status, body = _get(server, "/api/history/list?robot=unit-a")
    assert status == 200 and len(json.loads(body)) == 1
    err = _stderr(server)
    assert "Traceback" not in err, err[-3000:]
    assert server.poll() is None
