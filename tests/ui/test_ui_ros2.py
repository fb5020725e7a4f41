"""`viscal serve --robot ros2:ROBOT.yaml` in headless Chromium against `viscal sim ros2` (two
processes over real DDS, restricted to loopback, a domain of the test's own). The live page
shows the frames that come over DDS, the joint angles as the simulator moves itself
(--teleop), and the background BallFinder's measurement. Both processes are killed in a
finally; timeouts are generous, nothing is timed."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("cyclonedds")

from helpers_ui import shot  # noqa: E402

VISCAL = shutil.which("viscal", path=str(Path(sys.executable).parent)) or "viscal"
LOOPBACK = ('<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" '
            'multicast="false"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
            '<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer '
            'Address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')


def _joint_texts(page):
    return page.eval_on_selector_all("#joints td", "els => els.map(e => e.textContent)")


def test_live_page_over_ros2(page, tmp_path, dds_domain):
    env = {**os.environ, "CYCLONEDDS_URI": LOOPBACK, "ROS_DOMAIN_ID": dds_domain}
    yaml_path = tmp_path / "R.yaml"
    procs = []
    try:
        sim = subprocess.Popen([VISCAL, "sim", "ros2", "--config-out", str(yaml_path), "--teleop"],
                               stdout=open(tmp_path / "sim.log", "w"), stderr=subprocess.STDOUT,
                               env=env)
        procs.append(sim)
        end = time.monotonic() + 120
        while not yaml_path.exists():
            assert sim.poll() is None and time.monotonic() < end, (tmp_path / "sim.log").read_text()
            time.sleep(0.1)
        srv = subprocess.Popen([VISCAL, "serve", "--robot", f"ros2:{yaml_path}", "--port", "0"],
                               stdout=subprocess.PIPE, stderr=open(tmp_path / "serve.log", "w"),
                               text=True, env=env)
        procs.append(srv)
        line = srv.stdout.readline()  # after connecting to the robot over DDS
        url = re.search(r"(http://127\.0\.0\.1:\d+)/live", line)
        assert url, line + (tmp_path / "serve.log").read_text()
        page.goto(url.group(1) + "/live")
        page.wait_for_function("document.body.dataset.frames >= 3", timeout=60000)
        assert page.get_attribute("#view", "src").startswith("data:image/jpeg;base64,")
        first = _joint_texts(page)
        assert len(first) == 9 and all(t != "n/a" for t in first)
        page.wait_for_function(  # the simulator moves itself: the joints shown change
            "(f) => [...document.querySelectorAll('#joints td')].map(e => e.textContent)"
            ".join() !== f", arg=",".join(first), timeout=120000)
        # a measurement from a DDS frame (the teleoperation reaches poses with the fixture
        # in view within its first minutes)
        page.wait_for_function("document.getElementById('err-previous').textContent !== 'n/a'",
                               timeout=300000)
        assert float(page.inner_text("#err-previous")) > 0
        assert float(page.inner_text("#fps").split()[0]) > 0
        shot(page, "live-ros2")
        assert not page.errors, page.errors
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)
