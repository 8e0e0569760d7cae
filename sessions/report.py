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
from reportlab.graphics.shapes import Drawing
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.platypus import Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from estimation import lsi_mdc95, trend_text
from patients.models import Patient

from .charts import RAW_BLOCKS, mdc_text, normalised_band, weeks_axis
from .criteria import PEAK_METRICS, change_figures, default_peak, patient_criteria, patient_lsi, relative_mdc
from .glance import weeks_since
from .progress import DEFAULT_LOAD, PEAK_LABELS, PEAK_SHORT, patient_progress, weeks_since_surgery
from .report_charts import ESTIMATED, MEASURED, THRESHOLD, Band, Series, chart

#: What each peak force is, as the report names the one it charts (sessions.progress.PEAKS).
PEAK_NAMES = {
    "window": "the largest force in the set (the paper's peak)",
    "repeatable": "the repeatable peak (the interquartile mean of the counted repetitions' peaks)",
}
HOW = {
    "estimated": (
        "Estimated values come from the stereo camera: the hips are triangulated in every frame, their "
        "travel along the sled's rail gives the displacement, the machine's dynamic model gives the "
        "foot-plate force, and a repetition is counted by the instrumented machine's own rule (a downward "
        "crossing of the mean displacement)."
    ),
    "measured": (
        "Measured values, where the session used an instrumented leg press, come from its pulley encoder "
        "and force plate with the same rules. In the charts, red is the camera's estimate and grey the "
        "instrumented machine's measurement."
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


def _progress_chart(weeks: list[dict], trend: dict, key: str, title: str, mdc95: float | None, since: dict) -> Drawing:
    """Estimated and measured normalised values with their trend lines, the MDC95 band and the intervals."""
    x, x_title = weeks_axis([w["week"] for w in weeks], since)
    x_of = dict(zip((w["week"] for w in weeks), x, strict=True))
    series = []
    for side, colour, name in (
        ("estimated", ESTIMATED, "estimated (camera)"),
        ("measured", MEASURED, "measured (instrumented machine)"),
    ):
        shown = [w for w in weeks if w[key][side] is not None]
        points = [(x_of[w["week"]], w[key][side]) for w in shown]
        intervals = [tuple(w[key]["interval"]) if w[key].get("interval") else None for w in shown]
        series.append(Series(name, colour, points, intervals=intervals if side == "estimated" else []))
        line = trend.get(key, {}).get(side)
        if shown and line and line["slope_per_week"] is not None:
            ends = (shown[0]["week"], shown[-1]["week"])
            label = f"{side} trend: {trend_text(line, r_squared='r2')}"
            series.append(
                Series(
                    label,
                    colour,
                    [(x_of[w], line["intercept"] + line["slope_per_week"] * w) for w in ends],
                    line=True,
                    dash=(2, 2),
                )
            )
    return chart(
        title,
        series,
        x_title=x_title,
        y_title="fraction of the patient's best week",
        band=_normalised_band(weeks, key, mdc95),
    )


def _normalised_band(weeks: list[dict], key: str, mdc95: float | None) -> Band | None:
    """The first week's estimate +- the MDC95 on the normalised scale (:func:`sessions.charts.normalised_band`)."""
    band = normalised_band(weeks, key, mdc95) if mdc95 is not None else None
    if band is None:
        return None
    centre, half, _ = band
    text = f"first week ± MDC95 ({mdc_text(mdc95, RAW_BLOCKS[key])}): a change inside is noise"
    return Band(centre - half, centre + half, text)


def _lsi_chart(rows: list[dict], threshold: float, title: str, share: float | None, since: dict) -> Drawing:
    """The LSI per week with its interval, the clinic's threshold and the first week's MDC95 band."""
    x, x_title = weeks_axis([r["week"] for r in rows], since)
    points = list(zip(x, (r["lsi_pct"] for r in rows), strict=True))
    series = [
        Series(
            "LSI, estimated",
            ESTIMATED,
            points,
            intervals=[tuple(r["interval"]) if r["interval"] else None for r in rows],
        )
    ]
    if points:
        xs = [p[0] for p in points]
        series.append(
            Series(
                f"clinic's threshold {threshold:.0f} %",
                THRESHOLD,
                [(min(xs), threshold), (max(xs), threshold)],
                line=True,
                dash=(4, 2),
            )
        )
    band = None
    if share is not None and points:
        half = lsi_mdc95(points[0][1], share)
        band = Band(
            points[0][1] - half,
            points[0][1] + half,
            f"first week ± MDC95 ({half:.0f} points): a change inside is noise",
        )
    return chart(title, series, x_title=x_title, y_title="involved / uninvolved x 100 (%)", band=band)


def _session_table(weeks: list[dict], dates: dict[int, str]) -> Table:
    header = [
        "Week",
        "Date",
        "Reps est.",
        "Reps meas.",
        "Peak est. (N)",
        "Peak meas. (N)",
        "Paper's sym. est. %",
        "Paper's sym. meas. %",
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


def _criteria_lines(
    criteria: dict | None, changes: dict, threshold: float, dates: dict[int, str], peak: str
) -> list[str]:
    lines = []
    for metric, label in (("reps", "Repetitions"), ("peak_force_n", PEAK_LABELS[peak])):
        change = changes[PEAK_METRICS[peak] if metric == "peak_force_n" else metric]
        mdc = (
            f"MDC95 {mdc_text(change.mdc95, metric)} ({change.subjects} legs)" if change else "MDC95 not yet available"
        )
        if criteria is None:
            lines.append(f"{label}: {mdc}.")
            continue
        status = criteria[metric]
        if status.latest_pct is None:
            lines.append(f"{label}: no week with both legs tested yet; {mdc}.")
            continue
        lines.append(
            f"{label}: LSI {status.latest_pct:.0f} % in week {status.latest_week} "
            f"({dates.get(status.latest_week, '-')}) against the clinic's {threshold:.0f} % threshold: "
            f"{status.text}; {mdc}."
        )
    return lines


def progress_report(patient: Patient) -> bytes:
    """The PDF bytes of one patient's report at 50 % body weight on the involved leg."""
    changes, slopes = change_figures([patient.clinic_id], load=DEFAULT_LOAD)
    peak = default_peak(changes, slopes)
    progress = patient_progress(patient, load=DEFAULT_LOAD, peak=peak)
    sessions = list(patient.sessions.order_by("week", "date"))
    since = weeks_since_surgery(patient, sessions)
    dates = {s.week: s.date.isoformat() for s in sessions}
    threshold = patient.clinic.symmetry_threshold_pct
    styles = getSampleStyleSheet()
    body, small = styles["BodyText"], styles["BodyText"].clone("small", fontSize=8, leading=10)
    span = f"{sessions[0].date.isoformat()} to {sessions[-1].date.isoformat()}" if sessions else "no sessions yet"
    surgery = "-"
    if patient.surgery_date:
        surgery = f"{patient.surgery_date.isoformat()} ({weeks_since(patient.surgery_date)} weeks before this report)"
    facts = [
        f"Clinic: {patient.clinic.name}",
        f"Group: {patient.get_group_display()}; involved leg: {patient.involved_leg or '-'}; surgery: {surgery}",
        f"Sessions: {span}; report made {timezone.localdate().isoformat()}",
        f"Leg charted: {progress['leg']}, at {100 * DEFAULT_LOAD:.0f} % body weight",
        f"Peak force charted and tabled: {PEAK_NAMES[peak]}",
    ]
    story = [Paragraph(escape(f"Leg-press progress report: patient {patient.code}"), styles["Title"])]
    story += [Paragraph(escape(line), body) for line in facts]
    story += [Spacer(1, 4 * mm), Paragraph("Return-to-sport criteria", styles["Heading2"])]
    lsi = patient_lsi(patient, load=DEFAULT_LOAD, peak=peak)  # the reference load: the criteria's too
    criteria = patient_criteria(patient, threshold, peak=peak, lsi=lsi)
    story += [Paragraph(escape(line), body) for line in _criteria_lines(criteria, changes, threshold, dates, peak)]
    story += [Paragraph(HOW["criteria"], small)]
    if lsi is not None:
        metric = PEAK_METRICS[peak]
        story.append(_lsi_chart(lsi["reps"], threshold, "LSI, repetitions", relative_mdc(changes["reps"]), since))
        story.append(
            _lsi_chart(
                lsi["peak_force_n"], threshold, f"LSI, {PEAK_SHORT[peak].lower()}", relative_mdc(changes[metric]), since
            )
        )
    story.append(Paragraph("Progress", styles["Heading2"]))
    for key, title, metric in (
        ("reps_normalized", "Repetitions, normalised", "reps"),
        ("peak_force_normalized", f"{PEAK_SHORT[peak]}, normalised", PEAK_METRICS[peak]),
    ):
        mdc = changes[metric].mdc95 if changes[metric] else None
        story.append(_progress_chart(progress["weeks"], progress["trend"], key, title, mdc, since))
    story += [Paragraph(HOW["normalised"], small), Paragraph("Sessions", styles["Heading2"])]
    story += [_session_table(progress["weeks"], dates), Spacer(1, 3 * mm)]
    story += [Paragraph(HOW["estimated"], small), Paragraph(HOW["measured"], small)]
    out = io.BytesIO()
    document = SimpleDocTemplate(
        out, pagesize=A4, title=f"AclPress report {patient.code}", author=patient.clinic.name, creator="AclPress"
    )
    document.build(story)
    return out.getvalue()
