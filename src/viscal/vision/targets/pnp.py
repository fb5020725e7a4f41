"""Board pose from corners: PnP, Levenberg-Marquardt refinement and the pose covariance.

The pose is ``x_camera = R x_board + t`` (camera optical frame: x right, y down, z forward;
board frame: :mod:`viscal.vision.targets.geometry`). It is parameterised as the 6-vector
``(t_x, t_y, t_z, r_x, r_y, r_z)``: position of the board origin in m, then the rotation
vector of ``R`` (axis times angle, rad) -- the set file's ``x, y, z`` and ``rx, ry, rz``.

Covariance: with Gaussian corner noise of ``sigma`` px per image coordinate, the
least-squares pose has ``Cov = sigma^2 (J^T J)^-1``, ``J`` the (2N, 6) Jacobian of the
projected corners. Two forms are given, both 6x6 in (m, rad), position first:

* ``cov`` -- of ``(dt, dtheta)`` in the **camera frame**: ``dt`` the position error and
  ``dtheta = log(R_measured R_true^T)`` the small rotation that takes the true orientation
  to the measured one, as a rotation vector in the camera frame. Free of the rotation
  vector's branch at pi (a board facing the camera is about half a turn from the camera
  frame) -- the form a calibration's rotation residual should be weighted with.
* ``cov_rotvec`` -- of the six numbers ``(t, r)`` themselves (OpenCV's ``projectPoints``
  Jacobian is with respect to ``r``); ``cov = A cov_rotvec A^T`` with
  ``A = diag(I, J_l(r))``, ``J_l`` the left Jacobian of SO(3) (:func:`left_jacobian`).

At the true pose and the true corner noise ``cov`` is the Cramer-Rao bound of the pose
given the corners (:func:`cramer_rao`).
``sigma`` is given (the board file's ``corner_sigma``) or estimated from the residuals,
``sqrt(sum r^2 / (2N - 6))``.
"""

from __future__ import annotations

import numpy as np

from viscal.vision.camera import PinholeCamera


def _cv_camera(camera: PinholeCamera):
    return camera.K, (camera._dist5() if camera.has_distortion else np.zeros(5))


def projection_jacobian(object_points: np.ndarray, position: np.ndarray, rotvec: np.ndarray,
                        camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """(projected corners (N, 2) px, Jacobian (2N, 6) px per (m, rad)) of board points
    ``object_points`` (N, 3) at the pose ``(position, rotvec)``; Jacobian columns in the
    order position xyz, rotation vector xyz; rows u0, v0, u1, v1, ..."""
    import cv2

    K, dist = _cv_camera(camera)
    img, jac = cv2.projectPoints(np.asarray(object_points, float).reshape(-1, 1, 3),
                                 np.asarray(rotvec, float), np.asarray(position, float), K, dist)
    return img.reshape(-1, 2), np.hstack([jac[:, 3:6], jac[:, 0:3]])


def left_jacobian(rotvec: np.ndarray) -> np.ndarray:
    """The left Jacobian (3, 3) of SO(3) at ``rotvec``: ``exp(r + dr) = exp(J_l dr) exp(r)``
    to first order."""
    r = np.asarray(rotvec, float)
    th = float(np.linalg.norm(r))
    k = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    if th < 1e-6:
        return np.eye(3) + k / 2 + k @ k / 6
    return np.eye(3) + (1 - np.cos(th)) / th ** 2 * k + (th - np.sin(th)) / th ** 3 * k @ k


def to_camera_frame(cov_rotvec: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """``cov`` (see the module doc) from ``cov_rotvec`` at the rotation vector ``rotvec``."""
    a = np.eye(6)
    a[3:, 3:] = left_jacobian(rotvec)
    return a @ cov_rotvec @ a.T


def rotation_error(rotvec: np.ndarray, rotvec_true: np.ndarray) -> np.ndarray:
    """``log(R R_true^T)`` (3,) rad, camera frame: the error ``cov`` describes."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_rotvec(rotvec) * Rotation.from_rotvec(rotvec_true).inv()).as_rotvec()


def covariance(jacobian: np.ndarray, sigma: float) -> np.ndarray:
    """``sigma^2 (J^T J)^-1`` (6, 6); NaN where J^T J is singular."""
    jtj = jacobian.T @ jacobian
    scale = np.sqrt(np.diag(jtj))
    if not np.all(scale > 0):
        return np.full((6, 6), np.nan)
    n = jtj / np.outer(scale, scale)  # equilibrated: conditioning independent of units
    if np.linalg.cond(n) > 1e12:
        return np.full((6, 6), np.nan)
    return sigma ** 2 * np.linalg.inv(n) / np.outer(scale, scale)


def cramer_rao(object_points: np.ndarray, position: np.ndarray, rotvec: np.ndarray,
               camera: PinholeCamera, sigma: float) -> np.ndarray:
    """The Cramer-Rao bound (6, 6) of ``(dt, dtheta)`` (camera frame, module doc) from
    these corners with independent Gaussian noise ``sigma`` px per coordinate, at the
    given (true) pose."""
    c = covariance(projection_jacobian(object_points, position, rotvec, camera)[1], sigma)
    return to_camera_frame(c, rotvec)


def _refined(obj, img, K, dist, r0, t0, camera) -> tuple:
    """(cost, rotvec, position, residuals, Jacobian) of a PnP start refined by LM."""
    import cv2

    r, t = cv2.solvePnPRefineLM(obj, img, K, dist, r0.copy(), t0.copy(),
                                (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12))
    proj, jac = projection_jacobian(obj[:, 0], t.ravel(), r.ravel(), camera)
    res = img[:, 0] - proj
    return float(np.sum(res ** 2)), r.ravel(), t.ravel(), res, jac


def _square_starts(obj, img, K, dist):
    """IPPE_SQUARE's two poses of a square's four corners (any square in the board plane:
    it is solved centred, in OpenCV's corner order, and moved back)."""
    import cv2

    centre = obj[:, 0].mean(axis=0)
    local = obj[:, 0] - centre
    half = float(np.abs(local[:, :2]).mean())
    order = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    # the corner of the board square that sits at each of OpenCV's positions
    pick = [int(np.argmin(np.linalg.norm(local - o, axis=1))) for o in order]
    _, rv, tv, _ = cv2.solvePnPGeneric(np.ascontiguousarray(order.reshape(-1, 1, 3)),
                                       np.ascontiguousarray(img[pick]), K, dist,
                                       flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = []
    for r, t in zip(rv, tv):
        R = cv2.Rodrigues(r)[0]
        out.append((r, (t.ravel() - R @ centre).reshape(3, 1)))
    return out


def is_square(object_points: np.ndarray) -> bool:
    """Four board points (z = 0) forming an axis-aligned square (one marker's corners)."""
    p = np.asarray(object_points, float).reshape(-1, 3)
    if len(p) != 4 or np.abs(p[:, 2]).max() > 1e-9:
        return False
    local = p[:, :2] - p[:, :2].mean(axis=0)
    a = np.abs(local)
    return bool(np.allclose(a, a.mean(), rtol=1e-6, atol=1e-9) and a.mean() > 0)


def solve_pose(object_points: np.ndarray, image_points: np.ndarray, camera: PinholeCamera,
               sigma: float | None = None) -> dict:
    """The board pose from N >= 4 corners: ``object_points`` (N, 3) m in the board frame
    (z = 0), ``image_points`` (N, 2) px (distorted, as detected).

    IPPE (the planar solver; both of its solutions are tried; the four corners of one
    square marker by ``SOLVEPNP_IPPE_SQUARE``) then Levenberg-Marquardt
    (``solvePnPRefineLM``). Returns a dict with ``position`` (3,) m, ``rotvec`` (3,) rad,
    ``rotation`` (3, 3), ``cov`` and ``cov_rotvec`` (6, 6) as the module doc says, ``residuals``
    (N, 2) px, ``rms`` px (per coordinate), ``sigma`` px (used), ``ok`` (bool: a finite
    pose with the board's face towards the camera and a regular covariance), and the other
    planar solution, refined: ``alt_position``, ``alt_rotvec``, ``alt_rms``, ``alt_ok``
    (NaN / False when there is none). A single square's two solutions often fit its
    corners equally well (the view's tilt mirrored about the line of sight): the one
    with the lower residual is the pose, the other is kept for the robot's motion to
    decide (:mod:`viscal.calibrate.ambiguity`)."""
    import cv2

    obj = np.ascontiguousarray(np.asarray(object_points, float).reshape(-1, 1, 3))
    img = np.ascontiguousarray(np.asarray(image_points, float).reshape(-1, 1, 2))
    K, dist = _cv_camera(camera)
    if is_square(obj):
        starts = _square_starts(obj, img, K, dist)
    else:
        _, rv, tv, _ = cv2.solvePnPGeneric(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        starts = list(zip(rv, tv))
    sols = sorted((_refined(obj, img, K, dist, r0, t0, camera) for r0, t0 in starts),
                  key=lambda s: s[0])
    cost, r, t, res, jac = sols[0]
    dof = max(2 * len(obj) - 6, 1)
    rms = float(np.sqrt(cost / (2 * len(obj))))
    used = float(sigma) if sigma is not None else float(np.sqrt(cost / dof))
    R = cv2.Rodrigues(r)[0]
    cov_rotvec = covariance(jac, used)
    cov = to_camera_frame(cov_rotvec, r)
    facing = _facing(R, t)
    ok = bool(np.isfinite(r).all() and np.isfinite(t).all() and t[2] > 0 and facing
              and np.isfinite(cov).all())
    out = {"position": t, "rotvec": r, "rotation": R, "cov": cov, "cov_rotvec": cov_rotvec,
           "residuals": res, "rms": rms, "sigma": used, "ok": ok, "facing": facing,
           "alt_position": np.full(3, np.nan), "alt_rotvec": np.full(3, np.nan),
           "alt_rms": np.nan, "alt_ok": False}
    other = [s for s in sols[1:] if _distinct(s[1], r)]
    if other:
        c2, r2, t2, _, _ = other[0]
        out.update(alt_position=t2, alt_rotvec=r2, alt_rms=float(np.sqrt(c2 / (2 * len(obj)))),
                   alt_ok=bool(np.isfinite(r2).all() and np.isfinite(t2).all() and t2[2] > 0
                               and _facing(cv2.Rodrigues(r2)[0], t2)))
    return out


def _facing(R: np.ndarray, t: np.ndarray) -> bool:
    """The camera on the board's +z (printed) side."""
    return float((R.T @ -np.asarray(t, float))[2]) > 0


def _distinct(r1: np.ndarray, r2: np.ndarray, tol: float = 1e-6) -> bool:
    """Two rotation vectors of different rotations (LM may bring both starts to one)."""
    from scipy.spatial.transform import Rotation

    return float((Rotation.from_rotvec(r1) * Rotation.from_rotvec(r2).inv()).magnitude()) > tol
