"""Parameters over time with their 1-sigma bands, as a PNG (matplotlib, Agg)."""

from __future__ import annotations

import io
import math


def plot_series(robot: str, data: dict, path: str | None = None) -> bytes:
    """One panel per parameter (display units: deg, cm, ...): value and +-1 sigma against the
    calibration's time; written atomically to ``path`` if given; returns the PNG bytes."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from datetime import datetime, timezone

    from viscal.fileio import atomic_write_bytes
    from viscal.kinematics.elements import DISPLAY

    names = list(data)
    n = max(len(names), 1)
    cols = 2 if n > 3 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 2.2 * rows), squeeze=False,
                             sharex=True)
    for ax, name in zip(axes.ravel(), names):
        d = data[name]
        scale, unit = DISPLAY[d["kind"]]
        t = [datetime.fromtimestamp(s, timezone.utc) for s in d["stamp"]]
        v = np.asarray(d["value"], dtype=float) * scale
        s = np.asarray([np.nan if x is None else x for x in d["sigma"]], dtype=float) * scale
        ax.fill_between(t, v - s, v + s, alpha=0.3, lw=0)
        ax.plot(t, v, "o-", ms=3, lw=1)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    fig.suptitle(f"{robot}: parameters over time (band: +-1 sigma)", fontsize=10)
    fig.autofmt_xdate()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    png = buf.getvalue()
    if path:
        atomic_write_bytes(path, png)
    return png
