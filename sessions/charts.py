"""Plotly figures for the pages, built on the server and drawn by the static plotly.js."""

from __future__ import annotations

import json

import numpy as np
import plotly.graph_objects as go
from plotly.utils import PlotlyJSONEncoder

from estimation import trend_text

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


def _interval_bars(marker: go.Scatter, intervals: list, values: list) -> None:
    """Error bars of each week's 95 % interval (the estimated peak, where the machine is calibrated)."""
    pairs = list(zip(intervals, values, strict=True))
    if not any(i for i, _ in pairs):
        return
    marker.error_y = {
        "type": "data",
        "symmetric": False,
        "array": [i[1] - v if i and v is not None else None for i, v in pairs],
        "arrayminus": [v - i[0] if i and v is not None else None for i, v in pairs],
        "color": COLOURS["estimated"],
    }


#: Each normalised progress key and the raw block it divides (``patient_weeks``' entries hold both).
RAW_BLOCKS = {"reps_normalized": "reps", "peak_force_normalized": "peak_force_n"}


def _detectable_change_band(figure: go.Figure, weeks: list[dict], key: str, mdc95: float) -> None:
    """Shade first week's estimate +- MDC95 (a change inside is noise) and ring the weeks beyond it.

    The MDC95 is in the metric's own unit; the chart's scale is the patient's best week, so the
    band's half-width is MDC95 over that best (raw / normalised of any week).
    """
    raw_key = RAW_BLOCKS[key]
    known = [w for w in weeks if w[raw_key]["estimated"] is not None and w[key]["estimated"]]
    if not known:
        return
    best = known[0][raw_key]["estimated"] / known[0][key]["estimated"]
    first = known[0]
    centre, half = first[key]["estimated"], mdc95 / best
    figure.add_hrect(
        y0=centre - half,
        y1=centre + half,
        fillcolor=COLOURS["estimated"],
        opacity=0.1,
        line_width=0,
        annotation_text=f"week {first['week']} +- MDC95 ({mdc95:.3g}): noise",
        annotation_position="top left",
    )
    beyond = [w for w in known[1:] if abs(w[raw_key]["estimated"] - first[raw_key]["estimated"]) > mdc95]
    figure.add_trace(
        go.Scatter(
            x=[w["week"] for w in beyond],
            y=[w[key]["estimated"] for w in beyond],
            mode="markers",
            name="change beyond the MDC95",
            marker={"symbol": "circle-open", "size": 17, "color": "#0b6e99", "line": {"width": 2}},
        )
    )


def progress_figure(weeks: list[dict], trend: dict, key: str, title: str, *, mdc95: float | None = None) -> go.Figure:
    """Normalised weekly values, estimated and measured, with their least-squares lines and r^2 in the legend.

    With the clinic's ``mdc95`` for the metric (its own unit), the estimate's changes from the first
    week that stay within it are drawn as a band of noise and larger ones are ringed.
    """
    figure = go.Figure()
    x = [w["week"] for w in weeks]
    for side in ("estimated", "measured"):
        y = [w[key][side] for w in weeks]
        marker = go.Scatter(x=x, y=y, mode="markers", name=side, marker={"color": COLOURS[side], "size": 9})
        if side == "estimated":
            _interval_bars(marker, [w[key].get("interval") for w in weeks], y)
        figure.add_trace(marker)
        line = trend.get(key, {}).get(side)
        if line and x and line["slope_per_week"] is not None:  # one week has no trend
            figure.add_trace(
                go.Scatter(
                    x=[min(x), max(x)],
                    y=[line["intercept"] + line["slope_per_week"] * w for w in (min(x), max(x))],
                    mode="lines",
                    line={"dash": "dot", "color": COLOURS[side]},
                    name=f"{side} trend: {trend_text(line)}",
                )
            )
    if mdc95 is not None:
        _detectable_change_band(figure, weeks, key, mdc95)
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


def geometry_figure(geometry: dict) -> go.Figure:
    """The hip's 3-D cloud (camera frame) with the fitted rail line (default) or the PCA plane (paper)."""
    points = np.asarray(geometry["points_m"], dtype=float).reshape(-1, 3)
    figure = go.Figure()
    figure.add_trace(
        go.Scatter3d(
            x=points[:, 0],
            y=points[:, 1],
            z=points[:, 2],
            mode="markers",
            name="hip",
            marker={"size": 2, "color": "#2e86c1"},
        )
    )
    if "line" in geometry:
        origin, direction = np.asarray(geometry["line"]["origin_m"]), np.asarray(geometry["line"]["direction"])
        span = np.ptp((points - origin) @ direction) if len(points) else 0.5
        ends = np.array([origin - 0.6 * span * direction, origin + 0.6 * span * direction])
        figure.add_trace(
            go.Scatter3d(
                x=ends[:, 0],
                y=ends[:, 1],
                z=ends[:, 2],
                mode="lines",
                name="rail line",
                line={"color": "#c0392b", "width": 6},
            )
        )
    if "plane" in geometry:
        centre, normal = np.asarray(geometry["plane"]["centre_m"]), np.asarray(geometry["plane"]["normal"])
        u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        corners = np.array([centre + 0.4 * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        figure.add_trace(
            go.Mesh3d(
                x=corners[:, 0],
                y=corners[:, 1],
                z=corners[:, 2],
                i=[0, 0],
                j=[1, 2],
                k=[2, 3],
                opacity=0.3,
                color="#7f8c8d",
                name="PCA plane",
            )
        )
    ranges, hidden = _framed(points)
    scene = {"aspectmode": "data", "xaxis_title": "X (m)", "yaxis_title": "Y (m)", "zaxis_title": "Z (m)"}
    for axis, span in zip(("xaxis", "yaxis", "zaxis"), ranges, strict=True):
        scene[axis] = {"title": scene.pop(f"{axis}_title"), "range": span}
    title = "Hip point cloud" + (f" ({hidden} far outliers outside the frame)" if hidden else "")
    figure.update_layout(title=title, height=420, margin={"l": 0, "r": 0, "t": 40, "b": 0}, scene=scene)
    return figure


def _framed(points: np.ndarray) -> tuple[list[list[float]], int]:
    """Axis ranges around the cloud's inliers (15 % margin), and how many points fall outside them.

    Inliers lie within Tukey's far fences (3 interquartile ranges beyond the quartiles) on every
    axis. A few triangulation outliers metres away would otherwise set the axes, and the cloud the
    therapist looks at would shrink to a dot (one outlier at 15 m did).
    """
    finite = points[np.isfinite(points).all(axis=1)]
    if not len(finite):
        return [[-1.0, 1.0]] * 3, 0
    q1, q3 = np.percentile(finite, [25, 75], axis=0)
    fence = 3.0 * (q3 - q1)
    inside = np.all((finite >= q1 - fence) & (finite <= q3 + fence), axis=1)
    low, high = finite[inside].min(axis=0), finite[inside].max(axis=0)
    margin = max(0.05, 0.15 * float(np.max(high - low)))
    ranges = [[float(a - margin), float(b + margin)] for a, b in zip(low, high, strict=True)]
    return ranges, int(np.sum(~inside))


def fit_figure(fit) -> go.Figure:
    """A machine fit's held-out trials: estimated against measured peak force, entered and fitted parameters."""
    figure = go.Figure()
    rows = [r for r in fit.held_out if r["peak_measured_n"] is not None]
    for key, name, colour in (
        ("peak_entered_n", "entered", COLOURS["measured"]),
        ("peak_fitted_n", "fitted", COLOURS["estimated"]),
    ):
        shown = [r for r in rows if r[key] is not None]
        figure.add_trace(
            go.Scatter(
                x=[r["peak_measured_n"] for r in shown],
                y=[r[key] for r in shown],
                mode="markers",
                name=f"{name} parameters",
                marker={"color": colour, "size": 7},
                text=[f"trial {r['trial']}" for r in shown],
            )
        )
    if rows:
        span = [min(r["peak_measured_n"] for r in rows), max(r["peak_measured_n"] for r in rows)]
        figure.add_trace(
            go.Scatter(x=span, y=span, mode="lines", name="estimate = plate", line={"dash": "dot", "color": "#333"})
        )
    title = f"Fit v{fit.version}: peak force of each held-out trial"
    return _layout(figure, title, "estimated peak force (N)", "force plate's peak force (N)")
