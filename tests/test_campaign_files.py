"""The fault campaign as a test: >= 1,000 seeded mutations of valid files of every kind
viscal reads (tests/campaign_gen.py), through the Python API and, for a sample, the CLI.

What must hold (issue 12): no traceback (only ViscalError subclasses escape), no case
running past 10 s, every hostile mutation (marked ``must_reject``) refused, and every
accepted case a valid file whose meaning is either unchanged or changed in a way the
docs allow (a different but plausible value). A URDF that from-urdf accepts must give a
model that the model reader reads back.
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import campaign_gen as gen
from viscal.errors import ViscalError

PER_KIND = {"model": 160, "urdf-model": 110, "configs": 120, "camera": 90, "camera-ros": 80,
            "selection": 90, "set": 120, "foreign": 120, "urdf": 130}
HANG_S = 10


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def _summary(obj):
    """A comparable digest (arrays, names) of what a reader returned."""
    from viscal.dataset import CalibrationSet
    from viscal.kinematics.model import RobotModel
    from viscal.vision.camera import PinholeCamera
    if isinstance(obj, RobotModel):
        return ("model", tuple(obj.names), obj.values.tobytes(), tuple(obj.joint_names),
                obj.joint_limits.tobytes(),
                tuple((t.follower, t.leader, t.factor) for t in obj.ties), obj.fixture.radius)
    if isinstance(obj, CalibrationSet):
        return ("set", tuple(obj.joint_names), obj.joints.tobytes(), obj.measured.tobytes(),
                obj.valid.tobytes(), tuple(sorted(obj.quality)),
                tuple(v.tobytes() for _, v in sorted(obj.quality.items())))
    if isinstance(obj, PinholeCamera):
        return ("camera", obj.width, obj.height, obj.fx, obj.fy, obj.cx, obj.cy,
                tuple(obj.distortion))
    if isinstance(obj, tuple) and len(obj) == 2 and isinstance(obj[0], np.ndarray):
        return ("configs", obj[0].tobytes(), repr(sorted(obj[1].items())))
    return repr(obj)


def _readers(tmp: Path):
    from viscal.calibrate.selection import read_selection_file, select
    from viscal.capture.configs import read_configs
    from viscal.capture.importcsv import import_csv
    from viscal.dataset import read_set
    from viscal.robots import load_model, load_robot
    from viscal.robots.urdf import model_from_urdf
    from viscal.vision.camera import load_camera
    robot = load_robot(gen.ROBOT)
    joints = robot.joint_names
    mapping = gen.foreign_mapping(joints)

    def selection(p):
        spec = read_selection_file(p)
        sel = select(robot, "custom", spec["free"], spec["fixed"], spec["ties"])
        return (tuple(sel.free), tuple((t.follower, t.leader, t.factor) for t in sel.ties))

    def urdf(p):
        m = model_from_urdf(p, "neck_camera", "arm_target")
        from viscal.robots import save_model
        from viscal.robots.modelfile import check_model
        check_model(m, str(p), "the URDF gives a model viscal would refuse")  # as from-urdf
        out = tmp / "from-urdf.yaml"
        save_model(m, out)          # refuses what it could not read back
        load_model(out)             # and indeed reads back
        return m

    return {
        "model": load_model, "urdf-model": load_model,
        "configs": lambda p: read_configs(p, joints),
        "camera": load_camera, "camera-ros": load_camera,
        "selection": selection,
        "set": lambda p: read_set(p, joints),
        "foreign": lambda p: import_csv(p, robot, mapping),
        "urdf": urdf,
    }


SUFFIX = {"set": ".csv", "foreign": ".csv", "urdf": ".urdf"}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("campaign")
    bases = gen.base_files(tmp / "base")
    readers = _readers(tmp)
    expected = {k: _summary(readers[k](tmp / "base" / name)) for k, name in (
        ("model", "model.yaml"), ("urdf-model", "urdf-model.yaml"), ("configs", "configs.yaml"),
        ("camera", "camera.yaml"), ("set", "set.csv"), ("urdf", "robot.urdf"))}
    for k in ("camera-ros", "selection", "foreign"):
        p = tmp / f"base-{k}{SUFFIX.get(k, '.yaml')}"
        p.write_bytes(bases[k])
        expected[k] = _summary(readers[k](p))
    cases = gen.cases(bases, PER_KIND)
    results = []
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for n, case in enumerate(cases):
            path = tmp / f"case{n}{SUFFIX.get(case.kind, '.yaml')}"
            path.write_bytes(case.data)
            signal.alarm(HANG_S)
            try:
                got = _summary(readers[case.kind](path))
                outcome = "same" if got == expected[case.kind] else "changed"
                detail = ""
            except ViscalError as exc:
                outcome, detail = "rejected", str(exc)
            except Hang:
                outcome, detail = "hang", ""
            except Exception as exc:  # noqa: BLE001 - what the campaign is looking for
                outcome, detail = "traceback", f"{type(exc).__name__}: {exc}"
            finally:
                signal.alarm(0)
            results.append((case, path, outcome, detail))
    finally:
        signal.signal(signal.SIGALRM, old)
    return results


def test_at_least_a_thousand_cases_over_every_kind(campaign):
    kinds = collections.Counter(c.kind for c, *_ in campaign)
    assert sum(kinds.values()) >= 1000
    assert set(kinds) == set(gen.KINDS) and min(kinds.values()) >= 80


def test_no_traceback_and_no_hang(campaign):
    bad = [(c.kind, c.op, out, detail) for c, _, out, detail in campaign
           if out in ("traceback", "hang")]
    assert not bad, f"{len(bad)} cases escaped: {bad[:10]}"


def test_hostile_mutations_are_refused(campaign):
    bad = [(c.kind, c.op, out) for c, _, out, _ in campaign
           if c.must_reject and out != "rejected"]
    assert not bad, f"{len(bad)} hostile cases accepted: {bad[:10]}"


def test_every_message_is_one_line_naming_the_file(campaign):
    for case, path, out, detail in campaign:
        if out == "rejected":
            assert "\n" not in detail, (case.kind, case.op, detail)
            # select() checks a parameter file's patterns and ties against the model after
            # the file is read (with the command line's own --free/--tie): its messages
            # quote the pattern or tie instead of naming the file
            assert detail.startswith(str(path)) or case.kind == "selection", \
                (case.kind, case.op, detail)


# What an accepted case that changed the meaning may be, by operator: a mutation that
# writes a different but valid value, or deletes a field with a documented default.
DOCUMENTED = {
    "byte-flip": "a digit or name changed to another valid one",
    "delete-line": "a whole optional line or row (a data row of a set, a tie, a quality value)",
    "duplicate-line": "a repeated data row or list item",
    "delete-key": "an optional field with a documented default (docs/model-file.md)",
    "rename-key": "a name (not a key) changed, e.g. a joint in a configuration",
    "core-tag-on-number": "!!float on a number is the same number",
    "benign-alias": "an anchor on a value changes nothing",
    "swap-headers": "two columns exchanged: a readable set (the calibration's residual "
                    "gate judges it)",
    "rename-column": "an optional or quality column renamed",
    "delete-column": "an optional column (valid, reason, stamp, source, quality) removed",
    "nan-cell": "NaN in an invalid sample or a quality column", "inf-cell": "as nan-cell",
    "empty-cell": "an empty optional cell", "huge-cell": "a quality or stamp value",
    "dm-positions": "decimetres pass the reader (0.5-7 m is plausible); the calibration's "
                    "residual gate catches them",
    "header-only": "a set file with no samples is an empty set (docs/calibration-set.md)",
    "truncate": "a cut inside a text value or after the last data row",
    "truncate-at-line-end": "a cut after a complete data row or list item",
    "null-for-number": "an optional number (distortion, baseline)",
    "nan": "an optional number", "inf": "an optional number",
    "list-for-number": "an optional list", "map-for-number": "an optional mapping",
    "bool-for-number": "an optional value", "text-for-number": "a text field",
    "units-field": "configuration units",
    "lower=scaled": "limits beyond 2 pi are refused; small ones stay valid radians",
    "rpy=scaled": "an rpy angle that stays within 2 pi",
    "delete-<limit>": "a joint outside the chains", "delete-<origin>": "a zero origin",
    "rename-link": "a link outside the chains", "axis=0 0 0": "a joint outside the chains",
    "type=floating": "a joint outside the chains", "type=bogus": "a joint outside the chains",
    "delete-<child>": "a joint outside the chains", "bom": "a BOM is dropped",
    "crlf": "CRLF line ends",
}


def test_accepted_changes_are_documented(campaign):
    bad = [(c.kind, c.op) for c, _, out, _ in campaign if out == "changed"
           and (c.op not in DOCUMENTED or c.must_reject)]
    assert not bad, f"undocumented accepted changes: {collections.Counter(bad)}"


def test_report_counts(campaign, capsys):
    table = collections.defaultdict(collections.Counter)
    for case, _, out, _ in campaign:
        table[case.kind][out] += 1
    with capsys.disabled():
        print("\ncampaign: kind, cases, rejected, accepted unchanged, accepted changed")
        for kind in gen.KINDS:
            t = table[kind]
            print(f"  {kind:11s} {sum(t.values()):5d} {t['rejected']:5d} {t['same']:5d} "
                  f"{t['changed']:5d}")
    assert table


def _viscal() -> str:
    return str(Path(sys.executable).with_name("viscal"))


def _cli_args(case, path, tmp):
    if case.kind in ("model", "urdf-model"):
        return ["model", "show", str(path)]
    if case.kind == "urdf":
        return ["model", "from-urdf", str(path), "--camera-link", "neck_camera",
                "--target-link", "arm_target", "-o", str(tmp / "cli-out.yaml")]
    if case.kind == "foreign":
        m = ",".join(f"{k}={v}" for k, v in gen.foreign_mapping(
            __import__("viscal.robots", fromlist=["load_robot"]).load_robot(gen.ROBOT)
            .joint_names).items())
        return ["import-csv", str(path), "--robot", gen.ROBOT, "--map", m,
                "-o", str(tmp / "cli-out.csv")]
    return None


def test_a_sample_through_the_cli(campaign, tmp_path):
    """Rejected cases through the real command: exit 2, one line on stderr, no Traceback."""
    rejected = [(c, p) for c, p, out, _ in campaign if out == "rejected"]
    picked, seen = [], set()
    for c, p in rejected:
        if _cli_args(c, p, tmp_path) and (c.kind, c.op) not in seen:
            seen.add((c.kind, c.op))
            picked.append((c, p))
    picked = picked[::max(1, len(picked) // 12)][:12]
    assert len(picked) >= 8
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    for case, path in picked:
        r = subprocess.run([_viscal(), *_cli_args(case, path, tmp_path)], capture_output=True,
                           text=True, timeout=60, env=env)
        assert r.returncode == 2, (case.kind, case.op, r.stderr)
        assert "Traceback" not in r.stderr
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        assert len(lines) == 1, (case.kind, case.op, r.stderr)
