"""Page numbers checked like any other parameter (its own module: DRF imports it while loading views)."""

from __future__ import annotations

from rest_framework.exceptions import ValidationError
from rest_framework.pagination import PageNumberPagination


class StrictPageNumberPagination(PageNumberPagination):
    """``?page=`` must be a whole number from 1 (a 400 otherwise); a page past the end is a 404."""

    def paginate_queryset(self, queryset, request, view=None):
        page = request.query_params.get(self.page_query_param)
        if page is not None and not (page.isascii() and page.isdigit() and 0 < int(page) < 2**31):
            raise ValidationError({self.page_query_param: "must be a whole number from 1"})
        return super().paginate_queryset(queryset, request, view)

    def get_schema_operation_parameters(self, view):
        parameters = super().get_schema_operation_parameters(view)
        for parameter in parameters:
            if parameter["name"] == self.page_query_param:
                parameter["schema"].update({"minimum": 1, "maximum": 2**31 - 1})
        return parameters
