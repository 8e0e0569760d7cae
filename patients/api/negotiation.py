"""Content negotiation that treats ``?format=`` like any other parameter: sent empty, it is an error."""

from __future__ import annotations

from rest_framework.exceptions import ValidationError
from rest_framework.negotiation import DefaultContentNegotiation


class StrictContentNegotiation(DefaultContentNegotiation):
    def select_renderer(self, request, renderers, format_suffix=None):
        if request.query_params.get(self.settings.URL_FORMAT_OVERRIDE) == "":
            raise ValidationError({"format": "must not be empty; leave it out for JSON"})
        return super().select_renderer(request, renderers, format_suffix)
