"""CORS (the Fetch standard's CORS protocol) on the public read routes only, so that a
browser map on an agency's own site can read the anomalies; the device routes never answer
a cross-origin request's preflight or carry CORS headers."""

from __future__ import annotations

from starlette.datastructures import Headers
from starlette.middleware.cors import CORSMiddleware
from starlette.responses import JSONResponse, Response

#: The routes a page of another origin may read: the anomalies and the roughness (also as
#: OGC API Features and vector tiles) and the health check.
PUBLIC_READ_PREFIXES = ("/v1/anomalies", "/v1/roughness", "/ogc", "/v1/tiles", "/healthz")
#: What a page may do there: read.
ALLOWED_METHODS = ("GET", "HEAD")
#: What a page may send there besides the CORS-safelisted headers: an agency's key (a page
#: of the agency's own back office). A device's Authorization is not allowed from a page.
ALLOWED_HEADERS = ("X-API-Key",)
#: How long a browser may cache a preflight's answer (s): Starlette's default, 10 minutes.
PREFLIGHT_MAX_AGE_S = 600


def is_public_read(path: str) -> bool:
    return any(path == p or path.startswith(p + "/") for p in PUBLIC_READ_PREFIXES)


class _CORS(CORSMiddleware):
    """Starlette's CORS, with a refused preflight answered in the service's error shape."""

    def preflight_response(self, request_headers: Headers) -> Response:
        answer = super().preflight_response(request_headers)
        if answer.status_code < 400:
            return answer
        refused = answer.body.decode("utf-8", "replace").removeprefix("Disallowed CORS ")
        headers = {k: v for k, v in answer.headers.items()
                   if k.lower() not in ("content-length", "content-type")}
        return JSONResponse(
            {"detail": f"This cross-origin request is not allowed here ({refused}): the "
             "public routes allow GET and HEAD, the X-API-Key header, and the origins of "
             "PAVETRACE_CORS_ORIGINS."}, answer.status_code, headers=headers)


class PublicReadCORS:
    """Starlette's CORSMiddleware for the paths of PUBLIC_READ_PREFIXES, the app as it is for
    every other path. ``origins``: ``["*"]`` or the origins allowed (PAVETRACE_CORS_ORIGINS)."""

    def __init__(self, app, origins: list[str]) -> None:
        self.app = app
        self.cors = _CORS(app, allow_origins=origins, allow_methods=ALLOWED_METHODS,
                          allow_headers=ALLOWED_HEADERS, allow_credentials=False,
                          max_age=PREFLIGHT_MAX_AGE_S)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http" and is_public_read(scope.get("path", "")):
            await self.cors(scope, receive, send)
            return
        await self.app(scope, receive, send)
