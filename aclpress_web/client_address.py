"""The client's address as the login lock-out sees it: behind ``ACLPRESS_TRUSTED_PROXIES`` proxies.

Each proxy appends the address it received the request from to ``X-Forwarded-For``. With ``n``
trusted proxies in front of the server, the ``n``-th address from the right is the one the first
proxy saw, the client; whatever stands left of it the client wrote itself and is not believed.
With no trusted proxy (the default) the header is ignored and the socket's address counts.
"""

from __future__ import annotations

import ipaddress

from django.conf import settings
from django.http import HttpRequest


def client_address(request: HttpRequest) -> str | None:
    """The client's IP address, read through the configured number of trusted proxies.

    A request with fewer forwarded addresses than trusted proxies, or a malformed one, falls back
    to ``REMOTE_ADDR`` (the nearest proxy): it did not come the way the deployment says.
    """
    remote = request.META.get("REMOTE_ADDR")
    proxies = settings.ACLPRESS_TRUSTED_PROXIES
    if proxies == 0:
        return remote
    forwarded = [part.strip() for part in request.META.get("HTTP_X_FORWARDED_FOR", "").split(",")]
    forwarded = [part for part in forwarded if part]
    if len(forwarded) < proxies:
        return remote
    candidate = forwarded[-proxies]
    try:
        return str(ipaddress.ip_address(candidate))
    except ValueError:
        return remote
