"""Helpers of the web UI tests (simulator robots, set copies, screenshots)."""

from __future__ import annotations

import shutil
from pathlib import Path

from viscal.capture.configs import read_configs
from viscal.demo import shipped_configs_path
from viscal.sim.robot import SimRobot

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "ui"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]


def robot(**kw) -> SimRobot:
    r = SimRobot("robonaut-a", seed=0, day=0, **kw)
    q, _ = read_configs(shipped_configs_path(), r.joint_names)
    r.command(q[1])
    r.wait_settled()
    return r


def copy_set(src: Path, dst_dir: Path) -> str:
    dst = dst_dir / src.name
    shutil.copy(src, dst)
    return str(dst)


def shot(page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
