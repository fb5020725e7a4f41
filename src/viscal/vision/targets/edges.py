"""Sub-pixel marker corners from the marker's four edges (ArUco / AprilTag grids).

OpenCV's marker corner refinements are biased *inwards* on a blurred image: measured on
rendered 4x4 and 36h11 markers at 0.4-1.2 m with a 0.7 px blur, by 0.26 px (SUBPIX:
``cornerSubPix`` on an L-shaped corner is pulled into the black), 0.5-0.7 px (CONTOUR and
none: the thresholded contour runs on the black pixels) and +0.5 px in u and v
(APRILTAG). A shrunken marker is a board seen farther away: millimetres of depth bias at
a metre, many times the pose's standard deviation.

Here each side of the marker's black border is located where the grey level crosses half
way between the border's black and the white around it (for a symmetric blur that is the
edge itself), at points along the middle 70 % of the side; a straight line is fitted to
each side (total least squares) and adjacent lines are intersected. Two passes; the
profiles reach 0.8 of a border cell either side (the cell measured along the neighbouring
sides, so a foreshortened border is not overshot), so the marker's own bits do not enter.
A small marker's border (cells under 4 px) is not resolved by a blurred image: there the
black level is a low percentile over the whole marker (measured on rendered 36h11 tags at
0.5-0.9 m with a 0.7 px blur: 3 cm tags, 2-3 px cells, depth error -0.80 % mean, 0.98 %
RMS with each profile's own black, +0.11 % / 0.46 % with the marker's; OpenCV's
sub-pixel corners +2.09 % / 2.39 %). Vectorised over markers, sides and profile points.
Units: px.
"""

from __future__ import annotations

import numpy as np

N_ALONG = 12   # profile points per side
N_ACROSS = 17  # samples per profile
SMALL_CELL = 4.0  # px: a border cell narrower than this is not resolved (see _pass)


def _bilinear(gray: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    import cv2

    mu = np.ascontiguousarray(u, np.float32).reshape(1, -1)
    mv = np.ascontiguousarray(v, np.float32).reshape(1, -1)
    out = cv2.remap(gray.astype(np.float32), mu, mv, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(np.shape(u)).astype(float)


def _pass(gray: np.ndarray, corners: np.ndarray, cells: int) -> np.ndarray:
    a, b = corners, np.roll(corners, -1, axis=1)          # side i runs from corner i to i+1
    centre = corners.mean(axis=1, keepdims=True)
    along = b - a
    length = np.linalg.norm(along, axis=2, keepdims=True)
    tangent = along / np.maximum(length, 1e-9)
    normal = np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)
    mid = (a + b) / 2
    flip = np.sum((mid - centre) * normal, axis=2, keepdims=True) < 0
    normal = np.where(flip, -normal, normal)               # outwards
    # the border's width across side i follows the length of the sides next to it
    cell = (np.roll(length, 1, axis=1) + np.roll(length, -1, axis=1)) / (2 * cells)
    f = np.linspace(0.15, 0.85, N_ALONG)
    base = a[:, :, None, :] + f[None, None, :, None] * along[:, :, None, :]  # (M, 4, K, 2)
    reach = 0.8 * cell[..., None]                          # (M, 4, 1, 1)
    o = np.linspace(-1, 1, N_ACROSS)                       # (O,)
    offs = reach * o                                       # (M, 4, 1, O)
    pts = base[..., None, :] + offs[..., None] * normal[:, :, None, None, :]
    g = _bilinear(gray, pts[..., 0], pts[..., 1])          # (M, 4, K, O)
    inner = np.median(g[..., : N_ACROSS // 4], axis=-1)
    # a small marker's one-cell border (cells under SMALL_CELL px) is not resolved: the
    # inner end of a profile is lifted by the white bits next to it and the edge read too
    # far out -- its black is then a low percentile over the whole marker's inner halves
    black = np.percentile(g[..., : N_ACROSS // 2].reshape(len(g), -1), 5, axis=1)
    small = cell < SMALL_CELL                              # (M, 4, 1)
    inner = np.where(small, np.minimum(inner, black[:, None, None]), inner)
    outer = np.median(g[..., -(N_ACROSS // 4):], axis=-1)
    level = (inner + outer) / 2
    above = g > level[..., None]
    # the crossing: from the outermost sample still below the level to the next one
    idx = np.arange(N_ACROSS)
    last_below = np.where(~above, idx, -1).max(axis=-1)
    k = np.clip(last_below, 0, N_ACROSS - 2)
    g0 = np.take_along_axis(g, k[..., None], -1)[..., 0]
    g1 = np.take_along_axis(g, (k + 1)[..., None], -1)[..., 0]
    frac = np.clip((level - g0) / np.where(g1 != g0, g1 - g0, np.inf), 0, 1)
    off = (o[k] + frac * (o[1] - o[0])) * reach[..., 0, 0][..., None]  # (M, 4, K) px
    ok = (outer - inner > 20) & (last_below >= 0)
    edge = base + off[..., None] * normal[:, :, None, :]
    # total-least-squares line per side: point c, direction d
    w = ok.astype(float)[..., None]
    n_ok = w.sum(axis=2)
    c = (edge * w).sum(axis=2) / np.maximum(n_ok, 1)
    d = (edge - c[:, :, None, :]) * w
    cov = np.einsum("mskx,msky->msxy", d, d)
    _, vecs = np.linalg.eigh(cov)
    direction = vecs[..., :, 1]                            # largest eigenvalue
    good = (n_ok[..., 0] >= 4).all(axis=1)
    # corner i is where side i-1 (ending at it) meets side i (starting at it)
    p1, d1 = np.roll(c, 1, axis=1), np.roll(direction, 1, axis=1)
    p2, d2 = c, direction
    det = d1[..., 0] * (-d2[..., 1]) - d1[..., 1] * (-d2[..., 0])
    rhs = p2 - p1
    s = (rhs[..., 0] * (-d2[..., 1]) - rhs[..., 1] * (-d2[..., 0])) / np.where(
        np.abs(det) > 1e-6, det, np.nan)
    new = p1 + s[..., None] * d1
    moved = np.linalg.norm(new - corners, axis=2).max(axis=1)
    good &= np.isfinite(new).all(axis=(1, 2)) & (moved < 1.5 * cell[:, :, 0].min(axis=1))
    return np.where(good[:, None, None], new, corners)


def refine_marker_corners(gray: np.ndarray, corners: np.ndarray, bits: int) -> np.ndarray:
    """Refined corners (M, 4, 2) of markers of ``bits`` x ``bits`` data cells (plus a
    one-cell black border) from their detected corners (M, 4, 2) px; a marker whose edges
    cannot be located keeps its corners."""
    out = np.asarray(corners, float).reshape(-1, 4, 2)
    if len(out) == 0:
        return out
    for _ in range(2):
        out = _pass(gray, out, bits + 2)
    return out
