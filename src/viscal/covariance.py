"""Measurement covariances in a calibration set's columns.

A detector that knows how well it measured (the BallFinder's known-radius fit and the
stereo depth error growing with z^2, a board pose from PnP) stores each sample's
covariance in the eye frame as the upper triangle of the matrix, one quality column per
entry: ``cov_<a>_<b>`` with ``a``, ``b`` in ``x, y, z`` (m^2) for a point and, for a pose,
also ``rx, ry, rz`` (the rotation vector, rad^2 and m rad across). A point measurement has
the 6 position columns, a pose measurement all 21. Calibration then weights every sample
by its own covariance (:mod:`viscal.calibrate.problem`).
"""

from __future__ import annotations

import numpy as np

from viscal.errors import DataError

AXES = ("x", "y", "z", "rx", "ry", "rz")


def columns(width: int) -> list[str]:
    """The column names of a (width x width) covariance's upper triangle, row by row."""
    return [f"cov_{AXES[i]}_{AXES[j]}" for i in range(width) for j in range(i, width)]


def to_quality(cov: np.ndarray) -> dict[str, np.ndarray]:
    """Quality columns (name -> (N,)) of covariances (N, w, w), w = 3 or 6."""
    cov = np.asarray(cov, dtype=float)
    if cov.ndim != 3 or cov.shape[1:] not in ((3, 3), (6, 6)):
        raise DataError(f"measurement covariances must have shape (N, 3, 3) or (N, 6, 6), "
                        f"got {cov.shape}")
    w = cov.shape[1]
    iu = np.triu_indices(w)
    return dict(zip(columns(w), cov[:, iu[0], iu[1]].T))


def fill_missing(cov: np.ndarray) -> np.ndarray:
    """Covariances (N, w, w) with every all-NaN one replaced by the median of the others
    (element-wise): a sample whose detector stated no covariance counts like a typical one."""
    cov = np.array(cov, dtype=float)
    missing = np.isnan(cov).all(axis=(1, 2))
    if missing.any() and not missing.all():
        cov[missing] = np.median(cov[~missing], axis=0)
    return cov


def width_of(quality) -> int:
    """3 or 6: the size of the covariance a set's columns hold (0: none)."""
    if all(n in quality for n in columns(6)):
        return 6
    return 3 if any(n in quality for n in columns(6)) else 0


def from_quality(quality: dict[str, np.ndarray], width: int, valid: np.ndarray,
                 path: str | None = None, lines=None) -> np.ndarray | None:
    """Covariances (N, width, width) from a set's quality columns, or None when it has
    none. Position-only columns cannot serve a pose (width 6) measurement; the covariance
    of every valid sample must be finite, symmetric positive definite -- or all NaN: a
    sample that states none (its detector could not tell), left NaN here. ``lines`` (N,) are
    the samples' file lines, for messages."""
    names = columns(6)
    present = [n for n in names if n in quality]
    if not present:
        return None
    need = columns(width)
    missing = [n for n in columns(3) if n not in quality]
    if missing:
        raise DataError(f"measurement covariance columns incomplete: missing {', '.join(missing)}",
                        path=path, column=missing[0])
    missing = [n for n in need if n not in quality]
    if missing:
        raise DataError("pose measurements need their full 6 x 6 covariance: missing "
                        f"{', '.join(missing)}", path=path, column=missing[0])
    n = len(valid)
    cov = np.empty((n, width, width))
    for name in need:
        _, a, b = name.split("_")
        i, j = AXES.index(a), AXES.index(b)
        cov[:, i, j] = cov[:, j, i] = quality[name]
    rows = np.flatnonzero(valid)
    rows = rows[~np.isnan(cov[rows]).all(axis=(1, 2))]  # a sample stating no covariance at all
    c = cov[rows]
    finite = np.isfinite(c).all(axis=(1, 2))
    ok = finite.copy()
    if finite.any():
        ev = np.linalg.eigvalsh(np.where(finite[:, None, None], c, np.eye(width)))
        ok &= ev[:, 0] > 0
    if not ok.all():
        k = int(rows[np.flatnonzero(~ok)[0]])
        what = "not finite" if not finite[np.flatnonzero(~ok)[0]] else "not positive definite"
        if lines is None:
            raise DataError(f"sample {k}: its measurement covariance is {what}", path=path,
                            column=need[0])
        raise DataError(f"the measurement covariance of this sample is {what}", path=path,
                        line=int(lines[k]), column=need[0])
    return cov
