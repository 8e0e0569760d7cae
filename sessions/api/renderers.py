"""The exports' renderers: CSV rows (``?format=csv``), FHIR JSON and files the views made (PDF, C3D, zip)."""

from __future__ import annotations

import csv
import io

from rest_framework.renderers import BaseRenderer, JSONRenderer


class CSVRenderer(BaseRenderer):
    media_type = "text/csv"
    format = "csv"
    charset = "utf-8"

    def render(self, data, accepted_media_type=None, renderer_context=None) -> bytes:
        if isinstance(data, dict):  # an error document: one row of its fields
            data = [{k: v if not isinstance(v, list) else "; ".join(map(str, v)) for k, v in data.items()}]
        rows = list(data or [])
        buffer = io.StringIO()
        columns = list(dict.fromkeys(key for row in rows for key in row))
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return buffer.getvalue().encode(self.charset)


def progress_rows(document: dict) -> list[dict]:
    """One row per week: the progress document flattened."""
    rows = []
    for week in document["weeks"]:
        row = {
            "patient": document["patient"],
            "leg": document["leg"],
            "load_fraction_bw": document["load_fraction_bw"],
            "week": week["week"],
        }
        for key in ("reps", "reps_normalized", "peak_force_n", "peak_force_normalized", "symmetry_pct"):
            for side in ("estimated", "measured"):
                row[f"{key}_{side}"] = week[key][side]
        rows.append(row)
    return rows


def cohort_rows(document: dict) -> list[dict]:
    """Table I as rows of (metric, value), then each trend's weekly means."""
    rows = [{"section": "table1", "metric": k, "week": "", "value": v} for k, v in document["table1"].items()]
    for key, sides in document["trends"].items():
        for side, trend in sides.items():
            if not trend:
                continue
            rows += [
                {"section": f"{key}_{side}", "metric": "mean", "week": w, "value": m}
                for w, m in zip(trend["weeks"], trend["mean"], strict=True)
            ]
            rows += [
                {"section": f"{key}_{side}", "metric": k, "week": "", "value": trend[k]}
                for k in ("slope_per_week", "intercept", "r2", "increase_pct")
            ]
    return rows


class FileRenderer(BaseRenderer):
    """A file the view made (bytes), passed through; errors are JSON (``exception_handler``)."""

    charset = None
    render_style = "binary"

    def render(self, data, accepted_media_type=None, renderer_context=None) -> bytes:
        return data


class PDFRenderer(FileRenderer):
    media_type = "application/pdf"
    format = "pdf"


class C3DRenderer(FileRenderer):
    # C3D has no registered media type; the biomechanics tools read it by its extension.
    media_type = "application/octet-stream"
    format = "c3d"


class CSVFileRenderer(FileRenderer):
    media_type = "text/csv"
    format = "csv"


class ZipRenderer(FileRenderer):
    media_type = "application/zip"
    format = "zip"


class FHIRRenderer(JSONRenderer):
    """FHIR's own JSON media type (a client asking for ``application/json`` gets the same body)."""

    media_type = "application/fhir+json"
    format = "fhir"
