"""The board hand-eye pages end to end, in real headless Chromium against the simulated
Panda with a ChArUco board (``sim:panda-board``): samples taken through the page (button
and key), one removed, calibration run from the page, the TF shown; the calibrated camera
mount against the simulator's truth within 3 sigma, the new calibration's corners (green)
within 1 px RMS of the detected ones (red) on held-out views. Bad input: take sample with
no board, two tabs taking samples at once, a reload, a request without the token from a
non-loopback client. Screenshots of the live, summary and review pages go to docs/img/."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from viscal.corners import read_corners  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.sim.boardrobot import SimBoardRobot  # noqa: E402
from viscal.ui.boardsession import BoardSession, project_board  # noqa: E402
from viscal.ui.server import Server, create_app  # noqa: E402

DOCS = Path(__file__).resolve().parents[2] / "docs" / "img"
N_TAKE = 15


def _robot() -> SimBoardRobot:
    return SimBoardRobot("panda-board", seed=0, max_speed=20.0)


@pytest.fixture()
def served(tmp_path):
    r = _robot()
    s = BoardSession(r, r.nominal, data=str(tmp_path / "board.csv"),
                     history_db=str(tmp_path / "history.sqlite"))
    srv = Server(create_app(s)).__enter__()
    yield r, s, srv.url
    srv.__exit__(None, None, None)


def _away(r: SimBoardRobot) -> np.ndarray:
    """A configuration at which the camera does not see the board."""
    q = r.views[0].copy()
    q[0] = np.clip(q[0] + 1.5, *r.limits[0])
    from viscal.vision.targets import make_target

    assert not make_target(r.board, r.camera).detect(r.render(q)).valid
    return q


def _settle(r: SimBoardRobot) -> None:
    t0 = time.monotonic()
    while r.moving():
        assert time.monotonic() - t0 < 20
        time.sleep(0.05)


def _rows(path: str) -> int:
    return len(read_set(path)) if Path(path).exists() else 0


def _mount_composite(model, urdf_t8: np.ndarray) -> np.ndarray:
    """The camera in the frame before joint 7's rotation, at q7 = 0: Rz(offset7) T8 M --
    what the data determine (joint 7's offset and the mount's turn about it trade)."""
    from scipy.spatial.transform import Rotation

    from viscal.calibrate.mounts import mounts

    rz = np.eye(4)
    rz[:3, :3] = Rotation.from_rotvec([0, 0, model.values[model._idx("panda_joint7.offset")]]
                                      ).as_matrix()
    return rz @ urdf_t8 @ mounts(model)["camera"].matrix


def _pose_vec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.concatenate([a[:3, 3] - b[:3, 3],
                           Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).as_rotvec()])


def _check_against_truth(r: SimBoardRobot, s: BoardSession) -> dict:
    """Calibrated camera mount vs truth: its translation (m) and rotation (rad) errors within
    3 sigma (root-sum-square of the components' sigma, by Monte Carlo over the result's
    posterior covariance), and held-out corners."""
    from viscal.robots.urdf import link_poses

    res, _ = s.last_result
    zero = {n: np.zeros(1) for n in r.nominal.joint_names}
    lp = link_poses(r.nominal.meta["urdf"], zero, ["panda_link7", "panda_link8"])
    t8 = np.linalg.inv(lp["panda_link7"][0]) @ lp["panda_link8"][0]
    cal = _mount_composite(res.model, t8)
    err = _pose_vec(cal, _mount_composite(r.truth, t8))
    idx = [res.model._idx(n) for n in res.covariance_names]
    rng = np.random.default_rng(7)
    draws = []
    for dx in rng.multivariate_normal(np.zeros(len(idx)), res.covariance, 300):
        v = res.model.values.copy()
        v[idx] += dx
        draws.append(_pose_vec(_mount_composite(res.model.with_values(v), t8), cal))
    sigma = np.std(draws, axis=0)
    # the mount's translation and rotation (the page's sigma: root-sum-square per part)
    for part in (slice(0, 3), slice(3, 6)):
        assert np.linalg.norm(err[part]) <= 3 * np.linalg.norm(sigma[part]), (err, sigma)
    # held-out views: green (the new calibration) within 1 px RMS of red (detected)
    held = []
    for q in r.views[N_TAKE + 5:N_TAKE + 10]:
        pose = s.target.detect(r.render(q))
        assert pose.valid
        d = project_board(r.camera, res.model, q, pose.object_points) - pose.image_points
        held.append(math.sqrt(float(np.mean(np.sum(d ** 2, axis=1)))))
    assert max(held) < 1.0, held
    return {"err": err, "sigma": sigma, "held_out_px": held}


def _take_via_page(page, k: int, key: bool) -> None:
    before = page.inner_text("#take-status")
    if key:
        page.keyboard.press("s")
    else:
        page.click("#take")
    page.wait_for_function(
        "(b) => { const t = document.getElementById('take-status').textContent; "
        "return t !== b && t.length > 0; }", arg=before, timeout=30000)
    assert f"sample {k} taken" in page.inner_text("#take-status"), page.inner_text("#take-status")


def _shot(page, name: str) -> None:
    DOCS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(DOCS / f"ui-board-{name}.png"), full_page=True)


def test_board_pages_end_to_end(page, served, browser_context):
    r, s, url = served
    page.goto(url + "/live")
    page.wait_for_function("document.body.dataset.ready === '1' && document.body.dataset.frames >= 2",
                           timeout=30000)
    # no board in view: a clear message and nothing recorded
    r.command(_away(r))
    _settle(r)
    page.click("#take")
    page.wait_for_function("document.getElementById('take-status').textContent.includes('no sample')",
                           timeout=30000)
    assert "board was not found" in page.inner_text("#take-status")
    assert _rows(s.data) == 0
    assert page.errors == ["Failed to load resource: the server responded with a status of "
                           "409 (Conflict)"]  # the refused take sample, as it should be
    page.errors.clear()
    # samples, through the page: move to the simulator's next suggested view, take
    for k in range(N_TAKE):
        page.click("#next")
        page.wait_for_function(
            f"document.getElementById('take-status').textContent.includes('view {k + 1}')",
            timeout=20000)
        _settle(r)
        _take_via_page(page, k, key=k % 2 == 1)
    page.wait_for_function(f"document.body.dataset.samples == {N_TAKE}", timeout=30000)
    assert _rows(s.data) == N_TAKE
    corners = read_corners(Path(s.data).parent / "board.corners.csv")
    assert sorted(set(corners.sample.tolist())) == list(range(N_TAKE))
    assert len(list(s.images_dir.glob("*.png"))) == N_TAKE
    page.wait_for_function("document.getElementById('cov-n').textContent == '15'", timeout=20000)
    assert "/" in page.inner_text("#cov-spread")
    # one removed
    page.click("#samples button.toggle[data-index='4']")
    page.wait_for_function(f"document.body.dataset.valid == {N_TAKE - 1}", timeout=20000)
    assert not read_set(s.data).valid[4]
    # calibrate from the page: the TF shown, with the setup and the weighting
    page.click("#calibrate")
    page.wait_for_function("document.body.dataset.calibrated === '1'", timeout=120000)
    assert page.inner_text("#tf-frames") == "panda_link8 → camera_optical_frame"
    assert page.inner_text("#tf-setup") == "eye-in-hand"
    assert page.inner_text("#tf-weighting")
    xyz = [float(v) for v in page.inner_text("#tf-xyz").split()]
    assert np.allclose(xyz, s.last_info["tf"]["xyz"], atol=1e-6)
    assert page.input_value("#tf-ros2").startswith("ros2 run tf2_ros static_transform_publisher")
    assert "LaunchDescription" in page.input_value("#tf-launch")
    assert "<robot" in page.input_value("#tf-urdf")
    for f in s.last_info["files"].values():
        assert Path(f).is_file()
    checked = _check_against_truth(r, s)
    print("mount error vs truth", checked["err"], "sigma", checked["sigma"],
          "held-out corner RMS px", checked["held_out_px"])
    _shot(page, "live")
    # a reload keeps the state: the samples, the removal and the calibration
    page.reload()
    page.wait_for_function(f"document.body.dataset.valid == {N_TAKE - 1}", timeout=30000)
    page.wait_for_selector("#tf-xyz", timeout=20000)
    assert [float(v) for v in page.inner_text("#tf-xyz").split()] == pytest.approx(xyz)
    # summary and review
    page.goto(url + "/summary")
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=20000)
    assert float(page.inner_text("#corner-updated")) < 1.0
    assert "removed" in page.inner_text("tr[data-index='4']")
    _shot(page, "summary")
    page.goto(url + "/review?i=2")
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=20000)
    page.wait_for_function("document.getElementById('sample-view').naturalWidth > 0", timeout=20000)
    assert float(page.inner_text("#c-upd")) < float(page.inner_text("#c-prev"))
    _shot(page, "review")
    assert not page.errors, page.errors


def test_two_tabs_taking_samples_record_each_once(served, browser_context):
    r, s, url = served
    tabs = [browser_context.new_page() for _ in range(2)]
    try:
        for t in tabs:
            t.goto(url + "/live")
            t.wait_for_function("document.body.dataset.ready === '1'", timeout=30000)
        for t in tabs:  # both at once: the click handlers run without waiting
            t.evaluate("document.getElementById('take').click()")
        for t in tabs:
            t.wait_for_function("document.body.dataset.taken == 1", timeout=30000)
        texts = sorted(t.inner_text("#take-status") for t in tabs)
        assert texts[0].startswith("sample 0 taken") and texts[1].startswith("sample 1 taken")
        assert _rows(s.data) == 2
        c = read_corners(Path(s.data).parent / "board.corners.csv")
        assert sorted(set(c.sample.tolist())) == [0, 1]
    finally:
        for t in tabs:
            t.close()


def test_take_sample_api_without_board_and_resume(tmp_path):
    """The API: no board -> 409 with the reason, nothing written; a new session on the
    same set continues it (a restarted server)."""
    from starlette.testclient import TestClient

    r = _robot()
    data = str(tmp_path / "b.csv")
    s = BoardSession(r, r.nominal, data=data, history_db=str(tmp_path / "h.sqlite"))
    c = TestClient(create_app(s), base_url="http://127.0.0.1")
    h = {"Content-Type": "application/json"}
    assert c.post("/api/live/log", content="{}", headers=h).json()["index"] == 0
    r.command(_away(r))
    r.wait_settled()
    resp = c.post("/api/live/log", content="{}", headers=h)
    assert resp.status_code == 409 and "board was not found" in resp.json()["error"]
    assert _rows(data) == 1
    r.command(r.views[1])
    r.wait_settled()
    s2 = BoardSession(r, r.nominal, data=data)
    assert s2.log_sample()["index"] == 1
    assert _rows(data) == 2 and read_corners(tmp_path / "b.corners.csv").sample.max() == 1


def test_non_loopback_client_without_token_is_refused(tmp_path):
    from starlette.testclient import TestClient

    r = _robot()
    s = BoardSession(r, r.nominal, data=str(tmp_path / "b.csv"))
    token = "board-token-1234"
    c = TestClient(create_app(s, token=token, loopback_only=False), base_url="http://10.0.0.7")
    h = {"Content-Type": "application/json"}
    for path in ("/api/live/log", "/api/calibrate", "/api/robot/move", "/api/set/0/valid"):
        resp = c.post(path, content="{}", headers=h)
        assert resp.status_code == 403, path
    assert _rows(s.data) == 0
    ok = c.post("/api/live/log", content="{}", headers={**h, "X-Viscal-Token": token})
    assert ok.status_code == 200 and _rows(s.data) == 1


def test_one_sample_numbers_match_the_summary(tmp_path):
    """A sample's own errors (review) are those of its row in the summary."""
    r = _robot()
    s = BoardSession(r, r.nominal, data=str(tmp_path / "b.csv"))
    for k in range(3):
        r.command(r.views[k])
        r.wait_settled()
        s.log_sample()
    rows = s.summary()["samples"]
    for i in range(3):
        one = s.sample(i)
        assert [one[k] for k in ("t_prev", "r_prev", "c_prev")] == pytest.approx(
            [rows[i][k] for k in ("t_prev", "r_prev", "c_prev")])
        assert one["c_prev"] > 1.0  # the previous (nominal) model is 8 mm / 1.5 deg off
