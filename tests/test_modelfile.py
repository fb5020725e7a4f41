"""Model files: exact round trips and errors that name the file, line and field."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.errors import ModelError
from viscal.robots import load_model, load_robot, save_model


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3, allow_subnormal=False), min_size=62, max_size=62))
def test_round_trip_is_exact(tmp_path_factory, deltas):
    m = load_robot("robonaut-a")
    m2 = m.with_values(m.values + np.array(deltas))
    path = tmp_path_factory.mktemp("m") / "model.yaml"
    save_model(m2, path)
    m3 = load_model(path)
    assert m3.names == m2.names
    assert np.array_equal(m3.values, m2.values)
    assert m3.joint_names == m2.joint_names
    assert np.array_equal(m3.joint_limits, m2.joint_limits)
    assert [(t.follower, t.leader, t.factor) for t in m3.ties] == \
        [(t.follower, t.leader, t.factor) for t in m2.ties]
    q = np.random.default_rng(0).uniform(-1, 1, (5, len(m.joint_names)))
    assert np.array_equal(m3.predict(q).points, m2.predict(q).points)


def _broken(tmp_path, old, new):
    path = tmp_path / "m.yaml"
    save_model(load_robot("robonaut-b"), path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


def _line_of(path, needle):
    return next(i for i, l in enumerate(path.read_text().splitlines(), 1) if needle in l)


def test_degrees_in_model_file_name_line_and_field(tmp_path):
    p = _broken(tmp_path, "theta: -1.5707963267948966", "theta: -90.0")
    with pytest.raises(ModelError) as e:
        load_model(p)
    msg = str(e.value)
    assert str(p) in msg and "looks like degrees" in msg
    assert e.value.line == _line_of(p, "theta: -90.0")
    assert "theta" in e.value.column


def test_non_number_and_missing_fields(tmp_path):
    p = _broken(tmp_path, "d: 0.3048", "d: thirty")
    with pytest.raises(ModelError, match="expected a number") as e:
        load_model(p)
    assert e.value.line == _line_of(p, "d: thirty")
    p = _broken(tmp_path, "viscal-model: 1", "viscal-model: 7")
    with pytest.raises(ModelError, match="unsupported model schema version 7"):
        load_model(p)
    p = _broken(tmp_path, "chains:", "chainz:")
    with pytest.raises(ModelError, match="unknown field 'chainz'"):
        load_model(p)


def test_typos_and_implausible_values_are_refused(tmp_path):
    p = _broken(tmp_path, "    d: 0.3048", "    dd: 0.3048")   # would silently read d = 0
    with pytest.raises(ModelError, match="unknown field 'dd'") as e:
        load_model(p)
    assert e.value.line == _line_of(p, "dd: 0.3048")
    p = _broken(tmp_path, "radius: 0.035", "radius: 35")
    with pytest.raises(ModelError, match="not in"):
        load_model(p)
    p = _broken(tmp_path, "limits: [-2.9670597283903604, 2.9670597283903604]", "limits: [-170, 170]")
    with pytest.raises(ModelError, match="looks like degrees"):
        load_model(p)


def test_unknown_robot_and_unreadable_file(tmp_path):
    with pytest.raises(ModelError, match="unknown robot 'robonaut-z'"):
        load_robot("robonaut-z")
    with pytest.raises(ModelError, match="cannot read model file"):
        load_robot(str(tmp_path / "nope.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("viscal-model: 1\nname: [unclosed\n")
    with pytest.raises(ModelError, match="not valid YAML") as e:
        load_model(bad)
    assert e.value.line is not None
