"""Template context every page gets."""

from __future__ import annotations

from django.conf import settings


def static_versions(request) -> dict[str, str]:
    """The versioned static path of plotly.js (``settings.PLOTLY_STATIC_DIR``), for ``{% static plotly_js %}``."""
    return {"plotly_js": f"{settings.PLOTLY_STATIC_DIR}/plotly.min.js"}
