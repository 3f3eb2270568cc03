"""Devices: a phone registers once and gets a bearer token, kept only as its SHA-256 hash;
it may rotate its token or revoke itself."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, Response

from app.core.deps import SessionDep
from app.core.errors import UNAUTHORIZED, error_response
from app.core.ratelimit import REGISTRATIONS_LIMITED, limit_registrations
from app.devices import service
from app.devices.deps import CurrentDevice
from app.devices.schemas import DeviceCreate, DeviceCreated, DeviceToken

router = APIRouter(prefix="/v1/devices", tags=["devices"])


@router.post("", status_code=201, response_model=DeviceCreated,
             dependencies=[Depends(limit_registrations)],
             responses={**REGISTRATIONS_LIMITED,
                        422: error_response("The body is not JSON, not an object, has a field "
                                            "other than label, or a label over 200 characters")})
def register_device(
    session: SessionDep, body: Annotated[DeviceCreate | None, Body()] = None
) -> DeviceCreated:
    """Register a phone; the token in the answer is shown only this once. At most
    PAVETRACE_REGISTRATION_RATE_LIMIT (10 an hour) from one client address."""
    device, token = service.create_device(session=session, label=body.label if body else None)
    return DeviceCreated(device_id=device.id, token=token)


@router.post("/me/token", response_model=DeviceToken, responses={**UNAUTHORIZED})
def rotate_token(session: SessionDep, device: CurrentDevice) -> DeviceToken:
    """A new token for this device, shown this once; the one the request came with stops
    working at once. The device keeps its trips and vehicles."""
    return DeviceToken(device_id=device.id,
                       token=service.rotate_token(session=session, device=device))


@router.delete("/me", status_code=204, response_class=Response, responses={**UNAUTHORIZED})
def revoke_device(session: SessionDep, device: CurrentDevice) -> Response:
    """Revoke this device: its token stops working at once and no new one can be had. Its
    trips and their detections stay (the published map is not changed); to take a trip's
    data away, delete the trip (DELETE /v1/trips/{trip_id}) before revoking."""
    service.revoke_device(session=session, device=device)
    return Response(status_code=204)
