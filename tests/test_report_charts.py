"""The PDF report's charts: inside the page, axes that follow the data, and a key for every colour."""

from __future__ import annotations

import pytest
from reportlab.graphics.shapes import String
from reportlab.lib.pagesizes import A4
from reportlab.lib.units import inch

from sessions.report_charts import ESTIMATED, MEASURED, Band, Series, _bounds, _ticks, chart


def _texts(drawing) -> list[str]:
    return [item.text for item in drawing.contents if isinstance(item, String)]


def test_it_fits_the_reports_frame() -> None:
    """SimpleDocTemplate's frame is A4 less an inch each side; the legend once ran past it."""
    drawing = chart("LSI", [Series("LSI", ESTIMATED, [(1, 70.0), (12, 95.0)])], x_title="week", y_title="%")
    assert drawing.width <= A4[0] - 2 * inch


def test_its_axes_follow_the_data_not_zero() -> None:
    """Normalised values of 0.8-1.0 once sat on a 0-1 axis, squashed into its top fifth."""
    series = [Series("estimated", ESTIMATED, [(1, 0.82), (2, 0.9), (3, 1.0)], intervals=[None, (0.85, 0.97), None])]
    x0, x1, y0, y1 = _bounds(series, Band(0.78, 0.86, "noise"))
    assert (x0, x1) == (0.5, 3.5)
    spread = 1.0 - 0.78  # the band's low edge to the highest point, padded 8 % each side
    assert (y0, y1) == pytest.approx((0.78 - 0.08 * spread, 1.0 + 0.08 * spread), abs=1e-12)


def test_its_ticks_are_round_numbers_inside_the_axis() -> None:
    # Steps of 1, 2 or 5 x a power of ten; float steps carry round-off well under 1e-12.
    assert _ticks(0.7, 1.02) == pytest.approx([0.7, 0.8, 0.9, 1.0], abs=1e-12)
    assert _ticks(613.0, 1480.0) == pytest.approx([800.0, 1000.0, 1200.0, 1400.0], abs=1e-9)


def test_its_key_names_every_colour_band_and_interval() -> None:
    series = [
        Series("estimated (camera)", ESTIMATED, [(1, 0.8), (2, 0.9)], intervals=[(0.7, 0.9), None]),
        Series("measured (instrumented machine)", MEASURED, [(1, 0.85), (2, 0.95)]),
    ]
    texts = _texts(chart("Peak", series, x_title="week", y_title="share", band=Band(0.7, 0.9, "first week +- MDC95")))
    for label in ("estimated (camera)", "measured (instrumented machine)", "first week +- MDC95"):
        assert label in texts
    assert "bars: 95 % interval of the estimate" in texts
