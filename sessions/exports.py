"""CSV downloads for pages: the same writer as the API's ``?format=csv``."""

from __future__ import annotations

from django.http import HttpResponse

from .api.renderers import CSVRenderer


def csv_response(filename: str, rows: list[dict]) -> HttpResponse:
    """A CSV download of flat rows."""
    response = HttpResponse(CSVRenderer().render(rows), content_type="text/csv; charset=utf-8")
    response["Content-Disposition"] = f'attachment; filename="{filename}"'
    return response
