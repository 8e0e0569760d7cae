"""Error pages: an API client gets JSON for a path no route matches, as for every other API error."""

from __future__ import annotations

from django.http import JsonResponse
from django.views import defaults


def not_found(request, exception):
    if request.path.startswith("/api/"):
        return JsonResponse({"detail": "no such API path"}, status=404)
    return defaults.page_not_found(request, exception)


def server_error(request):
    if request.path.startswith("/api/"):
        return JsonResponse({"detail": "internal error; the server log has the details"}, status=500)
    return defaults.server_error(request)
