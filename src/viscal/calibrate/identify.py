"""Identifiability: which free parameters the data can determine, and how well.

The identification Jacobian J (3N, F) is scaled to unit column norms (so angles and
lengths compare), then its columns are taken in priority order (offsets, fixture,
camera, geometry, base; model order within a group) by a QR / Gram-Schmidt pass: a column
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


def identifiable(jac: np.ndarray, names: list[str], priority: list[int],
                 tol: float = STRUCTURAL_TOL) -> tuple[list[int], list[Dependence]]:
    """Indices (into ``names``) of the parameters to estimate, and the dependent ones."""
    js, norms = scale_columns(jac)
    order = sorted(range(len(names)), key=lambda k: (priority[k], k))
    basis = np.zeros((js.shape[0], 0))
    kept: list[int] = []
    dropped: list[Dependence] = []
    for k in order:
        c = js[:, k]
        if np.linalg.norm(jac[:, k]) == 0:
            dropped.append(Dependence(names[k], []))
            continue
        r = c - basis @ (basis.T @ c)
        r -= basis @ (basis.T @ r)  # re-orthogonalise once (classical GS twice is stable)
        nr = np.linalg.norm(r)
        if nr < tol:
            coef, *_ = np.linalg.lstsq(js[:, kept], c, rcond=None)
            big = np.argsort(-np.abs(coef))
            partners = [(names[kept[i]], float(coef[i])) for i in big if abs(coef[i]) > 1e-3]
            dropped.append(Dependence(names[k], partners))
            continue
        basis = np.column_stack([basis, r / nr])
        kept.append(k)
    kept.sort()
    return kept, dropped


def observability(jac: np.ndarray) -> dict[str, float]:
    """Condition number and O1-O5 of the column-scaled Jacobian (m, L)."""
    js, _ = scale_columns(jac)
    s = np.linalg.svd(js, compute_uv=False)
    m, n = js.shape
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
    variance s^2 = RSS / (m - F) estimated from the data (units of the parameters^2)."""
    m, f = jac.shape
    dof = max(m - (n_params if n_params is not None else f), 1)
    s2 = float(residuals @ residuals) / dof
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    inv = np.where(s > s[0] * 1e-12, 1.0 / s ** 2, 0.0) if s.size else s
    return (vt.T * inv) @ vt * s2
