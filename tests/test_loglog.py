"""The SVG log-log plot of a run's Allan deviation (bench/output/loglog.py): its points where the axes put
them, its decades, what it leaves out."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import pytest

from bench.output import loglog

SVG = "{http://www.w3.org/2000/svg}"


def _points(g: ET.Element) -> list[list[tuple[float, float]]]:
    return [
        [(float(x), float(y)) for x, y in (p.split(",") for p in line.get("points", "").split())]
        for line in g.findall(f"{SVG}polyline")
    ]


def test_the_axes_span_the_decades_of_the_data_and_place_each_point_by_its_logarithm() -> None:
    tau = [0.01 * 2**k for k in range(12)]  # 0.01 .. 20.48 s: decades 10^-2 .. 10^2
    dev = [100.0 / t for t in tau]  # 10^4 .. 4.9: decades 10^0 .. 10^4
    root = ET.fromstring(loglog.svg([loglog.Line(tau, dev, "a", "red")], title="t", xlabel="x", ylabel="y"))
    assert root.get("width") == str(loglog.WIDTH)
    (run,) = _points(root.find(f"{SVG}g"))  # type: ignore[arg-type]
    ax = loglog.Axes((-2, 2), (0, 4))
    for (px, py), t, d in zip(run, tau, dev, strict=True):
        assert px == pytest.approx(ax.px(t), abs=0.01) and py == pytest.approx(ax.py(d), abs=0.01)
    left, right = loglog.LEFT, loglog.WIDTH - loglog.RIGHT
    top, bottom = loglog.TOP, loglog.HEIGHT - loglog.BOTTOM
    assert ax.px(0.01) == pytest.approx(left) and ax.px(100.0) == pytest.approx(right)
    assert ax.py(1.0) == pytest.approx(bottom) and ax.py(1e4) == pytest.approx(top)
    assert all(left <= x <= right and top <= y <= bottom for x, y in run)
    labels = {t.text for t in root.iter(f"{SVG}text")}
    assert {"0.01", "0.1", "1", "10", "100", "10000"} <= labels and {"t", "x", "y", "a"} <= labels


def test_ticks_are_decades_and_within_a_narrow_span_their_twos_and_fives() -> None:
    assert loglog.ticks(-2, 2) == [0.01, 0.1, 1.0, 10.0, 100.0]
    assert loglog.ticks(0, 1) == [1.0, 2.0, 5.0, 10.0]
    assert loglog.decades(0.5, 0.5) == (-1, 0) and loglog.decades(1.0, 1000.0) == (0, 3)


def test_points_that_a_log_axis_cannot_show_break_the_line_and_names_are_escaped() -> None:
    x = [1.0, 2.0, 3.0, 4.0, 5.0]
    y = [1.0, math.nan, 3.0, 0.0, 5.0]
    root = ET.fromstring(loglog.svg([loglog.Line(x, y, "a < b & c", "blue")], title="<t>", xlabel="x", ylabel="y"))
    g = root.find(f"{SVG}g")
    assert g is not None and g.get("data-name") == "a < b & c"
    assert [len(r) for r in _points(g)] == [1, 1, 1]  # three stretches of one point: nothing drawn through a gap
    assert "<t>" in {t.text for t in root.iter(f"{SVG}text")}


def test_a_plot_with_nothing_to_draw_is_still_a_figure() -> None:
    root = ET.fromstring(loglog.svg([loglog.Line([], [], "none", "k")], title="t", xlabel="x", ylabel="y"))
    assert root.find(f"{SVG}g") is not None and not _points(root.find(f"{SVG}g"))  # type: ignore[arg-type]
