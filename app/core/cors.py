"""CORS (the Fetch standard's CORS protocol) on the public read routes only, so that a
browser map on an agency's own site can read the anomalies; the device routes never answer
a cross-origin request's preflight or carry CORS headers."""

from __future__ import annotations

from starlette.middleware.cors import CORSMiddleware

#: The routes a page of another origin may read: the anomalies and the health check.
PUBLIC_READ_PREFIXES = ("/v1/anomalies", "/healthz")
#: What a page may do there: read.
ALLOWED_METHODS = ("GET", "HEAD")
#: What a page may send there besides the CORS-safelisted headers: an agency's key (a page
#: of the agency's own back office). A device's Authorization is not allowed from a page.
ALLOWED_HEADERS = ("X-API-Key",)
#: How long a browser may cache a preflight's answer (s): Starlette's default, 10 minutes.
PREFLIGHT_MAX_AGE_S = 600


def is_public_read(path: str) -> bool:
    return any(path == p or path.startswith(p + "/") for p in PUBLIC_READ_PREFIXES)


class PublicReadCORS:
    """Starlette's CORSMiddleware for the paths of PUBLIC_READ_PREFIXES, the app as it is for
    every other path. ``origins``: ``["*"]`` or the origins allowed (PAVETRACE_CORS_ORIGINS)."""

    def __init__(self, app, origins: list[str]) -> None:
        self.app = app
        self.cors = CORSMiddleware(app, allow_origins=origins, allow_methods=ALLOWED_METHODS,
                                   allow_headers=ALLOWED_HEADERS, allow_credentials=False,
                                   max_age=PREFLIGHT_MAX_AGE_S)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http" and is_public_read(scope.get("path", "")):
            await self.cors(scope, receive, send)
            return
        await self.app(scope, receive, send)
