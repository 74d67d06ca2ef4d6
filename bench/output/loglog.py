"""A log-log line plot as SVG text: what a run's Allan deviation needs (``STEM.adev.svg``), without matplotlib.

matplotlib's import and one figure were 41 MB and a second of a 3-hour run's 14 (its peak, at the end); an
SVG is text that every browser, GitHub and the Rerun-free review of a run's folder show as drawn. Axes are
decades: ticks and grid at each power of ten the data spans (at 2 and 5 too where it spans fewer than three).
Coordinates are the SVG's user units (pixels of a WIDTH x HEIGHT figure), y downwards.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape

WIDTH, HEIGHT = 640, 420
LEFT, RIGHT, TOP, BOTTOM = 78, 18, 34, 52  # the plot area's margins
FONT = "font-family='DejaVu Sans, Helvetica, Arial, sans-serif' font-size='12'"


@dataclass(frozen=True)
class Line:
    """One series: its points (x > 0 and y > 0 drawn; others break the line), its name in the legend, its
    colour, a dash pattern ("" solid) and whether each point gets a marker."""

    x: Sequence[float]
    y: Sequence[float]
    name: str
    color: str
    dash: str = ""
    markers: bool = True


def decades(lo: float, hi: float) -> tuple[int, int]:
    """The powers of ten that bracket [lo, hi] (lo, hi > 0): floor(log10 lo), ceil(log10 hi), at least one apart."""
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    return a, max(b, a + 1)


def ticks(a: int, b: int) -> list[float]:
    """The grid lines between 10^a and 10^b: each decade, and 2 and 5 of each where there are fewer than three."""
    steps = (1.0,) if b - a >= 3 else (1.0, 2.0, 5.0)
    return [m * 10.0**e for e in range(a, b + 1) for m in steps if m * 10.0**e <= 10.0**b * (1 + 1e-12)]


def _label(v: float) -> str:
    return f"{v:g}"


class Axes:
    """Maps data to the figure: x over [10^xa, 10^xb] left to right, y over [10^ya, 10^yb] bottom to top."""

    def __init__(self, xr: tuple[int, int], yr: tuple[int, int]) -> None:
        self.xr, self.yr = xr, yr
        self.w, self.h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM

    def px(self, x: float) -> float:
        return LEFT + (math.log10(x) - self.xr[0]) / (self.xr[1] - self.xr[0]) * self.w

    def py(self, y: float) -> float:
        return TOP + self.h - (math.log10(y) - self.yr[0]) / (self.yr[1] - self.yr[0]) * self.h


def _runs(line: Line, ax: Axes) -> list[list[tuple[float, float]]]:
    """The line's stretches of drawable points, as figure coordinates."""
    out: list[list[tuple[float, float]]] = [[]]
    for x, y in zip(line.x, line.y, strict=True):
        if x > 0 and y > 0 and math.isfinite(x) and math.isfinite(y):
            out[-1].append((ax.px(x), ax.py(y)))
        elif out[-1]:
            out.append([])
    return [r for r in out if r]


def svg(lines: Sequence[Line], *, title: str, xlabel: str, ylabel: str) -> str:
    """The figure: axes spanning every line's drawable points (a decade around 1 if none), grid, tick labels,
    the lines, a legend at the upper right."""
    xs = [x for ln in lines for x, y in zip(ln.x, ln.y, strict=True) if x > 0 and y > 0 and math.isfinite(x * y)]
    ys = [y for ln in lines for x, y in zip(ln.x, ln.y, strict=True) if x > 0 and y > 0 and math.isfinite(x * y)]
    ax = Axes(decades(min(xs), max(xs)) if xs else (0, 1), decades(min(ys), max(ys)) if ys else (0, 1))
    x0, x1, y0, y1 = LEFT, LEFT + ax.w, TOP, TOP + ax.h
    out = [
        f"<svg xmlns='http://www.w3.org/2000/svg' width='{WIDTH}' height='{HEIGHT}' viewBox='0 0 {WIDTH} {HEIGHT}'>",
        f"<rect width='{WIDTH}' height='{HEIGHT}' fill='white'/>",
        f"<text x='{WIDTH / 2:g}' y='20' text-anchor='middle' {FONT}>{escape(title)}</text>",
    ]
    for v in ticks(*ax.xr):
        x = ax.px(v)
        major = math.isclose(math.log10(v), round(math.log10(v)))
        out.append(
            f"<line x1='{x:.2f}' y1='{y0}' x2='{x:.2f}' y2='{y1}' stroke='#ccc' stroke-width='{1 if major else 0.5}'/>"
        )
        out.append(f"<text x='{x:.2f}' y='{y1 + 16}' text-anchor='middle' {FONT}>{_label(v)}</text>")
    for v in ticks(*ax.yr):
        y = ax.py(v)
        major = math.isclose(math.log10(v), round(math.log10(v)))
        out.append(
            f"<line x1='{x0}' y1='{y:.2f}' x2='{x1}' y2='{y:.2f}' stroke='#ccc' stroke-width='{1 if major else 0.5}'/>"
        )
        out.append(f"<text x='{x0 - 6}' y='{y + 4:.2f}' text-anchor='end' {FONT}>{_label(v)}</text>")
    out.append(f"<rect x='{x0}' y='{y0}' width='{ax.w}' height='{ax.h}' fill='none' stroke='black'/>")
    out.append(f"<text x='{(x0 + x1) / 2:g}' y='{HEIGHT - 12}' text-anchor='middle' {FONT}>{escape(xlabel)}</text>")
    out.append(
        f"<text x='16' y='{(y0 + y1) / 2:g}' text-anchor='middle' transform='rotate(-90 16 {(y0 + y1) / 2:g})' "
        f"{FONT}>{escape(ylabel)}</text>"
    )
    for i, ln in enumerate(lines):
        dash = f" stroke-dasharray='{ln.dash}'" if ln.dash else ""
        out.append(f"<g class='series' data-name='{escape(ln.name, quote=True)}'>")
        for run in _runs(ln, ax):
            points = " ".join(f"{x:.2f},{y:.2f}" for x, y in run)
            out.append(f"<polyline points='{points}' fill='none' stroke='{ln.color}' stroke-width='1.5'{dash}/>")
            if ln.markers:
                out += [f"<circle cx='{x:.2f}' cy='{y:.2f}' r='2.5' fill='{ln.color}'/>" for x, y in run]
        out.append("</g>")
        ly = y0 + 16 + 18 * i  # the legend, at the upper right
        out.append(
            f"<line x1='{x1 - 236}' y1='{ly - 4}' x2='{x1 - 212}' y2='{ly - 4}' "
            f"stroke='{ln.color}' stroke-width='1.5'{dash}/>"
        )
        out.append(f"<text x='{x1 - 206}' y='{ly}' {FONT}>{escape(ln.name)}</text>")
    out.append("</svg>")
    return "\n".join(out) + "\n"
