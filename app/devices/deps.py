"""FastAPI dependencies of a device: the one whose bearer token came with the request, and
the same device once its upload was counted within its rate limit."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.core.deps import SessionDep
from app.core.errors import Unauthorized
from app.core.ratelimit import RateLimitsDep, refuse_uploads_over_limit
from app.devices.models import Device
from app.devices.service import device_for_token

#: The device's bearer token (also read, optionally, by the public anomaly routes).
bearer = HTTPBearer(auto_error=False, description="The token from POST /v1/devices")


def current_device(
    session: SessionDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> Device:
    """The device whose token is in ``Authorization: Bearer ...`` (401 otherwise)."""
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise Unauthorized(
            "An Authorization: Bearer token is required (get one from POST /v1/devices)."
        )
    device = device_for_token(session=session, token=credentials.credentials)
    if device is None:
        raise Unauthorized("The bearer token is not valid.")
    # End the lookup's transaction: on SQLite it holds the write lock (BEGIN IMMEDIATE),
    # which must not stay taken while the upload streams in.
    session.commit()
    return device


CurrentDevice = Annotated[Device, Depends(current_device)]


def limit_uploads(device: CurrentDevice, limits: RateLimitsDep) -> Device:
    """429 when this device stored as many new trips as its upload limit allows (after its
    token was checked: the count is the device's, whatever token it holds); the route
    counts the upload once it is stored (``app.core.ratelimit.count_upload``)."""
    refuse_uploads_over_limit(limits, device.id)
    return device


#: A route parameter: the device, once it was found within its upload limit.
RateLimitedDevice = Annotated[Device, Depends(limit_uploads)]
