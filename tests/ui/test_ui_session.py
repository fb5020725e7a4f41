"""Session and server fixes: one lock around every touch of the set, the cache changed only
after a successful write, a generator per render, unique backups, real robots without depth,
a busy port, the frame-rate flag, URLs of IPv6 hosts, the summary's projections."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import urllib.request

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from starlette.testclient import TestClient  # noqa: E402

import viscal.ui.session as session_mod  # noqa: E402
from helpers_ui import copy_set, robot  # noqa: E402
from viscal.capture.driver import Frame, RobotDriver  # noqa: E402
from viscal.cli import main  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.errors import DataError, ViscalError  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.ui.server import Server, create_app, http_url  # noqa: E402
from viscal.ui.session import Session, _backup  # noqa: E402
from viscal.vision.camera import PinholeCamera  # noqa: E402

BASE = "http://127.0.0.1"


@pytest.fixture()
def session(tmp_path, visual_set):
    s = Session(robot(), load_robot("robonaut-a"), data=copy_set(visual_set, tmp_path))
    yield s
    s.close()


def client(session):
    return TestClient(create_app(session), base_url=BASE)


def held_elsewhere(lock) -> bool:
    """True when another thread holds ``lock`` (probed from a fresh thread, no waiting)."""
    got = []

    def probe():
        ok = lock.acquire(blocking=False)
        if ok:
            lock.release()
        got.append(ok)
    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return not got[0]


class ProbeJob:
    """A job that is never running and records whether the session lock was held each
    time someone asked."""

    def __init__(self, lock):
        self.lock, self.seen = lock, []

    @property
    def running(self) -> bool:
        self.seen.append(held_elsewhere(self.lock))
        return False

    def as_dict(self) -> dict:
        return {"running": False}


# ----- 1. one lock around check + read + write + append ----------------------------------
OPERATIONS = {
    "set_valid": lambda s: s.set_valid(2, False, "probe"),
    "log_sample": lambda s: s.log_sample(),
    "remeasure": lambda s: s.remeasure(2),
    "move": lambda s: s.move(list(s.driver.actual())),
    "calibrate": lambda s: s.calibrate("daily"),
}


@pytest.mark.parametrize("op", sorted(OPERATIONS))
def test_collection_check_is_made_under_the_session_lock(session, op):
    probe = ProbeJob(session.lock)
    session.job = probe
    OPERATIONS[op](session)
    assert probe.seen and all(probe.seen), f"{op} checked for a collection without the lock"


def test_set_valid_reads_and_rewrites_under_the_session_lock(session, monkeypatch):
    seen = {"read": [], "write": []}
    real_read, real_write = session.read, session_mod.write_set

    def read():
        seen["read"].append(held_elsewhere(session.lock))
        return real_read()

    def write(path, cs):
        seen["write"].append(held_elsewhere(session.lock))
        real_write(path, cs)
    monkeypatch.setattr(session, "read", read)
    monkeypatch.setattr(session_mod, "write_set", write)
    session.set_valid(3, False, "blurred")
    assert seen["read"] and all(seen["read"])
    assert seen["write"] == [True]
    assert not read_set(session.data).valid[3]


# ----- 2. the cache changes only after the write succeeded ---------------------------------
def test_failed_rewrite_leaves_the_pages_showing_the_file(session, monkeypatch):
    assert session.summary()["samples"][1]["valid"]

    def fail(path, cs):
        raise DataError("cannot write: disk full", path=path)
    monkeypatch.setattr(session_mod, "write_set", fail)
    with pytest.raises(DataError, match="disk full"):
        session.set_valid(1, False, "blurred")
    assert session.read().valid[1] and session.read().reason[1] == ""
    assert session.sample(1)["valid"] and session.summary()["samples"][1]["valid"]
    assert read_set(session.data).valid[1]


# ----- 3. a generator per render -------------------------------------------------------------
def test_every_render_gets_its_own_generator(session, monkeypatch):
    import viscal.sim.scene as scene

    real, rngs = scene.render_depth, []

    def spy(sc, cam, rng, noise):
        rngs.append(rng)
        return real(sc, cam, rng, noise)
    monkeypatch.setattr(scene, "render_depth", spy)
    session.live_frame()
    session.live_frame()
    session.sample_image(2)
    session._detect_once()
    assert len(rngs) == 4
    assert all(isinstance(r, np.random.Generator) for r in rngs)
    assert len({id(r) for r in rngs}) == 4, "a numpy Generator is shared between renders"


# ----- 5. unique backups, and starting a collection off the event loop ----------------------
def test_backups_in_the_same_second_do_not_overwrite_each_other(tmp_path, monkeypatch):
    monkeypatch.setattr(session_mod.time, "strftime", lambda fmt, *a: "20240101-000000")
    path = tmp_path / "set.csv"
    path.write_text("first")
    b1 = _backup(str(path))
    path.write_text("second")
    b2 = _backup(str(path))
    assert b1 != b2 and not path.exists()
    for b, text in ((b1, "first"), (b2, "second")):
        name = b.rsplit("/", 1)[-1]
        assert name.startswith("set.csv.20240101-000000.") and name.endswith(".bak")
        assert open(b).read() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [b1.rsplit("/", 1)[-1], b2.rsplit("/", 1)[-1]])


def test_collect_request_runs_off_the_event_loop(session, monkeypatch):
    where = []

    def start(resume=False):
        try:
            asyncio.get_running_loop()
            where.append("event loop")
        except RuntimeError:
            where.append("worker thread")
        return {"running": True}
    monkeypatch.setattr(session, "start_collection", start)
    r = client(session).post("/api/collect", json={})
    assert r.status_code == 200, r.text
    assert where == ["worker thread"]


# ----- 6. a real robot whose frames have no depth ----------------------------------------------
class NoDepthRobot(RobotDriver):
    """A real-robot-like driver (no simulator scene) whose frames carry no depth map."""

    def __init__(self, sim):
        self._sim = sim
        self.joint_names, self.limits = sim.joint_names, sim.limits
        self.max_speed, self.camera = sim.max_speed, sim.camera

    def read_joints(self):
        return self._sim.read_joints()

    def _move(self, q, speed):
        self._sim.command(q, speed)

    def wait_settled(self, timeout: float = 30.0) -> None:
        self._sim.wait_settled(timeout)

    def grab_frame(self) -> Frame:
        return Frame(stamp=self._sim.now(), depth=None, source="stereo pair only")


@pytest.fixture()
def no_depth_session():
    s = Session(NoDepthRobot(robot()), load_robot("robonaut-a"), data=None)
    assert not s.simulated
    yield s
    s.close()


def test_frame_without_depth_is_a_clear_robot_error(no_depth_session):
    r = client(no_depth_session).get("/api/live/frame.jpg")
    assert r.status_code == 409
    assert "no depth map" in r.json()["error"]


def test_live_stream_reports_a_frame_without_depth_and_keeps_going(no_depth_session):
    with Server(create_app(no_depth_session)) as srv:
        with urllib.request.urlopen(srv.url + "/api/live/stream", timeout=20) as r:
            assert r.readline() == b"event: problem\n"
            line = r.readline()
            assert line.startswith(b"data: ")
            assert "no depth map" in json.loads(line[6:])["error"]
            assert r.readline() == b"\n"
            assert r.readline() == b"event: problem\n"  # the stream lives on


# ----- 4. the frame-rate flag -----------------------------------------------------------------
@pytest.mark.parametrize("fps", ["0", "-5", "nan"])
def test_serve_refuses_a_frame_rate_that_is_not_positive(fps, capsys, monkeypatch):
    import viscal.ui.server as server

    def never(*a, **kw):
        raise AssertionError("the server started with a bad --fps")
    monkeypatch.setattr(server, "Server", never)
    assert main(["serve", "--port", "0", "--fps", fps]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fps" in err[0]


def test_create_app_refuses_a_frame_rate_that_is_not_positive(session):
    with pytest.raises(ViscalError, match="frame-rate"):
        create_app(session, max_fps=0)


# ----- 7. a busy port -------------------------------------------------------------------------
@pytest.fixture()
def busy_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    yield s.getsockname()[1]
    s.close()


def test_busy_port_is_a_viscal_error_and_the_socket_is_closed(session, busy_port, monkeypatch):
    made = []
    real = socket.socket

    class Spy(real):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)
    monkeypatch.setattr(socket, "socket", Spy)
    with pytest.raises(ViscalError, match=f"127.0.0.1:{busy_port}"):
        Server(create_app(session), "127.0.0.1", busy_port)
    assert made and all(s.fileno() == -1 for s in made), "the socket leaked"


def test_serve_on_a_busy_port_is_one_line_exit_2(busy_port, capsys):
    assert main(["serve", "--port", str(busy_port)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"127.0.0.1:{busy_port}" in err[0]


# ----- 8. one URL helper ------------------------------------------------------------------------
def test_urls_put_ipv6_hosts_in_brackets(session):
    assert http_url("::1", 8765, "/live") == "http://[::1]:8765/live"
    assert http_url("[::1]", 8765) == "http://[::1]:8765"
    assert http_url("127.0.0.1", 80) == "http://127.0.0.1:80"
    try:
        srv = Server(create_app(session), "::1", 0)
    except ViscalError:
        pytest.skip("no IPv6 loopback here")
    try:
        assert srv.url == f"http://[::1]:{srv.port}"
    finally:
        srv._sock.close()


# ----- 9. the summary projects every sample at once ----------------------------------------------
def test_summary_projects_in_one_call_per_kind(tmp_path, kinematic_set, monkeypatch):
    s = Session(robot(), load_robot("robonaut-a"), data=copy_set(kinematic_set, tmp_path))
    try:
        real, calls = PinholeCamera.project, []

        def spy(self, points):
            calls.append(np.shape(points))
            return real(self, points)
        monkeypatch.setattr(PinholeCamera, "project", spy)
        info = s.summary()
        monkeypatch.setattr(PinholeCamera, "project", real)
        assert info["n"] == 60
        assert len(calls) <= 3, f"{len(calls)} projections for 60 samples"
        cs = read_set(s.data)
        cam = s.driver.camera
        for i, smp in enumerate(info["samples"]):
            assert smp["measured_px"] == pytest.approx(list(cam.project(cs.measured[i])))
            assert smp["previous_px"] is not None and smp["updated_px"] is not None
    finally:
        s.close()


def test_summary_pixels_are_none_without_a_measurement(session):
    info = session.summary()
    assert not info["samples"][0]["valid"] and info["samples"][0]["measured_px"] is None
    assert info["samples"][0]["previous_px"] is not None
