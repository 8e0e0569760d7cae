"""A request larger than ``ACLPRESS_MAX_REQUEST_MB`` is refused from its headers, its body unread.

Django's own limits (``DATA_UPLOAD_MAX_MEMORY_SIZE``) skip file uploads, and the per-file
limits apply only after the body has arrived: a 1.5 GB upload would be read for 15 s before
being refused. This answers 413 at once and does not touch the body.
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
        if length > limit:
            message = f"the request is {length / 1024**2:.0f} MB; the limit is {limit / 1024**2:g} MB"
            if request.path.startswith("/api/"):
                return JsonResponse({"detail": message}, status=413)
            return HttpResponse(message, status=413, content_type="text/plain")
        return self.get_response(request)
