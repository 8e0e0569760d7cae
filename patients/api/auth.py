"""API tokens that expire and can be revoked.

``POST /api/v1/auth/token/`` answers the caller's token, issuing a new one when the old one has
expired (``ACLPRESS_TOKEN_TTL_H`` after it was made); ``DELETE`` with a token revokes it. A
login locked by django-axes answers 429, as the login page does.
"""

from __future__ import annotations

from datetime import timedelta

from django.conf import settings
from drf_spectacular.utils import extend_schema
from rest_framework import exceptions, serializers, status
from rest_framework.authtoken.models import Token
from rest_framework.authtoken.serializers import AuthTokenSerializer
from rest_framework.authtoken.views import ObtainAuthToken
from rest_framework.parsers import FormParser, MultiPartParser
from rest_framework.permissions import AllowAny
from rest_framework.response import Response

from .authentication import token_expired
from .parsers import BoundedJSONParser
from .query import StrictQueryMixin


class _Credentials(AuthTokenSerializer):
    username = serializers.CharField(label="Username", min_length=1, max_length=150, write_only=True)
    password = serializers.CharField(
        label="Password", min_length=1, max_length=4096, write_only=True, trim_whitespace=False
    )


class TokenView(StrictQueryMixin, ObtainAuthToken):
    permission_classes = [AllowAny]
    parser_classes = [BoundedJSONParser, FormParser, MultiPartParser]
    serializer_class = _Credentials

    @extend_schema(request=_Credentials, responses={200: dict})
    def post(self, request, *args, **kwargs):
        serializer = self.serializer_class(data=request.data, context={"request": request})
        if not serializer.is_valid():
            # django-axes marks the request it saw (DRF's wrapper) when the login is locked.
            if getattr(request, "axes_locked_out", False):
                return Response(
                    {"detail": "too many failed logins; try again later"}, status=status.HTTP_429_TOO_MANY_REQUESTS
                )
            raise exceptions.ValidationError(serializer.errors)
        user = serializer.validated_data["user"]
        token, _ = Token.objects.get_or_create(user=user)
        if token_expired(token):
            token.delete()
            token = Token.objects.create(user=user)
        return Response({"token": token.key, "expires": (token.created + _ttl()).isoformat()})

    @extend_schema(request=None, responses={204: None})
    def delete(self, request, *args, **kwargs):
        """Revoke the token this request authenticated with."""
        if not isinstance(request.auth, Token):
            raise exceptions.NotAuthenticated("send the token to revoke in the Authorization header")
        request.auth.delete()
        return Response(status=status.HTTP_204_NO_CONTENT)


def _ttl() -> timedelta:
    return timedelta(hours=settings.ACLPRESS_TOKEN_TTL_H)
