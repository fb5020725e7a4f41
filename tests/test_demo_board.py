"""``viscal demo --target board``: the Panda with a ChArUco board, eye-in-hand and
eye-to-hand, from rendered images to a calibrated URDF, end to end through the CLI."""

import re
import subprocess
import sys
from pathlib import Path

VISCAL = str(Path(sys.executable).with_name("viscal"))


def test_demo_board_calibrates_both_setups(tmp_path):
    out = subprocess.run([VISCAL, "demo", "--target", "board", "-o", str(tmp_path)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for setup in ("eye-in-hand", "eye-to-hand"):
        assert f"--- {setup}:" in text
        assert (tmp_path / setup / "calibrated.urdf").is_file()
    # the tool centre point, which no view sees, where the truth has it in the camera frame
    tcp = [float(m) for m in re.findall(r"panda_grasptarget in camera_optical_frame\s+vs truth: "
                                        r"([\d.]+) mm", text)]
    assert len(tcp) == 2 and max(tcp) < 1.0, text
    # only joints and the camera mount edited: never the board or an unseen link's joint
    for line in re.findall(r"calibrated URDF: .*", text):
        assert "camera_joint" in line and "board_joint" not in line and "finger" not in line
