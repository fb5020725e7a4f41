"""The board session's calibration: run it through the CLI's gates
(:func:`viscal.calibrate.gates.calibrate_checked`), keep the result as the updated
calibration, write the calibrated model, the TF YAML (:func:`viscal.calibrate.mounts.write_tf`)
and the calibrated URDF beside the set (atomically), record it in the history, and give the
page the TF (xyz m + quaternion, parent and child frames) with the texts to copy.

Modes (what is freed, the words of ``viscal calibrate --mode custom --free``):
``camera+offsets`` (default; the board demo's: the camera mount and every joint offset),
``camera`` (the mount alone), ``camera+target`` (the camera and the board mount).
Units: m, rad.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from viscal.ui.common import ConflictError, _num

MODES = {"camera+offsets": ("offsets", "camera"), "camera": ("camera",),
         "camera+target": ("camera", "target")}
DEFAULT_MODE = "camera+offsets"


def _sigma_rss(res, role: str) -> tuple[float, float]:
    """Root-sum-square standard deviation of the mount's translation (m) and rotation
    (rad) corrections in result ``res`` (NaN where not estimated)."""
    from viscal.kinematics.elements import ANGLE

    t, r = [], []
    for p in res.parameters:
        info = res.model.infos[res.model._idx(p.name)]
        if info.group != role or p.status != "free":
            continue
        (r if info.kind == ANGLE else t).append(p.sigma)
    f = lambda a: float(np.sqrt(np.sum(np.square(a)))) if a else math.nan  # noqa: E731
    return f(t), f(r)


class BoardCalibration:
    """Mixed into :class:`viscal.ui.boardsession.BoardSession`."""

    modes = tuple(MODES)

    def _cal_init(self) -> None:
        self.mode = DEFAULT_MODE
        self.groups = MODES[DEFAULT_MODE]
        self.last_result = None
        self.last_info = None

    def outliers(self) -> dict[int, str]:
        """Set row -> why the last calibration rejected it."""
        if self.last_result is None:
            return {}
        return {int(i): why for i, why in self.last_result[0].rejected}

    def result_info(self):
        return self.last_info

    def _outputs(self) -> dict[str, Path]:
        p = Path(self._need_data())
        return {"model": p.parent / f"{p.stem}.calibrated.yaml",
                "tf": p.parent / f"{p.stem}.tf.yaml",
                "urdf": p.parent / f"{p.stem}.calibrated.urdf"}

    def _record(self, res, cs) -> dict:
        from viscal.history.record import SetInfo, record
        from viscal.history.store import open_store

        robot = self.robot_id or res.initial.name
        with open_store(self.history_db) as st:
            cid = record(st, res, robot_id=robot, sets=[SetInfo.of_file(self.data, cs)])
            return {"id": cid, "robot": robot, "db": st.where}

    def calibrate(self, mode: str = DEFAULT_MODE) -> dict:
        """Calibrate the valid samples (module doc); the result becomes the updated
        calibration. Gate failures are the CLI's GateError (400 with its message)."""
        import yaml

        from viscal.calibrate.gates import calibrate_checked
        from viscal.calibrate.mounts import write_tf
        from viscal.calibrate.selection import select
        from viscal.report.summary import noise_model_lines, result_dict
        from viscal.robots import save_model
        from viscal.robots.urdf_export import export_urdf

        if mode not in MODES:
            raise ConflictError(f"unknown mode {mode!r} ({', '.join(MODES)})")
        with self.lock:
            cs = self.read()
        sel = select(self.previous, "custom", list(MODES[mode]))
        res, warnings = calibrate_checked(self.previous, cs, "custom", sel)
        out = self._outputs()
        save_model(res.model, out["model"])
        ms = write_tf(str(out["tf"]), res.model, self.previous)
        urdf = self.previous.meta.get("urdf")
        edited = export_urdf(res.model, urdf, out["urdf"]) if urdf else []
        history = self._record(res, cs)
        tf_doc = yaml.safe_load(out["tf"].read_text())
        role = "camera"
        m = ms[role]
        st, sr = _sigma_rss(res, role)
        d = result_dict(res)
        tr = next(t for t in tf_doc["transforms"] if t["role"] == role)
        info = {"mode": mode, "free": list(MODES[mode]), "n_free": res.n_free,
                "n_samples": int(cs.valid.sum()),
                "setup": self.previous.meta.get("setup", ""),
                "weighting": (res.noise_model or {}).get("weights", "none"),
                "weighting_lines": [ln.strip() for ln in noise_model_lines(res)],
                "tf": {"parent": m.parent, "child": m.child, "xyz": m.xyz.tolist(),
                       "quaternion": m.quaternion.tolist(), "rpy": m.rpy.tolist(),
                       "sigma_translation": _num(st), "sigma_rotation": _num(sr),
                       "change": m.as_dict().get("change")},
                "ros2": tr["ros2"], "ros1": tr["ros1"], "launch_py": tf_doc["launch_py"],
                "launch_yaml": tf_doc["launch_yaml"],
                "urdf_text": out["urdf"].read_text() if urdf else "",
                "files": {k: str(v) for k, v in out.items() if k != "urdf" or urdf},
                "urdf_joints_edited": edited, "history": history,
                "errors": d["errors"], "rejected": [[int(i), w] for i, w in res.rejected],
                "warnings": [str(getattr(w, "message", w)) for w in warnings],
                "seconds": d["seconds"]}
        with self.lock:
            self.updated = res.model
            self.mode, self.groups = mode, MODES[mode]
            self.last_result = (res, cs)
            self.last_info = info
            self.updated_note = (f"updated = {mode} calibration on {info['n_samples']} samples "
                                 f"(history {history['id']})")
            self.model_version += 1
            self._img_cache.clear()
            self._changed()
        return {**info, "note": self.updated_note}
