"""The error answers of every operation, added to the OpenAPI schema (drf-spectacular post-processing).

DRF's views answer 400 (a field or parameter is wrong), 401 (no or bad credentials), 404
(another clinic's or a missing object, or a page past the end) and 409 (a state or a
uniqueness conflict); clients and schemathesis read the schema for which codes to expect.
"""

from __future__ import annotations

#: Every error's body (``patients.api.base.error_body``): a sentence, and the problems by field.
_ERROR_SCHEMA = {
    "type": "object",
    "required": ["detail"],
    "properties": {
        "detail": {"type": "string", "description": "the first problem, as a sentence"},
        "errors": {
            "type": "object",
            "additionalProperties": True,
            "description": "an invalid request's problems by field: a list of messages each",
        },
    },
    "additionalProperties": True,
}
_ERROR = {"description": "", "content": {"application/json": {"schema": _ERROR_SCHEMA}}}
_MEANING = {
    "400": "a field, file or query parameter is invalid; the body names it",
    "401": "no credentials, or a wrong or expired token",
    "404": "no such object in the caller's clinics, or a page past the end",
    "409": "the object's state or another record conflicts with the request",
    "413": "the request is larger than the server's limit",
    "415": "the body's content type is not one this operation takes",
    "422": "the Idempotency-Key was sent before with another body",
    "429": "too many attempts; wait and retry",
}
#: Operations that also answer CSV (``?format=csv``).
_CSV = ("/progress/", "/cohort/summary/")


def _codes(path: str, method: str) -> list[str]:
    codes = ["400", "401"]
    if "{" in path or method == "get":
        codes.append("404")
    if method in ("post", "patch", "delete") or path.endswith("/results/"):  # results: 409 until done
        codes.append("409")
    if method in ("post", "patch"):
        codes += ["413", "415"]
    if method == "post" and path.endswith("/trials/"):  # the Idempotency-Key of another upload
        codes.append("422")
    if path.endswith("/auth/token/"):
        codes = ["400", "401", "413", "415", "429"]
    return codes


def add_error_responses(result, generator, request, public):
    for path, operations in result.get("paths", {}).items():
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            for code in _codes(path, method):
                responses.setdefault(code, {**_ERROR, "description": _MEANING[code]})
            if path.endswith(_CSV) and "200" in responses:
                responses["200"].setdefault("content", {})["text/csv"] = {"schema": {"type": "string"}}
    return result
