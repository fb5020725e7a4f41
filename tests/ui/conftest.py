"""Fixtures of the web UI tests: simulator sessions, a server on a free loopback port, and
real headless Chromium driven by Playwright (the system browser, never a download)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from viscal.capture.active import collect
from viscal.capture.configs import read_configs, write_configs
from viscal.demo import shipped_configs_path
from viscal.sim.robot import SimRobot
from viscal.vision.ballfinder import BallFinder

from helpers_ui import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS  # noqa: E402


@pytest.fixture(scope="session")
def visual_set(tmp_path_factory) -> Path:
    """A calibration set of 6 shipped configurations measured on the simulator
    (configuration 0 is invalid: the fixture touches the image border)."""
    path = tmp_path_factory.mktemp("sets") / "visual.csv"
    r = SimRobot("robonaut-a", seed=0)
    q, _ = read_configs(shipped_configs_path(), r.joint_names)
    collect(r, r.nominal, q[:6], str(path), BallFinder(r.camera, r.nominal.fixture.radius,
                                                        seed_error=0.25, noise=r.depth_noise))
    return path


@pytest.fixture(scope="session")
def kinematic_set(tmp_path_factory) -> Path:
    """60 samples from the kinematic simulator (day 1: the offsets drifted)."""
    from viscal.dataset import write_set
    from viscal.sim.cli import simulate_set
    path = tmp_path_factory.mktemp("sets") / "kinematic.csv"
    _, _, cs = simulate_set("robonaut-a", 60, 0.005, 0, 1, 3)
    write_set(path, cs)
    return path


@pytest.fixture()
def few_configs(tmp_path) -> Path:
    r = SimRobot("robonaut-a", seed=0)
    q, _ = read_configs(shipped_configs_path(), r.joint_names)
    path = tmp_path / "three.yaml"
    write_configs(path, r.joint_names, q[1:4], {"robot": "robonaut-a"})
    return path


def _browser_missing_reason() -> str | None:
    if not os.path.exists(CHROMIUM):
        return f"{CHROMIUM} is missing (Debian package chromium; .ci/run installs it)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the Python package playwright is missing (the test extra has it)"
    return None


@pytest.fixture(scope="session")
def browser_context(tmp_path_factory):
    """A Chromium context with a fresh user-data dir. Skips only if the browser is truly
    absent and this is not CI; under CI=true a missing browser fails the tests."""
    reason = _browser_missing_reason()
    if reason:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests cannot run in CI: {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1400, "height": 900})
        try:
            yield ctx
        finally:
            ctx.close()


@pytest.fixture()
def page(browser_context):
    """A fresh page that records console errors and page errors in ``page.errors``."""
    p = browser_context.new_page()
    p.errors = []
    p.on("console", lambda m: p.errors.append(m.text) if m.type == "error" else None)
    p.on("pageerror", lambda e: p.errors.append(str(e)))
    yield p
    p.close()
