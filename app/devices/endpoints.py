from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body

from app.core.deps import SessionDep
from app.core.errors import error_response
from app.devices import service
from app.devices.schemas import DeviceCreate, DeviceCreated

router = APIRouter(prefix="/v1/devices", tags=["devices"])


@router.post("", status_code=201, response_model=DeviceCreated,
             responses={422: error_response("The body is not JSON, not an object, has a field "
                                            "other than label, or a label over 200 characters")})
def register_device(
    session: SessionDep, body: Annotated[DeviceCreate | None, Body()] = None
) -> DeviceCreated:
    """Register a phone; the token in the answer is shown only this once."""
    device, token = service.create_device(session=session, label=body.label if body else None)
    return DeviceCreated(device_id=device.id, token=token)
