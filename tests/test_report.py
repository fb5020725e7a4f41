"""The calibration report: self-contained HTML, PNG figures with the expected elements,
`viscal report` and `viscal calibrate --report`, typed errors for bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("matplotlib")
cv2 = pytest.importorskip("cv2")

from viscal.calibrate.engine import calibrate_set  # noqa: E402
from viscal.cli import main  # noqa: E402
from viscal.dataset import write_set  # noqa: E402
from viscal.errors import ViscalError  # noqa: E402
from viscal.report.html import FIGURES, build_report, write_report  # noqa: E402
from viscal.sim.cli import simulate_set  # noqa: E402


@pytest.fixture(scope="module")
def calibrated():
    nominal, _, cs = simulate_set("robonaut-a", 80, 0.01, 0, 0, 1, outliers=0.05)
    cs.valid[5] = False
    cs.reason[5] = "fixture not found"
    return calibrate_set(nominal, cs, "full"), cs


def _decode(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 300
    return img


def _has(img, bgr, tol=40, n=30) -> bool:
    d = np.abs(img.astype(int) - np.array(bgr)).max(axis=2)
    return int((d < tol).sum()) >= n


RED, BLUE, GREEN = (40, 40, 230), (255, 110, 30), (60, 168, 40)


def test_report_html_has_every_section(calibrated):
    res, cs = calibrated
    rep = build_report(res, cs, data_path="day0.csv")
    h = rep.html
    assert set(rep.figures) == set(FIGURES) | {"correlation"}  # no pose measurements: no rotation
    assert h.count("<table class='dh'>") == 2
    assert "Angles in degrees, lengths in cm" in h and "±" in h      # σ under the estimates
    assert "condition" in h and all(f"<th>O{k}</th>" in h for k in range(1, 6))
    for name, reason in res.unidentifiable:                            # held, with reasons
        assert name in h
    assert len(res.rejected) >= 3
    rej = h[h.index("id='rejected'"):]
    for i, _ in res.rejected:
        assert f"<th>{i}</th>" in rej
    assert "fixture not found" in h                                   # invalid in the set
    assert "visual measurement" in h and "previous calibration" in h and "updated calibration" in h
    # self-contained: every image is embedded, nothing is fetched
    srcs = re.findall(r"src='([^']*)'", h)
    assert len(srcs) == 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in h and "https://" not in h


def test_figures_show_the_expected_elements(calibrated):
    res, cs = calibrated
    figs = build_report(res, cs).figures
    err = _decode(figs["errors"])
    assert _has(err, BLUE) and _has(err, GREEN)
    pts = _decode(figs["points3d"])
    assert _has(pts, RED) and _has(pts, BLUE) and _has(pts, GREEN)
    hist = _decode(figs["histogram"])
    b, g, r = (hist[..., k].astype(int) for k in range(3))
    assert ((b > r + 60) & (b > g + 30)).sum() > 200    # blue bars (translucent)
    assert ((g > r + 40) & (g > b + 20)).sum() > 200    # green bars
    resid = _decode(figs["residuals"])
    assert resid.shape[0] > 500  # a panel per joint (9 joints: 3 rows)


def test_write_report_files_and_errors(calibrated, tmp_path):
    res, cs = calibrated
    path = write_report(res, cs, tmp_path / "rep")
    assert path.name == "report.html" and path.stat().st_size > 10_000
    for name in FIGURES:
        png = (tmp_path / "rep" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    with pytest.raises(ViscalError, match="folder"):
        write_report(res, cs, tmp_path / "r.html")
    with pytest.raises(ViscalError, match="parent"):
        write_report(res, cs, tmp_path / "no" / "such" / "dir")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ViscalError, match="not a folder"):
        write_report(res, cs, tmp_path / "afile")


def test_report_and_calibrate_report_cli(tmp_path, capsys):
    _, _, cs = simulate_set("robonaut-a", 40, 0.005, 0, 1, 2)
    data = tmp_path / "day1.csv"
    write_set(data, cs)
    assert main(["report", str(data), "--robot", "robonaut-a", "--mode", "daily",
                 "-o", str(tmp_path / "r1")]) == 0
    assert "report:" in capsys.readouterr().out
    html = (tmp_path / "r1" / "report.html").read_text()
    assert "daily calibration of robonaut-a" in html
    assert main(["calibrate", str(data), "--robot", "robonaut-a", "--mode", "daily",
                 "--holdout", "0.25", "--report", str(tmp_path / "r2")]) == 0
    html = (tmp_path / "r2" / "report.html").read_text()
    assert "held-out samples" in html
    assert all((tmp_path / "r2" / f"{n}.png").exists() for n in FIGURES)


@pytest.mark.parametrize("args,needle", [
    (["report", "missing.csv", "--robot", "robonaut-a", "-o", "out"], "missing.csv"),
    (["report", "{data}", "--robot", "robonaut-z", "-o", "out"], "unknown robot"),
    (["report", "{data}", "--robot", "robonaut-a", "-o", "{tmp}/r.html"], "folder"),
])
def test_report_cli_bad_input_exit_2_one_line(tmp_path, capsys, args, needle):
    _, _, cs = simulate_set("robonaut-a", 30, 0.005, 0, 0, 2)
    write_set(tmp_path / "s.csv", cs)
    args = [a.format(data=tmp_path / "s.csv", tmp=tmp_path) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
