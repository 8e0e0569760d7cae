"""Plotly figures for the pages, built on the server and drawn by the static plotly.js."""

from __future__ import annotations

import numpy as np

from estimation import lsi_mdc95, trend_text

from .figures import Figure, to_json, trace

__all__ = ["Figure", "to_json"]

COLOURS = {"estimated": "#c0392b", "measured": "#7f8c8d"}


def newtons(value: float | None) -> str:
    """A force in plain units for pages and the report: ``1,073 N``."""
    return "-" if value is None else f"{value:,.0f} N"


def _layout(figure: Figure, title: str, y_title: str, x_title: str = "programme week") -> Figure:
    figure.layout |= {
        "title": {"text": title},
        "xaxis": {"title": {"text": x_title}},
        "yaxis": {"title": {"text": y_title}},
        "margin": {"l": 50, "r": 10, "t": 40, "b": 40},
        "height": 320,
        "legend": {"orientation": "h", "y": -0.25},
    }
    return figure


def _interval_bars(marker: dict, intervals: list, values: list) -> None:
    """Error bars of each week's 95 % interval (the estimated peak, where the machine is calibrated)."""
    pairs = list(zip(intervals, values, strict=True))
    if not any(i for i, _ in pairs):
        return
    marker["error_y"] = {
        "type": "data",
        "symmetric": False,
        "array": [i[1] - v if i and v is not None else None for i, v in pairs],
        "arrayminus": [v - i[0] if i and v is not None else None for i, v in pairs],
        "color": COLOURS["estimated"],
    }


#: Each normalised progress key and the raw block it divides (``patient_weeks``' entries hold both).
RAW_BLOCKS = {"reps_normalized": "reps", "peak_force_normalized": "peak_force_n"}


def mdc_text(mdc95: float, raw_key: str) -> str:
    """An MDC95 in its metric's plain unit: ``1,073 N`` for a peak force, ``2.9 repetitions``."""
    return newtons(mdc95) if raw_key == "peak_force_n" else f"{mdc95:.1f} repetitions"


def normalised_band(weeks: list[dict], key: str, mdc95: float) -> tuple[float, float, list[dict]] | None:
    """The first week's normalised estimate and the MDC95's half-width on the normalised scale.

    The MDC95 is in the metric's own unit; the chart's scale is the patient's best week, so the
    half-width is MDC95 over that best (raw / normalised of any week). Also returns the weeks with an
    estimate, first week first; ``None`` when there is none.
    """
    raw_key = RAW_BLOCKS[key]
    known = [w for w in weeks if w[raw_key]["estimated"] is not None and w[key]["estimated"]]
    if not known:
        return None
    best = known[0][raw_key]["estimated"] / known[0][key]["estimated"]
    return known[0][key]["estimated"], mdc95 / best, known


def _ring(figure: Figure, x: list, y: list) -> None:
    """Ring the points whose change from the first week is beyond the MDC95."""
    figure.add_trace(
        trace(
            "scatter",
            x=x,
            y=y,
            mode="markers",
            name="change beyond the MDC95",
            marker={"symbol": "circle-open", "size": 17, "color": "#0b6e99", "line": {"width": 2}},
        )
    )


def _detectable_change_band(figure: Figure, weeks: list[dict], key: str, mdc95: float, x_of: dict) -> None:
    """Shade first week's estimate +- MDC95 (a change inside is noise) and ring the weeks beyond it."""
    band = normalised_band(weeks, key, mdc95)
    if band is None:
        return
    centre, half, known = band
    raw_key = RAW_BLOCKS[key]
    text = f"first week ± MDC95 ({mdc_text(mdc95, raw_key)}): noise"
    figure.add_hrect(centre - half, centre + half, colour=COLOURS["estimated"], text=text)
    first = known[0][raw_key]["estimated"]
    beyond = [w for w in known[1:] if abs(w[raw_key]["estimated"] - first) > mdc95]
    _ring(figure, [x_of[w["week"]] for w in beyond], [w[key]["estimated"] for w in beyond])


def progress_figure(
    weeks: list[dict],
    trend: dict,
    key: str,
    title: str,
    *,
    mdc95: float | None = None,
    since_surgery: dict[int, int] | None = None,
) -> Figure:
    """Normalised weekly values, estimated and measured, with their least-squares lines and r^2 in the legend.

    With the clinic's ``mdc95`` for the metric (its own unit), the estimate's changes from the first
    week that stay within it are drawn as a band of noise and larger ones are ringed. With
    ``since_surgery`` (programme week: weeks since surgery) the x axis is in weeks since surgery.
    """
    figure = Figure()
    x, x_title = weeks_axis([w["week"] for w in weeks], since_surgery)
    x_of = dict(zip((w["week"] for w in weeks), x, strict=True))
    for side in ("estimated", "measured"):
        y = [w[key][side] for w in weeks]
        marker = trace("scatter", x=x, y=y, mode="markers", name=side, marker={"color": COLOURS[side], "size": 9})
        if side == "estimated":
            _interval_bars(marker, [w[key].get("interval") for w in weeks], y)
        figure.add_trace(marker)
        line = trend.get(key, {}).get(side)
        if line and weeks and line["slope_per_week"] is not None:  # one week has no trend
            ends = (weeks[0]["week"], weeks[-1]["week"])
            figure.add_trace(
                trace(
                    "scatter",
                    x=[x_of[w] for w in ends],
                    y=[line["intercept"] + line["slope_per_week"] * w for w in ends],
                    mode="lines",
                    line={"dash": "dot", "color": COLOURS[side]},
                    name=f"{side} trend: {trend_text(line)}",
                )
            )
    if mdc95 is not None:
        _detectable_change_band(figure, weeks, key, mdc95, x_of)
    return _layout(figure, title, "fraction of the patient's best", x_title)


def weeks_axis(weeks: list[int], since_surgery: dict[int, int] | None) -> tuple[list[int], str]:
    """The x values and axis title: weeks since surgery where every charted week's session knows it."""
    if since_surgery and weeks and all(w in since_surgery for w in weeks):
        return [since_surgery[w] for w in weeks], "weeks since surgery"
    return list(weeks), "programme week"


def _threshold_line(figure: Figure, x: list[int], threshold: float) -> None:
    if x:
        figure.add_trace(
            trace(
                "scatter",
                x=[min(x), max(x)],
                y=[threshold, threshold],
                mode="lines",
                line={"color": "#0b6e99", "dash": "dash"},
                name=f"clinic's threshold {threshold:.0f} %",
            )
        )


def symmetry_figure(weeks: list[dict], threshold: float, *, since_surgery: dict[int, int] | None = None) -> Figure:
    """The paper's percent symmetry of repetitions (eq. 4, min / max of the legs), estimated and measured."""
    figure = Figure()
    x, x_title = weeks_axis([w["week"] for w in weeks], since_surgery)
    for side in ("estimated", "measured"):
        figure.add_trace(
            trace(
                "scatter",
                x=x,
                y=[w["symmetry_pct"][side] for w in weeks],
                mode="lines+markers",
                name=side,
                line={"color": COLOURS[side]},
            )
        )
    _threshold_line(figure, x, threshold)
    return _layout(figure, "The paper's percent symmetry (repetitions, min / max)", "%", x_title)


def lsi_figure(
    rows: list[dict],
    threshold: float,
    title: str,
    *,
    mdc95_share: float | None = None,
    since_surgery: dict[int, int] | None = None,
) -> Figure:
    """A metric's limb symmetry index per week, estimated, against the clinic's threshold.

    ``rows`` are :func:`sessions.criteria.patient_lsi` entries (each week's LSI and, where both
    legs' peaks carry one, its 95 % interval as error bars). With ``mdc95_share``, the metric's
    MDC95 as a share of its value, the first week's LSI +- its MDC95
    (:func:`estimation.lsi_mdc95`) is shaded as noise and the weeks beyond it are ringed.
    """
    figure = Figure()
    x, x_title = weeks_axis([r["week"] for r in rows], since_surgery)
    y = [r["lsi_pct"] for r in rows]
    marker = trace(
        "scatter",
        x=x,
        y=y,
        mode="lines+markers",
        name="LSI, estimated",
        marker={"color": COLOURS["estimated"], "size": 9},
    )
    _interval_bars(marker, [r["interval"] for r in rows], y)
    figure.add_trace(marker)
    _threshold_line(figure, x, threshold)
    if mdc95_share is not None and rows:
        half = lsi_mdc95(y[0], mdc95_share)
        text = f"first week ± MDC95 ({half:.0f} points): noise"
        figure.add_hrect(y[0] - half, y[0] + half, colour=COLOURS["estimated"], text=text)
        beyond = [(xv, yv) for xv, yv in zip(x[1:], y[1:], strict=True) if abs(yv - y[0]) > half]
        _ring(figure, [b[0] for b in beyond], [b[1] for b in beyond])
    return _layout(figure, title, "involved / uninvolved x 100 (%)", x_title)


def series_figure(block: dict, estimated: str, measured: str, title: str, unit: str) -> Figure:
    figure = Figure()
    for side, field in (("estimated", estimated), ("measured", measured)):
        if side == "estimated" or block.get(field):  # the measured series only where a sensor gave one
            line = {"color": COLOURS[side]}
            figure.add_trace(trace("scatter", x=block["time_s"], y=block[field], mode="lines", name=side, line=line))
    return _layout(figure, title, unit, "time (s)")


def cohort_figure(trends: dict, key: str, title: str) -> Figure:
    weeks: dict[int, dict] = {}
    for side in ("estimated", "measured"):
        block = trends.get(key, {}).get(side) or {"weeks": [], "mean": []}
        for week, mean in zip(block["weeks"], block["mean"], strict=True):
            weeks.setdefault(week, {"week": week, key: {"estimated": None, "measured": None}})[key][side] = mean
    return progress_figure(sorted(weeks.values(), key=lambda w: w["week"]), trends, key, title)


def geometry_figure(geometry: dict) -> Figure:
    """The hip's 3-D cloud (camera frame) with the fitted rail line (default) or the PCA plane (paper)."""
    points = np.asarray(geometry["points_m"], dtype=float).reshape(-1, 3)
    figure = Figure()
    figure.add_trace(
        trace(
            "scatter3d",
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
            trace(
                "scatter3d",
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
            trace(
                "mesh3d",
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
    scene: dict = {"aspectmode": "data"}
    for axis, name, span in zip(("xaxis", "yaxis", "zaxis"), ("X (m)", "Y (m)", "Z (m)"), ranges, strict=True):
        scene[axis] = {"title": {"text": name}, "range": span}
    title = "Hip point cloud" + (f" ({hidden} far outliers outside the frame)" if hidden else "")
    figure.layout |= {"title": {"text": title}, "height": 420, "margin": {"l": 0, "r": 0, "t": 40, "b": 0}}
    figure.layout["scene"] = scene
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


def fit_figure(fit) -> Figure:
    """A machine fit's held-out trials: estimated against measured peak force, entered and fitted parameters."""
    figure = Figure()
    rows = [r for r in fit.held_out if r["peak_measured_n"] is not None]
    for key, name, colour in (
        ("peak_entered_n", "entered", COLOURS["measured"]),
        ("peak_fitted_n", "fitted", COLOURS["estimated"]),
    ):
        shown = [r for r in rows if r[key] is not None]
        figure.add_trace(
            trace(
                "scatter",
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
            trace(
                "scatter", x=span, y=span, mode="lines", name="estimate = plate", line={"dash": "dot", "color": "#333"}
            )
        )
    title = f"Fit v{fit.version}: peak force of each held-out trial"
    return _layout(figure, title, "estimated peak force (N)", "force plate's peak force (N)")
