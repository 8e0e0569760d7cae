"""The PDF report's charts as ReportLab vector drawings: points, lines, bands and intervals on axes scaled to the data.

Each chart fits the report's frame (A4 less its margins, about 159 mm), carries its own colour key
under the plot, and states its axes' units: a chart printed for a surgeon must read alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reportlab.graphics.shapes import Circle, Drawing, Line, Rect, String
from reportlab.lib import colors
from reportlab.lib.units import mm

ESTIMATED = colors.HexColor("#c0392b")
MEASURED = colors.HexColor("#7f8c8d")
THRESHOLD = colors.HexColor("#0b6e99")
#: Drawing size and the plot's box inside it (mm): the key and the axis titles fit below the plot.
WIDTH, HEIGHT = 155, 92
PLOT_X, PLOT_Y, PLOT_W, PLOT_H = 18, 42, 132, 40


@dataclass
class Series:
    """One thing drawn: ``points`` as markers, or as a ``line`` (dashed with ``dash``), in ``colour``."""

    label: str
    colour: colors.Color
    points: list[tuple[float, float]]
    line: bool = False
    dash: tuple[float, float] | None = None
    #: Per point, its 95 % interval (low, high) or ``None``: drawn as bars.
    intervals: list[tuple[float, float] | None] = field(default_factory=list)


@dataclass
class Band:
    """A shaded horizontal band (``low`` to ``high`` on the y axis) and what it means."""

    low: float
    high: float
    label: str


def _bounds(series: list[Series], band: Band | None) -> tuple[float, float, float, float]:
    xs = [x for s in series for x, _ in s.points]
    ys = [y for s in series for _, y in s.points]
    ys += [v for s in series for i in s.intervals if i for v in i]
    if band:
        ys += [band.low, band.high]
    x0, x1 = min(xs) - 0.5, max(xs) + 0.5
    y0, y1 = min(ys), max(ys)
    pad = 0.08 * (y1 - y0) if y1 > y0 else max(abs(y0) * 0.1, 1.0)
    return x0, x1, y0 - pad, y1 + pad


def _ticks(low: float, high: float, count: int = 5) -> list[float]:
    """Round tick values inside [low, high]: a step of 1, 2 or 5 times a power of ten."""
    raw = (high - low) / count
    power = 10 ** int(f"{raw:e}".split("e")[1])
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = step * -(-low // step)
    return [first + k * step for k in range(int((high - first) // step) + 1)]


def _tick_text(value: float) -> str:
    return f"{value:,.0f}" if abs(value) >= 10 else f"{value:.2g}" if value else "0"


def chart(title: str, series: list[Series], *, x_title: str, y_title: str, band: Band | None = None) -> Drawing:
    """A chart of ``series`` (and ``band``, under them) with axes scaled to the data and a colour key."""
    drawing = Drawing(WIDTH * mm, HEIGHT * mm)
    drawing.add(String(PLOT_X * mm, (HEIGHT - 4) * mm, title, fontSize=10))
    series = [s for s in series if s.points]
    if not series:
        drawing.add(String(PLOT_X * mm, PLOT_Y * mm, "no processed sessions yet", fontSize=9))
        return drawing
    x0, x1, y0, y1 = _bounds(series, band)

    def at(x: float, y: float) -> tuple[float, float]:
        return (PLOT_X + (x - x0) / (x1 - x0) * PLOT_W) * mm, (PLOT_Y + (y - y0) / (y1 - y0) * PLOT_H) * mm

    drawing.add(Rect(PLOT_X * mm, PLOT_Y * mm, PLOT_W * mm, PLOT_H * mm, fillColor=None, strokeColor=colors.grey))
    if band:
        (left, low), (right, high) = at(x0, band.low), at(x1, band.high)
        drawing.add(
            Rect(left, low, right - left, high - low, fillColor=colors.Color(0.75, 0.22, 0.17, 0.12), strokeColor=None)
        )
    _axes(drawing, at, (x0, x1, y0, y1), x_title, y_title)
    for s in series:
        _draw(drawing, s, at)
    _key(drawing, series, band)
    return drawing


def _axes(drawing: Drawing, at, bounds: tuple[float, float, float, float], x_title: str, y_title: str) -> None:
    x0, x1, y0, y1 = bounds
    for tick in _ticks(y0, y1):
        x, y = at(x0, tick)
        drawing.add(String(x - 1.5 * mm, y - 1 * mm, _tick_text(tick), fontSize=7, textAnchor="end"))
        drawing.add(Line(x, y, x + PLOT_W * mm, y, strokeColor=colors.Color(0, 0, 0, 0.08)))
    for tick in _ticks(x0, x1, count=min(12, max(1, int(x1 - x0)))):
        x, y = at(tick, y0)
        drawing.add(String(x, y - 4 * mm, f"{tick:.0f}", fontSize=7, textAnchor="middle"))
    drawing.add(String((PLOT_X + PLOT_W / 2) * mm, (PLOT_Y - 9) * mm, x_title, fontSize=8, textAnchor="middle"))
    drawing.add(String(PLOT_X * mm, (PLOT_Y + PLOT_H + 1.5) * mm, y_title, fontSize=7, fillColor=colors.grey))


def _draw(drawing: Drawing, s: Series, at) -> None:
    if s.line:
        for (xa, ya), (xb, yb) in zip(s.points, s.points[1:], strict=False):
            line = Line(*at(xa, ya), *at(xb, yb), strokeColor=s.colour, strokeWidth=1)
            if s.dash:
                line.strokeDashArray = s.dash
            drawing.add(line)
        return
    for k, (x, y) in enumerate(s.points):
        interval = s.intervals[k] if k < len(s.intervals) else None
        if interval:
            drawing.add(Line(*at(x, interval[0]), *at(x, interval[1]), strokeColor=s.colour, strokeWidth=0.8))
        drawing.add(Circle(*at(x, y), 1.1 * mm, fillColor=s.colour, strokeColor=None))


def _key(drawing: Drawing, series: list[Series], band: Band | None) -> None:
    """The colour key under the plot, one entry to a row."""
    entries = [(s.colour, s.label, s.line, s.dash) for s in series]
    if band:
        entries.append((colors.Color(0.75, 0.22, 0.17, 0.25), band.label, None, None))
    if any(s.intervals and any(s.intervals) for s in series):
        entries.append((ESTIMATED, "bars: 95 % interval of the estimate", True, None))
    for k, (colour, label, line, dash) in enumerate(entries):
        x, y = PLOT_X * mm, (PLOT_Y - 14 - 4.2 * k) * mm
        if line is None:
            drawing.add(Rect(x, y - 1 * mm, 5 * mm, 3 * mm, fillColor=colour, strokeColor=None))
        elif line:
            mark = Line(x, y + 0.5 * mm, x + 5 * mm, y + 0.5 * mm, strokeColor=colour, strokeWidth=1)
            if dash:
                mark.strokeDashArray = dash
            drawing.add(mark)
        else:
            drawing.add(Circle(x + 2.5 * mm, y + 0.5 * mm, 1.1 * mm, fillColor=colour, strokeColor=None))
        drawing.add(String(x + 7 * mm, y, label, fontSize=7))
