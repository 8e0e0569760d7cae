"""The registry of estimation methods: ``paper`` (the reference as written) and ``default`` (the project's)."""

from __future__ import annotations

from .base import Method
from .default import DefaultMethod
from .paper import PaperMethod

_REGISTRY: dict[str, Method] = {m.name: m for m in (PaperMethod(), DefaultMethod())}
METHODS = tuple(_REGISTRY)


def get_method(name: str) -> Method:
    """The method called ``name``; a ``ValueError`` listing the choices otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"method must be one of {METHODS}, got {name!r}") from None


__all__ = ["METHODS", "Method", "get_method"]
