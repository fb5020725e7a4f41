"""End-to-end tests in real headless Chromium (Playwright with the system browser): every
page against the simulator, overlays and numbers present and changing as the robot moves,
stepping through a set, confirmations before motion, the report without console errors.
Screenshots go to test-artifacts/ui/."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from helpers_ui import copy_set, robot, shot  # noqa: E402
from viscal.dataset import read_set  # noqa: E402
from viscal.robots import load_robot  # noqa: E402
from viscal.ui.server import Server, create_app  # noqa: E402
from viscal.ui.session import Session  # noqa: E402


@pytest.fixture()
def served(tmp_path, visual_set):
    made = []

    def serve(data=None, teleop=False, configs=None, **kw):
        r = robot()
        if teleop:
            q = read_set(visual_set).joints[1:6]
            r.start_teleop(q, speed=0.5, dwell=0.3)
        s = Session(r, load_robot("robonaut-a"), data=data, configs=configs, **kw)
        srv = Server(create_app(s)).__enter__()
        made.append((s, srv))
        return s, srv.url
    yield serve
    for s, srv in made:
        srv.__exit__(None, None, None)
        s.close()


def _joint_texts(page):
    return page.eval_on_selector_all("#joints td", "els => els.map(e => e.textContent)")


def test_live_page_updates_as_the_robot_moves(page, served, tmp_path, visual_set):
    session, url = served(data=copy_set(visual_set, tmp_path), teleop=True)
    page.goto(url + "/live")
    page.wait_for_function("document.body.dataset.frames >= 3", timeout=20000)
    assert page.get_attribute("#view", "src").startswith("data:image/jpeg;base64,")
    legend = page.inner_text("#legend")
    assert "visual measurement" in legend and "previous" in legend and "updated" in legend
    first = _joint_texts(page)
    assert len(first) == 9 and all(t != "n/a" for t in first)
    page.wait_for_function(
        "(f) => document.body.dataset.frames >= f + 5", arg=int(page.evaluate(
            "document.body.dataset.frames")), timeout=20000)
    assert _joint_texts(page) != first, "joint angles did not change while the robot moved"
    # the measurement (red) arrives from the background BallFinder
    page.wait_for_function("document.getElementById('err-previous').textContent !== 'n/a'",
                           timeout=30000)
    assert float(page.inner_text("#err-previous")) > 0
    fps = float(page.inner_text("#fps").split()[0])
    assert fps > 0
    n0 = len(read_set(session.data))
    page.click("#log")
    page.wait_for_function("document.getElementById('log-status').textContent.includes('logged')",
                           timeout=20000)
    assert len(read_set(session.data)) == n0 + 1
    shot(page, "live")
    assert not page.errors, page.errors


def test_summary_page_calibrates_and_collects(page, served, tmp_path, kinematic_set, few_configs):
    session, url = served(data=copy_set(kinematic_set, tmp_path), configs=str(few_configs))
    page.goto(url + "/summary")
    page.wait_for_function("document.getElementById('left').dataset.pairs > 0", timeout=20000)
    assert int(page.get_attribute("#left", "data-pairs")) == 60
    before = float(page.inner_text("#mean-previous"))
    assert before == pytest.approx(float(page.inner_text("#mean-updated")))
    page.click("#calibrate")
    page.wait_for_function("document.getElementById('calib-status').textContent.includes('daily')",
                           timeout=20000)
    page.wait_for_function(f"parseFloat(document.getElementById('mean-updated').textContent) < {before}",
                           timeout=10000)
    assert float(page.inner_text("#mean-updated")) < 0.5 * before
    assert session.model_version == 1
    shot(page, "summary-calibrated")

    # collection asks first; dismissing it starts nothing
    page.once("dialog", lambda d: d.dismiss())
    page.click("#collect")
    page.wait_for_timeout(300)
    assert not session.job.kind
    page.once("dialog", lambda d: d.accept())
    page.click("#collect")
    page.wait_for_function("document.getElementById('job').textContent.includes('done')",
                           timeout=60000)
    assert "3/3" in page.inner_text("#job")
    page.wait_for_function("document.getElementById('count').textContent.startsWith('3 ')",
                           timeout=10000)
    assert len(read_set(session.data)) == 3
    shot(page, "summary-collected")
    assert not page.errors, page.errors


def test_review_steps_marks_and_remeasures(page, served, tmp_path, visual_set):
    session, url = served(data=copy_set(visual_set, tmp_path))
    page.goto(url + "/review")
    page.wait_for_function("document.body.dataset.index === '0'", timeout=20000)
    assert page.inner_text("#state").startswith("invalid")
    page.keyboard.press("ArrowRight")
    page.wait_for_function("document.body.dataset.index === '1'", timeout=20000)
    e1 = page.inner_text("#err-previous")
    page.keyboard.press("ArrowRight")
    page.wait_for_function("document.body.dataset.index === '2'", timeout=20000)
    assert page.inner_text("#err-previous") != e1
    assert page.evaluate("document.getElementById('sample-view').naturalWidth") > 600
    page.keyboard.press("ArrowLeft")
    page.wait_for_function("document.body.dataset.index === '1'", timeout=20000)
    shot(page, "review-sample-1")

    page.once("dialog", lambda d: d.accept("ball half hidden"))
    page.click("#invalid")
    page.wait_for_function("document.getElementById('state').textContent.includes('ball half hidden')",
                           timeout=20000)
    cs = read_set(session.data)
    assert not cs.valid[1] and "ball half hidden" in cs.reason[1]

    # motion asks first: dismissed, the robot stays where it is
    q0 = session.driver.actual().copy()
    page.once("dialog", lambda d: d.dismiss())
    page.click("#move")
    page.wait_for_timeout(300)
    session.driver.sleep(20)
    assert np.allclose(session.driver.actual(), q0)
    page.once("dialog", lambda d: d.accept())
    page.click("#remeasure")
    page.wait_for_function("document.getElementById('status').textContent.includes('re-measured')",
                           timeout=30000)
    assert "re-measured" in read_set(session.data).source[1]  # after its "config i;" id
    page.wait_for_function("document.getElementById('state').textContent === 'valid'",
                           timeout=20000)
    shot(page, "review-remeasured")
    assert not page.errors, page.errors


def test_report_opens_without_console_errors(page, tmp_path, kinematic_set):
    from viscal.calibrate.engine import calibrate_set
    from viscal.report.html import write_report
    cs = read_set(kinematic_set)
    res = calibrate_set(load_robot("robonaut-a"), cs, "daily")
    path = write_report(res, cs, tmp_path / "report")
    page.goto(path.as_uri())
    page.wait_for_load_state("load")
    widths = page.eval_on_selector_all("figure img", "els => els.map(e => e.naturalWidth)")
    assert len(widths) == 5 and min(widths) > 300  # the four error figures and the correlation matrix
    assert page.locator("table.dh").count() == 2
    shot(page, "report")
    assert not page.errors, page.errors
