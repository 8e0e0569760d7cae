"""Plotly figures for the pages, built on the server and drawn by the static plotly.js."""

from __future__ import annotations

import json

import plotly.graph_objects as go
from plotly.utils import PlotlyJSONEncoder

COLOURS = {"estimated": "#c0392b", "measured": "#7f8c8d"}


def to_json(figure: go.Figure) -> str:
    """The figure as JSON safe to embed in a ``<script type="application/json">`` element."""
    return json.dumps(figure.to_plotly_json(), cls=PlotlyJSONEncoder).replace("</", "<\\/")


def _layout(figure: go.Figure, title: str, y_title: str, x_title: str = "programme week") -> go.Figure:
    figure.update_layout(
        title=title,
        xaxis_title=x_title,
        yaxis_title=y_title,
        margin={"l": 50, "r": 10, "t": 40, "b": 40},
        height=320,
        legend={"orientation": "h", "y": -0.25},
    )
    return figure


def progress_figure(weeks: list[dict], trend: dict, key: str, title: str) -> go.Figure:
    """Normalised weekly values, estimated and measured, with their least-squares lines and r^2 in the legend."""
    figure = go.Figure()
    x = [w["week"] for w in weeks]
    for side in ("estimated", "measured"):
        y = [w[key][side] for w in weeks]
        figure.add_trace(go.Scatter(x=x, y=y, mode="markers", name=side, marker={"color": COLOURS[side], "size": 9}))
        line = trend.get(key, {}).get(side)
        if line and x and line["slope_per_week"] is not None:  # one week has no trend
            r2 = "n/a" if line["r2"] is None else f"{line['r2']:.2f}"
            figure.add_trace(
                go.Scatter(
                    x=[min(x), max(x)],
                    y=[line["intercept"] + line["slope_per_week"] * w for w in (min(x), max(x))],
                    mode="lines",
                    line={"dash": "dot", "color": COLOURS[side]},
                    name=f"{side} trend: {line['increase_pct']:+.1f} pp, r² {r2}",
                )
            )
    return _layout(figure, title, "fraction of the patient's best")


def symmetry_figure(weeks: list[dict], threshold: float) -> go.Figure:
    figure = go.Figure()
    x = [w["week"] for w in weeks]
    for side in ("estimated", "measured"):
        figure.add_trace(
            go.Scatter(
                x=x,
                y=[w["symmetry_pct"][side] for w in weeks],
                mode="lines+markers",
                name=side,
                line={"color": COLOURS[side]},
            )
        )
    if x:
        figure.add_trace(
            go.Scatter(
                x=[min(x), max(x)],
                y=[threshold, threshold],
                mode="lines",
                line={"color": "#0b6e99", "dash": "dash"},
                name=f"{threshold:.0f} % threshold",
            )
        )
    return _layout(figure, "Percent symmetry (repetitions)", "%")


def series_figure(block: dict, estimated: str, measured: str, title: str, unit: str) -> go.Figure:
    figure = go.Figure()
    figure.add_trace(
        go.Scatter(
            x=block["time_s"], y=block[estimated], mode="lines", name="estimated", line={"color": COLOURS["estimated"]}
        )
    )
    if block.get(measured):
        figure.add_trace(
            go.Scatter(
                x=block["time_s"], y=block[measured], mode="lines", name="measured", line={"color": COLOURS["measured"]}
            )
        )
    return _layout(figure, title, unit, "time (s)")


def cohort_figure(trends: dict, key: str, title: str) -> go.Figure:
    weeks: dict[int, dict] = {}
    for side in ("estimated", "measured"):
        block = trends.get(key, {}).get(side) or {"weeks": [], "mean": []}
        for week, mean in zip(block["weeks"], block["mean"], strict=True):
            weeks.setdefault(week, {"week": week, key: {"estimated": None, "measured": None}})[key][side] = mean
    return progress_figure(sorted(weeks.values(), key=lambda w: w["week"]), trends, key, title)
