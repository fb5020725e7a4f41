"""The web pages with both arms of ``robonaut-a+both``: the live view draws every hand's
prediction and measures the chosen one, logging names it in the set's ``target`` column;
the summary and review use each sample's own target and give the errors per target. In
real headless Chromium (the system browser) and on the session directly."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from helpers_ui import shot  # noqa: E402
from viscal.plan.generate import generate_configs  # noqa: E402
from viscal.dataset import read_set, write_set  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.sim.robot import SimRobot  # noqa: E402
from viscal.ui.render import Overlay, split_view  # noqa: E402
from viscal.ui.server import Server, create_app  # noqa: E402
from viscal.ui.session import Session  # noqa: E402

BOTH = "robonaut-a+both"


@pytest.fixture(scope="module")
def left_pose():
    """A configuration with the left hand's fixture in the middle of the view (the right
    arm parked), by the nominal model."""
    m = load_robot(BOTH)
    return generate_configs(m, 1, np.random.default_rng(4), target=1)[0]


@pytest.fixture(scope="module")
def both_set(tmp_path_factory):
    from viscal.sim.cli import simulate_set
    path = tmp_path_factory.mktemp("both") / "both.csv"
    _, _, cs = simulate_set(BOTH, 20, 0.004, 0, 1, 3)
    write_set(path, cs)
    return path


@pytest.fixture(scope="module")
def visual_both(tmp_path_factory):
    """Six samples of each hand measured on the simulator (rendered depth + BallFinder),
    one set with the target column."""
    from viscal.capture.active import collect
    from viscal.dataset import concat_sets
    from viscal.vision.ballfinder import BallFinder, driver_noise
    d = tmp_path_factory.mktemp("visual-both")
    m = load_robot(BOTH)
    parts = []
    for k, name in enumerate(("fixture", "left_fixture")):
        r = SimRobot(BOTH, seed=0)
        q = generate_configs(m, 6, np.random.default_rng(10 + k), target=k)
        collect(r, r.nominal, q, str(d / f"{name}.csv"),
                BallFinder(r.camera, m.fixtures[k].radius, seed_error=0.25,
                           noise=driver_noise(r)), target=name)
        parts.append(read_set(d / f"{name}.csv"))
    write_set(d / "both.csv", concat_sets(parts))
    return d / "both.csv"


def _robot(q):
    r = SimRobot(BOTH, seed=0, day=0)
    r.command(q)
    r.wait_settled()
    return r


def _wait(pred, seconds=40.0):
    import time
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if pred():
            return True
        time.sleep(0.2)
    return False


def test_session_measures_the_chosen_hand_and_logs_its_target(tmp_path, left_pose):
    r = _robot(left_pose)
    s = Session(r, load_robot(BOTH), data=str(tmp_path / "live.csv"))
    try:
        _, info = s.live_frame()
        assert info["target"] == "fixture" and [t["target"] for t in info["targets"]] == [
            "fixture", "left_fixture"]
        left = info["targets"][1]["previous"]
        assert s.state()["targets"] == ["fixture", "left_fixture"]
        st = s.set_target("left_fixture")
        assert st["target"] == "left_fixture" and r.target == 1
        s.live_client(+1)
        assert _wait(lambda: s.detection is not None and s.detection.result.valid)
        s.live_client(-1)
        _, info = s.live_frame()
        assert info["target"] == "left_fixture"
        # the measurement is the left hand's fixture: near its prediction (nominal: ~10 cm)
        assert info["error_previous"] < 0.25
        assert info["targets"][0]["target"] == "left_fixture"
        np.testing.assert_allclose(info["targets"][0]["previous"], left, atol=1e-3)
        assert np.linalg.norm(np.subtract(info["measured"], info["targets"][0]["previous"])) \
            == pytest.approx(info["error_previous"], abs=1e-9)
        out = s.log_sample()
        assert out["valid"]
        cs = read_set(s.data)
        assert list(cs.targets) == ["left_fixture"]
        with pytest.raises(Exception, match="no target 'middle'"):
            s.set_target("middle")
    finally:
        s.close()


def test_session_summary_and_calibration_per_target(tmp_path, both_set, left_pose):
    import shutil
    data = tmp_path / "both.csv"
    shutil.copy(both_set, data)
    s = Session(_robot(left_pose), load_robot(BOTH), data=str(data))
    try:
        summ = s.summary()
        assert set(summ["by_target"]) == {"fixture", "left_fixture"}
        assert summ["by_target"]["left_fixture"]["n"] == 20
        assert [x["target"] for x in summ["samples"]][19:21] == ["fixture", "left_fixture"]
        # each sample's prediction is of its own target: the nominal model is ~10 cm off,
        # the other hand's fixture would be tens of cm away
        assert all(x["error_previous"] < 0.3 for x in summ["samples"])
        one = s.sample(25)
        assert one["target"] == "left_fixture" and one["error_previous"] < 0.3
        assert s.sample_image(25)[:2] == b"\xff\xd8"
        # re-measuring a left-arm sample measures the left fixture, then the live view's
        # target (the primary) is the simulator's again
        r = s.driver
        s.remeasure(25)
        assert r.target == 0 and s.sample(25)["target"] == "left_fixture"
        res = s.calibrate("daily")
        by = res["by_target"]
        for t in ("fixture", "left_fixture"):
            assert by[t]["after"]["train"]["mean"] < 0.8 * by[t]["before"]["train"]["mean"]
        after = s.summary()["by_target"]
        assert after["left_fixture"]["mean_updated"] < after["left_fixture"]["mean_previous"]
    finally:
        s.close()


def test_split_view_draws_the_other_hand():
    cam = SimRobot(BOTH, seed=0).camera
    base = np.zeros((cam.height, cam.width, 3), np.uint8)
    p = np.array([0.05, 0.0, 0.7])
    other = np.array([-0.15, 0.05, 0.7])
    plain = split_view(base, cam, Overlay(p, p, p, 0.035))
    with_other = split_view(base, cam, Overlay(p, p, p, 0.035, label="fixture",
                                               others=(("left_fixture", other, other),)))
    u, v = cam.project(other)
    win = (slice(int(v) - 10, int(v) + 10), slice(int(u) - 10, int(u) + 10))
    assert plain[win].max() == 0 and with_other[win].max() > 0


def test_pages_with_both_arms(page, tmp_path, visual_both, left_pose):
    import shutil
    data = tmp_path / "both.csv"
    shutil.copy(visual_both, data)
    s = Session(_robot(left_pose), load_robot(BOTH), data=str(data))
    srv = Server(create_app(s)).__enter__()
    try:
        url = srv.url
        page.goto(url + "/live")
        page.wait_for_function("document.body.dataset.hands == 2", timeout=30000)
        opts = page.eval_on_selector_all("#target option", "els => els.map(e => e.value)")
        assert sorted(opts) == ["fixture", "left_fixture"]
        assert page.is_visible("#hands-table") and page.is_visible("#target-row")
        page.select_option("#target", "left_fixture")
        page.wait_for_function("document.body.dataset.target === 'left_fixture'", timeout=20000)
        page.wait_for_function("document.getElementById('err-previous').textContent !== 'n/a'",
                               timeout=40000)
        assert float(page.inner_text("#err-previous")) < 25
        assert "left_fixture (measured)" in page.inner_text("#hands-table")
        n0 = len(read_set(data))
        page.click("#log")
        page.wait_for_function("document.getElementById('log-status').textContent.includes('logged')",
                               timeout=20000)
        cs = read_set(data)
        assert len(cs) == n0 + 1 and cs.targets[-1] == "left_fixture"
        shot(page, "live-both-arms")
        page.goto(url + "/summary")
        page.wait_for_function("document.querySelectorAll('#by-target tr[data-target]').length == 2",
                               timeout=20000)
        rows = page.inner_text("#by-target")
        assert "left_fixture" in rows and "7 (" in rows
        page.click("#calibrate")
        page.wait_for_function("document.getElementById('calib-status').textContent.includes('left_fixture')"
                               " || document.getElementById('calib-status').classList.contains('error')",
                               timeout=60000)
        assert "left_fixture" in page.inner_text("#calib-status"), page.inner_text("#calib-status")
        shot(page, "summary-both-arms")
        page.goto(url + f"/review#{n0}")
        page.wait_for_function(f"document.body.dataset.index == {n0}", timeout=20000)
        assert page.inner_text("#target") == "left_fixture"
        page.fill("#index", "0")
        page.dispatch_event("#index", "change")
        page.wait_for_function("document.body.dataset.index == 0", timeout=20000)
        assert page.inner_text("#target") == "fixture"
        assert not page.errors, page.errors
    finally:
        srv.__exit__(None, None, None)
        s.close()
