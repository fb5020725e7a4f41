"""Identifiability: which free parameters the data can determine, and how well.

The identification Jacobian J (3N, F) is scaled to unit column norms (so angles and
lengths compare), then its columns are taken in priority order (fixture, camera,
offsets, geometry, base; model order within a group) by a QR / Gram-Schmidt pass: a column
whose component outside the span of the columns kept so far is below ``tol`` is
structurally unidentifiable -- some combination of the kept parameters has the same
effect on every measurement -- and is held at its prior value. Its reason names the kept
parameters it is confounded with (the largest coefficients of that combination).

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


def identifiable(jac: np.ndarray, names: list[str], priority: list[float],
                 tol: float = STRUCTURAL_TOL) -> tuple[list[int], list[Dependence]]:
    """Indices (into ``names``) of the parameters to estimate, and the dependent ones."""
    js, _ = scale_columns(jac)
    order = sorted(range(len(names)), key=lambda k: (priority[k], k))
    basis = np.zeros((js.shape[0], 0))
    kept: list[int] = []
    no_effect: list[int] = []
    dependent: list[int] = []
    for k in order:
        if np.linalg.norm(jac[:, k]) <= NO_EFFECT * np.sqrt(jac.shape[0]):
            no_effect.append(k)
            continue
        c = js[:, k]
        r = c - basis @ (basis.T @ c)
        r -= basis @ (basis.T @ r)  # re-orthogonalise once (classical GS twice is stable)
        nr = np.linalg.norm(r)
        if nr < tol:
            dependent.append(k)
            continue
        basis = np.column_stack([basis, r / nr])
        kept.append(k)
    dropped = [Dependence(names[k], []) for k in no_effect]
    if dependent:
        # the kept columns are basis @ R (R upper triangular), so a dependent column
        # c = basis @ b is the combination R^-1 b of the kept ones
        r_kept = basis.T @ js[:, kept]
        coef = np.linalg.solve(r_kept, basis.T @ js[:, dependent])
        for col, k in enumerate(dependent):
            big = np.argsort(-np.abs(coef[:, col]))
            dropped.append(Dependence(names[k], [(names[kept[i]], float(coef[i, col]))
                                                 for i in big if abs(coef[i, col]) > 1e-3]))
    kept.sort()
    dropped.sort(key=lambda d: names.index(d.name))
    return kept, dropped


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
