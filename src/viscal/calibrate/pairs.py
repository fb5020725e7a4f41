"""A robust closed-form hand-eye estimate from a linear number of motion pairs.

For an eye-in-hand robot, ``G_i X Y_i`` is the same transform (the target in the base) for
every view i: ``G_i`` the pose of the camera mount's parent in the base, ``X`` the camera
mount, ``Y_i`` the measured target pose in the camera. So each pair (i, j) gives
``A X = X B`` with ``A = G_j^-1 G_i`` and ``B = Y_j Y_i^-1`` (eye-to-hand: the same with
the inverse arm poses). OpenCV's ``calibrateHandEye`` uses every pair, so its time grows
with the square of the views; here each view is paired with its successor and with the
view half the set away (2N pairs), which is enough for the rotation's axes to spread.

Rotation: the rotation axes-times-angles of ``A`` and ``B`` obey ``a = R_X b``, solved by
SVD (Kabsch) over the pairs -- Park & Martin's least squares. Translation: ``(R_A - I) t_X
= R_X t_B - t_A``, stacked over the pairs, linear least squares. Robust consensus: pairs
whose rotation or translation equation misses by more than ``K`` robust standard
deviations are dropped and the solution repeated (a view whose pose is flipped or wrong
spoils only the pairs it is in, and its pairs stand out), so a few bad views do not move
the start. Units: m, rad.
"""

from __future__ import annotations

import numpy as np

from viscal.calibrate.problem import rotvec

K = 4.0
ROUNDS = 3
MIN_ANGLE = 1e-3  # rad: a pair that hardly rotates says nothing about the rotation


def pair_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) of 2n pairs: each view with its successor and with the view n//2 later."""
    i = np.arange(n)
    steps = sorted({1, max(n // 2, 1)})
    ii = np.concatenate([i for _ in steps])
    jj = np.concatenate([(i + s) % n for s in steps])
    keep = ii != jj
    return ii[keep], jj[keep]


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """R minimising sum |a_k - R b_k|^2 (a, b (K, 3))."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _robust(r: np.ndarray) -> float:
    return max(1.4826 * float(np.median(np.abs(r))), 1e-12)


def solve(g: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The mount X (4, 4) with ``g_i X y_i`` constant, and the mask of the views kept (a
    view is dropped when every pair it is in was dropped); None when the pairs cannot
    determine the rotation (fewer than two distinct rotation axes)."""
    n = len(g)
    if n < 3:
        return None
    i, j = pair_indices(n)
    a = np.linalg.solve(g[j], g[i])
    b = y[j] @ np.linalg.inv(y[i])
    ra, rb = rotvec(a[:, :3, :3]), rotvec(b[:, :3, :3])
    use = (np.linalg.norm(ra, axis=1) > MIN_ANGLE) & (np.linalg.norm(rb, axis=1) > MIN_ANGLE)
    x = None
    for _ in range(ROUNDS):
        if use.sum() < 2 or np.linalg.matrix_rank(ra[use], tol=1e-6) < 2:
            return None
        rx = _kabsch(ra[use], rb[use])
        m = (a[use, :3, :3] - np.eye(3)).reshape(-1, 3)
        rhs = (np.einsum("ij,kj->ki", rx, b[use, :3, 3]) - a[use, :3, 3]).ravel()
        tx = np.linalg.lstsq(m, rhs, rcond=None)[0]
        x = np.eye(4)
        x[:3, :3], x[:3, 3] = rx, tx
        er = np.linalg.norm(ra - rb @ rx.T, axis=1)
        et = np.linalg.norm(np.einsum("kij,j->ki", a[:, :3, :3] - np.eye(3), tx)
                            - b[:, :3, 3] @ rx.T + a[:, :3, 3], axis=1)
        new = (use & (er <= K * _robust(er[use])) & (et <= K * _robust(et[use])))
        if np.array_equal(new, use):
            break
        use = new
    views = np.zeros(n, dtype=bool)
    views[i[use]] = True
    views[j[use]] = True
    return x, views
