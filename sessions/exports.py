"""Downloads: a file saved under its name, and CSV of flat rows (the same writer as the API's ``?format=csv``)."""

from __future__ import annotations

from django.http import HttpResponse

from .api.renderers import CSVRenderer


def attachment(body: bytes | str, filename: str, content_type: str) -> HttpResponse:
    """A download saved under ``filename`` (an API view's renderers only negotiate it and render errors)."""
    response = HttpResponse(body, content_type=content_type)
    response["Content-Disposition"] = f'attachment; filename="{filename}"'
    return response


def csv_response(filename: str, rows: list[dict]) -> HttpResponse:
    """A CSV download of flat rows."""
    return attachment(CSVRenderer().render(rows), filename, "text/csv; charset=utf-8")
