"""The report's figures as PNG bytes (matplotlib, Agg canvas; no pyplot, no global state).

Colours follow the paper (section II-A): red = visual measurement, blue = prediction with
the previous (initial) calibration, green = prediction with the updated one. Inputs are SI;
the axes are labelled in cm and degrees.
"""

from __future__ import annotations

import io
import math

import numpy as np

from viscal.errors import ViscalError

RED, BLUE, GREEN = "#e62828", "#1e6eff", "#28a83c"
AXES = (("x", "#333333"), ("y", "#d98c00"), ("z", "#8a2be2"))  # residual components
DPI = 90


def _figure(w: float, h: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise ViscalError("the report's figures need matplotlib: pip install 'viscal[report]'") from None
    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return buf.getvalue()


def error_per_sample(ids: np.ndarray, before: np.ndarray, after: np.ndarray,
                     inliers: np.ndarray, test: tuple | None = None, scale: float = 100.0,
                     unit: str = "distance error (cm)", title: str = "Error per sample") -> bytes:
    """Error of every sample before (blue) and after (green), in display units
    (``scale`` x SI; cm by default); rejected samples circled; ``test`` = (before, after)
    errors of held-out samples, drawn as triangles to the right of the training ones."""
    fig = _figure(9, 3.2)
    ax = fig.add_subplot()
    ids = np.asarray(ids)
    ax.plot(ids, before * scale, "o", ms=3.5, color=BLUE, label="before (previous calibration)")
    ax.plot(ids, after * scale, "o", ms=3.5, color=GREEN, label="after (updated calibration)")
    out = ~np.asarray(inliers, bool)
    if out.any():
        ax.plot(ids[out], after[out] * scale, "o", ms=9, mfc="none", mec="k", label="rejected")
    if test is not None and len(test[0]):
        x = (ids.max(initial=-1) + 1) + np.arange(len(test[0]))
        ax.axvline(x[0] - 0.5, color="#999999", lw=0.8, ls="--")
        ax.plot(x, np.asarray(test[0]) * scale, "^", ms=4, color=BLUE, mfc="none",
                label="held-out, before")
        ax.plot(x, np.asarray(test[1]) * scale, "^", ms=4, color=GREEN, label="held-out, after")
    ax.set_xlabel("sample (row of the set; held-out samples after the dashed line)"
                  if test is not None and len(test[0]) else "sample (row of the set)")
    ax.set_ylabel(unit)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return _png(fig)


def error_histogram(before: np.ndarray, after: np.ndarray, test_after: np.ndarray | None = None) -> bytes:
    """Histograms of the distance errors (cm) before and after (and of the held-out
    samples after, outlined)."""
    fig = _figure(6, 3.2)
    ax = fig.add_subplot()
    top = max(float(np.max(before, initial=0)), float(np.max(after, initial=0)),
              float(np.max(test_after, initial=0)) if test_after is not None else 0.0) * 100
    bins = np.linspace(0, max(top, 1e-3) * 1.02, 31)
    ax.hist(before * 100, bins=bins, color=BLUE, alpha=0.6, label="before")
    ax.hist(after * 100, bins=bins, color=GREEN, alpha=0.75, label="after")
    if test_after is not None and len(test_after):
        ax.hist(np.asarray(test_after) * 100, bins=bins, histtype="step", color="k", lw=1.2,
                label="held-out, after")
    ax.set_xlabel("distance error (cm)")
    ax.set_ylabel("samples")
    ax.set_title("Error histogram")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def points_3d(measured: np.ndarray, before: np.ndarray, after: np.ndarray) -> bytes:
    """Measured (red) and predicted fixture centres before (blue) and after (green),
    eye frame, cm; thin lines join each measurement to its updated prediction."""
    fig = _figure(6.5, 5.5)
    ax = fig.add_subplot(projection="3d")
    m, b, a = (np.asarray(p) * 100 for p in (measured, before, after))
    ax.scatter(b[:, 0], b[:, 2], -b[:, 1], s=8, color=BLUE, label="predicted, before")
    ax.scatter(a[:, 0], a[:, 2], -a[:, 1], s=8, color=GREEN, label="predicted, after")
    ax.scatter(m[:, 0], m[:, 2], -m[:, 1], s=8, color=RED, label="measured")
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    ends = np.stack([m, a], axis=1)[:, :, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])
    ax.add_collection3d(Line3DCollection(ends, colors="#999999", linewidths=0.5))
    ax.set_xlabel("x, right (cm)")
    ax.set_ylabel("z, forward (cm)")
    ax.set_zlabel("-y, up (cm)")
    ax.set_title("Measured vs predicted (eye frame)")
    ax.legend(fontsize=8, loc="upper left")
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.03, top=0.95)
    return _png(fig)


def residuals_vs_joints(q: np.ndarray, residuals: np.ndarray, joint_names: list[str],
                        inliers: np.ndarray) -> bytes:
    """After-calibration residual components (predicted - measured, cm) against each joint
    angle (deg): a trend reveals an effect the model does not have."""
    n = len(joint_names)
    cols = 3
    rows = int(math.ceil(n / cols))
    fig = _figure(10, 2.4 * rows + 0.4)
    r = np.asarray(residuals) * 100
    ok = np.asarray(inliers, bool)
    for j, name in enumerate(joint_names):
        ax = fig.add_subplot(rows, cols, j + 1)
        x = np.degrees(q[:, j])
        for k, (lab, col) in enumerate(AXES):
            ax.plot(x[ok], r[ok, k], ".", ms=3, color=col, label=lab)
            if (~ok).any():
                ax.plot(x[~ok], r[~ok, k], "x", ms=4, color=col)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
        if j % cols == 0:
            ax.set_ylabel("residual (cm)", fontsize=8)
        if j >= n - cols:
            ax.set_xlabel("joint angle (deg)", fontsize=8)
        if j == 0:
            ax.legend(fontsize=7, loc="upper right", ncol=3, handletextpad=0.1)
    fig.suptitle("Residuals after calibration against each joint (x marks rejected samples)",
                 fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.4 / fig.get_figheight() + 0.04,
                        top=1 - 0.65 / fig.get_figheight(), wspace=0.22, hspace=0.5)
    return _png(fig)


def correlation_matrix(names: list[str], corr: np.ndarray) -> bytes:
    """The posterior correlation of the estimated parameters as a colour matrix (-1 blue
    to +1 red), labelled by parameter."""
    n = len(names)
    size = min(max(4.0, 0.22 * n + 2.5), 16.0)
    fig = _figure(size + 1.0, size)
    ax = fig.add_subplot()
    im = ax.imshow(np.asarray(corr), vmin=-1, vmax=1, cmap="RdBu_r", interpolation="nearest")
    fs = max(4, min(8, int(240 / max(n, 1))))
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticklabels(names, rotation=90, fontsize=fs)
    ax.set_yticklabels(names, fontsize=fs)
    ax.set_title("Posterior correlation of the estimated parameters", fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    fig.tight_layout()
    return _png(fig)


def errors_by_target(by_target: dict) -> bytes:
    """Mean distance error (cm) of each target before (blue) and after (green), training
    samples filled and held-out ones hatched, with the RMS as a black tick: one arm's
    error is not hidden in the mean over all (``by_target``:
    :func:`viscal.report.targets.target_errors`, SI)."""
    names = list(by_target)
    parts = [p for p in ("train", "test") if any(p in by_target[n]["after"] for n in names)]
    fig = _figure(max(4.5, 1.6 + 1.6 * len(names) * len(parts)), 3.2)
    ax = fig.add_subplot()
    width = 0.8 / (2 * len(parts))
    x = np.arange(len(names))
    k = 0
    for part in parts:
        for when, colour in (("before", BLUE), ("after", GREEN)):
            st = [by_target[n][when].get(part) or {} for n in names]
            mean = np.array([s.get("mean", np.nan) if s.get("n") else np.nan for s in st]) * 100
            rms = np.array([s.get("rms", np.nan) if s.get("n") else np.nan for s in st]) * 100
            pos = x - 0.4 + width * (k + 0.5)
            label = f"{when}, {'training' if part == 'train' else 'held-out'}"
            ax.bar(pos, mean, width, color=colour, alpha=0.85 if part == "train" else 0.45,
                   hatch=None if part == "train" else "//", edgecolor="k", lw=0.4, label=label)
            ax.plot(pos, rms, "_", color="k", ms=10)
            k += 1
    ax.set_xticks(x, names)
    ax.set_yscale("log")  # before (centimetres) and after (millimetres) both readable
    ax.set_ylabel("mean distance error (cm, log); tick: rms")
    ax.set_title("Error by target")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)
