from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field


class VehicleOut(BaseModel):
    id: str = Field(description="The vehicle id the device chose")
    natural_frequency_hz: float | None
    damping_ratio: float | None
    wheelbase_m: float | None
    frequency_spread_hz: float | None = Field(description="Interquartile range over its trips")
    damping_spread: float | None = Field(description="Interquartile range over its trips")
    trips: int = Field(description="Trips whose own identification the estimate rests on")
    updated_at: datetime
