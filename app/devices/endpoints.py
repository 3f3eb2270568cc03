from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body

from app.core.deps import SessionDep
from app.devices import service
from app.devices.schemas import DeviceCreate, DeviceCreated

router = APIRouter(prefix="/v1/devices", tags=["devices"])


@router.post("", status_code=201, response_model=DeviceCreated)
def register_device(
    session: SessionDep, body: Annotated[DeviceCreate | None, Body()] = None
) -> DeviceCreated:
    """Register a phone; the token in the answer is shown only this once."""
    device, token = service.create_device(session=session, label=body.label if body else None)
    return DeviceCreated(device_id=device.id, token=token)
