"""A request larger than ``ACLPRESS_MAX_REQUEST_MB`` is refused from its headers, its body unread.

Django's own limits (``DATA_UPLOAD_MAX_MEMORY_SIZE``) skip file uploads, and the per-file
limits apply only after the body has arrived: a 1.5 GB upload would be read for 15 s before
being refused. This answers 413 at once and does not touch the body. A body that is not a
multipart upload (JSON, a form) is held to ``DATA_UPLOAD_MAX_MEMORY_SIZE``.
"""

from __future__ import annotations

from django.conf import settings
from django.http import HttpResponse, JsonResponse


class RequestSizeLimitMiddleware:
    def __init__(self, get_response):
        self.get_response = get_response

    def __call__(self, request):
        try:
            length = int(request.META.get("CONTENT_LENGTH") or 0)
        except ValueError:
            return HttpResponse("Content-Length is not a number", status=400, content_type="text/plain")
        limit = settings.ACLPRESS_MAX_REQUEST_BYTES
        if not request.content_type.startswith("multipart/"):
            # A body that is not files is read into memory whole: Django's smaller limit, answered
            # here as a 413 (Django itself would answer its HTML 400 once the view reads the body).
            limit = min(limit, settings.DATA_UPLOAD_MAX_MEMORY_SIZE or limit)
        if length > limit:
            message = f"the request is {_size(length)}; the limit is {_size(limit)}"
            if request.path.startswith("/api/"):
                return JsonResponse({"detail": message}, status=413)
            return HttpResponse(message, status=413, content_type="text/plain")
        return self.get_response(request)


def _size(n: int) -> str:
    return f"{n / 1024**2:.0f} MB" if n >= 1024**2 else f"{n} bytes"
