from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from app.core.db import as_utc
from app.core.deps import SessionDep
from app.core.errors import UNAUTHORIZED, error_response
from app.devices.deps import CurrentDevice
from app.vehicles import service
from app.vehicles.schemas import VehicleOut

router = APIRouter(prefix="/v1/vehicles", tags=["vehicles"])


@router.get("/{vehicle_id}", response_model=VehicleOut,
            responses={**UNAUTHORIZED,
                       404: error_response("This device has no such vehicle"),
                       422: error_response("vehicle_id is longer than 100 characters")})
def read_vehicle(
    session: SessionDep, device: CurrentDevice,
    vehicle_id: Annotated[str, Path(min_length=1, max_length=100)],
) -> VehicleOut:
    """What the vehicle's trips identified on their own: the medians of their body-bounce
    frequencies and damping ratios (the prior of its next trips), their spread, the wheelbase
    and how many trips identified it."""
    v = service.get_vehicle(session=session, device=device, external_id=vehicle_id)
    return VehicleOut(
        id=v.external_id, identified_frequency_median_hz=v.natural_frequency_hz,
        identified_damping_ratio_median=v.damping_ratio,
        identified_frequency_spread_hz=v.frequency_spread_hz,
        identified_damping_ratio_spread=v.damping_spread, wheelbase_m=v.wheelbase_m,
        identified_trips=v.trips, updated_at=as_utc(v.updated_at),
    )
