"""A patient's progress report as PDF, for the surgeon (``GET /api/v1/patients/{id}/report.pdf``).

Drawn on the server with ReportLab (no browser): the charts are ReportLab drawings, so they stay
vector in the file. It holds what the patient page shows at the programme's reference load: the
weekly table, the normalised trends with their r^2, the return-to-sport criteria and the clinic's
minimal detectable changes, each with a sentence on how it is obtained.
"""

from __future__ import annotations

import io
from xml.sax.saxutils import escape

from django.utils import timezone
from reportlab.graphics.charts.legends import Legend
from reportlab.graphics.charts.lineplots import LinePlot
from reportlab.graphics.shapes import Drawing, String
from reportlab.graphics.widgets.markers import makeMarker
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.platypus import Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from estimation import trend_text
from patients.models import Patient

from .criteria import PEAK_METRICS, clinic_default_peak, detectable_changes, patient_criteria
from .progress import DEFAULT_LOAD, PEAK_LABELS, patient_progress

#: What each peak force is, as the report names the one it charts (sessions.progress.PEAKS).
PEAK_NAMES = {
    "window": "the largest force in the set (the paper's peak)",
    "repeatable": "the repeatable peak (the interquartile mean of the counted repetitions' peaks)",
}
CHARTS = {"reps_normalized": "Repetitions, normalised", "peak_force_normalized": "Peak force, normalised"}
SIDES = {"estimated": colors.HexColor("#c0392b"), "measured": colors.HexColor("#7f8c8d")}
HOW = {
    "estimated": (
        "Estimated values come from the stereo camera: the hips are triangulated in every frame, their "
        "travel along the sled's rail gives the displacement, the machine's dynamic model gives the "
        "foot-plate force, and a repetition is counted by the instrumented machine's own rule (a downward "
        "crossing of the mean displacement)."
    ),
    "measured": (
        "Measured values, where the session used an instrumented leg press, come from its pulley encoder "
        "and force plate with the same rules."
    ),
    "normalised": (
        "Normalised values divide each week by the patient's best week on that leg; the trend is the "
        "least-squares line over the weeks, and its increase is in percentage points over the programme."
    ),
    "criteria": (
        "The limb symmetry index is 100 x involved / uninvolved at 50 % body weight. The minimal detectable "
        "change (MDC95 = 1.96 x sqrt(2) x SEM) comes from this clinic's stable legs (controls and the "
        "uninvolved legs) tested week after week; a change smaller than it cannot be told from noise."
    ),
}


def _number(value, digits: int = 0) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _series(weeks: list[dict], trend: dict, key: str) -> tuple[list[list[tuple]], list[tuple]]:
    """Each side's weekly points and its trend line's two ends, with (colour, dash, marker) per series."""
    series, styles = [], []
    for side, colour in SIDES.items():
        points = [(w["week"], w[key][side]) for w in weeks if w[key][side] is not None]
        line = trend.get(key, {}).get(side)
        if not points:
            continue
        series.append(points)
        styles.append((colour, None, makeMarker("FilledCircle", size=3, fillColor=colour)))
        if line and line["slope_per_week"] is not None:
            series.append([(w, line["intercept"] + line["slope_per_week"] * w) for w in (points[0][0], points[-1][0])])
            styles.append((colour, (2, 2), None))
    return series, styles


def _legend(trend: dict, key: str) -> Legend:
    legend = Legend()
    legend.x, legend.y, legend.fontSize = 128 * mm, 50 * mm, 7
    entries = []
    for side, colour in SIDES.items():
        line = trend.get(key, {}).get(side)
        label = side
        if line and line["slope_per_week"] is not None:
            label = f"{side}: {trend_text(line, r_squared='r2')}"
        entries.append((colour, label))
    legend.colorNamePairs = entries
    return legend


def _chart(weeks: list[dict], trend: dict, key: str, title: str) -> Drawing:
    """Estimated and measured normalised values with their trend lines, as a vector drawing."""
    drawing = Drawing(170 * mm, 62 * mm)
    series, styles = _series(weeks, trend, key)
    if not series:
        drawing.add(String(14 * mm, 30 * mm, f"{title}: no processed sessions yet", fontSize=9))
        return drawing
    plot = LinePlot()
    plot.x, plot.y, plot.width, plot.height = 14 * mm, 14 * mm, 110 * mm, 40 * mm
    plot.data = series
    for k, (colour, dash, marker) in enumerate(styles):
        # The weekly values are points, not a line (a zero-width line would still print as a hairline).
        plot.lines[k].strokeColor = colour if marker is None else None
        plot.lines[k].symbol = marker
        plot.lines[k].strokeWidth = 1
        if dash:
            plot.lines[k].strokeDashArray = dash
    first, last = min(p[0] for s in series for p in s), max(p[0] for s in series for p in s)
    plot.xValueAxis.valueMin, plot.xValueAxis.valueMax = first - 1, last + 1
    plot.xValueAxis.valueStep = max(1, (last - first + 2) // 12)  # whole weeks, at most a dozen ticks
    plot.xValueAxis.labelTextFormat = "%d"
    plot.yValueAxis.valueMin = 0
    drawing.add(plot)
    drawing.add(String(14 * mm, 57 * mm, title, fontSize=10))
    drawing.add(String(plot.x + plot.width / 2, 2 * mm, "programme week", fontSize=8, textAnchor="middle"))
    drawing.add(_legend(trend, key))
    return drawing


def _session_table(weeks: list[dict], dates: dict[int, str]) -> Table:
    header = [
        "Week",
        "Date",
        "Reps est.",
        "Reps meas.",
        "Peak est. (N)",
        "Peak meas. (N)",
        "Sym. est. %",
        "Sym. meas. %",
    ]
    rows = [header]
    for w in weeks:
        rows.append(
            [
                str(w["week"]),
                dates.get(w["week"], "-"),
                _number(w["reps"]["estimated"]),
                _number(w["reps"]["measured"]),
                _number(w["peak_force_n"]["estimated"]),
                _number(w["peak_force_n"]["measured"]),
                _number(w["symmetry_pct"]["estimated"], 1),
                _number(w["symmetry_pct"]["measured"], 1),
            ]
        )
    table = Table(rows, repeatRows=1)
    table.setStyle(
        TableStyle(
            [
                ("FONTSIZE", (0, 0), (-1, -1), 8),
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee")),
                ("GRID", (0, 0), (-1, -1), 0.25, colors.grey),
                ("ALIGN", (2, 1), (-1, -1), "RIGHT"),
            ]
        )
    )
    return table


def _criteria_lines(patient: Patient, dates: dict[int, str], peak: str) -> list[str]:
    threshold = patient.clinic.symmetry_threshold_pct
    criteria = patient_criteria(patient, threshold, peak=peak)
    changes = detectable_changes([patient.clinic_id])
    lines = []
    for metric, label, unit in (("reps", "Repetitions", "repetitions"), ("peak_force_n", PEAK_LABELS[peak], "N")):
        change = changes[PEAK_METRICS[peak] if metric == "peak_force_n" else metric]
        mdc = f"MDC95 {change.mdc95:.3g} {unit} ({change.subjects} legs)" if change else "MDC95 not yet available"
        if criteria is None:
            lines.append(f"{label}: {mdc}.")
            continue
        c = criteria[metric]
        if c["lsi_pct"] is None:
            lines.append(f"{label}: no week with both legs tested yet; {mdc}.")
            continue
        met = (
            f"first met in week {c['first_met_week']} ({dates.get(c['first_met_week'], '-')})"
            if c["first_met_week"]
            else "not met yet"
        )
        lines.append(
            f"{label}: LSI {c['lsi_pct']:.1f} % in week {c['week']} against the clinic's {threshold:.0f} % "
            f"threshold, {met}; {mdc}."
        )
    return lines


def progress_report(patient: Patient) -> bytes:
    """The PDF bytes of one patient's report at 50 % body weight on the involved leg."""
    peak = clinic_default_peak([patient.clinic_id])
    progress = patient_progress(patient, load=DEFAULT_LOAD, peak=peak)
    sessions = list(patient.sessions.order_by("week", "date"))
    dates = {s.week: s.date.isoformat() for s in sessions}
    styles = getSampleStyleSheet()
    body, small = styles["BodyText"], styles["BodyText"].clone("small", fontSize=8, leading=10)
    span = f"{sessions[0].date.isoformat()} to {sessions[-1].date.isoformat()}" if sessions else "no sessions yet"
    facts = [
        f"Clinic: {patient.clinic.name}",
        f"Group: {patient.get_group_display()}; involved leg: {patient.involved_leg or '-'}; "
        f"surgery: {patient.surgery_date.isoformat() if patient.surgery_date else '-'}",
        f"Sessions: {span}; report made {timezone.localdate().isoformat()}",
        f"Leg charted: {progress['leg']}, at {100 * DEFAULT_LOAD:.0f} % body weight",
        f"Peak force charted and tabled: {PEAK_NAMES[peak]}",
    ]
    story = [Paragraph(escape(f"Leg-press progress report: patient {patient.code}"), styles["Title"])]
    story += [Paragraph(escape(line), body) for line in facts]
    story += [Spacer(1, 4 * mm), Paragraph("Return-to-sport criteria", styles["Heading2"])]
    story += [Paragraph(line, body) for line in _criteria_lines(patient, dates, peak)]
    story += [Paragraph(HOW["criteria"], small), Paragraph("Progress", styles["Heading2"])]
    for key, title in (
        ("reps_normalized", "Repetitions, normalised"),
        ("peak_force_normalized", "Peak force, normalised"),
    ):
        story.append(_chart(progress["weeks"], progress["trend"], key, title))
    story += [Paragraph(HOW["normalised"], small), Paragraph("Sessions", styles["Heading2"])]
    story += [_session_table(progress["weeks"], dates), Spacer(1, 3 * mm)]
    story += [Paragraph(HOW["estimated"], small), Paragraph(HOW["measured"], small)]
    out = io.BytesIO()
    document = SimpleDocTemplate(
        out, pagesize=A4, title=f"AclPress report {patient.code}", author=patient.clinic.name, creator="AclPress"
    )
    document.build(story)
    return out.getvalue()
