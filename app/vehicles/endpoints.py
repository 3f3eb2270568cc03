from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from app.core.db import as_utc
from app.core.deps import CurrentDevice, SessionDep
from app.vehicles import service
from app.vehicles.schemas import VehicleOut

router = APIRouter(prefix="/v1/vehicles", tags=["vehicles"])


@router.get("/{vehicle_id}", response_model=VehicleOut)
def read_vehicle(
    session: SessionDep, device: CurrentDevice,
    vehicle_id: Annotated[str, Path(min_length=1, max_length=100)],
) -> VehicleOut:
    """The vehicle's natural frequency, damping and wheelbase, their spread and trip count."""
    v = service.get_vehicle(session=session, device=device, external_id=vehicle_id)
    return VehicleOut(
        id=v.external_id, natural_frequency_hz=v.natural_frequency_hz,
        damping_ratio=v.damping_ratio, wheelbase_m=v.wheelbase_m,
        frequency_spread_hz=v.frequency_spread_hz, damping_spread=v.damping_spread,
        trips=v.trips, updated_at=as_utc(v.updated_at),
    )
