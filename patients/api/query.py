"""Query parameters checked like fields: an unknown one, an unknown ordering or an unbounded page is a 400.

A parameter a view does not read is not ignored: a client that misspells a filter
(``?patiet=3``) would otherwise get every row and believe them filtered.
"""

from __future__ import annotations

from rest_framework.exceptions import ValidationError
from rest_framework.filters import OrderingFilter


class StrictQueryMixin:
    """A view's query parameters: filters, ordering, search and pages on lists, and what each action declares.

    ``query_parameters`` maps an action (a viewset's ``retrieve``, an APIView's ``get``) to the
    further parameters it reads; ``format`` is taken everywhere (``?format=csv``, ``?format=json``).
    """

    query_parameters: dict[str, tuple[str, ...]] = {}

    def initial(self, request, *args, **kwargs):
        super().initial(request, *args, **kwargs)  # authentication and permissions answer first
        method = request.method.lower()
        if method not in self.http_method_names or getattr(self, method, None) is None:
            return  # DRF answers 405 for a method the view does not take, whatever the query
        unknown = sorted(set(request.query_params) - self.allowed_query_parameters())
        if unknown:
            raise ValidationError({name: ["is not a query parameter of this operation"] for name in unknown})

    def allowed_query_parameters(self) -> set[str]:
        action = getattr(self, "action", None) or self.request.method.lower()
        allowed = {"format", *self.query_parameters.get(action, ())}
        if action != "list":
            return allowed
        filterset = getattr(self, "filterset_class", None)
        if filterset is not None:
            allowed |= set(filterset.base_filters)
        if getattr(self, "ordering_fields", None):
            allowed.add("ordering")
        if getattr(self, "search_fields", None):
            allowed.add("search")
        paginator = getattr(self, "paginator", None)
        if paginator is not None:
            allowed |= {paginator.page_query_param, paginator.page_size_query_param} - {None}
        return allowed


class StrictOrderingFilter(OrderingFilter):
    """``?ordering=`` from the view's own ``ordering_fields`` only; any other field is a 400 naming the choices."""

    def get_ordering(self, request, queryset, view):
        sent = request.query_params.get(self.ordering_param)
        if sent is None:
            return self.get_default_ordering(view)
        fields = [term.strip() for term in sent.split(",")]
        valid = {name for name, _ in self.get_valid_fields(queryset, view, {"request": request})}
        wrong = [term for term in fields if term.removeprefix("-") not in valid]
        if wrong or not valid:
            choices = ", ".join(sorted(valid)) or "none"
            message = f"cannot order by {', '.join(wrong) or sent!r}; choose from {choices} (- for descending)"
            raise ValidationError({self.ordering_param: [message]})
        return fields

    def get_schema_operation_parameters(self, view):
        parameters = super().get_schema_operation_parameters(view)
        for parameter in parameters:
            fields = ", ".join(getattr(view, "ordering_fields", None) or ())
            parameter["description"] = f"comma-separated fields to order by, - for descending: {fields}"
        return parameters
