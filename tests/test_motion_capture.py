"""Samples in motion: pairing frames with the joint stream by stamp, and observe in motion
on the simulator (frames stamped with an offset)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from viscal.capture.pairing import pair
from viscal.calibrate.timing import set_velocities
from viscal.dataset import read_set


@settings(max_examples=30, deadline=None)
@given(st.floats(0.2, 1.8), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0))
def test_pairing_is_exact_on_a_linear_stream(s, q0, v):
    t = np.arange(0.0, 2.0001, 0.02)
    q = np.column_stack([q0 + v * t, -q0 - 2 * v * t])
    pr = pair(t, q, [s])
    assert pr.reason == [""]
    assert np.allclose(pr.q[0], [q0 + v * s, -q0 - 2 * v * s], atol=1e-9)
    assert np.allclose(pr.dq[0], [v, -2 * v], atol=1e-9)


def test_pairing_refuses_outside_gaps_and_corners():
    t = np.r_[np.arange(0.0, 1.0, 0.02), np.arange(1.5, 3.0, 0.02)]  # a 0.5 s gap
    q = np.where(t < 2.2, 0.5 * t, 1.1)[:, None]  # stops dead at 2.2 s
    pr = pair(t, q, [-0.5, 0.5, 1.2, 2.0, 2.2, 2.95, 5.0])
    kinds = [r.split(":")[0] for r in pr.reason]
    assert kinds == ["outside", "", "gap", "", "accelerating", "outside", "outside"]
    assert pr.counts() == {"outside": 3, "gap": 1, "accelerating": 1}
    assert np.isnan(pr.q[2]).all() and np.isfinite(pr.q[1]).all()


@pytest.mark.slow
def test_observe_in_motion_writes_velocities_and_sees_the_offset(tmp_path):
    from viscal.capture.motion import observe_moving
    from viscal.sim.robot import SimRobot
    from viscal.sim.truth import sample_configurations
    from viscal.vision.ballfinder import BallFinder, driver_noise, driver_params

    d = SimRobot("robonaut-a", seed=3, day=1, head="era", time_offset=0.04, stamp_jitter=0.002)
    model = d.as_built
    finder = BallFinder(d.camera, model.fixture.radius, seed_error=0.1, noise=driver_noise(d),
                        **driver_params(d))
    d.start_teleop(sample_configurations(model, 20, np.random.default_rng(1003)), speed=0.4,
                   dwell=3.0)
    out = tmp_path / "m.csv"
    st_ = observe_moving(d, model, str(out), finder, 12.0, period=0.5)
    cs = read_set(out, model.joint_names)
    assert len(cs) == st_.done and st_.frames >= 20
    dq = set_velocities(cs, model.joint_names)
    assert dq is not None and np.abs(dq).max() > 0.05  # taken in motion
    # the stamps are the frames' (40 ms before exposure), the joints interpolated there
    assert np.all(np.isfinite(cs.stamp))


@pytest.mark.slow
def test_bag_in_motion_pairs_frames_by_their_header_stamps(tmp_path):
    """A bag recorded from the simulator with a 40 ms camera offset: ``ingest --in-motion``
    pairs each frame with the joints interpolated at its header stamp -- the joints the
    robot had at that stamp (not at the exposure), with the velocity there."""
    pytest.importorskip("rosbags")
    from viscal.capture.ingest import ingest_bag
    from viscal.sim.bag import record_bag
    from viscal.sim.robot import SimRobot
    from viscal.sim.truth import sample_configurations

    d = SimRobot("robonaut-a", seed=3, day=1, head="era", time_offset=0.04)
    model = d.as_built
    record_bag(d, sample_configurations(model, 3, np.random.default_rng(5)), tmp_path / "bag",
               frame_rate=3.0, dwell=0.5)
    out = tmp_path / "m.csv"
    rep = ingest_bag(str(tmp_path / "bag"), model, str(out), in_motion=True, period=0.25,
                     seed_error=0.1)
    cs = read_set(out, model.joint_names)
    assert rep.samples == len(cs) >= 3 and isinstance(rep.refused, dict)
    dq = set_velocities(cs, model.joint_names)
    assert np.abs(dq).max() > 0.05
    saved = d._t
    try:
        for s, q in zip(cs.stamp, cs.joints):
            d._t = s - 1.0  # the bag's stamps start at 1 s
            assert np.max(np.abs(q - d.actual())) < 3e-3
    finally:
        d._t = saved


def test_simulated_camera_stamps_frames_with_its_offset_and_jitter():
    from viscal.sim.robot import SimRobot

    d = SimRobot("robonaut-a", seed=1, head="era", time_offset=0.04, stamp_jitter=0.002)
    d.sleep(1.0)
    stamps = []
    for _ in range(6):
        f = d.grab_frame()
        assert f.truth["exposure"] == d.now()
        stamps.append(f.stamp - (d.now() - 0.04))
        d.sleep(0.1)
    assert 0 < np.std(stamps) < 0.006 and abs(np.mean(stamps)) < 0.004
    plain = SimRobot("robonaut-a", seed=1, head="era")
    assert plain.grab_frame().stamp == plain.now()  # no offset: stamped at exposure
