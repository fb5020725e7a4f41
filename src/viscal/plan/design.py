"""Optimal experimental design for calibration: observability criteria, greedy and DETMAX.

Each candidate configuration c contributes a 3 x F block ``J_c`` of the identification
Jacobian (three measured coordinates, F free parameters, columns scaled so that every
parameter's mean squared column norm over the candidates is 1: angles and lengths compare).
A set S of configurations has the information matrix ``M = sum_{c in S} J_c^T J_c`` (F x F;
``sigma^2 M^-1`` is the parameters' covariance), and the criteria are functions of it:

* ``D`` (O1, D-optimality): ``log det M``. The O1 index of Sun & Hollerbach is
  ``(s_1...s_F)^(1/F) / sqrt(m) = exp(log det M / 2F) / sqrt(m)``, the same ordering of
  sets of one size. Adding a candidate is a rank-3 update, so by the matrix determinant
  lemma ``log det(M + J_c^T J_c) = log det M + log det(I_3 + J_c M^-1 J_c^T)``, evaluated for
  every candidate at once as a batch of 3 x 3 determinants; removing one is
  ``log det(I_3 - J_c M^-1 J_c^T)``.
* ``O3``: the smallest singular value ``sqrt(lambda_min(M))``.
* ``O5``: ``1 / sum_i lambda_i(M)^(-1/2)``.

* ``I`` (I-optimality, an addition to Sun & Hollerbach's list): ``-trace(W M^-1)`` with
  ``W`` the mean information of one candidate, i.e. minus the mean prediction variance of
  the calibrated model over the candidate pool taken as the workspace -- the quantity a
  held-out evaluation measures. Adding or removing a candidate is again rank 3 (Woodbury):
  ``trace(W (M +- J^T J)^-1) = trace(W M^-1) -+ trace((I_3 +- G)^-1 J M^-1 W M^-1 J^T)``
  with ``G = J M^-1 J^T``, batched 3 x 3 solves.

O3 and O5 have no determinant lemma: candidates are screened by the first-order change of
the eigenvalues (``delta lambda_i = |J_c v_i|^2``) and the best ``shortlist`` are evaluated
exactly (a batch of F x F symmetric eigenvalue problems).

Selection starts from a greedy D-optimal pick (from a tiny ridge ``ridge * I`` so the first
few rank-3 updates are defined), then runs Mitchell's DETMAX exchange for the chosen
criterion: excursions that add k candidates one at a time (each the best addition) and then
remove k (each the least loss), or remove then add, for k = 1 ... ``max_excursion``; an
excursion is kept only if it increases the criterion, so the criterion never decreases, and
the search stops when no excursion improves it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from viscal.errors import CalibrationError

CRITERIA = ("D", "O3", "O5", "I")
ALIASES = {"d": "D", "o1": "D", "d-optimal": "D", "o3": "O3", "o5": "O5",
           "i": "I", "i-optimal": "I", "v": "I"}


def criterion_name(text: str) -> str:
    name = ALIASES.get(str(text).strip().lower())
    if name is None:
        raise CalibrationError(f"unknown observability criterion {text!r} (D or O1, O3, O5, I)")
    return name


def logdet3(g: np.ndarray) -> np.ndarray:
    """log det of a stack of 3 x 3 matrices (..., 3, 3); -inf where det <= 0."""
    det = (g[..., 0, 0] * (g[..., 1, 1] * g[..., 2, 2] - g[..., 1, 2] * g[..., 2, 1])
           - g[..., 0, 1] * (g[..., 1, 0] * g[..., 2, 2] - g[..., 1, 2] * g[..., 2, 0])
           + g[..., 0, 2] * (g[..., 1, 0] * g[..., 2, 1] - g[..., 1, 1] * g[..., 2, 0]))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 0, np.log(np.where(det > 0, det, 1.0)), -np.inf)


def information(blocks: np.ndarray) -> np.ndarray:
    """M = sum_c J_c^T J_c of blocks (n, 3, F) -> (F, F)."""
    b = blocks.reshape(-1, blocks.shape[-1])
    return b.T @ b


def value(m: np.ndarray, criterion: str) -> float:
    """Criterion value of information matrix ``m`` (higher is better)."""
    if criterion == "D":
        sign, ld = np.linalg.slogdet(m)
        return float(ld) if sign > 0 else float("-inf")
    if criterion == "I":
        raise CalibrationError("the I criterion needs the workspace information: use i_value")
    lam = np.linalg.eigvalsh(m)
    if lam[0] <= 0:
        return 0.0
    if criterion == "O3":
        return float(np.sqrt(lam[0]))
    return float(1.0 / np.sum(lam ** -0.5))


def i_value(m: np.ndarray, w: np.ndarray) -> float:
    """I criterion ``-trace(W M^-1)`` (-inf where M is singular)."""
    lam = np.linalg.eigvalsh(m)
    if lam[0] <= lam[-1] * 1e-14:
        return float("-inf")
    return float(-np.trace(np.linalg.solve(m, w)))


def i_changes(minv: np.ndarray, w: np.ndarray, blocks: np.ndarray, sign: float) -> np.ndarray:
    """Change of ``-trace(W M^-1)`` when each block is added (sign +1) or removed (-1)."""
    g = _quad(minv, blocks, sign)                     # I +- J M^-1 J^T
    a = minv @ w @ minv
    c, _, f = blocks.shape
    h = np.matmul((blocks.reshape(-1, f) @ a).reshape(c, 3, f), blocks.transpose(0, 2, 1))
    with np.errstate(all="ignore"):
        x = np.linalg.solve(g, h)
    tr = np.trace(x, axis1=1, axis2=2)
    bad = ~np.isfinite(tr) | (np.linalg.det(g) <= 0)
    out = sign * tr
    out[bad] = -np.inf
    return out


def _values_batch(ms: np.ndarray, criterion: str) -> np.ndarray:
    if criterion == "D":
        sign, ld = np.linalg.slogdet(ms)
        return np.where(sign > 0, ld, -np.inf)
    lam = np.linalg.eigvalsh(ms)
    pos = lam[:, 0] > 0
    out = np.zeros(len(ms))
    if criterion == "O3":
        out[pos] = np.sqrt(lam[pos, 0])
    else:
        out[pos] = 1.0 / np.sum(lam[pos] ** -0.5, axis=1)
    return out


def _inv(m: np.ndarray) -> np.ndarray:
    try:
        inv = np.linalg.inv(m)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(m)
    return 0.5 * (inv + inv.T)


def add_gains_d(minv: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """log det(M + J_c^T J_c) - log det M for every block (C, 3, F): the determinant lemma."""
    return logdet3(_quad(minv, blocks, 1.0))


def remove_losses_d(minv: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """log det(M - J_c^T J_c) - log det M for blocks (n, 3, F) in the set (<= 0)."""
    return logdet3(_quad(minv, blocks, -1.0))


def _quad(minv: np.ndarray, blocks: np.ndarray, sign: float) -> np.ndarray:
    """I_3 + sign * J_c M^-1 J_c^T for every block, (C, 3, 3)."""
    c, _, f = blocks.shape
    b = (blocks.reshape(-1, f) @ minv).reshape(c, 3, f)
    g = np.matmul(b, blocks.transpose(0, 2, 1))
    if sign != 1.0:
        g *= sign
    g[:, [0, 1, 2], [0, 1, 2]] += 1.0
    return g


@dataclass
class _State:
    blocks: np.ndarray           # (C, 3, F) all candidates
    criterion: str
    ridge: float
    chosen: list[int] = field(default_factory=list)
    m: np.ndarray | None = None
    w: np.ndarray | None = None  # I: mean information of one workspace configuration
    base: np.ndarray | None = None  # information of configurations already measured

    def __post_init__(self):
        f = self.blocks.shape[-1]
        if self.criterion == "I" and self.w is None:
            self.w = information(self.blocks) / len(self.blocks)
        self.m = (self.ridge * np.eye(f) + (0.0 if self.base is None else self.base)
                  + (information(self.blocks[self.chosen]) if self.chosen else 0.0))
        self.in_set = np.zeros(len(self.blocks), dtype=bool)
        self.in_set[self.chosen] = True

    def value(self) -> float:
        if self.criterion == "I":
            return i_value(self.m, self.w)
        return value(self.m, self.criterion)

    def add(self, c: int) -> None:
        b = self.blocks[c]
        self.m = self.m + b.T @ b
        self.chosen.append(int(c))
        self.in_set[c] = True

    def remove(self, c: int) -> None:
        b = self.blocks[c]
        self.m = self.m - b.T @ b
        self.chosen.remove(int(c))
        self.in_set[c] = False

    def best_add(self, shortlist: int = 32) -> int:
        if self.criterion == "D":
            gains = add_gains_d(_inv(self.m), self.blocks)
            gains[self.in_set] = -np.inf
            return int(np.argmax(gains))
        if self.criterion == "I":
            gains = i_changes(_inv(self.m), self.w, self.blocks, 1.0)
            gains[self.in_set] = -np.inf
            return int(np.argmax(gains))
        free = np.flatnonzero(~self.in_set)
        cand = self.blocks[free]
        lam, vec = np.linalg.eigh(self.m)
        proj = np.einsum("cif,fk->cik", cand, vec, optimize=True)
        dlam = np.einsum("cik,cik->ck", proj, proj)        # first-order eigenvalue changes
        lam = np.maximum(lam, 1e-300)
        if self.criterion == "O3":
            approx = np.min(lam[None, :] + dlam, axis=1)
        else:
            approx = 0.5 * np.sum(dlam * lam[None, :] ** -1.5, axis=1)
        top = np.argsort(-approx)[:shortlist]
        ms = self.m[None] + np.einsum("cif,cig->cfg", cand[top], cand[top])
        return int(free[top[np.argmax(_values_batch(ms, self.criterion))]])

    def best_remove(self) -> int:
        idx = np.array(self.chosen)
        cand = self.blocks[idx]
        if self.criterion == "D":
            return int(idx[np.argmax(remove_losses_d(_inv(self.m), cand))])
        if self.criterion == "I":
            return int(idx[np.argmax(i_changes(_inv(self.m), self.w, cand, -1.0))])
        ms = self.m[None] - np.einsum("cif,cig->cfg", cand, cand)
        return int(idx[np.argmax(_values_batch(ms, self.criterion))])


@dataclass
class DesignResult:
    """Chosen candidate indices (selection order), criterion after the greedy start and
    after the exchange, and the number of accepted excursions."""

    chosen: list[int]
    criterion: str
    greedy_value: float
    value: float
    exchanges: int
    history: list[float]


def greedy(blocks: np.ndarray, n: int, ridge: float = 1e-6,
           base: np.ndarray | None = None) -> list[int]:
    """Greedy D-optimal pick of ``n`` candidates (best rank-3 determinant gain each step),
    in addition to configurations already measured whose information is ``base`` (F, F)."""
    if n > len(blocks):
        raise CalibrationError(f"cannot choose {n} configurations from {len(blocks)} candidates")
    st = _State(blocks, "D", ridge, base=base)
    for _ in range(n):
        st.add(st.best_add())
    return st.chosen


def detmax(blocks: np.ndarray, start: list[int], criterion: str = "D", max_excursion: int = 3,
           max_rounds: int = 1000, ridge: float = 1e-9, tol: float = 1e-10,
           shortlist: int = 32, workspace: np.ndarray | None = None,
           base: np.ndarray | None = None) -> DesignResult:
    """DETMAX exchange from ``start`` (candidate indices) for ``criterion``. For ``I``,
    ``workspace`` (R, 3, F) are the blocks of the configurations the calibrated model will be
    used at (default: the candidates themselves). ``base`` (F, F): the information of
    configurations already measured, which the design adds to and never exchanges."""
    criterion = criterion_name(criterion)
    w = None if workspace is None else information(workspace) / len(workspace)
    st = _State(blocks, criterion, ridge, chosen=list(start), w=w, base=base)
    fixed = 0.0 if base is None else base
    best = st.value()
    first = best
    history = [best]
    accepted = 0
    n = len(start)
    for _ in range(max_rounds):
        improved = False
        for k in range(1, max_excursion + 1):
            for direction in ("forward", "backward"):
                if direction == "backward" and k >= n:
                    continue
                if direction == "forward" and n + k > len(blocks):
                    continue
                saved_m, saved_c, saved_in = st.m.copy(), list(st.chosen), st.in_set.copy()
                if direction == "forward":
                    for _ in range(k):
                        st.add(st.best_add(shortlist))
                    for _ in range(k):
                        st.remove(st.best_remove())
                else:
                    for _ in range(k):
                        st.remove(st.best_remove())
                    for _ in range(k):
                        st.add(st.best_add(shortlist))
                # M from scratch: no drift from many rank-3 updates and downdates
                st.m = ridge * np.eye(blocks.shape[-1]) + fixed + information(blocks[st.chosen])
                v = st.value()
                if set(st.chosen) != set(saved_c) and v > best + tol * max(1.0, abs(best)):
                    best = v
                    history.append(v)
                    accepted += 1
                    improved = True
                    break
                st.m, st.chosen, st.in_set = saved_m, saved_c, saved_in
            if improved:
                break
        if not improved:
            break
    return DesignResult(chosen=list(st.chosen), criterion=criterion, greedy_value=first,
                        value=best, exchanges=accepted, history=history)


@dataclass
class ApproximateDesign:
    """The best *approximate* design over the candidates: weights ``w`` (C,), summing to 1,
    of the candidates' information, for ``criterion`` D or I. Any design of N configurations
    from these candidates has information at most as good as ``N * M(w*)``, so

    * D: ``log det M_N <= F log N + logdet_bound`` -- ``logdet_bound`` is certified by the
      concavity of log det: ``log det M(w) + max_c d_c - F`` with ``d_c = tr(J_c M^-1 J_c^T)``;
    * I: ``trace(W M_N^-1) >= phi_bound / N`` -- certified by the convexity of
      ``phi(M) = trace(W M^-1)``: ``2 phi(M(w)) - max_c d_c`` with
      ``d_c = tr(J_c M^-1 W M^-1 J_c^T)``.

    ``value`` is the criterion of the weights found (``logdet`` or ``phi``), ``bound`` the
    certified limit; their gap says how close the iteration came to the optimum."""

    criterion: str
    weights: np.ndarray
    value: float
    bound: float
    iterations: int

    def efficiency(self, m: np.ndarray, n: int, w: np.ndarray | None = None) -> float:
        """Efficiency (0..1] of an exact design of ``n`` configurations with information
        ``m`` against the certified optimum: D ``(det M / det M_opt)^(1/F)``, I
        ``phi_opt / phi(M)`` (the share of the best possible criterion it reaches)."""
        f = m.shape[0]
        if self.criterion == "D":
            sign, ld = np.linalg.slogdet(m)
            if sign <= 0:
                return 0.0
            return float(min(1.0, np.exp((ld - f * np.log(n) - self.bound) / f)))
        phi = -i_value(m, w)
        return float(min(1.0, self.bound / n / phi)) if np.isfinite(phi) and phi > 0 else 0.0


def _sensitivity(blocks: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``d_c = tr(J_c A J_c^T)`` for every block (C, rows, F)."""
    return np.einsum("cif,cif->c", (blocks.reshape(-1, blocks.shape[-1]) @ a).reshape(blocks.shape),
                     blocks)


def approximate(blocks: np.ndarray, criterion: str = "D", workspace: np.ndarray | None = None,
                max_iter: int = 20000, rtol: float = 1e-3, check_every: int = 10,
                prune: float = 1e-3) -> ApproximateDesign:
    """Optimal approximate design over candidate blocks (C, 3, F) (any number of rows per
    block) by the multiplicative algorithm (Titterington's for D, ``w_c <- w_c d_c / F``;
    the square-root update of Yu for I, ``w_c <- w_c sqrt(d_c / phi)``), stopped when the
    certified bound is within ``rtol``
    (relative, of the per-configuration criterion) of the value reached. ``workspace`` as in
    :func:`detmax`. Only D and I have such a bound (O3 and O5 are not differentiable).

    The weights concentrate on a few hundred candidates: the iteration runs on those whose
    weight is above ``prune`` times the largest, and every ``check_every`` iterations
    evaluates all candidates -- for the certificate, which always covers every candidate,
    and to bring back any whose sensitivity says it belongs in the design."""
    criterion = criterion_name(criterion)
    if criterion not in ("D", "I"):
        raise CalibrationError(f"no approximate-design bound for criterion {criterion} (D or I)")
    c, _, f = blocks.shape
    w_ref = None
    if criterion == "I":
        ref = blocks if workspace is None else workspace
        w_ref = information(ref) / len(ref)
    w = np.full(c, 1.0 / c)
    active = np.arange(c)
    value = bound = float("nan")
    it = 0
    for it in range(1, max_iter + 1):
        wa, ba = w[active], blocks[active]
        m = information(ba * np.sqrt(wa)[:, None, None])
        minv = _inv(m)
        a = minv if criterion == "D" else minv @ w_ref @ minv
        value = float(np.linalg.slogdet(m)[1]) if criterion == "D" else float(np.trace(minv @ w_ref))
        full_check = it == 1 or it % check_every == 0 or it == max_iter
        if full_check:
            d_all = _sensitivity(blocks, a)
            if criterion == "D":
                bound = value + float(d_all.max()) - f
                gap = (bound - value) / f
            else:
                bound = 2 * value - float(d_all.max())
                gap = (value - bound) / value
            if gap <= rtol:
                break
            level = f if criterion == "D" else value   # the weighted mean of d
            back = np.setdiff1d(np.flatnonzero(d_all > level), active, assume_unique=True)
            if back.size:   # candidates the design wants: back in with a small weight
                w[back] = prune * wa.max()
                active = np.union1d(active, back)
                wa = w[active]
            d = d_all[active]
        else:
            d = _sensitivity(ba, a)
        step = d / f if criterion == "D" else np.sqrt(np.maximum(d, 0) / value)
        w[active] = wa * step
        w /= w.sum()
        keep = w[active] > prune * w[active].max()
        if not keep.all():
            w[active[~keep]] = 0.0
            active = active[keep]
            w /= w.sum()
    return ApproximateDesign(criterion, w, value, bound, it)
