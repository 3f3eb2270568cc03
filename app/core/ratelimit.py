"""Rate limits: device registrations per client address, uploads per device.

The counting is slowapi's :class:`~slowapi.Limiter` (the ``limits`` package's moving window,
so the n+1-th request within any window of the period is refused, and a refused request
is not counted). Its storage is the broker's Redis when the service has a broker, so that
every API process of the production stack sees the same counts, and this process's memory
in the embedded default (one process; each of ``pavetrace serve --workers N`` without a
broker counts for itself).

The limits are checked by FastAPI dependencies rather than slowapi's route decorator: the
decorator's limiter is fixed when the module is imported, while the storage and the limits
are this app's settings (``create_app(settings)``), and its 429 is not the service's error
shape. A request over a limit gets 429 ``{"detail": "a sentence"}`` with ``Retry-After``.
When the storage does not answer (Redis away), the request is let through and the error
logged: a limiter that fails closed would stop every upload with Redis.

The client address is the TCP peer's, unless ``PAVETRACE_TRUSTED_PROXY_HOPS`` says how many
proxies in front of the API append to X-Forwarded-For (see :func:`client_address`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from limits import RateLimitItem, parse
from slowapi import Limiter

from app.core.config import Settings
from app.core.deps import RuntimeDep
from app.core.errors import RETRY_AFTER, ServiceError, error_response

log = logging.getLogger(__name__)

#: The first identifier of every counter, so that the service's keys in a shared Redis are
#: told apart from others'.
KEY_NAMESPACE = "pavetrace"
#: slowapi's moving window: exact over any window of the period (a fixed window lets twice
#: the limit through across a window's edge).
STRATEGY = "moving-window"
#: The longest X-Forwarded-For entry used as a key (a trusted proxy writes addresses).
_MAX_ADDRESS_CHARS = 100


class TooManyRequests(ServiceError):
    """429: over a rate limit; ``retry_after_s`` goes into the Retry-After header."""

    status_code = 429

    def __init__(self, detail: str, *, retry_after_s: int) -> None:
        super().__init__(detail, headers={"Retry-After": str(int(retry_after_s))})


#: The 429 of ``POST /v1/devices`` and ``POST /v1/trips``, as OpenAPI responses.
REGISTRATIONS_LIMITED = {429: error_response(
    "This client address registered as many devices as PAVETRACE_REGISTRATION_RATE_LIMIT "
    "allows (10 an hour by default); register again after Retry-After seconds",
    headers=RETRY_AFTER)}
UPLOADS_LIMITED = {429: error_response(
    "This device sent as many uploads as PAVETRACE_UPLOAD_RATE_LIMIT allows (120 an hour by "
    "default); send it again after Retry-After seconds", headers=RETRY_AFTER)}


def client_address(request: Request, trusted_proxy_hops: int) -> str:
    """The address a request is counted under: the TCP peer's; with ``trusted_proxy_hops``
    N > 0, the address N entries from the right of X-Forwarded-For (all its headers joined),
    the one the outermost of the N trusted proxies saw. Each proxy appends the address it
    received the request from, so whatever the client wrote into the header itself stands
    further left and is never used. With fewer entries than N, or without the header, the
    peer's: such a request did not come through the N proxies, so every entry of its
    header may be the client's own."""
    peer = request.client.host if request.client and request.client.host else "unknown"
    if trusted_proxy_hops <= 0:
        return peer
    forwarded = [part.strip() for header in request.headers.getlist("x-forwarded-for")
                 for part in header.split(",") if part.strip()]
    if len(forwarded) < trusted_proxy_hops:
        return peer
    return forwarded[-trusted_proxy_hops][:_MAX_ADDRESS_CHARS]


def _item(rate: str) -> RateLimitItem | None:
    return parse(rate) if rate else None


def _period(item: RateLimitItem) -> str:
    """``10 per 1 hour`` as a person says it: ``10 an hour``, ``100 every 2 days``."""
    unit = item.GRANULARITY.name
    if item.multiples == 1:
        return f"{item.amount} a{'n' if unit == 'hour' else ''} {unit}"
    return f"{item.amount} every {item.multiples} {unit}s"


def storage_uri(settings: Settings) -> str:
    """Where the counts are kept: the broker's Redis, else this process's memory."""
    return settings.broker_url or "memory://"


@dataclass
class RateLimits:
    """The limiter of one app and the limits its settings give."""

    limiter: Limiter
    registrations: RateLimitItem | None
    uploads: RateLimitItem | None

    @classmethod
    def create(cls, settings: Settings) -> RateLimits:
        limiter = Limiter(key_func=lambda request: client_address(
            request, settings.trusted_proxy_hops), storage_uri=storage_uri(settings),
            strategy=STRATEGY, key_prefix=KEY_NAMESPACE)
        return cls(limiter=limiter, registrations=_item(settings.registration_rate_limit),
                   uploads=_item(settings.upload_rate_limit))

    def retry_after_s(self, item: RateLimitItem, scope: str, key: str) -> int:
        """Seconds until the oldest request of the window leaves it (at least 1)."""
        stats = self.limiter.limiter.get_window_stats(item, KEY_NAMESPACE, scope, key)
        return max(1, math.ceil(stats.reset_time - time.time()))

    def hit(self, item: RateLimitItem | None, scope: str, key: str, *,
            count: bool = True) -> int | None:
        """Count one request (only check, without ``count``); None when it is within the
        limit (or there is none), else the seconds to wait. A storage that does not answer
        lets the request through."""
        if item is None:
            return None
        try:
            check = self.limiter.limiter.hit if count else self.limiter.limiter.test
            if check(item, KEY_NAMESPACE, scope, key):
                return None
            return self.retry_after_s(item, scope, key)
        except Exception:
            log.exception("rate limit %s: the counts' storage did not answer; the request "
                          "is let through", scope)
            return None


_CREATE = threading.Lock()


def rate_limits(request: Request, runtime: RuntimeDep) -> RateLimits:
    """This app's :class:`RateLimits`, made on first use from its settings."""
    state = request.app.state
    found = getattr(state, "rate_limits", None)
    if found is None:
        with _CREATE:
            found = getattr(state, "rate_limits", None)
            if found is None:
                found = state.rate_limits = RateLimits.create(runtime.settings)
    return found


RateLimitsDep = Annotated[RateLimits, Depends(rate_limits)]


def limit_registrations(request: Request, runtime: RuntimeDep, limits: RateLimitsDep) -> None:
    """429 when this client address registered as many devices as its limit allows."""
    address = client_address(request, runtime.settings.trusted_proxy_hops)
    wait = limits.hit(limits.registrations, "registrations", address)
    if wait is not None:
        raise TooManyRequests(
            f"Too many devices were registered from this address (at most "
            f"{_period(limits.registrations)}); a phone needs to register only once. Try "
            f"again in {wait} s.", retry_after_s=wait)


def refuse_uploads_over_limit(limits: RateLimits, device_id: str) -> None:
    """429 when the device ``device_id`` has stored as many new trips as its limit allows
    (the dependency of the upload route is ``app.devices.deps.limit_uploads``). Only
    checks: an upload counts once it is stored as a new trip (:func:`count_upload`), so
    a body refused (413, 415, 422, 503 with Retry-After) or a retry of a stored one (200)
    costs the device nothing. Uploads at the same moment may pass the check together
    and go over the limit by as many."""
    wait = limits.hit(limits.uploads, "uploads", device_id, count=False)
    if wait is not None:
        raise TooManyRequests(
            f"This device sent more uploads than it may (at most {_period(limits.uploads)}); "
            f"send this one again in {wait} s.", retry_after_s=wait)


def count_upload(limits: RateLimits, device_id: str) -> None:
    """Count a new trip stored for the device ``device_id`` within its upload limit."""
    limits.hit(limits.uploads, "uploads", device_id)
