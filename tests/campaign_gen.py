"""The fault campaign's corpus: seeded mutations of valid viscal input files.

Every file kind viscal reads gets a valid base file built by viscal itself (a model of
Robonaut Unit A, a URDF-joint model, a configuration list, our camera YAML and a ROS
camera_info, a parameter selection, a calibration set, a foreign table for import-csv and
a URDF), and each mutation operator below rewrites it the way a new user, a broken editor
or a cut-off copy would. :func:`cases` yields them deterministically from a seed.

``must_reject`` marks operators whose result is never a legitimate file of that kind
(hostile YAML, bytes that are not UTF-8, degrees for radians, ...): the campaign asserts
those are refused. The others may be accepted when the result is still a valid file
(a flipped digit is a different but plausible number): the campaign classifies them.
"""

from __future__ import annotations

import math
import random
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROBOT = "robonaut-a"


@dataclass
class Case:
    kind: str
    op: str
    data: bytes
    must_reject: bool = False


# ----------------------------------------------------------------------- base files

def base_files(folder: Path) -> dict[str, bytes]:
    """Valid files of every kind, written by viscal's own writers."""
    from viscal.capture.configs import write_configs
    from viscal.dataset import CalibrationSet, write_set
    from viscal.robots import load_robot, save_model
    from viscal.robots.convert import urdf_from_dh
    from viscal.robots.urdf import model_from_urdf
    from viscal.vision.camera import PinholeCamera, save_camera

    folder.mkdir(parents=True, exist_ok=True)
    m = load_robot(ROBOT)
    out: dict[str, bytes] = {}
    save_model(m, folder / "model.yaml")
    out["model"] = (folder / "model.yaml").read_bytes()
    urdf = urdf_from_dh(m)
    (folder / "robot.urdf").write_text(urdf)
    out["urdf"] = urdf.encode()
    save_model(model_from_urdf(folder / "robot.urdf", "neck_camera", "arm_target"),
               folder / "urdf-model.yaml")
    out["urdf-model"] = (folder / "urdf-model.yaml").read_bytes()
    rng = np.random.default_rng(5)
    lo, hi = m.joint_limits[:, 0], m.joint_limits[:, 1]
    q = lo + (hi - lo) * rng.uniform(0.3, 0.7, (6, len(m.joint_names)))
    write_configs(folder / "configs.yaml", m.joint_names, q, {"robot": ROBOT})
    out["configs"] = (folder / "configs.yaml").read_bytes()
    save_camera(folder / "camera.yaml", PinholeCamera(640, 480, 525.0, 524.0, 319.5, 239.5,
                                                      (0.01, -0.02, 0.0, 0.0, 0.0), "eye"),
                baseline=0.07)
    out["camera"] = (folder / "camera.yaml").read_bytes()
    out["camera-ros"] = ROS_CAMERA.encode()
    out["selection"] = SELECTION.encode()
    pts = m.predict(q).points
    cs = CalibrationSet.from_arrays(m.joint_names, q, pts, quality={"rms": np.full(len(q), 1e-3)},
                                    source=[f"f{i}" for i in range(len(q))],
                                    meta={"robot": ROBOT})
    write_set(folder / "set.csv", cs)
    out["set"] = (folder / "set.csv").read_bytes()
    rot = rng.uniform(-0.5, 0.5, (len(q), 3))
    head = ["id", *[f"q{k}" for k in range(len(m.joint_names))], "px", "py", "pz",
            "ox", "oy", "oz"]
    rows = [",".join(head)] + [",".join([str(i), *map(_num, q[i]), *map(_num, pts[i]),
                                        *map(_num, rot[i])]) for i in range(len(q))]
    out["foreign"] = ("\n".join(rows) + "\n").encode()
    return out


def foreign_mapping(joint_names: list[str]) -> dict[str, str]:
    """The --map of the foreign table."""
    return {**{n: f"q{k}" for k, n in enumerate(joint_names)}, "x": "px", "y": "py",
            "z": "pz", "rx": "ox", "ry": "oy", "rz": "oz"}


ROS_CAMERA = """image_width: 640
image_height: 480
camera_name: head_left
camera_matrix:
  rows: 3
  cols: 3
  data: [520.5, 0.0, 321.2, 0.0, 519.8, 241.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.12, 0.05, 0.001, -0.0005, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [510.0, 0.0, 320.0, 0.0, 0.0, 510.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

SELECTION = """free: [offsets, arm.*.a, neck.*.d]
fixed: [arm.wrist_yaw.theta]
ties:
- arm.shoulder_pitch.a = -arm.shoulder_roll.a
- neck.pitch.d = 0.5*neck.yaw.d
"""

YAML_KINDS = ("model", "urdf-model", "configs", "camera", "camera-ros", "selection")
CSV_KINDS = ("set", "foreign")
KINDS = (*YAML_KINDS, *CSV_KINDS, "urdf")


# ----------------------------------------------------------------------- operators

_NUMBER = re.compile(r"(?<![\w.\-])-?\d+\.\d+(?:e[-+]?\d+)?(?![\w.])")


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _join(lines: list[bytes]) -> bytes:
    return b"\n".join(lines)


def _pick_number(rng: random.Random, text: str):
    spots = list(_NUMBER.finditer(text))
    return rng.choice(spots) if spots else None


def _replace_number(rng, data: bytes, new) -> bytes | None:
    text = data.decode()
    m = _pick_number(rng, text)
    if m is None:
        return None
    value = new(float(m.group(0))) if callable(new) else new
    return (text[:m.start()] + value + text[m.end():]).encode()


def _scale_numbers(data: bytes, factor: float, where=None) -> bytes:
    text = data.decode()

    def sub(m):
        return repr(float(m.group(0)) * factor)
    if where is None:
        return _NUMBER.sub(sub, text).encode()
    return where(text, sub).encode()


ALIAS_BOMB = ("bomb0: &b0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"bomb{k}: &b{k} [{', '.join([f'*b{k - 1}'] * 9)}]\n" for k in range(1, 7)))


def _yaml_ops() -> list[tuple[str, bool, object]]:
    """(name, must_reject, f(rng, data) -> bytes | None) for the YAML kinds."""

    def key_lines(data):
        return [i for i, l in enumerate(_lines(data)) if re.match(rb"\s*-?\s*[\w.\-]+:", l)]

    def delete_key(rng, data):
        lines = _lines(data)
        text = data.decode()
        flow = list(re.finditer(r"[{,]\s*([\w\-]+): [^,}\n]+", text))
        if flow and rng.random() < 0.5:  # a key of a flow mapping {a: 1, b: 2}
            m = rng.choice(flow)
            keep = m.group(0)[0] if m.group(0)[0] == "{" else ""
            return (text[:m.start()] + keep + text[m.end():]).replace("{, ", "{").encode()
        idx = key_lines(data)
        if not idx:
            return None
        i = rng.choice(idx)
        line = lines[i]
        if re.match(rb"\s*- ", line):  # first key of a list item: keep the dash
            indent = line.index(b"-")
            rest = lines[i + 1] if i + 1 < len(lines) else b""
            if re.match(rb"\s+[\w.\-]+:", rest):
                lines[i + 1] = b" " * indent + b"- " + rest.lstrip()
            del lines[i]
        else:
            del lines[i]
        return _join(lines)

    def rename_key(rng, data):
        text = data.decode()
        keys = list(re.finditer(r"(?m)(^\s*-?\s*|[{,]\s*)([A-Za-z_][\w\-]*)(?=:)", text))
        if not keys:
            return None
        m = rng.choice(keys)
        new = rng.choice([m.group(2) + "x", m.group(2)[:-1], m.group(2).upper(), "zz"])
        return (text[:m.start(2)] + new + text[m.end(2):]).encode()

    def duplicate_key(rng, data):
        text = data.decode()
        flow = list(re.finditer(r"\{([\w\-]+: [^,}\n]+)", text))
        if flow and rng.random() < 0.5:
            m = rng.choice(flow)
            return (text[:m.end()] + ", " + m.group(1) + text[m.end():]).encode()
        lines = _lines(data)
        idx = [i for i in key_lines(data) if not re.match(rb"\s*- ", lines[i])
               and not lines[i].rstrip().endswith(b":")]
        if not idx:
            return None
        i = rng.choice(idx)
        lines.insert(i + 1, lines[i])
        return _join(lines)

    def value(v):
        return lambda rng, data: _replace_number(rng, data, v)

    def units(factor):
        return lambda rng, data: _scale_numbers(data, factor)

    def deep(rng, data):
        n = rng.choice([70, 200, 500, 5000])
        return _replace_number(rng, data, "[" * n + "]" * n)

    def bomb(rng, data):
        return ALIAS_BOMB.encode() + data

    def benign_alias(rng, data):
        text = data.decode()
        m = re.search(r"(?m)^(\s*)(name|description|robot|free): (.+)$", text)
        if m is None:
            return None
        return (text[:m.start(3)] + "&n " + text[m.start(3):]).encode()

    def tagged(tag):
        def f(rng, data):
            return _replace_number(rng, data, lambda v: f"{tag} {v!r}")
        return f

    def complex_key(rng, data):
        lines = _lines(data)
        idx = [i for i in key_lines(data) if not re.match(rb"\s*- ", lines[i])]
        if not idx:
            return None
        i = rng.choice(idx)
        indent = len(lines[i]) - len(lines[i].lstrip())
        lines.insert(i, b" " * indent + b"? [a, b]\n" + b" " * indent + b": 1")
        return _join(lines)

    def wrong_unit_text(rng, data):
        text = data.decode()
        if "units:" not in text:
            return None
        return re.sub(r"units: .*", rng.choice(["units: mm, deg", "units: cm", "units: deg"]),
                      text, count=1).encode()

    return [
        ("delete-key", False, delete_key),
        ("rename-key", False, rename_key),
        ("duplicate-key", True, duplicate_key),
        ("nan", False, value(".nan")),
        ("inf", False, value("-.inf")),
        ("huge-int", True, value("9" * 400)),
        ("huge-float", True, value("1.0e999")),
        ("text-for-number", False, value("abc")),
        ("list-for-number", False, value("[1]")),
        ("map-for-number", False, value("{a: 1}")),
        ("bool-for-number", False, value("true")),
        ("null-for-number", False, value("null")),
        ("float-tag-on-text", True, value("!!float abc")),
        ("python-tag", True, value("!!python/object/apply:os.system ['true']")),
        ("python-name-tag", True, value("!!python/name:os.system")),
        ("local-tag", True, value("!foo 1")),
        ("binary-tag", True, value("!!binary aGVsbG8=")),
        ("set-tag", True, value("!!set {a, b}")),
        ("core-tag-on-number", False, tagged("!!float")),
        ("undefined-alias", True, value("*nowhere")),
        ("deep-nesting", True, deep),
        ("alias-bomb", True, bomb),
        ("benign-alias", False, benign_alias),
        ("complex-key", True, complex_key),
        ("units-field", False, wrong_unit_text),
    ]


def _csv_ops(kind: str) -> list[tuple[str, bool, object]]:
    def table(data):
        lines = data.decode().split("\n")
        head = next(i for i, l in enumerate(lines) if l and not l.startswith("#"))
        return lines, head

    def column_op(f):
        def g(rng, data):
            lines, head = table(data)
            cols = lines[head].split(",")
            k = rng.randrange(len(cols))
            out = lines[:head]
            for i, l in enumerate(lines[head:]):
                if not l:
                    out.append(l)
                    continue
                cells = _split_csv(l)
                cells = f(rng, cells, k, i == 0)
                if cells is None:
                    return None
                out.append(",".join(cells))
            return "\n".join(out).encode()
        return g

    def delete_column(rng, cells, k, is_head):
        return cells[:k] + cells[k + 1:]

    def duplicate_column(rng, cells, k, is_head):
        return cells[:k + 1] + [cells[k]] + cells[k + 1:]

    def rename_column(rng, cells, k, is_head):
        return cells[:k] + [cells[k] + "_x"] + cells[k + 1:] if is_head else cells

    def swap_headers(rng, data):
        lines, head = table(data)
        cols = lines[head].split(",")
        a, b = rng.sample(range(len(cols)), 2)
        cols[a], cols[b] = cols[b], cols[a]
        lines[head] = ",".join(cols)
        return "\n".join(lines).encode()

    def header_only(rng, data):
        lines, head = table(data)
        return "\n".join(lines[:head + 1] + [""]).encode()

    def cell(v):
        def f(rng, data):
            lines, head = table(data)
            i = rng.randrange(head + 1, len(lines) - 1)
            cells = _split_csv(lines[i])
            numeric = [k for k, c in enumerate(cells) if _NUMBER.fullmatch(c)]
            if not numeric:
                return None
            k = rng.choice(numeric)
            cells[k] = v if isinstance(v, str) else v(float(cells[k]))
            lines[i] = ",".join(cells)
            return "\n".join(lines).encode()
        return f

    def scale_columns(names, factor):
        def f(rng, data):
            lines, head = table(data)
            cols = lines[head].split(",")
            ks = [k for k, c in enumerate(cols) if c in names(cols)]
            for i in range(head + 1, len(lines)):
                if not lines[i]:
                    continue
                cells = _split_csv(lines[i])
                for k in ks:
                    cells[k] = _num(float(cells[k]) * factor)
                lines[i] = ",".join(cells)
            return "\n".join(lines).encode()
        return f

    xyz = (lambda cols: {"x", "y", "z"}) if kind == "set" else (lambda cols: {"px", "py", "pz"})
    joints = (lambda cols: {c for c in cols if c.startswith(("arm.", "neck."))}) \
        if kind == "set" else (lambda cols: {c for c in cols if re.fullmatch(r"q\d+", c)})
    rot = lambda cols: {"ox", "oy", "oz"}  # noqa: E731
    ops = [
        ("delete-column", False, column_op(delete_column)),
        ("duplicate-column", True, column_op(duplicate_column)),
        ("rename-column", False, column_op(rename_column)),
        ("swap-headers", False, swap_headers),
        ("header-only", kind == "foreign", header_only),
        ("nan-cell", False, cell("nan")),
        ("inf-cell", False, cell("inf")),
        ("huge-cell", False, cell("9" * 400)),
        ("text-cell", True, cell("abc")),
        ("empty-cell", False, cell("")),
        ("mm-positions", True, scale_columns(xyz, 1000.0)),
        ("cm-positions", True, scale_columns(xyz, 100.0)),
        ("dm-positions", False, scale_columns(xyz, 10.0)),
        ("degree-joints", True, scale_columns(joints, 180 / math.pi)),
    ]
    if kind == "foreign":
        ops.append(("degree-orientations", True, scale_columns(rot, 180 / math.pi)))
    return ops


def _split_csv(line: str) -> list[str]:
    import csv
    return next(csv.reader([line]))


def _urdf_ops() -> list[tuple[str, bool, object]]:
    def attr(name, new, must):
        def f(rng, data):
            text = data.decode()
            spots = list(re.finditer(rf'\b{name}="([^"]*)"', text))
            spots = [m for m in spots if name != "xyz" or "<origin" in
                     text[text.rfind("<", 0, m.start()):m.start()]]
            if not spots:
                return None
            m = rng.choice(spots)
            old = m.group(1)
            value = new(old) if callable(new) else new
            return (text[:m.start(1)] + value + text[m.end(1):]).encode()
        return (f"{name}={new if isinstance(new, str) else 'scaled'}", must, f)

    def scaled(factor):
        return lambda old: " ".join(repr(float(v) * factor) for v in old.split())

    def delete_tag(tag):
        def f(rng, data):
            text = data.decode()
            spots = list(re.finditer(rf"<{tag}\b[^>]*/>", text))
            if not spots:
                return None
            m = rng.choice(spots)
            return (text[:m.start()] + text[m.end():]).encode()
        return (f"delete-<{tag}>", False, f)

    def duplicate_joint(rng, data):
        text = data.decode()
        spots = list(re.finditer(r"<joint\b.*?</joint>", text, re.S))
        m = rng.choice(spots)
        return (text[:m.end()] + "\n" + m.group(0) + text[m.end():]).encode()

    def rename_link(rng, data):
        text = data.decode()
        spots = list(re.finditer(r'link="([^"]+)"', text))
        m = rng.choice(spots)
        return (text[:m.start(1)] + m.group(1) + "_x" + text[m.end(1):]).encode()

    return [
        attr("lower", "abc", True), attr("lower", "nan", True), attr("upper", "inf", True),
        attr("upper", "-inf", True), attr("lower", scaled(180 / math.pi), False),
        attr("rpy", scaled(180 / math.pi), False), attr("rpy", "1 2", True),
        attr("xyz", scaled(1000.0), True), attr("xyz", scaled(100.0), True),
        attr("xyz", "nan 0 0", True), attr("axis", "0 0 0", False),
        attr("type", "floating", False), attr("type", "bogus", False),
        delete_tag("limit"), delete_tag("origin"), delete_tag("child"),
        ("duplicate-joint", True, duplicate_joint), ("rename-link", False, rename_link),
    ]


def _byte_ops(kind: str) -> list[tuple[str, bool, object]]:
    text_kind = kind != "urdf"

    def truncate(rng, data):
        return data[:rng.randrange(1, len(data) - 1)]

    def truncate_line(rng, data):
        ends = [m.end() for m in re.finditer(rb"\n", data)][:-1]
        return data[:rng.choice(ends)]

    def flip(rng, data):
        b = bytearray(data)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        return bytes(b)

    def non_utf8(rng, data):
        i = rng.randrange(len(data))
        return data[:i] + b"\xff\xfe" + data[i:]

    def binary(rng, data):
        return bytes(rng.randrange(256) for _ in range(rng.choice([1, 64, 4096]))) + b"\xff"

    def delete_line(rng, data):
        lines = _lines(data)
        del lines[rng.randrange(len(lines) - 1)]
        return _join(lines)

    def duplicate_line(rng, data):
        lines = _lines(data)
        i = rng.randrange(len(lines) - 1)
        lines.insert(i, lines[i])
        return _join(lines)

    def nul(rng, data):
        i = rng.randrange(len(data))
        return data[:i] + b"\x00" + data[i:]

    return [
        ("truncate", kind == "model", truncate),
        ("truncate-at-line-end", kind in ("model", "urdf"), truncate_line),
        ("byte-flip", False, flip),
        ("non-utf8", True, non_utf8),
        ("binary", True, binary),
        ("nul-byte", True, nul),
        ("delete-line", False, delete_line),
        ("duplicate-line", False, duplicate_line),
        ("bom", False, lambda rng, data: b"\xef\xbb\xbf" + data),
        ("crlf", False, lambda rng, data: data.replace(b"\n", b"\r\n")),
        ("empty", True, lambda rng, data: b""),
    ] if text_kind else [
        ("truncate", True, truncate), ("truncate-at-line-end", True, truncate_line),
        ("byte-flip", False, flip), ("non-utf8", True, non_utf8), ("binary", True, binary),
        ("delete-line", False, delete_line), ("duplicate-line", False, duplicate_line),
        ("bom", False, lambda rng, data: b"\xef\xbb\xbf" + data),
        ("crlf", False, lambda rng, data: data.replace(b"\n", b"\r\n")),
        ("empty", True, lambda rng, data: b""),
    ]


def _unit_ops(kind: str) -> list[tuple[str, bool, object]]:
    """Wrong units over a whole YAML file: every number scaled."""
    if kind in ("model", "urdf-model"):
        return [("cm-lengths", True, _scale_lengths(100.0)), ("dm-lengths", True, _scale_lengths(10.0)),
                ("mm-lengths", True, _scale_lengths(1000.0)), ("degree-angles", True, _scale_angles)]
    if kind == "configs":
        return [("degree-angles", True, lambda rng, data: _scale_numbers(data, 180 / math.pi))]
    return []


_LENGTH_KEYS = r"(?:d|a|x|y|z|xyz)"
_ANGLE_KEYS = r"(?:theta|alpha|rx|ry|rz|rpy|limits)"


def _scale_keys(keys: str, factor: float):
    def f(rng, data):
        text = data.decode()

        def sub_value(m):
            return m.group(1) + _NUMBER.sub(lambda n: repr(float(n.group(0)) * factor), m.group(2))
        return re.sub(rf"(\b{keys}: )(\[[^\]]*\]|[^,}}\n]+)", sub_value, text).encode()
    return f


def _scale_lengths(factor):
    return _scale_keys(_LENGTH_KEYS, factor)


_scale_angles = _scale_keys(_ANGLE_KEYS, 180 / math.pi)


def operators(kind: str) -> list[tuple[str, bool, object]]:
    ops = _byte_ops(kind)
    if kind in YAML_KINDS:
        ops = ops + _yaml_ops() + _unit_ops(kind)
    elif kind in CSV_KINDS:
        ops = ops + _csv_ops(kind)
    else:
        ops = ops + _urdf_ops()
    return ops


def cases(bases: dict[str, bytes], per_kind: dict[str, int], seed: int = 12) -> list[Case]:
    """``per_kind[kind]`` cases of every kind: every operator in turn, seeded."""
    out = []
    for kind, n in per_kind.items():
        rng = random.Random(f"{seed}:{kind}")
        ops = operators(kind)
        k = 0
        tries = 0
        while sum(c.kind == kind for c in out) < n and tries < 20 * n:
            name, must, f = ops[k % len(ops)]
            k += 1
            tries += 1
            data = f(rng, bases[kind])
            if data is None or data == bases[kind] and name not in ("bom", "crlf"):
                continue
            out.append(Case(kind, name, data, must))
    return out


def _num(v) -> str:
    return repr(float(v))
