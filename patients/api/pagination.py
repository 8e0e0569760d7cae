"""Page numbers checked like any other parameter (its own module: DRF imports it while loading views)."""

from __future__ import annotations

from rest_framework.exceptions import ValidationError
from rest_framework.pagination import PageNumberPagination


def _whole(value: str, low: int, high: int) -> bool:
    return value.isascii() and value.isdigit() and low <= int(value) <= high


class StrictPageNumberPagination(PageNumberPagination):
    """``?page=`` a whole number from 1, ``?page_size=`` one from 1 to 200, else a 400; past the end, a 404."""

    page_size_query_param = "page_size"
    #: The most rows one page may hold: a client asking for more pages through them.
    max_page_size = 200

    def paginate_queryset(self, queryset, request, view=None):
        page = request.query_params.get(self.page_query_param)
        if page is not None and not _whole(page, 1, 2**31 - 1):
            raise ValidationError({self.page_query_param: ["must be a whole number from 1"]})
        size = request.query_params.get(self.page_size_query_param)
        if size is not None and not _whole(size, 1, self.max_page_size):
            raise ValidationError(
                {self.page_size_query_param: [f"must be a whole number from 1 to {self.max_page_size}"]}
            )
        return super().paginate_queryset(queryset, request, view)

    def get_schema_operation_parameters(self, view):
        parameters = super().get_schema_operation_parameters(view)
        for parameter in parameters:
            if parameter["name"] == self.page_query_param:
                parameter["schema"].update({"minimum": 1, "maximum": 2**31 - 1})
            if parameter["name"] == self.page_size_query_param:
                parameter["schema"].update({"minimum": 1, "maximum": self.max_page_size})
        return parameters
