"""Identifiability: which free parameters the data can determine, and how well.

The identification Jacobian J (3N, F) is scaled to unit column norms (so angles and
lengths compare), then its columns are taken in priority order (fixture, camera,
offsets, geometry, base; within a group, nearest the chain's end first) by a QR /
Gram-Schmidt pass: a column
whose component outside the span of the columns kept so far is below ``tol`` is
structurally unidentifiable -- some combination of the kept parameters has the same
effect on every measurement -- and is held at its prior value. Its reason names the kept
parameters it is confounded with (the largest coefficients of that combination).

The decision is *generic*: the pass runs on Jacobians at a few random perturbations of
the mount parameters (by their prior standard deviations), and a column is kept when it
is independent at a majority of them. At one point, a target whose frame origin sits on the
wrist axes makes the wrist offsets look as if they had "no effect"; at a perturbed point
they plainly have one. Structural dependencies (an offset that is exactly a rotation of a
mount) hold at every point and are found all the same.

The observability indices of the kept, scaled Jacobian with singular values
s_1 >= ... >= s_L (Sun & Hollerbach): O1 = (s_1 ... s_L)^(1/L) / sqrt(m),
O2 = s_L / s_1 (inverse condition number), O3 = s_L, O4 = s_L^2 / s_1,
O5 = 1 / sum(1 / s_i).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STRUCTURAL_TOL = 1e-7
NO_EFFECT = 1e-9  # RMS effect per row (m per unit of the parameter) below which it has none


@dataclass
class Dependence:
    """A free parameter the data cannot separate from others."""

    name: str
    partners: list[tuple[str, float]]  # (kept parameter, coefficient in scaled units)

    def reason(self) -> str:
        if not self.partners:
            return "has no effect on the measurements"
        who = ", ".join(n for n, _ in self.partners[:3])
        return f"not identifiable: same effect on every measurement as a combination of {who}"


def scale_columns(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Columns scaled to unit norm, and the norms (a zero column keeps norm 1)."""
    norms = np.linalg.norm(jac, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    return jac / safe, safe


def identifiable(jac: np.ndarray | list[np.ndarray], names: list[str], priority: list[float],
                 tol: float = STRUCTURAL_TOL) -> tuple[list[int], list[Dependence]]:
    """Indices (into ``names``) of the parameters to estimate, and the dependent ones.

    ``jac`` is one Jacobian or a list of Jacobians of the same parameters at several
    points of parameter space (see :func:`generic_points`). With several, the decision is
    generic: a parameter is kept when its column is independent of the columns kept before
    it at a majority of the points, so one degenerate point (a target frame on the wrist
    axes) cannot hide what the structure can determine."""
    jacs = [jac] if isinstance(jac, np.ndarray) else list(jac)
    # the R of a QR has the columns' inner products: Gram-Schmidt on it (F x F) decides
    # exactly as on the tall Jacobian, at a fraction of the cost
    scaled = [_reduce(scale_columns(j)[0]) for j in jacs]
    order = sorted(range(len(names)), key=lambda k: (priority[k], k))
    bases = [np.zeros((j.shape[0], 0)) for j in scaled]
    kept: list[int] = []
    no_effect: list[int] = []
    dependent: list[int] = []
    for k in order:
        effect = [np.linalg.norm(j[:, k]) > NO_EFFECT * np.sqrt(j.shape[0]) for j in jacs]
        if 2 * sum(effect) <= len(jacs):
            no_effect.append(k)
            continue
        rest = []
        for js, basis in zip(scaled, bases):
            c = js[:, k]
            r = c - basis @ (basis.T @ c)
            r -= basis @ (basis.T @ r)  # re-orthogonalise once (classical GS twice is stable)
            rest.append(r)
        independent = [np.linalg.norm(r) >= tol for r in rest]
        if 2 * sum(independent) <= len(jacs):
            dependent.append(k)
            continue
        for p, (r, ok) in enumerate(zip(rest, independent)):
            # a point where this column happens to be dependent keeps a zero direction, so
            # its basis stays orthonormal and the column count matches the kept list
            bases[p] = np.column_stack([bases[p], r / np.linalg.norm(r) if ok else np.zeros_like(r)])
        kept.append(k)
    dropped = [Dependence(names[k], []) for k in no_effect]
    if dependent:
        # the kept columns are basis @ R (R upper triangular), so a dependent column
        # c = basis @ b is the combination R^-1 b of the kept ones (at the first point)
        basis, js = bases[0], scaled[0]
        coef = np.linalg.lstsq(basis.T @ js[:, kept], basis.T @ js[:, dependent], rcond=None)[0]
        for col, k in enumerate(dependent):
            big = np.argsort(-np.abs(coef[:, col]))
            dropped.append(Dependence(names[k], [(names[kept[i]], float(coef[i, col]))
                                                 for i in big if abs(coef[i, col]) > 1e-3]))
    kept.sort()
    dropped.sort(key=lambda d: names.index(d.name))
    return kept, dropped


def _reduce(js: np.ndarray) -> np.ndarray:
    if js.shape[0] <= js.shape[1]:
        return js
    return np.linalg.qr(js, mode="r")


def generic_points(center: np.ndarray, sigma: np.ndarray, moving: np.ndarray, n: int = 3,
                   seed: int = 0) -> list[np.ndarray]:
    """``n`` vectors around ``center``: the entries at indices ``moving`` drawn from
    N(center, sigma^2) (an infinite sigma perturbs by 0.1), the rest as they are.
    Identifiability judged at these is the structure's, not that of one special point."""
    rng = np.random.default_rng(seed)
    s = np.where(np.isfinite(sigma), sigma, 0.1)[moving]
    out = []
    for _ in range(n):
        p = center.copy()
        p[moving] = center[moving] + rng.normal(0.0, 1.0, len(moving)) * s
        out.append(p)
    return out


def _singular_values(js: np.ndarray) -> np.ndarray:
    """Singular values, descending, from the small Gram matrix (columns are unit-scaled,
    so squaring the condition number costs no accuracy that matters here; a tall SVD
    through a multithreaded BLAS on a shared 2-core machine is 10-50x slower)."""
    ev = np.linalg.eigvalsh(js.T @ js)[::-1]
    return np.sqrt(np.clip(ev, 0.0, None))


def observability(jac: np.ndarray) -> dict[str, float]:
    """Condition number and O1-O5 of the column-scaled Jacobian (m, L)."""
    js, _ = scale_columns(jac)
    m, n = js.shape
    s = _singular_values(js) if n else np.zeros(0)
    if n == 0 or s[-1] <= 0:
        return {"condition": float("inf"), "O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}
    return {
        "condition": float(s[0] / s[-1]),
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(m)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s)),
    }


def covariance(jac: np.ndarray, residuals: np.ndarray, n_params: int | None = None) -> np.ndarray:
    """Parameter covariance s^2 (J^T J)^-1 at a least-squares solution, with the residual
    variance s^2 = RSS / (m - F) estimated from the data (units of the parameters^2).
    Computed on unit-scaled columns; directions the data do not determine (eigenvalues
    below 1e-12 of the largest) get no variance rather than an infinite one."""
    m, f = jac.shape
    dof = max(m - (n_params if n_params is not None else f), 1)
    s2 = float(residuals @ residuals) / dof
    js, norms = scale_columns(jac)
    ev, vec = np.linalg.eigh(js.T @ js)
    inv = np.where(ev > ev.max(initial=0.0) * 1e-12, 1.0 / np.where(ev > 0, ev, 1.0), 0.0)
    cov_scaled = (vec * inv) @ vec.T * s2
    return cov_scaled / np.outer(norms, norms)
