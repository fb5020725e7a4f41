"""Prerecorded configuration files: round trips and clear errors."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.capture.configs import read_configs, write_configs
from viscal.errors import DataError

NAMES = ["arm.a", "arm.b", "neck.yaw"]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.floats(-6.28, 6.28), min_size=3, max_size=3), min_size=1, max_size=20))
def test_round_trip(tmp_path_factory, rows):
    p = tmp_path_factory.mktemp("c") / "configs.yaml"
    q = np.array(rows)
    write_configs(p, NAMES, q, {"robot": "test"})
    back, meta = read_configs(p, list(reversed(NAMES)))
    assert np.array_equal(back, q[:, ::-1])
    assert meta == {"robot": "test"}


def test_errors_name_line_and_joint(tmp_path):
    p = tmp_path / "c.yaml"
    write_configs(p, NAMES, np.zeros((3, 3)))
    text = p.read_text().splitlines()
    k = next(i for i, l in enumerate(text) if l.startswith("- ")) + 1
    text[k] = text[k].replace("neck.yaw: 0.0", "neck.yaw: 45.0")
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(DataError, match="looks like degrees") as e:
        read_configs(p, NAMES)
    assert e.value.line == k + 1 and e.value.column == "neck.yaw"
    with pytest.raises(DataError, match="has no joint 'arm.c'"):
        read_configs(p, NAMES + ["arm.c"])
    p.write_text("configurations: []\n")
    with pytest.raises(DataError, match="not a viscal configuration file"):
        read_configs(p, NAMES)
