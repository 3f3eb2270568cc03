"""What ``GET /v1/vehicles/{id}`` answers: what the vehicle's trips identified on their own.

A trip's ``vehicle`` (app.trips.schemas.TripVehicle) names two figures: what the trip
identified on its own (``identified_frequency_hz``) and what the engine ran with
(``frequency_used_hz``: the own estimate weighed against the prior, docs/method.md, 'The
spread, the prior and the weighing'). A vehicle keeps the median of the first kind only
(folding the used figures back in would count the prior again with every trip); that median is
the prior the next trip's estimate is weighed against, so it is none of the used figures.
"""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field


class VehicleOut(BaseModel):
    id: str = Field(description="The vehicle id the device chose")
    identified_frequency_median_hz: float | None = Field(
        description="Body-bounce frequency (Hz): the median of its trips' own SSI-Cov estimates "
        "(each trip's vehicle.identified_frequency_hz), over the trips counted in "
        "identified_trips. It is the prior that later trips' own estimates are weighed against, "
        "not the frequency any one trip used (a trip's vehicle.frequency_used_hz); null until a "
        "trip identified the car")
    identified_damping_ratio_median: float | None = Field(
        description="Damping ratio of the body mode: the median of its trips' own SSI-Cov "
        "estimates (each trip's vehicle.identified_damping_ratio), the prior of later trips as "
        "identified_frequency_median_hz is; null until a trip identified the car")
    identified_frequency_spread_hz: float | None = Field(
        description="Spread of the frequency (Hz): the interquartile range of its trips' own "
        "estimates once two or more trips identified the car; with one, that trip's spread "
        "over its blocks of driving (null when it had too few for one)")
    identified_damping_ratio_spread: float | None = Field(
        description="Spread of the damping ratio, as identified_frequency_spread_hz")
    wheelbase_m: float | None = Field(
        description="Wheelbase (m): the last one an upload gave; else one found from the rear "
        "axle's echo by its trips (the median of those found when the first one was; later "
        "echoes do not change it); null when neither is known")
    identified_trips: int = Field(
        description="Trips that identified the car on their own: the medians and spreads rest "
        "on them (trips that did not, and used the vehicle's prior or a typical car instead, are "
        "not counted)")
    updated_at: datetime = Field(description="When a trip last changed these figures (UTC)")
