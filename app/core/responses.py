"""Answers that are pictures: the PNG routes' response class and how OpenAPI documents it."""

from __future__ import annotations

from fastapi.responses import Response

PNG = "image/png"
#: A PNG answer in a route's OpenAPI ``responses``.
PNG_ANSWER = {"content": {PNG: {"schema": {"type": "string", "format": "binary"}}}}


class PNGResponse(Response):
    media_type = PNG
