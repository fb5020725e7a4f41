"""Ordering planned configurations for short robot motion.

The cost of moving from configuration a to b is the time of a synchronised joint move,
``max_j |b_j - a_j| / v_j`` (s), with ``v_j`` the joints' speeds (rad/s; 1 rad/s for every
joint by default, which makes it the largest joint rotation in rad). The path starts at
``start`` (by default the middle of the joint ranges) and is open at the end. It is built
by nearest neighbour and improved by 2-opt (reversing a stretch of the path while that
shortens it), which for tens of configurations typically comes within a few per cent of
the optimum.
"""

from __future__ import annotations

import numpy as np


def move_costs(q: np.ndarray, speeds: np.ndarray | None = None) -> np.ndarray:
    """Pairwise move cost matrix (N, N) of configurations ``q`` (N, J)."""
    v = np.ones(q.shape[1]) if speeds is None else np.asarray(speeds, float)
    return np.max(np.abs(q[:, None, :] - q[None, :, :]) / v, axis=2)


def path_cost(q: np.ndarray, order: np.ndarray | list[int], start: np.ndarray | None = None,
              speeds: np.ndarray | None = None) -> float:
    """Total move cost of visiting ``q[order]`` in turn, from ``start`` if given."""
    pts = q[np.asarray(order, dtype=int)]
    if start is not None:
        pts = np.vstack([np.asarray(start, float)[None], pts])
    if len(pts) < 2:
        return 0.0
    v = np.ones(q.shape[1]) if speeds is None else np.asarray(speeds, float)
    return float(np.sum(np.max(np.abs(np.diff(pts, axis=0)) / v, axis=1)))


def order_path(q: np.ndarray, start: np.ndarray | None = None, speeds: np.ndarray | None = None,
               max_passes: int = 100) -> np.ndarray:
    """A short visiting order (indices into ``q``) starting from ``start``."""
    n = len(q)
    if n <= 1:
        return np.arange(n)
    s = q.mean(axis=0) if start is None else np.asarray(start, float)
    pts = np.vstack([s[None], q])                 # node 0 is the fixed start
    d = move_costs(pts, speeds)
    # nearest neighbour
    path = [0]
    left = np.ones(n + 1, dtype=bool)
    left[0] = False
    for _ in range(n):
        row = np.where(left, d[path[-1]], np.inf)
        nxt = int(np.argmin(row))
        path.append(nxt)
        left[nxt] = False
    path = np.array(path)
    # 2-opt on an open path with a fixed first node: reverse path[i..j], 1 <= i < j <= n
    for _ in range(max_passes):
        improved = False
        for i in range(1, n):
            a, b = path[i - 1], path[i]
            js = np.arange(i + 1, n + 1)
            c = path[js]
            nxt = np.where(js < n, path[np.minimum(js + 1, n)], -1)
            old = d[a, b] + np.where(nxt >= 0, d[c, np.maximum(nxt, 0)], 0.0)
            new = d[a, c] + np.where(nxt >= 0, d[b, np.maximum(nxt, 0)], 0.0)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-12:
                j = js[k]
                path[i:j + 1] = path[i:j + 1][::-1]
                improved = True
        if not improved:
            break
    return path[1:] - 1
