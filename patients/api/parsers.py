"""The API's JSON parser: a body nested too deeply is a 400 naming the problem, not a 500."""

from __future__ import annotations

from rest_framework.exceptions import ParseError
from rest_framework.parsers import JSONParser


class BoundedJSONParser(JSONParser):
    """DRF's parser, with Python's recursion limit (about 1,000 levels) answered as a client error.

    The standard library's decoder recurses once per nested array or object and raises
    ``RecursionError`` past the interpreter's limit; no document of this API nests more than a few
    levels.
    """

    def parse(self, stream, media_type=None, parser_context=None):
        try:
            return super().parse(stream, media_type, parser_context)
        except RecursionError:
            raise ParseError("JSON parse error - the body nests arrays or objects too deeply") from None
