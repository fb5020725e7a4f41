"""The corner residual: detected board-corner pixels against the board corners moved by the
predicted board-in-camera pose and projected through the camera model with its distortion
(robot_calibration's chain3d-to-camera2d cost, with each view's robot error modelled).

For view ``i`` the kinematic model predicts the board pose ``(R_i, t_i)`` in the eye frame
(:meth:`~viscal.kinematics.model.RobotModel.predict`). A per-view *nuisance* pose
``n_i = (dt_i, w_i)`` (m, rad; eye frame) stands for the robot's error in that view -- the
error every corner of the view shares, which a fit with the robot's pose taken as exact
would spread over the mounts. Corner ``j`` (``b_j``, board frame, m) is then seen at

    P_ij = exp([w_i]) R_i b_j + t_i + dt_i                       (m, eye frame)
    u_ij = fx * xd + cx,  v_ij = fy * yd + cy                     (px)

``(xd, yd)`` the plumb_bob distortion (k1, k2, p1, p2, k3) of ``(X/Z, Y/Z)`` -- the same
model as :meth:`viscal.vision.camera.PinholeCamera.project`. The residual is
``(u_ij, v_ij) - (u, v)_detected`` (px). The intrinsics vector is ``(fx, fy, cx, cy, k1, k2,
p1, p2, k3)`` (:data:`INTRINSICS`).

Every Jacobian is analytic: with respect to the model's free parameters (through the
model's ``d_params`` and its eye-frame rotation derivative ``d_rot_params``, ``dR = [w_f]x R``),
to the nuisance pose (``dP/d dt = I``, ``dP/dw = -[exp([w]) R b]x J_l(w)``, ``J_l`` the
left Jacobian of SO(3)), and to the intrinsics. All arrays are vectorised over corners.
"""

from __future__ import annotations

import numpy as np

INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of rotation vectors (N, 3) rad (Rodrigues)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    return np.eye(3) + a * k + b * (k @ k)


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobians (N, 3, 3) of SO(3) at rotation vectors ``w`` (N, 3):
    ``exp([w + e]) = exp([J_l(w) e]) exp([w])`` to first order in ``e``."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    c = np.where(small, 1.0 / 6.0 - th ** 2 / 120.0, (ths - np.sin(ths)) / ths ** 3)
    return np.eye(3) + b * k + c * (k @ k)


def project(intr: np.ndarray, points: np.ndarray, jacobian: bool = False):
    """Pixels (M, 2) of eye-frame points (M, 3) through intrinsics ``intr`` (9,)
    (:data:`INTRINSICS`) and, with ``jacobian``, ``d uv / d P`` (M, 2, 3) and
    ``d uv / d intr`` (M, 2, 9). Points at or behind the camera give NaN pixels."""
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = intr
    X, Y, Z = points[:, 0], points[:, 1], points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = np.where(Z > 0, 1.0 / Z, np.nan)
    x, y = X * iz, Y * iz
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=-1)
    if not jacobian:
        return uv, None, None
    dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    dxx = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
    dxy = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
    dyx = dxy
    dyy = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
    m = len(points)
    dn = np.zeros((m, 2, 3))  # d (x, y) / d P
    dn[:, 0, 0], dn[:, 0, 2] = iz, -x * iz
    dn[:, 1, 1], dn[:, 1, 2] = iz, -y * iz
    dd = np.empty((m, 2, 2))  # d (u, v) / d (x, y)
    dd[:, 0, 0], dd[:, 0, 1] = fx * dxx, fx * dxy
    dd[:, 1, 0], dd[:, 1, 1] = fy * dyx, fy * dyy
    d_p = dd @ dn
    d_i = np.zeros((m, 2, 9))
    d_i[:, 0, 0], d_i[:, 1, 1] = xd, yd
    d_i[:, 0, 2], d_i[:, 1, 3] = 1.0, 1.0
    d_i[:, 0, 4:] = fx * np.stack([x * r2, x * r2 * r2, 2.0 * x * y, r2 + 2.0 * x * x,
                                   x * r2 ** 3], axis=-1)
    d_i[:, 1, 4:] = fy * np.stack([y * r2, y * r2 * r2, r2 + 2.0 * y * y, 2.0 * x * y,
                                   y * r2 ** 3], axis=-1)
    return uv, d_p, d_i


def corner_points(view: np.ndarray, board: np.ndarray, rot: np.ndarray, pos: np.ndarray,
                  nuisance: np.ndarray | None):
    """Eye-frame corners (M, 3): ``exp([w_i]) R_i b_j + t_i + dt_i`` for corners ``board``
    (M, 3) of views ``view`` (M,), board poses ``rot`` (N, 3, 3), ``pos`` (N, 3) and
    nuisance poses (N, 6) ``(dt, w)`` (None: zero). Also returns ``exp([w]) R`` (N, 3, 3)."""
    er = rot if nuisance is None else so3_exp(nuisance[:, 3:]) @ rot
    shift = pos if nuisance is None else pos + nuisance[:, :3]
    return np.einsum("mij,mj->mi", er[view], board) + shift[view], er


class CornerResidual:
    """The corner member of the residual family for one set of detections: ``view``
    (M,) each corner's view (0..N-1), ``board`` (M, 3) m, ``uv`` (M, 2) px."""

    name = "corners"

    def __init__(self, view: np.ndarray, board: np.ndarray, uv: np.ndarray):
        self.view = np.asarray(view, dtype=int)
        self.board = np.asarray(board, dtype=float)
        self.uv = np.asarray(uv, dtype=float)

    def applies(self, data) -> bool:
        return data.rot is not None and len(self.view) > 0

    def evaluate(self, rot, pos, intr, nuisance=None, d_rot=None, d_pos=None,
                 jacobian: bool = False):
        """Residuals (M, 2) px at board poses ``rot`` (N, 3, 3), ``pos`` (N, 3) m, intrinsics
        ``intr`` (9,) and nuisance poses (N, 6); with ``jacobian`` also a dict of Jacobians:
        ``model`` (M, 2, F) through the poses' derivatives ``d_rot`` (N, 3, F) (eye-frame
        rotation vector per unit parameter) and ``d_pos`` (N, 3, F) (m per unit),
        ``nuisance`` (M, 2, 6) (each corner's own view's six) and ``intrinsics`` (M, 2, 9)."""
        v = self.view
        pts, er = corner_points(v, self.board, rot, pos, nuisance)
        uv, d_p, d_i = project(intr, pts, jacobian)
        r = uv - self.uv
        if not jacobian:
            return r, None
        rb = np.einsum("mij,mj->mi", er[v], self.board)  # exp([w]) R b
        jac = {"intrinsics": d_i}
        if d_rot is not None:
            # dP/dx_f = exp([w]) (w_f x R b) + dt_f = -exp([w]) [R b]x w_f + dt_f
            rb0 = np.einsum("mij,mj->mi", rot[v], self.board)
            e = np.broadcast_to(np.eye(3), (len(v), 3, 3)) if nuisance is None else \
                so3_exp(nuisance[:, 3:])[v]
            dp = d_pos[v] - e @ (skew(rb0) @ d_rot[v])
            jac["model"] = d_p @ dp
        jl = np.broadcast_to(np.eye(3), (len(v), 3, 3)) if nuisance is None else \
            left_jacobian(nuisance[:, 3:])[v]
        dn = np.concatenate([np.broadcast_to(np.eye(3), (len(v), 3, 3)),
                             -skew(rb) @ jl], axis=2)
        jac["nuisance"] = d_p @ dn
        return r, jac
